//! The scene simulator: determinism, the measurement model, presets.

use lhgeo_geometry::calibration::{calibrated_bs_vectors, InversionOptions};
use lhgeo_geometry::ippe::reprojection_rms;
use lhgeo_geometry::sim::{angles_of, simulate, NoiseDomain, NoiseModel, SceneConfig};
use lhgeo_geometry::SampleRole;
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

#[test]
fn same_seed_same_session_other_seed_other_session() {
    let a = simulate(&SceneConfig::preset_a());
    let b = simulate(&SceneConfig::preset_a());
    assert_eq!(a, b);
    let mut cfg = SceneConfig::preset_a();
    cfg.seed += 1;
    assert_ne!(a.session, simulate(&cfg).session);
}

#[test]
fn preset_a_has_the_requested_samples() {
    let s = simulate(&SceneConfig::preset_a());
    let count = |r: SampleRole| s.session.samples.iter().filter(|x| x.role == r).count();
    assert_eq!(s.session.samples[0].role, SampleRole::Origin);
    assert_eq!(count(SampleRole::Origin), 1);
    assert_eq!(count(SampleRole::XAxis), 1);
    assert_eq!(count(SampleRole::XyPlane), 1);
    assert_eq!(count(SampleRole::Space), 200);
    assert_eq!(count(SampleRole::Verification), 20);
    assert_eq!(s.scene.world_from_bs.len(), 4);
    assert_eq!(s.true_world_from_cf.len(), s.session.samples.len());
    // Reference samples: origin at 0, x-axis at (1, 0, 0), xy-plane on z = 0, all flat.
    let x = s.session.samples.iter().position(|x| x.role == SampleRole::XAxis).unwrap();
    assert!((s.true_world_from_cf[x].translation.vector - nalgebra::Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    for (i, smp) in s.session.samples.iter().enumerate() {
        if matches!(smp.role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane) {
            assert!(s.true_world_from_cf[i].translation.vector.z.abs() < 1e-12);
            assert!((s.true_world_from_cf[i].rotation * nalgebra::Vector3::z()).z > 1.0 - 1e-12);
        }
        assert!(smp.angles.len() >= 2, "sample {i} sees {}", smp.angles.len());
    }
}

#[test]
fn at_most_four_base_stations_per_space_sample_and_in_view() {
    let s = simulate(&SceneConfig::preset_16_bs(300));
    let vis = s.scene.visibility;
    for (i, smp) in s.session.samples.iter().enumerate() {
        if matches!(smp.role, SampleRole::Space | SampleRole::Verification) {
            assert!(smp.angles.len() <= 4);
        }
        for id in smp.angles.keys() {
            let p = s.scene.world_from_bs[id].inverse() * Point3::from(s.true_world_from_cf[i].translation.vector);
            assert!(p.x > 0.0 && p.coords.norm() <= vis.max_range);
            assert!(p.y.atan2(p.x).abs() <= vis.h_fov && p.z.atan2(p.x).abs() <= vis.v_fov);
        }
    }
}

#[test]
fn noise_free_angles_match_the_truth_exactly() {
    let mut cfg = SceneConfig::preset_b();
    cfg.noise.sigma = 0.0;
    let s = simulate(&cfg);
    for (i, smp) in s.session.samples.iter().enumerate() {
        for (id, v) in &smp.angles {
            let bs_from_cf = s.scene.world_from_bs[id].inverse() * s.true_world_from_cf[i];
            assert_eq!(*v, angles_of(&s.session.deck, &bs_from_cf));
        }
    }
}

#[test]
fn noise_has_the_requested_size_in_both_domains() {
    for domain in [NoiseDomain::Lh1, NoiseDomain::Lh2] {
        let mut cfg = SceneConfig::preset_a();
        cfg.noise = NoiseModel { sigma: 1e-4, domain };
        cfg.dropout = 0.0;
        let s = simulate(&cfg);
        let (mut sum, mut n) = (0.0, 0usize);
        for (i, smp) in s.session.samples.iter().enumerate().skip(3) {
            for (id, v) in &smp.angles {
                let exact =
                    angles_of(&s.session.deck, &(s.scene.world_from_bs[id].inverse() * s.true_world_from_cf[i]));
                for (a, b) in v.0.iter().zip(exact.0.iter()) {
                    sum += (a.horizontal - b.horizontal).powi(2) + (a.vertical - b.vertical).powi(2);
                    n += 2;
                }
            }
        }
        let rms = (sum / n as f64).sqrt();
        // LH1: σ per angle. LH2: σ per sweep → h gets σ/√2, v more (≈ σ/(√2·tan 30°)) near the centre.
        let (lo, hi) = if domain == NoiseDomain::Lh1 { (0.95e-4, 1.05e-4) } else { (0.9e-4, 1.4e-4) };
        assert!(rms > lo && rms < hi, "{domain:?}: rms {rms:e}");
    }
}

#[test]
fn dropouts_and_outliers_are_applied() {
    let cfg = SceneConfig::preset_outliers();
    let s = simulate(&cfg);
    let n_blocks: usize = s.session.samples.iter().map(|x| x.angles.len()).sum();
    let frac = s.outlier_blocks.len() as f64 / n_blocks as f64;
    assert!(frac > 0.02 && frac < 0.09, "outlier fraction {frac}");
    // Outlier blocks reproject badly against their true pose (offsets are
    // uniform in ±3°, so a few are small: most, not all).
    let bad = s
        .outlier_blocks
        .iter()
        .filter(|(i, id)| {
            let bs_from_cf = s.scene.world_from_bs[id].inverse() * s.true_world_from_cf[*i];
            reprojection_rms(&s.session.deck, &s.session.samples[*i].angles[id], &bs_from_cf).unwrap()
                > 20.0 * cfg.noise.sigma
        })
        .count();
    assert!(bad as f64 >= 0.9 * s.outlier_blocks.len() as f64, "{bad} of {}", s.outlier_blocks.len());
    // Outliers come from their own random stream: the twin without them has
    // the same trajectory and noise, and differs exactly in the outlier blocks.
    let mut clean_cfg = cfg.clone();
    clean_cfg.outliers.fraction = 0.0;
    let clean = simulate(&clean_cfg);
    assert_eq!(clean.true_world_from_cf, s.true_world_from_cf);
    for (i, (a, b)) in s.session.samples.iter().zip(&clean.session.samples).enumerate() {
        assert_eq!(a.angles.keys().collect::<Vec<_>>(), b.angles.keys().collect::<Vec<_>>(), "sample {i}");
        for (id, v) in &a.angles {
            assert_eq!(v != &b.angles[id], s.outlier_blocks.contains(&(i, *id)), "sample {i} bs {id}");
        }
    }
    // Reference samples are averages: no outliers there.
    use lhgeo_geometry::SampleRole::{Space, Verification};
    assert!(s.outlier_blocks.iter().all(|(i, _)| matches!(s.session.samples[*i].role, Space | Verification)));
    let mut no_drop = cfg.clone();
    no_drop.dropout = 0.0;
    no_drop.outliers.fraction = 0.0;
    let full = simulate(&no_drop);
    let n_full: usize = full.session.samples.iter().map(|x| x.angles.len()).sum();
    assert!(n_full > n_blocks, "dropouts remove blocks ({n_full} vs {n_blocks})");
}

#[test]
fn live_stream_raw_sweeps_calibrate_back_to_the_angles() {
    let s = simulate(&SceneConfig::preset_a());
    let pose = s.true_world_from_cf[10];
    let angles = s.scene.visible_angles(&pose);
    let raw = s.scene.visible_raw_sweeps(&pose);
    assert!(!angles.is_empty());
    assert_eq!(angles.keys().collect::<Vec<_>>(), raw.keys().collect::<Vec<_>>());
    for (id, r) in &raw {
        let back = calibrated_bs_vectors(&s.scene.calibrations[id], r, &InversionOptions::default());
        for (a, b) in back.0.iter().zip(angles[id].0.iter()) {
            assert!((a.horizontal - b.horizontal).abs() < 1e-9 && (a.vertical - b.vertical).abs() < 1e-9);
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noisy = s.scene.noisy_visible_angles(&pose, &NoiseModel { sigma: 1e-4, domain: NoiseDomain::Lh1 }, &mut rng);
    assert_eq!(noisy.len(), angles.len());
    assert!(noisy.iter().any(|(id, v)| v != &angles[id]));
}

#[test]
fn multi_room_origin_sees_only_its_room() {
    let s = simulate(&SceneConfig::preset_multi_room());
    let origin: Vec<_> = s.session.samples[0].angles.keys().copied().collect();
    assert!(origin.iter().all(|&b| b < 3), "{origin:?}");
    let seen: std::collections::BTreeSet<_> = s.session.samples.iter().flat_map(|x| x.angles.keys().copied()).collect();
    assert_eq!(seen.len(), 9, "every room is visited");
}

#[test]
fn noisy_raw_sweeps_calibrate_to_noisy_angles() {
    let s = simulate(&SceneConfig::preset_a());
    let pose = s.true_world_from_cf[20];
    let exact = s.scene.visible_angles(&pose);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let raw = s.scene.noisy_visible_raw_sweeps(&pose, &NoiseModel { sigma: 4e-5, domain: NoiseDomain::Lh2 }, &mut rng);
    let mut worst: f64 = 0.0;
    for (id, r) in &raw {
        let back = calibrated_bs_vectors(&s.scene.calibrations[id], r, &InversionOptions::default());
        for (a, b) in back.0.iter().zip(exact[id].0.iter()) {
            worst = worst.max((a.horizontal - b.horizontal).abs()).max((a.vertical - b.vertical).abs());
        }
    }
    assert!(worst > 0.0 && worst < 10.0 * 4e-5 * 2.0, "{worst}");
}
