//! Raw LH2 import against ground truth: the simulator's scene gives raw
//! (uncalibrated) sweeps through its calibrations; written in the
//! `lighthouse16` text layout, imported with those calibrations, the samples
//! must be the scene's calibrated angles again.

use std::fmt::Write;

use lhgeo_formats::*;
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{BsVectors, SampleRole};

fn line(out: &mut String, bs: u8, raw: &[lhgeo_geometry::model::Lh2Sweeps; 4], t: f64, jitter: f64) {
    write!(out, "full-rotation, {bs}").unwrap();
    for s in raw {
        write!(out, ", {:?}", s.first + jitter).unwrap();
    }
    for s in raw {
        write!(out, ", {:?}", s.second - jitter).unwrap();
    }
    writeln!(out, ", {t:.6}").unwrap();
}

fn max_diff(a: &BsVectors, b: &BsVectors) -> f64 {
    a.0.iter()
        .zip(&b.0)
        .map(|(x, y)| (x.horizontal - y.horizontal).abs().max((x.vertical - y.vertical).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn raw_import_recovers_the_simulated_angles() {
    let mut cfg = SceneConfig::preset_a();
    cfg.space_samples = 30;
    cfg.verification_samples = 0;
    let sim = simulate(&cfg);
    let scene = &sim.scene;

    // Static file at the origin sample's true pose: 40 rotations per station,
    // symmetric ±2e-5 rad jitter (mean zero) and one reflection per station.
    let origin_pose = sim.true_world_from_cf[0];
    let truth_origin = scene.visible_angles(&origin_pose);
    assert!(truth_origin.len() >= 2);
    let mut origin_txt = String::from("File size: 1\nLost sync @ 0, recovered after 27300 bytes\n");
    let raw0 = scene.visible_raw_sweeps(&origin_pose);
    for k in 0..40 {
        for (bs, raw) in &raw0 {
            let j = if k % 2 == 0 { 2e-5 } else { -2e-5 };
            line(&mut origin_txt, *bs, raw, 17.0 + k as f64 * 0.02, j);
        }
    }
    for (bs, raw) in &raw0 {
        line(&mut origin_txt, *bs, raw, 18.0, 0.05); // reflection
    }
    origin_txt.push_str("1313 full rotations on all sensors found\n");

    // Moving file: one rotation per station and pose, stations 2 ms apart,
    // poses 100 ms apart.
    let space: Vec<usize> =
        sim.session.samples.iter().enumerate().filter(|(_, s)| s.role == SampleRole::Space).map(|(i, _)| i).collect();
    let mut moving_txt = String::new();
    let mut expected = Vec::new();
    for (n, &i) in space.iter().enumerate() {
        let pose = sim.true_world_from_cf[i];
        let vis = scene.visible_angles(&pose);
        if vis.len() < 2 {
            continue;
        }
        for (k, (bs, raw)) in scene.visible_raw_sweeps(&pose).iter().enumerate() {
            line(&mut moving_txt, *bs, raw, 100.0 + n as f64 * 0.1 + k as f64 * 0.002, 0.0);
        }
        expected.push(vis);
    }

    let inputs = [
        RawInput { name: "origin", text: &origin_txt, role: SampleRole::Origin },
        RawInput { name: "moving", text: &moving_txt, role: SampleRole::Space },
    ];
    let (session, reports) = import_raw(&inputs, &scene.calibrations, &GroupingOptions::default()).unwrap();
    assert_eq!(reports[0].skipped_lines, 3);
    assert_eq!(reports[0].static_stats.values().map(|s| s.rejected).collect::<Vec<_>>(), vec![1; raw0.len()]);

    // Origin: the robust mean removes the reflection and the jitter averages out
    // (the calibration model is slightly non-linear: allow 1e-8 rad).
    let origin = &session.samples[0];
    assert_eq!(origin.angles.keys().collect::<Vec<_>>(), truth_origin.keys().collect::<Vec<_>>());
    for (bs, v) in &truth_origin {
        let d = max_diff(&origin.angles[bs], v);
        assert!(d < 1e-8, "origin BS {bs}: {d:e} rad");
    }
    // Moving: one sample per pose, the calibrated angles exactly (to the
    // printed precision of the raw file and the inversion's 1e-12 rad).
    assert_eq!(session.samples.len() - 1, expected.len());
    for (s, vis) in session.samples[1..].iter().zip(&expected) {
        assert_eq!(s.angles.keys().collect::<Vec<_>>(), vis.keys().collect::<Vec<_>>());
        for (bs, v) in vis {
            let d = max_diff(&s.angles[bs], v);
            assert!(d < 1e-10, "space BS {bs}: {d:e} rad");
        }
    }
}
