//! Continuous mode: the user walks the drone around the flight volume and
//! pauses now and then; a space sample is kept at every pause.
//!
//! Stillness is judged from the angle stream itself, so it works with any
//! firmware and in the simulator: over the last `still_s` (0.5 s), every
//! station with at least `min_packets_per_bs` packets must have a robust
//! spread (2 · 80th percentile of the deviation from the median, per angle)
//! below `max_spread_rad`. When gyro readings are fed
//! ([`ContinuousCapture::push_gyro`]) they must also stay below
//! `still_gyro_deg_s`.
//!
//! A still period gives **one** result. The mode re-arms only when the drone
//! has moved: a station's spread above `moved_rad`, a gyro rate above
//! `moving_gyro_deg_s`, or — for motion nobody saw, e.g. while the deck was
//! covered — a still period whose angles differ from the last kept sample's
//! by more than `moved_rad` (or share no station with it).
//!
//! The sample is the best closed window of the still period, exactly as a
//! button press would take it ([`crate::space`]), so it exports to a stream
//! log and reads back unchanged. A still period that no window with enough
//! stations covers gives a [`Refusal::TooFewStations`] instead, once.

use std::collections::{BTreeMap, VecDeque};

use lhgeo_formats::grouping::{finite_angles, median_angles, rows_by_bs};
use lhgeo_formats::AnglePacket;
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, SampleRole};
use serde::{Deserialize, Serialize};

use crate::outcome::{Captured, Refusal};
use crate::space::{best_window, captured_of, SpaceOptions};
use crate::stats::robust_spread;

/// Parameters of continuous mode (module docs). Serde-friendly; missing
/// fields take the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ContinuousOptions {
    /// How long the drone must be still, s. Default 0.5.
    pub still_s: f64,
    /// Largest robust spread of a still station's angles, rad. Default 1e-3
    /// (≈ 2 mm at 2 m: a hand held still; LH2 noise gives ≈ 3e-4).
    pub max_spread_rad: f64,
    /// Spread, or change from the last kept sample, that counts as moved, rad. Default 3e-3.
    pub moved_rad: f64,
    /// Packets a station needs in the still period to be judged. Default 10.
    pub min_packets_per_bs: usize,
    /// Gyro rate that still allows "still", °/s. Default 30.
    pub still_gyro_deg_s: f64,
    /// Gyro rate that counts as moving, °/s. Default 50.
    pub moving_gyro_deg_s: f64,
    /// Role of the kept samples. Default space.
    pub role: SampleRole,
    /// Window and station count of the kept samples.
    pub space: SpaceOptions,
}

impl Default for ContinuousOptions {
    fn default() -> Self {
        ContinuousOptions {
            still_s: 0.5,
            max_spread_rad: 1e-3,
            moved_rad: 3e-3,
            min_packets_per_bs: 10,
            still_gyro_deg_s: 30.0,
            moving_gyro_deg_s: 50.0,
            role: SampleRole::Space,
            space: SpaceOptions::default(),
        }
    }
}

/// Continuous capture in progress (module docs). State: serde, `Clone`, `PartialEq`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ContinuousCapture {
    opts: ContinuousOptions,
    packets: VecDeque<AnglePacket>,
    gyro: VecDeque<(f64, f64)>,
    /// True when the next still period may give a result.
    armed: bool,
    /// Per station, the median angles of the last still period that gave a result.
    last_still: BTreeMap<BsId, [f64; 8]>,
    link_lost: bool,
    kept: usize,
}

impl ContinuousCapture {
    /// Start continuous mode.
    pub fn new(opts: ContinuousOptions) -> Self {
        ContinuousCapture {
            opts,
            packets: VecDeque::new(),
            gyro: VecDeque::new(),
            armed: true,
            last_still: BTreeMap::new(),
            link_lost: false,
            kept: 0,
        }
    }

    /// Results (samples and refusals) given so far.
    pub fn results(&self) -> usize {
        self.kept
    }

    fn horizon(&self) -> f64 {
        self.opts.still_s + self.opts.space.window_s + 0.5
    }

