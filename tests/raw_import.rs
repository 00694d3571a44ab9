//! Host tests of the page's raw LH2 import: the role guessed from a file
//! name, the import step in the reducer, and the worker's job on a small
//! recording written from the simulator (raw sweeps through the scene's
//! calibrations, in the `lighthouse16` text layout).

use std::fmt::Write;
use std::rc::Rc;

use lhgeo_app::job::{Job, StepOutcome};
use lhgeo_app::messages::{JobError, JobResult, Outcome, RawFile, RawFileNote, SolverEvent, SolverRequest, WorkerInfo};
use lhgeo_app::state::raw_import::{guess_role, FileContent, RawProblem, RawRole};
use lhgeo_app::state::{Action, AppState, PageError, RawImportAction, SolveState};
use lhgeo_formats::{import_raw, ConfigVersion, GroupingOptions, RawInput, SystemConfigFile};
use lhgeo_geometry::sim::{simulate, SceneConfig, SimulatedSession};
use lhgeo_geometry::{SampleRole, SystemConfig, SystemType};

// ---- the role from the name ----

#[test]
fn roles_are_guessed_from_the_lighthouse16_names() {
    let origin = Some(RawRole::Sample(SampleRole::Origin));
    let x = Some(RawRole::Sample(SampleRole::XAxis));
    let xy = Some(RawRole::Sample(SampleRole::XyPlane));
    let space = Some(RawRole::Sample(SampleRole::Space));
    for (name, role) in [
        ("1_Origin_2025-03-12-rots.txt", origin),
        ("2_X-axis_2025-03-12-rots.txt", x),
        ("3_XY-plane_pointA_2025-03-12-rots.txt", xy),
        ("6_XY-plane_pointD_2025-03-12-rots.txt", xy),
        ("7_Samples_2025-03-12-rots.txt", space),
        ("8_Calibs_2025-03-12.yaml", Some(RawRole::Calibration)),
    ] {
        assert_eq!(guess_role(name), role, "{name}");
    }
}

#[test]
fn role_guesses_ignore_case_separators_and_folders_and_ask_when_unsure() {
    assert_eq!(guess_role("rec/x_axis.txt"), Some(RawRole::Sample(SampleRole::XAxis)));
    assert_eq!(guess_role("XAXIS-rots.txt"), Some(RawRole::Sample(SampleRole::XAxis)));
    assert_eq!(guess_role("xy plane 2.txt"), Some(RawRole::Sample(SampleRole::XyPlane)));
    assert_eq!(guess_role("floor-b-rots.txt"), Some(RawRole::Sample(SampleRole::XyPlane)));
    assert_eq!(guess_role("space-rots.txt"), Some(RawRole::Sample(SampleRole::Space)));
    // "verification samples" is not space
    assert_eq!(guess_role("9_Verification_samples-rots.txt"), Some(RawRole::Sample(SampleRole::Verification)));
    assert_eq!(guess_role("calibration.yml"), Some(RawRole::Calibration));
    // a YAML that does not say it holds calibrations, or a name that says nothing: ask
    assert_eq!(guess_role("Lighthouse_x16.yaml"), None);
    assert_eq!(guess_role("recording-2025-rots.txt"), None);
}

// ---- a small recording from the simulator ----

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

