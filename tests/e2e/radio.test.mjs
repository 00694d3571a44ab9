// End-to-end: the app's real WebUSB transport (src/usb.rs) and link code
// (src/radio, crates/crazyflie-link) against the link crate's simulated
// Crazyradio / Crazyflie, compiled into the app and exported as
// wasmBindings.SimUsbBackend, behind the fake navigator.usb (fake-usb.js).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFile } from 'node:fs/promises';
import { createRequire } from 'node:module';
import { join } from 'node:path';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

useBrowser();

const AXE = await readFile(createRequire(import.meta.url).resolve('axe-core/axe.min.js'), 'utf8');

// axe's serious and critical findings inside `selector` (labels, names, contrast).
async function axeFindings(page, selector) {
  if (!(await page.evaluate(() => 'axe' in window))) await page.evaluate(AXE);
  const r = await page.evaluate((sel) => window.axe.run(sel, {
    runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa', 'best-practice'] },
  }), selector);
  return r.violations.filter((v) => v.impact === 'serious' || v.impact === 'critical')
    .map((v) => `${v.id}: ${v.nodes.map((n) => n.target.join(' ')).join(', ')}`);
}

// A page whose fake navigator.usb is backed by the simulator (`kind`: radio-pa, radio2, usb).
async function openPage(kind) {
  const { context, page, problems } = await openApp({ readySelector: '#connect-radio', viewport: { width: 1100, height: 900 } });
  if (kind) {
    await page.waitForFunction(() => window.wasmBindings?.SimUsbBackend);
    await page.evaluate((k) => { window.__fakeUsbBackend = new window.wasmBindings.SimUsbBackend(k); }, kind);
    // A geometry to write without solving: the simulated room's truth, opened as a system config.
    await openGeometry(page);
  }
  return { context, page, problems };
}

// Opens the simulated room's true geometry (plus `extraSlot`, a copy of the first station) as a file.
async function openGeometry(page, extraSlot) {
  const yaml = await page.evaluate((x) => window.__fakeUsbBackend.trueGeometryYaml(x), extraSlot);
  await page.setInputFiles('#file-input', { name: 'room.yaml', mimeType: 'text/yaml', buffer: Buffer.from(yaml) });
  await page.waitForFunction((n) => document.querySelector('#result')?.dataset.baseStations === String(n),
    extraSlot === undefined ? 2 : 3, { timeout: 30_000 });
}

// The USB log without the (many) bulk transfers, plus counts of those.
const usbLog = (page) => page.evaluate(() => ({
  ops: window.__usbLog.filter((e) => !['transferOut', 'transferIn', 'getDevices'].includes(e.op)),
  bulkOut: window.__usbLog.filter((e) => e.op === 'transferOut').length,
  bulkIn: window.__usbLog.filter((e) => e.op === 'transferIn').length,
}));

