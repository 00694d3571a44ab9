// End-to-end: a whole live calibration in classroom mode — the in-page
// simulated Crazyflie in a simulated room, no USB at all — driven as a user
// would: connect, stream, move the drone, capture origin, x-axis, two floor
// samples and space samples (button, keyboard, gesture, continuous), the
// live re-solve against the room's truth, delete + undo, reload restores the
// session, write + verify + persist, a disconnect during a capture, and the
// drone dragged in the 3D view.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { ARTIFACTS, moveTo, openApp, useBrowser } from './harness.mjs';

useBrowser();

const samples = (page) => page.$eval('#capture-panel', (p) => Number(p.dataset.samples));

// Captures a sample of the step `button` takes and waits for it to join the session.
async function take(page, button) {
  const before = await samples(page);
  await page.click(button);
  await page.waitForFunction((n) => Number(document.querySelector('#capture-panel').dataset.samples) > n, before, { timeout: 15_000 });
  assert.equal(await page.getAttribute('#capture-note', 'data-kind'), 'added', await page.textContent('#capture-note'));
}

async function connect(page) {
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.click('#capture-stream');
  await page.waitForSelector('#classroom-drone');
}

test('classroom: a whole calibration from the page, within 5 mm of the room, saved across a reload, written to the drone', { timeout: 600_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false, acceptDownloads: true });
  await connect(page);
  assert.match(await page.textContent('#step'), /origin/);

  await moveTo(page, [0, 0, 0]);
  await take(page, '#take-origin');
  assert.match(await page.textContent('#step'), /x-axis/, 'the guide moves on');
  await moveTo(page, [1, 0, 0]);
  await take(page, '#take-x-axis');
  await moveTo(page, [0.5, 0.8, 0]);
  await take(page, '#take-xy-plane');
  await moveTo(page, [-0.6, 0.5, 0]);
  await take(page, '#take-xy-plane');

  // Space samples: by button, and by the keyboard shortcut.
  const spots = [];
  for (let i = 0; i < 18; i++) {
    const a = (i / 18) * 2 * Math.PI;
    spots.push([+(0.8 * Math.cos(a)).toFixed(2), +(0.8 * Math.sin(a)).toFixed(2), +(0.4 + 0.08 * (i % 8)).toFixed(2)]);
  }
  for (const [i, spot] of spots.entries()) {
    await moveTo(page, spot);
    if (i % 4 === 3) {
      const before = await samples(page);
      await page.evaluate(() => document.activeElement?.blur()); // shortcuts are off while typing in a field
      await page.keyboard.press('s');
      await page.waitForFunction((n) => Number(document.querySelector('#capture-panel').dataset.samples) > n, before, { timeout: 15_000 });
    } else {
      await take(page, '#take-space');
    }
  }

  // Hands-free: the twist gesture (gyro.z), then continuous mode.
  await page.check('#gesture');
  await moveTo(page, [0.3, -0.3, 0.9]);
  const beforeGesture = await samples(page);
  await page.click('#drone-twist');
  await page.waitForFunction((n) => Number(document.querySelector('#capture-panel').dataset.samples) > n, beforeGesture, { timeout: 20_000 });
  assert.match(await page.textContent('#capture-note'), /gesture/);
  await page.uncheck('#gesture');
  await page.check('#continuous');
  for (const spot of [[-0.3, 0.3, 1.1], [0.4, 0.4, 0.7]]) {
    const before = await samples(page);
    await moveTo(page, spot);
    // held still there: continuous mode keeps one sample
    await page.waitForFunction((k) => Number(document.querySelector('#capture-panel').dataset.samples) > k, before, { timeout: 20_000 });
    assert.match(await page.textContent('#capture-note'), /continuous/);
  }
  await page.uncheck('#continuous');
  const n = await samples(page);
  assert.ok(n >= 4 + 20, `origin, x-axis, 2 floor and at least 20 space samples (${n})`);

  // The live solve after the last sample: every station within 5 mm of the room's truth.
  await page.waitForFunction((k) => {
    const r = document.querySelector('#result');
    return r && r.dataset.converged === 'true' && document.querySelectorAll('#samples tbody tr').length === k
      && document.querySelectorAll('#truth tbody tr').length >= 2;
  }, n, { timeout: 60_000 }).catch(async (e) => {
    const why = await page.evaluate(() => ({
      result: { ...document.querySelector('#result')?.dataset }, heading: document.querySelector('#result h2')?.textContent,
      rows: document.querySelectorAll('#samples tbody tr').length, truth: document.querySelectorAll('#truth tbody tr').length,
      error: document.querySelector('#error')?.textContent, progress: document.querySelector('#progress-panel')?.textContent,
    }));
    await page.screenshot({ path: join(ARTIFACTS, 'capture-failed.png'), fullPage: true });
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-session')]);
    await download.saveAs(join(ARTIFACTS, 'capture-failed-session.yaml'));
    throw new Error(`no converged live solve: ${JSON.stringify(why)} (${e.message})`);
  });
  await page.waitForFunction(() => !document.querySelector('#progress-panel'), null, { timeout: 60_000 });
  const errors = await page.$$eval('#truth tbody tr', (trs) => trs.map((t) => Number(t.dataset.errorMm)));
  console.log(`classroom calibration: ${n} samples, station errors ${errors.map((e) => e.toFixed(2)).join(', ')} mm`);
  if (!errors.every((e) => e < 5)) {
    // what the page had, for the one who reads the failure
    await page.screenshot({ path: join(ARTIFACTS, 'capture-off.png'), fullPage: true });
    const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-session')]);
    await download.saveAs(join(ARTIFACTS, 'capture-off-session.yaml'));
    const rows = await page.$$eval('#samples tbody tr', (trs) => trs.map((t) => t.textContent.replace(/\s+/g, ' ').trim()));
    console.log(`samples of the failed calibration:\n${rows.join('\n')}`);
  }
  assert.ok(errors.every((e) => e < 5), `every station within 5 mm: ${errors}`);
  assert.ok(await page.$('#suggestions li'), 'where to sample next');
  // the same places are ringed in the 3D view, and its caption says how many
  const suggested = await page.$$eval('#suggestions li', (li) => li.length);
  await page.waitForFunction((k) => document.querySelector('#view3d-caption')?.textContent
    .includes(`Rings marked next: ${k} place`), suggested, { timeout: 10_000 });
  await page.screenshot({ path: join(ARTIFACTS, 'capture.png'), fullPage: true });

  // Delete a sample, then undo it.
  const lastId = await page.$eval('#samples tbody tr:last-child', (tr) => tr.dataset.id);
  await page.click(`button[aria-label="Delete sample #${lastId}"]`);
  await page.waitForFunction((k) => Number(document.querySelector('#capture-panel').dataset.samples) === k - 1, n);
  await page.click('#undo');
  await page.waitForFunction((k) => Number(document.querySelector('#capture-panel').dataset.samples) === k, n);
  assert.equal(await page.$eval('#samples tbody tr:last-child', (tr) => tr.dataset.id), lastId, 'the same sample is back');

  // The drone has no geometry yet, and the page says what that means.
  await page.waitForSelector('#drone-health li[data-bs="0"]', { timeout: 15_000 });
  assert.match(await page.textContent('#drone-health'), /BS 1: received, but the Crazyflie has no geometry for it/);
  // Write, verify, persist: first what changes, then confirm.
  await page.waitForSelector('#write-geometry:not([disabled])');
  await page.click('#write-geometry');
  await page.waitForSelector('#write-plan');
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-geometry-valid="true"]').length >= 2);
  await page.waitForFunction(() => !document.querySelector('#drone-health'), null, { timeout: 15_000 });
  // Compared with what the drone holds now: the same, to the firmware's f32.
  await page.click('#compare-drone');
  await page.waitForSelector('#compare-table tbody tr');
  const deltas = await page.$$eval('#compare-table tbody tr', (trs) => trs.map((t) => [t.className, Number(t.children[1].textContent)]));
  assert.ok(deltas.length >= 2 && deltas.every(([c, mm]) => c === 'both' && mm < 0.1), JSON.stringify(deltas));
  assert.match(await page.textContent('#view3d-caption'), /Brown crosses: the Crazyflie's geometry/);
  await page.click('#compare-stop');
  assert.equal(await page.$('#compare-table'), null);
  // The 3D view draws the simulated drone where its fields put it.
  const at = await Promise.all(['#drone-x', '#drone-y', '#drone-z'].map((id) => page.inputValue(id)));
  const drone = (await page.textContent('#view3d-caption')).match(/The drone at \((-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\) m/);
  assert.ok(drone, await page.textContent('#view3d-caption'));
  assert.deepEqual(drone.slice(1).map(Number), at.map(Number), 'drawn where the drone is');
  // A station of the room knocked after the write: the page, still streaming on the geometry
  // the drone holds, says it may have moved (a sample a second, checked every five).
  await page.getByRole('button', { name: 'Knock BS 1' }).click();
  await page.waitForFunction(() => [...document.querySelectorAll('#drone-health li')]
    .some((li) => li.dataset.bs === '0' && /^BS 1 (\(or the station seen with it: two alone cannot tell which\) )?may have moved/.test(li.textContent)), null, { timeout: 30_000 });
  console.log(`knocked: ${await page.textContent('#drone-health')}`);

  // A disconnect during a capture refuses the sample with the reason, and loses nothing.
  await page.click('#take-xy-plane');
  await page.click('#disconnect');
  await page.waitForSelector('#capture-note[data-kind="refused"]', { timeout: 15_000 });
  assert.match(await page.textContent('#capture-note'), /link/i);
  assert.equal(await samples(page), n, 'nothing already captured is lost');

  // Reload: the same session comes back and solves to the same geometry.
  // x, y, z of every station to the millimetre (a cold solve after the reload, a warm one before)
  const positions = async () => page.$$eval('#result tbody tr', (trs) => trs.map((t) =>
    [...t.querySelectorAll('td')].slice(3, 6).map((td) => Number(td.textContent).toFixed(3)).join(' ')));
  const before = await positions();
  await page.waitForTimeout(800); // the autosave's quiet time
  await page.reload();
  await page.waitForFunction((k) => Number(document.querySelector('#capture-panel')?.dataset.samples) === k, n, { timeout: 30_000 });
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.converged === 'true', null, { timeout: 60_000 });
  assert.deepEqual(await positions(), before, 'the restored session solves to the same result');
  assert.ok(await page.$('#saved-list li.current'), 'listed as the open saved session');
  assert.deepEqual(problems, []);
  await context.close();
});

