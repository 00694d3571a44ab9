//! Static samples (origin, x-axis, xy-plane): the deck rests while the angle
//! stream is recorded for a fixed window, then each station's packets are
//! averaged robustly (`lhgeo_formats::grouping::average_static`: median/MAD
//! outlier rejection, mean of the inliers).
//!
//! The window follows cflib's `LighthouseSweepAngleAverageReader`
//! (`cflib/localization/lighthouse_sweep_angle_reader.py`): 50 packets per
//! station, with the 2 s timeout of the product spec. Two deliberate
//! differences: cflib stops as soon as *one* station has 50 packets (the
//! others may have a handful) and takes the plain mean; here the capture
//! waits until *every* station seen has 50 (or the timeout), keeps the first
//! 50 of each, rejects outliers, and reports each station that delivered
//! fewer as a [`CaptureWarning::FewPackets`](crate::CaptureWarning::FewPackets).
//!
//! ```text
//! let mut cap = StaticCapture::new(SampleRole::Origin, StaticOptions::default(), now_s);
//! for p in packets { cap.push(&p) }           // as they arrive
//! if let Some(result) = cap.poll(now_s) { … } // on a timer; Some once, then None
//! ```

use std::collections::BTreeMap;

use lhgeo_formats::grouping::rows_by_bs;
use lhgeo_formats::{AnglePacket, GroupingOptions};
use lhgeo_geometry::{BsId, SampleRole};
use serde::{Deserialize, Serialize};

use crate::outcome::{check_stations, Captured, Refusal};
use crate::stats::{average, robust_spread};

/// Parameters of a static capture. Serde-friendly; missing fields take the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StaticOptions {
    /// Packets wanted from every station, default 50 (cflib's reader).
    pub packets_per_bs: usize,
    /// Longest capture, s, from the start; at the timeout whatever arrived
    /// is used. Default 2.0.
    pub timeout_s: f64,
    /// Stations a sample needs, default 2.
    pub min_stations: usize,
    /// Largest robust spread of one station's angles (2 · 80th percentile of
    /// the deviation from the median) a resting deck may show, rad. Default
    /// 2e-3 (≈ 4 mm at 2 m; LH2 noise gives ≈ 3e-4). `INFINITY`: no check.
    pub max_spread_rad: f64,
    /// Averaging parameters (outlier threshold, minimum good packets per
    /// station). `static_max_packets` is ignored: the capture cuts.
    pub grouping: GroupingOptions,
}

impl Default for StaticOptions {
    fn default() -> Self {
        StaticOptions {
            packets_per_bs: 50,
            timeout_s: 2.0,
            min_stations: 2,
            max_spread_rad: 2e-3,
            grouping: GroupingOptions::default(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
enum State {
    Running,
    LinkLost,
    Finished,
}

/// One static capture in progress (module docs). State: serde, `Clone`,
/// `PartialEq`, so it can live in the page's state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StaticCapture {
    role: SampleRole,
    opts: StaticOptions,
    start_s: f64,
    packets: Vec<AnglePacket>,
    counts: BTreeMap<BsId, usize>,
    state: State,
}

impl StaticCapture {
    /// Start capturing a sample of `role` at `start_s` (the packets' clock,
    /// s). Packets received before `start_s` are not used: the drone may not
    /// have been in place yet.
    pub fn new(role: SampleRole, opts: StaticOptions, start_s: f64) -> Self {
        StaticCapture { role, opts, start_s, packets: Vec::new(), counts: BTreeMap::new(), state: State::Running }
    }

    /// The role being captured.
    pub fn role(&self) -> SampleRole {
        self.role
    }

    /// When the capture started, s.
    pub fn start_s(&self) -> f64 {
        self.start_s
    }

    /// Feed one packet. Ignored before the start, after the end, and beyond
    /// `packets_per_bs` for its station.
    pub fn push(&mut self, p: &AnglePacket) {
        // `is_ge` is false for a NaN time too: such a packet cannot be placed.
        if self.state != State::Running || !p.time_s.partial_cmp(&self.start_s).is_some_and(|o| o.is_ge()) {
            return;
        }
        let c = self.counts.entry(p.bs).or_default();
        if *c < self.opts.packets_per_bs.max(1) {
            *c += 1;
            self.packets.push(*p);
        }
    }

    /// The link dropped: the next [`StaticCapture::poll`] refuses the sample
    /// with [`Refusal::LinkLost`].
    pub fn link_lost(&mut self) {
        if self.state == State::Running {
            self.state = State::LinkLost;
        }
    }

    /// Packets received so far per station (for a live progress display).
    pub fn counts(&self) -> &BTreeMap<BsId, usize> {
        &self.counts
    }

    /// Progress 0..=1: the larger of elapsed time / timeout and the share of
    /// wanted packets the slowest station has delivered.
    pub fn progress(&self, now_s: f64) -> f64 {
        let by_time = ((now_s - self.start_s) / self.opts.timeout_s).clamp(0.0, 1.0);
        let want = self.opts.packets_per_bs.max(1) as f64;
        let by_count = self.counts.values().map(|&c| c as f64 / want).fold(f64::INFINITY, f64::min);
        if self.counts.is_empty() {
            by_time
        } else {
            by_time.max(by_count.min(1.0))
        }
    }

    /// Whether the capture has delivered its result.
    pub fn is_finished(&self) -> bool {
        self.state == State::Finished
    }

    /// Check for the end of the capture at `now_s`: `None` while it runs,
    /// then once `Some(Ok)` with the averaged sample or `Some(Err)` with the
    /// reason it was refused; `None` again afterwards.
    ///
    /// It ends when every station seen has `packets_per_bs` packets and at
    /// least `min_stations` were seen, or at `start_s + timeout_s`.
    pub fn poll(&mut self, now_s: f64) -> Option<Result<Captured, Refusal>> {
        match self.state {
            State::Finished => return None,
            State::LinkLost => {
                self.state = State::Finished;
                return Some(Err(Refusal::LinkLost { role: self.role }));
            }
            State::Running => {}
        }
        let want = self.opts.packets_per_bs.max(1);
        let complete = self.counts.len() >= self.opts.min_stations && self.counts.values().all(|&c| c >= want);
        let timed_out = now_s - self.start_s >= self.opts.timeout_s;
        if !complete && !timed_out {
            return None;
        }
        self.state = State::Finished;
        Some(self.finish(now_s))
    }

    fn finish(&mut self, now_s: f64) -> Result<Captured, Refusal> {
        if self.packets.is_empty() {
            return Err(Refusal::NothingReceived { role: self.role, waited_s: (now_s - self.start_s).max(0.0) });
        }
        let captured =
            average(std::mem::take(&mut self.packets), self.role, &self.opts.grouping, self.opts.packets_per_bs);
        check_stations(self.role, &captured.sample.angles, self.opts.min_stations)?;
        let rows = rows_by_bs(&captured.packets);
        let worst = rows
            .iter()
            .filter(|(bs, _)| captured.sample.angles.contains_key(bs))
            .map(|(&bs, r)| (bs, robust_spread(r)))
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let Some((bs, spread_rad)) = worst {
            if spread_rad > self.opts.max_spread_rad {
                return Err(Refusal::Moved { role: self.role, bs, spread_rad, limit_rad: self.opts.max_spread_rad });
            }
        }
        Ok(captured)
    }
}
