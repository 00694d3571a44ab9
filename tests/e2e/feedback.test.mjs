// End-to-end: the page's own feedback for each capture, in classroom mode
// (the in-page simulated Crazyflie): a high tone when a sample is taken, a
// low one when it is refused, none while the Sound box is unchecked. The
// tones are read from the page's Web Audio oscillators (wrapped before the
// page loads), so the test needs no sound device.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { moveTo, openApp, useBrowser } from './harness.mjs';

useBrowser();

const samples = (page) => page.$eval('#capture-panel', (p) => Number(p.dataset.samples));
const tones = (page) => page.evaluate(() => window.__tones.slice());

async function take(page, button) {
  const before = await samples(page);
  await page.click(button);
  await page.waitForFunction((n) => Number(document.querySelector('#capture-panel').dataset.samples) > n, before, { timeout: 15_000 });
}

test('each capture sounds in the page: high when taken, low when refused, silent with Sound off', { timeout: 180_000 }, async () => {
  const { context, page, problems } = await openApp({ readySelector: '#connect-sim', fakeUsb: false });
  await page.evaluate(() => {
    window.__tones = [];
    const start = OscillatorNode.prototype.start;
    OscillatorNode.prototype.start = function (...a) {
      window.__tones.push({ hz: this.frequency.value, state: this.context.state });
      return start.apply(this, a);
    };
  });
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  await page.click('#capture-stream');
  await page.waitForSelector('#classroom-drone');
  const sound = page.getByLabel(/^Sound:/);
  assert.ok(await sound.isChecked(), 'on by default');

  await moveTo(page, [0, 0, 0]);
  await take(page, '#take-origin');
  await page.waitForFunction(() => window.__tones.length === 1, null, { timeout: 5_000 });
  assert.equal((await tones(page))[0].hz, 880, 'a sample taken: the high tone');

  await sound.uncheck();
  await moveTo(page, [1, 0, 0]);
  await take(page, '#take-x-axis');
  await page.waitForTimeout(500);
  assert.equal((await tones(page)).length, 1, 'no tone with Sound off');

  await sound.check();
  await page.click('#take-xy-plane');
  await page.click('#disconnect'); // a capture cut off by the link is refused
  await page.waitForSelector('#capture-note[data-kind="refused"]', { timeout: 15_000 });
  await page.waitForFunction(() => window.__tones.length === 2, null, { timeout: 5_000 });
  const [, refused] = await tones(page);
  assert.equal(refused.hz, 220, 'a sample refused: the low tone');
  console.log(`capture tones: ${JSON.stringify(await tones(page))}`);
  assert.deepEqual(problems, []);
  await context.close();
});