test('classroom: switching the Lighthouse system says what it erases, asks first, and the LH2 room goes dark in LH1 mode', { timeout: 300_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await connect(page);
  await page.waitForSelector('#seeing[data-count="2"]', { timeout: 30_000 });
  assert.match(await page.textContent('#system-type'), /Lighthouse 2/);
  const heard = () => page.$$eval('#bs-status li', (l) => l.length);

  // Asked first, with what it erases; saying no changes nothing.
  await page.getByRole('button', { name: /Switch to Lighthouse 1/ }).click();
  const dialog = page.getByRole('alertdialog', { name: 'Switch the Lighthouse system' });
  assert.match(await dialog.textContent(), /erases every base-station geometry and calibration in the Crazyflie's RAM/);
  await page.getByRole('button', { name: 'Keep the current system' }).click();
  assert.equal(await page.$('#system-switch-confirm'), null);
  assert.match(await page.textContent('#system-type'), /Lighthouse 2/);

  // Yes: the firmware applies it while the deck sees light; RAM is wiped,
  // and LH2 stations decode to nothing in LH1 mode.
  await page.getByRole('button', { name: /Switch to Lighthouse 1/ }).click();
  await page.getByRole('button', { name: /Switch to Lighthouse 1 .* and erase/ }).click();
  await page.waitForSelector('#system-switch-status[data-state="done"]', { timeout: 30_000 });
  assert.match(await page.textContent('#system-type'), /Lighthouse 1/);
  const records = await page.$$eval('#bs-table tbody tr', (trs) => trs.map((t) => [t.dataset.geometryValid, t.dataset.calibrationValid]));
  assert.ok(records.length > 0 && records.every(([g, c]) => g === 'false' && c === 'false'), JSON.stringify(records));
  await page.waitForFunction(() => document.querySelectorAll('#bs-status li').length === 0, null, { timeout: 15_000 });
  assert.match(await page.textContent('#capture-panel'), /Lighthouse 1/, 'the empty session follows the drone');

  // And back: the angles return.
  await page.getByRole('button', { name: /Switch to Lighthouse 2/ }).click();
  await page.getByRole('button', { name: /Switch to Lighthouse 2 .* and erase/ }).click();
  await page.waitForSelector('#system-switch-status[data-state="done"]', { timeout: 30_000 });
  await page.waitForFunction(() => document.querySelectorAll('#bs-status li').length > 0, null, { timeout: 15_000 });
  assert.ok(await heard() > 0);
  assert.deepEqual(problems, []);
  await context.close();
});

test('saved sessions: a damaged record is named and the rest still opens; a full disk says so and keeps the session in the page', { timeout: 300_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await connect(page);
  const saved = () => page.$$eval('#saved-list li', (l) => l.map((li) => ({ id: li.dataset.id, current: li.classList.contains('current') })));
  await moveTo(page, [0, 0, 0]);
  await take(page, '#take-origin');
  await page.waitForFunction(() => document.querySelectorAll('#saved-list li').length === 1, null, { timeout: 15_000 });
  await page.click('#new-session');
  await moveTo(page, [0.5, 0.5, 0]);
  await take(page, '#take-origin');
  await page.waitForFunction(() => document.querySelectorAll('#saved-list li').length === 2, null, { timeout: 15_000 });
  const older = (await saved()).find((s) => !s.current);
  assert.ok(older, JSON.stringify(await saved()));

  // Damage the older session's stored text, as a crash mid-write or a disk error would.
  await page.evaluate((id) => new Promise((ok, fail) => {
    const open = indexedDB.open('lhgeo-sessions');
    open.onerror = () => fail(open.error);
    open.onsuccess = () => {
      const tx = open.result.transaction('data', 'readwrite');
      tx.objectStore('data').put({ schema: 1, json: '{"samples": [ broken' }, id);
      tx.oncomplete = () => { open.result.close(); ok(); };
      tx.onerror = () => fail(tx.error);
    };
  }), older.id);
  await page.click(`#saved-list li[data-id="${older.id}"] button:text("Open")`);
  await page.waitForSelector('#storage-error');
  const damaged = await page.textContent('#storage-error');
  assert.match(damaged, new RegExp(`Saved session .${older.id}. is damaged and cannot be opened`), damaged);
  assert.match(damaged, /other saved sessions are not affected/);
  assert.equal(await samples(page), 1, 'the open session is untouched');
  assert.ok((await saved()).some((s) => s.current && s.id !== older.id));
  await page.click('#storage-error button');

  // A full disk: the next autosave fails, the page says so, the sample stays.
  await page.evaluate(() => {
    const orig = IDBObjectStore.prototype.put;
    window.__restorePut = () => { IDBObjectStore.prototype.put = orig; };
    IDBObjectStore.prototype.put = function (...args) {
      if (this.transaction.db.name === 'lhgeo-sessions') throw new DOMException('The quota has been exceeded.', 'QuotaExceededError');
      return orig.apply(this, args);
    };
  });
  await moveTo(page, [1, 0.5, 0]);
  await take(page, '#take-space');
  await page.waitForSelector('#storage-error', { timeout: 15_000 });
  assert.match(await page.textContent('#storage-error'), /Browser storage is full: session .* could not be saved\. It is still open in this page/);
  assert.equal(await samples(page), 2, 'the new sample is kept in the page');
  await page.evaluate(() => window.__restorePut());
  assert.deepEqual(problems, []);
  await context.close();
});

test('classroom: what the user types in a number field stays there while the stream redraws the page, and moves the drone', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await connect(page);
  // the stream is on: the page renders again with each batch of angles (every 100 ms)
  await page.waitForSelector('#seeing[data-count="2"]', { timeout: 10_000 });
  for (const [field, typed] of [['#drone-x', '1.3'], ['#x-distance', '1.25']]) {
    await page.fill(field, typed); // typing: input events, no change yet
    await page.waitForTimeout(600);
    assert.equal(await page.inputValue(field), typed, `${field} keeps what is typed through the redraws`);
    await page.press(field, 'Tab'); // leaving the field commits it
    assert.equal(await page.inputValue(field), typed, `${field} shows the committed value`);
  }
  await page.waitForSelector('#classroom-drone[data-at="1.30,0.00,0.00"]', { timeout: 10_000 });
  // the up arrow in a field steps that field (x), not the drone's y as it does on the panel
  await page.focus('#drone-x');
  await page.keyboard.press('ArrowUp');
  await page.waitForSelector('#classroom-drone[data-at="1.40,0.00,0.00"]', { timeout: 10_000 });
  await page.focus('#classroom-drone');
  await page.keyboard.press('ArrowUp');
  await page.waitForSelector('#classroom-drone[data-at="1.40,0.10,0.00"]', { timeout: 10_000 });
  // the distance is the session's: it is in the downloaded cflib YAML's x-axis… and in the field after a redraw
  await page.waitForTimeout(300);
  assert.equal(await page.inputValue('#x-distance'), '1.25');
  assert.deepEqual(problems, []);
  await context.close();
});

