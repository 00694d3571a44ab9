//! One entry point for everything the Crazyflie sends: [`Incoming::decode`] routes a
//! downlink packet by port and channel to the subsystem decoder. A dispatcher can match
//! on the result instead of on raw port numbers.

use crate::crtp::platform::{VersionReply, VERSION_CHANNEL};
use crate::crtp::{CrtpPacket, Port};
use crate::error::Result;
use crate::localization::{LocPacket, GENERIC_CHANNEL};
use crate::log::{LogControlReply, LogData, LogTocReply};
use crate::mem::MemReply;
use crate::param::{MiscReply, ReadReply, TocReply};
use crate::wire::Reader;

/// A decoded downlink packet.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Incoming {
    /// 0:0 console text (ASCII, possibly a partial line; invalid bytes replaced).
    Console(String),
    /// 2:0.
    ParamToc(TocReply),
    /// 2:1.
    ParamRead(ReadReply),
    /// 2:2: an echo `[id, value…]` or `[id, 2]`; interpret with
    /// [`crate::param::ParamWrite::decode_reply`].
    ParamWrite {
        /// Id of the write answered.
        id: u16,
        /// The whole payload.
        data: Vec<u8>,
    },
    /// 2:3.
    ParamMisc(MiscReply),
    /// 4:*.
    Mem(MemReply),
    /// 5:0.
    LogToc(LogTocReply),
    /// 5:1.
    LogControl(LogControlReply),
    /// 5:2.
    LogData(LogData),
    /// 6:1.
    Localization(LocPacket),
    /// 13:1.
    Platform(VersionReply),
    /// Anything else (other ports/channels, null packets), undecoded.
    Other(CrtpPacket),
}

impl Incoming {
    /// Decodes a packet received from the Crazyflie. `Err` if a known port/channel
    /// carries a malformed payload.
    pub fn decode(p: &CrtpPacket) -> Result<Incoming> {
        let d = p.data();
        let ch = p.channel().get();
        Ok(match p.port() {
            Port::CONSOLE if ch == 0 => Incoming::Console(String::from_utf8_lossy(d).into_owned()),
            Port::PARAM => match ch {
                0 => Incoming::ParamToc(TocReply::decode(d)?),
                1 => Incoming::ParamRead(ReadReply::decode(d)?),
                2 => {
                    let id = Reader::new("param write reply", d).u16()?;
                    Incoming::ParamWrite { id, data: d.to_vec() }
                }
                _ => Incoming::ParamMisc(MiscReply::decode(d)?),
            },
            Port::MEM => Incoming::Mem(MemReply::decode(p)?),
            Port::LOG => match ch {
                0 => Incoming::LogToc(LogTocReply::decode(d)?),
                1 => Incoming::LogControl(LogControlReply::decode(d)?),
                2 => Incoming::LogData(LogData::decode(d)?),
                _ => Incoming::Other(p.clone()),
            },
            Port::LOCALIZATION if p.channel() == GENERIC_CHANNEL => Incoming::Localization(LocPacket::decode(d)?),
            Port::PLATFORM if p.channel() == VERSION_CHANNEL => Incoming::Platform(VersionReply::decode(d)?),
            _ => Incoming::Other(p.clone()),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localization::PersistReply;

    fn dec(bytes: &[u8]) -> Incoming {
        Incoming::decode(&CrtpPacket::try_from(bytes).unwrap()).unwrap()
    }

    #[test]
    fn routes_by_port_and_channel() {
        assert_eq!(dec(b"\x00hello\n"), Incoming::Console("hello\n".into()));
        assert!(matches!(dec(&[0x20, 0x03, 1, 0, 0, 0, 0, 0]), Incoming::ParamToc(TocReply::Info(_))));
        assert!(matches!(dec(&[0x21, 5, 0, 0, 1]), Incoming::ParamRead(ReadReply { id: 5, .. })));
        assert_eq!(dec(&[0x22, 5, 0, 1]), Incoming::ParamWrite { id: 5, data: vec![5, 0, 1] });
        assert!(matches!(dec(&[0x23, 0x01, 5, 0, 0]), Incoming::ParamMisc(MiscReply::ValueUpdated(_))));
        assert!(matches!(dec(&[0x40, 0x01, 3]), Incoming::Mem(MemReply::Count(_))));
        assert!(matches!(dec(&[0x51, 0x05, 0, 0]), Incoming::LogControl(_)));
        assert!(matches!(dec(&[0x52, 1, 0, 0, 0, 7]), Incoming::LogData(LogData { block: 1, .. })));
        assert_eq!(dec(&[0x61, 0x0B, 1]), Incoming::Localization(LocPacket::PersistReply(PersistReply { result: 1 })));
        assert_eq!(dec(&[0xD1, 0x00, 12, 0, 0, 0]), Incoming::Platform(VersionReply::ProtocolVersion(12)));
        assert!(matches!(dec(&[0xF3]), Incoming::Other(_)));
        assert!(matches!(dec(&[0x60, 1, 2]), Incoming::Other(_)));
        assert!(Incoming::decode(&CrtpPacket::try_from(&[0x61][..]).unwrap()).is_err());
    }
}
