// End-to-end: the 3D view of the solved geometry (src/ui/view3d.rs) in
// headless Chromium: its summary, the camera buttons, picking by pointer and
// keyboard, and frame times with 16 stations (set-up: harness.mjs).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { mkdtemp, readFile, rm } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

useBrowser();

const root = join(dirname(fileURLToPath(import.meta.url)), '..', '..');
const openPage = () => openApp({ readySelector: '#demo', viewport: { width: 1100, height: 900 } });

const view = (page) => page.getByRole('img', { name: /^3D view:/ });
const frames = (page) => page.$eval('#view3d', (c) => Number(c.dataset.frames ?? 0));
const pixels = (page) => page.$eval('#view3d', (c) => c.toDataURL());

/** Runs `action`, then waits until the view has painted at least once more. */
async function painted(page, action) {
  const before = await frames(page);
  await action();
  await page.waitForFunction((n) => Number(document.querySelector('#view3d')?.dataset.frames ?? 0) > n, before);
}

/** The stations the hidden list names, with their screen positions in the page. */
async function stations(page) {
  const box = await view(page).boundingBox();
  return page.$$eval('#view3d-stations li', (lis) => lis.map((li) => ({
    number: li.dataset.station, x: Number(li.dataset.x), y: Number(li.dataset.y), text: li.textContent,
  }))).then((v) => v.map((s) => ({ ...s, pageX: box.x + 1 + s.x, pageY: box.y + 1 + s.y })));
}

