//! Shared pieces of the param and log TOCs: item strings, CRC, cache key.

use crate::error::{ProtocolError, Result};
use crate::wire::{check_cstr, put_cstr, Reader};

/// Version byte of the TOC cache format of this crate (part of [`TocCacheKey`]).
pub const TOC_CACHE_VERSION: u8 = 1;

/// Group + name + 2 NULs must fit this many bytes (the firmware asserts it at boot).
pub const MAX_ITEM_NAME_BYTES: usize = 26;

/// Cache key of a downloaded TOC: the cache format version and the TOC CRC. Same key ⇒
/// same ids and types (for one kind of TOC; keep param and log caches apart).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TocCacheKey {
    /// CRC from the TOC info reply.
    pub crc: u32,
}

impl TocCacheKey {
    /// `[TOC_CACHE_VERSION, crc LE]`.
    pub fn to_bytes(self) -> [u8; 5] {
        let c = self.crc.to_le_bytes();
        [TOC_CACHE_VERSION, c[0], c[1], c[2], c[3]]
    }
}

impl core::fmt::Display for TocCacheKey {
    /// `v1-%08X`, e.g. `v1-DEADBEEF` (usable as a storage key).
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "v{}-{:08X}", TOC_CACHE_VERSION, self.crc)
    }
}

/// Validates group and name for a TOC item / SET_BY_NAME.
pub(crate) fn check_names(group: &str, name: &str) -> Result<()> {
    check_cstr("TOC group", group)?;
    check_cstr("TOC name", name)?;
    if group.is_empty() || name.is_empty() {
        return Err(ProtocolError::InvalidString { what: "TOC group/name (empty)" });
    }
    crate::wire::check_max("TOC group + name", MAX_ITEM_NAME_BYTES, group.len() + name.len() + 2)
}

pub(crate) fn read_names(r: &mut Reader) -> Result<(String, String)> {
    let g = r.cstr()?;
    let n = r.cstr()?;
    Ok((g, n))
}

pub(crate) fn put_names(out: &mut Vec<u8>, group: &str, name: &str) {
    put_cstr(out, group);
    put_cstr(out, name);
}

/// CRC-32 (IEEE 802.3, reflected, as zlib) of `data`, continuing from `crc` (start with 0).
pub fn crc32_update(crc: u32, data: &[u8]) -> u32 {
    let mut c = !crc;
    for &b in data {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
        }
    }
    !c
}

/// A TOC CRC for a simulator: CRC-32 chained over every item's type byte, group and
/// name, in id order. It has the property clients rely on (changes whenever ids, names
/// or types change); it does not reproduce the firmware's exact value.
pub fn toc_crc<'a>(items: impl IntoIterator<Item = (u8, &'a str, &'a str)>) -> u32 {
    items.into_iter().fold(0, |crc, (t, g, n)| {
        let crc = crc32_update(crc, &[t]);
        let crc = crc32_update(crc, g.as_bytes());
        crc32_update(crc, n.as_bytes())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32_check_value() {
        assert_eq!(crc32_update(0, b"123456789"), 0xCBF4_3926);
        assert_eq!(crc32_update(crc32_update(0, b"1234"), b"56789"), 0xCBF4_3926);
        let a = toc_crc([(0x08, "locSrv", "enLhAngleStream")]);
        let b = toc_crc([(0x48, "locSrv", "enLhAngleStream")]);
        assert_ne!(a, b);
    }

    #[test]
    fn cache_key_format_is_stable() {
        let k = TocCacheKey { crc: 0xDEAD_BEEF };
        assert_eq!(k.to_bytes(), [1, 0xEF, 0xBE, 0xAD, 0xDE]);
        assert_eq!(k.to_string(), "v1-DEADBEEF");
    }

    #[test]
    fn names_limits() {
        assert!(check_names("locSrv", "enLhAngleStream").is_ok());
        assert!(check_names("aaaaaaaaaaaa", "bbbbbbbbbbbb").is_ok()); // 26
        assert!(check_names("aaaaaaaaaaaa", "bbbbbbbbbbbbb").is_err()); // 27
        assert!(check_names("a\0", "b").is_err());
        assert!(check_names("", "b").is_err());
        assert!(check_names("grüppe", "b").is_err());
    }
}
