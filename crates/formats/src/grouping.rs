//! Turning streamed per-base-station angle packets into [`Sample`]s.
//!
//! Input: [`AnglePacket`]s in receive order (from the radio via the stream
//! log, or from a raw LH2 recording after calibration). Three rules:
//!
//! * **Static samples** (origin, x-axis, xy-plane; deck at rest):
//!   [`average_static`] — per base station and per angle the median `m` and
//!   the median absolute deviation `MAD`; a packet is an outlier when any of
//!   its 8 angles is further than `max(outlier_mads · 1.4826 · MAD,
//!   outlier_floor_rad)` from `m`; the sample is the **arithmetic mean of the
//!   inliers** (cflib's averaging reader takes the plain mean of all packets).
//!   Base stations with fewer than `static_min_packets_per_bs` inliers are
//!   left out. With `static_max_packets = Some(50)` the input is cut the way
//!   cflib's reader stops: at the packet where the first base station reaches 50.
//! * **Firmware matched stream** (type-12 packets with group id/count):
//!   [`group_matched`] — cflib's `LighthouseMatchedSweepAngleReader`: packets
//!   of the current group id are collected; the group becomes a sample when
//!   `count` packets have arrived, or, when a packet of another group arrives
//!   first (a lost packet), if it already has ≥ `min_bs` base stations. A
//!   trailing incomplete group with ≥ `min_bs` is kept too.
//! * **Time window** for plain packets of a moving deck: [`group_by_time`] —
//!   cflib's legacy `LighthouseSampleMatcher`: a group starts at a packet's
//!   time; a packet more than `window_s` after the group start (or earlier than
//!   it: clock reset) closes the group and starts the next; within a group a
//!   later packet of the same base station replaces the earlier one
//!   ([`DuplicatePolicy::KeepLast`], cflib) or is ignored (`KeepFirst`, firmware).
//!
//! Every rule drops samples with fewer than `min_bs` base stations (2 in cflib).

use std::collections::BTreeMap;

use lhgeo_geometry::{BsId, BsVectors, Lh1Angles, Sample, SampleRole, TimedObservation};
use serde::{Deserialize, Serialize};

/// Firmware matched-stream group marker (type-12 byte 22).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MatchedGroup {
    /// Group id, 0..=15 (wraps).
    pub id: u8,
    /// Number of packets (base stations) in the group, 1..=4.
    pub count: u8,
}

/// One decoded angle-stream packet with its receive time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AnglePacket {
    /// Receive (or recording) time, s.
    pub time_s: f64,
    /// Base-station id.
    pub bs: BsId,
    /// Calibrated LH1 angles of the four sensors.
    pub angles: BsVectors,
    /// Group of a matched-stream (type 12) packet; `None` for type 10.
    pub matched: Option<MatchedGroup>,
}

impl AnglePacket {
    /// From a decoded packet's per-sensor `(horizontal, vertical)` angles
    /// (e.g. `AngleStreamPacket::sensor_angles()` of the protocol crate), rad.
    pub fn from_sensor_angles(time_s: f64, bs: BsId, sensors: [(f32, f32); 4], matched: Option<MatchedGroup>) -> Self {
        let angles = BsVectors(sensors.map(|(h, v)| Lh1Angles { horizontal: f64::from(h), vertical: f64::from(v) }));
        AnglePacket { time_s, bs, angles, matched }
    }
}

/// What to do with a second packet of the same base station inside one time window.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DuplicatePolicy {
    /// The later packet replaces the earlier (cflib's `LighthouseSampleMatcher`).
    #[default]
    KeepLast,
    /// The first packet is kept (the firmware's matched stream).
    KeepFirst,
}

