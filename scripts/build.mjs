#!/usr/bin/env node
// Builds the page into dist/ from index.html's `data-trunk` tags — the same
// tags `trunk build` reads, so both builds make the same page — with only the
// tools that compile quickly on a fresh machine: cargo, lhgeo-bindgen
// (tools/bindgen: wasm-bindgen's library, pinned to Cargo.lock's version) and
// binaryen's wasm-opt from npm. What it does per tag, as trunk 0.21 does:
//
//   rel="rust"       cargo build --target wasm32-unknown-unknown --profile P --bin B,
//                    wasm-bindgen (web target), wasm-opt -O<level>. The main bin is
//                    written as <bin>-<hash>.js/_bg.wasm and started by an inline
//                    module script (its CSP hash is added by post-build.mjs); a
//                    worker keeps its plain name (the app spawns ./worker.js).
//   rel="css"        copied as <name>-<hash>.css, linked with its SRI hash
//   <script src>     copied as <name>-<hash>.js, same attributes plus SRI
//   rel="copy-dir"   copied as is; rel="copy-file" likewise
//
// then post-build.mjs (CSP hashes, the service worker's precache list) runs
// on the staged build, and the staged build replaces dist/ in one rename.
//
// Usage: node scripts/build.mjs [--dist DIR] [--features F] [--offline]
import { spawnSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import { cp, mkdir, readFile, readdir, rename, rm, writeFile } from 'node:fs/promises';
import { existsSync } from 'node:fs';
import { basename, dirname, extname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = resolve(dirname(fileURLToPath(import.meta.url)), '..');
const fail = (msg) => {
  console.error(`build: ${msg}`);
  process.exit(1);
};

// --- arguments ---------------------------------------------------------------
const args = process.argv.slice(2);
let dist = join(root, 'dist');
let features = null;
let offline = false;
for (let i = 0; i < args.length; i++) {
  const a = args[i];
  if (a === '--dist') dist = resolve(args[++i] ?? fail('--dist needs a directory'));
  else if (a === '--features') features = args[++i] ?? fail('--features needs a list');
  else if (a === '--offline') offline = true;
  else fail(`unknown argument ${a} (usage: build.mjs [--dist DIR] [--features F] [--offline])`);
}

const run = (cmd, argv, what) => {
  const t0 = Date.now();
  const r = spawnSync(cmd, argv, { cwd: root, stdio: ['ignore', 'inherit', 'inherit'] });
  if (r.error) fail(`${what}: cannot run ${cmd} (${r.error.message}); scripts/setup installs it`);
  if (r.status !== 0) fail(`${what} failed (${cmd} exited with ${r.status})`);
  console.log(`   ${what} (${((Date.now() - t0) / 1000).toFixed(1)} s)`);
};

// --- the tools, checked before anything is built -----------------------------
const lock = await readFile(join(root, 'Cargo.lock'), 'utf8');
const bindgenWanted = lock.match(/name = "wasm-bindgen"\nversion = "([^"]+)"/)?.[1] ?? fail('no wasm-bindgen in Cargo.lock');
const probe = (cmd) => spawnSync(cmd, ['--version'], { encoding: 'utf8' });
const bg = probe('lhgeo-bindgen');
if (bg.error) fail('lhgeo-bindgen is not on PATH: run scripts/setup (or `. scripts/env` first)');
if (bg.stdout.trim().split(/\s+/)[1] !== bindgenWanted) {
  fail(`lhgeo-bindgen is ${bg.stdout.trim()}, Cargo.lock wants wasm-bindgen ${bindgenWanted}: run scripts/setup`);
}
if (probe('wasm-opt').error) fail('wasm-opt is not on PATH: run scripts/setup (or `. scripts/env` first)');

const meta = spawnSync('cargo', ['metadata', '--format-version', '1', '--no-deps', '--locked', ...(offline ? ['--offline'] : [])], {
  cwd: root,
  encoding: 'utf8',
  maxBuffer: 64 << 20,
});
if (meta.status !== 0) fail(`cargo metadata failed:\n${meta.stderr}`);
const targetDir = JSON.parse(meta.stdout).target_directory;

// --- the tags ------------------------------------------------------------------
const hex = (bytes) => createHash('sha256').update(bytes).digest('hex').slice(0, 16);
const sri = (bytes) => `sha384-${createHash('sha384').update(bytes).digest('base64')}`;
// the attributes of a tag's opening part (its name dropped)
const attrsOf = (tag) =>
  Object.fromEntries([...tag.slice(0, tag.indexOf('>')).matchAll(/([a-z-]+)(?:="([^"]*)")?/g)].slice(1).map(([, k, v]) => [k, v ?? '']));

const staging = `${dist}.staging`;
await rm(staging, { recursive: true, force: true });
await mkdir(staging, { recursive: true });

let html = await readFile(join(root, 'index.html'), 'utf8');
const tagRe = /<link\s+data-trunk\b[^>]*>|<script\s+data-trunk\b[^>]*>\s*<\/script>/g;
const tags = html.match(tagRe) ?? [];
const out = new Map();

async function rustApp(a) {
  const bin = a['data-bin'] ?? fail('a rel="rust" tag without data-bin');
  const profile = a['data-cargo-profile'] ?? 'release';
  const type = a['data-type'] ?? 'main';
  const cargoArgs = ['build', '--locked', '--target', 'wasm32-unknown-unknown', '--profile', profile, '--bin', bin];
  if (features) cargoArgs.push('--features', features);
  if (offline) cargoArgs.push('--offline');
  run('cargo', cargoArgs, `cargo build --bin ${bin} --profile ${profile}`);
  // cargo names the `release` profile's directory after it; `dev` is `debug`
  const wasm = join(targetDir, 'wasm32-unknown-unknown', profile === 'dev' ? 'debug' : profile, `${bin}.wasm`);
  const bindOut = join(targetDir, 'lhgeo-bindgen', `${bin}${features ? `-${features}` : ''}`);
  await rm(bindOut, { recursive: true, force: true });
  run('lhgeo-bindgen', [wasm, bindOut, bin], `wasm-bindgen ${bin}`);
  const bgWasm = join(bindOut, `${bin}_bg.wasm`);
  if (a['data-wasm-opt'] !== undefined && a['data-wasm-opt'] !== '0') {
    const optimised = join(bindOut, `${bin}_opt.wasm`);
    // data-wasm-opt-params: more passes, as trunk passes them on
    const params = (a['data-wasm-opt-params'] ?? '').split(/\s+/).filter(Boolean);
    run('wasm-opt', [`--output=${optimised}`, `-O${a['data-wasm-opt']}`, ...params, bgWasm], `wasm-opt -O${a['data-wasm-opt']} ${bin}`);
    await rename(optimised, bgWasm);
  }
  const js = await readFile(join(bindOut, `${bin}.js`));
  const wasmBytes = await readFile(bgWasm);
  if (existsSync(join(bindOut, 'snippets'))) await cp(join(bindOut, 'snippets'), join(staging, 'snippets'), { recursive: true });
  if (type === 'worker') {
    await writeFile(join(staging, `${bin}.js`), js);
    await writeFile(join(staging, `${bin}_bg.wasm`), wasmBytes);
    return '';
  }
  if (type !== 'main') fail(`data-type="${type}" is not built (main or worker)`);
  const name = `${bin}-${hex(Buffer.concat([js, wasmBytes]))}`;
  await writeFile(join(staging, `${name}.js`), js);
  await writeFile(join(staging, `${name}_bg.wasm`), wasmBytes);
  // The page's start, as trunk writes it: the bindings on window for the
  // end-to-end build's test controls, and the same start event.
  const loader =
    `\n<script type="module">\nimport init, * as bindings from './${name}.js';\n` +
    `const wasm = await init({ module_or_path: './${name}_bg.wasm' });\n\nwindow.wasmBindings = bindings;\n\n` +
    `dispatchEvent(new CustomEvent("TrunkApplicationStarted", {detail: {wasm}}));\n</script>\n`;
  const preload =
    `<link rel="modulepreload" href="./${name}.js" crossorigin="anonymous" integrity="${sri(js)}">` +
    `<link rel="preload" href="./${name}_bg.wasm" crossorigin="anonymous" integrity="${sri(wasmBytes)}" as="fetch" type="application/wasm">`;
  return loader + preload;
}

async function hashedCopy(href) {
  const bytes = await readFile(join(root, href));
  const ext = extname(href);
  const name = `${basename(href, ext)}-${hex(bytes)}${ext}`;
  await writeFile(join(staging, name), bytes);
  return { name, integrity: sri(bytes) };
}

for (const tag of tags) {
  const a = attrsOf(tag);
  if (tag.startsWith('<script')) {
    const { name, integrity } = await hashedCopy(a.src);
    const keep = Object.entries(a)
      .filter(([k]) => k !== 'data-trunk' && k !== 'src')
      .map(([k, v]) => (v === '' ? ` ${k}` : ` ${k}="${v}"`))
      .join('');
    out.set(tag, `<script src="./${name}"${keep} integrity="${integrity}"></script>`);
    continue;
  }
  switch (a.rel) {
    case 'rust':
      out.set(tag, await rustApp(a));
      break;
    case 'css': {
      const { name, integrity } = await hashedCopy(a.href);
      out.set(tag, `<link rel="stylesheet" href="./${name}" integrity="${integrity}"/>`);
      break;
    }
    case 'copy-dir':
      await cp(join(root, a.href), join(staging, basename(a.href)), { recursive: true });
      out.set(tag, '');
      break;
    case 'copy-file':
      await cp(join(root, a.href), join(staging, basename(a.href)));
      out.set(tag, '');
      break;
    default:
      fail(`index.html: data-trunk rel="${a.rel}" is not built by this script`);
  }
}
html = html.replace(tagRe, (tag) => out.get(tag));
await writeFile(join(staging, 'index.html'), html);

run('node', [join(root, 'scripts/post-build.mjs'), staging], 'CSP hashes and service-worker precache');
await rm(dist, { recursive: true, force: true });
await rename(staging, dist);
const files = await readdir(dist);
console.log(`build: ${dist} (${files.length} entries)`);