test('Crazyradio over WebUSB: reset sequence, TOC, angle stream, write + verify + persist, disconnect', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openPage('radio-pa');
  await page.click('#connect-radio');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 90_000 });
  await page.waitForSelector('#bs-table tbody tr');
  assert.match(await page.textContent('#link-status'), /Connected via Crazyradio \(Crazyradio PA USB Dongle\) on radio:\/\/0\/80\/2M\/E7E7E7E7E7/);

  const { ops, bulkOut, bulkIn } = await usbLog(page);
  assert.deepEqual(ops[0], { op: 'requestDevice', filters: [{ vendorId: 0x1915, productId: 0x7777 }] },
    'the chooser is the first thing and filters on the Crazyradio');
  assert.deepEqual(ops.slice(1, 4).map((e) => e.op), ['open', 'selectConfiguration', 'claimInterface']);
  // Drain: the idle IN is cancelled by close() and the device re-opened and re-claimed.
  assert.deepEqual(ops.slice(4, 7).map((e) => e.op), ['close', 'open', 'claimInterface']);
  const control = ops.filter((e) => e.op === 'controlTransferOut');
  for (const c of control) assert.deepEqual([c.setup.requestType, c.setup.recipient], ['vendor', 'device']);
  // §1.7: radio mode (PA stalls), rate, channel, carrier off, address, power, ARC, ARD, ack on, inline (PA stalls 2 and 1).
  assert.deepEqual(control.slice(0, 11).map((c) => [c.setup.request, c.setup.value]),
    [[0x24, 0], [0x03, 2], [0x01, 80], [0x20, 0], [0x02, 0], [0x04, 3], [0x06, 3], [0x05, 0xA0], [0x10, 1], [0x23, 2], [0x23, 1]]);
  assert.deepEqual(control[4].data, [0xE7, 0xE7, 0xE7, 0xE7, 0xE7]);
  assert.ok(bulkOut > 50 && bulkIn >= bulkOut, `radio traffic went through WebUSB transfers (${bulkOut} out, ${bulkIn} in)`);
  assert.ok(!ops.some((e) => e.op === 'reset'), 'no USB reset needed');

  // Every slot of the simulated firmware is listed; calibrations arrived over the air.
  const rows = await page.$$eval('#bs-table tbody tr', (trs) => trs.map((t) => ({ slot: t.dataset.slot, cal: t.dataset.calibrationValid })));
  assert.equal(rows.length, 4, JSON.stringify(rows));
  assert.deepEqual(rows.slice(0, 2).map((r) => r.cal), ['true', 'true']);

  // Angle stream: per-base-station packet rates appear, and the page stays responsive.
  await page.evaluate(() => {
    window.__maxGap = 0; let last = performance.now();
    setInterval(() => { const t = performance.now(); window.__maxGap = Math.max(window.__maxGap, t - last); last = t; }, 10);
  });
  // Control: the same page connected but not streaming, over the same
  // one-second window, on the same (possibly loaded) machine.
  await page.waitForTimeout(1000);
  const idleGap = await page.evaluate(() => { const g = window.__maxGap; window.__maxGap = 0; return g; });
  await page.click('#angle-stream');
  await page.waitForFunction(() => [...document.querySelectorAll('#bs-status li')].filter((li) => Number(li.dataset.rate) > 5).length >= 2,
    null, { timeout: 30_000 });
  const rates = await page.$$eval('#bs-status li', (lis) => lis.map((li) => [li.dataset.slot, Number(li.dataset.rate)]));
  assert.deepEqual(rates.map((r) => r[0]), ['0', '1'], `rates per BS: ${JSON.stringify(rates)}`);
  // The Lighthouse status log block reports both stations as received.
  await page.waitForFunction(() => [...document.querySelectorAll('#bs-status li')].every((li) => /receiving/.test(li.textContent)),
    null, { timeout: 10_000 });
  // Steady state: once both stations stream, the largest gap over the next
  // second. The window used to start at the click, so it also held the
  // stream's start-up and whatever else the loaded 2-core CI machine did in
  // those seconds (one run saw a single 269 ms stall there, 10–40 ms is
  // usual); the start-up gap is still printed.
  const startGap = await page.evaluate(() => { const g = window.__maxGap; window.__maxGap = 0; return g; });
  await page.waitForTimeout(1000);
  const maxGap = await page.evaluate(() => window.__maxGap);
  console.log(`radio stream: largest main-thread gap ${maxGap.toFixed(0)} ms streaming, ${startGap.toFixed(0)} ms at start, `
    + `${idleGap.toFixed(0)} ms connected and idle (control)`);
  // Streaming may add at most 200 ms to what the idle page already shows
  // (10–40 ms streaming is usual; a frame is 16 ms).
  assert.ok(maxGap < idleGap + 200,
    `main thread stalled ${maxGap.toFixed(0)} ms while streaming over (fake) WebUSB, against ${idleGap.toFixed(0)} ms idle`);
  assert.ok(await page.$$eval('#bs-status li', (lis) => lis.every((li) => Number(li.dataset.rate) > 5)), 'still streaming');

  // Write the geometry: RAM write, read-back verify, persist, re-read table.
  await page.click('#write-geometry');
  // First what will change, slot by slot; nothing is written until confirmed.
  await page.waitForSelector('#write-plan', { timeout: 30_000 });
  const plan = await page.$$eval('#write-plan tbody tr', (trs) => trs.map((t) => [t.dataset.slot, t.className]));
  assert.deepEqual(plan, [['0', 'new'], ['1', 'new'], ['2', 'empty'], ['3', 'empty']]);
  assert.equal(await page.evaluate(() => window.__fakeUsbBackend.persists()), 0, 'the preview writes nothing');
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });
  assert.match(await page.textContent('#write-status'), /verified and stored in flash \(BS 1, BS 2\)/);
  // The table is re-read from the Crazyflie after the persist.
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-geometry-valid="true"]').length >= 2, null, { timeout: 10_000 });
  const geo = await page.$$eval('#bs-table tbody tr', (trs) => trs.map((t) => t.dataset.geometryValid));
  assert.deepEqual(geo, ['true', 'true', 'false', 'false']);
  const flash = await page.evaluate(() => [window.__fakeUsbBackend.persists(), window.__fakeUsbBackend.geometryInFlash(0), window.__fakeUsbBackend.geometryInFlash(1)]);
  assert.deepEqual(flash, [1, true, true], 'one persist, both geometries in the simulated flash');
  await page.screenshot({ path: join(ARTIFACTS, 'radio.png'), fullPage: true });

  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  const end = (await usbLog(page)).ops.slice(-2).map((e) => e.op);
  assert.deepEqual(end, ['releaseInterface', 'close']);
  assert.equal(await page.$('#radio-error'), null, 'a user disconnect is not an error');

  // Reconnect to the granted device without the chooser; the TOCs come from localStorage.
  assert.match(await page.textContent('#reconnect'), /Reconnect Crazyradio PA USB Dongle/);
  await page.click('#reconnect');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  assert.equal(await page.getAttribute('#toc-progress', 'data-cached'), 'true');
  const again = (await usbLog(page)).ops;
  assert.equal(again.filter((e) => e.op === 'requestDevice').length, 1, 'no second chooser');
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  assert.deepEqual(problems, []);
  await context.close();
});

