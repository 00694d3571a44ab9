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

use crate::error::FormatError;
use crate::yaml::{self, Ev, Item, Keys, Kind, Node, Reader};
use lhgeo_geometry::ordered::CollectByInsert;
use lhgeo_geometry::{BsId, Calibration, CalibrationSweep, Pose, SystemConfig, SystemType};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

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

/// A string scalar's text, else a description of the value (for messages).
fn text_or_describe<'a>(r: &mut Reader<'a>, v: Item<'a>) -> Result<String, FormatError> {
    match v.as_str() {
        Some(s) => Ok(s.to_string()),
        None => r.describe(v),
    }
}

/// `geos`: null (none) or a mapping of base-station ids to `origin` + `rotation`.
fn read_geos<'a>(r: &mut Reader<'a>, v: Item<'a>) -> Result<BTreeMap<BsId, GeometryEntry>, FormatError> {
    let mut geos = BTreeMap::new();
    if v.is_null() {
        return Ok(geos);
    }
    if !v.is_map() {
        return Err(FormatError::invalid("geos", "a mapping", r.describe(v)?));
    }
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, &|| "geos".into())? {
        let kname = format!("geos.{}", yaml::key_name(&k));
        let id = yaml::bs_id(&k, &|| kname.clone())?;
        let m = r.next()?;
        if !m.is_map() {
            return Err(FormatError::invalid(&kname, "a mapping", r.describe(m)?));
        }
        let (fo, fr) = (format!("{kname}.origin"), format!("{kname}.rotation"));
        let (mut origin, mut rotation) = (None, None);
        let mut keys = Keys::default();
        while let Some(k) = r.key(&mut keys, &|| kname.clone())? {
            match k.as_str().unwrap_or("") {
                "origin" => {
                    origin = Some(r.value(|r, o| {
                        r.list_n::<f64, 3>(o, &|| fo.clone(), "a list of 3 numbers", |r, x, i| {
                            r.number(x, &|| format!("{fo}[{i}]"))
                        })
                    })?)
                }
                "rotation" => {
                    rotation = Some(r.value(|r, rows| {
                        r.list_n::<[f64; 3], 3>(rows, &|| fr.clone(), "3 rows of 3 numbers", |r, row, i| {
                            let frow = || format!("{fr}[{i}]");
                            r.list_n::<f64, 3>(row, &frow, "a row of 3 numbers", |r, x, j| {
                                r.number(x, &|| format!("{fr}[{i}][{j}]"))
                            })
                        })
                    })?)
                }
                _ => {
                    let x = r.next()?;
                    r.skip(&x)?;
                }
            }
        }
        let origin = origin.ok_or_else(|| FormatError::missing(&fo))??;
        let rotation = rotation.ok_or_else(|| FormatError::missing(&fr))??;
        let entry = GeometryEntry { origin, rotation };
        check_rotation(&entry.matrix(), &fr)?;
        geos.insert(id, entry);
    }
    Ok(geos)
}

/// `calibs`: null (none) or a mapping of base-station ids to `sweeps` + `uid`.
fn read_calibs<'a>(r: &mut Reader<'a>, v: Item<'a>) -> Result<BTreeMap<BsId, Calibration>, FormatError> {
    let mut calibs = BTreeMap::new();
    if v.is_null() {
        return Ok(calibs);
    }
    if !v.is_map() {
        return Err(FormatError::invalid("calibs", "a mapping", r.describe(v)?));
    }
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, &|| "calibs".into())? {
        let kname = format!("calibs.{}", yaml::key_name(&k));
        let id = yaml::bs_id(&k, &|| kname.clone())?;
        let m = r.next()?;
        if !m.is_map() {
            return Err(FormatError::invalid(&kname, "a mapping", r.describe(m)?));
        }
        let (fs, fu) = (format!("{kname}.sweeps"), format!("{kname}.uid"));
        let (mut sweeps, mut uid) = (None, None);
        let mut keys = Keys::default();
        while let Some(k) = r.key(&mut keys, &|| kname.clone())? {
            match k.as_str().unwrap_or("") {
                "sweeps" => {
                    sweeps = Some(r.value(|r, s| {
                        r.list_n::<CalibrationSweep, 2>(s, &|| fs.clone(), "a list of 2 sweeps", |r, sv, i| {
                            read_sweep(r, sv, &format!("{fs}[{i}]"))
                        })
                    })?)
                }
                "uid" => uid = Some(r.value(|r, u| r.uint(u, &|| fu.clone()))?),
                _ => {
                    let x = r.next()?;
                    r.skip(&x)?;
                }
            }
        }
        let sweeps = sweeps.ok_or_else(|| FormatError::missing(&fs))??;
        let uid = uid.ok_or_else(|| FormatError::missing(&fu))??;
        let uid =
            u32::try_from(uid).map_err(|_| FormatError::invalid(&fu, "a 32-bit unsigned integer", uid.to_string()))?;
        calibs.insert(id, Calibration { sweeps, uid });
    }
    Ok(calibs)
}

