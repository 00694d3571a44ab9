//! Benchmark scenes of issue 3: timing, accuracy against the truth, and the
//! Cramér–Rao bound. Plain binary (harness = false):
//!
//! ```text
//! cargo bench -p lhgeo-geometry --bench solver             # all scenes
//! cargo bench -p lhgeo-geometry --bench solver -- a crb    # only some
//! ```
//! Filters: `a` (4 BS × 200), `b` (8 × 400, ≤ 4 visible), `c` (σ = 2e-4),
//! `outliers` (5 % up to 3°, with its clean twin), `multi` (multi-room
//! chain), `iter` (cost of one LM step), `crb` (30 seeds each of A and C),
//! `big10k`, `big` (16 BS × 10k / 30k / 100k samples), `warm` (re-solve
//! after adding samples, warm-started from the previous solution), `seeds` (A, B, C and
//! the outlier scene over 10–30 seeds each: means of the errors, the figure
//! to compare, since one seed is one draw of the gauge noise), `stress` /
//! `stress-harsh` (only when named: hundreds of random scenes, counts of
//! typed errors, unconverged and grossly wrong solves), `suggest` (ranking
//! 100 candidate samples after a solve, crate::suggest), `support` (only
//! when named: which moving samples get the twist), `hall` (the real
//! 16-station lighthouse16 recording, read at run time as `lhgeo import-raw`
//! → `lhgeo solve` read it, with the default options; skipped with a message
//! when the data is absent).
//! Times are wall clock of `estimate` (best of the repetitions), split by
//! stage from `Solution::timings`.
//!
//! Scenes are the simulator presets (crate::sim). Reference samples are
//! averaged over 50 packets (`reference_averaging = 50`, as cflib's averaging
//! reader does) and weighted accordingly (`reference_sample_weight = 50`).
//!
//! **Cramér–Rao bound**: for a scene with LH1-domain Gaussian noise σ, the
//! Fisher information at the true parameters is `JᵀWJ/σ²` (W = reference
//! weights), gauge-fixed by the origin sample; the Schur-reduced inverse is
//! propagated through the alignment and scale (delta method, the same code
//! as the diagnostics: `diagnostics::world_bs_covariance`). The bound on the
//! world-frame position error of station b is `E‖e_b‖² ≥ tr Σ_pos,b`. Over
//! many seeds we compare `√mean‖e‖²` with `√mean tr Σ_pos`.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::ops::ControlFlow;
use std::time::Instant;

use lhgeo_geometry::diagnostics::world_bs_covariance;
use lhgeo_geometry::estimate::{estimate, EstimateOptions, Solution};
use lhgeo_geometry::problem::{Problem, ProblemSample, State};
use lhgeo_geometry::residual::RobustLoss;
use lhgeo_geometry::sim::{simulate, NoiseDomain, NoiseModel, SceneConfig, SimulatedSession};
use lhgeo_geometry::{BsId, Pose, SampleRole};

fn opts(c: &SceneConfig) -> EstimateOptions {
    EstimateOptions { reference_sample_weight: c.reference_averaging as f64, ..Default::default() }
}

fn averaged(mut c: SceneConfig) -> SceneConfig {
    c.reference_averaging = 50;
    c
}

struct Errs {
    mean: f64,
    max: f64,
    sq: Vec<f64>,
}

fn errs(w: &BTreeMap<BsId, Pose>, sim: &SimulatedSession) -> Errs {
    let mut e = Errs { mean: 0.0, max: 0.0, sq: Vec::new() };
    for (b, t) in &sim.scene.world_from_bs {
        let d = w.get(b).map(|p| (p.translation.vector - t.translation.vector).norm()).unwrap_or(f64::INFINITY);
        e.mean += d / sim.scene.world_from_bs.len() as f64;
        e.max = e.max.max(d);
        e.sq.push(d * d);
    }
    e
}

fn run(sim: &SimulatedSession, o: &EstimateOptions) -> (Solution, f64) {
    let t = Instant::now();
    let s = estimate(&sim.session, o, &mut |_| ControlFlow::Continue(())).expect("estimate");
    (black_box(s), t.elapsed().as_secs_f64())
}

fn ms(x: Option<f64>) -> String {
    x.map(|v| format!("{:.2}", v * 1e3)).unwrap_or_else(|| "-".into())
}

/// Resident memory of this process, MB: (now, peak since the last
/// [`reset_peak_memory`]) from /proc/self/status (Linux; None elsewhere).
fn memory_mb() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = |key: &str| -> Option<f64> {
        let line = status.lines().find(|l| l.starts_with(key))?;
        line.split_whitespace().nth(1)?.parse::<f64>().ok()
    };
    Some((kb("VmRSS:")? / 1024.0, kb("VmHWM:")? / 1024.0))
}

