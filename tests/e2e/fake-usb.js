// A fake navigator.usb for browser tests, injected with addInitScript before
// any page script. It presents one device and forwards every transfer to a
// pluggable backend, `window.__fakeUsbBackend`, which speaks the device's USB
// protocol. The default backend is a minimal Crazyradio PA double (vendor
// requests accepted, every OUT packet answered with an ack). The radio tests
// replace it with the simulated Crazyradio + Crazyflie.
// Every call is recorded in window.__usbLog as {op, ...args}.
(() => {
  const log = [];
  window.__usbLog = log;
  const copy = (data) => {
    // wasm-bindgen passes views into wasm memory: copy synchronously.
    if (data instanceof ArrayBuffer) return Array.from(new Uint8Array(data));
    return Array.from(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
  };
  const crazyradioDouble = {
    vendorId: 0x1915, productId: 0x7777, productName: 'Crazyradio PA USB Dongle', manufacturerName: 'Bitcraze',
    deviceVersionMajor: 0, deviceVersionMinor: 5, deviceVersionSubminor: 3, serialNumber: 'FAKE000001',
    pending: [],
    controlOut(setup, bytes) { return 'ok'; },
    controlIn(setup, length) { return []; },
    bulkOut(endpoint, bytes) { this.pending.push([0x01]); },
    bulkIn(endpoint, length) { return this.pending.shift() ?? null; },
  };
  window.__fakeUsbBackend = window.__fakeUsbBackend ?? crazyradioDouble;
  const backend = () => window.__fakeUsbBackend;
  const invalid = (what) => new DOMException(`${what}: the device must be opened first.`, 'InvalidStateError');

  let opened = false;
  const props = {};
  for (const k of ['vendorId', 'productId', 'productName', 'manufacturerName', 'deviceVersionMajor',
                   'deviceVersionMinor', 'deviceVersionSubminor', 'serialNumber']) {
    props[k] = { get: () => backend()[k], enumerable: true };
  }
  Object.assign(props, {
    opened: { get: () => opened },
    open: { value: async () => { log.push({ op: 'open' }); opened = true; } },
    close: { value: async () => { log.push({ op: 'close' }); opened = false; } },
    reset: { value: async () => { log.push({ op: 'reset' }); } },
    selectConfiguration: { value: async (v) => { log.push({ op: 'selectConfiguration', value: v }); if (!opened) throw invalid('selectConfiguration'); } },
    claimInterface: { value: async (n) => { log.push({ op: 'claimInterface', value: n }); if (!opened) throw invalid('claimInterface'); } },
    releaseInterface: { value: async (n) => { log.push({ op: 'releaseInterface', value: n }); } },
    controlTransferOut: { value: async (setup, data) => {
      const bytes = data ? copy(data) : [];
      log.push({ op: 'controlTransferOut', setup: { ...setup }, data: bytes });
      if (!opened) throw invalid('controlTransferOut');
      const status = backend().controlOut({ ...setup }, bytes) ?? 'ok';
      if (status === 'stall') return new USBOutTransferResult('stall', 0);
      return new USBOutTransferResult('ok', bytes.length);
    } },
    controlTransferIn: { value: async (setup, length) => {
      log.push({ op: 'controlTransferIn', setup: { ...setup }, length });
      if (!opened) throw invalid('controlTransferIn');
      const out = backend().controlIn({ ...setup }, length);
      if (out === 'stall') return new USBInTransferResult('stall');
      return new USBInTransferResult('ok', new DataView(new Uint8Array(out).buffer));
    } },
    transferOut: { value: async (endpoint, data) => {
      const bytes = copy(data);
      log.push({ op: 'transferOut', endpoint, data: bytes });
      if (!opened) throw invalid('transferOut');
      backend().bulkOut(endpoint, bytes);
      return new USBOutTransferResult('ok', bytes.length);
    } },
    transferIn: { value: async (endpoint, length) => {
      log.push({ op: 'transferIn', endpoint, length });
      if (!opened) throw invalid('transferIn');
      // Real WebUSB transfers never time out; a double that has nothing to
      // say waits a little and retries, like a device that NAKs.
      for (;;) {
        const out = backend().bulkIn(endpoint, length);
        if (out) return new USBInTransferResult('ok', new DataView(new Uint8Array(out).buffer));
        await new Promise((ok) => setTimeout(ok, 1));
      }
    } },
  });
  const device = Object.create(USBDevice.prototype, props);
  const usb = {
    requestDevice: async (options) => { log.push({ op: 'requestDevice', filters: options?.filters ?? [] }); return device; },
    getDevices: async () => [device],
    addEventListener() {}, removeEventListener() {},
    onconnect: null, ondisconnect: null,
  };
  Object.defineProperty(Navigator.prototype, 'usb', { get: () => usb, configurable: true });
})();
