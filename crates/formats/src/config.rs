//! cflib / cfcli **system configuration** YAML (`type: lighthouse_system_configuration`),
//! spec solver.md §8.1.
//!
//! ```yaml
//! calibs:
//!   0:
//!     sweeps:
//!     - curve: 0.052
//!       gibmag: -0.0039
//!       ...            # the 7 keys, sorted
//!     - curve: ...
//!     uid: 305419896
//! geos:
//!   0:
//!     origin:
//!     - 2.0
//!     ...
//!     rotation:        # rows of R = world_from_bs rotation
//!     - - 0.7071
//!       - 0.7071
//!       - 0.0
//!     ...
//! systemType: 2
//! type: lighthouse_system_configuration
//! version: '1'
//! ```
//!
//! * Reading accepts `version` `'1'` (cflib) and `'2'` (cfcli), as string or
//!   integer; `systemType` 1 or 2, default 2; missing `geos` / `calibs` are
//!   empty; base-station ids must be integers 0..=15.
//! * Empty `geos` / `calibs` are not written (cflib reads them as empty).
//! * [`SystemConfigFile`] keeps the numbers exactly as read, so
//!   text → file → text reproduces every number bit for bit. Writing uses
//!   PyYAML's layout (block style, keys sorted, `version` quoted, floats as
//!   Python's shortest `repr`), which cflib's `yaml.safe_load` reads unchanged.
//! * Rotations: a matrix whose largest |RᵀR − I| entry exceeds
//!   [`ROTATION_TOLERANCE`] or whose determinant is not positive is rejected
//!   ([`FormatError::NotARotation`]); anything closer is replaced by the
//!   nearest rotation (SVD, `U·Vᵀ`) when converted to a [`SystemConfig`].
//!   Since [`Pose`] stores a unit quaternion, `SystemConfig` → text → `SystemConfig`
//!   reproduces rotations to ~1e-16, not bit for bit; origins are exact.

use std::collections::BTreeMap;

use lhgeo_geometry::{BsId, Calibration, CalibrationSweep, Pose, SystemConfig, SystemType};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};
use serde_yaml_ng::Value;

use crate::error::FormatError;
use crate::yaml::{self, Node};

/// The value of the `type` key.
pub const CONFIG_TYPE: &str = "lighthouse_system_configuration";

/// Largest entry of |RᵀR − I| accepted for a rotation read from a file (the
/// 4-decimal rotations in cflib's docs are ~1e-4 off).
pub const ROTATION_TOLERANCE: f64 = 1e-2;

/// File-format version of a system-config file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ConfigVersion {
    /// `version: '1'`, what cflib writes and the only one cflib reads.
    #[default]
    V1,
    /// `version: '2'`, cfcli's default (same layout).
    V2,
}

impl ConfigVersion {
    fn as_str(self) -> &'static str {
        match self {
            ConfigVersion::V1 => "1",
            ConfigVersion::V2 => "2",
        }
    }
}

/// One `geos` entry exactly as in the file: `origin` and the rows of the rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometryEntry {
    /// Base-station position in the world frame, m.
    pub origin: [f64; 3],
    /// Rows of the `world_from_bs` rotation matrix.
    pub rotation: [[f64; 3]; 3],
}

impl GeometryEntry {
    /// The entry of a pose (rotation matrix rows from the quaternion).
    pub fn from_pose(world_from_bs: &Pose) -> Self {
        let m = world_from_bs.rotation.to_rotation_matrix().into_inner();
        let t = world_from_bs.translation.vector;
        GeometryEntry { origin: [t.x, t.y, t.z], rotation: [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]) }
    }

    /// The pose, with the rotation replaced by the nearest proper rotation.
    pub fn to_pose(&self) -> Pose {
        let r = nearest_rotation(&self.matrix());
        Pose::from_parts(
            Translation3::new(self.origin[0], self.origin[1], self.origin[2]),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    fn matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|r, c| self.rotation[r][c])
    }
}

/// Nearest proper rotation (Frobenius norm) of a 3×3 matrix with positive determinant.
fn nearest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let mut r = u * v_t;
            if r.determinant() < 0.0 {
                let mut u = u;
                u.column_mut(2).neg_mut();
                r = u * v_t;
            }
            Rotation3::from_matrix_unchecked(r)
        }
        _ => Rotation3::from_matrix(m),
    }
}

/// Check a rotation read from a file; see the module docs.
fn check_rotation(m: &Matrix3<f64>, field: &str) -> Result<(), FormatError> {
    let err = (m.transpose() * m - Matrix3::identity()).abs().max();
    let det = m.determinant();
    // Written so that NaN fails too.
    let ok = err <= ROTATION_TOLERANCE && det > 0.0;
    if !ok {
        return Err(FormatError::NotARotation {
            field: field.to_string(),
            orthogonality_error: err,
            determinant: det,
            tolerance: ROTATION_TOLERANCE,
        });
    }
    Ok(())
}

