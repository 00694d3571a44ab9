//! The page's state and its one reducer. `reduce` is pure: side effects
//! (worker sends, file reads, USB) live in the UI's hooks and report back
//! as [`Action`]s. Host-tested in `tests/reducer.rs`.

use crate::messages::{JobId, JobResult, Progress, SolverEvent, WorkerInfo};

/// State of the solver as the page sees it.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum SolveState {
    #[default]
    Idle,
    /// A file is being read or solved.
    Running {
        job: JobId,
        file_name: String,
        progress: Option<Progress>,
        updates: u32,
    },
    /// The job finished; its result is `AppState::last_result`.
    Done {
        /// Progress events received while it ran.
        updates: u32,
    },
    Cancelled {
        file_name: String,
    },
}

/// Everything the page shows.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AppState {
    pub solve: SolveState,
    /// The last error, shown in a banner until dismissed. A failed job never
    /// discards the previous result: `last_result` keeps it.
    pub error: Option<String>,
    /// The most recent finished result (kept across failed and cancelled jobs).
    pub last_result: Option<(JobResult, WorkerInfo)>,
    /// Last id handed out; the next job gets `next_job_id + 1`.
    pub next_job_id: JobId,
}

/// Everything that can happen to the page.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// A file (or the demo) was handed to the worker under this job id.
    Started {
        job: JobId,
        file_name: String,
    },
    /// The user asked to stop the running job.
    /// An event from the worker, unchanged.
    Solver(SolverEvent),
    /// Reading the file in the page failed before it reached the worker.
    FileFailed(String),
    DismissError,
}

impl AppState {
    /// The id the next job should use.
    pub fn new_job_id(&self) -> JobId {
        self.next_job_id.wrapping_add(1)
    }

    fn running_job(&self) -> Option<JobId> {
        match &self.solve {
            SolveState::Running { job, .. } => Some(*job),
            _ => None,
        }
    }

    /// Pure state transition.
    pub fn reduce(mut self, action: Action) -> AppState {
        match action {
            Action::Started { job, file_name } => {
                self.next_job_id = job;
                self.error = None;
                self.solve = SolveState::Running { job, file_name, progress: None, updates: 0 };
            }
            Action::Solver(event) => self.apply_event(event),
            Action::FileFailed(message) => self.error = Some(message),
            Action::DismissError => self.error = None,
        }
        self
    }

    fn apply_event(&mut self, event: SolverEvent) {
        let current = self.running_job();
        let is_current = |job: JobId| current == Some(job);
        match event {
            SolverEvent::Progress { job, progress } if is_current(job) => {
                if let SolveState::Running { progress: p, updates, .. } = &mut self.solve {
                    *p = Some(progress);
                    *updates += 1;
                }
            }
            SolverEvent::Done { job, result, worker } if is_current(job) => {
                let updates = match &self.solve {
                    SolveState::Running { updates, .. } => *updates,
                    _ => 0,
                };
                self.last_result = Some((*result, worker));
                self.solve = SolveState::Done { updates };
            }
            SolverEvent::Failed { job, error } if is_current(job) => {
                self.error = Some(error.to_string());
                self.solve = SolveState::Idle;
            }
            SolverEvent::Cancelled { job } if is_current(job) => {
                let file_name = match &self.solve {
                    SolveState::Running { file_name, .. } => file_name.clone(),
                    _ => String::new(),
                };
                self.solve = SolveState::Cancelled { file_name };
            }
            // Late events of a replaced or cancelled job.
            _ => {}
        }
    }
}
