//! Cross-check with PyYAML (the library cflib reads its files with), which
//! scripts/setup installs: without `python3` and its `yaml` module these
//! tests fail (a skipped check would pass unnoticed). Our system config must load with `yaml.safe_load`
//! exactly as cflib's reader expects (string version, int ids, floats equal
//! to ours bit for bit); our session file must load with `FullLoader` once
//! the three cflib tags are registered, as cflib does on import.

use std::collections::BTreeMap;
use std::process::Command;

use lhgeo_formats::*;
use lhgeo_geometry::{BsVectors, Lh1Angles, Pose, Sample, SampleRole, Session, SystemConfig};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

fn python_with_yaml() -> bool {
    let ok = Command::new("python3").args(["-c", "import yaml"]).output().is_ok_and(|o| o.status.success());
    assert!(ok, "python3 with PyYAML is needed for this test: run scripts/setup (it installs PyYAML)");
    ok
}

fn run_python(script: &str, file: &std::path::Path) -> String {
    let o = Command::new("python3").args(["-c", script, file.to_str().unwrap()]).output().unwrap();
    assert!(o.status.success(), "python failed: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn pyyaml_safe_load_reads_our_config() {
    if !python_with_yaml() {
        return;
    }
    let mut cfg = SystemConfig::default();
    cfg.geometries.insert(
        3,
        Pose::from_parts(
            Translation3::new(1e-5, -2.5, 1.0 / 3.0),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, -2.0)),
        ),
    );
    cfg.calibrations.insert(3, lhgeo_geometry::Calibration { uid: 3900185618, ..Default::default() });
    cfg.calibrations.get_mut(&3).unwrap().sweeps[1].tilt = -0.005336761474609375;
    let text = write_system_config(&cfg);
    let dir = tempfile_dir();
    let path = dir.join("c.yaml");
    std::fs::write(&path, &text).unwrap();
    // Print what cflib's reader sees, with floats as exact hex.
    let out = run_python(
        r#"
import sys, yaml
d = yaml.safe_load(open(sys.argv[1]))
assert d['type'] == 'lighthouse_system_configuration'
assert d['version'] == '1', repr(d['version'])
assert d['systemType'] == 2
g = d['geos'][3]
c = d['calibs'][3]
print(' '.join(float(x).hex() for x in g['origin'] + sum(g['rotation'], [])))
print(c['uid'], float(c['sweeps'][1]['tilt']).hex(), sorted(c['sweeps'][0].keys()))
"#,
        &path,
    );
    let f = SystemConfigFile::parse(&text).unwrap();
    let g = f.geos[&3];
    let ours: Vec<String> = g.origin.iter().chain(g.rotation.iter().flatten()).map(|x| hex(*x)).collect();
    let mut lines = out.lines();
    assert_eq!(lines.next().unwrap(), ours.join(" "));
    assert_eq!(
        lines.next().unwrap(),
        format!(
            "3900185618 {} ['curve', 'gibmag', 'gibphase', 'ogeemag', 'ogeephase', 'phase', 'tilt']",
            hex(-0.005336761474609375)
        )
    );
}

#[test]
fn pyyaml_full_loader_reads_our_session() {
    if !python_with_yaml() {
        return;
    }
    let v = |x: f64| BsVectors([0, 1, 2, 3].map(|i| Lh1Angles { horizontal: x + i as f64 / 7.0, vertical: -x * 1e-5 }));
    let sample = |role, x: f64| Sample {
        role,
        angles: BTreeMap::from([(0, v(x)), (11, v(x + 0.5))]),
        time_s: None,
        observations: Vec::new(),
    };
    let session = Session {
        deck: Default::default(),
        samples: vec![
            sample(SampleRole::Origin, 0.1),
            sample(SampleRole::XAxis, 0.2),
            sample(SampleRole::XyPlane, 0.3),
            sample(SampleRole::Space, 0.4),
            sample(SampleRole::Space, 0.5),
        ],
    };
    let text = write_session_yaml(&session).unwrap();
    let dir = tempfile_dir();
    let path = dir.join("s.yaml");
    std::fs::write(&path, &text).unwrap();
    let out = run_python(
        r#"
import sys, yaml
class Obj:
    pass
def mapping(tag):
    def c(loader, node):
        o = Obj(); o.tag = tag; o.__dict__.update(loader.construct_mapping(node, deep=True)); return o
    return c
yaml.add_constructor('!LhGeoInputContainerData', mapping('data'), Loader=yaml.FullLoader)
yaml.add_constructor('!LhCfPoseSample', mapping('sample'), Loader=yaml.FullLoader)
yaml.add_constructor('!LighthouseBsVectors', lambda l, n: l.construct_sequence(n, deep=True), Loader=yaml.FullLoader)
d = yaml.load(open(sys.argv[1]), Loader=yaml.FullLoader)
assert d['file_type_version'] == 1
data = d['data']
print(len(data.x_axis), len(data.xy_plane), len(data.xyz_space), len(data.verification))
print(sorted(data.origin.angles_calibrated.keys()))
print(float(data.xyz_space[1].angles_calibrated[11][3][1]).hex())
"#,
        &path,
    );
    let want = session.samples[4].angles[&11].0[3].vertical;
    assert_eq!(out, format!("1 1 2 0\n[0, 11]\n{}\n", hex(want)));
}

/// Python's `float.hex()` of a value.
fn hex(x: f64) -> String {
    if x == 0.0 {
        return if x.is_sign_negative() { "-0x0.0p+0".into() } else { "0x0.0p+0".into() };
    }
    let bits = x.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let mant = bits & ((1u64 << 52) - 1);
    let (lead, e) = if exp == 0 { (0, -1022) } else { (1, exp - 1023) };
    let m = format!("{mant:013x}");
    format!("{sign}0x{lead}.{m}p{}{e}", if e >= 0 { "+" } else { "" })
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("lhgeo-pyyaml-{}-{:?}", std::process::id(), std::thread::current().id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}