test('classroom: the guided tour walks through a whole capture by itself, step by step, to a solution near the room\'s truth', { timeout: 300_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.waitForSelector('#classroom-drone');
  // every refusal the tour meets, for the message of a failed count
  await page.evaluate(() => {
    window.refusals = [];
    new MutationObserver(() => {
      const n = document.querySelector('#capture-note');
      const last = window.refusals[window.refusals.length - 1];
      if (n && n.dataset.kind !== 'added' && n.textContent !== last) window.refusals.push(n.textContent);
    }).observe(document.body, { subtree: true, childList: true, characterData: true, attributes: true });
  });
  await page.getByRole('button', { name: 'Guided tour' }).click();
  await page.waitForFunction(() => /Tour, stop 1 of \d+ \(origin\)/.test(document.querySelector('#tour')?.textContent ?? ''));
  // the stops spread with the room (src/tour.rs): as many as it says
  const planned = Number((await page.textContent('#tour')).match(/stop 1 of (\d+)/)[1]);
  await page.waitForFunction(() => /Tour, stop 2 of \d+ \(x-axis\): The x-axis/.test(document.querySelector('#tour')?.textContent ?? ''), null, { timeout: 30_000 });
  assert.equal(await page.inputValue('#drone-x'), '1', 'the drone went where the stop says');
  await page.waitForSelector('#tour[data-done="true"]', { timeout: 240_000 });
  const stops = await samples(page);
  assert.equal(stops, planned, `every stop took its sample; refused: ${JSON.stringify(await page.evaluate(() => window.refusals))}`);
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.converged === 'true'
    && document.querySelectorAll('#truth tbody tr').length >= 2, null, { timeout: 60_000 });
  const errors = await page.$$eval('#truth tbody tr', (trs) => trs.map((t) => Number(t.dataset.errorMm)));
  console.log(`guided tour: ${stops} samples, station errors against the room's truth ${errors.map((e) => e.toFixed(1)).join(' / ')} mm`);
  assert.ok(errors.every((e) => e < 5), JSON.stringify(errors));
  await page.screenshot({ path: join(ARTIFACTS, 'tour.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('classroom: dragging the drone in the 3D view moves it over the floor, shift-drag changes its height, and its fields follow', { timeout: 240_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#demo', fakeUsb: false });
  await page.click('#demo');
  await page.waitForSelector('#result', { timeout: 90_000 });
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.waitForSelector('#classroom-drone');
  const fields = ['x (m)', 'y (m)', 'z (m)'].map((name) => page.getByLabel(name, { exact: true }));
  for (const [f, v] of fields.map((f, i) => [f, [0, 0, 1][i]])) {
    await f.fill(String(v));
    await f.dispatchEvent('change');
  }
  const canvas = page.getByRole('img', { name: /^3D view:/ });
  const at = async () => Promise.all(fields.map(async (f) => Number(await f.inputValue())));
  const drawn = async () => {
    const [x, y] = await Promise.all(['data-drone-x', 'data-drone-y'].map((a) => canvas.getAttribute(a)));
    const b = await canvas.boundingBox();
    // the canvas' 1 px border: offsetX is from inside it
    return { x: Number(x), y: Number(y), pageX: b.x + 1 + Number(x), pageY: b.y + 1 + Number(y) };
  };
  const captioned = async () => (await page.textContent('#view3d-caption'))
    .match(/The drone at \((-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\) m/).slice(1).map(Number);
  const close = (a, b, tol) => a.every((v, i) => Math.abs(v - b[i]) <= tol);
  await page.waitForFunction(() => document.querySelector('#view3d')?.dataset.droneX);
  assert.match(await page.textContent('.view3d .hint'), /drag it to move it over the floor, shift-drag it to change its height/);
  // the canvas' accessible description includes the hint
  assert.match(await canvas.getAttribute('aria-describedby'), /\bview3d-hint\b/);

  // From above (+x right, +y up on screen): a drag right and up moves it to +x, +y at the same height.
  await page.getByRole('button', { name: 'Top', exact: true }).click();
  await page.waitForFunction(() => document.querySelector('.view3d-tools [aria-pressed="true"]')?.textContent === 'Top');
  let from = await drawn();
  await page.mouse.move(from.pageX, from.pageY);
  await page.mouse.down();
  await page.mouse.move(from.pageX + 80, from.pageY - 40, { steps: 8 });
  await page.mouse.up();
  await page.waitForFunction(() => Number(document.querySelector('#drone-x').value) > 0.05);
  let now = await at();
  console.log(`dragged 80 px right, 40 px up from above: the drone's fields now ${now.join(', ')}`);
  assert.ok(now[0] > 0.05 && now[1] > 0.02 && now[1] < now[0], `to +x and less +y: ${now}`);
  assert.equal(now[2], 1, 'the same height');
  assert.ok(close(await captioned(), now, 0.005), 'the caption says where the fields put it');
  let to = await drawn();
  assert.ok(Math.abs(to.x - from.x - 80) < 2 && Math.abs(to.y - from.y + 40) < 2, `drawn under the pointer: ${JSON.stringify([from, to])}`);

  // From the front (+x right, +z up): shift-drag up raises it, x and y stay.
  await page.getByRole('button', { name: 'Front', exact: true }).click();
  await page.waitForFunction(() => document.querySelector('.view3d-tools [aria-pressed="true"]')?.textContent === 'Front');
  const before = await at();
  from = await drawn();
  await page.mouse.move(from.pageX, from.pageY);
  await page.keyboard.down('Shift');
  await page.mouse.down();
  await page.mouse.move(from.pageX, from.pageY - 50, { steps: 5 });
  await page.mouse.up();
  await page.keyboard.up('Shift');
  await page.waitForFunction(() => Number(document.querySelector('#drone-z').value) > 1.05);
  now = await at();
  console.log(`shift-dragged 50 px up from the front: ${now.join(', ')}`);
  assert.deepEqual(now.slice(0, 2), before.slice(0, 2), 'x and y stay');
  assert.ok(close(await captioned(), now, 0.005));
  to = await drawn();
  assert.ok(Math.abs(to.y - from.y + 50) < 2 && Math.abs(to.x - from.x) < 1, `drawn under the pointer: ${JSON.stringify([from, to])}`);

  // Pressed beside the drone, a drag turns the view as before and leaves the drone where it is.
  await page.mouse.move(from.pageX + 60, from.pageY + 60);
  await page.mouse.down();
  await page.mouse.move(from.pageX + 120, from.pageY + 80, { steps: 5 });
  await page.mouse.up();
  assert.deepEqual(await at(), now, 'the drone stays');
  assert.equal(await page.getAttribute('.view3d-tools button:has-text("Front")', 'aria-pressed'), 'false', 'the view turned');
  await canvas.screenshot({ path: join(ARTIFACTS, 'drone-drag.png') });
  assert.deepEqual(problems, []);
  await context.close();
});