/// The simulated session as raw files (name, role, text), one per static
/// sample and one for all space samples, and the calibration YAML.
fn recording() -> (SimulatedSession, Vec<(String, SampleRole, String)>, String) {
    let mut cfg = SceneConfig::preset_a();
    cfg.space_samples = 40;
    cfg.verification_samples = 0;
    let sim = simulate(&cfg);
    let scene = &sim.scene;
    let mut files = Vec::new();
    let mut space = String::from("File size: 1\n");
    let mut n_space = 0;
    for (i, s) in sim.session.samples.iter().enumerate() {
        let pose = sim.true_world_from_cf[i];
        let raw = scene.visible_raw_sweeps(&pose);
        if raw.len() < 2 {
            continue;
        }
        if s.role == SampleRole::Space {
            // one rotation per station, 2 ms apart; poses 100 ms apart
            for (k, (bs, r)) in raw.iter().enumerate() {
                line(&mut space, *bs, r, 100.0 + n_space as f64 * 0.1 + k as f64 * 0.002, 0.0);
            }
            n_space += 1;
            continue;
        }
        // a static file: 20 rotations per station, symmetric jitter
        let mut text = String::from("File size: 1\nLost sync @ 0, recovered after 27300 bytes\n");
        for k in 0..20 {
            for (bs, r) in &raw {
                line(&mut text, *bs, r, 10.0 + k as f64 * 0.02, if k % 2 == 0 { 1e-5 } else { -1e-5 });
            }
        }
        let name = match s.role {
            SampleRole::Origin => "1_Origin-rots.txt".to_owned(),
            SampleRole::XAxis => "2_X-axis-rots.txt".to_owned(),
            _ => format!("3_XY-plane_point{i}-rots.txt"),
        };
        files.push((name, s.role, text));
    }
    files.push(("7_Samples-rots.txt".to_owned(), SampleRole::Space, space));
    let calib = SystemConfigFile::from_system_config(
        &SystemConfig {
            system_type: SystemType::Lh2,
            geometries: Default::default(),
            calibrations: scene.calibrations.clone(),
        },
        ConfigVersion::V1,
    )
    .to_yaml();
    (sim, files, calib)
}

fn run(job: &mut Job) -> Result<JobResult, JobError> {
    for _ in 0..100_000 {
        match job.step() {
            StepOutcome::Progress(_) => {}
            StepOutcome::Done(r) => return Ok(*r),
            StepOutcome::Failed(e) => return Err(e),
        }
    }
    panic!("the job never finished");
}

fn raw_files(files: &[(String, SampleRole, String)]) -> Vec<RawFile> {
    files.iter().map(|(n, r, t)| RawFile { name: n.clone(), role: *r, bytes: t.as_bytes().to_vec() }).collect()
}

#[test]
fn a_raw_recording_is_imported_as_the_cli_does_and_solved() {
    let (sim, files, calib) = recording();
    let mut job = Job::open_raw("raw", raw_files(&files), "calibs.yaml", calib.clone().into_bytes());
    let mut reads = 0;
    let result = loop {
        match job.step() {
            StepOutcome::Progress(p) => reads += usize::from(p.stage == lhgeo_app::messages::Stage::Read),
            StepOutcome::Done(r) => break *r,
            StepOutcome::Failed(e) => panic!("{e}"),
        }
    };
    // the calibration, then one step per file: a Cancel lands between them
    assert!(reads > files.len(), "{reads} read steps for {} files", files.len());
    assert!(matches!(result.outcome, Outcome::Solved { .. }), "{}", result.outcome);
    assert_eq!(result.system_type, SystemType::Lh2);
    assert_eq!(result.world_from_bs.len(), sim.scene.world_from_bs.len());
    for (id, truth) in &sim.scene.world_from_bs {
        let err = (result.world_from_bs[id].translation.vector - truth.translation.vector).norm();
        assert!(err < 5e-3, "BS {id} is {:.1} mm from the truth", err * 1e3);
    }
    // the session is the one `lhgeo import-raw` makes of the same files
    let calibs = SystemConfigFile::parse(&calib).unwrap().calibs;
    let inputs: Vec<RawInput> = files.iter().map(|(n, r, t)| RawInput { name: n, text: t, role: *r }).collect();
    let (cli, _) = import_raw(&inputs, &calibs, &GroupingOptions::default()).unwrap();
    let kept = job.take_kept().expect("a solved job keeps its session");
    assert_eq!(kept.input.session, cli);
    // the import's report per file, as the CLI prints it
    let notes = job.take_raw_notes();
    assert_eq!(
        notes.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(),
        files.iter().map(|f| f.0.as_str()).collect::<Vec<_>>()
    );
    assert!(notes.iter().all(|n| !n.has_warning() && n.rotations > 0), "{notes:?}");
    assert_eq!(notes[0].skipped_lines, 2);
    assert!(notes[0].to_string().contains("other lines skipped, 1 sample(s)"), "{}", notes[0]);
    assert!(cli.samples.iter().any(|s| s.observations.iter().any(|o| o.sweep_offsets_s.is_some())), "timed sweeps");
}

