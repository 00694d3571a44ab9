//! The JSON report of `solve` and `evaluate`; schema in `docs/report-schema.md`.

use std::collections::BTreeMap;

use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::diagnostics::{ErrorStats, Evaluation, Weakness};
use lhgeo_geometry::estimate::{RejectReason, Solution};
use lhgeo_geometry::refine::Termination;
use lhgeo_geometry::single::SingleBsGeometry;
use lhgeo_geometry::usable::{NotUsable, UsableLimits, Verdict};
use lhgeo_geometry::{BsId, Pose, SampleRole, Session, SystemType};
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct Report {
    pub schema: &'static str,
    pub schema_version: u32,
    pub command: &'static str,
    pub lhgeo_version: &'static str,
    pub input: InputInfo,
    /// Whether the refinement met a convergence test; `None` (null) when
    /// nothing was refined (`evaluate`, a one-station session).
    pub converged: Option<bool>,
    /// `solve`: the core's verdict (`verdict.usable`). `None` (null) for
    /// `evaluate`: it has no uncertainty to judge a geometry by, so it
    /// cannot say one is usable (`samples.used` says what it evaluated).
    pub usable: Option<bool>,
    /// `solve` only: why the result is (not) usable, as the core judges it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verdict: Option<VerdictReport>,
    /// `solve` only: the Lighthouse system written to the configuration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system: Option<SystemInfo>,
    /// `solve` of a one-station session: both candidate geometries.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub single_station: Option<SingleStation>,
    pub termination: String,
    pub timings_ms: Timings,
    pub samples: SampleCounts,
    pub base_stations: BTreeMap<String, BsReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
    pub residual_rms_rad: Option<f64>,
    /// `evaluate` only: median over the evaluated samples of each one's residual RMS.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sample_residual_median_rad: Option<f64>,
    pub crossing_beam_m: Option<Stats>,
    pub verification: Option<Verification>,
    /// `solve` only: which deck model the moving samples got, and why.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionInfo>,
    pub warnings: Vec<String>,
}

/// The usable verdict: `reasons` each carry the core's data (tagged by
/// `kind`) and the words the page shows too (`text`).
#[derive(Debug, Serialize)]
pub struct VerdictReport {
    pub usable: bool,
    pub limits: UsableLimits,
    pub reasons: Vec<ReasonReport>,
}

#[derive(Debug, Serialize)]
pub struct ReasonReport {
    #[serde(flatten)]
    pub reason: NotUsable,
    pub text: String,
}

impl VerdictReport {
    pub fn of(v: &Verdict) -> Self {
        VerdictReport {
            usable: v.is_usable(),
            limits: v.limits,
            reasons: v.reasons.iter().map(|r| ReasonReport { reason: r.clone(), text: r.to_string() }).collect(),
        }
    }
}

/// Which Lighthouse system the configuration is for, and where that came from.
#[derive(Debug, Serialize)]
pub struct SystemInfo {
    /// "LH1" or "LH2".
    pub system_type: &'static str,
    /// "session" (the stream log's header), "calib" (`--calib`'s
    /// `systemType`) or "default" (neither says: LH2, as cflib assumes).
    pub from: &'static str,
}

/// "LH1" / "LH2".
pub fn system_type_name(t: SystemType) -> &'static str {
    match t {
        SystemType::Lh1 => "LH1",
        SystemType::Lh2 => "LH2",
    }
}

/// A one-station session's candidates, the more plausible first.
#[derive(Debug, Serialize)]
pub struct SingleStation {
    pub base_station: BsId,
    pub candidates: Vec<Candidate>,
}

#[derive(Debug, Serialize)]
pub struct Candidate {
    pub origin: [f64; 3],
    pub rotation: [[f64; 3]; 3],
    /// Largest tilt of a reference deck from the floor under this candidate, degrees (≈ 0: right).
    pub floor_tilt_deg: f64,
    /// The configuration file it goes to (written only with `--force`).
    pub file: String,
}