/// Restart the peak-RSS counter (`VmHWM`) at the current RSS.
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn report(name: &str, c: &SceneConfig, reps: usize) -> (Solution, Errs) {
    let sim = simulate(c);
    let o = opts(c);
    let mut best = f64::INFINITY;
    let mut sol = None;
    reset_peak_memory();
    let before = memory_mb();
    for _ in 0..reps {
        let (s, t) = run(&sim, &o);
        if t < best {
            best = t;
            sol = Some(s);
        }
    }
    let s = sol.expect("reps > 0");
    let e = errs(&s.world_from_bs, &sim);
    let used = s.world_from_cf.len();
    let est = sim.session.samples.iter().filter(|x| x.role != SampleRole::Verification).count();
    let t = s.timings;
    println!(
        "{name:<14} bs {:>2} samples {:>6} kept {:>5.1}% | total {:>8.2} ms (initial {} refine {} align {} diag {}) | iters {:>3} rounds {} converged {} | \
         BS pos err mean {:.4} max {:.4} mm | rot max {:.5}° | crossing beam mean {:.3} mm | σ̂ {:.2e} rad",
        sim.scene.world_from_bs.len(),
        est,
        100.0 * used as f64 / est as f64,
        best * 1e3,
        ms(t.initial_s),
        ms(t.refine_s),
        ms(t.align_s),
        ms(t.diagnostics_s),
        s.refine.iterations,
        s.rounds,
        s.termination().map(|x| x.is_converged()).unwrap_or(false),
        e.mean * 1e3,
        e.max * 1e3,
        s.world_from_bs
            .iter()
            .map(|(b, p)| p.rotation.angle_to(&sim.scene.world_from_bs[b].rotation).to_degrees())
            .fold(0.0, f64::max),
        s.diagnostics.crossing_beam.map(|x| x.mean * 1e3).unwrap_or(f64::NAN),
        s.diagnostics.sigma_rad,
    );
    if let (Some((rss, _)), Some((_, peak))) = (before, memory_mb()) {
        // what the estimate added on top of the process with the session loaded
        println!(
            "{:<14} memory: {rss:.0} MB resident with the session, peak {peak:.0} MB during the estimate (+{:.0} MB)",
            "",
            peak - rss
        );
    }
    (s, e)
}

/// CRB position trace per station at the truth, for the samples/observations the solution used.
fn crb_traces(sim: &SimulatedSession, s: &Solution, sigma: f64, weight: f64) -> Vec<f64> {
    assert_eq!(s.reference_sample_weight, weight, "the solution's own reference weight");
    let (p, order) = s.problem(&sim.session).expect("problem");
    let ids = p.bs_ids().to_vec();
    let raw_bs = sim.true_raw_from_bs();
    let raw_cf = sim.true_raw_from_cf();
    let truth = State::new(ids.iter().map(|b| raw_bs[b]).collect(), order.iter().map(|&i| raw_cf[i]).collect());
    let cov = world_bs_covariance(&p, &truth, &RobustLoss::Squared, &sim.session, 1.0).expect("covariance");
    cov.iter().map(|c| sigma * sigma * (c[(3, 3)] + c[(4, 4)] + c[(5, 5)])).collect()
}

fn crb(name: &str, base: SceneConfig, sigma: f64, seeds: u64) {
    // LH1-domain noise, so the Gaussian model of the bound is exact
    let mut num = 0.0;
    let mut den = 0.0;
    let mut n = 0usize;
    let mut mean_err = 0.0;
    for seed in 0..seeds {
        let mut c = averaged(base.clone());
        c.seed = 1000 + seed;
        c.noise = NoiseModel { sigma, domain: NoiseDomain::Lh1 };
        let sim = simulate(&c);
        let (s, _) = run(&sim, &opts(&c));
        let e = errs(&s.world_from_bs, &sim);
        let tr = crb_traces(&sim, &s, sigma, c.reference_averaging as f64);
        num += e.sq.iter().sum::<f64>();
        den += tr.iter().sum::<f64>();
        mean_err += e.mean;
        n += e.sq.len();
    }
    let rms = (num / n as f64).sqrt();
    let bound = (den / n as f64).sqrt();
    println!(
        "crb {name:<10} σ = {sigma:.0e} LH1, {seeds} seeds: BS position error RMS {:.4} mm, mean {:.4} mm; CRB √tr {:.4} mm; ratio {:.3}",
        rms * 1e3,
        mean_err / seeds as f64 * 1e3,
        bound * 1e3,
        rms / bound
    );
}

