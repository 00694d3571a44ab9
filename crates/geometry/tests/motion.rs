//! The moving-sample model (crate::motion): finite-difference checks of its
//! 2×12 and 2×6 Jacobians, the local pose + twist fit, and the whole
//! pipeline on a simulated moving capture against its truth.

use lhgeo_geometry::estimate::{estimate, EstimateOptions, MotionChoice};
use lhgeo_geometry::motion::{oplus, pose_at, refine_moving_cf, ObservationMotion, TimedStation, Twist, Vector12};
use lhgeo_geometry::residual::{MeasuredAngles, PairGeometry, RobustLoss};
use lhgeo_geometry::sim::{aimed, angles_of, simulate_moving, MotionConfig, SceneConfig};
use lhgeo_geometry::so3;
use lhgeo_geometry::{DeckGeometry, Lh1Angles, Pose, SampleRole};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn residual(bs: &Pose, cf: &Pose, tw: &Twist, tau: f64, s: &Point3<f64>, m: &Lh1Angles) -> nalgebra::Vector2<f64> {
    PairGeometry::new(bs, &pose_at(cf, tw, tau)).residual(s, m)
}

#[test]
fn moving_jacobians_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let deck = DeckGeometry::default();
    let mut worst: f64 = 0.0;
    for case in 0..300 {
        let cf_pos = Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.0..2.0));
        let bs_pos = Vector3::new(rng.random_range(3.0..5.0), rng.random_range(-3.0..3.0), rng.random_range(2.0..3.0));
        let bs = aimed(&Point3::from(bs_pos), &Point3::from(cf_pos));
        let w = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-3.0..3.0));
        let cf = Pose::from_parts(Translation3::from(cf_pos), UnitQuaternion::from_rotation_matrix(&so3::exp(&w)));
        // fast turns (up to 5 rad/s) and long lever times, so every term matters
        let tw = Twist::from_fn(|i, _| if i < 3 { rng.random_range(-5.0..5.0) } else { rng.random_range(-1.0..1.0) });
        let tau = if case % 10 == 0 { 0.0 } else { rng.random_range(-0.05..0.05) };
        let s = deck.sensors[case % 4];
        let m = Lh1Angles { horizontal: 0.05, vertical: -0.02 };
        let om = ObservationMotion::new(&cf, &tw, tau);
        let a = om.sensor(&bs, &s, &MeasuredAngles::from(&m));
        assert!((a.residual - residual(&bs, &cf, &tw, tau, &s, &m)).amax() < 1e-12);
        let h = 1e-6;
        for i in 0..12 {
            let mut d = Vector12::zeros();
            d[i] = h;
            let (p1, t1) = oplus(&cf, &tw, &d);
            let (p2, t2) = oplus(&cf, &tw, &(-d));
            let n = (residual(&bs, &p1, &t1, tau, &s, &m) - residual(&bs, &p2, &t2, tau, &s, &m)) / (2.0 * h);
            let col = a.d_r_d_motion.column(i);
            let err = (col - n).amax() / n.amax().max(1e-3);
            worst = worst.max(err);
            assert!(err < 1e-5, "case {case} motion column {i}: analytic {col} numeric {n}");
        }
        for i in 0..6 {
            let mut d = Vector6::zeros();
            d[i] = h;
            let n = (residual(&so3::oplus(&bs, &d), &cf, &tw, tau, &s, &m)
                - residual(&so3::oplus(&bs, &(-d)), &cf, &tw, tau, &s, &m))
                / (2.0 * h);
            let col = a.d_r_d_bs.column(i);
            let err = (col - n).amax() / n.amax().max(1e-3);
            assert!(err < 1e-5, "case {case} station column {i}: analytic {col} numeric {n}");
        }
    }
    assert!(worst > 0.0);
}

#[test]
fn left_jacobian_is_the_derivative_of_exp() {
    let phi = Vector3::new(0.4, -0.9, 0.3);
    let jl = lhgeo_geometry::motion::left_jacobian(&phi);
    let h = 1e-6;
    for i in 0..3 {
        let mut d = Vector3::zeros();
        d[i] = h;
        // exp(φ + d) exp(φ)ᵀ = exp(J_l d)
        let r = so3::exp(&(phi + d)) * so3::exp(&phi).inverse();
        let n = so3::log(&r) / h;
        assert!((n - jl.column(i)).amax() < 1e-5, "{n} vs {}", jl.column(i));
    }
}

