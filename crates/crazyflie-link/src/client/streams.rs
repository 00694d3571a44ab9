//! The Lighthouse angle streams on the localization port: per-base-station angles
//! (type 10, `locSrv.enLhAngleStream`) and matched groups (type 12, firmware ≥ 2025.09).
//! Wire format: `lhgeo_crazyflie_protocol::localization`.

use std::collections::BTreeMap;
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

/// One matched-stream group: simultaneous angles of several base stations.
#[derive(Clone, Debug, PartialEq)]
pub struct MatchedGroup {
    /// Clock time the group completed.
    pub time: Duration,
    /// Firmware group id (wraps mod 16).
    pub group_id: u8,
    /// Angles by base-station slot.
    pub angles: BTreeMap<u8, AngleStreamPacket>,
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

    /// but before the enable, so the first group already uses them. Needs firmware 2025.09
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

    /// Matched-stream groups (type 12, firmware ≥ 2025.09): angles of ≥ 2 base stations
    /// captured within a few ms — simultaneous samples for geometry estimation. As cflib's
    /// sweep-angle reader: a group is yielded when all its `bs_count` packets arrived, or —
    /// when the next group starts — if it has at least [`super::ClientOptions::matched_min_bs`]
    /// stations (the firmware drops best-effort packets when its queue is full).
    pub fn matched_stream(&self) -> LocalBoxStream<'static, MatchedGroup> {
        let clock = self.clock.clone();
        let min_bs = self.opts.matched_min_bs.max(1) as usize;
        // (group id, its packets, already yielded)
        let mut current: Option<(u8, BTreeMap<u8, AngleStreamPacket>, bool)> = None;
        self.subscribe(Port::LOCALIZATION, GENERIC_CHANNEL, Some(LocPacketType::MatchedAngleStream as u8))
            .flat_map(move |p| {
                let mut out = Vec::new();
                if let Ok(m) = MatchedAngleStreamPacket::decode(p.data()) {
                    let pkt = m.angles;
                    let now = clock.now();
                    let group = |id: u8, angles: &BTreeMap<u8, AngleStreamPacket>| MatchedGroup {
                        time: now,
                        group_id: id,
                        angles: angles.clone(),
                    };
                    match &mut current {
                        Some((g, map, _)) if *g == m.group_id => {
                            map.insert(pkt.base_station, pkt);
                        }
                        _ => {
                            if let Some((g, map, false)) = &current {
                                if map.len() >= min_bs {
                                    out.push(group(*g, map));
                                }
                            }
                            current = Some((m.group_id, [(pkt.base_station, pkt)].into(), false));
                        }
                    }
                    if let Some((g, map, done)) = &mut current {
                        if !*done && map.len() >= m.bs_count as usize {
                            out.push(group(*g, map));
                            *done = true;
                        }
                    }
                }
                futures::stream::iter(out)
            })
            .boxed_local()
    }
}
