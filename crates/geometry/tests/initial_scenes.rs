//! Initial estimate on the harder benchmark scenes: outliers, many base
//! stations, a multi-room chain. Run with `--nocapture` for the numbers.

use lhgeo_geometry::initial::{initial_estimate, InitialEstimate, InitialOptions, RejectReason};
use lhgeo_geometry::sim::{simulate, PoseErrors, SceneConfig, SimulatedSession};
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