test('a write that fails part-way says what the drone holds now, and Restore puts back what was there', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openPage('radio-pa');
  await page.click('#connect-radio');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 90_000 });
  // What the drone holds first: the room's two stations, written and stored.
  await page.click('#write-geometry');
  await page.waitForSelector('#write-plan', { timeout: 30_000 });
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-geometry-valid="true"]').length === 2, null, { timeout: 10_000 });
  const before = await page.$$eval('#bs-table tbody tr', (trs) => trs.map((t) => [t.dataset.geometryValid, t.querySelector('.geo').textContent]));

  // A new geometry (one more station), and a record that reads back wrong on the way.
  await openGeometry(page, 2);
  await page.evaluate(() => window.__fakeUsbBackend.corruptAfterMemWrites(1));
  await page.click('#write-geometry');
  await page.waitForSelector('#write-plan', { timeout: 30_000 });
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="partial"]', { timeout: 60_000 });
  const said = await page.textContent('#write-status');
  assert.match(said, /failed part-way/, said);
  assert.match(said, /BS 1/, 'it says slot by slot, numbered as the page numbers them');
  assert.match(said, /Nothing was persisted/, said);
  assert.equal(await page.evaluate(() => window.__fakeUsbBackend.persists()), 1, 'no second persist');

  await page.getByRole('button', { name: 'Restore what was on the Crazyflie' }).click();
  await page.waitForSelector('#write-status[data-state="restored"]', { timeout: 60_000 });
  assert.match(await page.textContent('#write-status'), /holds what it had before the write again/);
  await page.waitForFunction((b) => JSON.stringify([...document.querySelectorAll('#bs-table tbody tr')]
    .map((t) => [t.dataset.geometryValid, t.querySelector('.geo').textContent])) === b, JSON.stringify(before), { timeout: 10_000 });
  assert.equal(await page.evaluate(() => window.__fakeUsbBackend.persists()), 1, 'the restore stores nothing in flash');
  assert.equal(await page.$('#write-restore'), null, 'nothing left to restore');
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  assert.deepEqual(problems, []);
  await context.close();
});

