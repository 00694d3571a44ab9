// A small static server for dist/ on 127.0.0.1 (random port), used by the
// end-to-end tests. Sends application/wasm, no caching, 403 outside the root.
// `prefix` serves the directory under a sub-path (like a project page on a
// static host): /prefix redirects to /prefix/, anything outside it is a 404.
// `requests` lists the paths asked for, so a test can tell whether the
// network was used at all.
import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep } from 'node:path';

const TYPES = {
  '.html': 'text/html; charset=utf-8', '.js': 'text/javascript', '.mjs': 'text/javascript',
  '.wasm': 'application/wasm', '.css': 'text/css', '.json': 'application/json',
  '.yaml': 'text/yaml', '.jsonl': 'application/jsonl', '.png': 'image/png', '.svg': 'image/svg+xml',
  '.webmanifest': 'application/manifest+json',
};

export async function serve(root, { prefix = '/' } = {}) {
  const base = resolve(root);
  const mount = `/${prefix.split('/').filter(Boolean).join('/')}/`.replace('//', '/');
  const requests = [];
  const server = createServer(async (req, res) => {
    try {
      let path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
      requests.push(path);
      if (mount !== '/' && path === mount.slice(0, -1)) { res.writeHead(301, { location: mount }).end(); return; }
      if (!path.startsWith(mount)) { res.writeHead(404).end(); return; }
      path = path.slice(mount.length - 1);
      let file = normalize(join(base, path));
      if (file !== base && !file.startsWith(base + sep)) { res.writeHead(403).end(); return; }
      if ((await stat(file).catch(() => null))?.isDirectory()) file = join(file, 'index.html');
      const body = await readFile(file);
      res.writeHead(200, { 'content-type': TYPES[extname(file)] ?? 'application/octet-stream', 'cache-control': 'no-store' });
      res.end(body);
    } catch {
      res.writeHead(404).end();
    }
  });
  await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
  return {
    url: `http://127.0.0.1:${server.address().port}${mount}`,
    requests,
    // Drops open keep-alive connections too: after close() the server is really gone.
    close: () => new Promise((ok) => { server.close(ok); server.closeAllConnections(); }),
  };
}
