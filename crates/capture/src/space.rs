//! Space (and verification) samples from the live stream: a rolling buffer
//! of recent packets, and [`SpaceBuffer::take`] makes one sample from it the
//! moment the user asks (button, shortcut, gesture).
//!
//! Every station sends one plain packet (type 10) per rotation, ≈ 20 ms, at
//! its own phase; the packets of one deck pose are those within a short
//! window (`window_s`, 10 ms: a deck carried at 0.5 m/s moves 5 mm in it).
//! `take` looks at the last `lookback_s` and picks, among the windows that
//! start at a packet and have closed (`start + window_s ≤ now`), the one with
//! the most stations, the newest among equals. Within a window a later
//! packet of a station replaces an earlier one, as `group_by_time` does, so
//! re-reading the sample's packets from a stream log gives the same angles.
//!
//! When the firmware's matched stream is on (type-12 packets), its groups
//! are used instead (`lhgeo_formats::grouping::group_matched`): the firmware
//! grouped them from its own clock, which radio jitter cannot blur.

use std::collections::{BTreeMap, BTreeSet, VecDeque};

use lhgeo_formats::grouping::{finite_angles, group_matched};
use lhgeo_formats::{AnglePacket, GroupingOptions};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, BsVectors, Sample, SampleRole};
use serde::{Deserialize, Serialize};

use crate::outcome::{check_stations, Captured, Refusal, StationCount};

/// Parameters of space samples. Serde-friendly; missing fields take the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpaceOptions {
    /// Grouping window of plain packets, s. Default 0.010.
    pub window_s: f64,
    /// How far back `take` looks, s. Default 0.3 (the deck was where the
    /// user pressed; older packets may be from elsewhere).
    pub lookback_s: f64,
    /// How long the buffer keeps packets, s. Default 2.0.
    pub keep_s: f64,
    /// Stations a sample needs. Default 2.
    pub min_stations: usize,
    /// Use matched-stream groups when there are any. Default true.
    pub prefer_matched: bool,
}

impl Default for SpaceOptions {
    fn default() -> Self {
        SpaceOptions { window_s: 0.010, lookback_s: 0.3, keep_s: 2.0, min_stations: 2, prefer_matched: true }
    }
}

/// One candidate group of packets.
pub(crate) struct Window {
    pub start_s: f64,
    pub angles: BTreeMap<BsId, BsVectors>,
    pub packets: Vec<AnglePacket>,
}

fn better(a: &Window, b: &Option<Window>) -> bool {
    match b {
        None => true,
        Some(b) => (a.angles.len(), a.start_s) > (b.angles.len(), b.start_s),
    }
}

/// The best closed window of `recent` (time order, finite) at `now_s`:
/// matched groups when present and preferred, else plain time windows.
pub(crate) fn best_window(recent: &[AnglePacket], now_s: f64, opts: &SpaceOptions) -> Option<Window> {
    let matched: Vec<AnglePacket> = recent.iter().filter(|p| p.matched.is_some()).copied().collect();
    let mut best: Option<Window> = None;
    if opts.prefer_matched && !matched.is_empty() {
        let g = GroupingOptions { min_bs: 1, ..GroupingOptions::default() };
        let groups = group_matched(&matched, SampleRole::Space, &g);
        let starts: Vec<f64> = groups.iter().map(|s| s.time_s.unwrap_or(f64::NEG_INFINITY)).collect();
        for (k, s) in groups.into_iter().enumerate() {
            let from = starts[k];
            let to = starts.get(k + 1).copied().unwrap_or(f64::INFINITY);
            let packets: Vec<AnglePacket> =
                matched.iter().filter(|p| p.time_s >= from && p.time_s < to).copied().collect();
            let w = Window { start_s: from, angles: s.angles, packets };
            if better(&w, &best) {
                best = Some(w);
            }
        }
        return best;
    }
    let plain: Vec<&AnglePacket> = recent.iter().filter(|p| p.matched.is_none() || !opts.prefer_matched).collect();
    for (i, first) in plain.iter().enumerate() {
        let end = first.time_s + opts.window_s;
        if end > now_s {
            break;
        }
        let mut angles = BTreeMap::new();
        let mut packets = Vec::new();
        for p in plain[i..].iter().take_while(|p| p.time_s <= end) {
            angles.insert(p.bs, p.angles);
            packets.push(**p);
        }
        let w = Window { start_s: first.time_s, angles, packets };
        if better(&w, &best) {
            best = Some(w);
        }
    }
    best
}

