//! Link URIs: `radio://<dongle>/<channel>/<rate>/<address>[?options]` and
//! `usb://<index or serial>` (radio spec §2.1).

use std::fmt;
use std::time::Duration;

use crate::proto::DataRate;
use lhgeo_crazyflie_protocol::usb::{RadioAddress, RadioChannel};

/// A parsed link URI.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LinkUri {
    /// Over a Crazyradio.
    Radio(RadioUri),
    /// Direct USB cable to the Crazyflie.
    Usb {
        /// Device index (`usb://0`) or serial string.
        device: DeviceSelector,
    },
}

/// Which USB device: by index among matching devices, or by serial.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DeviceSelector {
    /// Position among matching devices (0 = first).
    Index(u32),
    /// USB serial number string.
    Serial(String),
}

/// A `radio://` URI.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RadioUri {
    /// Which Crazyradio.
    pub dongle: DeviceSelector,
    /// Channel 0–125 (Crazyradio 2.0: 0–100).
    pub channel: u8,
    /// Data rate.
    pub datarate: DataRate,
    /// 5-byte address in written order.
    pub address: [u8; 5],
    /// Safelink (default on).
    pub safelink: bool,
    /// Drop empty acks instead of delivering them as null packets (default on).
    pub ack_filter: bool,
    /// Link-loss timeout (default 1000 ms).
    pub timeout: Duration,
}

impl Default for RadioUri {
    fn default() -> Self {
        RadioUri {
            dongle: DeviceSelector::Index(0),
            channel: RadioChannel::CRAZYFLIE_DEFAULT.get(),
            datarate: DataRate::Rate2M,
            address: RadioAddress::DEFAULT.0,
            safelink: true,
            ack_filter: true,
            timeout: Duration::from_millis(1000),
        }
    }
}

/// Why a URI did not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum UriError {
    /// Not `radio://` or `usb://`.
    #[error("unknown URI scheme in {0:?}")]
    UnknownScheme(String),
    /// A path segment is missing.
    #[error("missing {0} in URI")]
    Missing(&'static str),
    /// Channel not a number in 0–125.
    #[error("invalid channel {0:?}")]
    Channel(String),
    /// Not 250K/1M/2M.
    #[error("invalid data rate {0:?}")]
    DataRate(String),
    /// Not ≤ 10 hex digits.
    #[error("invalid address {0:?}")]
    Address(String),
    /// Unknown option or bad option value.
    #[error("invalid option {0:?}")]
    Option(String),
    /// Extra path segments.
    #[error("trailing segments in URI: {0:?}")]
    Trailing(String),
}

fn selector(s: &str) -> DeviceSelector {
    match s.parse::<u32>() {
        Ok(i) if s.len() < 10 => DeviceSelector::Index(i),
        _ => DeviceSelector::Serial(s.to_string()),
    }
}

impl std::str::FromStr for LinkUri {
    type Err = UriError;
    fn from_str(s: &str) -> Result<Self, UriError> {
        if let Some(rest) = s.strip_prefix("usb://") {
            if rest.is_empty() {
                return Err(UriError::Missing("device"));
            }
            return Ok(LinkUri::Usb { device: selector(rest) });
        }
        let rest = s.strip_prefix("radio://").ok_or_else(|| UriError::UnknownScheme(s.to_string()))?;
        let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
        let mut seg = path.split('/');
        let dongle = match seg.next() {
            Some(d) if !d.is_empty() => selector(d),
            _ => return Err(UriError::Missing("dongle")),
        };
        let mut uri = RadioUri { dongle, ..RadioUri::default() };
        let ch = seg.next().filter(|c| !c.is_empty()).ok_or(UriError::Missing("channel"))?;
        uri.channel = ch.parse::<u8>().ok().filter(|&c| c <= 125).ok_or_else(|| UriError::Channel(ch.to_string()))?;
        if let Some(r) = seg.next().filter(|r| !r.is_empty()) {
            uri.datarate = match r.to_ascii_uppercase().as_str() {
                "250K" => DataRate::Rate250K,
                "1M" => DataRate::Rate1M,
                "2M" => DataRate::Rate2M,
                _ => return Err(UriError::DataRate(r.to_string())),
            };
        }
        if let Some(a) = seg.next().filter(|a| !a.is_empty()) {
            if a.len() > 10 || !a.chars().all(|c| c.is_ascii_hexdigit()) {
                return Err(UriError::Address(a.to_string()));
            }
            let v = u64::from_str_radix(a, 16).map_err(|_| UriError::Address(a.to_string()))?;
            let be = v.to_be_bytes();
            uri.address.copy_from_slice(&be[3..8]);
        }
        let trailing: Vec<&str> = seg.filter(|s| !s.is_empty()).collect();
        if !trailing.is_empty() {
            return Err(UriError::Trailing(trailing.join("/")));
        }
        for opt in query.split('&').filter(|o| !o.is_empty()) {
            let (k, v) = opt.split_once('=').ok_or_else(|| UriError::Option(opt.to_string()))?;
            let flag = || match v {
                "0" => Ok(false),
                "1" => Ok(true),
                _ => Err(UriError::Option(opt.to_string())),
            };
            match k {
                "safelink" => uri.safelink = flag()?,
                "ackfilter" => uri.ack_filter = flag()?,
                "timeout" => {
                    uri.timeout = Duration::from_millis(v.parse().map_err(|_| UriError::Option(opt.to_string()))?)
                }
                _ => return Err(UriError::Option(opt.to_string())),
            }
        }
        Ok(LinkUri::Radio(uri))
    }
}

