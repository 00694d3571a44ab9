// A fake navigator.usb for browser tests, injected with addInitScript before
// any page script. It presents one device and forwards every transfer to a
// pluggable backend, `window.__fakeUsbBackend`, which speaks the device's USB
// protocol. The default backend is a minimal Crazyradio PA double (vendor
// requests accepted, every OUT packet answered with an ack). The radio tests
// replace it with the simulated Crazyradio + Crazyflie (the app bin's
// `wasmBindings.SimUsbBackend`); an optional `abort()` is called on close().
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
  let granted = false;
  let configuration = null; // selected by selectConfiguration(1); kept across close/open
  // close() cancels pending transfers (they reject with AbortError), like WebUSB.
  let generation = 0;
  const aborted = () => new DOMException('The transfer was cancelled.', 'AbortError');
  // A USB transaction takes real time: every 4th IN completes after a
  // macrotask, so a link polling at full rate never starves the event loop.
  let inCount = 0;
  // window.__fakeUsbUnplug() pulls the device: every transfer then rejects
  // with NotFoundError, as WebUSB does for a disconnected device.
  let unplugged = false;
  const gone = () => new DOMException('The device was disconnected.', 'NotFoundError');
  const listeners = { connect: [], disconnect: [] };
  window.__fakeUsbUnplug = () => {
    unplugged = true; log.push({ op: 'unplug' });
    // A USBConnectionEvent cannot wrap a fake device: a plain {device} object.
    for (const f of listeners.disconnect) f({ type: 'disconnect', device });
  };
  const pace = () => (++inCount % 4 === 0) ? new Promise((ok) => setTimeout(ok, 0)) : Promise.resolve();
  const props = {};
  for (const k of ['vendorId', 'productId', 'productName', 'manufacturerName', 'deviceVersionMajor',
                   'deviceVersionMinor', 'deviceVersionSubminor', 'serialNumber']) {
    props[k] = { get: () => backend()[k], enumerable: true };
  }
  Object.assign(props, {
    opened: { get: () => opened },
    configuration: { get: () => configuration },
    open: { value: async () => { log.push({ op: 'open' }); opened = true; } },
    close: { value: async () => {
      log.push({ op: 'close' }); opened = false; generation += 1;
      backend().abort?.();
    } },
    reset: { value: async () => { log.push({ op: 'reset' }); } },
    selectConfiguration: { value: async (v) => {
      log.push({ op: 'selectConfiguration', value: v });
      if (!opened) throw invalid('selectConfiguration');
      configuration = { configurationValue: v };
    } },
    claimInterface: { value: async (n) => { log.push({ op: 'claimInterface', value: n }); if (!opened) throw invalid('claimInterface'); } },
    releaseInterface: { value: async (n) => { log.push({ op: 'releaseInterface', value: n }); } },
    controlTransferOut: { value: async (setup, data) => {
      const bytes = data ? copy(data) : [];
      log.push({ op: 'controlTransferOut', setup: { ...setup }, data: bytes });
      if (unplugged) throw gone();
      if (!opened) throw invalid('controlTransferOut');
      const status = backend().controlOut({ ...setup }, bytes) ?? 'ok';
      if (status === 'stall') return new USBOutTransferResult('stall', 0);
      return new USBOutTransferResult('ok', bytes.length);
    } },
    controlTransferIn: { value: async (setup, length) => {
      log.push({ op: 'controlTransferIn', setup: { ...setup }, length });
      if (unplugged) throw gone();
      if (!opened) throw invalid('controlTransferIn');
      const out = backend().controlIn({ ...setup }, length);
      if (out === 'stall') return new USBInTransferResult('stall');
      return new USBInTransferResult('ok', new DataView(new Uint8Array(out).buffer));
    } },
    transferOut: { value: async (endpoint, data) => {
      const bytes = copy(data);
      log.push({ op: 'transferOut', endpoint, data: bytes });
      if (unplugged) throw gone();
      if (!opened) throw invalid('transferOut');
      backend().bulkOut(endpoint, bytes);
      return new USBOutTransferResult('ok', bytes.length);
    } },
    transferIn: { value: async (endpoint, length) => {
      log.push({ op: 'transferIn', endpoint, length });
      if (!opened) throw invalid('transferIn');
      // Real WebUSB transfers never time out; a double that has nothing to
      // say waits a little and retries, like a device that NAKs.
      const gen = generation;
      await pace();
      for (;;) {
        if (gen !== generation) throw aborted();
        if (unplugged) throw gone();
        const out = backend().bulkIn(endpoint, length);
        if (out) return new USBInTransferResult('ok', new DataView(new Uint8Array(out).buffer));
        await new Promise((ok) => setTimeout(ok, 1));
      }
    } },
  });
  const device = Object.create(USBDevice.prototype, props);
  const usb = {
    requestDevice: async (options) => {
      log.push({ op: 'requestDevice', filters: options?.filters ?? [] });
      // Tests set window.__fakeUsbRequestError = 'NotFoundError' | 'SecurityError' | … to reject.
      const err = window.__fakeUsbRequestError;
      if (err) throw new DOMException(`fake requestDevice failure (${err})`, err);
      granted = true;
      return device;
    },
    // Like WebUSB: only devices the user chose before on this origin.
    getDevices: async () => { log.push({ op: 'getDevices' }); return granted ? [device] : []; },
    addEventListener(type, f) { listeners[type]?.push(f); },
    removeEventListener(type, f) { if (listeners[type]) listeners[type] = listeners[type].filter((g) => g !== f); },
    onconnect: null, ondisconnect: null,
  };
  Object.defineProperty(Navigator.prototype, 'usb', { get: () => usb, configurable: true });
})();
