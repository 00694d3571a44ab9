//! What the captures add to `lhgeo_formats::grouping`'s statistics (its median,
//! finiteness and per-station rows, and the one robust static average): the
//! robust spread that judges stillness, and the average turned into a
//! [`Captured`] with counts and warnings.

use std::collections::BTreeMap;

use lhgeo_formats::grouping::{average_static, finite_angles, median};
use lhgeo_formats::{AnglePacket, GroupingOptions};
use lhgeo_geometry::{BsId, SampleRole};

use crate::outcome::{CaptureWarning, Captured, StationCount};

/// Robust spread of one station's packets, rad: over the 8 angles, the
/// largest `2 · q80(|x − median|)`. The 80th percentile ignores a few
/// reflected packets; for Gaussian noise of σ it is ≈ 2.6 σ, for a deck
/// moving at constant speed ≈ 80 % of the distance travelled.
pub(crate) fn robust_spread(rows: &[[f64; 8]]) -> f64 {
    if rows.len() < 2 {
        return 0.0;
    }
    let mut worst: f64 = 0.0;
    for j in 0..8 {
        let mut col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
        let m = median(&mut col);
        let mut dev: Vec<f64> = col.iter().map(|x| (x - m).abs()).collect();
        dev.sort_unstable_by(f64::total_cmp);
        let k = ((dev.len() as f64 * 0.8).ceil() as usize).clamp(1, dev.len()) - 1;
        worst = worst.max(2.0 * dev[k]);
    }
    worst
}

/// Robust average of packets of a resting deck (median/MAD rejection, mean
/// of the inliers: `average_static`), with counts and warnings.
/// `wanted_per_bs`: packets each station should have delivered (0: no
/// "few packets" warning).
pub(crate) fn average(
    packets: Vec<AnglePacket>,
    role: SampleRole,
    grouping: &GroupingOptions,
    wanted_per_bs: usize,
) -> Captured {
    // The capture decides which packets belong to the sample; the cut by
    // count is not averaging's job here.
    let opts = GroupingOptions { static_max_packets: None, ..grouping.clone() };
    let avg = average_static(&packets, role, &opts);
    let mut received: BTreeMap<BsId, (usize, usize)> = BTreeMap::new();
    for p in &packets {
        let e = received.entry(p.bs).or_default();
        e.0 += 1;
        if !finite_angles(&p.angles) {
            e.1 += 1;
        }
    }
    let needed = opts.static_min_packets_per_bs.max(1);
    let mut per_bs = BTreeMap::new();
    let mut warnings = Vec::new();
    for (&bs, &(got, invalid)) in &received {
        let st = avg.per_bs.get(&bs).copied().unwrap_or_default();
        per_bs.insert(bs, StationCount { received: got, used: st.used, rejected: st.rejected + invalid });
        if invalid > 0 {
            warnings.push(CaptureWarning::InvalidPackets { bs, count: invalid });
        }
        if !avg.sample.angles.contains_key(&bs) {
            warnings.push(CaptureWarning::StationLeftOut { bs, got: st.used, needed });
            continue;
        }
        if st.rejected > 0 {
            warnings.push(CaptureWarning::OutliersRejected { bs, rejected: st.rejected, of: got });
        }
        if wanted_per_bs > 0 && got < wanted_per_bs {
            warnings.push(CaptureWarning::FewPackets { bs, got, wanted: wanted_per_bs });
        }
    }
    Captured { sample: avg.sample, packets, per_bs, warnings }
}