/// Noise-free packets of a deck moving at 0.8 m/s and turning at 2 rad/s:
/// the local fit recovers pose and twist exactly, the static fit cannot.
#[test]
fn local_fit_recovers_pose_and_twist() {
    let deck = DeckGeometry::default();
    let truth = Pose::from_parts(Translation3::new(0.3, -0.2, 1.0), UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7));
    let tw = Twist::new(0.3, -0.5, 2.0, 0.8, -0.3, 0.1);
    let stations = [
        aimed(&Point3::new(3.0, 2.0, 2.5), &Point3::new(0.0, 0.0, 0.5)),
        aimed(&Point3::new(-3.0, 2.5, 2.5), &Point3::new(0.0, 0.0, 0.5)),
        aimed(&Point3::new(-2.0, -3.0, 2.5), &Point3::new(0.0, 0.0, 0.5)),
        aimed(&Point3::new(2.5, -3.0, 2.5), &Point3::new(0.0, 0.0, 0.5)),
    ];
    let taus = [-0.008, -0.003, 0.002, 0.009];
    let obs: Vec<TimedStation> = stations
        .iter()
        .zip(taus)
        .map(|(bs, tau)| TimedStation {
            world_from_bs: *bs,
            tau,
            angles: angles_of(&deck, &(bs.inverse() * pose_at(&truth, &tw, tau))),
        })
        .collect();
    let start = Pose::from_parts(Translation3::new(0.31, -0.21, 1.0), truth.rotation);
    let fit = refine_moving_cf(&obs, &deck, &start, &RobustLoss::Squared);
    assert!((fit.world_from_cf.translation.vector - truth.translation.vector).norm() < 1e-7);
    // the linear velocity is well observed, the rotation rate only through the 30 mm deck
    assert!((fit.twist.fixed_rows::<3>(3) - tw.fixed_rows::<3>(3)).amax() < 1e-4, "twist {} vs {tw}", fit.twist);
    assert!((fit.twist.fixed_rows::<3>(0) - tw.fixed_rows::<3>(0)).amax() < 0.05, "twist {} vs {tw}", fit.twist);
    assert!(fit.rms_rad < 1e-7, "rms {}", fit.rms_rad);
    let pairs: Vec<_> = obs.iter().map(|o| (o.world_from_bs, o.angles)).collect();
    let st = lhgeo_geometry::refine::refine_cf_pose(&pairs, &deck, &start, &RobustLoss::Squared);
    assert!(st.rms_rad > 1e-4, "a static pose cannot explain 7 mm of motion: rms {}", st.rms_rad);
}

fn moving_scene(seed: u64) -> lhgeo_geometry::sim::MovingSimulation {
    let mut c = SceneConfig::preset_b();
    c.seed = seed;
    c.reference_averaging = 50;
    c.xy_plane_samples = 2;
    let m = MotionConfig { duration_s: 8.0, ..Default::default() };
    simulate_moving(&c, &m)
}

/// Mean station position error (aligned, world frame) and the mean
/// predicted σ of the solution.
fn errors(sim: &lhgeo_geometry::sim::MovingSimulation, choice: MotionChoice) -> (f64, f64, bool) {
    let opts = EstimateOptions {
        motion: lhgeo_geometry::estimate::MotionOptions { model: choice, ..Default::default() },
        // the reference samples average 50 packets: their true weight, so σ is the bound
        reference_sample_weight: 50.0,
        ..Default::default()
    };
    let sol = estimate(&sim.sim.session, &opts, &mut |_| std::ops::ControlFlow::Continue(())).expect("solves");
    let mut e = 0.0;
    let mut s = 0.0;
    for (b, p) in &sol.world_from_bs {
        e += (p.translation.vector - sim.sim.scene.world_from_bs[b].translation.vector).norm_squared();
        s += sol.diagnostics.base_stations[b].position_sigma_m.unwrap_or(f64::NAN).powi(2);
    }
    let n = sol.world_from_bs.len() as f64;
    println!(
        "{choice:?}: σ̂ {:.3e}, {} samples ({} moving), motion {:?}, rounds {}, iterations {}, {:?}",
        sol.diagnostics.sigma_rad,
        sol.world_from_cf.len(),
        sol.sample_twist.len(),
        sol.motion,
        sol.rounds,
        sol.refine.iterations,
        sol.refine.termination
    );
    ((e / n).sqrt(), (s / n).sqrt(), sol.motion.moving)
}