/// Cost of one LM iteration (linearise + Schur solve + trial cost) on scene A,
/// from the initial estimate, min over repetitions.
fn iteration_cost(name: &str, c: SceneConfig, reps: usize) {
    use lhgeo_geometry::refine::{RefineOptions, Refiner};
    let c = averaged(c);
    let sim = simulate(&c);
    let (s, _) = run(&sim, &opts(&c));
    let origin = 0usize;
    let mut order: Vec<usize> = s.world_from_cf.keys().copied().filter(|&i| i != origin).collect();
    order.insert(0, origin);
    let samples: Vec<ProblemSample> = order
        .iter()
        .map(|&i| ProblemSample {
            session_index: i,
            observations: sim.session.samples[i].angles.iter().map(|(b, v)| (*b, *v)).collect(),
            times: Vec::new(),
            sweep_offsets: Vec::new(),
        })
        .collect();
    let ids: Vec<BsId> = s.world_from_bs.keys().copied().collect();
    let p = Problem::new(sim.session.deck, &ids, &samples).expect("problem");
    let al = s.alignment;
    let st = State::new(
        ids.iter().map(|b| al.raw_pose(&s.world_from_bs[b])).collect(),
        order.iter().map(|i| al.raw_pose(&s.world_from_cf[i])).collect(),
    );
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let o = RefineOptions {
            function_tolerance: 0.0,
            parameter_tolerance: 0.0,
            max_iterations: 10,
            ..Default::default()
        };
        let mut r = Refiner::new(p.clone(), st.clone(), o).expect("refiner");
        let t = Instant::now();
        let mut n = 0;
        while r.termination().is_none() {
            r.step();
            n += 1;
        }
        best = best.min(t.elapsed().as_secs_f64() / n as f64);
    }
    println!(
        "iteration {name:<8} ({} obs): {:.3} ms per LM step, {:.3} µs per observation",
        p.observation_count(),
        best * 1e3,
        best * 1e6 / p.observation_count() as f64
    );
}

/// One scene over `seeds` seeds: the mean over seeds of the per-seed mean
/// and max station error, how many converged, the fraction of samples kept
/// and the median time. A single seed is one draw of the gauge (the
/// origin, x-axis and xy-plane samples' noise dominates the world-frame
/// error) and swings by 2× between seeds; the mean over seeds is the figure
/// to compare.
fn seeds(name: &str, base: SceneConfig, seeds: u64) -> f64 {
    let (mut mean, mut max, mut kept, mut conv) = (0.0, 0.0, 0.0, 0usize);
    let mut times = Vec::new();
    for k in 0..seeds {
        let mut c = averaged(base.clone());
        c.seed = 2000 + k;
        let sim = simulate(&c);
        let (s, t) = run(&sim, &opts(&c));
        let e = errs(&s.world_from_bs, &sim);
        let est = sim.session.samples.iter().filter(|x| x.role != SampleRole::Verification).count();
        mean += e.mean / seeds as f64;
        max += e.max / seeds as f64;
        kept += s.world_from_cf.len() as f64 / est as f64 / seeds as f64;
        conv += usize::from(s.termination().is_some_and(|x| x.is_converged()));
        times.push(t);
    }
    times.sort_by(f64::total_cmp);
    println!(
        "seeds {name:<16} {seeds} seeds: BS pos err mean {:.4} mm, max {:.4} mm (means over seeds) | converged {conv}/{seeds} | kept {:.1}% | median time {:.2} ms",
        mean * 1e3,
        max * 1e3,
        kept * 100.0,
        times[times.len() / 2] * 1e3
    );
    mean
}