test('write to other Crazyflies: each URI in turn, one already matching skipped, an unreachable one fails alone, the other written', { timeout: 240_000 }, async () => {
  const { context, page, problems } = await openPage('radio-pa');
  const [first, nobody, second] = ['radio://0/80/2M/E7E7E7E7E7', 'radio://0/80/2M/E7E7E7E7E9', 'radio://0/80/2M/E7E7E7E7E8'];
  // A second simulated Crazyflie the same dongle reaches, at another address.
  await page.evaluate((u) => window.__fakeUsbBackend.addCrazyflie(u), second);
  // The connected one gets the geometry the usual way first.
  await page.click('#connect-radio');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 90_000 });
  await page.click('#write-geometry');
  await page.waitForSelector('#write-plan', { timeout: 30_000 });
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });

  const field = page.getByRole('textbox', { name: 'Other Crazyflies (one URI per line)' });
  await field.fill(`${first}\n${nobody}\n\n  ${second}  \n`);
  const start = page.getByRole('button', { name: 'Write to each…' });
  assert.equal(await start.isEnabled(), true);
  // Keyboard: the button is reached and pressed like any other.
  await start.focus();
  await page.keyboard.press('Enter');
  await page.waitForSelector('#swarm-confirm');
  assert.match(await page.textContent('#swarm-confirm'), /to 3 Crazyflies/);
  assert.deepEqual(await axeFindings(page, '#swarm'), [], 'the list, the button and the confirmation');
  assert.equal(await page.$('#swarm-unfit'), null, 'a loaded system config has no verdict to confirm');
  await page.click('#swarm-confirm-yes');
  await page.waitForSelector('#swarm-status[data-running="false"]', { timeout: 120_000 });
  const rows = await page.$$eval('#swarm-status li', (lis) => lis.map((li) => [li.dataset.uri, li.dataset.state, li.textContent]));
  assert.deepEqual(rows.map((r) => [r[0], r[1]]), [[first, 'skipped'], [nobody, 'failed'], [second, 'written']], JSON.stringify(rows));
  assert.match(rows[0][2], /already up to date, skipped/);
  assert.match(rows[1][2], /no Crazyflie answers on radio:\/\/0\/80\/2M\/E7E7E7E7E9/, 'the failure says what and where');
  assert.match(rows[1][2], /Is the Crazyflie switched on/, 'with the advice');
  assert.match(rows[2][2], /written, verified and stored in flash \(BS 1, BS 2\)/);
  assert.equal(await page.getAttribute('#swarm-status', 'role'), 'status');
  const persists = await page.evaluate((us) => us.map((u) => window.__fakeUsbBackend.persistsOn(u)), [first, second]);
  assert.deepEqual(persists, [1, 1], 'the matching drone was not written again; the other was written once');
  // The link that was open was closed first and is not reopened; no second chooser.
  assert.equal(await page.getAttribute('#link-status', 'data-state'), 'idle');
  const { ops } = await usbLog(page);
  assert.equal(ops.filter((e) => e.op === 'requestDevice').length, 1);
  assert.deepEqual(ops.slice(-2).map((e) => e.op), ['releaseInterface', 'close'], 'the dongle is released at the end');
  assert.equal(await page.$('#radio-error'), null, 'a drone that failed is its row, not a page error');
  assert.deepEqual(await axeFindings(page, '#swarm'), [], 'the outcome list');
  await page.screenshot({ path: join(ARTIFACTS, 'radio-swarm.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('stopping a write to other Crazyflies leaves the ones not reached untouched and says so', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage('radio-pa');
  const [nobody, second] = ['radio://0/80/2M/E7E7E7E7E9', 'radio://0/80/2M/E7E7E7E7E8'];
  await page.evaluate((u) => window.__fakeUsbBackend.addCrazyflie(u), second);
  // Not connected and no dongle granted yet: the button's click opens the chooser.
  await page.fill('#swarm-uris', `${nobody}\n${second}`);
  await page.click('#write-to-many');
  await page.click('#swarm-confirm-yes');
  // Nobody answers the first for a second: stop meanwhile.
  await page.getByRole('button', { name: 'Stop after this Crazyflie' }).click();
  await page.waitForSelector('#swarm-status[data-running="false"]', { timeout: 60_000 });
  const rows = await page.$$eval('#swarm-status li', (lis) => lis.map((li) => [li.dataset.state, li.textContent]));
  assert.equal(rows[1][0], 'cancelled', JSON.stringify(rows));
  assert.match(rows[1][1], /not tried: stopped before it/);
  assert.ok(['failed', 'cancelled'].includes(rows[0][0]), JSON.stringify(rows));
  assert.equal(await page.evaluate((u) => window.__fakeUsbBackend.persistsOn(u), second), 0, 'the drone not reached is untouched');
  const { ops } = await usbLog(page);
  assert.deepEqual(ops[0], { op: 'requestDevice', filters: [{ vendorId: 0x1915, productId: 0x7777 }] }, 'the chooser, for a Crazyradio');
  assert.equal(await page.isEnabled('#write-to-many'), true, 'it can be started again');
  assert.deepEqual(problems, []);
  await context.close();
});

test('Crazyflie USB cable over WebUSB: CRTP switched to USB (wIndex 1, never 2), TOC, table, back to radio on close', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage('usb');
  await page.click('#connect-usb');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.waitForSelector('#bs-table tbody tr');
  assert.match(await page.textContent('#link-status'), /Connected via USB cable \(Crazyflie 2\.x\) on usb:\/\/0/);
  // A geometry for a slot the firmware does not have is a typed error, and nothing is persisted.
  await openGeometry(page, 9);
  await page.click('#write-geometry');
  await page.waitForSelector('#write-status[data-state="failed"]', { timeout: 30_000 });
  assert.match(await page.textContent('#write-status'), /slot 9 out of range \(firmware has 4\)/);
  assert.equal(await page.evaluate(() => window.__fakeUsbBackend.persists()), 0);
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  const { ops } = await usbLog(page);
  assert.deepEqual(ops[0].filters, [{ vendorId: 0x0483, productId: 0x5740 }]);
  const control = ops.filter((e) => e.op === 'controlTransferOut').map((c) => [c.setup.request, c.setup.value, c.setup.index]);
  assert.deepEqual(control, [[1, 1, 1], [1, 1, 0]], 'CRTP to USB on open, back to the radio on close');
  assert.deepEqual(problems, []);
  await context.close();
});

