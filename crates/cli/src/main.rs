//! `lhgeo`: the command-line face of the lhgeo core.
//!
//! ```text
//! lhgeo solve SESSION --out CONFIG.yaml [--report REPORT.json] [--calib CALIBS.yaml] [--force]
//!             [--max-sigma-mm MM] [--max-verification-mm MM]
//! lhgeo evaluate --config CONFIG.yaml SESSION [--report REPORT.json]
//! lhgeo simulate [--preset a|b|c|outliers|multi-room|16bs] [scene options] --out SESSION --truth CONFIG.yaml
//! lhgeo import-raw --calib CALIBS.yaml --origin F --x-axis F --xy-plane F... [--space F...] --out SESSION
//! lhgeo import-usd [--origin F] [--x-axis F...] [--xy-plane F...] [--space F...] [--system lh1|lh2] [--calib CONFIG.yaml] --out SESSION
//! lhgeo convert IN OUT
//! ```
//!
//! SESSION inputs are cflib session YAML or lhgeo stream logs, recognised
//! from their content. Session outputs are written as an lhgeo stream log
//! when the name ends in `.jsonl`, else as cflib session YAML.
//!
//! Exit status: 0 success (for `solve`: a usable result, as
//! `lhgeo_geometry::usable::assess` judges it with the `--max-…` limits); 1
//! the estimate ran but is not usable (one line per reason on stderr, the
//! report lists them; `solve` then writes no configuration unless `--force`
//! is given); 2 bad input or
//! usage — one line on stderr naming the file, the line or field, and what
//! is wrong. Outputs are written to a temporary file in the target directory
//! and renamed, so a failed run never leaves a partial file. Progress goes
//! to stderr (`-q` silences it); steps over a second report their time.
//! The report format is documented in `crates/cli/docs/report-schema.md`.

mod commands;
mod output;
mod report;
mod usd;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use lhgeo_formats::FormatError;
use lhgeo_geometry::usable::UsableLimits;

/// Lighthouse base-station geometry for the Crazyflie.
#[derive(Debug, Parser)]
#[command(name = "lhgeo", version, about, long_about = None)]
pub struct Cli {
    /// No progress messages on stderr.
    #[arg(long, short, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

/// Sample-grouping parameters for stream logs and raw recordings.
#[derive(Debug, Args, Clone)]
pub struct GroupingArgs {
    /// Time window of one sample when grouping plain angle packets, ms
    /// (default: two rotation periods of the stations, from the packet times).
    #[arg(long)]
    pub window_ms: Option<f64>,
    /// Deck model of the moving samples: chosen from the data, or forced.
    #[arg(long, value_enum, default_value_t = MotionArg::Auto)]
    pub motion: MotionArg,
    /// Minimum number of base stations per sample.
    #[arg(long, default_value_t = 2)]
    pub min_bs: usize,
    /// Static samples as cflib's averaging reader: plain mean of the first
    /// 50 packets, no outlier rejection (default: median/MAD rejection, then mean).
    #[arg(long)]
    pub cflib_averaging: bool,
}

impl GroupingArgs {
    fn options(&self) -> lhgeo_formats::GroupingOptions {
        let base = if self.cflib_averaging {
            lhgeo_formats::GroupingOptions::cflib()
        } else {
            lhgeo_formats::GroupingOptions::default()
        };
        lhgeo_formats::GroupingOptions {
            window_s: self.window_ms.map_or(base.window_s, |w| w / 1000.0),
            auto_window: self.window_ms.is_none(),
            min_bs: self.min_bs,
            ..base
        }
    }

    /// The estimator's motion choice.
    pub fn motion_choice(&self) -> lhgeo_geometry::estimate::MotionChoice {
        use lhgeo_geometry::estimate::MotionChoice;
        match self.motion {
            MotionArg::Auto => MotionChoice::Auto,
            MotionArg::Static => MotionChoice::Static,
            MotionArg::Moving => MotionChoice::Moving,
        }
    }
}

/// What a usable result must stay within (lhgeo_geometry::usable).
#[derive(Debug, Args, Clone)]
pub struct LimitArgs {
    /// Largest position σ of any base station, mm.
    #[arg(long, default_value_t = UsableLimits::default().max_position_sigma_m * 1e3)]
    pub max_sigma_mm: f64,
    /// Largest crossing-beam error of any verification sample, mm (cfclient's line: 10).
    #[arg(long, default_value_t = UsableLimits::default().max_verification_error_m * 1e3)]
    pub max_verification_mm: f64,
}

impl LimitArgs {
    /// The core's limits; a limit that is not a positive number is a usage error.
    pub fn limits(&self) -> Result<UsableLimits, CliError> {
        for (name, v) in [("--max-sigma-mm", self.max_sigma_mm), ("--max-verification-mm", self.max_verification_mm)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(CliError::Usage(format!("{name} must be a positive number of millimetres, got {v}")));
            }
        }
        Ok(UsableLimits {
            max_position_sigma_m: self.max_sigma_mm * 1e-3,
            max_verification_error_m: self.max_verification_mm * 1e-3,
            ..UsableLimits::default()
        })
    }
}