/// Incremental re-solve (the UI re-solves after every sample): solve the
/// scene without its last `k` space samples, then re-solve with them added
/// via `Estimator::warm_start`; compare with a cold solve of the whole scene.
fn warm(name: &str, c: SceneConfig, k: usize, reps: usize) {
    use lhgeo_geometry::estimate::{drive, Estimator};
    let c = averaged(c);
    let sim = simulate(&c);
    let o = opts(&c);
    let last_space = sim.session.samples.iter().rposition(|x| x.role == SampleRole::Space).expect("space samples");
    let mut prefix = sim.session.clone();
    for _ in 0..k {
        prefix.samples.remove(last_space - k + 1);
    }
    let previous = estimate(&prefix, &o, &mut |_| ControlFlow::Continue(())).expect("prefix");
    let (mut best_warm, mut best_cold, mut iters) = (f64::INFINITY, f64::INFINITY, 0);
    let mut err = (0.0, 0.0);
    for _ in 0..reps {
        let t = Instant::now();
        let mut e = Estimator::warm_start(sim.session.clone(), o.clone(), &previous).expect("warm");
        drive(&mut e, &mut |_| ControlFlow::Continue(())).expect("drive");
        let s = e.into_solution().expect("solution");
        best_warm = best_warm.min(t.elapsed().as_secs_f64());
        iters = s.refine.iterations;
        let (sol, t_cold) = run(&sim, &o);
        best_cold = best_cold.min(t_cold);
        err = (errs(&s.world_from_bs, &sim).mean, errs(&sol.world_from_bs, &sim).mean);
    }
    println!(
        "warm {name:<8} +{k} samples: warm start {:.2} ms ({iters} iterations) vs cold {:.2} ms | BS pos err mean warm {:.4} mm, cold {:.4} mm",
        best_warm * 1e3,
        best_cold * 1e3,
        err.0 * 1e3,
        err.1 * 1e3
    );
}

/// `n` random scenes (2–16 stations on rings of 1.5–8 m, noise 1e-5–3e-4
/// rad in either domain, up to 20 % dropouts, up to 10 % reflections, ≤ 4
/// or all stations per sample, any origin yaw, 60–600 samples; `harsh`:
/// noise to 1e-3 rad, 15–600 samples, 40 % dropouts, 20 % reflections): how
/// often the estimate is a typed error, does not converge, or is grossly
/// wrong (a station > 5 cm or > 1° from the truth). Failing seeds are
/// listed with their scene, which is also written to /tmp/stress-SEED.json.
fn stress(n: u64, harsh: bool) {
    use lhgeo_geometry::sim::{BsLayout, OutlierModel, Ring};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20261213);
    let (mut errors, mut unconverged, mut gross, mut worst) = (0, 0, 0, (0.0f64, 0u64));
    let mut secs = Vec::new();
    for i in 0..n {
        let mut c = SceneConfig::preset_a();
        c.seed = 10_000 + i;
        let count = rng.random_range(2..=16usize);
        let radius: f64 = rng.random_range(1.5..8.0);
        let half = radius * 0.7;
        c.layout = BsLayout::Ring(Ring {
            count,
            radius,
            height: rng.random_range(2.0..5.0),
            center: [0.0, 0.0],
            aim_at: [0.0, 0.0, 0.5],
            jitter_position: 0.2,
            jitter_angle: 5f64.to_radians(),
            phase: rng.random_range(0.0..std::f64::consts::TAU),
        });
        c.volume_min = [-half, -half, 0.0];
        c.volume_max = [half, half, 2.0];
        c.visibility.max_range = (2.0 * radius + 2.0).min(12.0);
        let sigma = 10f64.powf(rng.random_range(-5.0..if harsh { -3.0 } else { (3e-4f64).log10() }));
        let domain = if rng.random_bool(0.5) { NoiseDomain::Lh1 } else { NoiseDomain::Lh2 };
        c.noise = NoiseModel { sigma, domain };
        c.dropout = rng.random_range(0.0..if harsh { 0.4 } else { 0.2 });
        if rng.random_bool(0.5) {
            c.outliers = OutlierModel {
                fraction: rng.random_range(0.0..if harsh { 0.2 } else { 0.1 }),
                max_offset: 3f64.to_radians(),
            };
        }
        c.space_samples = rng.random_range(if harsh { 15 } else { 60 }..600);
        c.verification_samples = 10;
        c.max_bs_per_space_sample = if rng.random_bool(0.5) { Some(4) } else { None };
        c.origin_yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        c.xy_plane_samples = rng.random_range(1..=4);
        c.reference_averaging = if rng.random_bool(0.7) { 50 } else { 1 };
        let sim = simulate(&c);
        let describe = || {
            format!(
                "{count} BS, ring {radius:.1} m, σ {sigma:.1e} {domain:?}, {} samples, outliers {:.0} %, ≤4: {}, yaw {:.0}°",
                c.space_samples,
                100.0 * c.outliers.fraction,
                c.max_bs_per_space_sample.is_some(),
                c.origin_yaw.to_degrees()
            )
        };
        let t = Instant::now();
        let out = estimate(&sim.session, &opts(&c), &mut |_| ControlFlow::Continue(()));
        secs.push(t.elapsed().as_secs_f64());
        let s = match out {
            Ok(s) => s,
            Err(e) => {
                errors += 1;
                println!("stress seed {}: typed error \"{e}\" ({})", c.seed, describe());
                continue;
            }
        };
        let converged = s.termination().is_some_and(|t| t.is_converged());
        let e = errs(&s.world_from_bs, &sim);
        let rot = s
            .world_from_bs
            .iter()
            .map(|(b, p)| p.rotation.angle_to(&sim.scene.world_from_bs[b].rotation).to_degrees())
            .fold(0.0, f64::max);
        if !converged {
            unconverged += 1;
        }
        if e.max > 0.05 || rot > 1.0 {
            gross += 1;
        }
        if e.max > worst.0 {
            worst = (e.max, c.seed);
        }
        if !converged || e.max > 0.05 || rot > 1.0 {
            let _ =
                std::fs::write(format!("/tmp/stress-{}.json", c.seed), serde_json::to_string(&c).unwrap_or_default());
            println!(
                "stress seed {}: {:?} after {} iterations, station error max {:.1} mm, rotation max {rot:.3}°, {} of {} samples kept ({})",
                c.seed,
                s.termination(),
                s.refine.iterations,
                e.max * 1e3,
                s.world_from_cf.len(),
                c.space_samples + 2 + c.xy_plane_samples,
                describe()
            );
        }
    }
    secs.sort_by(f64::total_cmp);
    println!(
        "stress {n} random scenes: {errors} typed errors, {unconverged} not converged, {gross} grossly wrong (> 5 cm or > 1°); \
         worst station error {:.2} mm (seed {}); time median {:.1} ms, max {:.1} ms",
        worst.0 * 1e3,
        worst.1,
        secs[secs.len() / 2] * 1e3,
        secs[secs.len() - 1] * 1e3
    );
}