/// The motion decision and the estimated speeds (`solve`).
#[derive(Debug, Serialize)]
pub struct MotionInfo {
    /// "moving" (pose + twist per sample) or "static".
    pub model: &'static str,
    /// "data" (the Δχ² test) or "option" (`--motion`).
    pub decided_by: &'static str,
    pub timed_samples: usize,
    pub samples_needing_motion: usize,
    pub median_delta_chi2: Option<f64>,
    pub moving_samples: usize,
    /// Median packet-time span of the moving samples, s.
    pub median_window_s: Option<f64>,
    /// Speed of the deck centre over the moving samples, m/s.
    pub speed_m_s: Option<Stats>,
    /// Per sample solved with the motion model or tested for it.
    pub samples: Vec<SampleMotion>,
}

#[derive(Debug, Serialize)]
pub struct SampleMotion {
    pub index: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delta_chi2: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub needs_motion: Option<bool>,
}

fn motion_info(sol: &Solution) -> MotionInfo {
    let m = &sol.motion;
    let speeds: Vec<f64> = sol.diagnostics.samples.iter().filter_map(|s| s.speed_m_s).collect();
    MotionInfo {
        model: if m.moving && m.moving_samples > 0 { "moving" } else { "static" },
        decided_by: if m.from_data { "data" } else { "option" },
        timed_samples: m.timed_samples,
        samples_needing_motion: m.samples_needing_motion,
        median_delta_chi2: m.median_delta_chi2,
        moving_samples: m.moving_samples,
        median_window_s: m.median_window_s,
        speed_m_s: stats(&ErrorStats::of(&speeds)),
        samples: sol
            .diagnostics
            .samples
            .iter()
            .filter(|s| s.speed_m_s.is_some() || s.motion_delta_chi2.is_some())
            .map(|s| SampleMotion {
                index: s.session_index,
                speed_m_s: s.speed_m_s,
                delta_chi2: s.motion_delta_chi2,
                needs_motion: s.motion_needed,
            })
            .collect(),
    }
}

#[derive(Debug, Serialize)]
pub struct InputInfo {
    pub session: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub config: Option<String>,
    pub kind: String,
    pub samples: usize,
    pub base_stations: Vec<BsId>,
}

/// Wall-clock milliseconds of a command: reading the input, and the work after it.
#[derive(Clone, Copy, Debug)]
pub struct Millis {
    pub parse: f64,
    pub total: f64,
}

#[derive(Debug, Default, Serialize)]
pub struct Timings {
    pub total: f64,
    pub parse: f64,
    pub stages: BTreeMap<String, f64>,
}

#[derive(Debug, Default, Serialize)]
pub struct SampleCounts {
    pub total: usize,
    pub used: usize,
    pub verification: usize,
    pub rejected: Vec<Rejected>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rejected_observations: Option<usize>,
}

#[derive(Debug, Serialize)]
pub struct Rejected {
    pub index: usize,
    pub role: &'static str,
    pub reason: String,
}

#[derive(Debug, Serialize)]
pub struct BsReport {
    pub origin: [f64; 3],
    pub rotation: [[f64; 3]; 3],
    pub samples: usize,
    pub links: BTreeMap<String, usize>,
    pub residual_rms_rad: Option<f64>,
    pub position_sigma_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotation_sigma_rad: Option<f64>,
    /// σ along the principal axes of the position covariance, m, largest first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_sigma_axes_m: Option<[f64; 3]>,
    /// Angle of the largest axis from the station's line of sight to its samples, degrees.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_major_axis_to_line_of_sight_deg: Option<f64>,
    pub weak: Vec<String>,
}

#[derive(Debug, Serialize)]
pub struct Refinement {
    pub iterations: usize,
    pub rounds: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub residuals: usize,
    pub parameters: usize,
    pub sigma_rad: f64,
    pub scale: f64,
}

#[derive(Debug, Serialize)]
pub struct Stats {
    pub mean: f64,
    pub max: f64,
    pub std: f64,
    pub count: usize,
}

#[derive(Debug, Serialize)]
pub struct Verification {
    pub samples: usize,
    pub crossing_beam_m: Option<Stats>,
    pub residual_rms_rad: Option<f64>,
}

fn stats(s: &Option<ErrorStats>) -> Option<Stats> {
    s.as_ref().map(|e| Stats { mean: e.mean, max: e.max, std: e.std, count: e.count })
}

pub fn role_name(r: SampleRole) -> &'static str {
    match r {
        SampleRole::Origin => "origin",
        SampleRole::XAxis => "x-axis",
        SampleRole::XyPlane => "xy-plane",
        SampleRole::Space => "space",
        SampleRole::Verification => "verification",
    }
}

