//! Host tests of the worker's job: progress, results, and errors on bad bytes.

use lhgeo_app::job::{Job, StepOutcome};
use lhgeo_app::messages::JobError;

const DEMO: &[u8] = include_bytes!("../static/demo/session.json");

#[test]
fn demo_runs_with_progress_to_a_result() {
    let mut job = Job::start("demo", DEMO).expect("demo is readable");
    let mut fractions = vec![];
    let result = loop {
        match job.step() {
            StepOutcome::Progress(p) => fractions.push(p.fraction),
            StepOutcome::Done(r) => break r,
        }
    };
    assert!(!fractions.is_empty());
    assert!(
        fractions.windows(2).all(|w| w[0] <= w[1]),
        "progress never goes back"
    );
    assert!(result.base_stations.len() >= 2);
    assert!(result.base_stations.iter().all(|b| b.samples > 0));
}

#[test]
fn garbage_is_a_typed_error_naming_the_file() {
    for bytes in [
        &b""[..],
        b"\x00\x01\x02",
        b"{\"samples\": 3}",
        b"data: !LhGeo",
    ] {
        match Job::start("x.yaml", bytes) {
            Err(JobError::UnreadableFile { file_name, .. }) => assert_eq!(file_name, "x.yaml"),
            Err(e) => panic!("unexpected error {e:?}"),
            Ok(_) => panic!("garbage accepted"),
        }
    }
}
