//! End-to-end tests of the `lhgeo` binary: exit codes, one-line errors, no
//! partial outputs, and the real lighthouse16 recording (read from
//! `shared/data/lighthouse16` beside the repository, `LHGEO_DATA_DIR`
//! overrides; missing data is a failure that says where it was looked for).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use lhgeo_formats::{parse_session_yaml, FileKind, StreamLog, SystemConfigFile};

mod common;
use common::data_dir;

fn lhgeo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lhgeo")).args(args).output().expect("run lhgeo")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The single `lhgeo: error:` line of a failed run.
fn error_line(o: &Output) -> String {
    let err = stderr(o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("lhgeo: error:")).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {err}");
    lines[0].to_string()
}

/// `lhgeo simulate` (preset a) into `dir`: the session `name` and
/// `truth.yaml`, with the given numbers of space and verification samples.
fn simulated(dir: &Path, name: &str, space: u32, verification: u32) -> (PathBuf, PathBuf) {
    let (session, truth) = (dir.join(name), dir.join("truth.yaml"));
    let (space, verification) = (space.to_string(), verification.to_string());
    let o = lhgeo(&[
        "simulate",
        "-q",
        "--space-samples",
        &space,
        "--verification-samples",
        &verification,
        "--out",
        s(&session),
        "--truth",
        s(&truth),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    (session, truth)
}

fn only_file(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    v.sort();
    v
}

const SESSION: &str = include_str!("../../formats/tests/fixtures/cflib_session.yaml");
const CONFIG: &str = include_str!("../../formats/tests/fixtures/cflib_example_config.yaml");

#[test]
fn convert_session_yaml_to_stream_log_and_back() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a.yaml");
    std::fs::write(&a, SESSION).unwrap();
    let b = t.path().join("b.jsonl");
    let o = lhgeo(&["convert", s(&a), s(&b)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = StreamLog::parse(&std::fs::read_to_string(&b).unwrap()).unwrap();
    assert!(!log.records.is_empty());
    let c = t.path().join("c.yaml");
    let o = lhgeo(&["convert", "-q", s(&b), s(&c)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(o.stderr.is_empty(), "quiet: {}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&c).unwrap(), SESSION);
}

#[test]
fn convert_config_between_versions() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a.yaml");
    std::fs::write(&a, CONFIG).unwrap();
    let b = t.path().join("b.yaml");
    let o = lhgeo(&["convert", "--config-version", "2", s(&a), s(&b)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&b).unwrap();
    assert_eq!(text, CONFIG.replace("version: '1'", "version: '2'"));
    let o = lhgeo(&["convert", s(&a), s(&t.path().join("x.jsonl"))]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn bad_input_exits_2_with_one_line_and_no_output() {
    let t = tempfile::tempdir().unwrap();
    let bad = t.path().join("bad.yaml");
    std::fs::write(&bad, SESSION.replacen("- - -0.0247737956", "- - nonsense", 1)).unwrap();
    let out = t.path().join("out.jsonl");
    let o = lhgeo(&["convert", s(&bad), s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let line = error_line(&o);
    assert!(line.contains("bad.yaml"), "{line}");
    assert!(line.contains("data.origin.angles_calibrated.0[0][0]") && line.contains("expected a number"), "{line}");
    assert_eq!(only_file(t.path()), vec!["bad.yaml"], "no output, no temp file left");

    // Syntax error: the line is named.
    std::fs::write(&bad, "data: !LhGeoInputContainerData\n  origin: [1, 2\nfile_type_version: 1\n").unwrap();
    let o = lhgeo(&["convert", s(&bad), s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let line = error_line(&o);
    assert!(line.contains("bad.yaml") && line.contains("line "), "{line}");

    // Missing file.
    let o = lhgeo(&["convert", s(&t.path().join("nope.yaml")), s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("nope.yaml"));

    // A stream log with a bad record names the line.
    let log = t.path().join("log.jsonl");
    std::fs::write(&log, "{\"format\":\"lhgeo-stream-log\",\"version\":1}\n{\"kind\":\"angles\",\"t\":1}\n").unwrap();
    let o = lhgeo(&["convert", s(&log), s(&out)]);
    assert_eq!(o.status.code(), Some(2));
    let line = error_line(&o);
    assert!(line.contains("log.jsonl: line 2: missing field `bs`"), "{line}");
    assert!(!out.exists());
}

#[test]
fn garbage_never_panics() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("g.bin");
    let out = t.path().join("o.yaml");
    let mut x: u32 = 12345;
    for n in [0usize, 1, 17, 300, 5000] {
        let bytes: Vec<u8> = (0..n)
            .map(|_| {
                x = x.wrapping_mul(1103515245).wrapping_add(12345);
                (x >> 16) as u8
            })
            .collect();
        std::fs::write(&f, &bytes).unwrap();
        for cmd in [
            vec!["convert", s(&f), s(&out)],
            vec!["solve", s(&f), "--out", s(&out)],
            vec!["evaluate", "--config", s(&f), s(&f)],
        ] {
            let o = lhgeo(&cmd);
            assert_eq!(o.status.code(), Some(2), "{cmd:?}: {}", stderr(&o));
            error_line(&o);
        }
    }
    assert!(!out.exists());
}

#[test]
fn raw_recording_is_not_a_session() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("r.txt");
    std::fs::write(&f, "full-rotation, 2, 0.1, 0.1, 0.1, 0.1, 0.2, 0.2, 0.2, 0.2, 17.0\n").unwrap();
    let o = lhgeo(&["convert", s(&f), s(&t.path().join("o.yaml"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("import-raw"));
}

#[test]
fn usage_errors_exit_2() {
    let o = lhgeo(&["solve"]);
    assert_eq!(o.status.code(), Some(2));
    let o = lhgeo(&["frobnicate"]);
    assert_eq!(o.status.code(), Some(2));
    let o = lhgeo(&["--help"]);
    assert!(o.status.success());
}

#[test]
fn simulate_writes_session_and_truth() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("sim.yaml");
    let truth = t.path().join("truth.yaml");
    let o = lhgeo(&[
        "simulate",
        "--preset",
        "a",
        "--space-samples",
        "30",
        "--verification-samples",
        "3",
        "--out",
        s(&out),
        "--truth",
        s(&truth),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let session = parse_session_yaml(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(session.samples.iter().filter(|x| x.role == lhgeo_geometry::SampleRole::Space).count(), 30);
    let cfg = SystemConfigFile::parse(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert_eq!(cfg.geos.len(), 4);
    assert_eq!(cfg.calibs.len(), 4);
    // Same seed, same files.
    let out2 = t.path().join("sim2.yaml");
    let o = lhgeo(&[
        "simulate",
        "-q",
        "--space-samples",
        "30",
        "--verification-samples",
        "3",
        "--out",
        s(&out2),
        "--truth",
        s(&truth),
    ]);
    assert!(o.status.success());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&out2).unwrap());
    let o = lhgeo(&["simulate", "--noise", "-1", "--out", s(&out2), "--truth", s(&truth)]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn simulate_reference_averaging_shrinks_reference_noise_only() {
    let t = tempfile::tempdir().unwrap();
    let truth = t.path().join("truth.yaml");
    let run = |n: &str| {
        let out = t.path().join(format!("sim-{n}.yaml"));
        let o = lhgeo(&[
            "simulate",
            "-q",
            "--space-samples",
            "20",
            "--verification-samples",
            "0",
            "--reference-averaging",
            n,
            "--out",
            s(&out),
            "--truth",
            s(&truth),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        parse_session_yaml(&std::fs::read_to_string(&out).unwrap()).unwrap()
    };
    // Same seed: the noise draws are the same, only scaled by 1/√N on the
    // reference samples. N = 10⁶ is the truth to within 4e-8 rad.
    let (single, fifty, exact) = (run("1"), run("50"), run("1000000"));
    let mut spread = [0.0f64; 2];
    for ((a, b), c) in single.samples.iter().zip(&fifty.samples).zip(&exact.samples) {
        let reference = a.role != lhgeo_geometry::SampleRole::Space;
        for (id, va) in &a.angles {
            let (vb, vc) = (&b.angles[id], &c.angles[id]);
            for k in 0..4 {
                let d1 = (va.0[k].horizontal - vc.0[k].horizontal).abs() + (va.0[k].vertical - vc.0[k].vertical).abs();
                let d50 = (vb.0[k].horizontal - vc.0[k].horizontal).abs() + (vb.0[k].vertical - vc.0[k].vertical).abs();
                if reference {
                    spread[0] += d1;
                    spread[1] += d50;
                } else {
                    assert_eq!(va.0[k], vb.0[k], "space samples must not change");
                }
            }
        }
    }
    let ratio = spread[0] / spread[1];
    assert!((6.0..8.5).contains(&ratio), "reference noise ratio 1 vs 50 packets: {ratio} (√50 ≈ 7.07)");
    let o =
        lhgeo(&["simulate", "--reference-averaging", "0", "--out", s(&t.path().join("x.yaml")), "--truth", s(&truth)]);
    assert_eq!(o.status.code(), Some(2));
}

fn import_lighthouse16(dir: &Path, out: &Path) -> Output {
    let f = |n: &str| dir.join(n).to_str().unwrap().to_string();
    let args = vec![
        "import-raw".to_string(),
        "--calib".into(),
        f("8_Calibs_2025-03-12.yaml"),
        "--origin".into(),
        f("1_Origin_2025-03-12-rots.txt"),
        "--x-axis".into(),
        f("2_X-axis_2025-03-12-rots.txt"),
        "--xy-plane".into(),
        f("3_XY-plane_pointA_2025-03-12-rots.txt"),
        f("4_XY-plane_pointB_2025-03-12-rots.txt"),
        f("5_XY-plane_pointC_2025-03-12-rots.txt"),
        f("6_XY-plane_pointD_2025-03-12-rots.txt"),
        "--space".into(),
        f("7_Samples_2025-03-12-rots.txt"),
        "--out".into(),
        out.to_str().unwrap().into(),
    ];
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    lhgeo(&args)
}

#[test]
fn imports_the_real_recording() {
    let dir = data_dir();
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("lh16.yaml");
    let o = import_lighthouse16(&dir, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(lhgeo_formats::detect(&text).unwrap(), FileKind::CflibSession);
    let session = parse_session_yaml(&text).unwrap();
    // cflib's own preprocessing of this recording: 2065 matched + 6 averaged samples.
    assert_eq!(session.samples.len(), 2071);
    let err = stderr(&o);
    assert!(err.contains("1_Origin_2025-03-12-rots.txt: 1313 rotations, 5 other lines skipped"), "{err}");

    // A wrong file among the inputs: exit 2, named, nothing written.
    let out2 = t.path().join("x.yaml");
    let o = lhgeo(&[
        "import-raw",
        "--calib",
        s(&dir.join("1_Origin_2025-03-12-rots.txt")),
        "--origin",
        "a",
        "--x-axis",
        "b",
        "--xy-plane",
        "c",
        "--out",
        s(&out2),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("1_Origin_2025-03-12-rots.txt"));
    assert!(!out2.exists());
}

fn report_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The documented report keys (docs/report-schema.md).
fn check_report_schema(r: &serde_json::Value, command: &str) {
    assert_eq!(r["schema"], "lhgeo-report");
    assert_eq!(r["schema_version"], 3);
    assert_eq!(r["command"], command);
    // the core's verdict, which `evaluate` does not give
    assert_eq!(r["usable"].is_boolean(), command == "solve", "{}", r["usable"]);
    // a one-station solve refines nothing
    let refined = command == "solve" && r.get("single_station").is_none();
    if command == "solve" {
        assert_eq!(r["converged"].is_boolean(), refined, "{}", r["converged"]);
        // the verdict: its reasons as data (`kind`) and words (`text`)
        let v = &r["verdict"];
        assert_eq!(v["usable"], r["usable"]);
        let reasons = v["reasons"].as_array().unwrap();
        assert_eq!(reasons.is_empty(), r["usable"] == true, "{v}");
        for reason in reasons {
            assert!(reason["kind"].is_string() && !reason["text"].as_str().unwrap().is_empty(), "{reason}");
        }
        assert!(v["limits"]["max_position_sigma_m"].as_f64().unwrap() > 0.0);
        assert!(["LH1", "LH2"].contains(&r["system"]["system_type"].as_str().unwrap()));
    } else {
        // nothing was refined: neither converged nor not, and no verdict
        assert!(r["converged"].is_null(), "{}", r["converged"]);
        assert!(r.get("usable").is_some_and(serde_json::Value::is_null), "{r}");
        assert!(r.get("verdict").is_none());
    }
    assert!(r["timings_ms"]["total"].as_f64().unwrap() > 0.0);
    assert!(r["timings_ms"]["parse"].as_f64().unwrap() > 0.0);
    assert!(r["samples"]["used"].is_u64() && r["samples"]["total"].is_u64());
    assert!(r["samples"]["rejected"].is_array());
    let bs = r["base_stations"].as_object().unwrap();
    assert!(!bs.is_empty());
    for (_, b) in bs {
        assert_eq!(b["origin"].as_array().unwrap().len(), 3);
        assert_eq!(b["rotation"].as_array().unwrap().len(), 3);
        assert!(b["samples"].is_u64());
        assert!(b["links"].is_object());
        assert!(if refined || command == "evaluate" {
            b["residual_rms_rad"].is_number()
        } else {
            b["residual_rms_rad"].is_null()
        });
        assert!(b.get("position_sigma_m").is_some());
    }
}

#[test]
fn solve_and_evaluate_a_simulated_session() {
    let t = tempfile::tempdir().unwrap();
    let (sim, truth) = simulated(t.path(), "sim.jsonl", 80, 8);
    let out = t.path().join("out.yaml");
    let rep = t.path().join("rep.json");
    let o = lhgeo(&["solve", s(&sim), "--out", s(&out), "--report", s(&rep), "--calib", s(&truth)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = report_json(&rep);
    check_report_schema(&r, "solve");
    assert_eq!(r["converged"], true);
    assert_eq!(r["usable"], true);
    // the stream log the simulator wrote says LH2, and so does the --calib file
    assert_eq!((r["system"]["system_type"].as_str(), r["system"]["from"].as_str()), (Some("LH2"), Some("session")));
    assert!(r["base_stations"]["0"]["position_sigma_m"].as_f64().unwrap() < 0.01);
    // The written config is cflib's format with the truth's calibrations, and close to the truth.
    let got = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let want = SystemConfigFile::parse(&std::fs::read_to_string(&truth).unwrap()).unwrap();
    assert_eq!(got.calibs, want.calibs);
    for (id, g) in &want.geos {
        let e = got.geos[id].origin.iter().zip(&g.origin).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        assert!(e < 0.01, "BS {id} off by {e} m");
    }
    // Evaluate the truth against the session.
    let ev = t.path().join("ev.json");
    let o = lhgeo(&["evaluate", "--config", s(&truth), s(&sim), "--report", s(&ev)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = report_json(&ev);
    check_report_schema(&r, "evaluate");
    assert!(r["residual_rms_rad"].as_f64().unwrap() < 1e-4);
    let median = r["sample_residual_median_rad"].as_f64().unwrap();
    assert!(median > 0.0 && median < 1e-4, "per-sample residual median {median}");
}

#[test]
fn solve_without_mandatory_samples_exits_2() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("s.yaml");
    let text = SESSION.replace("  x_axis:\n  - !LhCfPoseSample\n", "  x_axis: []\n  unused:\n  - !LhCfPoseSample\n");
    std::fs::write(&f, text).unwrap();
    let out = t.path().join("o.yaml");
    let o = lhgeo(&["solve", s(&f), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let line = error_line(&o);
    assert!(line.contains("s.yaml") && line.contains("x-axis"), "{line}");
    assert!(!out.exists());
}

#[test]
fn solves_the_real_recording() {
    let dir = data_dir();
    let t = tempfile::tempdir().unwrap();
    let session = t.path().join("lh16.yaml");
    let o = import_lighthouse16(&dir, &session);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = t.path().join("lh16-config.yaml");
    let rep = t.path().join("lh16.json");
    let calib = dir.join("8_Calibs_2025-03-12.yaml");
    // The static recordings average over a thousand rotations each: weight
    // them as cflib's 50-packet averages. Id 14 ("BS 15", seen in 9
    // samples) is then the one station uncertain beyond the 10 mm limit —
    // the one cflib put 4.8 m off without a word — so the result is not
    // usable, and says so; `--force` writes it.
    let solve = |extra: &[&str]| {
        let mut args = vec![
            "solve",
            s(&session),
            "--out",
            s(&out),
            "--report",
            s(&rep),
            "--calib",
            s(&calib),
            "--reference-weight",
            "50",
        ];
        args.extend_from_slice(extra);
        lhgeo(&args)
    };
    let o = solve(&[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let r = report_json(&rep);
    check_report_schema(&r, "solve");
    let reasons = r["verdict"]["reasons"].as_array().unwrap();
    assert_eq!(reasons.len(), 1, "{reasons:?}");
    assert_eq!((reasons[0]["kind"].as_str(), reasons[0]["bs"].as_u64()), (Some("station-sigma-too-large"), Some(14)));
    assert!(stderr(&o).contains("lhgeo: not usable: BS 15: position uncertain by "), "{}", stderr(&o));
    assert!(!out.exists());
    let o = solve(&["--force"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let r = report_json(&rep);
    assert_eq!(r["base_stations"].as_object().unwrap().len(), 16);
    eprintln!(
        "lighthouse16: converged {}, {} of {} samples used, total {:.0} ms (parse {:.0} ms)",
        r["converged"], r["samples"]["used"], r["samples"]["total"], r["timings_ms"]["total"], r["timings_ms"]["parse"]
    );
    // Id 14, "BS 15" to the user (9 samples), is flagged, as cflib's reference run suggests it should be.
    assert!(r["warnings"].as_array().unwrap().iter().any(|w| w.as_str().unwrap().starts_with("BS 15:")));
    // The result is a valid cflib config with all 16 geometries and calibrations.
    let cfg = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!((cfg.geos.len(), cfg.calibs.len()), (16, 16));
    // Compared with the geometry Bitcraze used in that hall (a reference, not
    // truth, aligned to surveyed positions): the same layout. The bound is
    // loose on purpose; this test is about the CLI, accuracy is the pipeline's.
    let reference =
        SystemConfigFile::parse(&std::fs::read_to_string(dir.join("Lighthouse_x16.yaml")).unwrap()).unwrap();
    let mut d: Vec<f64> = cfg
        .geos
        .iter()
        .map(|(id, g)| {
            g.origin.iter().zip(&reference.geos[id].origin).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt()
        })
        .collect();
    d.sort_by(f64::total_cmp);
    eprintln!("distance to Lighthouse_x16.yaml: median {:.3} m, max {:.3} m", d[8], d[15]);
    assert!(d[8] < 1.0, "median {} m", d[8]);
}

#[test]
fn solve_survives_extreme_angles() {
    // Seeded mutations of a valid simulated session: angles replaced by
    // extreme or random values. Every run must end in 0, 1 or 2 — never a panic.
    let t = tempfile::tempdir().unwrap();
    let (sim, _) = simulated(t.path(), "sim.yaml", 20, 2);
    let text = std::fs::read_to_string(&sim).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let numeric: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].trim_start().starts_with("- ") && lines[i].trim_start()[2..].parse::<f64>().is_ok())
        .collect();
    let values =
        ["0.0", "1.0e+300", "-1.0e+300", "1.5707963267948966", "3.141592653589793", "-3.0", "1.0e-300", "100.0", "0.7"];
    let mut x: u64 = 7;
    let mut next = |n: usize| {
        x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((x >> 33) as usize) % n
    };
    let mutated = t.path().join("m.yaml");
    let out = t.path().join("o.yaml");
    let rep = t.path().join("r.json");
    let mut seen = [0usize; 3];
    for trial in 0..16 {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        let count = [1, 3, 20, 200][trial % 4];
        for _ in 0..count {
            let i = numeric[next(numeric.len())];
            let indent = &l[i][..l[i].find('-').unwrap()];
            l[i] = format!("{indent}- {}", values[next(values.len())]);
        }
        std::fs::write(&mutated, l.join("\n") + "\n").unwrap();
        let _ = std::fs::remove_file(&out);
        let _ = std::fs::remove_file(&rep);
        let o = lhgeo(&["solve", "-q", s(&mutated), "--out", s(&out), "--report", s(&rep)]);
        let err = stderr(&o);
        match o.status.code() {
            // usable: a config with every station of the report, a report that says so
            Some(0) => {
                let r = report_json(&rep);
                assert_eq!(
                    (r["usable"].as_bool(), r["converged"].as_bool()),
                    (Some(true), Some(true)),
                    "trial {trial}"
                );
                let cfg = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
                assert_eq!(cfg.geos.len(), r["base_stations"].as_object().unwrap().len(), "trial {trial}");
                assert!(cfg.geos.values().all(|g| g.origin.iter().all(|x| x.is_finite())), "trial {trial}");
                assert!(!err.contains("not usable"), "trial {trial}: {err}");
            }
            // not usable: one stderr line per reason of the report, no config
            Some(1) => {
                let r = report_json(&rep);
                assert_eq!(r["usable"], false, "trial {trial}");
                let texts: Vec<&str> =
                    r["verdict"]["reasons"].as_array().unwrap().iter().map(|x| x["text"].as_str().unwrap()).collect();
                assert!(!texts.is_empty(), "trial {trial}");
                for t in &texts {
                    assert!(err.contains(&format!("lhgeo: not usable: {t}\n")), "trial {trial}: {t} not in {err}");
                }
                assert!(err.contains("not written (use --force"), "trial {trial}: {err}");
                assert!(!out.exists(), "trial {trial}: config written although not usable");
            }
            // bad input: one error line naming the file, no config, a report that says why
            Some(2) => {
                let line = error_line(&o);
                assert!(line.contains("m.yaml"), "trial {trial}: {err}");
                assert!(!out.exists(), "trial {trial}");
                let r = report_json(&rep);
                let said = r["error"].as_str().map(|e| format!("lhgeo: error: {e}"));
                assert_eq!((r["usable"].as_bool(), said), (Some(false), Some(line)), "trial {trial}");
            }
            other => panic!("trial {trial}: {other:?} {err}"),
        }
        seen[o.status.code().unwrap() as usize] += 1;
    }
    // the seeded mutations reach every outcome (8, 4 and 4 of the 16), so
    // each branch above is checked, not just written
    assert!(seen.iter().all(|n| *n > 0), "exit codes 0/1/2: {seen:?}");
}

#[test]
fn missing_output_directory_fails_before_solving_and_writes_nothing() {
    let t = tempfile::tempdir().unwrap();
    let sim = t.path().join("sim.yaml");
    let truth = t.path().join("truth.yaml");
    // simulate: the truth's directory is missing → neither file is written.
    let o = lhgeo(&[
        "simulate",
        "-q",
        "--space-samples",
        "10",
        "--out",
        s(&sim),
        "--truth",
        s(&t.path().join("no/truth.yaml")),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("no/truth.yaml"));
    assert!(!sim.exists(), "all-or-nothing");
    let o = lhgeo(&["simulate", "-q", "--space-samples", "10", "--out", s(&sim), "--truth", s(&truth)]);
    assert!(o.status.success());
    let out = t.path().join("out.yaml");
    let o = lhgeo(&["solve", s(&sim), "--out", s(&out), "--report", s(&t.path().join("missing/r.json"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("does not exist"));
    assert!(!out.exists());
    assert_eq!(only_file(t.path()), vec!["sim.yaml", "truth.yaml"]);
}

/// One base station: cflib refuses; `solve` writes both candidate
/// geometries, the plausible one (right on a noise-free scene) to `--out`.
#[test]
fn solve_single_station_writes_both_candidates() {
    use lhgeo_geometry::sim::{simulate, single_station_session, NoiseDomain, NoiseModel, SceneConfig};
    let mut c = SceneConfig::preset_a();
    c.noise = NoiseModel { sigma: 0.0, domain: NoiseDomain::Lh2 };
    let sim = simulate(&c);
    let (one, bs) = single_station_session(&sim.session).expect("a station every reference sample sees");
    let t = tempfile::tempdir().unwrap();
    let session = t.path().join("one.yaml");
    std::fs::write(&session, lhgeo_formats::write_session_yaml(&one).unwrap()).unwrap();
    let out = t.path().join("geo.yaml");
    // a report from an earlier run at the same path is replaced, never left standing
    let rep = t.path().join("rep.json");
    std::fs::write(&rep, "stale").unwrap();
    let o = lhgeo(&["solve", s(&session), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(1), "a one-station guess is not usable: {}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("2 candidate geometries"), "{err}");
    assert!(err.contains(&format!("lhgeo: not usable: only BS {} is seen", bs + 1)), "{err}");
    assert!(err.contains("geo.yaml not written (use --force"), "{err}");
    assert_eq!(only_file(t.path()), ["one.yaml", "rep.json"]);
    let r = report_json(&rep);
    check_report_schema(&r, "solve");
    assert!(r["converged"].is_null());
    assert_eq!(r["verdict"]["reasons"][0]["kind"], "one-station-guess");
    assert_eq!(r["single_station"]["base_station"], bs);
    assert_eq!(r["single_station"]["candidates"].as_array().unwrap().len(), 2);
    // --force writes both candidates, and the status still says "not usable"
    let o = lhgeo(&["solve", s(&session), "--out", s(&out), "--force"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--force: "), "{}", stderr(&o));
    assert_eq!(only_file(t.path()), ["geo.candidate-2.yaml", "geo.yaml", "one.yaml", "rep.json"]);
    let truth = sim.scene.world_from_bs[&bs].translation.vector;
    for (name, tol) in [("geo.yaml", 1e-6), ("geo.candidate-2.yaml", 0.01)] {
        let text = std::fs::read_to_string(t.path().join(name)).unwrap();
        let cfg = SystemConfigFile::parse(&text).unwrap().to_system_config();
        assert_eq!(cfg.geometries.keys().copied().collect::<Vec<_>>(), [bs], "{name}");
        let d = (cfg.geometries[&bs].translation.vector - truth).norm();
        assert!(d < tol, "{name}: {d} m from the truth");
    }
    // a later solve of every station at the same --out writes no second
    // candidate: the one left from the one-station run goes, it is not this run's
    let all = t.path().join("all.yaml");
    std::fs::write(&all, lhgeo_formats::write_session_yaml(&sim.session).unwrap()).unwrap();
    let o = lhgeo(&["solve", s(&all), "--out", s(&out), "--force"]);
    assert!(o.status.code().is_some_and(|c| c < 2), "{}", stderr(&o));
    assert!(stderr(&o).contains("removed ") && stderr(&o).contains("geo.candidate-2.yaml"), "{}", stderr(&o));
    assert_eq!(only_file(t.path()), ["all.yaml", "geo.yaml", "one.yaml", "rep.json"]);
}

/// `suggest` names the weakest station and ranks positions: the first one
/// leaves it no worse than any other listed (and no worse than now).
#[test]
fn suggest_ranks_positions_by_the_weakest_station() {
    let t = tempfile::tempdir().unwrap();
    let (session, _) = simulated(t.path(), "sim.yaml", 60, 20);
    let o = lhgeo(&["-q", "suggest", s(&session), "--top", "4", "--spacing", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let mut lines = text.lines();
    let head = lines.next().expect("a first line");
    let mm = |l: &str, after: &str| -> f64 {
        l.split(after).nth(1).and_then(|r| r.split_whitespace().next()).and_then(|x| x.parse().ok()).expect(l)
    };
    assert!(head.starts_with("weakest station now: "), "{text}");
    let now = mm(head, "position σ ");
    let ranked: Vec<f64> = lines.map(|l| mm(l, " at ")).collect();
    assert_eq!(ranked.len(), 4, "{text}");
    assert!(ranked.windows(2).all(|w| w[0] <= w[1]), "{text}");
    assert!(ranked[0] <= now, "{text}");
    let o = lhgeo(&["suggest", s(&session), "--spacing", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(error_line(&o).contains("--spacing"), "{}", stderr(&o));
}

/// `simulate --preset a --noise 0.006` (150× scene A's noise): the solve
/// runs, but its stations are uncertain by centimetres, so `solve` exits 1,
/// prints why, writes no configuration, and with `--force` writes it.
#[test]
fn a_noisy_solve_is_not_usable_and_says_why() {
    let t = tempfile::tempdir().unwrap();
    let (sim, truth) = (t.path().join("noisy.yaml"), t.path().join("truth.yaml"));
    let o = lhgeo(&["simulate", "-q", "--preset", "a", "--noise", "0.006", "--out", s(&sim), "--truth", s(&truth)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (out, rep) = (t.path().join("out.yaml"), t.path().join("rep.json"));
    let o = lhgeo(&["solve", "-q", s(&sim), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    let r = report_json(&rep);
    check_report_schema(&r, "solve");
    assert_eq!(r["usable"], false);
    let reasons = r["verdict"]["reasons"].as_array().unwrap();
    let sigma: Vec<&serde_json::Value> = reasons.iter().filter(|x| x["kind"] == "station-sigma-too-large").collect();
    assert!(!sigma.is_empty(), "{reasons:?}");
    for x in &sigma {
        assert!(x["sigma_m"].as_f64().unwrap() > 0.010 && x["limit_m"].as_f64().unwrap() == 0.010, "{x}");
        // the same station σ as the report's base-station section
        let id = x["bs"].as_u64().unwrap().to_string();
        assert_eq!(x["sigma_m"], r["base_stations"][&id]["position_sigma_m"]);
    }
    for x in reasons {
        let line = format!("lhgeo: not usable: {}\n", x["text"].as_str().unwrap());
        assert!(err.contains(&line), "{line:?} not in {err}");
    }
    assert!(err.contains("position uncertain by") && err.contains("out.yaml not written (use --force"), "{err}");
    assert!(!out.exists());

    // --force: written, still exit 1, and the message says so
    let o = lhgeo(&["solve", "-q", s(&sim), "--out", s(&out), "--force"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("--force: ") && stderr(&o).contains("written although the result is not usable"));
    let cfg = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(cfg.geos.len(), 4);

    // without --force again: what the forced run wrote would pass for this run's result, so it goes
    let o = lhgeo(&["solve", "-q", s(&sim), "--out", s(&out)]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!out.exists());
    assert!(stderr(&o).contains(&format!("removed {}", out.display())), "{}", stderr(&o));

    // limits loose enough for this noise make it usable; nonsense limits are usage errors
    let o = lhgeo(&[
        "solve",
        "-q",
        s(&sim),
        "--out",
        s(&out),
        "--report",
        s(&rep),
        "--max-sigma-mm",
        "1000",
        "--max-verification-mm",
        "1000",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.exists());
    assert_eq!(report_json(&rep)["verdict"]["limits"]["max_position_sigma_m"], 1.0);
    for bad in ["0", "-3", "nan"] {
        let o =
            lhgeo(&["solve", "-q", s(&sim), "--out", s(&t.path().join("x.yaml")), &format!("--max-sigma-mm={bad}")]);
        assert_eq!(o.status.code(), Some(2), "{bad}: {}", stderr(&o));
        assert!(error_line(&o).contains("--max-sigma-mm"), "{}", stderr(&o));
    }
}

/// The system type travels with the data: an LH1 stream log (scene C, whose
/// noise is on the LH1 angles; usable with 80 space samples) gives an LH1 configuration; a `--calib` file
/// of the other system is refused; a session that does not say takes the
/// `--calib` file's type, else LH2.
#[test]
fn an_lh1_log_gives_an_lh1_config() {
    let t = tempfile::tempdir().unwrap();
    let (log, truth) = (t.path().join("c.jsonl"), t.path().join("truth.yaml"));
    let o =
        lhgeo(&["simulate", "-q", "--preset", "c", "--space-samples", "80", "--out", s(&log), "--truth", s(&truth)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        StreamLog::parse(&std::fs::read_to_string(&log).unwrap()).unwrap().header.system_type,
        Some(lhgeo_geometry::SystemType::Lh1)
    );
    let (out, rep) = (t.path().join("out.yaml"), t.path().join("rep.json"));
    let o = lhgeo(&["solve", "-q", s(&log), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cfg = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(cfg.system_type, lhgeo_geometry::SystemType::Lh1);
    assert!(std::fs::read_to_string(&out).unwrap().contains("systemType: 1"));
    let r = report_json(&rep);
    assert_eq!((r["system"]["system_type"].as_str(), r["system"]["from"].as_str()), (Some("LH1"), Some("session")));
    // the truth the simulator wrote is LH1 too: accepted as --calib
    let o = lhgeo(&["solve", "-q", s(&log), "--out", s(&out), "--calib", s(&truth)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // evaluating the log against a configuration of the other system warns
    let as_lh2 = t.path().join("as-lh2.yaml");
    std::fs::write(&as_lh2, std::fs::read_to_string(&out).unwrap().replace("systemType: 1", "systemType: 2")).unwrap();
    let ev = t.path().join("ev.json");
    for (cfg, warned) in [(&out, false), (&as_lh2, true)] {
        let o = lhgeo(&["evaluate", "-q", "--config", s(cfg), s(&log), "--report", s(&ev)]);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let warnings = report_json(&ev)["warnings"].to_string();
        assert_eq!(warnings.contains("recorded with LH1, the configuration is for LH2"), warned, "{warnings}");
    }
    // an LH2 --calib file contradicts the log: exit 2, both named, nothing written
    let lh2 = t.path().join("lh2.yaml");
    std::fs::write(&lh2, CONFIG).unwrap();
    std::fs::remove_file(&out).unwrap();
    let o = lhgeo(&["solve", "-q", s(&log), "--out", s(&out), "--calib", s(&lh2)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let line = error_line(&o);
    assert!(
        line.contains("c.jsonl was recorded with LH1") && line.contains("lh2.yaml is a LH2 configuration"),
        "{line}"
    );
    assert!(!out.exists());
    // session YAML has no system type: --calib decides, else LH2 (cflib's default)
    let yaml = t.path().join("c.yaml");
    let o = lhgeo(&["convert", s(&log), s(&yaml)]);
    assert!(o.status.success());
    assert!(stderr(&o).contains("was recorded with LH1; cflib's session YAML has no system type"), "{}", stderr(&o));
    let o = lhgeo(&["solve", "-q", s(&yaml), "--out", s(&out), "--report", s(&rep), "--calib", s(&truth)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(report_json(&rep)["system"]["from"], "calib");
    assert_eq!(
        SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap().system_type,
        lhgeo_geometry::SystemType::Lh1
    );
    let o = lhgeo(&["solve", "-q", s(&yaml), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(
        (report_json(&rep)["system"]["system_type"].as_str(), report_json(&rep)["system"]["from"].as_str()),
        (Some("LH2"), Some("default"))
    );
}

/// A stream log that gives no sample is not converted into an empty
/// session: exit 2 with the reason, nothing written.
#[test]
fn converting_a_log_without_samples_fails() {
    let t = tempfile::tempdir().unwrap();
    let header = "{\"format\":\"lhgeo-stream-log\",\"version\":1}\n";
    let packet =
        "{\"kind\":\"angles\",\"t\":0.5,\"type\":10,\"bs\":0,\"h\":[0.1,0.1,0.1,0.1],\"v\":[0.2,0.2,0.2,0.2]}\n";
    let out = t.path().join("out.yaml");
    for (name, body, want) in [
        ("no-marks.jsonl", packet.to_string(), "the log has 0 sample marks to group its 1 angle packets into"),
        (
            "empty-mark.jsonl",
            format!("{packet}{{\"kind\":\"sample\",\"role\":\"origin\",\"start\":2.0,\"end\":3.0}}\n"),
            "none of its 1 sample marks gave a sample (first: origin mark at 2.000–3.000 s: no packets in its time range)",
        ),
    ] {
        let log = t.path().join(name);
        std::fs::write(&log, format!("{header}{body}")).unwrap();
        let o = lhgeo(&["convert", s(&log), s(&out)]);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        let line = error_line(&o);
        assert!(line.contains(name) && line.contains(want), "{line}");
        assert!(!out.exists(), "{name}");
    }
}

/// `evaluate` of an empty session is bad input (exit 2), not an evaluation of nothing.
#[test]
fn evaluating_an_empty_session_fails() {
    let t = tempfile::tempdir().unwrap();
    let (cfg, rep) = (t.path().join("cfg.yaml"), t.path().join("rep.json"));
    std::fs::write(&cfg, CONFIG).unwrap();
    let empty = t.path().join("empty.yaml");
    std::fs::write(&empty, "data: !LhGeoInputContainerData\n  origin: null\n  x_axis: []\n  xy_plane: []\n  xyz_space: []\n  verification: []\nfile_type_version: 1\n").unwrap();
    let o = lhgeo(&["evaluate", "--config", s(&cfg), s(&empty), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let line = error_line(&o);
    assert!(line.contains("empty.yaml") && line.contains("no samples"), "{line}");
    assert!(!rep.exists());
}

/// A `solve` that fails on bad input (exit 2) leaves nothing of an earlier
/// run to pass for its own: the earlier configuration is removed, the
/// earlier report replaced by one with the error and `usable: false`, each
/// said on stderr; a file that is not what `solve` writes, and the input
/// itself, stay as they were.
#[test]
fn a_failed_solve_removes_the_earlier_runs_outputs_and_says_why() {
    let t = tempfile::tempdir().unwrap();
    let (sim, _) = simulated(t.path(), "sim.yaml", 60, 0);
    let (out, rep) = (t.path().join("geo.yaml"), t.path().join("rep.json"));
    let o = lhgeo(&["solve", "-q", s(&sim), "--out", s(&out), "--report", s(&rep), "--max-sigma-mm", "1000"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(out.exists() && report_json(&rep)["usable"] == true);

    let bad = t.path().join("bad.yaml");
    std::fs::write(&bad, SESSION.replacen("- - -0.0247737956", "- - nonsense", 1)).unwrap();
    let o = lhgeo(&["solve", "-q", s(&bad), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let line = error_line(&o);
    let err = stderr(&o);
    assert!(!out.exists(), "the earlier configuration is gone");
    assert!(err.contains(&format!("removed {}", out.display())), "{err}");
    let r = report_json(&rep);
    assert_eq!((r["schema"].as_str(), r["schema_version"].as_u64()), (Some("lhgeo-report"), Some(3)));
    assert_eq!((r["command"].as_str(), r["usable"].as_bool()), (Some("solve"), Some(false)));
    assert_eq!(format!("lhgeo: error: {}", r["error"].as_str().unwrap()), line);
    assert!(err.contains(&format!("{}: the report of this failed run", rep.display())), "{err}");

    // not a configuration, not a report: left alone, and said so
    std::fs::write(&out, "my notes\n").unwrap();
    std::fs::write(&rep, "my other notes\n").unwrap();
    let o = lhgeo(&["solve", "-q", s(&bad), "--out", s(&out), "--report", s(&rep)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), "my notes\n");
    assert_eq!(std::fs::read_to_string(&rep).unwrap(), "my other notes\n");
    assert_eq!(
        stderr(&o).matches("left as it was: it is not what `lhgeo solve` writes there").count(),
        2,
        "{}",
        stderr(&o)
    );

    // an input named as an output is never touched
    let before = std::fs::read_to_string(&bad).unwrap();
    let o = lhgeo(&["solve", "-q", s(&bad), "--out", s(&bad), "--report", s(&bad)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&bad).unwrap(), before);
    assert!(stderr(&o).contains("left as it was: it is the input"), "{}", stderr(&o));
}
