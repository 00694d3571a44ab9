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
  // The worker warms up while the page is idle (src/warmup.rs); a user's
  // first click comes later than a test's, so the first solve is timed after it.
  const warmMsAttr = await page.waitForSelector('#open-panel[data-solver-warm-ms]', { timeout: 60_000 })
    .then((e) => e.getAttribute('data-solver-warm-ms'));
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
  // The worker's first solve against repeats of the same file in the same
  // worker (V8 runs wasm on baseline code until it tiers a function up; the
  // worker warms up on a small synthetic session file while idle, here in
  // `warmMsAttr` ms from its start). Printed, not asserted: the ratio is load-dependent.
  const repeats = [];
  for (let k = 0; k < 5; k++) {
    const job = await result.getAttribute('data-job');
    await page.click('#demo');
    await page.waitForFunction((j) => { const r = document.querySelector('#result'); return r && r.dataset.job !== j; }, job, { timeout: 60_000 });
    repeats.push(Number((await page.$eval('#result p.counts', (p) => p.textContent)).match(/(\d+) ms in the solver worker/)?.[1]));
  }
  const warmMs = Math.min(...repeats);
  // the repeats themselves spread with the machine's load: the median says more than the best
  const medianMs = [...repeats].sort((x, y) => x - y)[2];
  console.log(`demo in the worker: first solve ${workerMs} ms (after the worker's warm-up, which ended ${warmMsAttr} ms after it started), `
    + `repeats ${repeats.join(' / ')} ms: first = ${(workerMs / warmMs).toFixed(2)}× the best repeat, `
    + `${(workerMs / medianMs).toFixed(2)}× the median (goal ≤ 1.5×)`);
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
  // Compared with a file: the geometry just downloaded is the same to its printed digits;
  // a file that is not a system config is named and changes nothing.
  await page.setInputFiles('#compare-file', { name: 'saved.yaml', mimeType: 'text/yaml', buffer: Buffer.from(yaml) });
  await page.waitForSelector('#compare-table tbody tr');
  const deltas = await page.$$eval('#compare-table tbody tr', (trs) => trs.map((t) => [t.className, Number(t.children[1].textContent)]));
  assert.equal(deltas.length, rows);
  assert.ok(deltas.every(([c, mm]) => c === 'both' && mm < 0.01), JSON.stringify(deltas));
  assert.match(await page.textContent('#compare-summary'), /against saved\.yaml: Largest position change: 0\.0 mm/);
  await page.setInputFiles('#compare-file', { name: 'notes.txt', mimeType: 'text/plain', buffer: Buffer.from('hello') });
  await page.waitForFunction(() => /notes\.txt: /.test(document.body.textContent));
  assert.match(await page.textContent('#compare-summary'), /saved\.yaml/, 'the comparison stays');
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
  // Both side by side; the user picks the other: it is drawn, downloaded (and written) now.
  assert.equal(await page.getByRole('radio', { name: /Candidate 1 \(the solver's pick\)/ }).isChecked(), true);
  assert.match(await page.textContent('#view3d-caption'), /Dashed: the other candidate geometry/);
  await page.getByRole('radio', { name: /Candidate 2/ }).check();
  await page.waitForSelector('#candidates[data-picked="2"]');
  const picked = await save('#download-geometry');
  assert.equal(picked.yaml, other.yaml, 'the picked candidate is the geometry now');
  assert.equal((await save('#download-alternative')).yaml, best.yaml, 'and the solver\'s pick is the other one');
  await page.screenshot({ path: join(ARTIFACTS, 'single-station.png'), fullPage: true });
  await page.getByRole('radio', { name: /Candidate 1/ }).check();
  await page.waitForSelector('#candidates[data-picked="1"]');
  assert.equal((await save('#download-geometry')).yaml, best.yaml);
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

// A stream log of `lines` angle packets (8 stations at 50 Hz each), with
// reference marks at its start and space marks over the rest.
function bigStreamLog(lines) {
  const out = ['{"format":"lhgeo-stream-log","version":1,"system_type":2}'];
  for (let i = 0; i < lines; i++) {
    const t = (i * 0.0025).toFixed(4), a = (0.01 * (i % 97)).toFixed(4);
    out.push(`{"kind":"angles","t":${t},"type":10,"bs":${i % 8},"h":[${a},${a},${a},${a}],"v":[0.1,0.1,0.1,0.1]}`);
  }
  out.push('{"kind":"sample","role":"origin","start":0,"end":1}');
  out.push(`{"kind":"sample","role":"space","start":1,"end":${(lines * 0.0025).toFixed(1)}}`);
  return Buffer.from(out.join('\n') + '\n');
}

test('Cancel lands while a large stream log is being read: the job stops, the previous result stays', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.click('#demo');
  await page.waitForSelector('#result');
  const before = await page.$eval('#result h2', (h) => h.textContent);
  const log = bigStreamLog(250_000);
  await page.setInputFiles('#file-input', { name: 'long-walk.jsonl', mimeType: 'application/jsonl', buffer: log });
  await page.waitForFunction(() => /Reading file/.test(document.querySelector('#progress-panel')?.textContent ?? ''), null, { timeout: 60_000 });
  const fraction = Number(await page.getAttribute('#progress', 'value'));
  const t0 = Date.now();
  await page.getByRole('button', { name: 'Cancel' }).click();
  await page.waitForSelector('#cancelled', { timeout: 30_000 });
  const ms = Date.now() - t0;
  console.log(`cancel while reading a ${(log.length / 1e6).toFixed(0)} MB stream log: cancelled ${ms} ms after the click, at ${(fraction * 100).toFixed(0)} % read`);
  assert.ok(fraction < 1, 'cancelled before the read was done');
  assert.equal(await page.$eval('#result h2', (h) => h.textContent), before, 'the previous result stays');
  // and the worker still works
  const job = await page.getAttribute('#result', 'data-job');
  await page.click('#demo');
  await page.waitForFunction((j) => document.querySelector('#result')?.dataset.job !== j, job, { timeout: 60_000 });
  assert.equal(await page.$eval('#result h2', (h) => h.textContent), before);
  assert.deepEqual(problems, []);
  await context.close();
});
