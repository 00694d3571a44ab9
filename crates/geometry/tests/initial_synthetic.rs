//! Initial estimate on seeded synthetic scenes with known truth: the
//! benchmark scenes (A, B, C, outliers, multi-room chain, 16 stations), a
//! noise sweep and harder variants.
//!
//! Errors are measured in the raw frame (the origin sample's cf frame, no
//! alignment): `bs_position_*` includes the gauge error of the single-shot
//! origin sample, `bs_position_aligned_*` removes it with a rigid fit.
//! Run with `--nocapture` to see the numbers.

use lhgeo_geometry::initial::{initial_estimate, InitialEstimate, InitialOptions, RejectReason};
use lhgeo_geometry::sim::{simulate, NoiseDomain, NoiseModel, PoseErrors, SceneConfig, SimulatedSession};
use lhgeo_geometry::SampleRole;

fn used_samples(sim: &SimulatedSession) -> usize {
    sim.session.samples.iter().filter(|s| s.role != SampleRole::Verification).count()
}

fn run(name: &str, cfg: &SceneConfig) -> (SimulatedSession, InitialEstimate, PoseErrors) {
    let sim = simulate(cfg);
    let est = initial_estimate(&sim.session, &InitialOptions::default()).expect("initial estimate");
    let e = sim.errors_in_raw_frame(&est.world_from_bs, &est.world_from_cf);
    println!(
        "{name}: {} BS, σ̂ {:.2e} rad, kept {}/{} samples, {} blocks dropped, BS pos raw mean/max {:.1}/{:.1} mm, \
         aligned {:.1}/{:.1} mm, rot mean/max {:.3}/{:.3}°, cf pos mean/max {:.1}/{:.1} mm",
        sim.scene.world_from_bs.len(),
        est.angle_noise,
        est.kept_samples(),
        used_samples(&sim),
        est.rejected.iter().filter(|r| r.bs.is_some()).count(),
        e.bs_position_mean * 1e3,
        e.bs_position_max * 1e3,
        e.bs_position_aligned_mean * 1e3,
        e.bs_position_aligned_max * 1e3,
        e.bs_rotation_mean.to_degrees(),
        e.bs_rotation_max.to_degrees(),
        e.cf_position_mean * 1e3,
        e.cf_position_max * 1e3,
    );
    (sim, est, e)
}

#[test]
fn scene_a_is_close_to_truth_and_keeps_samples() {
    let (sim, est, e) = run("A", &SceneConfig::preset_a());
    assert_eq!(e.bs_missing, 0);
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.01, "{e:?}");
    assert!(e.bs_position_max < 0.2, "{e:?}");
    assert!(e.bs_rotation_max < 2f64.to_radians(), "{e:?}");
    // The origin sample defines the frame exactly.
    let origin = sim.session.samples.iter().position(|s| s.role == SampleRole::Origin).unwrap();
    assert_eq!(est.world_from_cf[origin], Some(lhgeo_geometry::Pose::identity()));
}

#[test]
fn verification_samples_are_never_used() {
    let (sim, est, _) = run("A/verification", &SceneConfig::preset_a());
    for (i, s) in sim.session.samples.iter().enumerate() {
        if s.role == SampleRole::Verification {
            assert!(est.world_from_cf[i].is_none());
            assert!(est.rejected.iter().any(|r| r.sample == i && r.reason == RejectReason::Verification));
        }
    }
}

#[test]
fn noise_sweep_keeps_at_least_95_percent() {
    // cflib 0.1.34 drops 37 / 149 / 187 of 196 samples at σ = 1e-4 / 2e-4 / 4e-4 (LH1 domain).
    for (k, &sigma) in [0.0, 2e-5, 5e-5, 1e-4, 2e-4].iter().enumerate() {
        let mut cfg = SceneConfig::preset_a();
        cfg.seed = 100 + k as u64;
        cfg.noise = NoiseModel { sigma, domain: NoiseDomain::Lh1 };
        let (sim, est, e) = run(&format!("sweep σ={sigma:.0e}"), &cfg);
        let n = used_samples(&sim);
        assert!(est.kept_samples() as f64 >= 0.95 * n as f64, "σ {sigma}: kept {} of {n}", est.kept_samples());
        assert_eq!(e.bs_missing, 0);
        // Loose bounds proportional to σ. The shape (aligned) error follows
        // the noise model σ·d²/ρ averaged over the samples (≈ 90 m/rad · σ
        // here); the raw-frame error is dominated by the single-shot origin
        // sample that defines the frame (≈ σ·d/ρ rad of gauge rotation).
        assert!(e.bs_position_aligned_max < 1e-3 + 150.0 * sigma, "σ {sigma}: {e:?}");
        assert!(e.bs_position_max < 1e-2 + 2000.0 * sigma, "σ {sigma}: {e:?}");
        assert!(e.bs_rotation_max < 2e-3 + 500.0 * sigma, "σ {sigma}: {e:?}");
        if sigma == 0.0 {
            assert_eq!(est.kept_samples(), n);
            assert!(e.bs_position_max < 1e-6 && e.bs_rotation_max < 1e-6, "noise free must be exact: {e:?}");
        }
    }
}

