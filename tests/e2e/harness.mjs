// Shared set-up of the end-to-end tests: our static server over dist/ (or
// BASE), Debian's headless Chromium, and pages with the fake navigator.usb.
// DIST (default ../../dist-e2e, the build with the test controls), CHROMIUM (default /usr/bin/chromium), BASE (use an
// already running server instead of our own), ARTIFACTS (screenshots).
import { before, after } from 'node:test';
import { mkdir } from 'node:fs/promises';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { serve } from './server.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const DIST = process.env.DIST ?? join(here, '..', '..', 'dist-e2e');
export const ARTIFACTS = process.env.ARTIFACTS ?? join(here, 'artifacts');
const CHROMIUM = process.env.CHROMIUM ?? '/usr/bin/chromium';

let server, browser, base;

/** Registers the suite's before/after hooks: one server and one browser per test file. */
export function useBrowser() {
  before(async () => {
    if (process.env.BASE) base = process.env.BASE; else { server = await serve(DIST); base = server.url; }
    await mkdir(ARTIFACTS, { recursive: true });
    browser = await chromium.launch({
      executablePath: CHROMIUM, headless: true,
      // Without the background-networking flags Chromium keeps trying hosts this machine cannot reach.
      args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
             '--disable-component-update', '--disable-sync'],
    });
  });
  after(async () => { await browser?.close(); await server?.close(); });
}

/**
 * Opens the app in a fresh context with fake-usb.js injected, and waits for
 * `readySelector`. `problems` collects page errors and console errors;
 * `workers` the URLs of workers the page starts.
 */
export async function openApp({ readySelector, viewport = { width: 1100, height: 900 }, acceptDownloads = false, fakeUsb = true }) {
  const context = await browser.newContext({ viewport, acceptDownloads });
  if (fakeUsb) await context.addInitScript({ path: join(here, 'fake-usb.js') });
  const page = await context.newPage();
  const problems = [];
  page.on('pageerror', (e) => problems.push(`pageerror: ${e.message}`));
  page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
  const workers = [];
  page.on('worker', (w) => workers.push(w.url()));
  await page.goto(base);
  await page.waitForSelector(readySelector);
  return { context, page, problems, workers };
}

/** The suite's browser and build directory, for tests that run their own server (e.g. under a sub-path). */
export const getBrowser = () => browser;
export const DIST_DIR = DIST;
/** fake-usb.js, for contexts a test opens itself. */
export const FAKE_USB = join(here, 'fake-usb.js');

/**
 * Classroom: types (x, y, z) into the simulated drone's fields, as a user
 * would, waits for the simulator's echo of the move and for the few packets
 * it queued before the move (its TX queue holds 16) to be read, then until
 * the drone sees `stations` stations there (`null`: any).
 */
export async function moveTo(page, [x, y, z], stations = 2) {
  for (const [id, v] of [['#drone-x', x], ['#drone-y', y], ['#drone-z', z]]) {
    await page.fill(id, String(v));
    await page.dispatchEvent(id, 'change');
  }
  const where = [x, y, z].map((v) => v.toFixed(2)).join(',');
  await page.waitForSelector(`#classroom-drone[data-at="${where}"]`, { timeout: 10_000 });
  await page.waitForTimeout(500);
  const seeing = stations === null ? '#seeing:not([data-count="0"])' : `#seeing[data-count="${stations}"]`;
  await page.waitForSelector(seeing, { timeout: 20_000 });
}