impl fmt::Display for DeviceSelector {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DeviceSelector::Index(i) => write!(f, "{i}"),
            DeviceSelector::Serial(s) => f.write_str(s),
        }
    }
}

impl fmt::Display for RadioUri {
    /// Canonical form; options only when they differ from the defaults.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "radio://{}/{}/{}/", self.dongle, self.channel, self.datarate.as_str())?;
        for b in self.address {
            write!(f, "{b:02X}")?;
        }
        let d = RadioUri::default();
        let mut opts = Vec::new();
        if self.safelink != d.safelink {
            opts.push(format!("safelink={}", self.safelink as u8));
        }
        if self.ack_filter != d.ack_filter {
            opts.push(format!("ackfilter={}", self.ack_filter as u8));
        }
        if self.timeout != d.timeout {
            opts.push(format!("timeout={}", self.timeout.as_millis()));
        }
        if !opts.is_empty() {
            write!(f, "?{}", opts.join("&"))?;
        }
        Ok(())
    }
}

impl fmt::Display for LinkUri {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LinkUri::Radio(r) => r.fmt(f),
            LinkUri::Usb { device } => write!(f, "usb://{device}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_default_radio_uri() {
        let u: LinkUri = "radio://0/80/2M/E7E7E7E7E7".parse().unwrap();
        assert_eq!(u, LinkUri::Radio(RadioUri::default()));
        assert_eq!(u.to_string(), "radio://0/80/2M/E7E7E7E7E7");
    }

    #[test]
    fn pads_address_and_parses_options() {
        let LinkUri::Radio(u) = "radio://1/10/250k/1?safelink=0&timeout=250".parse().unwrap() else { panic!() };
        assert_eq!(u.address, [0, 0, 0, 0, 1]);
        assert_eq!(
            (u.channel, u.datarate, u.safelink, u.timeout),
            (10, DataRate::Rate250K, false, Duration::from_millis(250))
        );
        assert_eq!(u.dongle, DeviceSelector::Index(1));
        assert_eq!(u.to_string(), "radio://1/10/250K/0000000001?safelink=0&timeout=250");
    }

    #[test]
    fn usb_and_errors() {
        assert_eq!("usb://0".parse::<LinkUri>().unwrap(), LinkUri::Usb { device: DeviceSelector::Index(0) });
        assert_eq!("radio://0/126/2M".parse::<LinkUri>(), Err(UriError::Channel("126".into())));
        assert_eq!("radio://0/80/3M".parse::<LinkUri>(), Err(UriError::DataRate("3M".into())));
        assert_eq!("radio://0/80/2M/E7E7E7E7E7E7".parse::<LinkUri>(), Err(UriError::Address("E7E7E7E7E7E7".into())));
        assert!(matches!("tcp://x".parse::<LinkUri>(), Err(UriError::UnknownScheme(_))));
        assert!(matches!("radio://0/80/2M/E7?foo=1".parse::<LinkUri>(), Err(UriError::Option(_))));
    }
}