/// Turn a chosen window into a capture result (one packet per station used).
pub(crate) fn captured_of(w: Window, role: SampleRole) -> Captured {
    let mut per_bs: BTreeMap<BsId, StationCount> = BTreeMap::new();
    for p in &w.packets {
        per_bs.entry(p.bs).or_default().received += 1;
    }
    for c in per_bs.values_mut() {
        c.used = 1;
        c.rejected = c.received - 1;
    }
    Captured {
        // The drone is held still for a captured sample: the static model
        // (no per-packet observations for the estimator's motion model).
        sample: Sample::new(role, w.angles, Some(w.start_s)),
        packets: w.packets,
        per_bs,
        warnings: Vec::new(),
    }
}

/// Rolling buffer of recent packets for space samples (module docs). State:
/// serde, `Clone`, `PartialEq`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SpaceBuffer {
    opts: SpaceOptions,
    packets: VecDeque<AnglePacket>,
    link_lost: bool,
}

impl SpaceBuffer {
    /// An empty buffer.
    pub fn new(opts: SpaceOptions) -> Self {
        SpaceBuffer { opts, packets: VecDeque::new(), link_lost: false }
    }

    /// The options.
    pub fn options(&self) -> &SpaceOptions {
        &self.opts
    }

    /// Add a packet (receive order). Packets with a non-finite time or angle
    /// are not kept: they cannot be placed in a window. A packet more than
    /// `keep_s` older than the newest one means the clock restarted (a new
    /// connection): the buffer starts over.
    pub fn push(&mut self, p: &AnglePacket) {
        if !(p.time_s.is_finite() && finite_angles(&p.angles)) {
            return;
        }
        self.link_lost = false;
        if self.packets.back().is_some_and(|last| p.time_s < last.time_s - self.opts.keep_s) {
            self.packets.clear();
        }
        // Keep time order even if the transport reorders slightly.
        let at = self.packets.iter().rposition(|q| q.time_s <= p.time_s).map_or(0, |i| i + 1);
        self.packets.insert(at, *p);
        let newest = self.packets.back().map_or(p.time_s, |q| q.time_s);
        while self.packets.front().is_some_and(|q| q.time_s < newest - self.opts.keep_s) {
            self.packets.pop_front();
        }
    }

    /// The link dropped: the buffer is emptied and [`SpaceBuffer::take`]
    /// refuses with [`Refusal::LinkLost`] until packets arrive again.
    pub fn link_lost(&mut self) {
        self.packets.clear();
        self.link_lost = true;
    }

    /// Forget every packet.
    pub fn clear(&mut self) {
        self.packets.clear();
    }

    /// Packets in the buffer, oldest first.
    pub fn packets(&self) -> impl Iterator<Item = &AnglePacket> {
        self.packets.iter()
    }

    /// Stations received in the last `lookback_s` before `now_s`: what the
    /// drone sees right now, for the live view.
    pub fn stations_now(&self, now_s: f64) -> BTreeSet<BsId> {
        self.recent(now_s).iter().map(|p| p.bs).collect_by_insert()
    }

    fn recent(&self, now_s: f64) -> Vec<AnglePacket> {
        let from = now_s - self.opts.lookback_s;
        self.packets.iter().filter(|p| p.time_s >= from && p.time_s <= now_s).copied().collect()
    }

    /// Make a sample of `role` (space or verification) from the newest best
    /// window at `now_s` (module docs). Refused with
    /// [`Refusal::NothingReceived`] when nothing arrived in the last
    /// `lookback_s`, [`Refusal::TooFewStations`] when no window holds
    /// `min_stations`, [`Refusal::LinkLost`] after [`SpaceBuffer::link_lost`].
    pub fn take(&self, now_s: f64, role: SampleRole) -> Result<Captured, Refusal> {
        if self.link_lost {
            return Err(Refusal::LinkLost { role });
        }
        let recent = self.recent(now_s);
        let Some(w) = best_window(&recent, now_s, &self.opts) else {
            return Err(Refusal::NothingReceived { role, waited_s: self.opts.lookback_s });
        };
        check_stations(role, &w.angles, self.opts.min_stations)?;
        Ok(captured_of(w, role))
    }
}