/// Parameters of all grouping rules (module docs). Serde-friendly; missing
/// fields take the defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GroupingOptions {
    /// Time window of one pose for plain packets, s. Default 0.018 (the
    /// `lighthouse16` branch: slightly less than one LH2 rotation, 20 ms;
    /// cflib 0.1.32 used 0.020).
    pub window_s: f64,
    /// Minimum number of base stations in a sample. Default 2.
    pub min_bs: usize,
    /// Duplicates inside a time window. Default [`DuplicatePolicy::KeepLast`].
    pub duplicate: DuplicatePolicy,
    /// Use the firmware's matched groups for moving samples when the packets
    /// carry them (else the time window). Default true.
    pub prefer_matched: bool,
    /// Static samples: cut the input where the first base station reaches this
    /// many packets (cflib's reader: 50). Default `None` (use every packet).
    pub static_max_packets: Option<usize>,
    /// Static samples: minimum inlier packets for a base station to be used. Default 3.
    pub static_min_packets_per_bs: usize,
    /// Static samples: outlier threshold in robust standard deviations
    /// (1.4826·MAD). Default 4. Infinite: no rejection (cflib's plain mean).
    pub outlier_mads: f64,
    /// Static samples: lower bound of the outlier threshold, rad. Default 2e-4
    /// (the angles are quantised in ≈ 5.2e-5 rad steps, so MAD is often 0).
    pub outlier_floor_rad: f64,
    /// Choose the time window of plain packets from the data instead of
    /// `window_s` ([`choose_window`]). Default false (the library keeps a
    /// fixed window; the CLI turns this on unless `--window-ms` is given).
    pub auto_window: bool,
    /// Rotation periods per window when it is chosen from the data
    /// ([`choose_window_periods`]). Default 2; readers of packets whose
    /// every sweep is timed use 1 ([`SWEEP_TIMED_WINDOW_PERIODS`]).
    pub window_periods: f64,
}

/// Window in rotation periods for packets whose sweeps are timed
/// (`TimedObservation::sweep_offsets_s`): one revolution of every station.
/// Each packet then measures the motion by itself (its two sweeps are a
/// third of a revolution apart), so a second packet of the same station is
/// not needed, and a shorter window keeps the constant twist of the motion
/// model closer to the deck's path. On the `lighthouse16` hall (LH2, one
/// revolution 19.7 ms) the moving samples' residual RMS is 5.1e-5 rad at
/// one period against 1.3e-4 at two (the sweeps fitted at their own time
/// in both), and the static reference samples, which the fit hardly uses
/// (weight 1 against ~1 700 moving samples), agree better with the stations
/// it gives: RMS by role 2.3–3.1e-4 against 4.5–7.5e-4 (the static model:
/// 0.9–2.0e-3).
pub const SWEEP_TIMED_WINDOW_PERIODS: f64 = 1.0;

/// The grouping window for a moving recording, from its packet times: two
/// rotation periods of the stations (the median over stations of the
/// median time between consecutive packets of the same station), clamped to
/// 10–60 ms; None with too few packets.
///
/// Why two periods: the motion model (lhgeo_geometry::motion) needs a
/// station reported twice in a sample to measure the motion independently
/// of the geometry it estimates; with one period per sample it has none.
/// On the `lighthouse16` hall (LH2, 19.7 ms per station) this gives 39 ms:
/// 5.3 packets per sample, median speed 0.71 m/s (a walk).
pub fn choose_window(packets: &[AnglePacket]) -> Option<f64> {
    choose_window_periods(packets, 2.0)
}

/// [`choose_window`] with `n_periods` rotation periods (clamped to 10–60 ms).
pub fn choose_window_periods(packets: &[AnglePacket], n_periods: f64) -> Option<f64> {
    let mut last: BTreeMap<BsId, f64> = BTreeMap::new();
    let mut gaps: BTreeMap<BsId, Vec<f64>> = BTreeMap::new();
    for p in packets.iter().filter(|p| p.time_s.is_finite()) {
        if let Some(t) = last.insert(p.bs, p.time_s) {
            let d = p.time_s - t;
            if d > 0.0 {
                gaps.entry(p.bs).or_default().push(d);
            }
        }
    }
    let mut periods: Vec<f64> = gaps.into_values().filter(|g| g.len() >= 5).map(|mut g| median(&mut g)).collect();
    if periods.is_empty() {
        return None;
    }
    Some((n_periods * median(&mut periods)).clamp(0.010, 0.060))
}

