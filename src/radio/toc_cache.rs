//! The link crate's [`TocCache`] over `localStorage` (hex-encoded bytes), so
//! a reconnect to the same firmware skips the TOC download.

use lhgeo_crazyflie_link::client::{TocCache, TocKey};

/// TOCs in `window.localStorage`, keyed by [`TocKey::storage_key`].
/// Without storage (private mode, blocked) it silently caches nothing.
pub struct LocalStorageTocCache {
    storage: Option<web_sys::Storage>,
}

impl LocalStorageTocCache {
    /// The page's localStorage.
    pub fn new() -> Self {
        LocalStorageTocCache { storage: web_sys::window().and_then(|w| w.local_storage().ok().flatten()) }
    }
}

impl Default for LocalStorageTocCache {
    fn default() -> Self {
        Self::new()
    }
}

fn to_hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn from_hex(s: &str) -> Option<Vec<u8>> {
    if s.len() % 2 != 0 {
        return None;
    }
    (0..s.len()).step_by(2).map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok()).collect()
}

impl TocCache for LocalStorageTocCache {
    fn get(&self, key: &TocKey) -> Option<Vec<u8>> {
        let s = self.storage.as_ref()?.get_item(&key.storage_key()).ok()??;
        from_hex(&s)
    }
    fn put(&self, key: &TocKey, bytes: &[u8]) {
        if let Some(s) = &self.storage {
            // Quota errors only cost a re-download next time.
            let _ = s.set_item(&key.storage_key(), &to_hex(bytes));
        }
    }
}
