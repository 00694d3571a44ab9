//! The solver worker: a gloo-worker actor that runs [`Job`]s in time slices
//! and keeps the last solved session ([`Kept`]) between requests.
//!
//! A request starts a job and schedules a slice; each slice runs `Job::step`
//! for at most [`SLICE_MS`], responds with the latest progress, and
//! schedules the next slice through a `setTimeout(0)` macrotask — so the
//! worker's event loop delivers `Cancel` (or a newer request) between slices.
//! Every step is bounded — a file's size and kind are one, a stream log is
//! read 10 000 lines per step and then grouped, a raw LH2 recording one file
//! per step, the initial estimate and the
//! diagnostics come in pieces of a few hundred samples or a few station
//! pairs, the refinement is one LM iteration — so a `Cancel` waits for one
//! step, not for a stage. A cflib session YAML is still parsed in one step.
//! Adding samples, editing and suggesting work on the kept session, so a
//! re-solve warm-starts from the previous solution.
//!
//! A panic ends the wasm instance for good (panics abort on wasm32), and the
//! page would wait forever for an answer: the panic hook installed at
//! `create` first tells the page, as [`SolverEvent::Crashed`], which job died
//! and why, so that the page can start a new worker.

use std::cell::RefCell;

use gloo_worker::{HandlerId, Worker, WorkerScope};
use wasm_bindgen::JsCast;

use crate::job::{Job, Kept, StepOutcome};
use crate::messages::{JobError, JobId, Progress, SessionInput, SolverEvent, SolverRequest, Stage, WorkerInfo};

/// Longest run of steps before the worker yields to its event loop.
const SLICE_MS: f64 = 25.0;
/// Progress is sent when the stage changes, or at most this often within one.
const PROGRESS_EVERY_MS: f64 = 16.0;
/// Suggestions sent per request.
const SUGGESTIONS: usize = 5;

struct Running {
    job_id: JobId,
    job: Job,
    requester: HandlerId,
    started_ms: f64,
    last_sent: Option<(Stage, f64)>,
}

impl Running {
    /// Sends `p` if its stage is new or the last report is old enough.
    fn report(&mut self, scope: &WorkerScope<SolverWorker>, p: Progress) {
        let now = now_ms();
        let due = match self.last_sent {
            Some((stage, at)) => stage != p.stage || now - at >= PROGRESS_EVERY_MS,
            None => true,
        };
        if due {
            self.last_sent = Some((p.stage, now));
            scope.respond(self.requester, SolverEvent::Progress { job: self.job_id, progress: p });
        }
    }
}

/// How requests and events cross the worker boundary: as structured-clone
/// JavaScript values (serde-wasm-bindgen). gloo-worker's default, bincode,
/// cannot read internally tagged enums back — the core's `Weakness`, whose
/// JSON form the CLI's report documents — so a result
/// carrying them would never arrive.
pub struct WorkerCodec;

impl gloo_worker::Codec for WorkerCodec {
    fn encode<I: serde::Serialize>(input: I) -> wasm_bindgen::JsValue {
        // Maps with number keys become JS Maps, so they read back as they were.
        input
            .serialize(&serde_wasm_bindgen::Serializer::new())
            .unwrap_or_else(|e| panic!("a worker message does not encode: {e}"))
    }

    fn decode<O: for<'de> serde::Deserialize<'de>>(input: wasm_bindgen::JsValue) -> O {
        serde_wasm_bindgen::from_value(input).unwrap_or_else(|e| panic!("a worker message does not decode: {e}"))
    }
}

thread_local! {
    /// What the panic hook needs: the scope to answer through, and the job
    /// (and its requester) being worked on.
    static LAST_WORDS: RefCell<Option<(WorkerScope<SolverWorker>, Option<(JobId, HandlerId)>)>> =
        const { RefCell::new(None) };
}

/// Records the job the worker is busy with, for the panic hook.
fn working_on(job: JobId, who: HandlerId) {
    LAST_WORDS.with(|w| {
        if let Some((_, current)) = w.borrow_mut().as_mut() {
            *current = Some((job, who));
        }
    });
}