/// `opts` with the window chosen from `packets` when `auto_window` is set.
pub fn with_window_for(packets: &[AnglePacket], opts: &GroupingOptions) -> GroupingOptions {
    let mut o = opts.clone();
    if opts.auto_window {
        if let Some(w) = choose_window_periods(packets, opts.window_periods) {
            o.window_s = w;
        }
    }
    o
}

impl Default for GroupingOptions {
    fn default() -> Self {
        GroupingOptions {
            window_s: 0.018,
            min_bs: 2,
            duplicate: DuplicatePolicy::KeepLast,
            prefer_matched: true,
            static_max_packets: None,
            static_min_packets_per_bs: 3,
            outlier_mads: 4.0,
            outlier_floor_rad: 2e-4,
            auto_window: false,
            window_periods: 2.0,
        }
    }
}

impl GroupingOptions {
    /// cflib 0.1.34's readers as they are: static samples are the plain mean
    /// of every packet until the first base station has 50 (no outlier
    /// rejection, a base station with 1 packet counts), 20 ms window for
    /// plain packets (0.1.32's matcher), cflib's matched reader for type 12.
    pub fn cflib() -> Self {
        GroupingOptions {
            window_s: 0.020,
            static_max_packets: Some(50),
            static_min_packets_per_bs: 1,
            outlier_mads: f64::INFINITY,
            ..Default::default()
        }
    }
}

/// Per base station counts of a static average.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StaticBsStats {
    /// Packets averaged.
    pub used: usize,
    /// Packets rejected as outliers.
    pub rejected: usize,
}

/// Result of [`average_static`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticAverage {
    /// The averaged sample (may have fewer than `min_bs` base stations: check).
    pub sample: Sample,
    /// Counts for every base station seen (also those left out of the sample).
    pub per_bs: BTreeMap<BsId, StaticBsStats>,
}

/// Median of `v` (sorted in place); the mean of the two middle values for an even count, NaN
/// when empty. The one median of the angle statistics, here and in the live captures.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Median of each of the 8 angles (`BsVectors::to_array` order) over `rows`.
pub fn median_angles(rows: &[[f64; 8]]) -> [f64; 8] {
    std::array::from_fn(|j| median(&mut rows.iter().map(|r| r[j]).collect::<Vec<f64>>()))
}

/// All 8 angles finite (a packet the averages can use).
pub fn finite_angles(v: &BsVectors) -> bool {
    v.0.iter().all(|a| a.horizontal.is_finite() && a.vertical.is_finite())
}

/// Per base station, its packets with finite angles as rows of 8 angles, in packet order.
pub fn rows_by_bs<'a>(packets: impl IntoIterator<Item = &'a AnglePacket>) -> BTreeMap<BsId, Vec<[f64; 8]>> {
    let mut by_bs: BTreeMap<BsId, Vec<[f64; 8]>> = BTreeMap::new();
    for p in packets.into_iter().filter(|p| finite_angles(&p.angles)) {
        by_bs.entry(p.bs).or_default().push(p.angles.to_array());
    }
    by_bs
}

