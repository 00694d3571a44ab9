// End-to-end: the app as it ships — offline after one visit (service worker,
// manifest), nothing leaving the browser (CSP, every request on the page's
// origin), accessibility (axe-core, keyboard), all on a build served under a
// sub-path the way a static host's project page would serve it. Prints first
// contentful paint. Set-up and environment variables: harness.mjs.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFile } from 'node:fs/promises';
import { createRequire } from 'node:module';
import { join } from 'node:path';
import { ARTIFACTS, DIST_DIR, FAKE_USB, getBrowser, useBrowser } from './harness.mjs';
import { serve } from './server.mjs';

useBrowser();

// Not the root: relative asset URLs and the worker's scope must follow the page.
const PREFIX = '/lab/tools/lhgeo/';
const AXE = await readFile(createRequire(import.meta.url).resolve('axe-core/axe.min.js'), 'utf8');

/**
 * Serves the build under PREFIX and opens it in a fresh context. Records
 * every request of the page, its workers and its service worker, every CSP
 * violation the page sees, and page/console errors of the page and its
 * workers.
 */
async function openShipped(t) {
  const server = await serve(DIST_DIR, { prefix: PREFIX });
  const context = await getBrowser().newContext({ viewport: { width: 1100, height: 900 } });
  // A failed assertion must not leave the server holding the process open.
  t.after(async () => {
    await context.close().catch(() => {});
    await server.close().catch(() => {});
  });
  await context.addInitScript({ path: FAKE_USB });
  await context.addInitScript(() => {
    window.__csp = [];
    document.addEventListener('securitypolicyviolation',
      (e) => window.__csp.push(`${e.effectiveDirective} blocked ${e.blockedURI || '(inline)'} at ${e.sourceFile}:${e.lineNumber}`), true);
  });
  const requests = [];
  context.on('request', (r) => requests.push({ url: r.url(), from: r.serviceWorker() ? 'service worker' : 'page', request: r }));
  const problems = [];
  const watch = (label) => (m) => { if (m.type() === 'error') problems.push(`${label} console: ${m.text()}`); };
  context.on('serviceworker', (w) => w.on('console', watch('service worker')));
  const page = await context.newPage();
  page.on('pageerror', (e) => problems.push(`pageerror: ${e.message}`));
  page.on('console', watch('page'));
  const workers = [];
  page.on('worker', (w) => { workers.push(w.url()); w.on('console', watch('worker')); });
  await page.goto(server.url);
  await page.waitForSelector('#demo');
  return { server, context, page, requests, problems, workers };
}

const firstContentfulPaint = (page) => page.evaluate(() => new Promise((ok) => {
  const now = performance.getEntriesByName('first-contentful-paint')[0];
  if (now) { ok(now.startTime); return; }
  new PerformanceObserver((l) => ok(l.getEntriesByName('first-contentful-paint')[0]?.startTime)).observe({ type: 'paint', buffered: true });
}));

async function solveDemo(page) {
  await page.click('#demo');
  const result = await page.waitForSelector('#result', { timeout: 90_000 });
  assert.equal(await result.getAttribute('data-converged'), 'true', 'the demo converges');
  assert.equal(await result.getAttribute('data-in-worker'), 'true', 'the demo ran in the solver worker');
}

async function connectSimulated(page) {
  await page.click('#connect-sim');
  await page.waitForSelector('#toc-progress[data-ready="true"]', { timeout: 60_000 });
  assert.match(await page.textContent('#link-status'), /Connected via Simulated Crazyflie/);
}

test('after one visit the page, the worker and the demo load with the network off', { timeout: 180_000 }, async (t) => {
  const { server, context, page, requests, problems } = await openShipped(t);
  const coldFcp = await firstContentfulPaint(page);
  const sw = await page.evaluate(async () => {
    const reg = await navigator.serviceWorker.ready;
    return { scope: reg.scope, script: reg.active.scriptURL };
  });
  assert.equal(sw.scope, server.url, 'the service worker covers the directory the app is served from');
  // What Chrome checks before it offers to install the app.
  const cdp = await context.newCDPSession(page);
  const manifest = await cdp.send('Page.getAppManifest');
  assert.deepEqual(manifest.errors, [], 'the manifest parses without errors');
  // Test contexts are incognito profiles, where Chrome never installs apps; any other reason counts.
  const { installabilityErrors } = await cdp.send('Page.getInstallabilityErrors');
  assert.deepEqual(installabilityErrors.filter((e) => e.errorId !== 'in-incognito'), [], 'Chrome can install the app');
  await cdp.detach();

  // The network is gone: the server stops, and the browser is offline too.
  await server.close();
  await context.setOffline(true);
  const before = requests.length;
  await page.reload();
  await page.waitForSelector('#demo');
  const offlineFcp = await firstContentfulPaint(page);
  assert.ok(await page.evaluate(() => navigator.serviceWorker.controller !== null), 'the service worker answers the page');
  await solveDemo(page);
  await connectSimulated(page);
  const offline = requests.slice(before);
  assert.ok(offline.some((r) => r.url.endsWith('/worker_bg.wasm')), 'the solver worker was loaded again');
  for (const r of offline) {
    if (r.url.startsWith('blob:') || r.url.startsWith('data:')) continue;
    assert.equal(r.from, 'page', `only the page asked for files while offline: ${r.url}`);
    const res = await r.request.response();
    assert.ok(res?.fromServiceWorker(), `served from the offline cache: ${r.url}`);
  }
  console.log(`first contentful paint under ${PREFIX}: ${coldFcp?.toFixed(0)} ms on the first visit (localhost), `
    + `${offlineFcp?.toFixed(0)} ms offline from the service worker's cache; ${offline.length} requests while offline`);
  await page.screenshot({ path: join(ARTIFACTS, 'offline.png'), fullPage: true });
  assert.deepEqual(problems, []);
  await context.close();
});

