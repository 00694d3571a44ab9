// End-to-end benchmark: the page's main thread while the simulated
// Crazyflie streams from a 16-station classroom room and the worker solves
// (the demo, three times, each result drawn: table, plots, 3D view), against
// a control run of the same length that only streams. Printed, not bounded
// (timings depend on the machine and its load): the longest gap between
// 10 ms timer ticks (what a user feels as a stall) and the long tasks the
// browser reports (> 50 ms). Set-up and environment variables: harness.mjs.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { moveTo, openApp, useBrowser } from './harness.mjs';

useBrowser();

// Starts a gap monitor and a long-task observer; the returned function stops
// them and gives { gapMs, longTasks, longestTaskMs, ticks }.
async function monitor(page) {
  await page.evaluate(() => {
    const m = { gap: 0, ticks: 0, long: [] };
    let last = performance.now();
    m.timer = setInterval(() => {
      const t = performance.now();
      m.gap = Math.max(m.gap, t - last);
      m.ticks += 1;
      last = t;
    }, 10);
    m.observer = new PerformanceObserver((l) => { for (const e of l.getEntries()) m.long.push(e.duration); });
    m.observer.observe({ type: 'longtask' });
    window.__monitor = m;
  });
  return () => page.evaluate(() => {
    const m = window.__monitor;
    clearInterval(m.timer);
    m.observer.disconnect();
    return { gapMs: m.gap, longTasks: m.long.length, longestTaskMs: Math.max(0, ...m.long), ticks: m.ticks };
  });
}

test('main thread while streaming 16 stations and solving, against streaming alone', { timeout: 300_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await page.selectOption('#sim-stations', '16');
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.click('#capture-stream');
  await page.waitForSelector('#classroom-drone');
  // in the middle of the room, at a height where several stations are seen
  await moveTo(page, [0.5, 0.5, 1.0], null);

  // control: streaming only
  let stop = await monitor(page);
  const t0 = Date.now();
  await page.waitForTimeout(6000);
  const control = await stop();
  const controlS = (Date.now() - t0) / 1000;

  // streaming and solving: the demo three times, each result drawn
  stop = await monitor(page);
  const t1 = Date.now();
  for (let k = 0; k < 3; k++) {
    const job = await page.$eval('#result', (r) => r.dataset.job).catch(() => null);
    await page.click('#demo');
    await page.waitForFunction((j) => {
      const r = document.querySelector('#result');
      return r && r.dataset.job !== j && !document.querySelector('#progress-panel');
    }, job, { timeout: 90_000 });
  }
  await page.waitForTimeout(500);
  const busy = await stop();
  const busyS = (Date.now() - t1) / 1000;
  assert.ok(control.ticks > 100 && busy.ticks > 50, `the monitors ran (${control.ticks}, ${busy.ticks} ticks)`);
  assert.equal(await page.getAttribute('#result', 'data-converged'), 'true', 'the demo solved while streaming');
  assert.ok(await page.$('#seeing:not([data-count="0"])'), 'still streaming');
  console.log(`main thread, 16-station classroom streaming: control (stream only, ${controlS.toFixed(1)} s) longest gap `
    + `${control.gapMs.toFixed(0)} ms, ${control.longTasks} long tasks (longest ${control.longestTaskMs.toFixed(0)} ms); `
    + `streaming + 3 demo solves drawn (${busyS.toFixed(1)} s) longest gap ${busy.gapMs.toFixed(0)} ms, `
    + `${busy.longTasks} long tasks (longest ${busy.longestTaskMs.toFixed(0)} ms): `
    + `${(busy.gapMs / Math.max(control.gapMs, 1)).toFixed(1)}× the control's longest gap (goal: longest task ≤ 50 ms)`);
  assert.deepEqual(problems, []);
  await context.close();
});
