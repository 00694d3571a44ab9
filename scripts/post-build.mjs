#!/usr/bin/env node
// The post-build step of both builds (scripts/build.mjs, and trunk's hook in
// Trunk.toml), run on the staged build before it replaces dist/. Two things
// only the finished build knows:
//
// 1. The Content-Security-Policy in index.html allows scripts from the app's
//    own origin only. The loader of the wasm app is an inline module
//    script whose text names the hashed file names, so its SHA-256 is added
//    to script-src (likewise for any inline style); nothing else inline runs.
// 2. The service worker (sw.js) gets the list of every emitted file to
//    precache, and a version that is a digest of their contents, so each new
//    build installs as a new, complete cache.
//
// Usage: with TRUNK_STAGING_DIR set (trunk does), or `node scripts/post-build.mjs <dist dir>`.
// It is idempotent, so it can be run again on a built dist/.
import { createHash } from 'node:crypto';
import { readdir, readFile, writeFile } from 'node:fs/promises';
import { join, relative, sep } from 'node:path';

const dir = process.argv[2] ?? process.env.TRUNK_STAGING_DIR;
if (!dir) {
  console.error('usage: post-build.mjs <dist dir> (or run as a trunk hook)');
  process.exit(2);
}
const fail = (msg) => {
  console.error(`post-build: ${msg}`);
  process.exit(1);
};

const sha256 = (text) => `'sha256-${createHash('sha256').update(text, 'utf8').digest('base64')}'`;

// --- 1. CSP hashes of inline scripts and styles -------------------------------
const htmlPath = join(dir, 'index.html');
let html = await readFile(htmlPath, 'utf8');
const inline = (tag) =>
  [...html.matchAll(new RegExp(`<${tag}\\b([^>]*)>([\\s\\S]*?)</${tag}>`, 'gi'))]
    .filter(([, attrs, body]) => !/\bsrc\s*=/i.test(attrs) && body.trim() !== '')
    .map(([, , body]) => sha256(body));
const scriptHashes = inline('script');
const styleHashes = inline('style');

const metaRe = /(<meta\s+http-equiv="Content-Security-Policy"\s+content=")([^"]*)(")/i;
const meta = html.match(metaRe);
if (!meta) fail('index.html has no <meta http-equiv="Content-Security-Policy" content="…">');
const withHashes = (policy, directive, hashes) => {
  const parts = policy.split(';').map((p) => p.trim()).filter(Boolean);
  const i = parts.findIndex((p) => p.split(/\s+/)[0] === directive);
  if (i < 0) {
    if (hashes.length) fail(`the CSP has no ${directive}, but index.html has inline ${directive.split('-')[0]}s`);
    return policy;
  }
  // drop hashes of an earlier run, then add this build's
  const kept = parts[i].split(/\s+/).filter((s) => !/^'sha256-/.test(s));
  parts[i] = [...kept, ...hashes].join(' ');
  return parts.join('; ');
};
let policy = withHashes(meta[2], 'script-src', scriptHashes);
policy = withHashes(policy, 'style-src', styleHashes);
html = html.replace(metaRe, `$1${policy}$3`);
// The policy must come before anything it governs.
const firstGoverned = html.search(/<script\b|<link\b[^>]*rel="?(modulepreload|preload|stylesheet)/i);
if (firstGoverned >= 0 && html.search(metaRe) > firstGoverned) {
  fail('the CSP <meta> must come before every script and preload in index.html');
}
await writeFile(htmlPath, html);

// --- 2. precache list and version of the service worker -----------------------
async function files(d) {
  const out = [];
  for (const e of await readdir(d, { withFileTypes: true })) {
    if (e.name.startsWith('.')) continue;
    const p = join(d, e.name);
    if (e.isDirectory()) out.push(...(await files(p)));
    else out.push(relative(dir, p).split(sep).join('/'));
  }
  return out;
}
const swPath = join(dir, 'sw.js');
let sw = await readFile(swPath, 'utf8').catch(() => fail('sw.js is missing from the build'));
const list = (await files(dir)).filter((f) => f !== 'sw.js').sort();
const digest = createHash('sha256');
for (const f of list) digest.update(f).update('\0').update(await readFile(join(dir, f))).update('\0');
const version = digest.digest('hex').slice(0, 12);
// './' is what a visitor navigates to; index.html is the same file by name.
const precache = ['./', ...list];
const versionRe = /^const VERSION = .*;$/m;
const precacheRe = /^const PRECACHE = .*;$/m;
if (!versionRe.test(sw) || !precacheRe.test(sw)) fail('sw.js lacks the `const VERSION = …;` / `const PRECACHE = …;` lines');
sw = sw.replace(versionRe, `const VERSION = ${JSON.stringify(version)};`)
  .replace(precacheRe, `const PRECACHE = ${JSON.stringify(precache)};`);
await writeFile(swPath, sw);

console.log(`post-build: CSP allows ${scriptHashes.length} inline script(s) and ${styleHashes.length} inline style(s) by hash; `
  + `sw.js precaches ${precache.length} URLs, version ${version}`);
