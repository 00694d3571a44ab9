//! The worker boundary: [`SolverRequest`] goes from the page to the solver
//! worker, [`SolverEvent`] comes back. Nothing else crosses it. Both are
//! serde types (gloo-worker's bincode codec).

use std::collections::BTreeMap;

use lhgeo_geometry::{Pose, SampleRole};
use serde::{Deserialize, Serialize};

/// Identifies one solve so that late events of a cancelled job are ignored.
pub type JobId = u32;

/// Page → worker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum SolverRequest {
    /// Read `bytes` (an uploaded file or the embedded demo) and solve it.
    /// A new `Solve` replaces a running one.
    Solve { job: JobId, file_name: String, bytes: Vec<u8> },
    /// Stop the job as soon as the current step ends.
    Cancel { job: JobId },
}

/// Worker → page.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum SolverEvent {
    /// Sent after every step of a running job.
    Progress { job: JobId, progress: Progress },
    /// The job finished; `result` says whether the solution converged.
    Done { job: JobId, result: Box<JobResult>, worker: WorkerInfo },
    /// The input could not be used. The page shows `error` and keeps what it had.
    Failed { job: JobId, error: JobError },
    /// The job stopped on request.
    Cancelled { job: JobId },
}

/// Which part of the pipeline a job is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Stage {
    Read,
    Validate,
    InitialEstimate,
    Refine,
    Align,
    Diagnostics,
}

impl Stage {
    /// What the page shows for the stage.
    pub fn label(self) -> &'static str {
        match self {
            Stage::Read => "Reading file",
            Stage::Validate => "Checking samples",
            Stage::InitialEstimate => "Initial estimate",
            Stage::Refine => "Refining geometry",
            Stage::Align => "Aligning to the room",
            Stage::Diagnostics => "Computing statistics",
        }
    }
}

/// One progress report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub stage: Stage,
    /// Overall completion estimate, 0..=1.
    pub fraction: f32,
    /// Iteration of the refinement, when refining.
    pub iteration: Option<u32>,
    /// Current cost of the refinement, when refining.
    pub cost: Option<f64>,
}

/// Where the job ran and how long it took (measured inside the worker).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerInfo {
    /// True when the code ran in a `DedicatedWorkerGlobalScope`.
    pub in_worker: bool,
    pub elapsed_ms: f64,
}

/// What a finished job shows in the result table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobResult {
    pub file_name: String,
    /// Converged, or the reason it did not; `None` if no refinement ran.
    pub termination: Option<String>,
    pub converged: Option<bool>,
    pub samples_used: usize,
    pub samples_rejected: usize,
    pub base_stations: Vec<BsRow>,
    /// The solved (or loaded) `world_from_bs` of every base station.
    pub world_from_bs: BTreeMap<u8, Pose>,
    /// The geometry as a cflib system-config YAML, ready to download.
    pub config_yaml: Option<String>,
    /// Deck positions of the used samples, for the picture.
    pub samples: Vec<SamplePoint>,
    /// Crossing-beam error of the used samples (mean, max), metres.
    pub crossing_beam_m: Option<(f64, f64)>,
    /// Crossing-beam error of the verification samples (mean, max), metres.
    pub verification_m: Option<(f64, f64)>,
    /// A one-station session's other candidate geometry (system-config
    /// YAML), for the user to pick if the shown one is wrong.
    pub alternative_config_yaml: Option<String>,
}

/// Where a used sample put the deck.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SamplePoint {
    pub role: SampleRole,
    /// `world_from_cf` translation, metres.
    pub position_m: [f64; 3],
}

/// One row of the per-base-station table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BsRow {
    /// 0-based channel (the page shows id + 1).
    pub id: u8,
    pub samples: usize,
    /// Number of other base stations seen in the same sample at least once.
    pub links: usize,
    /// `world_from_bs` translation, metres, when solved.
    pub position_m: Option<[f64; 3]>,
    pub residual_rms_rad: Option<f64>,
    pub position_sigma_m: Option<f64>,
    /// The station's optical axis (+X of its frame) in the world, for the picture.
    pub facing: Option<[f64; 3]>,
    /// Why the station is weakly observed, in words (empty: fine).
    pub warnings: Vec<String>,
}

/// Why a job could not produce a result. `Display` is the message the page shows.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, thiserror::Error)]
#[non_exhaustive]
pub enum JobError {
    /// The file is not one we can read; `detail` names the line or field.
    #[error("cannot read {file_name}: {detail}")]
    UnreadableFile { file_name: String, detail: String },
    /// The file was read but its samples cannot be solved.
    #[error("cannot solve {file_name}: {detail}")]
    Unsolvable { file_name: String, detail: String },
}