/// The simulator moves: packets in time order, each station at its own
/// rate, samples made of packets at different times, and the truth follows.
#[test]
fn moving_simulator_streams_in_time_order() {
    let sim = moving_scene(5);
    assert!(sim.packets.windows(2).all(|w| w[0].time_s <= w[1].time_s));
    let space: Vec<_> = sim.sim.session.samples.iter().filter(|s| s.role == SampleRole::Space).collect();
    assert!(space.len() > 200, "{} samples", space.len());
    assert!(space.iter().all(|s| s.observations.len() >= 2 && s.time_span_s() <= 0.010 + 1e-12));
    let speeds: Vec<f64> = sim
        .true_twist
        .iter()
        .zip(&sim.sim.session.samples)
        .filter(|(_, s)| s.role == SampleRole::Space)
        .map(|(t, _)| (t[3] * t[3] + t[4] * t[4] + t[5] * t[5]).sqrt())
        .collect();
    let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
    assert!((0.35..0.65).contains(&mean), "mean speed {mean}");
}

/// On a moving capture the static model is biased far beyond its own σ;
/// the motion model (chosen from the data) is at its σ.
#[test]
fn static_model_is_biased_on_a_moving_capture_and_the_motion_model_is_not() {
    let sim = moving_scene(5);
    let (e_static, s_static, m_static) = errors(&sim, MotionChoice::Static);
    let (e_auto, s_auto, m_auto) = errors(&sim, MotionChoice::Auto);
    println!("static: error {e_static:.5} σ {s_static:.5}; motion: error {e_auto:.5} σ {s_auto:.5}");
    assert!(!m_static);
    assert!(m_auto, "the data must select the motion model");
    assert!(e_static > 3.0 * s_auto, "static: error {e_static} vs the motion model's σ {s_auto}");
    assert!(e_auto < 2.0 * s_auto, "moving: error {e_auto} vs σ {s_auto}");
    assert!(e_auto < 0.5 * e_static, "moving {e_auto} vs static {e_static}");
}

/// A deck at rest streamed with times keeps the static model.
#[test]
fn a_deck_at_rest_keeps_the_static_model() {
    let mut c = SceneConfig::preset_b();
    c.seed = 9;
    c.reference_averaging = 50;
    let m = MotionConfig { duration_s: 6.0, speed_m_s: 0.0, yaw_amplitude: 0.0, ..Default::default() };
    // a resting deck at one place would be one sample: a slow crawl instead
    let m = MotionConfig { speed_m_s: 0.002, ..m };
    let sim = simulate_moving(&c, &m);
    let (_, _, moving) = errors(&sim, MotionChoice::Auto);
    assert!(!moving, "2 mm/s must not select the motion model");
}

/// The sweep-domain residual of one sensor at its own time, from the
/// definition (pose at τ_k, translation moved on by δτ·v, the plane angle
/// of crate::model) — the reference the analytic rows are checked against.
fn sweep_residual(bs: &Pose, cf: &Pose, tw: &Twist, tau: f64, dtau: f64, s: &Point3<f64>, k: usize, m: f64) -> f64 {
    let p = pose_at(cf, tw, tau) * s + Vector3::new(tw[3], tw[4], tw[5]) * dtau;
    let q = bs.inverse() * p;
    let a = lhgeo_geometry::model::lh2_of_lh1(&lhgeo_geometry::model::lh1_of_point(&q));
    m - if k == 0 { a.first } else { a.second }
}