// A Chromebook-class machine, emulated: Chrome's CPU throttling (4× slower
// than this machine) on a first visit. Printed for the record — first
// contentful paint and the demo's solve — not bounded: the figure depends on
// this machine's speed and load.
test('a first visit on a 4× slower CPU (Chromebook-class, emulated): the page paints and solves the demo', { timeout: 300_000 }, async (t) => {
  const server = await serve(DIST_DIR, { prefix: PREFIX });
  const context = await getBrowser().newContext({ viewport: { width: 1100, height: 900 } });
  t.after(async () => {
    await context.close().catch(() => {});
    await server.close().catch(() => {});
  });
  const page = await context.newPage();
  const cdp = await context.newCDPSession(page);
  await cdp.send('Emulation.setCPUThrottlingRate', { rate: 4 });
  const t0 = Date.now();
  await page.goto(server.url);
  await page.waitForSelector('#demo');
  const fcp = await firstContentfulPaint(page);
  const readyMs = Date.now() - t0;
  assert.ok(fcp > 0, 'the page painted');
  await solveDemo(page);
  const workerMs = Number((await page.$eval('#result p.counts', (p) => p.textContent)).match(/(\d+) ms in the solver worker/)?.[1]);
  assert.ok(workerMs > 0, 'the solve reports its time');
  console.log(`4× CPU throttling (Chromebook-class): first contentful paint ${fcp.toFixed(0)} ms, `
    + `demo button after ${readyMs} ms, demo solved in ${workerMs} ms in the worker`);
});

test('nothing leaves the browser: every request stays on the origin, and the CSP reports no violation', { timeout: 180_000 }, async (t) => {
  const { server, context, page, requests, problems, workers } = await openShipped(t);
  const policy = await page.$eval('meta[http-equiv="Content-Security-Policy"]', (m) => m.content);
  const directives = Object.fromEntries(policy.split(';').map((d) => d.trim().split(/\s+/)).map(([k, ...v]) => [k, v]));
  assert.deepEqual(directives['default-src'], ["'none'"], policy);
  assert.ok(!/'unsafe-inline'|'unsafe-eval'|\*|https?:/.test(policy), `no inline code, eval, wildcard or remote origin: ${policy}`);
  assert.deepEqual(directives['worker-src'], ["'self'", 'blob:'], policy);
  assert.ok(directives['script-src'].includes("'wasm-unsafe-eval'"), policy);
  await solveDemo(page);
  await connectSimulated(page);
  await page.click('#angle-stream');
  await page.waitForFunction(() => document.querySelectorAll('#bs-status li').length >= 1, null, { timeout: 20_000 });
  await page.click('#angle-stream');
  assert.ok(workers.some((u) => u.startsWith('blob:')), `the solver worker started under this CSP: ${workers}`);

  const origin = new URL(server.url).origin;
  const elsewhere = requests.map((r) => r.url).filter((u) => !u.startsWith('data:') && new URL(u).origin !== origin);
  assert.deepEqual(elsewhere, [], 'no request to another origin');
  assert.deepEqual(await page.evaluate(() => window.__csp), [], 'no CSP violation');
  assert.deepEqual(problems, []);
  console.log(`${requests.length} requests, all to ${origin} (${new Set(requests.map((r) => r.from)).size > 1 ? 'page and service worker' : 'page'}); CSP: ${policy}`);

  // Control: the policy is in force and the listeners see a violation.
  await page.evaluate(() => {
    const s = document.createElement('script');
    s.textContent = 'window.__inlineRan = true';
    document.head.append(s);
  });
  const remote = await page.evaluate(() => fetch('http://127.0.0.2:9/').then(() => 'fetched', (e) => e.name));
  await page.waitForFunction(() => window.__csp.length >= 2);
  assert.equal(await page.evaluate(() => window.__inlineRan), undefined, 'an injected inline script does not run');
  assert.equal(remote, 'TypeError', 'a request to another origin is refused');
  const seen = await page.evaluate(() => window.__csp);
  assert.ok(seen.some((v) => v.startsWith('script-src')) && seen.some((v) => v.startsWith('connect-src')), seen.join('\n'));
  await context.close();
  await server.close();
});

