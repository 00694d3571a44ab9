//! Bounds-checked little-endian reader and writer helpers (crate-private).

use crate::error::{ProtocolError, Result};

/// A cursor over received bytes; every read is bounds-checked.
pub(crate) struct Reader<'a> {
    what: &'static str,
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(what: &'static str, data: &'a [u8]) -> Self {
        Reader { what, data, pos: 0 }
    }

    pub(crate) fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    pub(crate) fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        let end = self.pos.checked_add(n).ok_or(ProtocolError::Truncated {
            what: self.what,
            expected: usize::MAX,
            got: self.data.len(),
        })?;
        let s = self.data.get(self.pos..end).ok_or(ProtocolError::Truncated {
            what: self.what,
            expected: end,
            got: self.data.len(),
        })?;
        self.pos = end;
        Ok(s)
    }

    pub(crate) fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let s = self.bytes(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    pub(crate) fn u8(&mut self) -> Result<u8> {
        Ok(self.array::<1>()?[0])
    }

    pub(crate) fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    pub(crate) fn u24(&mut self) -> Result<u32> {
        let [a, b, c] = self.array::<3>()?;
        Ok(u32::from_le_bytes([a, b, c, 0]))
    }

    pub(crate) fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub(crate) fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array()?))
    }

    /// The rest of the input.
    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let s = self.data.get(self.pos..).unwrap_or(&[]);
        self.pos = self.data.len();
        s
    }

    /// Expects a specific byte (a command/type code).
    pub(crate) fn expect(&mut self, value: u8) -> Result<()> {
        let offset = self.pos;
        let found = self.u8()?;
        if found == value {
            Ok(())
        } else {
            Err(ProtocolError::UnexpectedByte { what: self.what, offset, found })
        }
    }

    /// A NUL-terminated ASCII string (the NUL is consumed, not returned).
    pub(crate) fn cstr(&mut self) -> Result<String> {
        let rest = self.data.get(self.pos..).unwrap_or(&[]);
        let nul = rest.iter().position(|&b| b == 0).ok_or(ProtocolError::InvalidString { what: self.what })?;
        let s = rest.get(..nul).unwrap_or(&[]);
        if !s.is_ascii() {
            return Err(ProtocolError::InvalidString { what: self.what });
        }
        self.pos += nul + 1;
        Ok(s.iter().map(|&b| b as char).collect())
    }

    /// Errors if bytes are left over.
    pub(crate) fn finish(&self) -> Result<()> {
        if self.remaining() == 0 {
            Ok(())
        } else {
            Err(ProtocolError::TooLong { what: self.what, max: self.pos, got: self.data.len() })
        }
    }
}

/// Checks a string for use as a NUL-terminated wire string.
pub(crate) fn check_cstr(what: &'static str, s: &str) -> Result<()> {
    if s.is_ascii() && !s.as_bytes().contains(&0) {
        Ok(())
    } else {
        Err(ProtocolError::InvalidString { what })
    }
}

/// Appends a NUL-terminated string (caller validated it with [`check_cstr`]).
pub(crate) fn put_cstr(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(s.as_bytes());
    out.push(0);
}

/// Errors if `len > max`.
pub(crate) fn check_max(what: &'static str, max: usize, got: usize) -> Result<()> {
    if got > max {
        Err(ProtocolError::TooLong { what, max, got })
    } else {
        Ok(())
    }
}