#[test]
fn a_station_without_calibration_is_reported_not_dropped_silently() {
    let (sim, files, _) = recording();
    let mut calibs = sim.scene.calibrations.clone();
    let (&missing, _) = calibs.iter().next().unwrap();
    calibs.remove(&missing);
    let calib = SystemConfigFile::from_system_config(
        &SystemConfig { system_type: SystemType::Lh2, geometries: Default::default(), calibrations: calibs },
        ConfigVersion::V1,
    )
    .to_yaml();
    let mut job = Job::open_raw("raw", raw_files(&files), "calibs.yaml", calib.into_bytes());
    let _ = run(&mut job);
    let notes = job.take_raw_notes();
    let warned: Vec<_> = notes.iter().filter(|n| n.has_warning()).collect();
    assert!(!warned.is_empty(), "{notes:?}");
    for n in warned {
        assert_eq!(n.uncalibrated, vec![missing]);
        let label = lhgeo_geometry::describe::station_label(missing);
        assert!(n.to_string().contains(&format!("no calibration for {label} (unused)")), "{n}");
    }
}

#[test]
fn a_bad_file_of_a_raw_recording_is_named_in_the_error() {
    let (_, mut files, calib) = recording();
    files[1].2 = "File size: 0\nnothing recorded\n".to_owned();
    let name = files[1].0.clone();
    let err = run(&mut Job::open_raw("raw", raw_files(&files), "calibs.yaml", calib.into_bytes())).unwrap_err();
    match &err {
        JobError::UnreadableFile { file_name, detail } => {
            assert_eq!(file_name, &name);
            assert!(detail.contains("full-rotation"), "{detail}");
        }
        e => panic!("{e:?}"),
    }
    // the calibration file: not a config, or a config without calibrations
    let (_, files, _) = recording();
    let err = run(&mut Job::open_raw("raw", raw_files(&files), "c.yaml", b"not: [yaml".to_vec())).unwrap_err();
    assert!(matches!(&err, JobError::UnreadableFile { file_name, .. } if file_name == "c.yaml"), "{err:?}");
    let geometry_only = SystemConfigFile::from_system_config(
        &SystemConfig {
            system_type: SystemType::Lh2,
            geometries: Default::default(),
            calibrations: Default::default(),
        },
        ConfigVersion::V1,
    )
    .to_yaml();
    let err = run(&mut Job::open_raw("raw", raw_files(&files), "g.yaml", geometry_only.into_bytes())).unwrap_err();
    assert!(err.to_string().contains("no calibrations"), "{err}");
}

#[test]
fn a_raw_import_can_be_cancelled_while_reading() {
    let (_, files, calib) = recording();
    let mut job = Job::open_raw("raw", raw_files(&files), "calibs.yaml", calib.into_bytes());
    assert!(matches!(job.step(), StepOutcome::Progress(_)));
    assert!(!job.cancel(), "nothing to finish while reading: the worker drops the job");
}

// ---- the import step in the page's reducer ----

fn picked(files: &[(String, SampleRole, String)], calib: &str) -> Vec<(String, Rc<Vec<u8>>)> {
    let mut v: Vec<(String, Rc<Vec<u8>>)> =
        files.iter().rev().map(|(n, _, t)| (n.clone(), Rc::new(t.clone().into_bytes()))).collect();
    v.push(("8_Calibs.yaml".to_owned(), Rc::new(calib.as_bytes().to_vec())));
    v
}

fn outbox_last(s: &AppState) -> Option<&SolverRequest> {
    s.outbox.pending.last().map(|(_, r)| r.as_ref())
}

#[test]
fn a_raw_recording_picked_alone_says_what_it_needs_and_sends_nothing() {
    let (_, files, _) = recording();
    let s =
        AppState::default().reduce(Action::OpenFiles(vec![(files[0].0.clone(), Rc::new(files[0].2.clone().into()))]));
    assert!(s.raw_import.is_none());
    assert!(s.outbox.pending.is_empty());
    let Some(PageError::File(m)) = &s.error else { panic!("{:?}", s.error) };
    assert!(m.starts_with(&files[0].0) && m.contains("calibration file") && m.contains("together"), "{m}");
}

