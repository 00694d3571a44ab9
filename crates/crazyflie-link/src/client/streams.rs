//! The Lighthouse angle streams on the localization port: per-base-station angles
//! (type 10, `locSrv.enLhAngleStream`) and matched groups (type 12, firmware ≥ 2025.09).
//! Wire format: `lhgeo_crazyflie_protocol::localization`.

use std::time::Duration;

use futures::stream::LocalBoxStream;
use futures::StreamExt;
use lhgeo_crazyflie_protocol::crtp::{Feature, Port};
use lhgeo_crazyflie_protocol::localization::{
    AngleStreamPacket, LocPacketType, MatchedAngleStreamPacket, GENERIC_CHANNEL, PARAM_ANGLE_STREAM,
    PARAM_MATCHED_MAX_TIME, PARAM_MATCHED_MIN_BS, PARAM_MATCHED_STREAM,
};

use super::Crazyflie;
use crate::error::ClientError;
use crate::proto::Value;

/// A decoded angle-stream packet with its receive time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleSample {
    /// Clock time when the packet arrived.
    pub time: Duration,
    /// The packet, as the codec decodes it (`sensor_angles()` gives the LH1-equivalent angles).
    pub packet: AngleStreamPacket,
}

/// A decoded matched-stream packet (type 12) with its receive time: one base station's
/// angles and the firmware group they belong to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatchedSample {
    /// Clock time when the packet arrived.
    pub time: Duration,
    /// The packet, as the codec decodes it.
    pub packet: MatchedAngleStreamPacket,
}

fn name((group, name): (&str, &str)) -> String {
    format!("{group}.{name}")
}

impl Crazyflie {
    /// Turn the angle stream on/off (`locSrv.enLhAngleStream`); polls at full rate while on.
    pub async fn set_angle_stream(&self, on: bool) -> Result<(), ClientError> {
        self.param_set(&name(PARAM_ANGLE_STREAM), Value::U8(on as u8)).await?;
        self.conn.set_fast_poll(on);
        Ok(())
    }

    /// Decoded angle-stream packets from now on. (Averaging them into a sample is
    /// `lhgeo_formats::grouping`'s job: one robust average for the page and the CLI.)
    pub fn angle_stream(&self) -> LocalBoxStream<'static, AngleSample> {
        let clock = self.clock.clone();
        self.subscribe(Port::LOCALIZATION, GENERIC_CHANNEL, Some(LocPacketType::AngleStream as u8))
            .filter_map(move |p| {
                let s =
                    AngleStreamPacket::decode(p.data()).ok().map(|packet| AngleSample { time: clock.now(), packet });
                futures::future::ready(s)
            })
            .boxed_local()
    }

    /// Turn the matched stream on for `groups` groups (`locSrv.enLhMtchStm`), or off with 0.
    /// As cflib does, every start first writes `locSrv.minBsLhMtchStm` and
    /// `locSrv.maxTimeLhMtchStm` from [`crate::ClientOptions`] (firmware defaults 2 and 25 ms),
    /// so an earlier session's settings cannot linger, and it writes them before the enable,
    /// so the first group already uses them. Needs firmware 2025.09
    /// (protocol 10): else [`ClientError::Unsupported`]. Polls at full rate while on.
    pub async fn set_matched_stream(&self, groups: u8) -> Result<(), ClientError> {
        self.require(Feature::MatchedAngleStream).await?;
        if groups != 0 {
            self.param_set(&name(PARAM_MATCHED_MIN_BS), Value::U8(self.opts.matched_min_bs)).await?;
            self.param_set(&name(PARAM_MATCHED_MAX_TIME), Value::U8(self.opts.matched_max_time_ms)).await?;
        }
        self.param_set(&name(PARAM_MATCHED_STREAM), Value::U8(groups)).await?;
        self.conn.set_fast_poll(groups != 0);
        Ok(())
    }

    /// Matched-stream packets (type 12, firmware ≥ 2025.09) from now on: per packet one base
    /// station's angles and its firmware group (id, station count), the stations of a group
    /// captured within a few ms. Grouping them into samples is
    /// `lhgeo_formats::grouping::group_matched`'s job, cflib's sweep-angle reader rule (a
    /// group counts when all its packets arrived or, when the next group starts, if it has
    /// enough stations: the firmware drops best-effort packets when its queue is full), one
    /// grouping for the page, the CLI and the stream logs.
    pub fn matched_stream(&self) -> LocalBoxStream<'static, MatchedSample> {
        let clock = self.clock.clone();
        self.subscribe(Port::LOCALIZATION, GENERIC_CHANNEL, Some(LocPacketType::MatchedAngleStream as u8))
            .filter_map(move |p| {
                let s = MatchedAngleStreamPacket::decode(p.data())
                    .ok()
                    .map(|packet| MatchedSample { time: clock.now(), packet });
                futures::future::ready(s)
            })
            .boxed_local()
    }
}