/// A system-config file with its numbers exactly as read or to be written.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SystemConfigFile {
    /// File-format version.
    pub version: ConfigVersion,
    /// `systemType`.
    pub system_type: SystemType,
    /// `geos`, by base-station id.
    pub geos: BTreeMap<BsId, GeometryEntry>,
    /// `calibs`, by base-station id.
    pub calibs: BTreeMap<BsId, Calibration>,
}

const SWEEP_KEYS: [&str; 7] = ["curve", "gibmag", "gibphase", "ogeemag", "ogeephase", "phase", "tilt"];

impl SystemConfigFile {
    /// Parse a system-config YAML text.
    pub fn parse(text: &str) -> Result<Self, FormatError> {
        let doc = yaml::parse(text)?;
        let top = match yaml::untag(&doc) {
            Value::Mapping(m) => m,
            other => {
                return Err(FormatError::WrongFileType {
                    format: "system configuration",
                    field: "type",
                    expected: CONFIG_TYPE,
                    found: yaml::describe(other),
                    line: None,
                })
            }
        };
        match yaml::get(top, "type").map(yaml::untag) {
            Some(Value::String(s)) if s == CONFIG_TYPE => {}
            Some(other) => {
                return Err(FormatError::WrongFileType {
                    format: "system configuration",
                    field: "type",
                    expected: CONFIG_TYPE,
                    found: match other {
                        Value::String(s) => s.clone(),
                        v => yaml::describe(v),
                    },
                    line: None,
                })
            }
            None => return Err(FormatError::missing("type")),
        }
        let version = match yaml::get(top, "version").map(yaml::untag) {
            None => return Err(FormatError::missing("version")),
            Some(v) => {
                let s = match v {
                    Value::String(s) => s.clone(),
                    Value::Number(n) => n.to_string(),
                    other => yaml::describe(other),
                };
                match s.as_str() {
                    "1" => ConfigVersion::V1,
                    "2" => ConfigVersion::V2,
                    _ => {
                        return Err(FormatError::UnsupportedVersion {
                            format: "system configuration",
                            found: s,
                            supported: "'1', '2'",
                            line: None,
                        })
                    }
                }
            }
        };
        let system_type = match yaml::get(top, "systemType") {
            None => SystemType::Lh2,
            Some(v) => match yaml::as_u64(v, "systemType")? {
                1 => SystemType::Lh1,
                2 => SystemType::Lh2,
                n => return Err(FormatError::invalid("systemType", "1 (LH1) or 2 (LH2)", n.to_string())),
            },
        };

        let mut geos = BTreeMap::new();
        if let Some(g) = yaml::get(top, "geos").filter(|v| !v.is_null()) {
            for (k, v) in yaml::as_map(g, "geos")? {
                let kname = format!("geos.{}", yaml::key_name(k));
                let id = yaml::as_bs_id(k, &kname)?;
                let m = yaml::as_map(v, &kname)?;
                let f = format!("{kname}.origin");
                let o = yaml::as_seq_n(
                    yaml::get(m, "origin").ok_or_else(|| FormatError::missing(&f))?,
                    3,
                    &f,
                    "a list of 3 numbers",
                )?;
                let mut origin = [0.0; 3];
                for (i, x) in o.iter().enumerate() {
                    origin[i] = yaml::as_f64(x, &format!("{f}[{i}]"))?;
                }
                let f = format!("{kname}.rotation");
                let rows = yaml::as_seq_n(
                    yaml::get(m, "rotation").ok_or_else(|| FormatError::missing(&f))?,
                    3,
                    &f,
                    "3 rows of 3 numbers",
                )?;
                let mut rotation = [[0.0; 3]; 3];
                for (r, row) in rows.iter().enumerate() {
                    let fr = format!("{f}[{r}]");
                    let row = yaml::as_seq_n(row, 3, &fr, "a row of 3 numbers")?;
                    for (c, x) in row.iter().enumerate() {
                        rotation[r][c] = yaml::as_f64(x, &format!("{fr}[{c}]"))?;
                    }
                }
                let entry = GeometryEntry { origin, rotation };
                check_rotation(&entry.matrix(), &f)?;
                geos.insert(id, entry);
            }
        }

        let mut calibs = BTreeMap::new();
        if let Some(c) = yaml::get(top, "calibs").filter(|v| !v.is_null()) {
            for (k, v) in yaml::as_map(c, "calibs")? {
                let kname = format!("calibs.{}", yaml::key_name(k));
                let id = yaml::as_bs_id(k, &kname)?;
                let m = yaml::as_map(v, &kname)?;
                let f = format!("{kname}.sweeps");
                let sweeps_v = yaml::as_seq_n(
                    yaml::get(m, "sweeps").ok_or_else(|| FormatError::missing(&f))?,
                    2,
                    &f,
                    "a list of 2 sweeps",
                )?;
                let mut sweeps = [CalibrationSweep::default(); 2];
                for (i, sv) in sweeps_v.iter().enumerate() {
                    let fs = format!("{f}[{i}]");
                    let sm = yaml::as_map(sv, &fs)?;
                    let mut vals = [0.0; 7];
                    for (j, key) in SWEEP_KEYS.iter().enumerate() {
                        let fk = format!("{fs}.{key}");
                        vals[j] = yaml::as_f64(yaml::get(sm, key).ok_or_else(|| FormatError::missing(&fk))?, &fk)?;
                    }
                    let [curve, gibmag, gibphase, ogeemag, ogeephase, phase, tilt] = vals;
                    sweeps[i] = CalibrationSweep { phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase };
                }
                let fu = format!("{kname}.uid");
                let uid = yaml::as_u64(yaml::get(m, "uid").ok_or_else(|| FormatError::missing(&fu))?, &fu)?;
                let uid = u32::try_from(uid)
                    .map_err(|_| FormatError::invalid(&fu, "a 32-bit unsigned integer", uid.to_string()))?;
                calibs.insert(id, Calibration { sweeps, uid });
            }
        }
        Ok(SystemConfigFile { version, system_type, geos, calibs })
    }

