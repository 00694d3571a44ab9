// Registers the service worker (sw.js) that lets the app run offline. The
// relative URL puts it, and its scope, in the directory the page is served
// from, on any host and under any sub-path. Registering after `load` keeps it
// off the first paint's critical path.
if ('serviceWorker' in navigator && window.isSecureContext) {
  addEventListener('load', () => {
    navigator.serviceWorker.register('sw.js').catch((e) => console.warn(`lhgeo: no offline cache (${e})`));
  });
}
