//! The real 16-base-station LH2 recording (Bitcraze, 2025-03-12), read at
//! run time from `../shared/data/lighthouse16/` beside the repository (GPL
//! data: never copied into it; `LHGEO_DATA_DIR` or `LHGEO_LIGHTHOUSE16`
//! name another folder). Runs by default (a few seconds: the geometry crate
//! is optimised in the test profile); missing data is a failure that says
//! where it was looked for.
//!
//! Pipeline as the `lighthouse16` branch did it: host-side LH2 calibration
//! (our firmware model), static files averaged per station, the samples file
//! matched with an 18 ms window. The initial estimate is compared with the
//! committed `Lighthouse_x16.yaml` after a rigid fit (a reference, not truth;
//! cflib 0.1.34 puts BS 14 4.8 m away from it).

use std::collections::BTreeMap;
use std::path::PathBuf;

use lhgeo_geometry::calibration::{calibrated_lh1_of_raw, InversionOptions};
use lhgeo_geometry::initial::{initial_estimate, InitialOptions};
use lhgeo_geometry::model::Lh2Sweeps;
use lhgeo_geometry::sim::rigid_fit;
use lhgeo_geometry::{
    BsId, BsVectors, Calibration, CalibrationSweep, DeckGeometry, Lh1Angles, Sample, SampleRole, Session,
};
use nalgebra::{Point3, Vector3};

fn folder() -> PathBuf {
    let dir = std::env::var_os("LHGEO_DATA_DIR")
        .or_else(|| std::env::var_os("LHGEO_LIGHTHOUSE16"))
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lighthouse16"));
    assert!(
        dir.join("8_Calibs_2025-03-12.yaml").is_file(),
        "the lighthouse16 recording is not in {} (expected `../shared/data/lighthouse16` beside the repository, \
         or set LHGEO_DATA_DIR to its folder)",
        dir.display()
    );
    dir
}

/// `full-rotation, bs, a0..a7, t` lines: (bs, first sweeps, second sweeps, t).
fn rows(name: &str) -> Vec<(BsId, [Lh2Sweeps; 4], f64)> {
    let path = std::fs::read_dir(folder())
        .expect("data folder")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .find(|p| p.file_name().and_then(|f| f.to_str()).is_some_and(|f| f.starts_with(name)))
        .expect("data file");
    let text = std::fs::read_to_string(path).expect("readable");
    text.lines()
        .filter(|l| l.starts_with("full-rotation"))
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').map(str::trim).collect();
            let bs = f.get(1)?.parse().ok()?;
            let a: Vec<f64> = f.get(2..11)?.iter().filter_map(|x| x.parse().ok()).collect();
            (a.len() == 9).then(|| (bs, std::array::from_fn(|i| Lh2Sweeps { first: a[i], second: a[4 + i] }), a[8]))
        })
        .collect()
}

/// Numbers of a block-style YAML subset, in order, per top-level id under `section`.
fn yaml_numbers(file: &str, section: &str) -> BTreeMap<BsId, Vec<(String, f64)>> {
    let text = std::fs::read_to_string(folder().join(file)).expect("yaml");
    let mut out: BTreeMap<BsId, Vec<(String, f64)>> = BTreeMap::new();
    let (mut inside, mut id) = (false, None);
    for line in text.lines() {
        if !line.starts_with(' ') {
            inside = line.trim_end() == format!("{section}:");
            continue;
        }
        if !inside {
            continue;
        }
        let t = line.trim().trim_start_matches("- ").trim_start_matches("- ");
        if line.starts_with("  ") && !line.starts_with("   ") {
            id = t.trim_end_matches(':').parse().ok();
            continue;
        }
        let (key, val) = match t.split_once(": ") {
            Some((k, v)) => (k.to_string(), v),
            None => (String::new(), t),
        };
        if let (Some(id), Ok(v)) = (id, val.parse::<f64>()) {
            out.entry(id).or_default().push((key, v));
        }
    }
    out
}

fn calibrations() -> BTreeMap<BsId, Calibration> {
    yaml_numbers("8_Calibs_2025-03-12.yaml", "calibs")
        .into_iter()
        .map(|(id, kv)| {
            // Two sweeps of 7 keys (alphabetical), then the uid.
            let sweep = |s: &[(String, f64)]| {
                let g = |k: &str| s.iter().find(|(n, _)| n == k).map(|x| x.1).unwrap_or(0.0);
                CalibrationSweep {
                    phase: g("phase"),
                    tilt: g("tilt"),
                    curve: g("curve"),
                    gibmag: g("gibmag"),
                    gibphase: g("gibphase"),
                    ogeemag: g("ogeemag"),
                    ogeephase: g("ogeephase"),
                }
            };
            (
                id,
                Calibration {
                    sweeps: [sweep(&kv[0..7]), sweep(&kv[7..14])],
                    uid: kv.get(14).map(|x| x.1 as u32).unwrap_or(0),
                },
            )
        })
        .collect()
}

