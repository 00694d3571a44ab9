//! `lhgeo import-usd`: Crazyflie µSD-card event logs made from a simulated
//! scene (one log per reference sample, at rest; one of the moving deck),
//! imported and solved back to the scene's stations.

use std::path::Path;
use std::process::{Command, Output};

use lhgeo_formats::{StreamLog, SystemConfigFile};
use lhgeo_geometry::model::{lh2_of_lh1, Lh2Sweeps};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{BsVectors, SampleRole, SystemType};

// the formats crate's hand-made log builder (firmware byte layout)
#[path = "../../formats/tests/usd_builder/mod.rs"]
mod usd_builder;

fn lhgeo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lhgeo")).args(args).output().expect("run lhgeo")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The firmware's corrected LH2 sweeps of a station's LH1 angles, with a
/// jitter of `j` rad (real angles are never bit-identical twice; the reader
/// drops a repeated set as the firmware's re-emission).
fn set(v: &BsVectors, j: f64) -> usd_builder::Set {
    v.0.map(|a| {
        let Lh2Sweeps { first, second } = lh2_of_lh1(&a);
        [(first + j) as f32, (second - j) as f32]
    })
}

/// A log of `rotations` rotations of each station in `samples` (one burst
/// per station, 20 ms per rotation, stations 1 ms apart).
fn log_of(samples: &[&std::collections::BTreeMap<u8, BsVectors>], rotations: usize, t0_us: u64) -> Vec<u8> {
    let mut v = usd_builder::header();
    let mut t = t0_us;
    for s in samples {
        for k in 0..rotations {
            for (i, (bs, angles)) in s.iter().enumerate() {
                let j = 2e-7 * ((k + i) % 3) as f64;
                let a = set(angles, j);
                usd_builder::burst(&mut v, t + 1000 * i as u64, &[(*bs, a, a)]);
            }
            t += 20_000;
        }
    }
    usd_builder::seal(v)
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> String {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn usd_logs_of_a_simulated_scene_import_and_solve_to_its_stations() {
    let mut c = SceneConfig::preset_a();
    c.space_samples = 60;
    c.verification_samples = 0;
    let sim = simulate(&c);
    let dir = tempfile::tempdir().unwrap();
    let of = |r: SampleRole| sim.session.samples.iter().filter(move |s| s.role == r).map(|s| &s.angles);
    let origin = write(dir.path(), "origin", &log_of(&of(SampleRole::Origin).collect::<Vec<_>>(), 12, 1_000_000));
    let x = write(dir.path(), "x", &log_of(&of(SampleRole::XAxis).collect::<Vec<_>>(), 12, 1_000_000));
    let xy: Vec<String> = of(SampleRole::XyPlane)
        .enumerate()
        .map(|(i, s)| write(dir.path(), &format!("xy{i}"), &log_of(&[s], 12, 1_000_000)))
        .collect();
    // the moving deck: one rotation per sample, samples 100 ms apart
    let space_samples: Vec<_> = of(SampleRole::Space).collect();
    let mut space_log = usd_builder::header();
    for (k, s) in space_samples.iter().enumerate() {
        for (i, (bs, angles)) in s.iter().enumerate() {
            let a = set(angles, 0.0);
            usd_builder::burst(&mut space_log, 2_000_000 + 100_000 * k as u64 + 1000 * i as u64, &[(*bs, a, a)]);
        }
    }
    let space = write(dir.path(), "space", &usd_builder::seal(space_log));
    let session = dir.path().join("session.jsonl");
    let mut args = vec!["import-usd", "--origin", &origin, "--x-axis", &x, "--xy-plane"];
    args.extend(xy.iter().map(String::as_str));
    args.extend(["--space", &space, "--out", session.to_str().unwrap()]);

    // 100 ms between a station's rotations is neither system's period: the
    // logs do not say which, so the user must
    let o = lhgeo(&args);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("say which it is"), "{}", stderr(&o));
    args.extend(["--system", "lh2"]);
    let o = lhgeo(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let log = StreamLog::parse(&std::fs::read_to_string(&session).unwrap()).unwrap();
    assert_eq!(log.header.system_type, Some(SystemType::Lh2));
    let (read, _) = log.to_session(&Default::default());
    assert_eq!(read.samples.iter().filter(|s| s.role == SampleRole::Space).count(), space_samples.len());

    let out = dir.path().join("geometry.yaml");
    let o = lhgeo(&["solve", session.to_str().unwrap(), "--out", out.to_str().unwrap(), "--force"]);
    assert!(o.status.code().is_some_and(|c| c <= 1), "{}", stderr(&o));
    let got = SystemConfigFile::parse(&std::fs::read_to_string(&out).unwrap()).unwrap().to_system_config();
    assert_eq!(got.system_type, SystemType::Lh2);
    for (bs, truth) in &sim.scene.world_from_bs {
        let e = (got.geometries[bs].translation.vector - truth.translation.vector).norm();
        assert!(e < 0.01, "BS {bs} is {e} m from the truth");
    }
}

#[test]
fn import_usd_refuses_what_it_cannot_use() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("s.jsonl");
    let o = lhgeo(&["import-usd", "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("at least one log"), "{}", stderr(&o));
    // a cut log: the error names the file and the byte
    let mut bytes = usd_builder::two_station_log(30);
    bytes.truncate(bytes.len() - 2);
    let cut = write(dir.path(), "log03", &bytes);
    let o = lhgeo(&["import-usd", "--space", &cut, "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("log03: byte ") && err.contains("CRC mismatch"), "{err}");
    assert!(!out.exists(), "no partial output");
    // a readable log: its system from the timing; `convert` points at import-usd
    let good = write(dir.path(), "log04", &usd_builder::two_station_log(30));
    let o = lhgeo(&["import-usd", "--space", &good, "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("system LH2 (from the logs' timing)"), "{}", stderr(&o));
    let o = lhgeo(&["convert", &good, dir.path().join("x.yaml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("import-usd --space"), "{}", stderr(&o));
    // --system against a config of the other system
    let cfg = dir.path().join("lh1.yaml");
    std::fs::write(&cfg, "systemType: 1\ntype: lighthouse_system_configuration\nversion: '1'\n").unwrap();
    let o = lhgeo(&[
        "import-usd",
        "--space",
        &good,
        "--system",
        "lh2",
        "--calib",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--system says LH2"), "{}", stderr(&o));
}