#[test]
fn sweep_jacobians_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let deck = DeckGeometry::default();
    let mut worst: f64 = 0.0;
    for case in 0..400 {
        let cf_pos = Vector3::new(rng.random_range(-2.0..2.0), rng.random_range(-2.0..2.0), rng.random_range(0.0..2.0));
        // stations above and below the deck, so both signs of the plane term occur
        let bs_pos = Vector3::new(rng.random_range(3.0..5.0), rng.random_range(-3.0..3.0), rng.random_range(-1.0..3.0));
        let bs = aimed(&Point3::from(bs_pos), &Point3::from(cf_pos));
        let w = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-3.0..3.0));
        let cf = Pose::from_parts(Translation3::from(cf_pos), UnitQuaternion::from_rotation_matrix(&so3::exp(&w)));
        let tw = Twist::from_fn(|i, _| if i < 3 { rng.random_range(-5.0..5.0) } else { rng.random_range(-1.0..1.0) });
        let tau = if case % 10 == 0 { 0.0 } else { rng.random_range(-0.05..0.05) };
        let dtau = if case % 7 == 0 { 0.0 } else { rng.random_range(-2e-4..2e-4) };
        let s = deck.sensors[case % 4];
        let k = (case / 4) % 2;
        let m = rng.random_range(-0.3..0.3);
        let om = ObservationMotion::new(&cf, &tw, tau);
        let pg = PairGeometry::new(&bs, om.pose());
        let v = Vector3::new(tw[3], tw[4], tw[5]);
        let a = om.sweep_in(&pg, &v, &s, k, dtau, m);
        let r0 = sweep_residual(&bs, &cf, &tw, tau, dtau, &s, k, m);
        assert!((a.residual - r0).abs() < 1e-12, "case {case}: {} vs {r0}", a.residual);
        let h = 1e-6;
        for i in 0..12 {
            let mut d = Vector12::zeros();
            d[i] = h;
            let (p1, t1) = oplus(&cf, &tw, &d);
            let (p2, t2) = oplus(&cf, &tw, &(-d));
            let n = (sweep_residual(&bs, &p1, &t1, tau, dtau, &s, k, m)
                - sweep_residual(&bs, &p2, &t2, tau, dtau, &s, k, m))
                / (2.0 * h);
            let an = a.d_r_d_motion[i];
            let err = (an - n).abs() / n.abs().max(1e-3);
            worst = worst.max(err);
            assert!(err < 1e-5, "case {case} motion column {i}: analytic {an} numeric {n}");
        }
        for i in 0..6 {
            let mut d = Vector6::zeros();
            d[i] = h;
            let n = (sweep_residual(&so3::oplus(&bs, &d), &cf, &tw, tau, dtau, &s, k, m)
                - sweep_residual(&so3::oplus(&bs, &(-d)), &cf, &tw, tau, dtau, &s, k, m))
                / (2.0 * h);
            let an = a.d_r_d_bs[i];
            let err = (an - n).abs() / n.abs().max(1e-3);
            assert!(err < 1e-5, "case {case} station column {i}: analytic {an} numeric {n}");
        }
    }
    assert!(worst > 0.0);
}

#[test]
fn sweep_offsets_follow_the_rotor() {
    // a sensor straight ahead is crossed a third and two thirds into the revolution
    let straight = lhgeo_geometry::model::Lh2Sweeps { first: 0.0, second: 0.0 };
    let p = lhgeo_geometry::model::lh2_rotor_period_s(0).expect("channel 0");
    assert!((p - 959000.0 / 48e6).abs() < 1e-15);
    assert!(lhgeo_geometry::model::lh2_rotor_period_s(16).is_none());
    let off = lhgeo_geometry::model::lh2_sweep_offsets_s(&[straight; 4], p);
    for o in off {
        assert!(o[1].abs() < 1e-15);
        assert!((o[0] + p / 3.0).abs() < 1e-15);
    }
    // a sensor further along the second sweep is crossed later by that sweep
    let mut raw = [straight; 4];
    raw[3].second = 0.1;
    let off = lhgeo_geometry::model::lh2_sweep_offsets_s(&raw, p);
    let mean = 0.1 / 4.0;
    assert!((off[3][1] - (0.1 - mean) * p / std::f64::consts::TAU).abs() < 1e-15);
    assert!((off[0][1] + mean * p / std::f64::consts::TAU).abs() < 1e-15);
}

