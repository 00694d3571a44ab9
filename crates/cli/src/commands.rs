//! The subcommands.

use std::ops::ControlFlow;
use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use lhgeo_formats::{
    detect, import_raw, read_session, write_session_yaml, ConfigVersion, FileKind, GroupingOptions, RawInput,
    StreamLog, SystemConfigFile,
};
use lhgeo_geometry::describe::station_label;
use lhgeo_geometry::diagnostics::evaluate;
use lhgeo_geometry::estimate::{
    drive, estimate, EstimateError, EstimateOptions, Estimator, Progress as EstimateProgress,
};
use lhgeo_geometry::initial::InitialError;
use lhgeo_geometry::sim::{simulate, NoiseDomain, NoiseModel, SceneConfig};
use lhgeo_geometry::single::{single_bs_geometries, SingleBsGeometry};
use lhgeo_geometry::usable::{assess, assess_single_station, UsableLimits, Verdict};
use lhgeo_geometry::{SampleRole, Session, SystemConfig, SystemType};

use crate::output::{check_output_dir, read_text, write_all_atomic, write_atomic, Progress};
use crate::report;
use crate::{Cli, CliError, Command, NoiseDomainArg, Preset};

pub fn run(cli: &Cli) -> Result<ExitCode, CliError> {
    let result = run_command(cli);
    if let (Err(e), Command::Solve { session, out, report, .. }) = (&result, &cli.command) {
        after_failed_solve(session, out, report.as_deref(), e);
    }
    result
}

/// A `solve` that failed (exit status 2) leaves nothing an earlier run
/// wrote at its output paths to be taken for its own: a script that goes on
/// to use `--out` after a failure must not fly an old geometry. The earlier
/// configuration is removed and the report replaced by one that says why
/// (what a script reading `usable` expects: false, with the error); each on
/// stderr.
fn after_failed_solve(session: &Path, out: &Path, report: Option<&Path>, error: &CliError) {
    remove_stale_configs(session, &[out, &candidate_path(out)]);
    let Some(r) = report else { return };
    if let Some(why) = not_ours(r, session, |t| {
        serde_json::from_str::<serde_json::Value>(t).is_ok_and(|v| v["schema"] == "lhgeo-report")
    }) {
        eprintln!("lhgeo: {} left as it was: {why}", r.display());
        return;
    }
    let message = error.to_string().replace(['\n', '\r'], " ");
    let rep = report::of_failure("solve", &session.display().to_string(), message);
    match write_atomic(r, &(serde_json::to_string_pretty(&rep).unwrap_or_default() + "\n")) {
        Ok(()) => eprintln!("lhgeo: {}: the report of this failed run (usable: false, and the error)", r.display()),
        Err(e) => eprintln!("lhgeo: the report of this failed run could not be written: {e}"),
    }
}

/// Why the file at `path` (if there is one) is not an output of an earlier
/// run that this run may replace: it is `input`, or `is_ours` does not
/// recognise its content. `None`: absent, or ours to replace.
fn not_ours(path: &Path, input: &Path, is_ours: impl Fn(&str) -> bool) -> Option<&'static str> {
    if !path.exists() {
        return None;
    }
    let same = |a: &Path, b: &Path| a.canonicalize().ok().is_some_and(|a| b.canonicalize().ok() == Some(a));
    if same(path, input) {
        return Some("it is the input");
    }
    let text = std::fs::read(path).ok().and_then(|b| lhgeo_formats::text_of(&b).ok().map(str::to_string));
    if text.as_deref().is_some_and(is_ours) {
        None
    } else {
        Some("it is not what `lhgeo solve` writes there")
    }
}

/// Removes the system configurations an earlier run left at `outs` when
/// this run writes none there; anything else (the input, a file that is not
/// a configuration) stays. Says what it did on stderr.
fn remove_stale_configs(input: &Path, outs: &[&Path]) {
    for p in outs.iter().filter(|p| p.exists()) {
        if let Some(why) = not_ours(p, input, |t| detect(t).is_ok_and(|k| k == FileKind::SystemConfig)) {
            eprintln!("lhgeo: {} left as it was: {why}", p.display());
            continue;
        }
        match std::fs::remove_file(p) {
            Ok(()) => eprintln!(
                "lhgeo: removed {}: a configuration from an earlier run, not a result of this one",
                p.display()
            ),
            Err(e) => eprintln!("lhgeo: {}: an earlier run's configuration could not be removed: {e}", p.display()),
        }
    }
}