fn pose_parts(p: &Pose) -> ([f64; 3], [[f64; 3]; 3]) {
    let e = lhgeo_formats::GeometryEntry::from_pose(p);
    (e.origin, e.rotation)
}

/// How the refinement ended, in the words the page shows too.
pub fn termination_text(t: Option<Termination>) -> String {
    t.map_or_else(|| "not run".into(), |t| t.to_string())
}

/// Why a sample was not used, in the words the page shows too.
pub fn reject_text(r: &RejectReason) -> String {
    r.to_string()
}

fn weak_text(w: &Weakness) -> String {
    w.to_string()
}

fn base_station_ids(session: &Session) -> Vec<BsId> {
    let mut ids: Vec<BsId> = session.samples.iter().flat_map(|s| s.angles.keys().copied()).collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

fn ms(s: Option<f64>) -> Option<f64> {
    s.map(|x| x * 1000.0)
}

/// The version of the report schema (docs/report-schema.md).
pub const SCHEMA_VERSION: u32 = 3;
/// The report's `schema`.
const SCHEMA: &str = "lhgeo-report";

impl Report {
    /// A report of `command` on `input` that states nothing yet: each
    /// command fills in what it found.
    fn new(command: &'static str, input: InputInfo) -> Report {
        Report {
            schema: SCHEMA,
            schema_version: SCHEMA_VERSION,
            command,
            lhgeo_version: env!("CARGO_PKG_VERSION"),
            input,
            converged: None,
            usable: None,
            verdict: None,
            system: None,
            single_station: None,
            termination: String::new(),
            timings_ms: Timings::default(),
            samples: SampleCounts::default(),
            base_stations: BTreeMap::new(),
            refinement: None,
            residual_rms_rad: None,
            sample_residual_median_rad: None,
            crossing_beam_m: None,
            verification: None,
            motion: None,
            warnings: Vec::new(),
        }
    }
}

/// What a report says about its input files.
fn input_info(session: &Session, session_path: &str, config_path: Option<&str>, kind: &str) -> InputInfo {
    InputInfo {
        session: session_path.to_string(),
        config: config_path.map(str::to_string),
        kind: kind.to_string(),
        samples: session.samples.len(),
        base_stations: base_station_ids(session),
    }
}

/// Report of `solve`.
pub fn of_solution(
    session: &Session,
    session_path: &str,
    kind: &str,
    sol: &Solution,
    verdict: &Verdict,
    system: SystemInfo,
    millis: Millis,
) -> Report {
    let term = sol.termination();
    let d = &sol.diagnostics;
    let mut warnings = Vec::new();
    let base_stations = sol
        .world_from_bs
        .iter()
        .map(|(id, p)| {
            let (origin, rotation) = pose_parts(p);
            let bd = d.base_stations.get(id);
            let weak: Vec<String> = bd.map(|b| b.weak.iter().map(weak_text).collect()).unwrap_or_default();
            for w in &weak {
                warnings.push(format!("{}: {w}", station_label(*id)));
            }
            (
                id.to_string(),
                BsReport {
                    origin,
                    rotation,
                    samples: bd.map_or(0, |b| b.sample_count),
                    links: bd.map(|b| b.links.iter().map(|(k, v)| (k.to_string(), *v)).collect()).unwrap_or_default(),
                    residual_rms_rad: bd.map(|b| b.residual_rms_rad),
                    position_sigma_m: bd.and_then(|b| b.position_sigma_m),
                    rotation_sigma_rad: bd.and_then(|b| b.rotation_sigma_rad),
                    position_sigma_axes_m: bd.and_then(|b| b.position_uncertainty).map(|u| u.sigmas_m),
                    position_major_axis_to_line_of_sight_deg: bd
                        .and_then(|b| b.position_uncertainty?.major_axis_to_line_of_sight_rad)
                        .map(f64::to_degrees),
                    weak,
                },
            )
        })
        .collect();
    for b in &sol.unestimated_base_stations {
        warnings.push(format!("{} is seen but could not be estimated (no link to the others)", station_label(*b)));
    }
    let stages = [
        ("initial", sol.timings.initial_s),
        ("refine", sol.timings.refine_s),
        ("align", sol.timings.align_s),
        ("diagnostics", sol.timings.diagnostics_s),
    ]
    .into_iter()
    .filter_map(|(k, v)| ms(v).map(|v| (k.to_string(), v)))
    .collect();
    let verification_count = session.samples.iter().filter(|s| s.role == SampleRole::Verification).count();
    Report {
        converged: Some(term.is_some_and(|t| t.is_converged())),
        usable: Some(verdict.is_usable()),
        verdict: Some(VerdictReport::of(verdict)),
        system: Some(system),
        termination: termination_text(term),
        timings_ms: Timings { total: millis.total, parse: millis.parse, stages },
        samples: SampleCounts {
            total: session.samples.len(),
            used: sol.world_from_cf.len(),
            verification: verification_count,
            rejected: sol
                .rejected_samples
                .iter()
                .map(|r| Rejected {
                    index: r.session_index,
                    role: session.samples.get(r.session_index).map_or("?", |s| role_name(s.role)),
                    reason: reject_text(&r.reason),
                })
                .collect(),
            rejected_observations: Some(sol.rejected_observations.len()),
        },
        base_stations,
        refinement: Some(Refinement {
            iterations: sol.refine.iterations,
            rounds: sol.rounds,
            initial_cost: sol.refine.initial_cost,
            final_cost: sol.refine.final_cost,
            residuals: sol.refine.residual_count,
            parameters: sol.refine.parameter_count,
            sigma_rad: d.sigma_rad,
            scale: sol.alignment.scale,
        }),
        residual_rms_rad: Some(d.residual_rms_rad),
        crossing_beam_m: stats(&d.crossing_beam),
        verification: (!d.verification.is_empty()).then(|| Verification {
            samples: d.verification.len(),
            crossing_beam_m: stats(&d.verification_crossing_beam),
            residual_rms_rad: d.verification_residual_rms_rad,
        }),
        motion: Some(motion_info(sol)),
        warnings,
        ..Report::new("solve", input_info(session, session_path, None, kind))
    }
}

/// Report of `evaluate`.
pub fn of_evaluation(
    session: &Session,
    session_path: &str,
    config_path: &str,
    kind: &str,
    geometry: &BTreeMap<BsId, Pose>,
    ev: &Evaluation,
    millis: Millis,
) -> Report {
    let mut links: BTreeMap<BsId, BTreeMap<BsId, usize>> = BTreeMap::new();
    let mut rejected = Vec::new();
    let mut used = 0;
    let mut unknown: Vec<BsId> = Vec::new();
    for e in &ev.samples {
        unknown.extend(&e.unknown_base_stations);
        if e.world_from_cf.is_none() {
            rejected.push(Rejected {
                index: e.session_index,
                role: role_name(e.role),
                reason: format!("sees {} base station(s) of the configuration, needs 2", e.base_stations.len()),
            });
            continue;
        }
        used += 1;
        for a in &e.base_stations {
            for b in &e.base_stations {
                if a != b {
                    *links.entry(*a).or_default().entry(*b).or_default() += 1;
                }
            }
        }
    }
    unknown.sort_unstable();
    unknown.dedup();
    let mut warnings: Vec<String> = unknown
        .iter()
        .map(|b| format!("{} is in the session but not in the configuration (ignored)", station_label(*b)))
        .collect();
    let base_stations = geometry
        .iter()
        .map(|(id, p)| {
            let (origin, rotation) = pose_parts(p);
            let be = ev.base_stations.get(id);
            if be.is_none() {
                warnings
                    .push(format!("{} of the configuration is not seen by any evaluated sample", station_label(*id)));
            }
            (
                id.to_string(),
                BsReport {
                    origin,
                    rotation,
                    samples: be.map_or(0, |b| b.sample_count),
                    links: links
                        .get(id)
                        .map(|l| l.iter().map(|(k, v)| (k.to_string(), *v)).collect())
                        .unwrap_or_default(),
                    residual_rms_rad: be.map(|b| b.residual_rms_rad),
                    position_sigma_m: None,
                    position_sigma_axes_m: None,
                    position_major_axis_to_line_of_sight_deg: None,
                    rotation_sigma_rad: None,
                    weak: Vec::new(),
                },
            )
        })
        .collect();
    let ver: Vec<&lhgeo_geometry::diagnostics::SampleEvaluation> =
        ev.samples.iter().filter(|e| e.role == SampleRole::Verification && e.world_from_cf.is_some()).collect();
    let ver_cb: Vec<f64> = ver.iter().filter_map(|e| e.crossing_beam_error_m).collect();
    let ver_rms: Vec<f64> = ver.iter().filter_map(|e| e.residual_rms_rad).collect();
    Report {
        termination: "evaluation only (no refinement)".into(),
        timings_ms: Timings { total: millis.total, parse: millis.parse, stages: BTreeMap::new() },
        samples: SampleCounts {
            total: session.samples.len(),
            used,
            verification: session.samples.iter().filter(|s| s.role == SampleRole::Verification).count(),
            rejected,
            rejected_observations: None,
        },
        base_stations,
        residual_rms_rad: ev.residual_rms_rad,
        sample_residual_median_rad: median(ev.samples.iter().filter_map(|e| e.residual_rms_rad).collect()),
        crossing_beam_m: stats(&ev.crossing_beam),
        verification: (!ver.is_empty()).then(|| Verification {
            samples: ver.len(),
            crossing_beam_m: stats(&ErrorStats::of(&ver_cb)),
            residual_rms_rad: (!ver_rms.is_empty())
                .then(|| (ver_rms.iter().map(|r| r * r).sum::<f64>() / ver_rms.len() as f64).sqrt()),
        }),
        warnings,
        ..Report::new("evaluate", input_info(session, session_path, Some(config_path), kind))
    }
}

/// Report of `solve` on a one-station session: no refinement, the
/// candidates (each with the file it goes to) and the verdict.
pub fn of_single_station(
    session: &Session,
    session_path: &str,
    kind: &str,
    geos: &[(SingleBsGeometry, String)],
    verdict: &Verdict,
    system: SystemInfo,
    millis: Millis,
) -> Report {
    let candidates: Vec<Candidate> = geos
        .iter()
        .map(|(g, f)| {
            let (origin, rotation) = pose_parts(&g.world_from_bs);
            Candidate { origin, rotation, floor_tilt_deg: g.floor_tilt_rad.to_degrees(), file: f.clone() }
        })
        .collect();
    let base_stations = geos
        .first()
        .map(|(g, _)| {
            let (origin, rotation) = pose_parts(&g.world_from_bs);
            let samples = session.samples.iter().filter(|s| s.angles.contains_key(&g.bs)).count();
            (
                g.bs.to_string(),
                BsReport {
                    origin,
                    rotation,
                    samples,
                    links: BTreeMap::new(),
                    residual_rms_rad: None,
                    position_sigma_m: None,
                    rotation_sigma_rad: None,
                    position_sigma_axes_m: None,
                    position_major_axis_to_line_of_sight_deg: None,
                    weak: Vec::new(),
                },
            )
        })
        .into_iter()
        .collect();
    Report {
        usable: Some(verdict.is_usable()),
        verdict: Some(VerdictReport::of(verdict)),
        system: Some(system),
        single_station: geos.first().map(|(g, _)| SingleStation { base_station: g.bs, candidates }),
        termination: "not run (one base station: candidates from the reference samples)".into(),
        timings_ms: Timings { total: millis.total, parse: millis.parse, stages: BTreeMap::new() },
        samples: SampleCounts {
            total: session.samples.len(),
            // the reference samples: space samples add nothing with one station
            used: session
                .samples
                .iter()
                .filter(|s| matches!(s.role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane))
                .count(),
            verification: session.samples.iter().filter(|s| s.role == SampleRole::Verification).count(),
            rejected: Vec::new(),
            rejected_observations: None,
        },
        base_stations,
        ..Report::new("solve", input_info(session, session_path, None, kind))
    }
}

/// The report of a `command` on `session_path` that failed on its input
/// (exit status 2) with `error`: it says why, and that there is nothing to
/// fly with, in place of a report an earlier run left at the same path.
/// The header of [`Report`], the input file, `usable: false` and `error`.
pub fn of_failure(command: &'static str, session_path: &str, error: String) -> serde_json::Value {
    serde_json::json!({
        "schema": SCHEMA,
        "schema_version": SCHEMA_VERSION,
        "command": command,
        "lhgeo_version": env!("CARGO_PKG_VERSION"),
        "input": { "session": session_path },
        "usable": false,
        "error": error,
    })
}

/// The median, None of nothing.
fn median(mut v: Vec<f64>) -> Option<f64> {
    (!v.is_empty()).then(|| lhgeo_formats::grouping::median(&mut v))
}