fn install_panic_hook(scope: &WorkerScope<SolverWorker>) {
    LAST_WORDS.with(|w| *w.borrow_mut() = Some((scope.clone(), None)));
    std::panic::set_hook(Box::new(|info| {
        // Only the first panic is news: the instance lives on after the trap
        // with its state half-changed, so anything it did later would fail
        // again (gloo-worker's own RefCells are still borrowed).
        static FIRST: std::sync::Once = std::sync::Once::new();
        FIRST.call_once(|| {
            let message = info.to_string();
            web_sys::console::error_1(&format!("lhgeo solver worker: {message}").into());
            // try_borrow: a panic inside `working_on` must not panic again here.
            LAST_WORDS.with(|w| {
                if let Ok(words) = w.try_borrow() {
                    if let Some((scope, current)) = words.as_ref() {
                        if let Some((job, who)) = *current {
                            scope.respond(who, SolverEvent::Crashed { job: Some(job), message });
                        }
                    }
                }
            });
            // Messages already posted still reach the page; nothing queued
            // here runs any more.
            if let Ok(g) = js_sys::global().dyn_into::<web_sys::DedicatedWorkerGlobalScope>() {
                g.close();
            }
        });
    }));
}

/// The solver worker.
pub struct SolverWorker {
    running: Option<Running>,
    kept: Option<Kept>,
    /// The warm-up job (crate::warmup), run in slices while nothing else
    /// runs, dropped at the first request.
    warmup: Option<Job>,
    /// The page's bridge, told when the warm-up has ended.
    page: Option<HandlerId>,
    started_ms: f64,
}

/// Internal messages of the worker.
pub enum Tick {
    /// Run the next slice of `job`.
    Slice(JobId),
    /// Run the next slice of the warm-up.
    Warm,
}

fn schedule_warmup(scope: &WorkerScope<SolverWorker>) {
    scope.send_future(async move {
        gloo_timers::future::TimeoutFuture::new(0).await;
        Tick::Warm
    });
}

fn now_ms() -> f64 {
    js_sys::Date::now()
}

fn in_dedicated_worker() -> bool {
    js_sys::global().dyn_into::<web_sys::DedicatedWorkerGlobalScope>().is_ok()
}

fn schedule(scope: &WorkerScope<SolverWorker>, job: JobId) {
    scope.send_future(async move {
        gloo_timers::future::TimeoutFuture::new(0).await;
        Tick::Slice(job)
    });
}

impl SolverWorker {
    fn run(&mut self, scope: &WorkerScope<Self>, job_id: JobId, job: Job, who: HandlerId) {
        self.running = Some(Running { job_id, job, requester: who, started_ms: now_ms(), last_sent: None });
        schedule(scope, job_id);
    }

    /// The kept solution re-keyed for `input`, if any.
    fn warm(&self, input: &SessionInput) -> Option<lhgeo_geometry::Solution> {
        self.kept.as_ref()?.previous_matching(input)
    }

    fn nothing_solved(scope: &WorkerScope<Self>, who: HandlerId, job: JobId, what: &str) {
        scope.respond(who, SolverEvent::Failed { job, error: JobError::NothingSolved { what: what.to_owned() } });
    }
}

impl Worker for SolverWorker {
    type Message = Tick;
    type Input = SolverRequest;
    type Output = SolverEvent;

    fn create(scope: &WorkerScope<Self>) -> Self {
        install_panic_hook(scope);
        schedule_warmup(scope);
        SolverWorker {
            running: None,
            kept: None,
            warmup: Some(crate::warmup::warmup_job()),
            page: None,
            started_ms: now_ms(),
        }
    }

    fn connected(&mut self, _scope: &WorkerScope<Self>, id: HandlerId) {
        self.page.get_or_insert(id);
    }

    fn update(&mut self, scope: &WorkerScope<Self>, msg: Tick) {
        let id = match msg {
            Tick::Slice(id) => id,
            Tick::Warm => {
                if let Some(job) = self.warmup.as_mut() {
                    if !crate::warmup::warm_for(job, SLICE_MS, now_ms) {
                        schedule_warmup(scope);
                    } else if now_ms() - self.started_ms < crate::warmup::WARMUP_MS {
                        // again: V8 tiers a function up only after it has run
                        // for a while, and compiles it in the background
                        *job = crate::warmup::warmup_job();
                        schedule_warmup(scope);
                    } else {
                        self.warmup = None;
                        if let Some(page) = self.page {
                            scope.respond(page, SolverEvent::WarmedUp { ms: now_ms() - self.started_ms });
                        }
                    }
                }
                return;
            }
        };
        let Some(run) = self.running.as_mut().filter(|r| r.job_id == id) else {
            return; // cancelled or replaced
        };
        working_on(id, run.requester);
        let slice_start = now_ms();
        loop {
            match run.job.step() {
                StepOutcome::Progress(p) => run.report(scope, p),
                StepOutcome::Done(result) => {
                    let worker = WorkerInfo {
                        in_worker: in_dedicated_worker(),
                        elapsed_ms: now_ms() - run.started_ms,
                        warm_start: run.job.is_warm(),
                    };
                    self.kept = run.job.take_kept();
                    let files = run.job.take_raw_notes();
                    if !files.is_empty() {
                        scope.respond(run.requester, SolverEvent::Imported { job: id, files });
                    }
                    scope.respond(run.requester, SolverEvent::Done { job: id, result, worker });
                    self.running = None;
                    return;
                }
                StepOutcome::Failed(error) => {
                    scope.respond(run.requester, SolverEvent::Failed { job: id, error });
                    self.running = None;
                    return;
                }
            }
            if now_ms() - slice_start >= SLICE_MS {
                break;
            }
        }
        schedule(scope, id);
    }