#[test]
fn one_ordinary_file_opens_as_before_and_several_without_a_recording_are_refused() {
    let s = AppState::default().reduce(Action::OpenFiles(vec![("a.yaml".into(), Rc::new(b"bytes".to_vec()))]));
    assert!(matches!(outbox_last(&s), Some(SolverRequest::OpenFile { file_name, .. }) if file_name == "a.yaml"));
    let two = vec![("a.yaml".into(), Rc::new(b"a".to_vec())), ("b.yaml".into(), Rc::new(b"b".to_vec()))];
    let s = AppState::default().reduce(Action::OpenFiles(two));
    assert!(s.outbox.pending.is_empty() && s.raw_import.is_none());
    let Some(PageError::File(m)) = &s.error else { panic!("{:?}", s.error) };
    assert!(m.contains("a.yaml, b.yaml") && m.contains("Pick one"), "{m}");
}

#[test]
fn picked_recordings_get_roles_from_their_names_and_solve_in_the_clis_order() {
    let (_, files, calib) = recording();
    let s = AppState::default().reduce(Action::OpenFiles(picked(&files, &calib)));
    let import = s.raw_import.as_ref().expect("an import step");
    assert_eq!(import.files.len(), files.len() + 1);
    for (name, role, _) in &files {
        let f = import.files.iter().find(|f| &f.name == name).unwrap();
        assert_eq!((f.content, f.role), (FileContent::RawRecording, Some(RawRole::Sample(*role))), "{name}");
    }
    assert_eq!(import.calibration().map(|c| c.name.as_str()), Some("8_Calibs.yaml"));
    assert_eq!(import.problems(), vec![]);
    assert!(s.outbox.pending.is_empty(), "nothing is solved before the user says so");

    let s = s.reduce(Action::RawImport(RawImportAction::Solve));
    let Some(SolverRequest::OpenRaw { job, files: sent, calib_name, .. }) = outbox_last(&s) else {
        panic!("{:?}", s.outbox.pending)
    };
    assert_eq!(s.running_job(), Some(*job));
    assert_eq!(calib_name, "8_Calibs.yaml");
    let order: Vec<(SampleRole, &str)> = sent.iter().map(|f| (f.role, f.name.as_str())).collect();
    let mut expected: Vec<(SampleRole, &str)> = files.iter().map(|(n, r, _)| (*r, n.as_str())).collect();
    expected.sort();
    assert_eq!(order, expected, "origin, x-axis, xy-plane…, space: as import-raw's flags");
    assert!(s.raw_import.as_ref().is_some_and(|r| r.job == Some(*job)), "kept while it solves");
}

#[test]
fn missing_and_doubtful_roles_are_listed_and_solve_waits_for_them() {
    let (_, files, calib) = recording();
    let mut picked = picked(&files, &calib);
    picked.retain(|(n, _)| !n.contains("Calibs"));
    picked.push(("take-3-rots.txt".into(), Rc::new(files[0].2.clone().into_bytes())));
    let s = AppState::default().reduce(Action::OpenFiles(picked));
    let import = s.raw_import.as_ref().unwrap();
    let unsure = import.files.iter().position(|f| f.name == "take-3-rots.txt").unwrap();
    assert_eq!(import.problems(), vec![RawProblem::NoRole("take-3-rots.txt".into()), RawProblem::NoCalibration]);
    let s = s.reduce(Action::RawImport(RawImportAction::Solve));
    assert!(s.outbox.pending.is_empty() && s.running_job().is_none(), "no solve with problems");

    // a second origin, then the calibration added, then the doubt resolved
    let s = s.reduce(Action::RawImport(RawImportAction::SetRole {
        index: unsure,
        role: Some(RawRole::Sample(SampleRole::Origin)),
    }));
    let p = s.raw_import.as_ref().unwrap().problems();
    assert!(p.iter().any(|x| matches!(x, RawProblem::SeveralOrigins(n) if n.len() == 2)), "{p:?}");
    // a recording cannot be the calibration
    let s = s.reduce(Action::RawImport(RawImportAction::SetRole { index: unsure, role: Some(RawRole::Calibration) }));
    assert_eq!(s.raw_import.as_ref().unwrap().files[unsure].role, Some(RawRole::Sample(SampleRole::Origin)));
    let s = s.reduce(Action::RawImport(RawImportAction::Add(vec![(
        "8_Calibs.yaml".into(),
        Rc::new(calib.clone().into_bytes()),
    )])));
    let s = s.reduce(Action::RawImport(RawImportAction::SetRole { index: unsure, role: Some(RawRole::LeaveOut) }));
    assert_eq!(s.raw_import.as_ref().unwrap().problems(), vec![]);
    let s = s.reduce(Action::RawImport(RawImportAction::Solve));
    let Some(SolverRequest::OpenRaw { files: sent, .. }) = outbox_last(&s) else { panic!() };
    assert_eq!(sent.len(), files.len(), "the file left out is not sent");

    // the messages say what to do
    assert!(RawProblem::NoCalibration.to_string().contains("calibration"));
    assert!(RawProblem::NoXAxis.to_string().contains("x-axis"));
}

