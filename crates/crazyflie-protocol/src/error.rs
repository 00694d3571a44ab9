//! The one error type of the protocol layer.
//!
//! Every decoder of device (or host) bytes returns [`ProtocolError`] instead of
//! panicking; every constructor of a validated wire value returns it for values
//! that the peer would reject or — worse — that would halt the Crazyflie.

/// Errors of the protocol layer: malformed bytes and invalid requests.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ProtocolError {
    /// Fewer bytes than the format needs.
    #[error("{what}: truncated, need {expected} bytes, got {got}")]
    Truncated {
        /// What was being decoded.
        what: &'static str,
        /// Bytes needed (at least).
        expected: usize,
        /// Bytes available.
        got: usize,
    },
    /// More bytes than the format or the peer allows.
    #[error("{what}: too long, at most {max} bytes, got {got}")]
    TooLong {
        /// What was being encoded or decoded.
        what: &'static str,
        /// Largest allowed length.
        max: usize,
        /// Actual length.
        got: usize,
    },
    /// A byte that identifies the message (command, type, header) has an unexpected value.
    #[error("{what}: unexpected byte {found:#04x} at offset {offset}")]
    UnexpectedByte {
        /// What was being decoded.
        what: &'static str,
        /// Offset of the byte in the input.
        offset: usize,
        /// The byte found.
        found: u8,
    },
    /// A numeric value outside the range the wire format or the device accepts.
    #[error("{what}: {value} is outside {min}..={max}")]
    OutOfRange {
        /// Which value.
        what: &'static str,
        /// The rejected value.
        value: u64,
        /// Smallest allowed value.
        min: u64,
        /// Largest allowed value.
        max: u64,
    },
    /// An unknown type code (param, log or memory value type).
    #[error("{what}: unknown type code {code:#04x}")]
    UnknownType {
        /// Which type table.
        what: &'static str,
        /// The code found.
        code: u8,
    },
    /// A string field is not NUL-terminated, contains NUL, or is not ASCII/UTF-8.
    #[error("{what}: invalid string")]
    InvalidString {
        /// Which string field.
        what: &'static str,
    },
    /// A memory id at or above the number of memories the Crazyflie reported
    /// (the firmware `ASSERT`s and halts on such a request).
    #[error("memory id {id} is not below the memory count {count}")]
    MemIdOutOfRange {
        /// The rejected id.
        id: u8,
        /// The reported number of memories.
        count: u8,
    },
    /// A value of the wrong type for a parameter or log variable.
    #[error("{what}: value of type {got} where {expected} is needed")]
    TypeMismatch {
        /// Which item.
        what: &'static str,
        /// Type the item has.
        expected: &'static str,
        /// Type of the supplied value.
        got: &'static str,
    },
    /// A request the peer would not answer or that is dangerous, e.g. a write to a
    /// read-only parameter (never answered) or a Crazyflie-USB request with wIndex 2
    /// (reboots into DFU).
    #[error("forbidden request: {what}")]
    Forbidden {
        /// Why it is refused.
        what: &'static str,
    },
    /// The Crazyflie answered with a non-zero status/result byte (usually an errno, see
    /// [`Errno::from_code`]).
    #[error("{what}: device status {status}")]
    DeviceStatus {
        /// Which operation.
        what: &'static str,
        /// The status byte.
        status: u8,
    },
    /// The Crazyflie's CRTP protocol version is older than this crate needs (TOC v2).
    #[error("CRTP protocol version {found} not supported (need at least {min})")]
    ProtocolVersionNotSupported {
        /// Lowest supported version.
        min: u8,
        /// Version reported by the Crazyflie.
        found: u8,
    },
    /// A request the addressed radio does not support (and might misinterpret).
    #[error("{what} is not supported by this radio")]
    Unsupported {
        /// Which request.
        what: &'static str,
    },
}

/// Result alias of this crate.
pub type Result<T, E = ProtocolError> = core::result::Result<T, E>;

/// C errno values carried in result/status bytes of Crazyflie replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
#[non_exhaustive]
pub enum Errno {
    /// 1: operation not permitted.
    Eperm = 1,
    /// 2: no such entry.
    Enoent = 2,
    /// 5: I/O error (memory handler refused).
    Eio = 5,
    /// 7: argument list too long (log block too large).
    E2big = 7,
    /// 8: exec format error.
    Enoexec = 8,
    /// 12: out of memory (log).
    Enomem = 12,
    /// 13: permission denied (read-only param).
    Eacces = 13,
    /// 16: busy.
    Ebusy = 16,
    /// 17: already exists (log block id).
    Eexist = 17,
    /// 22: invalid argument.
    Einval = 22,
    /// 28: no space left.
    Enospc = 28,
}

impl Errno {
    /// The errno for a result byte, `None` for 0 and for unknown codes.
    pub fn from_code(code: u8) -> Option<Errno> {
        Some(match code {
            1 => Errno::Eperm,
            2 => Errno::Enoent,
            5 => Errno::Eio,
            7 => Errno::E2big,
            8 => Errno::Enoexec,
            12 => Errno::Enomem,
            13 => Errno::Eacces,
            16 => Errno::Ebusy,
            17 => Errno::Eexist,
            22 => Errno::Einval,
            28 => Errno::Enospc,
            _ => return None,
        })
    }

    /// The wire code.
    pub fn code(self) -> u8 {
        self as u8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errno_codes_round_trip() {
        for code in 0..=255u8 {
            if let Some(e) = Errno::from_code(code) {
                assert_eq!(e.code(), code);
            }
        }
        assert_eq!(Errno::from_code(5), Some(Errno::Eio));
        assert_eq!(Errno::from_code(0), None);
    }
}
