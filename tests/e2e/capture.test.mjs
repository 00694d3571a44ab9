// End-to-end: a whole live calibration in classroom mode — the in-page
// simulated Crazyflie in a simulated room, no USB at all — driven as a user
// would: connect, stream, move the drone, capture origin, x-axis, two floor
// samples and space samples (button, keyboard, gesture, continuous), the
// live re-solve against the room's truth, delete + undo, reload restores the
// session, write + verify + persist, and a disconnect during a capture.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

useBrowser();

const samples = (page) => page.$eval('#capture-panel', (p) => Number(p.dataset.samples));

// Puts the simulated drone at (x, y, z) and waits until both stations see it there.
async function moveTo(page, [x, y, z]) {
  for (const [id, v] of [['#drone-x', x], ['#drone-y', y], ['#drone-z', z]]) {
    await page.fill(id, String(v));
    await page.dispatchEvent(id, 'change');
  }
  // The space buffer's newest window must be from the new pose, and packets
  // the simulator made before the move (still queued behind a loaded page:
  // one run took the x-axis sample at the origin after 450 ms) must be read.
  await page.waitForTimeout(1000);
  await page.waitForSelector('#seeing[data-count="2"]', { timeout: 10_000 });
}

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

  // Write, verify, persist: first what changes, then confirm.
  await page.waitForSelector('#write-geometry:not([disabled])');
  await page.click('#write-geometry');
  await page.waitForSelector('#write-plan');
  await page.click('#write-confirm');
  await page.waitForSelector('#write-status[data-state="persisted"]', { timeout: 60_000 });
  await page.waitForFunction(() => document.querySelectorAll('#bs-table tr[data-geometry-valid="true"]').length >= 2);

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