#[test]
fn origin_yawed_170_degrees() {
    // cflib's case D: the deck at the origin rotated by 170°.
    let mut cfg = SceneConfig::preset_a();
    cfg.seed = 44;
    cfg.origin_yaw = 170f64.to_radians();
    let (sim, est, e) = run("D yaw 170°", &cfg);
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.01 && e.bs_rotation_max < 2f64.to_radians(), "{e:?}");
}

#[test]
fn lh2_domain_noise_with_averaged_reference_samples() {
    // Reference samples averaged over 50 packets (as cflib's reader does):
    // the frame (origin) error shrinks accordingly.
    let mut cfg = SceneConfig::preset_a();
    cfg.reference_averaging = 50;
    let (_, _, e_avg) = run("A, averaged refs", &cfg);
    let (_, _, e_single) = run("A, single-shot refs", &SceneConfig::preset_a());
    assert!(e_avg.bs_rotation_max < e_single.bs_rotation_max, "{e_avg:?} vs {e_single:?}");
    assert!(e_avg.bs_position_max < 0.05, "{e_avg:?}");
}

#[test]
fn adaptive_tolerance_absorbs_motion_between_stations() {
    // Emulate a moving deck: within a 18 ms matching window each station
    // sees a slightly different pose (σ 2 cm, 1°), which IPPE's per-station
    // residual cannot reveal. The measured consistency scale widens the
    // tolerances (the real 16-BS recording needs ×1.9).
    use lhgeo_geometry::sim::angles_of;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let mut cfg = SceneConfig::preset_a();
    cfg.seed = 77;
    let mut sim = simulate(&cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let dp = Normal::new(0.0, 0.02).unwrap();
    let dr = Normal::new(0.0, 1f64.to_radians()).unwrap();
    for (i, smp) in sim.session.samples.iter_mut().enumerate() {
        if smp.role != SampleRole::Space {
            continue;
        }
        for (id, v) in smp.angles.iter_mut() {
            let jitter = lhgeo_geometry::Pose::from_parts(
                Translation3::new(dp.sample(&mut rng), dp.sample(&mut rng), dp.sample(&mut rng)),
                UnitQuaternion::from_euler_angles(dr.sample(&mut rng), dr.sample(&mut rng), dr.sample(&mut rng)),
            );
            let moved = jitter * sim.true_world_from_cf[i];
            let exact_now =
                angles_of(&sim.session.deck, &(sim.scene.world_from_bs[id].inverse() * sim.true_world_from_cf[i]));
            let exact_moved = angles_of(&sim.session.deck, &(sim.scene.world_from_bs[id].inverse() * moved));
            // Keep the simulated noise, move the pose.
            for k in 0..4 {
                v.0[k].horizontal += exact_moved.0[k].horizontal - exact_now.0[k].horizontal;
                v.0[k].vertical += exact_moved.0[k].vertical - exact_now.0[k].vertical;
            }
        }
    }
    let n = used_samples(&sim);
    let fixed =
        initial_estimate(&sim.session, &InitialOptions { adaptive_tolerance: false, ..InitialOptions::default() })
            .unwrap();
    let adaptive = initial_estimate(&sim.session, &InitialOptions::default()).unwrap();
    let e = sim.errors_in_raw_frame(&adaptive.world_from_bs, &adaptive.world_from_cf);
    println!(
        "moving deck: fixed tolerances keep {}/{n}, adaptive (×{:.2}) keeps {}/{n}, aligned max {:.1} mm",
        fixed.kept_samples(),
        adaptive.consistency_scale,
        adaptive.kept_samples(),
        e.bs_position_aligned_max * 1e3
    );
    assert_eq!(fixed.consistency_scale, 1.0);
    assert!(adaptive.consistency_scale > 1.2, "{}", adaptive.consistency_scale);
    assert!(adaptive.kept_samples() > fixed.kept_samples());
    assert!(adaptive.kept_samples() as f64 >= 0.95 * n as f64);
    assert!(e.bs_position_aligned_max < 0.02, "{e:?}");
}

#[test]
fn outliers_are_rejected_and_do_not_bias() {
    let (sim, est, e) = run("outliers", &SceneConfig::preset_outliers());
    assert!(!sim.outlier_blocks.is_empty());
    // Outlier blocks that were not caught must not have been used in a kept sample … we can only
    // check the observable part: most outlier blocks are rejected (block-wise or with their sample).
    let caught = sim
        .outlier_blocks
        .iter()
        .filter(|(i, b)| est.world_from_cf[*i].is_none() || est.is_block_rejected(*i, *b))
        .count();
    println!("outliers: {caught}/{} outlier blocks rejected", sim.outlier_blocks.len());
    assert!(caught as f64 >= 0.9 * sim.outlier_blocks.len() as f64);
    assert!(est.kept_samples() as f64 >= 0.9 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.01, "{e:?}");
    assert!(e.bs_rotation_max < 2f64.to_radians(), "{e:?}");
}

#[test]
fn scene_b_eight_stations() {
    let (sim, est, e) = run("B", &SceneConfig::preset_b());
    assert_eq!(e.bs_missing, 0);
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.02, "{e:?}");
    assert!(e.bs_rotation_max < 2f64.to_radians(), "{e:?}");
}

