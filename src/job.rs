//! A solve as a resumable state machine.
//!
//! The worker calls [`Job::step`] repeatedly, yielding to its event loop
//! between slices, so `Cancel` messages are seen while a solve runs and every
//! step reports [`Progress`]. Portable: runs (and is tested) natively too.

use std::collections::{BTreeMap, BTreeSet};

use lhgeo_geometry::{BsId, Session};

use crate::messages::{BsRow, JobError, JobResult, Progress, Stage};

/// What one call of [`Job::step`] produced.
#[derive(Debug)]
pub enum StepOutcome {
    /// More work to do.
    Progress(Progress),
    /// Finished.
    Done(JobResult),
}

/// A running solve.
pub struct Job {
    file_name: String,
    session: Session,
    next_sample: usize,
    samples_per_bs: BTreeMap<BsId, usize>,
    links: BTreeMap<BsId, BTreeSet<BsId>>,
}

impl Job {
    /// Reads the file. Errors name the file and what is wrong; nothing panics
    /// on arbitrary bytes.
    pub fn start(file_name: &str, bytes: &[u8]) -> Result<Job, JobError> {
        let session: Session =
            serde_json::from_slice(bytes).map_err(|e| JobError::UnreadableFile {
                file_name: file_name.to_owned(),
                detail: format!("line {}, column {}: {e}", e.line(), e.column()),
            })?;
        if session.samples.is_empty() {
            return Err(JobError::Unsolvable {
                file_name: file_name.to_owned(),
                detail: "the file contains no samples".to_owned(),
            });
        }
        Ok(Job {
            file_name: file_name.to_owned(),
            session,
            next_sample: 0,
            samples_per_bs: BTreeMap::new(),
            links: BTreeMap::new(),
        })
    }

    /// Does one bounded unit of work.
    pub fn step(&mut self) -> StepOutcome {
        if let Some(sample) = self.session.samples.get(self.next_sample) {
            for (&a, _) in &sample.angles {
                *self.samples_per_bs.entry(a).or_default() += 1;
                let others = sample.angles.keys().copied().filter(|&b| b != a);
                self.links.entry(a).or_default().extend(others);
            }
            self.next_sample += 1;
            return StepOutcome::Progress(Progress {
                stage: Stage::Validate,
                fraction: self.next_sample as f32 / self.session.samples.len() as f32,
                iteration: None,
                cost: None,
            });
        }
        let base_stations = self
            .samples_per_bs
            .iter()
            .map(|(&id, &samples)| BsRow {
                id,
                samples,
                links: self.links.get(&id).map_or(0, BTreeSet::len),
                position_m: None,
                residual_rms_rad: None,
                position_sigma_m: None,
            })
            .collect();
        StepOutcome::Done(JobResult {
            file_name: self.file_name.clone(),
            termination: None,
            converged: None,
            samples_used: self.session.samples.len(),
            samples_rejected: 0,
            base_stations,
        })
    }
}