test('a refused device permission is a typed error with udev/WinUSB advice, and the page stays usable', { timeout: 60_000 }, async () => {
  const { context, page, problems } = await openPage(null);
  await page.evaluate(() => { window.__fakeUsbRequestError = 'SecurityError'; });
  await page.click('#connect-radio');
  const err = await page.waitForSelector('#radio-error');
  const text = await err.textContent();
  assert.match(text, /access to the device was denied/);
  assert.match(text, /udev/);
  assert.match(text, /WinUSB/);
  assert.equal(await page.getAttribute('#link-status', 'data-state'), 'idle');
  // A bad URI never opens the chooser.
  await page.evaluate(() => { window.__fakeUsbRequestError = null; window.__usbLog.length = 0; });
  await page.fill('#radio-uri', 'radio://0/200/2M');
  await page.click('#connect-radio');
  await page.waitForFunction(() => /invalid URI/.test(document.querySelector('#radio-error')?.textContent ?? ''));
  assert.equal(await page.evaluate(() => window.__usbLog.length), 0);
  assert.deepEqual(problems, []);
  await context.close();
});

test('pulling the Crazyradio mid-stream ends the link with a typed "disconnected" error and advice', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage('radio2');
  await page.click('#connect-radio');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  assert.match(await page.textContent('#link-status'), /Crazyradio 2\.0/);
  await page.click('#angle-stream');
  await page.waitForSelector('#bs-status li', { timeout: 30_000 });
  assert.ok(await page.$('#reconnect'), 'the connected dongle is remembered for a reconnect');
  await page.evaluate(() => window.__fakeUsbUnplug());
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  assert.equal(await page.$('#reconnect'), null, 'the disconnect event withdraws Reconnect for the unplugged dongle');
  const text = await page.textContent('#radio-error');
  // the link's TransportError::Disconnected, in its words, and its advice
  assert.match(text, /the device was unplugged or the link was lost/);
  assert.match(text, /replug/);
  assert.equal(await page.$('#bs-status'), null, 'no stale rates after the link ended');
  // The panel can connect again (the chooser opens again).
  assert.equal(await page.isEnabled('#connect-radio'), true);
  assert.deepEqual(problems, []);
  await context.close();
});

// Two stations, as a cfclient system config: a geometry to write without solving.
const ROOM_YAML = `geos:
  0:
    origin:
    - -2.0
    - -2.0
    - 2.5
    rotation:
    - - 1.0
      - 0.0
      - 0.0
    - - 0.0
      - 1.0
      - 0.0
    - - 0.0
      - 0.0
      - 1.0
  1:
    origin:
    - 2.0
    - 2.0
    - 2.5
    rotation:
    - - -1.0
      - 0.0
      - 0.0
    - - 0.0
      - -1.0
      - 0.0
    - - 0.0
      - 0.0
      - 1.0
systemType: 2
type: lighthouse_system_configuration
version: '1'
`;