fn done(job: u32) -> SolverEvent {
    let result = JobResult::empty("raw", Outcome::Loaded);
    SolverEvent::Done {
        job,
        result: Box::new(result),
        worker: WorkerInfo { in_worker: true, elapsed_ms: 1.0, warm_start: false },
    }
}

#[test]
fn a_failed_or_cancelled_raw_solve_gives_the_files_back_and_a_done_one_closes_the_step() {
    let (_, files, calib) = recording();
    let ready = AppState::default().reduce(Action::OpenFiles(picked(&files, &calib)));
    let solving = ready.clone().reduce(Action::RawImport(RawImportAction::Solve));
    let job = solving.running_job().unwrap();
    // changes while it solves are not taken
    let s = solving.clone().reduce(Action::RawImport(RawImportAction::SetRole { index: 0, role: None }));
    assert_eq!(s.raw_import, solving.raw_import);

    let error = JobError::UnreadableFile { file_name: files[0].0.clone(), detail: "bad".into() };
    let failed = solving.clone().reduce(Action::Solver(SolverEvent::Failed { job, error: error.clone() }));
    assert_eq!(failed.error, Some(PageError::Job(error)));
    let back = failed.raw_import.as_ref().unwrap();
    assert_eq!(back.job, None);
    assert_eq!(back.files, ready.raw_import.as_ref().unwrap().files, "the same files and roles");

    let cancelled = solving.clone().reduce(Action::Solver(SolverEvent::Cancelled { job }));
    assert!(matches!(cancelled.solve, SolveState::Cancelled { .. }));
    assert_eq!(cancelled.raw_import.as_ref().unwrap().job, None);

    let solved = solving.clone().reduce(Action::Solver(done(job)));
    assert!(solved.raw_import.is_none() && solved.result.is_some());

    // the import's notes stay with their result, until another result replaces it
    let note = RawFileNote {
        name: files[0].0.clone(),
        role: SampleRole::Origin,
        rotations: 10,
        skipped_lines: 0,
        malformed: 0,
        first_malformed: None,
        uncalibrated: vec![],
        samples: 1,
    };
    let noted = solving
        .clone()
        .reduce(Action::Solver(SolverEvent::Imported { job, files: vec![note.clone()] }))
        .reduce(Action::Solver(done(job)));
    assert_eq!(noted.raw_notes, Some((job, vec![note])));
    let other = noted.reduce(Action::OpenFile { file_name: "a.yaml".into(), bytes: Rc::new(b"x".to_vec()) });
    let failed_other = other.clone().reduce(Action::Solver(SolverEvent::Failed {
        job: other.running_job().unwrap(),
        error: JobError::NothingSolved { what: "x".into() },
    }));
    assert!(failed_other.raw_notes.is_some(), "a failed job keeps the result and its notes");
    let replaced = other.clone().reduce(Action::Solver(done(other.running_job().unwrap())));
    assert_eq!(replaced.raw_notes, None);

    assert!(ready.reduce(Action::RawImport(RawImportAction::Cancel)).raw_import.is_none());
}