/// Robust average of the packets of one static recording (module docs).
/// Non-finite packets are ignored.
pub fn average_static(packets: &[AnglePacket], role: SampleRole, opts: &GroupingOptions) -> StaticAverage {
    let mut cut = packets.len();
    if let Some(max) = opts.static_max_packets {
        let mut counts: BTreeMap<BsId, usize> = BTreeMap::new();
        for (i, p) in packets.iter().enumerate() {
            let c = counts.entry(p.bs).or_default();
            *c += 1;
            if *c >= max {
                cut = i + 1;
                break;
            }
        }
    }
    let mut per_bs = BTreeMap::new();
    let mut angles = BTreeMap::new();
    for (bs, rows) in rows_by_bs(&packets[..cut]) {
        let med = median_angles(&rows);
        let mut thr = [0.0; 8];
        for j in 0..8 {
            let mut dev: Vec<f64> = rows.iter().map(|r| (r[j] - med[j]).abs()).collect();
            let mad = median(&mut dev);
            // An infinite (or NaN) `outlier_mads` switches rejection off.
            thr[j] = if opts.outlier_mads.is_finite() {
                (opts.outlier_mads * 1.4826 * mad).max(opts.outlier_floor_rad)
            } else {
                f64::INFINITY
            };
        }
        let inliers: Vec<&[f64; 8]> = rows.iter().filter(|r| (0..8).all(|j| (r[j] - med[j]).abs() <= thr[j])).collect();
        let stats = StaticBsStats { used: inliers.len(), rejected: rows.len() - inliers.len() };
        per_bs.insert(bs, stats);
        if inliers.len() >= opts.static_min_packets_per_bs.max(1) {
            // Mean as median + mean deviation: exact when all inliers are equal.
            let mut mean = [0.0; 8];
            for r in &inliers {
                for j in 0..8 {
                    mean[j] += r[j] - med[j];
                }
            }
            for j in 0..8 {
                mean[j] = med[j] + mean[j] / inliers.len() as f64;
            }
            angles.insert(bs, BsVectors::from_array(&mean));
        }
    }
    let time_s = packets.first().map(|p| p.time_s);
    // an average has no single measurement time per packet: static model
    StaticAverage { sample: Sample::new(role, angles, time_s), per_bs }
}

/// Group plain packets of a moving deck by the time-window rule (module docs).
///
/// Every packet of a window is also kept with its own time in
/// [`Sample::observations`] (repeated stations included, time order), so
/// the estimator can follow the deck through the window.
pub fn group_by_time(packets: &[AnglePacket], role: SampleRole, opts: &GroupingOptions) -> Vec<Sample> {
    struct Cur {
        t0: f64,
        angles: BTreeMap<BsId, BsVectors>,
        observations: Vec<TimedObservation>,
    }
    let mut out = Vec::new();
    let mut cur: Option<Cur> = None;
    let flush = |cur: Option<Cur>, out: &mut Vec<Sample>| {
        if let Some(c) = cur {
            if c.angles.len() >= opts.min_bs {
                out.push(Sample { role, angles: c.angles, time_s: Some(c.t0), observations: c.observations });
            }
        }
    };
    for p in packets.iter().filter(|p| finite_angles(&p.angles) && p.time_s.is_finite()) {
        let starts_new = match &cur {
            None => true,
            Some(c) => p.time_s - c.t0 > opts.window_s || p.time_s < c.t0,
        };
        if starts_new {
            flush(cur.take(), &mut out);
            cur = Some(Cur { t0: p.time_s, angles: BTreeMap::new(), observations: Vec::new() });
        }
        if let Some(c) = cur.as_mut() {
            match opts.duplicate {
                DuplicatePolicy::KeepLast => {
                    c.angles.insert(p.bs, p.angles);
                }
                DuplicatePolicy::KeepFirst => {
                    c.angles.entry(p.bs).or_insert(p.angles);
                }
            }
            c.observations.push(TimedObservation {
                bs: p.bs,
                time_s: p.time_s,
                angles: p.angles,
                sweep_offsets_s: None,
            });
        }
    }
    flush(cur, &mut out);
    out
}

