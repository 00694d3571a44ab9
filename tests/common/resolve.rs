//! The live re-solve as a benchmark: a synthetic room's session solved once,
//! then one more sample added and re-solved warm-started from the kept
//! estimator, as the worker does after every captured sample
//! (`SolverRequest::AddSamples`). Shared by the native bench
//! (benches/job.rs) and the Chromium one (tests/in_worker.rs).

use lhgeo_app::job::{Job, Kept, StepOutcome};
use lhgeo_app::messages::{JobResult, SessionInput};
use lhgeo_geometry::sim::{simulate, BsLayout, SceneConfig};
use lhgeo_geometry::SystemType;

/// A ring of `stations` over a room sized for them, `samples` space samples
/// (≤ 4 stations each, 7 m range, as preset_16_bs).
pub fn room(stations: usize, samples: usize) -> SceneConfig {
    let mut c = SceneConfig::preset_16_bs(samples);
    if let BsLayout::Ring(r) = &mut c.layout {
        r.count = stations;
        r.radius = if stations <= 8 { 4.0 } else { 6.0 };
    }
    if stations <= 8 {
        c.volume_min = [-3.0, -3.0, 0.0];
        c.volume_max = [3.0, 3.0, 2.5];
    }
    c.verification_samples = 0;
    c
}

fn finish(mut job: Job) -> (JobResult, Option<Kept>) {
    loop {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(r) => return (*r, job.take_kept()),
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    }
}

/// Times, on `now_ms`, the cold solve of the room's session without its
/// last `adds` samples, then each of `adds` warm re-solves after one more
/// sample: `(cold ms, [warm ms])`. Every solve must converge.
pub fn resolve_after_one_more(config: &SceneConfig, adds: usize, now_ms: impl Fn() -> f64) -> (f64, Vec<f64>) {
    let session = simulate(config).session;
    let n = session.samples.len();
    assert!(n > adds);
    let mut input = SessionInput {
        name: "bench".into(),
        session: session.clone(),
        system_type: SystemType::Lh2,
        reference_distance_m: config.reference_distance,
        sample_ids: (0..(n - adds) as u64).collect(),
    };
    input.session.samples.truncate(n - adds);
    let t0 = now_ms();
    let (r, mut kept) = finish(Job::solve(input, None));
    let cold = now_ms() - t0;
    assert_eq!(r.converged(), Some(true), "{}", r.outcome);
    let mut warm = Vec::new();
    for k in n - adds..n {
        let kept_now = kept.take().expect("the worker keeps its estimator");
        let mut input = kept_now.input.clone();
        input.session.samples.push(session.samples[k].clone());
        input.sample_ids.push(k as u64);
        let t0 = now_ms();
        let previous = kept_now.previous_matching(&input);
        assert!(previous.is_some(), "the re-solve is warm-started");
        let (r, next) = finish(Job::solve(input, previous));
        warm.push(now_ms() - t0);
        assert_eq!(r.converged(), Some(true), "{}", r.outcome);
        kept = next;
    }
    (cold, warm)
}