test('the demo shows the 3D view: summary, camera buttons, picking by click and keyboard', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.click('#demo');
  const result = await page.waitForSelector('#result', { timeout: 90_000 });
  const canvas = view(page);
  await canvas.waitFor({ state: 'visible' });
  const n = Number(await result.getAttribute('data-base-stations'));
  const label = await canvas.getAttribute('aria-label');
  assert.match(label, new RegExp(`^3D view: ${n} base stations, \\d+ samples$`), label);
  assert.ok(Number(label.match(/(\d+) samples/)[1]) > 50, label);
  await page.waitForFunction(() => Number(document.querySelector('#view3d').dataset.frames) >= 1);
  const list = await stations(page);
  assert.equal(list.length, n, 'every station is in the hidden list');
  assert.match(list[0].text, /^BS 1 at \(-?[\d.]+, -?[\d.]+, -?[\d.]+\) m, (well|weakly) observed/, list[0].text);

  // Top and Home change the picture; Home brings the first one back.
  const home = await pixels(page);
  await painted(page, () => page.getByRole('button', { name: 'Top', exact: true }).click());
  const top = await pixels(page);
  assert.notEqual(top, home, 'Top changes the picture');
  assert.equal(await page.getByRole('button', { name: 'Top', exact: true }).getAttribute('aria-pressed'), 'true');
  await painted(page, () => page.getByRole('button', { name: 'Front', exact: true }).click());
  assert.notEqual(await pixels(page), top, 'Front changes the picture');
  await painted(page, () => page.getByRole('button', { name: 'Side', exact: true }).click());
  await painted(page, () => page.getByRole('button', { name: 'Home', exact: true }).click());
  assert.equal(await pixels(page), home, 'Home is the first picture again');

  // A drag turns the view; Home again for the click below.
  await painted(page, async () => {
    const b = await canvas.boundingBox();
    await page.mouse.move(b.x + 300, b.y + 200);
    await page.mouse.down();
    await page.mouse.move(b.x + 380, b.y + 230, { steps: 5 });
    await page.mouse.up();
  });
  assert.notEqual(await pixels(page), home, 'a drag turns the view');
  await painted(page, () => page.getByRole('button', { name: 'Home', exact: true }).click());

  // Clicking where station 1 is drawn selects it: its links in the caption.
  const bs1 = (await stations(page)).find((s) => s.number === '1');
  await painted(page, () => page.mouse.click(bs1.pageX, bs1.pageY));
  assert.equal(await canvas.getAttribute('data-selected'), '1');
  const caption = await page.textContent('#view3d-caption');
  assert.match(caption, /^BS 1: linked to BS \d+ \(\d+ samples?\)(, BS \d+ \(\d+ samples?\))*; (well|weakly) observed, \d+ samples\./, caption);
  const selected = await pixels(page);
  assert.notEqual(selected, home, 'the selection is drawn');
  await page.screenshot({ path: join(ARTIFACTS, 'view3d-selected.png'), fullPage: false });

  // Keyboard: N steps to the next station, Escape clears.
  await canvas.focus();
  await painted(page, () => page.keyboard.press('n'));
  assert.equal(await canvas.getAttribute('data-selected'), '2');
  assert.match(await page.textContent('#view3d-caption'), /^BS 2: /);
  await painted(page, () => page.keyboard.press('p'));
  assert.equal(await canvas.getAttribute('data-selected'), '1');
  await painted(page, () => page.keyboard.press('Escape'));
  assert.equal(await canvas.getAttribute('data-selected'), '');
  await painted(page, () => page.keyboard.press('ArrowLeft'));
  assert.notEqual(await pixels(page), home, 'an arrow key turns the view');
  await painted(page, () => page.keyboard.press('='));
  await painted(page, () => page.getByRole('button', { name: 'Home', exact: true }).click());

  // Colour by error repaints the dots.
  await painted(page, () => page.getByLabel('Colour by error').check());
  assert.notEqual(await pixels(page), home, 'colour by error changes the dots');

  await page.screenshot({ path: join(ARTIFACTS, 'view3d.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

test('the demo\'s insight plots: error histogram with the 10 mm line, residual per station, cost per iteration, coverage', { timeout: 120_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.click('#demo');
  const result = await page.waitForSelector('#result', { timeout: 90_000 });
  const n = Number(await result.getAttribute('data-base-stations'));
  const insight = page.getByRole('region', { name: 'Insight plots' });
  await insight.waitFor();

  const hist = page.getByRole('img', { name: /^Crossing-beam error histogram: \d+ samples, \d+ at or above 10 mm$/ });
  const h = await hist.evaluate((svg) => ({
    bins: Number(svg.dataset.bins), total: Number(svg.dataset.total), over: Number(svg.dataset.overLimit),
    bars: svg.querySelectorAll('rect.bar').length, red: svg.querySelectorAll('rect.bar.bad').length,
    limit: svg.querySelectorAll('line.limit').length,
  }));
  assert.ok(h.total > 50, JSON.stringify(h));
  assert.equal(h.bars, h.bins, 'a bar per bin');
  assert.equal(h.limit, 1, "cfclient's 10 mm line is drawn");
  assert.ok(h.red >= 1 && h.red < h.bins, `bins past 10 mm are red: ${JSON.stringify(h)}`);
  assert.ok(h.over < h.total / 2, `the demo is mostly under 10 mm: ${JSON.stringify(h)}`);

  const bars = page.getByRole('img', { name: `Residual RMS per base station, ${n} stations` });
  const stationsDrawn = await bars.evaluate((svg) => [...svg.querySelectorAll('g[data-station]')].map((g) => g.dataset.station));
  assert.deepEqual(stationsDrawn, Array.from({ length: n }, (_, i) => String(i + 1)), 'one bar per station, numbered from 1');

  const cost = page.getByRole('img', { name: /^Solver cost per iteration: \d+ iterations, \d+ robust rounds$/ });
  const points = await cost.evaluate((svg) => [...svg.querySelectorAll('circle.cost')].map((c) => Number(c.getAttribute('cy'))));
  assert.ok(points.length >= 2, `${points.length} iterations drawn`);
  assert.ok(points[points.length - 1] >= points[0], 'the cost ends lower than it starts (larger y is lower on screen)');

  const cover = page.getByRole('img', { name: /^Room coverage at 1\.0 m: \d+ % of the area is seen by at least 2 base stations$/ });
  const c = await cover.evaluate((svg) => {
    const paths = [...svg.querySelectorAll('path')];
    return {
      cells: Number(svg.dataset.cells), two: Number(svg.dataset.shareTwo), paths: paths.length,
      drawn: paths.reduce((sum, p) => sum + Number(p.dataset.cells), 0),
      classes: paths.map((p) => p.getAttribute('class')),
    };
  });
  assert.equal(c.drawn, c.cells, `every cell is drawn once: ${JSON.stringify(c)}`);
  assert.ok(c.paths <= 5 && new Set(c.classes).size === c.paths, `one path per count of stations: ${JSON.stringify(c)}`);
  assert.ok(c.cells >= 100 && c.two > 50, JSON.stringify(c));
  console.log(`insight: histogram ${h.total} samples in ${h.bins} bins (${h.over} at or above 10 mm), ${points.length} LM iterations, coverage ${c.two} % of ${c.cells} cells by ≥ 2 stations`);
  await insight.screenshot({ path: join(ARTIFACTS, 'insight.png') });
  assert.deepEqual(problems, []);
  await context.close();
});

test('a station at 1e300 m is listed as out of range, not drawn, in both views', { timeout: 60_000 }, async () => {
  const rows = (origin) => `    origin: [${origin}]\n    rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n`;
  const yaml = `geos:\n  0:\n${rows('1.0, 2.0, 2.5')}  1:\n${rows('1.0e300, 0.0, 0.0')}`
    + "systemType: 2\ntype: lighthouse_system_configuration\nversion: '1'\n";
  const { context, page, problems } = await openPage();
  await page.setInputFiles('#file-input', { name: 'far.yaml', mimeType: 'text/yaml', buffer: Buffer.from(yaml) });
  await page.waitForSelector('#result', { timeout: 30_000 });
  const canvas = view(page);
  assert.equal(await canvas.getAttribute('aria-label'), '3D view: 1 base station, 0 samples, 1 out of range');
  await page.waitForFunction(() => Number(document.querySelector('#view3d').dataset.frames) >= 1, null, { timeout: 5_000 });
  assert.match(await page.textContent('#view3d-caption'), /Out of range \(non-finite or farther than 1000 m, not drawn\): BS 2\./);
  assert.match(await page.textContent('.topview figcaption'), /Out of range .*: BS 2\./);
  assert.equal(await page.$$eval('#topview g.bs', (g) => g.length), 1, 'the top view draws the station in range');
  assert.ok(await page.$$eval('#topview line.grid', (l) => l.length) <= 80, 'a bounded grid');
  // The tab still answers at once.
  const t = Date.now();
  await page.evaluate(() => 1);
  assert.ok(Date.now() - t < 1000);
  await painted(page, () => page.getByRole('button', { name: 'Top', exact: true }).click());
  assert.deepEqual(problems, []);
  await context.close();
});

test('16 stations and 5000 samples: the view turns, frame times are reported', { timeout: 600_000 }, async () => {
  // A session from the simulator (LHGEO_BIG_SESSION: an already generated one).
  let file = process.env.LHGEO_BIG_SESSION;
  let tmp;
  if (!file || !existsSync(file)) {
    tmp = await mkdtemp(join(tmpdir(), 'lhgeo-view3d-'));
    file = join(tmp, 'bs16.yaml');
    execFileSync('cargo', ['run', '-q', '--locked', '-p', 'lhgeo-cli', '--', 'simulate', '--preset', '16bs',
      '--space-samples', '5000', '--out', file, '--truth', join(tmp, 'truth.yaml')], { cwd: root, stdio: 'inherit' });
  }
  const bytes = await readFile(file);
  if (tmp) await rm(tmp, { recursive: true });
  const { context, page, problems } = await openPage();
  const t0 = Date.now();
  await page.setInputFiles('#file-input', { name: 'bs16.yaml', mimeType: 'text/yaml', buffer: bytes });
  const result = await page.waitForSelector('#result', { timeout: 540_000 });
  const solveS = (Date.now() - t0) / 1000;
  assert.equal(await result.getAttribute('data-base-stations'), '16');
  const canvas = view(page);
  const label = await canvas.getAttribute('aria-label');
  assert.match(label, /^3D view: 16 base stations, \d+ samples$/, label);
  await page.waitForFunction(() => Number(document.querySelector('#view3d').dataset.frames) >= 1);
  await canvas.focus();
  // Orbit 120 steps, one paint each; then with a station selected (links and highlights).
  for (let i = 0; i < 120; i++) await painted(page, () => page.keyboard.press('ArrowLeft'));
  const plain = await canvas.getAttribute('data-frame-ms');
  await painted(page, () => page.keyboard.press('n'));
  for (let i = 0; i < 120; i++) await painted(page, () => page.keyboard.press('ArrowRight'));
  const selected = await canvas.getAttribute('data-frame-ms');
  const [median, p95] = plain.split(' ').map(Number);
  assert.ok(Number.isFinite(median) && Number.isFinite(p95), plain);
  console.log(`3D view, ${label.slice(9)} (solved in ${solveS.toFixed(0)} s): paint median ${median} ms, p95 ${p95} ms over the last 120 frames; with BS 1 selected: median/p95 ${selected} ms`);
  await page.screenshot({ path: join(ARTIFACTS, 'view3d-16.png'), fullPage: false });
  assert.deepEqual(problems, []);
  await context.close();
});
