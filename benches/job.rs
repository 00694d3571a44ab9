//! Native side of the wasm/native ratio: the page's job (parse + solve +
//! result) on the embedded demo, run like `time_jobs` runs it in the
//! browser (src/bin/app.rs; the e2e test prints the wasm figures).
//!
//! ```text
//! cargo bench -p lhgeo-app --bench job            # static/demo/session.yaml, 10 runs
//! cargo bench -p lhgeo-app --bench job -- FILE N
//! cargo bench -p lhgeo-app --bench job -- resolve   # re-solve after one more sample, warm
//! cargo bench -p lhgeo-app --bench job -- steps [FILE]  # the longest step per stage
//! ```
//!
//! `steps` times every `Job::step` of a file (default: the synthetic 8 × 400
//! and 16 × 2000 rooms written as cflib session files) and prints, per
//! stage, the number of steps and the longest: how long a Cancel can wait
//! in the worker, which sees it only between steps.

use std::time::Instant;

use lhgeo_app::job::{Job, StepOutcome};

#[path = "../tests/common/resolve.rs"]
mod resolve;

fn main() {
    // cargo bench passes `--bench` first
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    if args.first().map(String::as_str) == Some("resolve") {
        return resolve_bench();
    }
    if args.first().map(String::as_str) == Some("steps") {
        return steps_bench(args.get(1));
    }
    let path = args
        .first()
        .cloned()
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/static/demo/session.yaml").into());
    let runs: usize = args.get(1).and_then(|n| n.parse().ok()).unwrap_or(10);
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut ms: Vec<f64> = (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            let mut job = Job::start("bench", bytes.clone());
            let result = loop {
                match job.step() {
                    StepOutcome::Progress(_) => {}
                    StepOutcome::Done(r) => break r,
                    StepOutcome::Failed(e) => panic!("{path}: {e}"),
                }
            };
            std::hint::black_box(result);
            t0.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let first = ms[0];
    ms.sort_by(f64::total_cmp);
    println!(
        "job {path}: {runs} runs, first {first:.1} ms, best {:.1} ms, median {:.1} ms (native)",
        ms[0],
        ms[ms.len() / 2]
    );
}

/// The live re-solve (tests/common/resolve.rs), natively; tests/in_worker.rs
/// prints the same in a Chromium worker.
fn resolve_bench() {
    let t0 = Instant::now();
    let now = || t0.elapsed().as_secs_f64() * 1e3;
    for (stations, samples) in [(8, 400), (16, 2000)] {
        let (cold, warm) = resolve::resolve_after_one_more(&resolve::room(stations, samples), 5, now);
        let w: Vec<String> = warm.iter().map(|m| format!("{m:.1}")).collect();
        println!("re-solve {stations} stations × {samples} samples (native): cold {cold:.1} ms, after one more sample, warm: {} ms", w.join(" / "));
    }
}

/// The longest step per stage of one job on each input (see the crate docs).
fn steps_bench(file: Option<&String>) {
    let inputs: Vec<(String, Vec<u8>)> = match file {
        Some(path) => vec![(path.clone(), std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}")))],
        None => [(8, 400), (16, 2000)]
            .into_iter()
            .map(|(stations, samples)| {
                let session = lhgeo_geometry::sim::simulate(&resolve::room(stations, samples)).session;
                let text = lhgeo_formats::write_session_yaml(&session).expect("one origin sample");
                (
                    format!("{stations} stations × {samples} samples ({:.1} MB)", text.len() as f64 / 1e6),
                    text.into_bytes(),
                )
            })
            .collect(),
    };
    for (name, bytes) in inputs {
        let mut job = Job::start("bench", bytes);
        // per stage: steps, longest ms, total ms
        let mut stages: Vec<(String, usize, f64, f64)> = Vec::new();
        loop {
            let t0 = Instant::now();
            let out = job.step();
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let stage = match &out {
                StepOutcome::Progress(p) => format!("{:?}", p.stage),
                StepOutcome::Done(_) => "last step".into(),
                StepOutcome::Failed(e) => panic!("{name}: {e}"),
            };
            match stages.iter_mut().find(|s| s.0 == stage) {
                Some(s) => {
                    s.1 += 1;
                    s.2 = s.2.max(ms);
                    s.3 += ms;
                }
                None => stages.push((stage, 1, ms, ms)),
            }
            if matches!(out, StepOutcome::Done(_)) {
                break;
            }
        }
        println!("steps of {name} (native):");
        for (stage, n, longest, total) in stages {
            println!("   {stage:<16} {n:>5} steps, longest {longest:>7.1} ms, total {total:>8.1} ms");
        }
    }
}