/// One sweep: a mapping with the 7 keys of [`SWEEP_KEYS`].
fn read_sweep<'a>(r: &mut Reader<'a>, sv: Item<'a>, fs: &str) -> Result<CalibrationSweep, FormatError> {
    if !sv.is_map() {
        return Err(FormatError::invalid(fs, "a mapping", r.describe(sv)?));
    }
    let mut vals: [Option<Result<f64, FormatError>>; 7] = Default::default();
    let mut keys = Keys::default();
    while let Some(k) = r.key(&mut keys, &|| fs.to_string())? {
        match SWEEP_KEYS.iter().position(|&s| Some(s) == k.as_str()) {
            Some(j) => vals[j] = Some(r.value(|r, x| r.number(x, &|| format!("{fs}.{}", SWEEP_KEYS[j])))?),
            None => {
                let x = r.next()?;
                r.skip(&x)?;
            }
        }
    }
    let mut out = [0.0; 7];
    for (j, v) in vals.into_iter().enumerate() {
        out[j] = v.ok_or_else(|| FormatError::missing(format!("{fs}.{}", SWEEP_KEYS[j])))??;
    }
    let [curve, gibmag, gibphase, ogeemag, ogeephase, phase, tilt] = out;
    Ok(CalibrationSweep { phase, tilt, curve, gibmag, gibphase, ogeemag, ogeephase })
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
        yaml::read(text, |r, top| {
            if !top.is_map() {
                return Err(FormatError::WrongFileType {
                    format: "system configuration",
                    field: "type",
                    expected: CONFIG_TYPE,
                    found: r.describe(top)?,
                    line: None,
                });
            }
            // Every top-level value is read in file order; problems are
            // reported in a fixed order (header first), as cflib checks.
            let mut keys = Keys::default();
            let (mut ty, mut version, mut system_type) = (None, None, None);
            let (mut geos, mut calibs) = (Ok(BTreeMap::new()), Ok(BTreeMap::new()));
            while let Some(k) = r.key(&mut keys, &|| "(top level)".into())? {
                match k.as_str().unwrap_or("") {
                    "type" => ty = Some(r.value(|r, v| text_or_describe(r, v))?),
                    "version" => {
                        version = Some(r.value(|r, v| match &v.ev {
                            Ev::Scalar { text, kind: Kind::Str | Kind::Int | Kind::Float(_) } => Ok(text.to_string()),
                            _ => r.describe(v),
                        })?)
                    }
                    "systemType" => system_type = Some(r.value(|r, v| r.uint(v, &|| "systemType".into()))?),
                    "geos" => geos = r.value(read_geos)?,
                    "calibs" => calibs = r.value(read_calibs)?,
                    _ => {
                        let v = r.next()?;
                        r.skip(&v)?;
                    }
                }
            }
            let wrong_type = |found: String| FormatError::WrongFileType {
                format: "system configuration",
                field: "type",
                expected: CONFIG_TYPE,
                found,
                line: None,
            };
            match ty {
                None => return Err(FormatError::missing("type")),
                Some(t) => {
                    let t = t?;
                    if t != CONFIG_TYPE {
                        return Err(wrong_type(t));
                    }
                }
            }
            let version = match version {
                None => return Err(FormatError::missing("version")),
                Some(v) => {
                    let s = v?;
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
            let system_type = match system_type {
                None => SystemType::Lh2,
                Some(v) => match v? {
                    1 => SystemType::Lh1,
                    2 => SystemType::Lh2,
                    n => return Err(FormatError::invalid("systemType", "1 (LH1) or 2 (LH2)", n.to_string())),
                },
            };
            Ok(SystemConfigFile { version, system_type, geos: geos?, calibs: calibs? })
        })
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
            geometries: self.geos.iter().map(|(&id, g)| (id, g.to_pose())).collect_by_insert(),
            calibrations: self.calibs.clone(),
        }
    }

    /// The file of a configuration, with the given version.
    pub fn from_system_config(config: &SystemConfig, version: ConfigVersion) -> Self {
        SystemConfigFile {
            version,
            system_type: config.system_type,
            geos: config.geometries.iter().map(|(&id, p)| (id, GeometryEntry::from_pose(p))).collect_by_insert(),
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
