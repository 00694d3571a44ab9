//! `lhgeo import-usd`: Crazyflie µSD-card event logs (`lhAngle` events,
//! lhgeo_formats::usd_log) into a session, one role per log as
//! `import-raw` takes raw LH2 recordings.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use lhgeo_formats::usd_log::{import_usd_stream_log, UsdAngleSource, UsdInput};
use lhgeo_formats::GroupingOptions;
use lhgeo_geometry::{SampleRole, SystemType};

use crate::commands::read_config;
use crate::output::{check_output_dir, write_atomic, Progress};
use crate::{report, CliError, SystemArg};

/// The logs of one run, by role.
pub struct UsdFiles<'a> {
    pub origin: Option<&'a Path>,
    pub x_axis: &'a [PathBuf],
    pub xy_plane: &'a [PathBuf],
    pub space: &'a [PathBuf],
    pub verification: &'a [PathBuf],
}

pub fn import_usd(
    files: &UsdFiles<'_>,
    system: Option<SystemArg>,
    calib: Option<&Path>,
    out: &Path,
    opts: &GroupingOptions,
    progress: &Progress,
) -> Result<ExitCode, CliError> {
    check_output_dir(out)?;
    let mut roles: Vec<(&Path, SampleRole)> = files.origin.iter().map(|p| (*p, SampleRole::Origin)).collect();
    for (list, role) in [
        (files.x_axis, SampleRole::XAxis),
        (files.xy_plane, SampleRole::XyPlane),
        (files.space, SampleRole::Space),
        (files.verification, SampleRole::Verification),
    ] {
        roles.extend(list.iter().map(|p| (p.as_path(), role)));
    }
    if roles.is_empty() {
        return Err(CliError::Usage("import-usd needs at least one log (--space, --origin, …)".into()));
    }
    let given = system.map(|s| match s {
        SystemArg::Lh1 => SystemType::Lh1,
        SystemArg::Lh2 => SystemType::Lh2,
    });
    // a system config says which system it calibrates, and holds the LH2
    // calibrations the raw angles are calibrated again with
    let config = calib.map(|p| read_config(p).map(|c| (p, c))).transpose()?;
    let system = match (given, &config) {
        (Some(g), Some((p, c))) if g != c.system_type => {
            return Err(CliError::Usage(format!(
                "--system says {}, but {} is a {} configuration (systemType)",
                report::system_type_name(g),
                p.display(),
                report::system_type_name(c.system_type)
            )))
        }
        (Some(g), _) => Some(g),
        (None, Some((_, c))) => Some(c.system_type),
        (None, None) => None,
    };
    let source = match &config {
        Some((_, c)) if !c.calibs.is_empty() => UsdAngleSource::Recalibrate(c.calibs.clone()),
        _ => UsdAngleSource::Firmware,
    };
    let mut bytes = Vec::new();
    for (p, _) in &roles {
        bytes.push(std::fs::read(p).map_err(|source| CliError::Io { path: p.to_path_buf(), source })?);
    }
    let names: Vec<String> = roles.iter().map(|(p, _)| p.display().to_string()).collect();
    let inputs: Vec<UsdInput> = roles
        .iter()
        .zip(&bytes)
        .zip(&names)
        .map(|(((_, role), bytes), name)| UsdInput { name, bytes, role: *role })
        .collect();
    let (result, _) =
        progress.step("importing µSD-card logs", true, || import_usd_stream_log(&inputs, system, &source));
    let (log, reports) = result.map_err(|e| CliError::Format {
        path: e.input.map_or_else(|| out.to_path_buf(), |i| roles[i].0.to_path_buf()),
        source: e.error,
    })?;
    for r in &reports {
        progress.note(format!(
            "{}: {} lhAngle events → {} angle sets of stations {:?} ({} incomplete and {} repeated sets left out)",
            r.name, r.events, r.packets, r.stations, r.incomplete, r.repeated
        ));
    }
    let system = log.header.system_type.unwrap_or_default();
    for r in reports.iter().filter(|r| r.inferred.is_some_and(|t| t != system)) {
        progress.note(format!(
            "warning: {}: its stations' rotation period is that of {}, not {}",
            r.name,
            report::system_type_name(r.inferred.unwrap_or_default()),
            report::system_type_name(system)
        ));
    }
    let from = if given.is_some() {
        "--system"
    } else if config.is_some() {
        "--calib"
    } else {
        "the logs' timing"
    };
    let angles = match source {
        UsdAngleSource::Recalibrate(_) if system == SystemType::Lh2 => "raw angles calibrated with --calib",
        _ => "the firmware's corrected angles",
    };
    progress.note(format!("system {} (from {from}), {angles}", report::system_type_name(system)));
    let is_jsonl = out.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("jsonl"));
    // a cflib session keeps no packet times (the static model), so its
    // samples get the static model's window unless one is given (as import-raw)
    let opts = if is_jsonl { opts.clone() } else { GroupingOptions { auto_window: false, ..opts.clone() } };
    let (session, _) = log.to_session(&opts);
    if !is_jsonl && system != SystemType::Lh2 {
        progress.note(format!(
            "warning: cflib's session YAML has no system type, so `solve` of {} assumes LH2 unless --calib says otherwise",
            out.display()
        ));
    }
    let text = if is_jsonl {
        log.to_jsonl()
    } else {
        lhgeo_formats::write_session_yaml(&session)
            .map_err(|source| CliError::Format { path: out.to_path_buf(), source })?
    };
    write_atomic(out, &text)?;
    progress.note(format!(
        "{} packets, {} samples as grouped now → {}",
        log.packets().len(),
        session.samples.len(),
        out.display()
    ));
    Ok(ExitCode::SUCCESS)
}