/// `suggest`: ranking a 10 × 10 grid of candidate samples after a solve.
fn suggest_timing(name: &str, c: SceneConfig) {
    use lhgeo_geometry::estimate::{drive, Estimator};
    use lhgeo_geometry::sim::Visibility;
    let c = averaged(c);
    let sim = simulate(&c);
    let mut est = Estimator::new(sim.session.clone(), opts(&c)).expect("valid");
    drive(&mut est, &mut |_| ControlFlow::Continue(())).expect("solves");
    let (lo, hi) = (c.volume_min, c.volume_max);
    let grid: Vec<Pose> = (0..100)
        .map(|k| {
            let (i, j) = ((k % 10) as f64 / 9.0, (k / 10) as f64 / 9.0);
            Pose::translation(lo[0] + i * (hi[0] - lo[0]), lo[1] + j * (hi[1] - lo[1]), 1.0)
        })
        .collect();
    let t = Instant::now();
    let ranked = est.suggest_samples(&grid, &Visibility::default()).expect("suggestions");
    let dt = t.elapsed().as_secs_f64();
    let best = &ranked[0];
    println!(
        "suggest {name:<8} {} of 100 candidates seen by ≥ 2 stations ranked in {:.1} ms; best at {:.1?}: worst station σ {:.3} → {:.3} mm",
        ranked.len(),
        dt * 1e3,
        best.world_from_cf.translation.vector.as_slice(),
        best.position_sigma_now_m.values().copied().fold(0.0, f64::max) * 1e3,
        best.worst_after_m() * 1e3
    );
}

/// A moving capture (8 stations of scene B, 0.5 m/s, 10 ms window,
/// LH2 packets at each station's own rate and phase): RMS station position
/// error of the static and of the motion model against the truth, beside
/// the motion model's own predicted σ (its Cramér–Rao bound at σ̂; the
/// reference samples average 50 packets and get that weight).
fn moving(seeds: u64) {
    use lhgeo_geometry::estimate::{MotionChoice, MotionOptions};
    use lhgeo_geometry::sim::{simulate_moving, MotionConfig};
    let mut sums = [(0.0f64, 0.0f64, 0usize); 2];
    let mut t_sum = [0.0f64; 2];
    for seed in 1..=seeds {
        let mut c = SceneConfig::preset_b();
        c.seed = seed;
        c.reference_averaging = 50;
        c.xy_plane_samples = 2;
        let sim = simulate_moving(&c, &MotionConfig { duration_s: 8.0, ..Default::default() });
        for (k, model) in [MotionChoice::Static, MotionChoice::Auto].into_iter().enumerate() {
            let opts = EstimateOptions {
                reference_sample_weight: 50.0,
                motion: MotionOptions { model, ..Default::default() },
                ..Default::default()
            };
            let t = Instant::now();
            let Ok(sol) = estimate(&sim.sim.session, &opts, &mut |_| ControlFlow::Continue(())) else { continue };
            t_sum[k] += t.elapsed().as_secs_f64();
            for (b, p) in &sol.world_from_bs {
                sums[k].0 += (p.translation.vector - sim.sim.scene.world_from_bs[b].translation.vector).norm_squared();
                sums[k].1 += sol.diagnostics.base_stations[b].position_sigma_m.unwrap_or(f64::NAN).powi(2);
                sums[k].2 += 1;
            }
            if seed == 1 {
                println!("moving seed 1 {model:?}: {:?}", sol.motion);
            }
        }
    }
    for (k, name) in ["static", "motion"].iter().enumerate() {
        let (e, s, n) = sums[k];
        let (e, s) = ((e / n as f64).sqrt(), (s / n as f64).sqrt());
        println!(
            "moving 8 BS 0.5 m/s 10 ms, {seeds} seeds, {name:6} model: RMS position error {:.3} mm, predicted σ {:.3} mm, ratio {:.2}, {:.0} ms/solve",
            1e3 * e,
            1e3 * s,
            e / s,
            1e3 * t_sum[k] / seeds as f64
        );
    }
}