/// Group matched-stream packets by their firmware group (module docs).
/// Packets without a group marker are ignored.
pub fn group_matched(packets: &[AnglePacket], role: SampleRole, opts: &GroupingOptions) -> Vec<Sample> {
    struct Cur {
        id: u8,
        count: u8,
        t0: f64,
        angles: BTreeMap<BsId, BsVectors>,
        observations: Vec<TimedObservation>,
    }
    let mut out = Vec::new();
    let mut cur: Option<Cur> = None;
    let emit = |c: Cur, out: &mut Vec<Sample>| {
        if c.angles.len() >= opts.min_bs {
            out.push(Sample { role, angles: c.angles, time_s: Some(c.t0), observations: c.observations });
        }
    };
    for p in packets.iter().filter(|p| finite_angles(&p.angles)) {
        let Some(g) = p.matched else { continue };
        if cur.as_ref().is_some_and(|c| c.id != g.id) {
            if let Some(c) = cur.take() {
                emit(c, &mut out);
            }
        }
        let c = cur.get_or_insert_with(|| Cur {
            id: g.id,
            count: g.count,
            t0: p.time_s,
            angles: BTreeMap::new(),
            observations: Vec::new(),
        });
        if let std::collections::btree_map::Entry::Vacant(e) = c.angles.entry(p.bs) {
            e.insert(p.angles);
            // the arrival time: the firmware's own timestamp is not in the packet
            c.observations.push(TimedObservation {
                bs: p.bs,
                time_s: p.time_s,
                angles: p.angles,
                sweep_offsets_s: None,
            });
        }
        if c.angles.len() >= usize::from(c.count.max(1)) {
            if let Some(c) = cur.take() {
                emit(c, &mut out);
            }
        }
    }
    if let Some(c) = cur {
        emit(c, &mut out);
    }
    out
}

/// Samples of a moving recording: firmware groups when present and
/// `prefer_matched`, else the time window.
pub fn group_moving(packets: &[AnglePacket], role: SampleRole, opts: &GroupingOptions) -> Vec<Sample> {
    if opts.prefer_matched && packets.iter().any(|p| p.matched.is_some()) {
        group_matched(packets, role, opts)
    } else {
        let plain: Vec<AnglePacket> =
            packets.iter().filter(|p| p.matched.is_none() || !opts.prefer_matched).copied().collect();
        group_by_time(&plain, role, &with_window_for(&plain, opts))
    }
}