/// A capture with LH2 rotor timing (each sweep at its own instant, ≈ 6.5 ms
/// apart): fitted sweep by sweep the stations are at their σ; the same
/// packets taken as one instant each (their sweep times dropped) leave a
/// bias far beyond it.
#[test]
fn sweeps_at_their_own_time_remove_the_bias_of_one_instant_per_packet() {
    let mut c = SceneConfig::preset_b();
    c.seed = 6;
    c.reference_averaging = 50;
    c.xy_plane_samples = 2;
    let m = MotionConfig { duration_s: 8.0, window_s: 0.04, lh2_sweep_timing: true, ..Default::default() };
    let sim = simulate_moving(&c, &m);
    let space: Vec<_> = sim.sim.session.samples.iter().filter(|s| s.role == SampleRole::Space).collect();
    assert!(space.len() > 100 && space.iter().all(|s| s.observations.iter().all(|o| o.sweep_offsets_s.is_some())));
    let (e_sweep, s_sweep, moving) = errors(&sim, MotionChoice::Moving);
    assert!(moving);
    let mut untimed = sim.clone();
    for s in &mut untimed.sim.session.samples {
        for o in &mut s.observations {
            o.sweep_offsets_s = None;
        }
    }
    let (e_packet, _, _) = errors(&untimed, MotionChoice::Moving);
    println!("sweeps at their time: error {e_sweep:.5} σ {s_sweep:.5}; one instant per packet: error {e_packet:.5}");
    assert!(e_sweep < 2.0 * s_sweep, "sweep model: error {e_sweep} vs σ {s_sweep}");
    assert!(e_packet > 3.0 * s_sweep, "one instant per packet: error {e_packet} vs σ {s_sweep}");
}

/// Who gets the twist (estimate::twist_supported): on an LH2 capture with
/// timed sweeps grouped two revolutions at a time, a sample in which some
/// station reports once still follows the deck with the twist, and far
/// worse with one static pose (0.5 m/s over the window); the stations are
/// no better for it.
#[test]
fn samples_with_a_station_seen_once_keep_the_twist() {
    let mut c = SceneConfig::preset_b();
    c.seed = 3;
    c.reference_averaging = 50;
    c.xy_plane_samples = 2;
    let m = MotionConfig { duration_s: 4.0, window_s: 0.04, lh2_sweep_timing: true, ..Default::default() };
    let sim = simulate_moving(&c, &m).sim;
    let once: Vec<usize> = (0..sim.session.samples.len())
        .filter(|&i| sim.session.samples[i].role == SampleRole::Space)
        .filter(|&i| !lhgeo_geometry::estimate::twist_supported(&sim.session, i, |_| true, 2))
        .collect();
    assert!(once.len() > 20, "{} samples with a station once", once.len());
    let solve = |min_packets_per_station| {
        let opts = EstimateOptions {
            motion: lhgeo_geometry::estimate::MotionOptions { min_packets_per_station, ..Default::default() },
            reference_sample_weight: 50.0,
            ..Default::default()
        };
        let sol = estimate(&sim.session, &opts, &mut |_| std::ops::ControlFlow::Continue(())).expect("solves");
        let mut e: Vec<f64> = once
            .iter()
            .filter_map(|i| {
                sol.world_from_cf
                    .get(i)
                    .map(|p| (p.translation.vector - sim.true_world_from_cf[*i].translation.vector).norm())
            })
            .collect();
        e.sort_by(f64::total_cmp);
        let bs = (sol
            .world_from_bs
            .iter()
            .map(|(b, p)| (p.translation.vector - sim.scene.world_from_bs[b].translation.vector).norm_squared())
            .sum::<f64>()
            / sol.world_from_bs.len() as f64)
            .sqrt();
        (e[e.len() / 2], bs, sol.sample_twist.len())
    };
    let (pose_twist, bs_twist, moving_twist) = solve(1);
    let (pose_static, bs_static, moving_static) = solve(2);
    println!(
        "station once: pose median {:.2} mm with the twist, {:.2} mm static; stations {:.3} / {:.3} mm; moving {moving_twist} / {moving_static}",
        pose_twist * 1e3,
        pose_static * 1e3,
        bs_twist * 1e3,
        bs_static * 1e3
    );
    assert!(moving_static + once.len() / 2 < moving_twist, "rule 2 must leave those samples static");
    assert!(pose_twist < 0.2 * pose_static, "pose {pose_twist} with the twist vs {pose_static} static");
    assert!(bs_twist < 1.2 * bs_static, "stations {bs_twist} with the twist vs {bs_static} static");
}
