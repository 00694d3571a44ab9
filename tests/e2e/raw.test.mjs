// End-to-end: the real 16-station raw LH2 recording (cflib's lighthouse16
// branch) picked in the page, roles confirmed, solved in the worker. The
// data is GPL and never copied into the repository: it is read from
// ../shared/data/lighthouse16 beside the repository (as the Rust tests of
// crates/formats and crates/cli do), or LHGEO_DATA_DIR. Missing data is a
// failure, not a skip. Set-up and environment variables: harness.mjs.
import { test, before } from 'node:test';
import assert from 'node:assert/strict';
import { access, readFile } from 'node:fs/promises';
import { createRequire } from 'node:module';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { ARTIFACTS, openApp, useBrowser } from './harness.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const DATA = process.env.LHGEO_DATA_DIR ?? join(here, '..', '..', '..', 'shared', 'data', 'lighthouse16');
const AXE = await readFile(createRequire(import.meta.url).resolve('axe-core/axe.min.js'), 'utf8');

// file → the role the page should guess from its name ('' : it asks)
const FILES = {
  '1_Origin_2025-03-12-rots.txt': 'origin',
  '2_X-axis_2025-03-12-rots.txt': 'x-axis',
  '3_XY-plane_pointA_2025-03-12-rots.txt': 'xy-plane',
  '4_XY-plane_pointB_2025-03-12-rots.txt': 'xy-plane',
  '5_XY-plane_pointC_2025-03-12-rots.txt': 'xy-plane',
  '6_XY-plane_pointD_2025-03-12-rots.txt': 'xy-plane',
  '7_Samples_2025-03-12-rots.txt': 'space',
  '8_Calibs_2025-03-12.yaml': 'calibration',
  // Bitcraze's own geometry of the hall: a system config whose name does not say calibration
  'Lighthouse_x16.yaml': '',
};

useBrowser();

before(async () => {
  for (const name of Object.keys(FILES)) {
    try {
      await access(join(DATA, name));
    } catch {
      throw new Error(`lighthouse16 data not found: ${join(DATA, name)} is missing. It lives in ../shared/data/lighthouse16 `
        + 'beside the repository (CI has it there); set LHGEO_DATA_DIR to its folder.');
    }
  }
});

const openPage = () => openApp({ readySelector: '#demo', viewport: { width: 1100, height: 900 } });

test('a raw recording picked alone says it needs its calibration file and the other recordings', { timeout: 60_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.setInputFiles('#file-input', join(DATA, '1_Origin_2025-03-12-rots.txt'));
  const text = await (await page.waitForSelector('#error')).textContent();
  assert.match(text, /^1_Origin_2025-03-12-rots\.txt is a raw LH2 recording: it needs its calibration file/, text);
  assert.match(text, /Pick or drop them all together/, text);
  assert.equal(await page.$('#raw-import'), null, 'no import step for one recording');
  assert.deepEqual(problems, []);
  await context.close();
});

test('the lighthouse16 recording picked together: roles from the names, confirmed, solved with 16 stations', { timeout: 240_000 }, async () => {
  const { context, page, problems } = await openPage();
  await page.setInputFiles('#file-input', Object.keys(FILES).map((n) => join(DATA, n)));
  await page.waitForSelector('#raw-import');
  // every file has a labelled role choice holding the guess
  for (const [name, role] of Object.entries(FILES)) {
    const select = page.getByLabel(name, { exact: true });
    assert.equal(await select.inputValue(), role, `${name}: guessed role`);
  }
  assert.match(await page.textContent('#raw-calibration'), /Calibration: 8_Calibs_2025-03-12\.yaml/);
  // the geometry file's role is to choose: Solve waits, and the page says why
  assert.match(await page.textContent('#raw-problems'), /Lighthouse_x16\.yaml: choose its role/);
  assert.equal(await page.isDisabled('#raw-solve'), true);
  // a calibration file twice is a problem too
  await page.getByLabel('Lighthouse_x16.yaml', { exact: true }).selectOption({ label: 'calibration' });
  assert.match(await page.textContent('#raw-problems'), /more than one calibration file/);
  await page.getByLabel('Lighthouse_x16.yaml', { exact: true }).selectOption({ label: 'leave out' });
  assert.equal(await page.$('#raw-problems'), null, 'nothing missing');
  // the step passes axe's rules that matter (labels, names, contrast)
  await page.evaluate(AXE);
  const axe = await page.evaluate(() => window.axe.run('#raw-import', {
    runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa', 'best-practice'] },
  }));
  const bad = axe.violations.filter((v) => v.impact === 'serious' || v.impact === 'critical');
  assert.deepEqual(bad.map((v) => `${v.id}: ${v.nodes.map((n) => n.target.join(' ')).join(', ')}`), []);
  await page.screenshot({ path: join(ARTIFACTS, 'raw-import.png'), fullPage: true });
  // Solve, by keyboard
  await page.focus('#raw-solve');
  await page.keyboard.press('Enter');
  const result = await page.waitForSelector('#result[data-base-stations="16"]', { timeout: 200_000 });
  assert.equal(await result.getAttribute('data-in-worker'), 'true');
  assert.match(await page.$eval('#result h2', (h) => h.textContent), /^raw LH2 recording of 7 files — /);
  assert.equal(await result.getAttribute('data-converged'), 'true');
  assert.equal(await page.$$eval('#result tbody tr', (trs) => trs.length), 16);
  assert.equal(await page.$('#raw-import'), null, 'the import step is closed once solved');
  assert.equal(await page.$('#error'), null);
  // what the import found in each file, as lhgeo import-raw prints it
  const notes = await page.$$eval('#raw-notes li', (li) => li.map((l) => [l.textContent, l.dataset.warning]));
  assert.equal(notes.length, 7, JSON.stringify(notes));
  assert.match(notes[0][0], /^origin — 1_Origin_2025-03-12-rots\.txt: 1313 rotations, 5 other lines skipped, 1 sample\(s\)$/);
  assert.ok(notes.every(([, w]) => w === 'false'), `every line used: ${JSON.stringify(notes)}`);
  const counts = await page.$eval('#result p.counts', (p) => p.textContent);
  console.log(`lighthouse16 in the page: ${counts}`);
  await page.screenshot({ path: join(ARTIFACTS, 'raw-solved.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});