/// `--motion`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MotionArg {
    /// The Δχ² test decides (reported).
    Auto,
    /// One static pose per sample (cflib).
    Static,
    /// Pose + twist for every moving sample that has a station twice.
    Moving,
}

/// `--system` of `import-usd`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SystemArg {
    /// Lighthouse V1.
    Lh1,
    /// Lighthouse V2.
    Lh2,
}

/// Scene presets of the simulator.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum Preset {
    /// 4 BS, 4×4×2 m, 200 space + 20 verification samples, σ = 4e-5 rad (LH2).
    A,
    /// 8 BS, 8×8×2.5 m, 400 + 40 samples.
    B,
    /// As A with σ = 2e-4 rad (LH1).
    C,
    /// As A with 5 % reflections.
    Outliers,
    /// 9 BS in three rooms; the origin sees only the first room.
    MultiRoom,
    /// 16 BS on a 6 m ring.
    #[value(name = "16bs")]
    Bs16,
}

/// Noise domain of the simulator.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum NoiseDomainArg {
    /// Noise on the LH1 angles.
    Lh1,
    /// Noise on the two LH2 sweep angles.
    Lh2,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Estimate the base-station geometry of a session and write a system config.
    Solve {
        /// cflib session YAML or lhgeo stream log.
        session: PathBuf,
        /// System-config YAML to write (cflib format, version '1').
        #[arg(long)]
        out: PathBuf,
        /// JSON report to write (schema: crates/cli/docs/report-schema.md).
        #[arg(long)]
        report: Option<PathBuf>,
        /// System config whose calibrations are copied into the output.
        #[arg(long)]
        calib: Option<PathBuf>,
        /// Weight of the reference samples (origin, x-axis, xy-plane) relative
        /// to space samples: about the number of packets averaged into each
        /// (cflib's averaging reader: 50). 1 = no assumption.
        #[arg(long, default_value_t = 1.0)]
        reference_weight: f64,
        /// Write the configuration even when the result is not usable (the
        /// exit status stays 1).
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        limits: LimitArgs,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
    /// Where one more sample would help most: solves the session, then ranks
    /// a grid of deck positions (upright, at one height, over the area the
    /// samples cover) by the worst station's predicted position σ.
    Suggest {
        /// cflib session YAML or lhgeo stream log.
        session: PathBuf,
        /// Grid spacing, m.
        #[arg(long, default_value_t = 0.5)]
        spacing: f64,
        /// Height of the deck above the floor, m.
        #[arg(long, default_value_t = 1.0)]
        height: f64,
        /// How many positions to print.
        #[arg(long, default_value_t = 5)]
        top: usize,
        /// Weight of the reference samples (as for `solve`).
        #[arg(long, default_value_t = 1.0)]
        reference_weight: f64,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
    /// Evaluate a given geometry against a session.
    Evaluate {
        /// System-config YAML with the geometry to evaluate.
        #[arg(long)]
        config: PathBuf,
        /// cflib session YAML or lhgeo stream log.
        session: PathBuf,
        /// JSON report to write.
        #[arg(long)]
        report: Option<PathBuf>,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
    /// Simulate a session with known ground truth.
    Simulate {
        /// Scene preset.
        #[arg(long, value_enum, default_value = "a")]
        preset: Preset,
        /// Random seed (default: the preset's).
        #[arg(long)]
        seed: Option<u64>,
        /// Number of space samples (default: the preset's).
        #[arg(long)]
        space_samples: Option<usize>,
        /// Number of verification samples (default: the preset's).
        #[arg(long)]
        verification_samples: Option<usize>,
        /// Noise σ, rad (default: the preset's).
        #[arg(long)]
        noise: Option<f64>,
        /// Noise domain (default: the preset's).
        #[arg(long, value_enum)]
        noise_domain: Option<NoiseDomainArg>,
        /// Packets averaged into each reference sample (origin, x-axis,
        /// xy-plane): their noise σ is divided by √N (default: the preset's, 1
        /// = single shot; cflib's averaging reader takes about 50).
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
        reference_averaging: Option<u32>,
        /// Keep one base station only (the lowest id that every reference
        /// sample sees), as a one-station setup would record the scene.
        #[arg(long)]
        single_station: bool,
        /// Session to write (`.jsonl` → stream log, else cflib session YAML).
        #[arg(long)]
        out: PathBuf,
        /// System config with the true geometry and calibrations.
        #[arg(long)]
        truth: PathBuf,
    },
    /// Import raw LH2 recordings (`full-rotation, …` text files) into a session.
    ImportRaw {
        /// System config with the calibrations of the base stations.
        #[arg(long)]
        calib: PathBuf,
        /// Static recording at the origin.
        #[arg(long)]
        origin: PathBuf,
        /// Static recording(s) on the +X axis.
        #[arg(long = "x-axis", num_args = 1..)]
        x_axis: Vec<PathBuf>,
        /// Static recordings on the floor plane.
        #[arg(long = "xy-plane", num_args = 1..)]
        xy_plane: Vec<PathBuf>,
        /// Recordings of the moving deck (grouped by the time window).
        #[arg(long, num_args = 1..)]
        space: Vec<PathBuf>,
        /// Recordings used only for verification.
        #[arg(long, num_args = 1..)]
        verification: Vec<PathBuf>,
        /// Session to write (`.jsonl` → stream log, else cflib session YAML).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
    /// Import Crazyflie µSD-card event logs (`lhAngle` events of the
    /// µSD-card deck) into a session: one role per log, static roles
    /// averaged, moving ones grouped by time.
    ImportUsd {
        /// Log at rest at the origin.
        #[arg(long)]
        origin: Option<PathBuf>,
        /// Log(s) at rest on the +X axis.
        #[arg(long = "x-axis", num_args = 1..)]
        x_axis: Vec<PathBuf>,
        /// Logs at rest on the floor plane.
        #[arg(long = "xy-plane", num_args = 1..)]
        xy_plane: Vec<PathBuf>,
        /// Logs of the moving deck.
        #[arg(long, num_args = 1..)]
        space: Vec<PathBuf>,
        /// Logs used only for verification.
        #[arg(long, num_args = 1..)]
        verification: Vec<PathBuf>,
        /// The system the logs were recorded with (the logs do not say;
        /// default: from --calib, else from the stations' rotation period).
        #[arg(long, value_enum)]
        system: Option<SystemArg>,
        /// System config of the recording: its systemType, and for LH2 the
        /// calibrations the raw angles are calibrated with (in f64) instead
        /// of taking the firmware's corrected angles.
        #[arg(long)]
        calib: Option<PathBuf>,
        /// Session to write (`.jsonl` → stream log, else cflib session YAML).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
    /// Convert between formats: session YAML ⇄ stream log, config v1/v2.
    Convert {
        /// Input (kind recognised from content).
        input: PathBuf,
        /// Output (`.jsonl` → stream log; `.yaml`/`.yml` → session or config YAML, as the input).
        output: PathBuf,
        /// Version of a written system config.
        #[arg(long, default_value = "1", value_parser = ["1", "2"])]
        config_version: String,
        #[command(flatten)]
        grouping: GroupingArgs,
    },
}

/// Everything that ends a run with exit status 2.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// A file's content is wrong.
    #[error("{}: {source}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong in it.
        source: FormatError,
    },
    /// A file cannot be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The session cannot be estimated (missing mandatory samples, …).
    #[error("{}: {source}", path.display())]
    Estimate {
        /// The session file.
        path: PathBuf,
        /// Why.
        source: lhgeo_geometry::estimate::EstimateError,
    },
    /// A bad combination of arguments.
    #[error("{0}")]
    Usage(String),
    /// The command needs code this build does not have.
    #[error("`{command}` is not available in this build: {why}")]
    NotAvailable {
        /// The subcommand.
        command: &'static str,
        /// What is missing.
        why: &'static str,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match commands::run(&cli) {
        Ok(code) => code,
        Err(e) => {
            // One line, whatever the underlying messages contain.
            let msg = e.to_string().replace(['\n', '\r'], " ");
            eprintln!("lhgeo: error: {msg}");
            ExitCode::from(2)
        }
    }
}