    fn received(&mut self, scope: &WorkerScope<Self>, msg: SolverRequest, who: HandlerId) {
        working_on(msg.job(), who);
        // The user's work goes first; whatever the warm-up did has tiered up.
        self.warmup = None;
        match msg {
            SolverRequest::OpenFile { job, file_name, bytes } => {
                #[cfg(all(target_arch = "wasm32", feature = "e2e"))]
                crate::testing::worker_controls(&file_name);
                self.kept = None;
                self.run(scope, job, Job::start(&file_name, bytes), who);
            }
            SolverRequest::OpenRaw { job, name, files, calib_name, calib } => {
                self.kept = None;
                self.run(scope, job, Job::open_raw(&name, files, &calib_name, calib), who);
            }
            SolverRequest::SolveSession { job, input, previous } => {
                let warm = if previous { self.warm(&input) } else { None };
                self.run(scope, job, Job::solve(*input, warm), who);
            }
            SolverRequest::AddSamples { job, ids, samples } => {
                let Some(kept) = &self.kept else {
                    return Self::nothing_solved(scope, who, job, "adding samples");
                };
                let mut input: SessionInput = kept.input.clone();
                if input.sample_ids.len() == input.session.samples.len() && ids.len() == samples.len() {
                    input.sample_ids.extend(ids);
                } else {
                    input.sample_ids.clear();
                }
                input.session.samples.extend(samples);
                let warm = self.warm(&input);
                self.run(scope, job, Job::solve(input, warm), who);
            }
            SolverRequest::Edit { job, input } => {
                let warm = self.warm(&input);
                self.run(scope, job, Job::solve(*input, warm), who);
            }
            SolverRequest::Suggest { job, height_m } => match self.kept.as_mut() {
                Some(kept) => match kept.suggest(height_m, SUGGESTIONS) {
                    Ok(suggestions) => scope.respond(who, SolverEvent::Suggestions { job, suggestions }),
                    Err(error) => scope.respond(who, SolverEvent::Failed { job, error }),
                },
                None => Self::nothing_solved(scope, who, job, "a suggestion"),
            },
            SolverRequest::ReadGeometry { job, file_name, bytes } => {
                match crate::job::read_geometry(&file_name, &bytes) {
                    Ok(world_from_bs) => scope.respond(who, SolverEvent::Geometry { job, file_name, world_from_bs }),
                    Err(error) => scope.respond(who, SolverEvent::Failed { job, error }),
                }
            }
            SolverRequest::Teach { job } => match self.kept.as_ref() {
                Some(kept) => match kept.lesson() {
                    Ok(lesson) => scope.respond(who, SolverEvent::Lesson { job, lesson: Box::new(lesson) }),
                    Err(error) => scope.respond(who, SolverEvent::Failed { job, error }),
                },
                None => Self::nothing_solved(scope, who, job, "teaching mode"),
            },
            SolverRequest::Check { job, deck, world_from_bs, samples } => {
                let stations = crate::job::check(deck, &world_from_bs, samples);
                scope.respond(who, SolverEvent::Checked { job, stations });
            }
            SolverRequest::Locate { job, deck, world_from_bs, sample } => {
                let world_from_cf = crate::job::locate(deck, &world_from_bs, sample);
                scope.respond(who, SolverEvent::Located { job, world_from_cf });
            }
            SolverRequest::Cancel { job } => {
                let Some(run) = self.running.as_mut().filter(|r| r.job_id == job) else { return };
                // While refining, cancelling still yields the best solution so
                // far (its termination says "cancelled"); before that, drop it.
                if !run.job.cancel() {
                    self.running = None;
                    scope.respond(who, SolverEvent::Cancelled { job });
                }
            }
        }
    }
}
