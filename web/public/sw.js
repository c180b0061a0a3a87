// Offline support: the app shell is cached on install, everything else same-origin (hashed assets,
// the wasm package, bundled HDRIs) the first time it is fetched; later loads come from the cache
// and refresh it in the background. Nothing a user opens or computes is sent anywhere.
const CACHE = 'envlight-v1';
self.addEventListener('install', (e) => {
  e.waitUntil(caches.open(CACHE).then((c) => c.addAll(['./', './index.html', './manifest.webmanifest', './icon.svg'])));
  self.skipWaiting();
});
self.addEventListener('activate', (e) => {
  e.waitUntil(
    caches.keys().then((keys) => Promise.all(keys.filter((k) => k !== CACHE).map((k) => caches.delete(k)))).then(() => self.clients.claim()),
  );
});
self.addEventListener('fetch', (e) => {
  const url = new URL(e.request.url);
  if (e.request.method !== 'GET' || url.origin !== location.origin) return;
  e.respondWith(
    caches.open(CACHE).then(async (c) => {
      const key = url.pathname.endsWith('/') ? './' : e.request;
      const hit = await c.match(key, { ignoreSearch: true });
      const net = fetch(e.request)
        .then((r) => {
          if (r.ok) c.put(key, r.clone());
          return r;
        })
        .catch(() => hit);
      return hit ?? net;
    }),
  );
});