/// Where the second candidate of a one-station session goes, beside `out`.
fn candidate_path(out: &Path) -> std::path::PathBuf {
    out.with_file_name(format!(
        "{}.candidate-2.{}",
        out.file_stem().map(|s| s.to_string_lossy()).unwrap_or_default(),
        out.extension().map(|s| s.to_string_lossy()).unwrap_or("yaml".into())
    ))
}

fn run_command(cli: &Cli) -> Result<ExitCode, CliError> {
    let progress = Progress::new(cli.quiet);
    match &cli.command {
        Command::Solve { session, out, report, calib, reference_weight, force, limits, grouping } => {
            check_output_dir(out)?;
            if let Some(r) = report {
                check_output_dir(r)?;
            }
            let limits = limits.limits()?;
            let calib_file = calib.as_deref().map(read_config).transpose()?;
            let t = Instant::now();
            let (read, _) = progress.step(&format!("reading {}", session.display()), false, || {
                read_session_file(session, &grouping.options(), &progress)
            });
            let (sess, kind, recorded) = read?;
            let parse_ms = t.elapsed().as_secs_f64() * 1000.0;
            progress.note(format!(
                "{}: {} samples ({}), {} base station{}",
                session.display(),
                sess.samples.len(),
                kind.name(),
                count_bs(&sess),
                if count_bs(&sess) == 1 { "" } else { "s" }
            ));
            let system = system_of(session, recorded, calib.as_deref().zip(calib_file.as_ref()))?;
            let t = Instant::now();
            let mut last_print = Instant::now();
            let mut last_stage = None;
            let mut on_progress = |p: &EstimateProgress| {
                let slow = t.elapsed().as_secs_f64() > 1.0;
                if slow && (last_stage != Some(p.stage) || last_print.elapsed().as_secs_f64() > 1.0) {
                    let mut msg = format!("{:?}: iteration {}, round {}", p.stage, p.iteration, p.round);
                    if let Some(c) = p.cost {
                        msg += &format!(", cost {c:.4e}");
                    }
                    if let Some(sg) = p.sigma_rad {
                        msg += &format!(", σ̂ {sg:.2e} rad");
                    }
                    progress.note(format!("{msg} ({:.1} s)", t.elapsed().as_secs_f64()));
                    last_print = Instant::now();
                    last_stage = Some(p.stage);
                }
                ControlFlow::Continue(())
            };
            let reference_weight = *reference_weight;
            if !(reference_weight.is_finite() && reference_weight > 0.0) {
                return Err(CliError::Usage(format!("--reference-weight must be > 0, got {reference_weight}")));
            }
            let mut options = EstimateOptions { reference_sample_weight: reference_weight, ..Default::default() };
            options.motion.model = grouping.motion_choice();
            let calibrations = calib_file.map(|c| c.calibs).unwrap_or_default();
            let solution = match estimate(&sess, &options, &mut on_progress) {
                Ok(s) => s,
                Err(EstimateError::Initial(InitialError::SingleBaseStation { .. })) => {
                    let single = SingleRun { session, kind, out, report: report.as_deref(), force: *force, parse_ms };
                    return solve_single_station(&sess, &single, &options, &limits, system, calibrations, &progress);
                }
                Err(e) => return Err(CliError::Estimate { path: session.clone(), source: e }),
            };
            let total_ms = t.elapsed().as_secs_f64() * 1000.0;
            let verdict = assess(&solution, None, &limits);
            let rep = report::of_solution(
                &sess,
                &session.display().to_string(),
                kind.name(),
                &solution,
                &verdict,
                system.info(),
                report::Millis { parse: parse_ms, total: total_ms },
            );
            let config = SystemConfig {
                system_type: system.system_type,
                geometries: solution.world_from_bs.clone(),
                calibrations,
            };
            let report_text = serde_json::to_string_pretty(&rep).unwrap_or_default() + "\n";
            let config_text = lhgeo_formats::write_system_config(&config);
            let write_config = verdict.is_usable() || *force;
            let mut outputs: Vec<(&Path, &str)> = Vec::new();
            if write_config {
                outputs.push((out, &config_text));
            }
            if let Some(r) = report {
                outputs.push((r, &report_text));
            }
            write_all_atomic(&outputs)?;
            progress.note(format!(
                "{} base stations, {} of {} samples used, {}, {} — {:.0} ms{}",
                rep.base_stations.len(),
                rep.samples.used,
                rep.samples.total,
                system.describe(),
                rep.termination,
                total_ms,
                if write_config { format!(" → {}", out.display()) } else { String::new() }
            ));
            if let Some(m) = &rep.motion {
                if m.timed_samples > 0 {
                    let speed = m
                        .speed_m_s
                        .as_ref()
                        .map_or(String::new(), |s| format!(", deck speed mean {:.2} m/s (max {:.2})", s.mean, s.max));
                    let window =
                        m.median_window_s.map_or(String::new(), |w| format!(", samples span {:.1} ms", w * 1e3));
                    progress.note(format!(
                        "motion model: {} ({}: {} of {} timed samples not explained by a static pose){}{}; {} samples moving",
                        m.model, m.decided_by, m.samples_needing_motion, m.timed_samples, speed, window, m.moving_samples
                    ));
                }
            }
            for w in &rep.warnings {
                progress.note(format!("warning: {w}"));
            }
            // a solve of several stations has no second candidate: one an
            // earlier one-station run left beside --out would pass for this run's
            remove_stale_configs(session, &[&candidate_path(out)]);
            Ok(verdict_exit(&verdict, session, &[out], *force))
        }
        Command::Suggest { session, spacing, height, top, reference_weight, grouping } => {
            if !(spacing.is_finite() && *spacing >= 0.05) {
                return Err(CliError::Usage(format!("--spacing must be at least 0.05 m, got {spacing}")));
            }
            if !(reference_weight.is_finite() && *reference_weight > 0.0) {
                return Err(CliError::Usage(format!("--reference-weight must be > 0, got {reference_weight}")));
            }
            let (read, _) = progress.step(&format!("reading {}", session.display()), false, || {
                read_session_file(session, &grouping.options(), &progress)
            });
            let (sess, _, _) = read?;
            let mut options = EstimateOptions { reference_sample_weight: *reference_weight, ..Default::default() };
            options.motion.model = grouping.motion_choice();
            let estimate_error = |e| CliError::Estimate { path: session.clone(), source: e };
            let mut est = Estimator::new(sess, options).map_err(estimate_error)?;
            let (solved, _) = progress.step("solving", true, || drive(&mut est, &mut |_| ControlFlow::Continue(())));
            solved.map_err(estimate_error)?;
            let Some(sol) = est.solution() else { return Err(estimate_error(EstimateError::NotFinished)) };
            // the area the samples cover, half a metre around it
            let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
            for p in sol.world_from_cf.values() {
                for k in 0..2 {
                    lo[k] = lo[k].min(p.translation.vector[k] - 0.5);
                    hi[k] = hi[k].max(p.translation.vector[k] + 0.5);
                }
            }
            let steps = |k: usize| ((hi[k] - lo[k]) / spacing).floor().max(0.0) as usize;
            let points = (steps(0) + 1).saturating_mul(steps(1) + 1);
            if points > 40_000 {
                return Err(CliError::Usage(format!(
                    "--spacing {spacing} m gives {points} grid points over {:.1} × {:.1} m (at most 40000): use a larger spacing",
                    hi[0] - lo[0],
                    hi[1] - lo[1]
                )));
            }
            let grid: Vec<lhgeo_geometry::Pose> = (0..=steps(0))
                .flat_map(|i| (0..=steps(1)).map(move |j| (i, j)))
                .map(|(i, j)| {
                    lhgeo_geometry::Pose::translation(lo[0] + i as f64 * spacing, lo[1] + j as f64 * spacing, *height)
                })
                .collect();
            let (ranked, _) = progress.step("ranking candidate samples", grid.len() > 400, || {
                est.suggest_samples(&grid, &lhgeo_geometry::sim::Visibility::default())
            });
            let ranked = ranked.map_err(estimate_error)?;
            let Some(first) = ranked.first() else {
                println!("no position on the grid is seen by two stations");
                return Ok(ExitCode::from(1));
            };
            let worst = |m: &std::collections::BTreeMap<lhgeo_geometry::BsId, f64>| {
                m.iter().map(|(b, s)| (*b, *s)).max_by(|a, b| a.1.total_cmp(&b.1))
            };
            if let Some((b, s)) = worst(&first.position_sigma_now_m) {
                println!("weakest station now: {} (position σ {:.3} mm)", station_label(b), s * 1e3);
            }
            for (k, r) in ranked.iter().take(*top).enumerate() {
                let p = r.world_from_cf.translation.vector;
                let seen: Vec<String> = r.visible.iter().map(|b| station_label(*b)).collect();
                let (b, after) = worst(&r.position_sigma_after_m).unwrap_or((0, 0.0));
                println!(
                    "{:>2}. x {:.2} y {:.2} z {:.2} m: weakest station {} at {:.3} mm after it (seen by {})",
                    k + 1,
                    p.x,
                    p.y,
                    p.z,
                    station_label(b),
                    after * 1e3,
                    seen.join(", ")
                );
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Evaluate { config, session, report, grouping } => {
            let t = Instant::now();
            let cfg = read_config(config)?.to_system_config();
            let (read, _) = progress.step(&format!("reading {}", session.display()), false, || {
                read_session_file(session, &grouping.options(), &progress)
            });
            let (sess, kind, recorded) = read?;
            let parse_ms = t.elapsed().as_secs_f64() * 1000.0;
            if cfg.geometries.is_empty() {
                return Err(CliError::Format {
                    path: config.clone(),
                    source: lhgeo_formats::FormatError::NoData { what: "no `geos` in the configuration".into() },
                });
            }
            let t = Instant::now();
            let (ev, _) = progress.step("evaluating", sess.samples.len() > 5000, || evaluate(&sess, &cfg.geometries));
            let total_ms = t.elapsed().as_secs_f64() * 1000.0;
            let mut rep = report::of_evaluation(
                &sess,
                &session.display().to_string(),
                &config.display().to_string(),
                kind.name(),
                &cfg.geometries,
                &ev,
                report::Millis { parse: parse_ms, total: total_ms },
            );
            if let Some(r) = recorded.filter(|r| *r != cfg.system_type) {
                rep.warnings.push(format!(
                    "the session was recorded with {}, the configuration is for {}",
                    report::system_type_name(r),
                    report::system_type_name(cfg.system_type)
                ));
            }
            if let Some(r) = report {
                write_atomic(r, &(serde_json::to_string_pretty(&rep).unwrap_or_default() + "\n"))?;
            }
            let fmt_opt = |x: Option<f64>, unit: &str| x.map_or("n/a".to_string(), |v| format!("{v:.3e} {unit}"));
            progress.note(format!(
                "{} of {} samples evaluated; residual RMS {}; crossing-beam mean {}",
                rep.samples.used,
                rep.samples.total,
                fmt_opt(rep.residual_rms_rad, "rad"),
                fmt_opt(rep.crossing_beam_m.as_ref().map(|s| s.mean), "m")
            ));
            for w in &rep.warnings {
                progress.note(format!("warning: {w}"));
            }
            // `usable` is not evaluate's to judge (report docs): exit 0 when something was evaluated
            Ok(if rep.samples.used > 0 { ExitCode::SUCCESS } else { ExitCode::from(1) })
        }
        Command::Simulate {
            preset,
            seed,
            space_samples,
            verification_samples,
            noise,
            noise_domain,
            reference_averaging,
            single_station,
            out,
            truth,
        } => {
            let mut cfg = match preset {
                Preset::A => SceneConfig::preset_a(),
                Preset::B => SceneConfig::preset_b(),
                Preset::C => SceneConfig::preset_c(),
                Preset::Outliers => SceneConfig::preset_outliers(),
                Preset::MultiRoom => SceneConfig::preset_multi_room(),
                Preset::Bs16 => SceneConfig::preset_16_bs(space_samples.unwrap_or(2000)),
            };
            if let Some(s) = seed {
                cfg.seed = *s;
            }
            if let Some(n) = space_samples {
                cfg.space_samples = *n;
            }
            if let Some(n) = verification_samples {
                cfg.verification_samples = *n;
            }
            if let Some(sigma) = noise {
                if !(sigma.is_finite() && *sigma >= 0.0) {
                    return Err(CliError::Usage(format!("--noise must be a finite σ ≥ 0 rad, got {sigma}")));
                }
                cfg.noise.sigma = *sigma;
            }
            if let Some(n) = reference_averaging {
                cfg.reference_averaging = *n as usize;
            }
            if let Some(d) = noise_domain {
                cfg.noise = NoiseModel {
                    sigma: cfg.noise.sigma,
                    domain: match d {
                        NoiseDomainArg::Lh1 => NoiseDomain::Lh1,
                        NoiseDomainArg::Lh2 => NoiseDomain::Lh2,
                    },
                };
            }
            let (mut sim, _) = progress.step("simulating", false, || simulate(&cfg));
            if *single_station {
                let (session, bs) = lhgeo_geometry::sim::single_station_session(&sim.session).ok_or_else(|| {
                    CliError::Usage("--single-station: no base station sees every reference sample".into())
                })?;
                sim.session = session;
                sim.scene.world_from_bs.retain(|b, _| *b == bs);
                sim.scene.calibrations.retain(|b, _| *b == bs);
            }
            // noise on the LH1 angles is what an LH1 system measures (two
            // perpendicular sweeps), on the two sweep angles an LH2 system's
            let system_type = match cfg.noise.domain {
                NoiseDomain::Lh1 => SystemType::Lh1,
                _ => SystemType::Lh2,
            };
            let truth_cfg = SystemConfig {
                system_type,
                geometries: sim.scene.world_from_bs.clone(),
                calibrations: sim.scene.calibrations.clone(),
            };
            let session_text = if is_jsonl(out) {
                let mut log = StreamLog::from_session(&sim.session);
                log.header.system_type = Some(system_type);
                log.to_jsonl()
            } else {
                session_text(&sim.session, out)?
            };
            let truth_text = SystemConfigFile::from_system_config(&truth_cfg, ConfigVersion::V1).to_yaml();
            write_all_atomic(&[(out.as_path(), session_text.as_str()), (truth.as_path(), truth_text.as_str())])?;
            progress.note(format!(
                "simulated {} samples, {} base stations → {}, truth → {}",
                sim.session.samples.len(),
                truth_cfg.geometries.len(),
                out.display(),
                truth.display()
            ));
            Ok(ExitCode::SUCCESS)
        }
        Command::ImportRaw { calib, origin, x_axis, xy_plane, space, verification, out, grouping } => {
            if x_axis.is_empty() || xy_plane.is_empty() {
                return Err(CliError::Usage("import-raw needs --x-axis and at least one --xy-plane file".into()));
            }
            let calibs = read_config(calib)?.calibs;
            let mut files: Vec<(&Path, SampleRole)> = vec![(origin.as_path(), SampleRole::Origin)];
            files.extend(x_axis.iter().map(|p| (p.as_path(), SampleRole::XAxis)));
            files.extend(xy_plane.iter().map(|p| (p.as_path(), SampleRole::XyPlane)));
            files.extend(space.iter().map(|p| (p.as_path(), SampleRole::Space)));
            files.extend(verification.iter().map(|p| (p.as_path(), SampleRole::Verification)));
            let mut texts = Vec::new();
            for (p, _) in &files {
                let t = read_text(p)?;
                if !lhgeo_formats::raw::looks_like_raw_lh2(&t) {
                    return Err(CliError::Format {
                        path: p.to_path_buf(),
                        source: lhgeo_formats::FormatError::UnknownFormat {
                            reason: "no `full-rotation, …` data line in the first 50 lines: not a raw LH2 recording"
                                .into(),
                        },
                    });
                }
                texts.push(t);
            }
            let names: Vec<String> = files.iter().map(|(p, _)| p.display().to_string()).collect();
            let inputs: Vec<RawInput> = files
                .iter()
                .zip(&texts)
                .zip(&names)
                .map(|(((_, role), text), name)| RawInput { name, text, role: *role })
                .collect();
            let opts = grouping.options();
            if is_jsonl(out) {
                // a stream log keeps every packet with its time: the reader groups them
                let (result, _) = progress
                    .step("importing raw recordings", true, || lhgeo_formats::import_raw_stream_log(&inputs, &calibs));
                let (mut log, reports) = result.map_err(|e| raw_error(&files, &names, out, e))?;
                for r in &reports {
                    progress.note(format!(
                        "{}: {} rotations, {} other lines skipped",
                        r.name, r.rotations, r.skipped_lines
                    ));
                }
                // raw `full-rotation` recordings are LH2 sweeps by definition
                log.header.system_type.get_or_insert(SystemType::Lh2);
                let (session, _) = log.to_session(&opts);
                write_atomic(out, &log.to_jsonl())?;
                progress.note(format!(
                    "{} packets, {} samples as grouped now → {}",
                    log.packets().len(),
                    session.samples.len(),
                    out.display()
                ));
                return Ok(ExitCode::SUCCESS);
            }
            // a cflib session keeps no packet times (the static model), so its
            // samples get the static model's window unless one is given
            let opts = lhgeo_formats::GroupingOptions { auto_window: false, ..opts };
            let (result, _) = progress.step("importing raw recordings", true, || import_raw(&inputs, &calibs, &opts));
            let (session, reports) = result.map_err(|e| raw_error(&files, &names, out, e))?;
            for r in &reports {
                let mut msg = format!(
                    "{}: {} rotations, {} other lines skipped, {} sample(s)",
                    r.name, r.rotations, r.skipped_lines, r.samples
                );
                if !r.malformed.is_empty() {
                    msg += &format!(
                        ", {} malformed lines skipped (first: line {}: {})",
                        r.malformed.len(),
                        r.malformed[0].0,
                        r.malformed[0].1
                    );
                }
                if !r.uncalibrated_bs.is_empty() {
                    msg += &format!(", no calibration for BS {:?} (unused)", r.uncalibrated_bs);
                }
                progress.note(msg);
            }
            write_atomic(out, &session_text(&session, out)?)?;
            progress.note(format!("{} samples → {}", session.samples.len(), out.display()));
            Ok(ExitCode::SUCCESS)
        }
        Command::ImportUsd { origin, x_axis, xy_plane, space, verification, system, calib, out, grouping } => {
            let files = crate::usd::UsdFiles { origin: origin.as_deref(), x_axis, xy_plane, space, verification };
            crate::usd::import_usd(&files, *system, calib.as_deref(), out, &grouping.options(), &progress)
        }
        Command::Convert { input, output, config_version, grouping } => {
            // a binary µSD log fails as text: say what reads it instead
            if std::fs::read(input).is_ok_and(|b| lhgeo_formats::looks_like_usd_log(&b)) {
                return Err(CliError::Usage(format!(
                    "{}: µSD-card event logs are imported with roles: use `lhgeo import-usd --space {}` (or --origin, …)",
                    input.display(),
                    input.display()
                )));
            }
            let text = read_text(input)?;
            let kind = detect(&text).map_err(|source| CliError::Format { path: input.clone(), source })?;
            let out_text = match kind {
                FileKind::SystemConfig => {
                    if is_jsonl(output) {
                        return Err(CliError::Usage(format!(
                            "{}: a system configuration converts only to YAML, not to a stream log",
                            output.display()
                        )));
                    }
                    let mut f = SystemConfigFile::parse(&text)
                        .map_err(|source| CliError::Format { path: input.clone(), source })?;
                    f.version = if config_version == "2" { ConfigVersion::V2 } else { ConfigVersion::V1 };
                    f.to_yaml()
                }
                FileKind::StreamLog if is_jsonl(output) => StreamLog::parse(&text)
                    .map_err(|source| CliError::Format { path: input.clone(), source })?
                    .to_jsonl(),
                FileKind::StreamLog | FileKind::CflibSession => {
                    let (session, recorded) = read_session_text(input, &text, &grouping.options(), &progress)?;
                    if is_jsonl(output) {
                        let mut log = StreamLog::from_session(&session);
                        log.header.system_type = recorded;
                        log.to_jsonl()
                    } else {
                        if let Some(t) = recorded.filter(|t| *t != SystemType::Lh2) {
                            progress.note(format!(
                                "warning: {} was recorded with {}; cflib's session YAML has no system type, so `solve` of {} assumes LH2 unless --calib says otherwise",
                                input.display(),
                                report::system_type_name(t),
                                output.display()
                            ));
                        }
                        session_text(&session, output)?
                    }
                }
                FileKind::RawLh2 => {
                    return Err(CliError::Usage(format!(
                        "{}: raw LH2 recordings need calibrations and roles: use `lhgeo import-raw`",
                        input.display()
                    )))
                }
                FileKind::UsdLog => {
                    return Err(CliError::Usage(format!(
                        "{}: use `lhgeo import-usd` for µSD-card logs",
                        input.display()
                    )))
                }
            };
            write_atomic(output, &out_text)?;
            progress.note(format!("{} ({}) → {}", input.display(), kind.name(), output.display()));
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// An import error, pointed at the raw file its message names (else at `out`).
fn raw_error(
    files: &[(&Path, SampleRole)],
    names: &[String],
    out: &Path,
    source: lhgeo_formats::FormatError,
) -> CliError {
    let message = source.to_string();
    let path = files
        .iter()
        .zip(names)
        .find(|(_, n)| message.contains(n.as_str()))
        .map_or_else(|| out.to_path_buf(), |((p, _), _)| p.to_path_buf());
    CliError::Format { path, source }
}

fn is_jsonl(p: &Path) -> bool {
    p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("jsonl"))
}

/// The text of a session for an output path (`.jsonl` → stream log, else cflib YAML).
fn session_text(session: &Session, out: &Path) -> Result<String, CliError> {
    if is_jsonl(out) {
        Ok(StreamLog::from_session(session).to_jsonl())
    } else {
        write_session_yaml(session).map_err(|source| CliError::Format { path: out.to_path_buf(), source })
    }
}

/// What `solve` needs to finish a one-station session.
struct SingleRun<'a> {
    session: &'a Path,
    kind: FileKind,
    out: &'a Path,
    report: Option<&'a Path>,
    force: bool,
    parse_ms: f64,
}

/// A session that sees one base station: cflib refuses it, we compute both
/// candidate geometries (crate docs of `lhgeo_geometry::single`): the more
/// plausible one for `out`, the other for `<stem>.candidate-2.yaml` beside
/// it. The pick is a guess, so the result is never usable: the report is
/// written (with both candidates), the configurations only with `--force`.
fn solve_single_station(
    sess: &Session,
    run: &SingleRun<'_>,
    options: &EstimateOptions,
    limits: &UsableLimits,
    system: System,
    calibrations: std::collections::BTreeMap<lhgeo_geometry::BsId, lhgeo_geometry::Calibration>,
    progress: &Progress,
) -> Result<ExitCode, CliError> {
    let t = Instant::now();
    let out = run.out;
    let geos = single_bs_geometries(sess, options.reference_distance_m)
        .map_err(|e| CliError::Usage(format!("{}: single base station: {e}", run.session.display())))?;
    let second = candidate_path(out);
    let texts: Vec<String> = geos
        .iter()
        .map(|g| {
            lhgeo_formats::write_system_config(&SystemConfig {
                system_type: system.system_type,
                geometries: [(g.bs, g.world_from_bs)].into_iter().collect(),
                calibrations: calibrations.clone(),
            })
        })
        .collect();
    let paths = [out, second.as_path()];
    let verdict = assess_single_station(&geos, limits);
    let candidates: Vec<(SingleBsGeometry, String)> =
        geos.iter().cloned().zip(paths.iter().map(|p| p.display().to_string())).collect();
    let rep = report::of_single_station(
        sess,
        &run.session.display().to_string(),
        run.kind.name(),
        &candidates,
        &verdict,
        system.info(),
        report::Millis { parse: run.parse_ms, total: t.elapsed().as_secs_f64() * 1000.0 },
    );
    let report_text = serde_json::to_string_pretty(&rep).unwrap_or_default() + "\n";
    let mut outputs: Vec<(&Path, &str)> = Vec::new();
    if verdict.is_usable() || run.force {
        outputs.extend(paths.iter().copied().zip(texts.iter().map(|t| t.as_str())));
    }
    if let Some(r) = run.report {
        outputs.push((r, &report_text));
    }
    write_all_atomic(&outputs)?;
    progress.note(format!(
        "only {} is seen: {} candidate geometries (one station cannot resolve the mirror ambiguity), {}",
        station_label(geos.first().map_or(0, |g| g.bs)),
        geos.len(),
        system.describe()
    ));
    for (g, p) in geos.iter().zip(paths) {
        let t = g.world_from_bs.translation.vector;
        progress.note(format!(
            "  {}: position ({:.3}, {:.3}, {:.3}) m, reference decks tilted up to {:.2}° from the floor → {}",
            if std::ptr::eq(p, out) { "more plausible" } else { "alternative" },
            t.x,
            t.y,
            t.z,
            g.floor_tilt_rad.to_degrees(),
            p.display()
        ));
    }
    Ok(verdict_exit(&verdict, run.session, &paths, run.force))
}

/// Exit 0 when usable; else one `lhgeo: not usable: …` line per reason,
/// what became of the configurations `outs` (the first is `--out`), and
/// exit 1 (also with `--force`: the status says whether the result is
/// usable, `--force` only whether it is written). Not written, a
/// configuration an earlier run left there is removed: it would pass for
/// this run's.
fn verdict_exit(verdict: &Verdict, session: &Path, outs: &[&Path], force: bool) -> ExitCode {
    if verdict.is_usable() {
        return ExitCode::SUCCESS;
    }
    for r in &verdict.reasons {
        eprintln!("lhgeo: not usable: {r}");
    }
    let out = outs.first().map_or_else(String::new, |o| o.display().to_string());
    if force {
        eprintln!("lhgeo: --force: {out} written although the result is not usable");
    } else {
        eprintln!("lhgeo: {out} not written (use --force to write it anyway)");
        remove_stale_configs(session, outs);
    }
    ExitCode::from(1)
}

/// The Lighthouse system a configuration is written for.
#[derive(Clone, Copy, Debug)]
struct System {
    system_type: SystemType,
    from: &'static str,
}

impl System {
    fn info(&self) -> report::SystemInfo {
        report::SystemInfo { system_type: report::system_type_name(self.system_type), from: self.from }
    }

    fn describe(&self) -> String {
        let why = match self.from {
            "session" => "as recorded",
            "calib" => "from --calib",
            _ => "the session does not say; cflib's default",
        };
        format!("{} ({why})", report::system_type_name(self.system_type))
    }
}

/// The system type: the session's (a stream log records it), else the
/// `--calib` file's, else LH2 (cflib's default). A session and a `--calib`
/// file that disagree are an error: the calibrations of one system are
/// meaningless for the other.
fn system_of(
    session: &Path,
    recorded: Option<SystemType>,
    calib: Option<(&Path, &SystemConfigFile)>,
) -> Result<System, CliError> {
    match (recorded, calib) {
        (Some(r), Some((path, c))) if r != c.system_type => Err(CliError::Usage(format!(
            "{} was recorded with {}, but --calib {} is a {} configuration (systemType): use calibrations of the same system",
            session.display(),
            report::system_type_name(r),
            path.display(),
            report::system_type_name(c.system_type)
        ))),
        (Some(r), _) => Ok(System { system_type: r, from: "session" }),
        (None, Some((_, c))) => Ok(System { system_type: c.system_type, from: "calib" }),
        (None, None) => Ok(System { system_type: SystemType::Lh2, from: "default" }),
    }
}

pub fn read_config(path: &Path) -> Result<SystemConfigFile, CliError> {
    let text = read_text(path)?;
    SystemConfigFile::parse(&text).map_err(|source| CliError::Format { path: path.to_path_buf(), source })
}

/// A session from its text, and its system type when the format records it
/// (a stream log's header; cflib's session YAML has none).
fn read_session_text(
    path: &Path,
    text: &str,
    opts: &GroupingOptions,
    progress: &Progress,
) -> Result<(Session, Option<SystemType>), CliError> {
    let fmt = |source| CliError::Format { path: path.to_path_buf(), source };
    let no_samples = |what: String| fmt(lhgeo_formats::FormatError::NoData { what });
    if detect(text).map_err(fmt)? == FileKind::StreamLog {
        let log = StreamLog::parse(text).map_err(fmt)?;
        let (session, marks) = log.to_session(opts);
        // an empty session is no session: every command would otherwise
        // carry on with nothing (an empty conversion, an evaluation of nothing)
        if session.samples.is_empty() {
            let packets = log.packets().len();
            return Err(no_samples(match marks.iter().find_map(|m| m.problem.as_ref().map(|p| (m, p))) {
                None => format!(
                    "no samples: the log has {} sample marks to group its {packets} angle packets into",
                    marks.len()
                ),
                Some((m, p)) => format!(
                    "no samples: none of its {} sample marks gave a sample (first: {} mark at {:.3}–{:.3} s: {p})",
                    marks.len(),
                    report::role_name(m.mark.role),
                    m.mark.start_s,
                    m.mark.end_s
                ),
            }));
        }
        for m in marks.iter().filter(|m| m.problem.is_some()) {
            progress.note(format!(
                "{}: sample mark {:?} at {:.3}–{:.3} s gave no sample: {}",
                path.display(),
                m.mark.role,
                m.mark.start_s,
                m.mark.end_s,
                m.problem.as_deref().unwrap_or_default()
            ));
        }
        if log.skipped_records > 0 {
            progress.note(format!("{}: {} records of unknown kind skipped", path.display(), log.skipped_records));
        }
        Ok((session, log.header.system_type))
    } else {
        let (session, _) = read_session(text, opts).map_err(fmt)?;
        if session.samples.is_empty() {
            return Err(no_samples(
                "no samples: the session has no origin, x-axis, xy-plane, space or verification sample".into(),
            ));
        }
        Ok((session, None))
    }
}

/// Read a session file (cflib YAML or stream log): the session, its kind
/// and its system type if the file records one.
pub fn read_session_file(
    path: &Path,
    opts: &GroupingOptions,
    progress: &Progress,
) -> Result<(Session, FileKind, Option<SystemType>), CliError> {
    let text = read_text(path)?;
    let kind = detect(&text).map_err(|source| CliError::Format { path: path.to_path_buf(), source })?;
    let (session, system_type) = read_session_text(path, &text, opts, progress)?;
    Ok((session, kind, system_type))
}

fn count_bs(s: &Session) -> usize {
    s.samples.iter().flat_map(|x| x.angles.keys()).collect::<std::collections::BTreeSet<_>>().len()
}