#[test]
fn real_sixteen_station_recording() {
    let cal = calibrations();
    assert_eq!(cal.len(), 16);
    let opts = InversionOptions::default();
    let calibrate =
        |bs: BsId, raw: &[Lh2Sweeps; 4]| BsVectors(raw.map(|r| calibrated_lh1_of_raw(&cal[&bs], &r, &opts)));
    let mut samples = Vec::new();
    for (file, role) in [
        ("1_", SampleRole::Origin),
        ("2_", SampleRole::XAxis),
        ("3_", SampleRole::XyPlane),
        ("4_", SampleRole::XyPlane),
        ("5_", SampleRole::XyPlane),
        ("6_", SampleRole::XyPlane),
    ] {
        let mut acc: BTreeMap<BsId, (f64, [f64; 8])> = BTreeMap::new();
        for (bs, raw, _) in rows(file) {
            let v = calibrate(bs, &raw);
            let e = acc.entry(bs).or_insert((0.0, [0.0; 8]));
            e.0 += 1.0;
            for i in 0..4 {
                e.1[2 * i] += v.0[i].horizontal;
                e.1[2 * i + 1] += v.0[i].vertical;
            }
        }
        let angles = acc
            .into_iter()
            .map(|(b, (n, s))| {
                (
                    b,
                    BsVectors(std::array::from_fn(|i| Lh1Angles {
                        horizontal: s[2 * i] / n,
                        vertical: s[2 * i + 1] / n,
                    })),
                )
            })
            .collect();
        samples.push(Sample { role, angles, time_s: None, observations: Vec::new() });
    }
    // 18 ms matching: a group opens at its first packet; a later packet of
    // the same station overwrites; a packet after the window (or earlier
    // than the start) closes it; groups with < 2 stations are dropped.
    let mut start = f64::NEG_INFINITY;
    let mut group: BTreeMap<BsId, BsVectors> = BTreeMap::new();
    for (bs, raw, t) in rows("7_") {
        if t > start + 0.018 || t < start {
            if group.len() >= 2 {
                samples.push(Sample {
                    role: SampleRole::Space,
                    angles: std::mem::take(&mut group),
                    time_s: Some(start),
                    observations: Vec::new(),
                });
            }
            group.clear();
            start = t;
        }
        group.insert(bs, calibrate(bs, &raw));
    }
    if group.len() >= 2 {
        samples.push(Sample { role: SampleRole::Space, angles: group, time_s: Some(start), observations: Vec::new() });
    }
    let n_space = samples.iter().filter(|s| s.role == SampleRole::Space).count();
    assert_eq!(n_space, 2065, "same matching as the reference run");
    let session = Session { deck: DeckGeometry::default(), samples };
    let est = initial_estimate(&session, &InitialOptions::default()).expect("initial estimate");
    assert_eq!(est.world_from_bs.len(), 16);

    let reference: BTreeMap<BsId, Vector3<f64>> = yaml_numbers("Lighthouse_x16.yaml", "geos")
        .into_iter()
        .map(|(id, kv)| (id, Vector3::new(kv[0].1, kv[1].1, kv[2].1)))
        .collect();
    let pairs: Vec<_> = est
        .world_from_bs
        .iter()
        .filter(|(b, _)| **b != 14)
        .map(|(b, p)| (p.translation.vector, reference[b]))
        .collect();
    let fit = rigid_fit(&pairs).expect("fit");
    let d: BTreeMap<BsId, f64> = est
        .world_from_bs
        .iter()
        .map(|(b, p)| (*b, (fit * Point3::from(p.translation.vector) - Point3::from(reference[b])).norm()))
        .collect();
    let mut sorted: Vec<f64> = d.values().copied().collect();
    sorted.sort_by(f64::total_cmp);
    println!(
        "lighthouse16: kept {}/{} samples, σ̂ {:.2e} rad, tolerance ×{:.2}; vs Lighthouse_x16.yaml (rigid fit): median {:.3} m, max {:.3} m, BS 14 {:.3} m",
        est.kept_samples(),
        session.samples.len(),
        est.angle_noise,
        est.consistency_scale,
        sorted[8],
        sorted[15],
        d[&14]
    );
    assert!(est.kept_samples() as f64 >= 0.95 * session.samples.len() as f64);
    assert!(sorted[15] < 0.25, "{d:?}");
    assert!(d[&14] < 0.5, "BS 14 {}", d[&14]);
}