/// Whether samples of this role are taken with the deck at rest and averaged.
pub fn is_static_role(role: SampleRole) -> bool {
    matches!(role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_are_per_angle_and_mean_the_middle_two_of_an_even_count() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert!(median(&mut []).is_nan());
        let rows = [[1.0; 8], [3.0; 8], std::array::from_fn(|j| j as f64)];
        assert_eq!(median_angles(&rows), [1.0, 1.0, 2.0, 3.0, 3.0, 3.0, 3.0, 3.0]);
    }

    #[test]
    fn rows_by_bs_keep_packet_order_per_station_and_leave_out_non_finite_packets() {
        let p = |bs: BsId, x: f64| AnglePacket { time_s: 0.0, bs, angles: vecs(x), matched: None };
        let rows = rows_by_bs(&[p(1, 0.3), p(0, 0.1), p(1, f64::NAN), p(1, 0.2)]);
        let firsts: BTreeMap<BsId, Vec<f64>> =
            rows.iter().map(|(&b, r)| (b, r.iter().map(|r| r[0]).collect())).collect();
        assert_eq!(firsts, [(0, vec![0.1]), (1, vec![0.3, 0.2])].into());
        assert!(!finite_angles(&vecs(f64::INFINITY)) && finite_angles(&vecs(0.0)));
    }

    #[test]
    fn median_of_odd_even_unsorted_and_empty_inputs() {
        assert_eq!(median(&mut [3.0, -1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&mut [7.0]), 7.0);
        assert!(median(&mut []).is_nan());
        // sorted in place: the caller's percentiles read the same slice
        let mut v = [5.0, 1.0, 4.0];
        median(&mut v);
        assert_eq!(v, [1.0, 4.0, 5.0]);
        // a NaN sorts last: it shifts the middle by one place only
        assert_eq!(median(&mut [f64::NAN, 1.0, 2.0, 3.0, 4.0]), 3.0);
    }

    fn vecs(x: f64) -> BsVectors {
        BsVectors([Lh1Angles { horizontal: x, vertical: -x }; 4])
    }
    fn pkt(t: f64, bs: BsId, x: f64) -> AnglePacket {
        AnglePacket { time_s: t, bs, angles: vecs(x), matched: None }
    }

    #[test]
    fn time_window_matches_cflib_matcher_test() {
        // cflib test_lighthouse_sample_matcher: window 10 ms.
        let p = [pkt(1.000, 0, 0.1), pkt(1.015, 1, 0.2), pkt(1.020, 0, 0.3), pkt(1.035, 1, 0.4)];
        let opts = GroupingOptions { window_s: 0.010, min_bs: 1, ..Default::default() };
        let g = group_by_time(&p, SampleRole::Space, &opts);
        let ids: Vec<Vec<BsId>> = g.iter().map(|s| s.angles.keys().copied().collect()).collect();
        assert_eq!(ids, vec![vec![0], vec![0, 1], vec![1]]);
        assert_eq!(g.iter().map(|s| s.time_s.unwrap()).collect::<Vec<_>>(), vec![1.000, 1.015, 1.035]);
        let opts2 = GroupingOptions { min_bs: 2, ..opts };
        assert_eq!(group_by_time(&p, SampleRole::Space, &opts2).len(), 1);
        assert!(group_by_time(&[], SampleRole::Space, &opts2).is_empty());
    }

    #[test]
    fn every_packet_keeps_its_time() {
        let p = [pkt(1.000, 0, 0.1), pkt(1.004, 1, 0.2), pkt(1.008, 0, 0.3), pkt(1.030, 1, 0.4), pkt(1.032, 2, 0.5)];
        let g = group_by_time(&p, SampleRole::Space, &GroupingOptions { window_s: 0.010, ..Default::default() });
        assert_eq!(g.len(), 2);
        let t: Vec<(BsId, f64)> = g[0].observations.iter().map(|o| (o.bs, o.time_s)).collect();
        assert_eq!(t, vec![(0, 1.000), (1, 1.004), (0, 1.008)], "repeats kept, in time order");
        assert_eq!(g[0].observations[2].angles, vecs(0.3));
        assert!((g[0].time_span_s() - 0.008).abs() < 1e-12);
        // matched groups keep the arrival time of each station's first packet
        let m = |t, bs, x| AnglePacket { matched: Some(MatchedGroup { id: 1, count: 2 }), ..pkt(t, bs, x) };
        let g = group_matched(&[m(2.0, 0, 0.1), m(2.005, 1, 0.2)], SampleRole::Space, &GroupingOptions::default());
        assert_eq!(g[0].observations.iter().map(|o| o.time_s).collect::<Vec<_>>(), vec![2.0, 2.005]);
        // an average has none: the static model
        assert!(average_static(&p, SampleRole::Origin, &GroupingOptions::default()).sample.observations.is_empty());
    }

    #[test]
    fn window_from_the_stations_rates() {
        // two stations at 50 and 48 Hz: two periods of the median station
        let mut p: Vec<AnglePacket> = (0..100).map(|i| pkt(i as f64 * 0.020, 0, 0.1)).collect();
        p.extend((0..100).map(|i| pkt(0.003 + i as f64 / 48.0, 1, 0.2)));
        p.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
        let w = choose_window(&p).unwrap();
        assert!((w - 2.0 * 0.5 * (0.020 + 1.0 / 48.0)).abs() < 1e-9, "{w}");
        assert_eq!(choose_window(&p[..3]), None);
        let g = group_moving(&p, SampleRole::Space, &GroupingOptions { auto_window: true, ..Default::default() });
        assert!(g.iter().all(|s| s.time_span_s() <= w + 1e-12));
        assert!(g.iter().filter(|s| s.observations.len() >= 4).count() > g.len() / 2, "repeats in most samples");
    }

    #[test]
    fn duplicate_policy() {
        let p = [pkt(0.0, 0, 0.1), pkt(0.001, 1, 0.2), pkt(0.002, 0, 0.3)];
        let last = group_by_time(&p, SampleRole::Space, &GroupingOptions::default());
        assert_eq!(last[0].angles[&0], vecs(0.3));
        let first = group_by_time(
            &p,
            SampleRole::Space,
            &GroupingOptions { duplicate: DuplicatePolicy::KeepFirst, ..Default::default() },
        );
        assert_eq!(first[0].angles[&0], vecs(0.1));
    }

    #[test]
    fn matched_groups_complete_and_lost_packets() {
        let m = |t, bs, id, count| AnglePacket { matched: Some(MatchedGroup { id, count }), ..pkt(t, bs, 0.1) };
        let p = [
            m(0.0, 0, 1, 3),
            m(0.0, 1, 1, 3),
            m(0.0, 2, 1, 3), // complete
            m(0.1, 0, 2, 3),
            m(0.1, 1, 2, 3), // lost third packet, still ≥ 2
            m(0.2, 3, 3, 2), // only one of two: dropped at the end (1 < min_bs)
        ];
        let g = group_matched(&p, SampleRole::Space, &GroupingOptions::default());
        assert_eq!(g.len(), 2);
        assert_eq!(g[0].angles.len(), 3);
        assert_eq!(g[1].angles.len(), 2);
        assert_eq!(group_moving(&p, SampleRole::Space, &GroupingOptions::default()).len(), 2);
    }

    #[test]
    fn static_average_rejects_outliers() {
        let mut p: Vec<AnglePacket> =
            (0..20).map(|i| pkt(i as f64 * 0.02, 0, 0.1 + if i % 2 == 0 { 5e-5 } else { -5e-5 })).collect();
        p.push(pkt(0.5, 0, 0.2)); // reflection
        p.extend((0..5).map(|i| pkt(i as f64 * 0.02, 1, -0.3)));
        p.push(pkt(0.1, 2, 0.0)); // single packet: left out
        let a = average_static(&p, SampleRole::Origin, &GroupingOptions::default());
        assert_eq!(a.per_bs[&0], StaticBsStats { used: 20, rejected: 1 });
        assert!((a.sample.angles[&0].0[0].horizontal - 0.1).abs() < 1e-12);
        assert_eq!(a.sample.angles.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
        assert_eq!(a.per_bs[&2].used, 1);
    }

    #[test]
    fn cflib_preset_is_the_plain_mean() {
        let mut p: Vec<AnglePacket> = (0..20).map(|i| pkt(i as f64 * 0.02, 0, 0.1)).collect();
        p.push(pkt(0.5, 0, 0.31));
        p.push(pkt(0.1, 2, 0.0));
        let a = average_static(&p, SampleRole::Origin, &GroupingOptions::cflib());
        assert_eq!(a.per_bs[&0], StaticBsStats { used: 21, rejected: 0 });
        assert!((a.sample.angles[&0].0[0].horizontal - 0.11).abs() < 1e-12);
        assert_eq!(a.sample.angles.len(), 2, "a BS with one packet counts in cflib");
    }

    #[test]
    fn static_cut_like_cflib_reader() {
        let p: Vec<AnglePacket> = (0..10).flat_map(|i| [pkt(i as f64, 0, 0.1), pkt(i as f64, 1, 0.1)]).collect();
        let opts = GroupingOptions { static_max_packets: Some(4), static_min_packets_per_bs: 1, ..Default::default() };
        let a = average_static(&p, SampleRole::Origin, &opts);
        assert_eq!(a.per_bs[&0].used, 4);
        assert_eq!(a.per_bs[&1].used, 3);
    }
}
