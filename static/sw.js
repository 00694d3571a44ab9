// Service worker: keeps the whole app (page, solver worker, demo session)
// in one versioned cache so that after the first visit it opens, solves and
// connects the simulated Crazyflie with the network off.
//
// VERSION and PRECACHE are written by the build's post-build step
// (scripts/post-build.mjs): the list of every file the build emitted, and a
// digest of their contents. A new build therefore changes this file's bytes,
// the browser installs the new worker, and the old cache is dropped.
// Paths are relative to this file, so the app works under any sub-path.
const VERSION = 'unbuilt';
const PRECACHE = [];
const CACHE = `lhgeo-${VERSION}`;

self.addEventListener('install', (event) => {
  event.waitUntil((async () => {
    const cache = await caches.open(CACHE);
    await Promise.all(PRECACHE.map(async (path) => {
      // 'reload' skips the HTTP cache, so a new version never mixes in old files.
      const res = await fetch(path, { cache: 'reload' });
      if (!res.ok) throw new Error(`precaching ${path}: HTTP ${res.status}`);
      // A host may answer ./ with a redirect to index.html; a redirected
      // response cannot answer a navigation, so keep only its body.
      await cache.put(path, res.redirected ? new Response(await res.blob(), { headers: res.headers }) : res);
    }));
    await self.skipWaiting();
  })());
});

self.addEventListener('activate', (event) => {
  event.waitUntil((async () => {
    for (const key of await caches.keys()) {
      if (key.startsWith('lhgeo-') && key !== CACHE) await caches.delete(key);
    }
    await self.clients.claim();
  })());
});

self.addEventListener('fetch', (event) => {
  const req = event.request;
  // Only this app's own files; anything else (there should be nothing) goes
  // to the network untouched and the page's CSP decides about it.
  if (req.method !== 'GET' || new URL(req.url).origin !== self.location.origin) return;
  event.respondWith(cacheFirst(req));
});

async function cacheFirst(req) {
  const cache = await caches.open(CACHE);
  const hit = await cache.match(req, { ignoreSearch: req.mode === 'navigate' });
  if (hit) return hit;
  try {
    const res = await fetch(req);
    // Same-origin files the precache list did not name are kept too.
    if (res.status === 200 && res.type === 'basic') cache.put(req, res.clone()).catch(() => {});
    return res;
  } catch (err) {
    // Offline: any page inside the scope is the app.
    if (req.mode === 'navigate') {
      const shell = await cache.match('./');
      if (shell) return shell;
    }
    throw err;
  }
}