    /// Add an angle packet (receive order; non-finite ones are not kept).
    pub fn push(&mut self, p: &AnglePacket) {
        if !(p.time_s.is_finite() && finite_angles(&p.angles)) {
            return;
        }
        if self.packets.back().is_some_and(|q| p.time_s < q.time_s - self.horizon()) {
            // The clock restarted (a new connection): the old packets are from another time.
            self.packets.clear();
        }
        let at = self.packets.iter().rposition(|q| q.time_s <= p.time_s).map_or(0, |i| i + 1);
        self.packets.insert(at, *p);
        let newest = self.packets.back().map_or(p.time_s, |q| q.time_s);
        let h = self.horizon();
        while self.packets.front().is_some_and(|q| q.time_s < newest - h) {
            self.packets.pop_front();
        }
    }

    /// Add a gyro z reading (°/s) at `t_s` (same clock as the packets).
    pub fn push_gyro(&mut self, t_s: f64, rate_deg_s: f64) {
        if !(t_s.is_finite() && rate_deg_s.is_finite()) {
            return;
        }
        self.gyro.push_back((t_s, rate_deg_s));
        let h = self.horizon();
        while self.gyro.front().is_some_and(|(t, _)| *t < t_s - h) {
            self.gyro.pop_front();
        }
    }

    /// The link dropped: buffers are emptied and the next poll reports
    /// [`Refusal::LinkLost`] once. Samples already given are unaffected.
    pub fn link_lost(&mut self) {
        self.packets.clear();
        self.gyro.clear();
        self.link_lost = true;
        self.armed = true;
    }

    /// Check at `now_s` (call it a few times a second): `Some(Ok)` with a
    /// new sample when a still period has just been recognised, `Some(Err)`
    /// when it cannot give one (once per still period) or the link dropped,
    /// `None` otherwise.
    pub fn poll(&mut self, now_s: f64) -> Option<Result<Captured, Refusal>> {
        let role = self.opts.role;
        if self.link_lost {
            self.link_lost = false;
            self.kept += 1;
            return Some(Err(Refusal::LinkLost { role }));
        }
        let from = now_s - self.opts.still_s;
        // The recording must cover the whole still period (allowing one rotation).
        if !self.packets.front().is_some_and(|p| p.time_s <= from + 0.025) {
            return None;
        }
        let gyro: Vec<f64> =
            self.gyro.iter().filter(|(t, _)| *t >= from && *t <= now_s).map(|(_, r)| r.abs()).collect();
        let gyro_max = gyro.iter().copied().fold(0.0, f64::max);
        let window: Vec<AnglePacket> =
            self.packets.iter().filter(|p| p.time_s >= from && p.time_s <= now_s).copied().collect();
        let rows = rows_by_bs(&window);
        let judged: BTreeMap<BsId, &Vec<[f64; 8]>> = rows
            .iter()
            .filter(|(_, r)| r.len() >= self.opts.min_packets_per_bs)
            .map(|(b, r)| (*b, r))
            .collect_by_insert();
        if judged.is_empty() {
            return None;
        }
        let spread = judged.values().map(|r| robust_spread(r)).fold(0.0, f64::max);
        if spread > self.opts.moved_rad || gyro_max > self.opts.moving_gyro_deg_s {
            self.armed = true;
            return None;
        }
        if spread > self.opts.max_spread_rad || gyro_max > self.opts.still_gyro_deg_s {
            return None;
        }
        let here: BTreeMap<BsId, [f64; 8]> = judged.iter().map(|(b, r)| (*b, median_angles(r))).collect_by_insert();
        if !self.armed {
            let shared: Vec<f64> = here
                .iter()
                .filter_map(|(b, m)| {
                    self.last_still.get(b).map(|l| (0..8).map(|j| (m[j] - l[j]).abs()).fold(0.0, f64::max))
                })
                .collect();
            let moved_unseen = shared.is_empty() || shared.iter().any(|d| *d > self.opts.moved_rad);
            if !moved_unseen {
                return None;
            }
        }
        self.armed = false;
        self.last_still = here;
        self.kept += 1;
        let need = self.opts.space.min_stations;
        let result = match best_window(&window, now_s, &self.opts.space) {
            Some(w) if w.angles.len() >= need => Ok(captured_of(w, role)),
            Some(w) => Err(Refusal::TooFewStations { role, seen: w.angles.keys().copied().collect(), need }),
            None => Err(Refusal::TooFewStations { role, seen: judged.keys().copied().collect(), need }),
        };
        Some(result)
    }
}