/// The capture of [`moving`] with LH2 rotor timing (each station at its
/// channel's period, every sweep measured at the instant it crosses each
/// sensor, noise on the sweep angles, one revolution per sample): the
/// motion model fitted sweep by sweep against the same packets taken as
/// one instant each (their sweep times dropped), beside the predicted σ.
fn moving_sweeps(seeds: u64) {
    use lhgeo_geometry::estimate::{MotionChoice, MotionOptions};
    use lhgeo_geometry::sim::{simulate_moving, MotionConfig};
    let mut sums = [(0.0f64, 0.0f64, 0usize); 2];
    let mut t_sum = [0.0f64; 2];
    for seed in 1..=seeds {
        let mut c = SceneConfig::preset_b();
        c.seed = seed;
        c.reference_averaging = 50;
        c.xy_plane_samples = 2;
        let m = MotionConfig { duration_s: 8.0, window_s: 0.02, lh2_sweep_timing: true, ..Default::default() };
        let timed = simulate_moving(&c, &m).sim;
        let mut untimed = timed.clone();
        for s in &mut untimed.session.samples {
            for o in &mut s.observations {
                o.sweep_offsets_s = None;
            }
        }
        for (k, sim) in [&timed, &untimed].into_iter().enumerate() {
            let opts = EstimateOptions {
                reference_sample_weight: 50.0,
                motion: MotionOptions { model: MotionChoice::Auto, ..Default::default() },
                ..Default::default()
            };
            let t = Instant::now();
            let Ok(sol) = estimate(&sim.session, &opts, &mut |_| ControlFlow::Continue(())) else { continue };
            t_sum[k] += t.elapsed().as_secs_f64();
            for (b, p) in &sol.world_from_bs {
                sums[k].0 += (p.translation.vector - sim.scene.world_from_bs[b].translation.vector).norm_squared();
                sums[k].1 += sol.diagnostics.base_stations[b].position_sigma_m.unwrap_or(f64::NAN).powi(2);
                sums[k].2 += 1;
            }
        }
    }
    for (k, name) in ["sweeps at their own time", "one instant per packet"].iter().enumerate() {
        let (e, s, n) = sums[k];
        let (e, s) = ((e / n as f64).sqrt(), (s / n as f64).sqrt());
        println!(
            "moving 8 BS 0.5 m/s LH2 sweep timing 20 ms, {seeds} seeds, {name}: RMS position error {:.3} mm, predicted σ {:.3} mm, ratio {:.2}, {:.0} ms/solve",
            1e3 * e,
            1e3 * s,
            e / s,
            1e3 * t_sum[k] / seeds as f64
        );
    }
}

