// End-to-end: the release build in Debian's headless Chromium (set-up and
// environment variables: harness.mjs).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFile } from 'node:fs/promises';
import { join } from 'node:path';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

useBrowser();

const openPage = () => openApp({ readySelector: '#demo', viewport: { width: 1100, height: 800 }, acceptDownloads: true });

// Largest gap between 10 ms timer ticks on the main thread, from now on.
// Also keeps, apart, the largest gap that ended before #result appeared
// (`__maxGapBefore`): what the page did while the solve ran, not while it
// drew the result.
const startStallMonitor = (page) => page.evaluate(() => {
  window.__maxGap = 0; window.__maxGapBefore = 0; let last = performance.now();
  window.__gapTimer = setInterval(() => {
    const t = performance.now();
    window.__maxGap = Math.max(window.__maxGap, t - last);
    if (!document.querySelector('#result')) window.__maxGapBefore = Math.max(window.__maxGapBefore, t - last);
    last = t;
  }, 10);
});

test('the demo solves in the worker with progress, and the page stays responsive', { timeout: 120_000 }, async () => {
  const { context, page, problems, workers } = await openPage();
  await startStallMonitor(page);
  await page.click('#demo');
  const result = await page.waitForSelector('#result', { timeout: 90_000 });
  assert.equal(await result.getAttribute('data-in-worker'), 'true', 'the job must run in the worker');
  assert.ok(workers.some((u) => u.startsWith('blob:http://127.0.0.1')), `a blob: worker was created: ${workers}`);
  const updates = Number(await result.getAttribute('data-progress-updates'));
  assert.ok(updates >= 1, `progress events reached the page (${updates})`);
  const rows = await page.$$eval('#result tbody tr', (trs) => trs.length);
  assert.ok(rows >= 2, `a row per base station (${rows})`);
  assert.equal(rows, Number(await result.getAttribute('data-base-stations')));
  assert.equal(await result.getAttribute('data-usable'), 'true', await page.textContent('#verdict'));
  assert.match(await page.textContent('#verdict'), /^Fit to fly on \(position σ ≤ 10 mm per station/);
  const maxGap = await page.evaluate(() => window.__maxGap);
  // Control: the same solve on the main thread blocks it for its whole duration.
  const controlMs = await page.evaluate(async () => {
    const bytes = new Uint8Array(await (await fetch('demo/session.yaml')).arrayBuffer());
    return window.wasmBindings.solve_on_main_thread(bytes);
  });
  const workerMs = Number((await page.$eval('#result p.counts', (p) => p.textContent)).match(/(\d+) ms in the solver worker/)?.[1]);
  console.log(`demo: ${workerMs} ms in the worker, ${controlMs.toFixed(0)} ms on the main thread (control), largest main-thread gap ${maxGap.toFixed(0)} ms, ${updates} progress events`);
  // wasm side of the wasm/native ratio (native: cargo bench -p lhgeo-app --bench job)
  const runs = await page.evaluate(async () => {
    const bytes = new Uint8Array(await (await fetch('demo/session.yaml')).arrayBuffer());
    return Array.from(window.wasmBindings.time_jobs(bytes, 10));
  });
  assert.equal(runs.length, 10);
  const sorted = [...runs].sort((a, b) => a - b);
  console.log(`demo job in wasm (main thread): 10 runs, first ${runs[0].toFixed(1)} ms, best ${sorted[0].toFixed(1)} ms, median ${sorted[5].toFixed(1)} ms`);
  // The solve itself must not block the page; drawing the result (table,
  // views) is a separate cost, printed above as the overall largest gap.
  const solveGap = await page.evaluate(() => window.__maxGapBefore);
  console.log(`demo: largest main-thread gap while the worker solved ${solveGap.toFixed(0)} ms`);
  assert.ok(solveGap < 250 || solveGap < controlMs / 2,
    `main thread stalled ${solveGap.toFixed(0)} ms during the worker solve (the same solve on the main thread: ${controlMs.toFixed(0)} ms)`);
  assert.equal(await result.getAttribute('data-converged'), 'true');
  const drawn = await page.$$eval('#topview g.bs', (g) => g.length);
  assert.equal(drawn, rows, 'every base station is in the top view');
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#download-geometry')]);
  const yaml = await readFile(await download.path(), 'utf8');
  assert.match(yaml, /^type: lighthouse_system_configuration$/m, 'the download is a cfclient system config');
  assert.match(yaml, /^version: '1'$/m);
  await page.screenshot({ path: join(ARTIFACTS, 'demo.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('a broken file shows a clear message and keeps the previous result', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.click('#demo');
  await page.waitForSelector('#result');
  const before = await page.$eval('#result h2', (h) => h.textContent);
  await page.setInputFiles('#file-input', { name: 'broken.yaml', mimeType: 'text/yaml', buffer: Buffer.from('\u0000\u0001 not a session {{{') });
  const banner = await page.waitForSelector('#error');
  const text = await banner.textContent();
  assert.match(text, /broken\.yaml/, `the message names the file: ${text}`);
  assert.equal(await page.$eval('#result h2', (h) => h.textContent), before, 'the previous result is still shown');
  await page.screenshot({ path: join(ARTIFACTS, 'broken-file.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('a solver worker that dies is replaced: the page says so, keeps its result and solves again', { timeout: 120_000 }, async () => {
  const { context, page, problems, workers } = await openPage();
  await page.click('#demo');
  await page.waitForSelector('#result');
  const before = await page.$eval('#result h2', (h) => h.textContent);
  // The e2e build's worker panics on this file name (src/testing), as a bug would.
  await page.setInputFiles('#file-input', { name: 'lhgeo-e2e-panic.yaml', mimeType: 'text/yaml', buffer: Buffer.from('x') });
  const text = await (await page.waitForSelector('#error', { timeout: 30_000 })).textContent();
  assert.match(text, /internal error while working on lhgeo-e2e-panic\.yaml/, text);
  assert.match(text, /A new solver was started/, text);
  assert.equal(await page.$eval('#result h2', (h) => h.textContent), before, 'the previous result is still shown');
  assert.equal(await page.$('#progress-panel'), null, 'nothing is left running');
  // The new worker takes the next job.
  await page.getByRole('button', { name: 'Dismiss' }).first().click();
  await page.click('#demo');
  await page.waitForFunction(() => document.querySelector('#result')?.dataset.inWorker === 'true' && !document.querySelector('#progress-panel'),
    null, { timeout: 90_000 });
  assert.equal(await page.$('#error'), null);
  assert.ok(workers.length >= 2, `a second worker was started: ${workers.length}`);
  // The panic's own report (the worker logs it) is expected; nothing else.
  assert.deepEqual(problems.filter((p) => !/lhgeo-e2e-panic|unreachable|RuntimeError/.test(p)), []);
  assert.equal(problems.filter((p) => /panicked/.test(p)).length, 1, `one panic, reported once: ${problems.join('\n')}`);
  await context.close();
});

test('a one-station session shows the more plausible geometry and offers the other candidate', { timeout: 120_000 }, async () => {
  // tests/e2e/fixtures/single-station.yaml: lhgeo simulate --single-station (scripts/make-demo)
  const { context, page, problems } = await openPage();
  const fixture = await readFile(new URL('./fixtures/single-station.yaml', import.meta.url));
  await page.setInputFiles('#file-input', { name: 'single-station.yaml', mimeType: 'text/yaml', buffer: fixture });
  const result = await page.waitForSelector('#result', { timeout: 60_000 });
  assert.equal(await result.getAttribute('data-base-stations'), '1');
  assert.match(await page.$eval('#result h2', (h) => h.textContent), /one base station: no refinement/);
  // the geometry rests on the origin, x-axis and xy-plane samples
  assert.match(await page.$eval('#result p.counts', (p) => p.textContent), /^3 samples used/);
  // a guess is not fit to fly on, and the page says why
  assert.equal(await result.getAttribute('data-usable'), 'false');
  assert.match(await page.textContent('#verdict'), /Not fit to fly on yet[\s\S]*one station cannot resolve the mirror ambiguity/);
  const notes = await page.$eval('#result td.notes', (td) => td.textContent);
  assert.match(notes, /two candidate geometries/, `the note explains the choice: ${notes}`);
  assert.match(notes, /the other one is [\d.]+ mm away/, notes);
  const save = async (selector) => {
    const [download] = await Promise.all([page.waitForEvent('download'), page.click(selector)]);
    return { name: download.suggestedFilename(), yaml: await readFile(await download.path(), 'utf8') };
  };
  const best = await save('#download-geometry');
  const other = await save('#download-alternative');
  assert.equal(best.name, 'single-station-geometry.yaml');
  assert.equal(other.name, 'single-station-geometry-candidate-2.yaml');
  for (const d of [best, other]) assert.match(d.yaml, /^type: lighthouse_system_configuration$/m, d.name);
  assert.notEqual(best.yaml, other.yaml, 'the two candidates are different geometries');
  await page.screenshot({ path: join(ARTIFACTS, 'single-station.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('the Simulated Crazyflie button connects in the page: TOC, angle stream, geometry table', { timeout: 90_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.waitForSelector('#bs-table tbody tr');
  assert.match(await page.textContent('#link-status'), /Connected via Simulated Crazyflie/);
  const rows = await page.$$eval('#bs-table tbody tr', (trs) => trs.map((t) => t.dataset.calibrationValid));
  assert.ok(rows.length >= 2, `a row per base-station slot (${rows})`);
  await startStallMonitor(page);
  await page.click('#angle-stream');
  await page.waitForFunction(() => document.querySelectorAll('#bs-status li').length >= 2, null, { timeout: 20_000 });
  const maxGap = await page.evaluate(() => window.__maxGap);
  assert.ok(maxGap < 250, `main thread stalled ${maxGap.toFixed(0)} ms while streaming`);
  await page.click('#angle-stream');
  await page.waitForSelector('#bs-status', { state: 'detached' });
  // No USB device was touched (the panel only asked getDevices() for a reconnect candidate).
  assert.deepEqual(await page.evaluate(() => window.__usbLog.filter((e) => e.op !== 'getDevices')), []);
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]');
  // Reconnecting to the same firmware serves the TOCs from localStorage.
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  assert.equal(await page.getAttribute('#toc-progress', 'data-cached'), 'true');
  await page.click('#disconnect');
  await page.waitForSelector('#link-status[data-state="idle"]');
  assert.deepEqual(problems, []);
  await context.close();
});
