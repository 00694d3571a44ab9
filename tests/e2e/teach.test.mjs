// End-to-end: teaching mode on the demo (src/ui/teach.rs, src/teach.rs) in
// headless Chromium: the solve replayed step by step, the 3D view drawing
// each step, forward and back by keyboard and mouse (set-up: harness.mjs).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { join } from 'node:path';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

useBrowser();

const view = (page) => page.getByRole('img', { name: /^3D view:/ });
const stationCount = async (page) => Number((await view(page).getAttribute('aria-label')).match(/^3D view: (\d+) base station/)?.[1]);
const step = (page) => page.locator('#teach-step');
const kind = (page) => step(page).getAttribute('data-kind');
const frames = (page) => page.$eval('#view3d', (c) => Number(c.dataset.frames ?? 0));

/** Clicks `name` and waits until the step (and the picture) changed. */
async function go(page, name) {
  const before = [await step(page).textContent(), await frames(page)];
  await page.getByRole('button', { name }).click();
  await page.waitForFunction(([text, n]) => {
    const s = document.querySelector('#teach-step');
    return s && s.textContent !== text && Number(document.querySelector('#view3d')?.dataset.frames ?? 0) > n;
  }, before);
}

test('teaching mode replays the demo solve: mirror, chain, every iteration, alignment', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#demo', viewport: { width: 1100, height: 1000 } });
  await page.click('#demo');
  const result = await page.waitForSelector('#result', { timeout: 90_000 });
  const n = Number(await result.getAttribute('data-base-stations'));
  await view(page).waitFor({ state: 'visible' });
  assert.equal(await stationCount(page), n);

  // the controls sit above the result and its 3D view, which they drive
  const above = await page.evaluate(() => Boolean(document.querySelector('#teach')
    .compareDocumentPosition(document.querySelector('#result')) & Node.DOCUMENT_POSITION_FOLLOWING));
  assert.ok(above, 'the teaching panel comes before the result');
  await page.getByRole('button', { name: 'Step through the solve' }).click();
  await step(page).waitFor({ timeout: 60_000 });
  assert.equal(await kind(page), 'mirror');
  const mirror = await step(page).textContent();
  assert.match(mirror, /mirror images/);
  assert.match(mirror, /BS \d+: kept pose fits to [\d.]+ mrad, the mirror to [\d.]+ mrad/);
  const total = Number((await page.textContent('#teach-count')).match(/of (\d+)/)[1]);
  assert.ok(total >= n + 4, `mirror, ${n} chain steps, iterations, alignment: ${total}`);
  assert.ok(await page.getByRole('button', { name: '◀ Back' }).isDisabled(), 'nothing before the first step');
  await page.waitForFunction(() => Number(document.querySelector('#view3d')?.dataset.frames ?? 0) >= 1);
  await page.screenshot({ path: join(ARTIFACTS, 'teach-mirror.png'), fullPage: true });

  // chaining: the view shows the stations one by one
  for (let k = 1; k <= n; k++) {
    await go(page, 'Forward ▶');
    assert.equal(await kind(page), 'chain');
    assert.equal(await stationCount(page), k, `chain step ${k} shows ${k} station(s)`);
  }
  // the refinement, then the alignment at the end
  await go(page, 'Forward ▶');
  assert.equal(await kind(page), 'iteration');
  assert.match(await step(page).textContent(), /Levenberg–Marquardt starts from the chained estimate: cost [\d.]+e/);
  assert.equal(await stationCount(page), n);
  await go(page, 'Forward ▶');
  assert.match(await step(page).textContent(), /Iteration 1: cost [\d.e+-]+ \([+-][\d.]+ %\), damping λ = [\d.e+-]+/);
  await page.screenshot({ path: join(ARTIFACTS, 'teach-iteration.png'), fullPage: true });
  // back by keyboard
  await page.getByRole('button', { name: '◀ Back' }).focus();
  const iterationOne = await step(page).textContent();
  await page.keyboard.press('Enter');
  await page.waitForFunction((t) => document.querySelector('#teach-step')?.textContent !== t, iterationOne);
  assert.match(await step(page).textContent(), /starts from the chained estimate/);
  while (!(await page.getByRole('button', { name: 'Forward ▶' }).isDisabled())) await go(page, 'Forward ▶');
  assert.equal(await kind(page), 'alignment');
  assert.match(await step(page).textContent(), /turns it by [\d.]+°, moves it by [\d.]+ m and scales it by [\d.]+/);
  assert.equal(await page.textContent('#teach-count'), `Step ${total} of ${total}`);
  await page.screenshot({ path: join(ARTIFACTS, 'teach-alignment.png'), fullPage: true });

  await page.getByRole('button', { name: 'Leave teaching mode' }).click();
  await page.getByRole('button', { name: 'Step through the solve' }).waitFor();
  assert.equal(await stationCount(page), n, 'the result as it is again');
  assert.deepEqual(problems, [], 'no page errors or console errors');
  await context.close();
});
