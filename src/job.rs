//! A solve as a resumable state machine.
//!
//! The worker calls [`Job::step`] repeatedly, yielding to its event loop
//! between slices, so `Cancel` messages are seen while a solve runs and every
//! step reports [`Progress`]. Portable: runs (and is tested) natively too.
//!
//! Steps: read the file (cflib session YAML, lhgeo stream log, or a system
//! config, which is shown without solving) → the geometry crate's stepwise
//! [`Estimator`] (one LM iteration per step while refining) → the result
//! table, with the solved geometry as a cflib system-config YAML.

use std::collections::BTreeMap;

use lhgeo_formats::GroupingOptions;
use lhgeo_formats::{detect, parse_system_config, read_session, text_of, write_system_config, FileKind};
use lhgeo_geometry::diagnostics::{BsDiagnostics, PositionUncertainty, Weakness};
use lhgeo_geometry::estimate::{EstimateError, EstimateOptions, Estimator, Solution, Stage as EstStage};
use lhgeo_geometry::initial::InitialError;
use lhgeo_geometry::refine::{ConvergenceCriterion, Termination};
use lhgeo_geometry::single::single_bs_geometries;
use lhgeo_geometry::{SampleRole, Session, SystemConfig, SystemType};
use nalgebra::Vector3;

use crate::messages::{BsRow, JobError, JobResult, Progress, SamplePoint, Stage};

/// What one call of [`Job::step`] produced.
#[derive(Debug)]
pub enum StepOutcome {
    /// More work to do.
    Progress(Progress),
    /// Finished.
    Done(Box<JobResult>),
    /// The input cannot be used; nothing else happens.
    Failed(JobError),
}

enum Phase {
    Read(Vec<u8>),
    /// The estimator, and the session it solves (kept to label its samples).
    Solve(Box<Estimator>, Box<Session>),
    Finished,
}

/// A running solve.
pub struct Job {
    file_name: String,
    phase: Phase,
}

/// A rough, monotone completion estimate for the progress bar.
fn fraction(stage: Stage, iteration: usize) -> f32 {
    match stage {
        Stage::Read => 0.02,
        Stage::Validate => 0.05,
        Stage::InitialEstimate => 0.1,
        Stage::Refine => 0.1 + 0.75 * (1.0 - (-(iteration as f32) / 12.0).exp()),
        Stage::Align => 0.9,
        Stage::Diagnostics => 0.97,
    }
}

/// Human words for a weakly observed station.
pub fn describe_weakness(w: &Weakness) -> String {
    match w {
        Weakness::FewSamples { count, min } => format!("seen in only {count} samples (want ≥ {min})"),
        Weakness::LargePositionSigma { sigma_m, .. } => {
            format!("position uncertain by {:.0} mm", sigma_m * 1e3)
        }
        Weakness::LargeResidual { rms_rad, median_rms_rad } => {
            format!("residuals {:.0}× the other stations'", rms_rad / median_rms_rad.max(f64::MIN_POSITIVE))
        }
        Weakness::Unobservable => "not determined by the samples".to_owned(),
        _ => format!("{w:?}"),
    }
}

/// Human words for a termination.
pub fn describe_termination(t: &Termination) -> String {
    match t {
        Termination::Converged { criterion } => match criterion {
            ConvergenceCriterion::FunctionTolerance { relative_decrease, .. } => {
                format!("converged (cost change {relative_decrease:.1e})")
            }
            ConvergenceCriterion::ParameterTolerance { step, .. } => format!("converged (step {step:.1e})"),
            ConvergenceCriterion::ZeroCost { .. } => "converged (exact fit)".to_owned(),
            ConvergenceCriterion::AlignedGeometryTolerance { step, .. } => {
                format!("converged (stations still moved {:.1} µm)", step * 1e6)
            }
            _ => "converged".to_owned(),
        },
        Termination::MaxIterations { max } => format!("stopped at the iteration limit ({max})"),
        Termination::Cancelled => "cancelled; best solution so far".to_owned(),
        Termination::Stalled { .. } => "stopped: no further improvement possible".to_owned(),
        Termination::NumericalFailure => "numerical failure".to_owned(),
        _ => format!("{t:?}"),
    }
}

/// The words for each reason a station is weak; a large position
/// uncertainty also says which way it points (from the covariance's
/// largest axis against the station's line of sight).
pub fn describe_station(b: &BsDiagnostics) -> Vec<String> {
    b.weak
        .iter()
        .map(|w| {
            let mut text = describe_weakness(w);
            if matches!(w, Weakness::LargePositionSigma { .. }) {
                if let Some(dir) = b.position_uncertainty.as_ref().and_then(uncertainty_direction) {
                    text += dir;
                }
            }
            text
        })
        .collect()
}