/// `support`: who gets the twist (MotionOptions::min_packets_per_station).
/// The capture of [`moving_sweeps`] grouped two revolutions at a time, so
/// that a sample holds most stations twice and some once, solved with the
/// twist for every timed sample (1, the default) and only where every station reports
/// at least twice (2): station RMS error against the truth,
/// and the deck pose error of the samples by kind (median, 90th percentile).
fn support(seeds: u64) {
    use lhgeo_geometry::estimate::{MotionChoice, MotionOptions};
    use lhgeo_geometry::sim::{simulate_moving, MotionConfig};
    for min in [1usize, 2] {
        let (mut e_bs, mut n_bs) = (0.0f64, 0usize);
        let (mut twice, mut once) = (Vec::new(), Vec::new());
        let mut t_sum = 0.0;
        for seed in 1..=seeds {
            let mut c = SceneConfig::preset_b();
            c.seed = seed;
            c.reference_averaging = 50;
            c.xy_plane_samples = 2;
            let m = MotionConfig { duration_s: 8.0, window_s: 0.04, lh2_sweep_timing: true, ..Default::default() };
            let sim = simulate_moving(&c, &m).sim;
            let opts = EstimateOptions {
                reference_sample_weight: 50.0,
                motion: MotionOptions { model: MotionChoice::Auto, min_packets_per_station: min, ..Default::default() },
                ..Default::default()
            };
            let t = Instant::now();
            let sol = match estimate(&sim.session, &opts, &mut |_| ControlFlow::Continue(())) {
                Ok(s) => s,
                Err(e) => {
                    println!("support seed {seed}: {e}");
                    continue;
                }
            };
            t_sum += t.elapsed().as_secs_f64();
            for (b, p) in &sol.world_from_bs {
                e_bs += (p.translation.vector - sim.scene.world_from_bs[b].translation.vector).norm_squared();
                n_bs += 1;
            }
            for (i, p) in &sol.world_from_cf {
                let s = &sim.session.samples[*i];
                if s.role != SampleRole::Space {
                    continue;
                }
                let e = (p.translation.vector - sim.true_world_from_cf[*i].translation.vector).norm();
                let mut n = BTreeMap::new();
                for o in &s.observations {
                    *n.entry(o.bs).or_insert(0usize) += 1;
                }
                if n.values().all(|&k| k >= 2) {
                    twice.push(e)
                } else {
                    once.push(e)
                }
            }
        }
        let q = |v: &mut Vec<f64>, f: f64| {
            v.sort_by(f64::total_cmp);
            v.get(((v.len() as f64 - 1.0) * f).round() as usize).copied().unwrap_or(f64::NAN) * 1e3
        };
        println!(
            "support min {min} packet(s)/station, 8 BS 0.5 m/s LH2 40 ms, {seeds} seeds: station RMS error {:.3} mm | deck pose error, every station twice ({}): median {:.2} mm, 90 % {:.2} mm; a station once ({}): median {:.2} mm, 90 % {:.2} mm | {:.0} ms/solve",
            1e3 * (e_bs / n_bs.max(1) as f64).sqrt(),
            twice.len(),
            q(&mut twice, 0.5),
            q(&mut twice, 0.9),
            once.len(),
            q(&mut once, 0.5),
            q(&mut once, 0.9),
            1e3 * t_sum / seeds as f64
        );
    }
}