#[test]
fn scene_c_noisy() {
    let (sim, est, e) = run("C", &SceneConfig::preset_c());
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.05, "{e:?}");
}

#[test]
fn multi_room_chain() {
    let cfg = SceneConfig::preset_multi_room();
    let sim = simulate(&cfg);
    let o = sim.session.samples.iter().position(|s| s.role == SampleRole::Origin).unwrap();
    let origin_sees = sim.session.samples[o].angles.len();
    let (sim, est, e) = run("multi-room", &cfg);
    assert!(origin_sees < sim.scene.world_from_bs.len() / 2, "origin sees {origin_sees}");
    assert_eq!(e.bs_missing, 0, "all rooms chained");
    assert!(est.kept_samples() as f64 >= 0.9 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.05, "{e:?}");
}

#[test]
fn sixteen_stations() {
    let (sim, est, e) = run("16 BS", &SceneConfig::preset_16_bs(600));
    assert_eq!(e.bs_missing, 0);
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.05, "{e:?}");
    assert!(!est.rejected.iter().any(|r| matches!(r.reason, RejectReason::UnknownBaseStation)));
}

#[test]
fn sparsely_visited_origin_room_does_not_flip_the_frame() {
    // Regression (found with the seed sweep): when the origin's room is
    // hardly visited, its stations are linked to each other only by the
    // origin sample. They used to confirm their own (mirror) candidates and
    // rotate the whole estimate by ≈ 86°. Now such stations do not vote and
    // are reported in `single_sample_bs`.
    let mut flagged = 0;
    for seed in [3u64, 5, 11, 13] {
        let mut cfg = SceneConfig::preset_multi_room();
        cfg.seed = 1000 + seed;
        cfg.origin_yaw = seed as f64 * 0.7;
        cfg.volume_min[0] = 1.5; // space samples only from the edge of room 1 on
        let (_, est, e) = run(&format!("sparse room 1, seed {seed}"), &cfg);
        assert_eq!(e.bs_missing, 0);
        assert!(e.bs_rotation_max < 5f64.to_radians(), "seed {seed}: {e:?}");
        assert!(e.bs_position_max < 0.5, "seed {seed}: {e:?}");
        flagged += est.single_sample_bs.len();
    }
    assert!(flagged > 0, "the weakly linked stations are reported");
}

#[test]
fn large_hall_far_stations_keep_samples() {
    // Distance-relative thresholds: 8 stations on a 7.5 m ring, 4.5 m high,
    // up to 12 m away, σ = 1e-4 rad. IPPE errors grow as d² here (≈ 0.5 m
    // per sample at 10 m), far beyond cflib's absolute 0.5 m / 0.8 m limits.
    use lhgeo_geometry::sim::{BsLayout, NoiseDomain, NoiseModel, Ring};
    let mut cfg = SceneConfig::preset_b();
    cfg.seed = 21;
    cfg.layout = BsLayout::Ring(Ring {
        count: 8,
        radius: 7.5,
        height: 4.5,
        center: [0.0, 0.0],
        aim_at: [0.0, 0.0, 0.5],
        jitter_position: 0.3,
        jitter_angle: 5f64.to_radians(),
        phase: 0.2,
    });
    cfg.volume_min = [-6.0, -6.0, 0.0];
    cfg.volume_max = [6.0, 6.0, 2.5];
    cfg.visibility.max_range = 12.0;
    cfg.noise = NoiseModel { sigma: 1e-4, domain: NoiseDomain::Lh1 };
    let (sim, est, e) = run("large hall", &cfg);
    assert_eq!(e.bs_missing, 0);
    assert!(est.kept_samples() as f64 >= 0.95 * used_samples(&sim) as f64);
    assert!(e.bs_position_aligned_max < 0.15, "{e:?}");
    assert!(e.bs_rotation_max < 5f64.to_radians(), "{e:?}");
}
