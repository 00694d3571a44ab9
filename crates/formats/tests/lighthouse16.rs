//! The real 16-base-station LH2 recording (cflib branch `lighthouse16`),
//! read from `shared/data/lighthouse16` next to the repository (GPL data:
//! never copied into this repository). `LHGEO_DATA_DIR` overrides the
//! location. Missing data: the tests say why they skip, but fail under `CI`.

use std::path::{Path, PathBuf};

use lhgeo_formats::*;
use lhgeo_geometry::model::lh1_of_point;
use lhgeo_geometry::SampleRole;
use nalgebra::Point3;

fn data_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("LHGEO_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/lighthouse16"));
    if dir.join("8_Calibs_2025-03-12.yaml").is_file() {
        return Some(dir);
    }
    let msg = format!("lighthouse16 data not found in {} (set LHGEO_DATA_DIR)", dir.display());
    if std::env::var_os("CI").is_some() {
        panic!("{msg}; CI is set, so this is a failure");
    }
    eprintln!("SKIPPED: {msg}");
    None
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap()
}

#[test]
fn config_files_round_trip_byte_for_byte() {
    let Some(dir) = data_dir() else { return };
    for name in ["8_Calibs_2025-03-12.yaml", "Lighthouse_x16.yaml"] {
        let text = read(&dir, name);
        assert_eq!(detect(&text).unwrap(), FileKind::SystemConfig);
        let f = SystemConfigFile::parse(&text).unwrap();
        assert_eq!(f.calibs.len(), 16, "{name}");
        // PyYAML wrote these files; we write the same bytes back.
        assert_eq!(f.to_yaml(), text, "{name}");
    }
    let c = parse_system_config(&read(&dir, "Lighthouse_x16.yaml")).unwrap();
    assert_eq!(c.geometries.len(), 16);
}

const STATIC: [(&str, SampleRole); 6] = [
    ("1_Origin_2025-03-12-rots.txt", SampleRole::Origin),
    ("2_X-axis_2025-03-12-rots.txt", SampleRole::XAxis),
    ("3_XY-plane_pointA_2025-03-12-rots.txt", SampleRole::XyPlane),
    ("4_XY-plane_pointB_2025-03-12-rots.txt", SampleRole::XyPlane),
    ("5_XY-plane_pointC_2025-03-12-rots.txt", SampleRole::XyPlane),
    ("6_XY-plane_pointD_2025-03-12-rots.txt", SampleRole::XyPlane),
];

#[test]
fn imports_the_recording() {
    let Some(dir) = data_dir() else { return };
    let calibs = SystemConfigFile::parse(&read(&dir, "8_Calibs_2025-03-12.yaml")).unwrap().calibs;
    let texts: Vec<(String, SampleRole)> = STATIC
        .iter()
        .map(|(n, r)| (read(&dir, n), *r))
        .chain([(read(&dir, "7_Samples_2025-03-12-rots.txt"), SampleRole::Space)])
        .collect();
    let inputs: Vec<RawInput> = texts.iter().map(|(t, r)| RawInput { name: "f", text: t, role: *r }).collect();
    let (session, reports) = import_raw(&inputs, &calibs, &GroupingOptions::default()).unwrap();

    // Origin file: 1318 lines, 1313 full rotations (its own footer says so), 5 other lines.
    assert_eq!(reports[0].rotations, 1313);
    assert_eq!(reports[0].skipped_lines, 5);
    assert!(reports.iter().all(|r| r.malformed.is_empty() && r.uncalibrated_bs.is_empty()));
    assert_eq!(reports[6].rotations, 5513);
    let space = reports[6].samples;
    // cflib's preprocessing (18 ms window, ≥ 2 BS) got 2065 samples from this file.
    assert!((1900..=2200).contains(&space), "{space} space samples");
    assert_eq!(session.samples.len(), 6 + space);
    assert!(session.samples.iter().all(|s| s.angles.len() >= 2));
    eprintln!("static samples: {:?}", reports[..6].iter().map(|r| r.static_stats.len()).collect::<Vec<_>>());

    // The origin sample seen through the geometry Bitcraze used for the hall:
    // the deck centre at the world origin must appear at the averaged angles
    // (within a few cm at several metres, i.e. ≲ 0.02 rad).
    let geo = parse_system_config(&read(&dir, "Lighthouse_x16.yaml")).unwrap();
    let origin = &session.samples[0];
    assert!(origin.angles.len() >= 4, "origin sees {} BS", origin.angles.len());
    for (bs, v) in &origin.angles {
        let world_from_bs = geo.geometries[bs];
        let expected = lh1_of_point(&world_from_bs.inverse_transform_point(&Point3::origin()));
        let h = v.0.iter().map(|a| a.horizontal).sum::<f64>() / 4.0;
        let vv = v.0.iter().map(|a| a.vertical).sum::<f64>() / 4.0;
        assert!(
            (h - expected.horizontal).abs() < 0.02 && (vv - expected.vertical).abs() < 0.02,
            "BS {bs}: measured ({h:.4}, {vv:.4}) vs reference geometry ({:.4}, {:.4})",
            expected.horizontal,
            expected.vertical
        );
    }

    // The imported session survives both session formats exactly.
    let yaml = write_session_yaml(&session).unwrap();
    let back = parse_session_yaml(&yaml).unwrap();
    let strip = |s: &lhgeo_geometry::Session| s.samples.iter().map(|x| (x.role, x.angles.clone())).collect::<Vec<_>>();
    assert_eq!(strip(&back), strip(&session));
}