    /// The YAML text, in PyYAML's layout (see the module docs).
    pub fn to_yaml(&self) -> String {
        let calibs = self
            .calibs
            .iter()
            .map(|(id, c)| {
                let sweeps = c
                    .sweeps
                    .iter()
                    .map(|s| {
                        let vals = [s.curve, s.gibmag, s.gibphase, s.ogeemag, s.ogeephase, s.phase, s.tilt];
                        Node::Map(SWEEP_KEYS.iter().zip(vals).map(|(k, v)| (k.to_string(), Node::float(v))).collect())
                    })
                    .collect();
                (
                    id.to_string(),
                    Node::Map(vec![
                        ("sweeps".into(), Node::Seq(sweeps)),
                        ("uid".into(), Node::Scalar(c.uid.to_string())),
                    ]),
                )
            })
            .collect();
        let geos = self
            .geos
            .iter()
            .map(|(id, g)| {
                (
                    id.to_string(),
                    Node::Map(vec![
                        ("origin".into(), Node::floats(&g.origin)),
                        ("rotation".into(), Node::Seq(g.rotation.iter().map(|r| Node::floats(r)).collect())),
                    ]),
                )
            })
            .collect();
        let system_type = match self.system_type {
            SystemType::Lh1 => "1",
            SystemType::Lh2 => "2",
        };
        // Empty sections are left out (as in cflib's calibration-only files);
        // cflib reads a missing section as empty.
        let mut doc = Vec::new();
        if !self.calibs.is_empty() {
            doc.push(("calibs".to_string(), Node::Map(calibs)));
        }
        if !self.geos.is_empty() {
            doc.push(("geos".to_string(), Node::Map(geos)));
        }
        doc.push(("systemType".into(), Node::Scalar(system_type.into())));
        doc.push(("type".into(), Node::Scalar(CONFIG_TYPE.into())));
        doc.push(("version".into(), Node::Scalar(format!("'{}'", self.version.as_str()))));
        yaml::emit(&doc)
    }

    /// The configuration as shared types (rotations orthonormalised).
    pub fn to_system_config(&self) -> SystemConfig {
        SystemConfig {
            system_type: self.system_type,
            geometries: self.geos.iter().map(|(&id, g)| (id, g.to_pose())).collect(),
            calibrations: self.calibs.clone(),
        }
    }

    /// The file of a configuration, with the given version.
    pub fn from_system_config(config: &SystemConfig, version: ConfigVersion) -> Self {
        SystemConfigFile {
            version,
            system_type: config.system_type,
            geos: config.geometries.iter().map(|(&id, p)| (id, GeometryEntry::from_pose(p))).collect(),
            calibs: config.calibrations.clone(),
        }
    }
}

/// Parse a system-config YAML into the shared type (see [`SystemConfigFile::parse`]).
pub fn parse_system_config(text: &str) -> Result<SystemConfig, FormatError> {
    Ok(SystemConfigFile::parse(text)?.to_system_config())
}

/// Write a configuration as cflib does (`version: '1'`).
pub fn write_system_config(config: &SystemConfig) -> String {
    SystemConfigFile::from_system_config(config, ConfigVersion::V1).to_yaml()
}