/// `hall`: the real 16-station LH2 recording (Bitcraze, 2025-03-12), read at
/// run time from `LHGEO_DATA_DIR` or `../shared/data/lighthouse16` beside
/// the repository (GPL data: never copied into it). The session is made as
/// `lhgeo import-raw … --out session.jsonl` and `lhgeo solve session.jsonl`
/// make it: a stream log of every calibrated packet, grouped by the reader.
fn hall(reps: usize) {
    use lhgeo_formats::grouping::GroupingOptions;
    use lhgeo_formats::raw::{import_raw_stream_log, RawInput};
    let dir = std::env::var_os("LHGEO_DATA_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lighthouse16"));
    let files = [
        ("1_Origin_2025-03-12-rots.txt", SampleRole::Origin),
        ("2_X-axis_2025-03-12-rots.txt", SampleRole::XAxis),
        ("3_XY-plane_pointA_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("4_XY-plane_pointB_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("5_XY-plane_pointC_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("6_XY-plane_pointD_2025-03-12-rots.txt", SampleRole::XyPlane),
        ("7_Samples_2025-03-12-rots.txt", SampleRole::Space),
    ];
    let read = |n: &str| std::fs::read_to_string(dir.join(n));
    let (Ok(calib), Ok(texts)) =
        (read("8_Calibs_2025-03-12.yaml"), files.iter().map(|(n, _)| read(n)).collect::<Result<Vec<_>, _>>())
    else {
        println!("hall: SKIPPED, the lighthouse16 recording is not in {} (set LHGEO_DATA_DIR)", dir.display());
        return;
    };
    let calibs = lhgeo_formats::SystemConfigFile::parse(&calib).expect("calibrations").calibs;
    let inputs: Vec<RawInput> =
        files.iter().zip(&texts).map(|((name, role), text)| RawInput { name, text, role: *role }).collect();
    let (log, _) = import_raw_stream_log(&inputs, &calibs).expect("import");
    // as the CLI reads it without --window-ms: the window from the packet times
    let (session, _) = log.to_session(&GroupingOptions { auto_window: true, ..Default::default() });
    let o = EstimateOptions::default();
    let mut best = f64::INFINITY;
    let mut sol = None;
    for _ in 0..reps {
        let t = Instant::now();
        let s = black_box(estimate(&session, &o, &mut |_| ControlFlow::Continue(())).expect("estimate"));
        let t = t.elapsed().as_secs_f64();
        if t < best {
            best = t;
            sol = Some(s);
        }
    }
    let s = sol.expect("reps > 0");
    let t = s.timings;
    println!(
        "hall 16 BS     samples {} used {} | total {:.2} ms (initial {} refine {} align {} diag {}) best of {reps} | \
         iters {} rounds {} {:?} | residual RMS {:.4e} rad, moving samples {}",
        session.samples.len(),
        s.world_from_cf.len(),
        best * 1e3,
        ms(t.initial_s),
        ms(t.refine_s),
        ms(t.align_s),
        ms(t.diagnostics_s),
        s.refine.iterations,
        s.rounds,
        s.termination(),
        s.diagnostics.residual_rms_rad,
        s.motion.moving_samples,
    );
}

fn main() {
    let filters: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let want = |n: &str| filters.is_empty() || filters.iter().any(|f| f == n);
    if filters.iter().any(|f| f == "stress") {
        stress(300, false);
    }
    if filters.iter().any(|f| f == "stress-harsh") {
        stress(600, true);
    }
    if want("suggest") {
        suggest_timing("A", SceneConfig::preset_a());
        suggest_timing("16x2000", SceneConfig::preset_16_bs(2000));
    }
    if want("a") {
        report("A 4x200", &averaged(SceneConfig::preset_a()), 20);
    }
    if want("b") {
        report("B 8x400", &averaged(SceneConfig::preset_b()), 10);
    }
    if want("c") {
        report("C σ=2e-4", &averaged(SceneConfig::preset_c()), 10);
    }
    if want("outliers") {
        let mut clean = averaged(SceneConfig::preset_outliers());
        clean.outliers.fraction = 0.0;
        let (_, ec) = report("outl. clean", &clean, 5);
        let (_, eo) = report("outliers 5%", &averaged(SceneConfig::preset_outliers()), 5);
        println!("outliers       error ratio vs clean: mean {:.3} max {:.3}", eo.mean / ec.mean, eo.max / ec.max);
    }
    if want("multi") {
        report("multi-room", &averaged(SceneConfig::preset_multi_room()), 5);
    }
    if want("iter") {
        iteration_cost("A", SceneConfig::preset_a(), 50);
        iteration_cost("16x10k", SceneConfig::preset_16_bs(10_000), 3);
    }
    if want("warm") {
        warm("A", SceneConfig::preset_a(), 1, 20);
        warm("B", SceneConfig::preset_b(), 1, 10);
        warm("16x10k", SceneConfig::preset_16_bs(10_000), 10, 1);
    }
    if want("crb") {
        crb("A", SceneConfig::preset_a(), 4e-5, 30);
        crb("C", SceneConfig::preset_c(), 2e-4, 30);
    }
    if want("seeds") {
        seeds("A", SceneConfig::preset_a(), 30);
        seeds("B", SceneConfig::preset_b(), 10);
        seeds("C", SceneConfig::preset_c(), 30);
        let mut clean = SceneConfig::preset_outliers();
        clean.outliers.fraction = 0.0;
        let ec = seeds("outliers clean", clean, 30);
        let eo = seeds("outliers 5%", SceneConfig::preset_outliers(), 30);
        println!("seeds outliers     error ratio vs clean twin (means over seeds): {:.3}", eo / ec);
        // What more floor samples buy: four xy-plane samples instead of one.
        for (n, mut c) in [("A 4 xy-plane", SceneConfig::preset_a()), ("C 4 xy-plane", SceneConfig::preset_c())] {
            c.xy_plane_samples = 4;
            seeds(n, c, 30);
        }
    }
    if filters.iter().any(|f| f == "moving") {
        moving(10);
        moving_sweeps(10);
    }
    if filters.iter().any(|f| f == "support") {
        support(10);
    }
    if want("hall") {
        hall(5);
    }
    if want("big10k") {
        report("16x10000", &averaged(SceneConfig::preset_16_bs(10_000)), 1);
    }
    if want("big") {
        for n in [10_000usize, 30_000, 100_000] {
            report(&format!("16x{n}"), &averaged(SceneConfig::preset_16_bs(n)), 1);
        }
    }
}