/// ", mostly in its distance …" / ", mostly sideways …" (nothing in between).
/// Words of fact only: the world-frame covariance includes the frame's own
/// uncertainty (origin, x-axis, floor samples), which on the real 16-station
/// hall makes most stations' largest axis sideways (55–88°), so the cause is
/// not always the station's own samples.
fn uncertainty_direction(u: &PositionUncertainty) -> Option<&'static str> {
    let a = u.major_axis_to_line_of_sight_rad?.to_degrees();
    if a < 30.0 {
        Some(", mostly in its distance from the samples")
    } else if a > 60.0 {
        Some(", mostly sideways to its line of sight")
    } else {
        None
    }
}

impl Job {
    /// Queues `bytes` for reading; the first [`Job::step`] parses them.
    pub fn start(file_name: &str, bytes: Vec<u8>) -> Job {
        Job { file_name: file_name.to_owned(), phase: Phase::Read(bytes) }
    }

    fn unreadable(&self, detail: impl ToString) -> StepOutcome {
        StepOutcome::Failed(JobError::UnreadableFile { file_name: self.file_name.clone(), detail: detail.to_string() })
    }

    /// Requests a stop. While solving, the refinement ends at its next step
    /// and the best state so far is still aligned and reported (returns
    /// true: keep stepping to get it); otherwise there is nothing worth
    /// finishing (returns false: drop the job).
    pub fn cancel(&mut self) -> bool {
        match &mut self.phase {
            Phase::Solve(est, _) => {
                est.cancel();
                true
            }
            _ => false,
        }
    }

    /// Does one bounded unit of work.
    pub fn step(&mut self) -> StepOutcome {
        match std::mem::replace(&mut self.phase, Phase::Finished) {
            Phase::Read(bytes) => self.read(&bytes),
            Phase::Solve(mut est, session) => {
                if est.is_done() {
                    return match est.solution() {
                        Some(solution) => StepOutcome::Done(Box::new(self.result(solution, &session))),
                        None => self.unsolvable("the estimator finished without a solution"),
                    };
                }
                match est.step() {
                    Ok(p) => {
                        let stage = match p.stage {
                            EstStage::InitialEstimate => Stage::InitialEstimate,
                            EstStage::Refining => Stage::Refine,
                            EstStage::Aligning => Stage::Align,
                            _ => Stage::Diagnostics,
                        };
                        self.phase = Phase::Solve(est, session);
                        StepOutcome::Progress(Progress {
                            stage,
                            fraction: fraction(stage, p.iteration),
                            iteration: Some(p.iteration as u32),
                            cost: p.cost,
                        })
                    }
                    Err(e) => self.unsolvable(e),
                }
            }
            Phase::Finished => self.unreadable("the job has already finished"),
        }
    }

    fn unsolvable(&self, e: impl ToString) -> StepOutcome {
        StepOutcome::Failed(JobError::Unsolvable { file_name: self.file_name.clone(), detail: e.to_string() })
    }

    fn read(&mut self, bytes: &[u8]) -> StepOutcome {
        let text = match text_of(bytes) {
            Ok(t) => t,
            Err(e) => return self.unreadable(e),
        };
        let kind = match detect(text) {
            Ok(k) => k,
            Err(e) => return self.unreadable(e),
        };
        match kind {
            FileKind::SystemConfig => match parse_system_config(text) {
                Ok(config) => StepOutcome::Done(Box::new(self.config_result(&config))),
                Err(e) => self.unreadable(e),
            },
            FileKind::RawLh2 => self.unreadable(
                "this is a raw LH2 recording, which needs its calibration file: convert it with \
                 `lhgeo import-raw --calib CALIBS.yaml …` and open the session it writes",
            ),
            FileKind::CflibSession | FileKind::StreamLog => {
                let session = match read_session(text, &GroupingOptions::default()) {
                    Ok((s, _)) => s,
                    Err(e) => return self.unreadable(e),
                };
                match Estimator::new(session.clone(), EstimateOptions::default()) {
                    Ok(est) => {
                        self.phase = Phase::Solve(Box::new(est), Box::new(session));
                        StepOutcome::Progress(Progress {
                            stage: Stage::Validate,
                            fraction: fraction(Stage::Validate, 0),
                            iteration: None,
                            cost: None,
                        })
                    }
                    Err(EstimateError::Initial(InitialError::SingleBaseStation { .. })) => {
                        self.single_station(&session)
                    }
                    Err(e) => self.unsolvable(e),
                }
            }
        }
    }