// axe-core's findings at impact serious or critical (WCAG 2.x A/AA rules and axe's best practices).
async function axe(page, label) {
  // page.evaluate is DevTools' own evaluation, which the page's CSP does not govern.
  if (!(await page.evaluate(() => 'axe' in window))) await page.evaluate(AXE);
  const results = await page.evaluate(() => window.axe.run(document, {
    runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa', 'wcag22aa', 'best-practice'] },
  }));
  const bad = results.violations.filter((v) => v.impact === 'serious' || v.impact === 'critical');
  const minor = results.violations.filter((v) => !bad.includes(v));
  console.log(`axe after ${label}: ${results.passes.length} rules pass, ${bad.length} serious/critical, `
    + `${minor.length} minor/moderate${minor.length ? ` (${minor.map((v) => `${v.id}: ${v.nodes.length}`).join(', ')})` : ''}`);
  return bad.map((v) => `${v.impact} ${v.id} (${v.help}): ${v.nodes.map((n) => n.target.join(' ')).join(', ')}`);
}

// Every visible control is reached with Tab and shows where the focus is.
async function keyboardReach(page) {
  // Start the Tab order at the top of the document (after a click, blur()
  // leaves the starting point at the clicked control).
  await page.evaluate(() => {
    document.activeElement?.blur();
    window.scrollTo(0, 0);
    document.body.setAttribute('tabindex', '-1');
    document.body.focus();
    document.body.removeAttribute('tabindex');
    // Marks of an earlier call name controls that may be disabled by now.
    for (const e of document.querySelectorAll('[data-kbd]')) delete e.dataset.kbd;
  });
  const controls = await page.$$eval('button, input, select, textarea, a[href], [tabindex]', (els) => els
    .filter((e) => !e.disabled && e.tabIndex >= 0 && (e.getClientRects().length > 0 || e.closest('label')?.getClientRects().length > 0))
    .map((e) => { e.dataset.kbd = e.dataset.kbd ?? String(Math.random()).slice(2); return e.dataset.kbd; }));
  const reached = new Set(); const unseen = [];
  for (let i = 0; i < controls.length + 20 && reached.size < controls.length; i++) {
    await page.keyboard.press('Tab');
    const f = await page.evaluate(() => {
      const e = document.activeElement;
      if (!e || e === document.body) return null;
      const s = getComputedStyle(e); const l = e.closest('label') ? getComputedStyle(e.closest('label')) : null;
      const ring = (st) => st && ((st.outlineStyle !== 'none' && parseFloat(st.outlineWidth) > 0) || st.boxShadow !== 'none');
      return { id: e.dataset.kbd, name: e.id || e.textContent.trim().slice(0, 30) || e.outerHTML.slice(0, 60), visible: ring(s) || ring(l) };
    });
    if (!f) continue;
    // Focusable elements outside the list (a <summary>, say) still need a
    // visible focus, but do not count towards reaching the listed controls.
    if (f.id !== undefined) reached.add(f.id);
    if (!f.visible) unseen.push(f.name);
  }
  const missed = await page.$$eval('[data-kbd]', (els, got) => els.filter((e) => !got.includes(e.dataset.kbd))
    .map((e) => e.id || e.textContent.trim().slice(0, 30) || e.outerHTML.slice(0, 60)), [...reached]);
  return { count: controls.length, missed, unseen: [...new Set(unseen)] };
}

test('accessibility: no serious or critical axe findings, every control reachable by keyboard with visible focus', { timeout: 180_000 }, async (t) => {
  const { server, context, page, problems } = await openShipped(t);
  const findings = [];
  findings.push(...(await axe(page, 'opening')).map((f) => `opening: ${f}`));
  await solveDemo(page);
  findings.push(...(await axe(page, 'the demo solve')).map((f) => `demo solved: ${f}`));
  const kbdSolved = await keyboardReach(page);
  await connectSimulated(page);
  findings.push(...(await axe(page, 'a simulated connect')).map((f) => `connected: ${f}`));
  const kbdConnected = await keyboardReach(page);
  console.log(`keyboard: ${kbdSolved.count} controls after the solve, ${kbdConnected.count} after connecting`);
  await page.screenshot({ path: join(ARTIFACTS, 'accessibility.png'), fullPage: true });
  assert.deepEqual(findings, [], 'axe: serious or critical findings');
  for (const [when, k] of [['after the solve', kbdSolved], ['after connecting', kbdConnected]]) {
    assert.deepEqual(k.missed, [], `controls Tab does not reach ${when}`);
    assert.deepEqual(k.unseen, [], `controls with no visible focus ${when}`);
  }
  assert.deepEqual(problems, []);
  await context.close();
  await server.close();
});