test('classroom: write to two simulated Crazyflies with the calibration, both verified, an absent one failing alone; a second run skips both', { timeout: 240_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  const [first, absent, second] = ['radio://0/80/2M/E7E7E7E7E7', 'radio://0/80/2M/E7E7E7E7EA', 'radio://0/80/2M/E7E7E7E7E8'];
  await page.getByRole('button', { name: 'Simulated Crazyflie', exact: true }).click();
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  // The connected drone decoded both stations' calibrations: they go with the geometry.
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-calibration-valid="true"]').length === 2, null, { timeout: 10_000 });
  await page.setInputFiles('#file-input', { name: 'room.yaml', mimeType: 'text/yaml', buffer: Buffer.from(ROOM_YAML) });
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.baseStations === '2', null, { timeout: 30_000 });

  const route = await page.textContent('#swarm-route');
  assert.match(route, /simulated classroom/, route);
  assert.match(route, /radio:\/\/0\/80\/2M\/E7E7E7E7E8/, 'it says where its Crazyflies answer');
  const field = page.getByRole('textbox', { name: 'Other Crazyflies (one URI per line)' });
  // No simulated Crazyflie at …EA: it fails on its own.
  await field.fill(`${first}\n${absent}\n${second}`);
  const rows = () => page.$$eval('#swarm-status li', (lis) => lis.map((li) => [li.dataset.uri, li.dataset.state, li.dataset.calibration, li.textContent]));
  const start = async (n) => {
    await page.getByRole('button', { name: 'Write to each…' }).click();
    const confirm = page.getByRole('region', { name: 'Write to the other Crazyflies' });
    const said = await confirm.textContent();
    assert.match(said, new RegExp(`to ${n} Crazyflies in the simulated classroom`), said);
    assert.match(said, /calibrations of BS 1, BS 2 read from the Crazyflie go with it/, said);
    await confirm.getByRole('button', { name: `Write to ${n} Crazyflies` }).click();
  };

  await start(3);
  await page.waitForSelector('#swarm-status[data-running="false"]', { timeout: 120_000 });
  const written = await rows();
  assert.deepEqual(written.map((r) => r.slice(0, 3)),
    [[first, 'written', 'matched'], [absent, 'failed', ''], [second, 'written', 'written']], JSON.stringify(written));
  assert.match(written[0][3], /written, verified and stored in flash \(BS 1, BS 2\); calibration already matched/);
  assert.match(written[1][3], /no Crazyflie answers on radio:\/\/0\/80\/2M\/E7E7E7E7EA/, 'the absent one says so');
  assert.match(written[2][3], /written, verified and stored in flash \(BS 1, BS 2\); calibration written: BS 1, BS 2/);
  assert.equal(await page.getAttribute('#link-status', 'data-state'), 'idle', 'the link open before was closed first');
  assert.deepEqual(await axeFindings(page, '#swarm'), [], 'the outcome list');
  await page.locator('#swarm').screenshot({ path: join(ARTIFACTS, 'classroom-swarm.png') });

  // Each drone kept what was written: a second run finds it by read-back and writes nothing.
  await field.fill(`${first}\n${second}`);
  await start(2);
  await page.waitForFunction(() => [...document.querySelectorAll('#swarm-status li')].every((li) => li.dataset.state === 'skipped'), null, { timeout: 120_000 });
  await page.waitForSelector('#swarm-status[data-running="false"]', { timeout: 10_000 });
  const skipped = await rows();
  assert.deepEqual(skipped.map((r) => r.slice(0, 2)), [[first, 'skipped'], [second, 'skipped']], JSON.stringify(skipped));
  assert.match(skipped[1][3], /already up to date, skipped/);

  // The classroom is the same room with the same drones: connecting again shows what was written.
  await page.getByRole('button', { name: 'Simulated Crazyflie', exact: true }).click();
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-geometry-valid="true"]').length === 2, null, { timeout: 10_000 });
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]', { timeout: 10_000 });
  assert.deepEqual(problems, []);
  await context.close();
});

// The same room with its stations' calibrations, as cfclient saves a system config.
const sweep = (curve) => `    - curve: ${curve}
      gibmag: 0.0
      gibphase: 0.0
      ogeemag: 0.0
      ogeephase: 0.0
      phase: 0.0
      tilt: 0.0
`;
const calib = (uid) => `    sweeps:\n${sweep(0.01)}${sweep(0.02)}    uid: ${uid}\n`;
const ROOM_WITH_CALIBS_YAML = `calibs:\n  0:\n${calib(0xABCD0001)}  1:\n${calib(0xABCD0002)}${ROOM_YAML}`;