    /// One station: both candidate geometries (lhgeo_geometry::single); the
    /// more plausible one is shown, the row says how far the other is.
    fn single_station(&self, session: &Session) -> StepOutcome {
        let geos = match single_bs_geometries(session, EstimateOptions::default().reference_distance_m) {
            Ok(g) if !g.is_empty() => g,
            Ok(_) => return self.unsolvable("one base station, but no candidate geometry"),
            Err(e) => return self.unsolvable(e),
        };
        let best = &geos[0];
        let config = SystemConfig {
            system_type: SystemType::Lh2,
            geometries: [(best.bs, best.world_from_bs)].into_iter().collect(),
            calibrations: BTreeMap::new(),
        };
        let mut r = self.config_result(&config);
        // the geometry rests on the reference samples that see the station
        // (lhgeo_geometry::single: space samples cannot tell the mirror images apart)
        let used = session
            .samples
            .iter()
            .filter(|s| matches!(s.role, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane))
            .filter(|s| s.angles.contains_key(&best.bs))
            .count();
        r.termination = Some(format!(
            "one base station: no refinement, the more plausible of its two geometries from the {used} reference samples"
        ));
        r.samples_used = used;
        let mut note = format!(
            "only one station: of its two candidate geometries this one lays the reference decks flat on the floor \
             (within {:.2}°)",
            best.floor_tilt_rad.to_degrees()
        );
        if let Some(alt) = geos.get(1) {
            r.alternative_config_yaml = Some(write_system_config(&SystemConfig {
                geometries: [(alt.bs, alt.world_from_bs)].into_iter().collect(),
                ..config.clone()
            }));
            let d = (alt.world_from_bs.translation.vector - best.world_from_bs.translation.vector).norm();
            note += &format!(
                "; the other one is {:.1} mm away and tilts them by up to {:.1}°",
                d * 1e3,
                alt.floor_tilt_rad.to_degrees()
            );
        }
        note += ". One station places itself only as well as single samples allow (centimetres to decimetres \
                 at 3–5 m); a second station gives millimetres";
        for row in &mut r.base_stations {
            row.samples = used;
            row.warnings.push(note.clone());
        }
        StepOutcome::Done(Box::new(r))
    }

    fn config_result(&self, config: &SystemConfig) -> JobResult {
        JobResult {
            file_name: self.file_name.clone(),
            termination: None,
            converged: None,
            samples_used: 0,
            samples_rejected: 0,
            base_stations: config
                .geometries
                .iter()
                .map(|(&id, p)| BsRow {
                    id,
                    samples: 0,
                    links: 0,
                    position_m: Some(p.translation.vector.into()),
                    residual_rms_rad: None,
                    position_sigma_m: None,
                    facing: Some((p.rotation * Vector3::x()).into()),
                    warnings: vec![],
                })
                .collect(),
            world_from_bs: config.geometries.clone(),
            config_yaml: Some(write_system_config(config)),
            samples: vec![],
            crossing_beam_m: None,
            verification_m: None,
            alternative_config_yaml: None,
        }
    }

    fn result(&self, s: &Solution, session: &Session) -> JobResult {
        let d = &s.diagnostics;
        let base_stations = s
            .world_from_bs
            .iter()
            .map(|(&id, p)| {
                let bd = d.base_stations.get(&id);
                BsRow {
                    id,
                    samples: bd.map_or(0, |b| b.sample_count),
                    links: bd.map_or(0, |b| b.links.len()),
                    position_m: Some(p.translation.vector.into()),
                    residual_rms_rad: bd.map(|b| b.residual_rms_rad),
                    position_sigma_m: bd.and_then(|b| b.position_sigma_m),
                    facing: Some((p.rotation * Vector3::x()).into()),
                    warnings: bd.map_or_else(Vec::new, describe_station),
                }
            })
            .collect();
        let config = SystemConfig {
            system_type: SystemType::Lh2,
            geometries: s.world_from_bs.clone(),
            calibrations: BTreeMap::new(),
        };
        JobResult {
            file_name: self.file_name.clone(),
            termination: s.termination().map(|t| describe_termination(&t)),
            converged: s.termination().map(|t| t.is_converged()),
            samples_used: s.world_from_cf.len(),
            samples_rejected: s.rejected_samples.len(),
            base_stations,
            world_from_bs: s.world_from_bs.clone(),
            config_yaml: Some(write_system_config(&config)),
            samples: s
                .world_from_cf
                .iter()
                .filter_map(|(&i, p)| {
                    let role = session.samples.get(i)?.role;
                    Some(SamplePoint { role, position_m: p.translation.vector.into() })
                })
                .collect(),
            crossing_beam_m: d.crossing_beam.map(|e| (e.mean, e.max)),
            verification_m: d.verification_crossing_beam.map(|e| (e.mean, e.max)),
            alternative_config_yaml: None,
        }
    }
}