// (Only to the classroom's fresh drones: the connected one sees the stations, and a
// Crazyflie in view takes the calibration a station broadcasts over one that differs —
// crazyflie-firmware lighthouse_core.c useCalibrationData() — so a file from another room
// does not stay on it.)
test('classroom: a system config\'s calibrations are the ones written to other Crazyflies', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  const uris = ['radio://0/80/2M/E7E7E7E7E8', 'radio://0/80/2M/E7E7E7E7E9'];
  await page.getByRole('button', { name: 'Simulated Crazyflie', exact: true }).click();
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.setInputFiles('#file-input', { name: 'room.yaml', mimeType: 'text/yaml', buffer: Buffer.from(ROOM_WITH_CALIBS_YAML) });
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.baseStations === '2', null, { timeout: 30_000 });
  await page.getByRole('textbox', { name: 'Other Crazyflies (one URI per line)' }).fill(uris.join('\n'));
  await page.getByRole('button', { name: 'Write to each…' }).click();
  const confirm = page.getByRole('region', { name: 'Write to the other Crazyflies' });
  assert.match(await confirm.textContent(), /calibrations of BS 1, BS 2 in the system config go with it/);
  await confirm.getByRole('button', { name: 'Write to 2 Crazyflies' }).click();
  await page.waitForSelector('#swarm-status[data-running="false"]', { timeout: 120_000 });
  const rows = await page.$$eval('#swarm-status li', (lis) => lis.map((li) => [li.dataset.state, li.dataset.calibration, li.textContent]));
  assert.deepEqual(rows.map((r) => r.slice(0, 2)), [['written', 'written'], ['written', 'written']], JSON.stringify(rows));
  assert.ok(rows.every((r) => /calibration written: BS 1, BS 2/.test(r[2])), JSON.stringify(rows));
  assert.deepEqual(problems, []);
  await context.close();
});

test('classroom: writing a system config to the connected Crazyflie shows and writes its calibrations, and the drone then takes the stations\' own back', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await page.getByRole('button', { name: 'Simulated Crazyflie', exact: true }).click();
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.click('#capture-stream');
  await page.waitForSelector('#status-matrix tr[data-row="calibrated"] td[data-bs="1"].on', { timeout: 20_000 });
  // a config of another room: its calibrations are not the ones the stations here broadcast
  await page.setInputFiles('#file-input', { name: 'room.yaml', mimeType: 'text/yaml', buffer: Buffer.from(ROOM_WITH_CALIBS_YAML) });
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.baseStations === '2', null, { timeout: 30_000 });
  await page.getByRole('button', { name: 'Write solved geometry…' }).click();
  const plan = page.getByRole('region', { name: 'What writing changes on the Crazyflie' });
  await plan.waitFor({ timeout: 30_000 });
  assert.match(await plan.textContent(), /calibrations of the opened system config are written with it/);
  const cells = await page.$$eval('#write-plan tbody tr', (trs) => trs.map((t) => [t.dataset.slot, t.querySelector('[data-calibration]')?.dataset.calibration, t.textContent]));
  assert.deepEqual(cells.slice(0, 2).map((c) => c.slice(0, 2)), [['0', 'changed'], ['1', 'changed']], JSON.stringify(cells));
  assert.match(cells[0][2], /→ ABCD0001/);
  assert.match(cells[1][2], /→ ABCD0002/);
  await plan.screenshot({ path: join(ARTIFACTS, 'write-calibrations.png') });
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });
  assert.match(await page.textContent('#write-status'), /Calibration written: BS 1, BS 2\./);
  // The next OOTX frame of each station differs in its id: the firmware takes the
  // station's own calibration (lighthouse_core.c useCalibrationData()), and the page
  // shows it as changed since the geometry, as cfclient's orange.
  await page.waitForSelector('#status-matrix tr[data-row="changed"] td[data-bs="0"].warn', { timeout: 20_000 });
  await page.waitForSelector('#status-matrix tr[data-row="changed"] td[data-bs="1"].warn', { timeout: 20_000 });
  assert.deepEqual(problems, []);
  await context.close();
});
