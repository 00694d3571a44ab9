//! Benchmark against Bitcraze's positioning_dataset (not in CI: the data has
//! no licence and is not in the repository; see
//! tools/positioning-dataset/README.md for how to get a copy).
//!
//! For each recording (`data/<scenario>/logNN` with its `mocapNN.npy`):
//! read the µSD log (lhgeo_formats::usd_log), group it as the CLI does,
//! solve the geometry from the recording alone, and compare the deck
//! trajectory the solution implies with the motion-capture truth after a
//! similarity alignment (Umeyama). The recording has no origin, x-axis or
//! floor sample, so the frame is fixed by a gauge chosen from the data
//! itself: the first sample is the origin, the samples at 1/3 and at 2/3 and
//! the end of the recording are the x-axis and floor samples. They are
//! ordinary moving samples (weight 1, static model), so they fix the frame
//! and add no information; the comparison is made in the raw frame, whose
//! scale comes from the deck's sensor spacing alone, so the similarity's
//! scale says how well that scale was found (1 = exact) and the rigid
//! alignment's error includes it.
//!
//! Time alignment as the dataset's `temporal_alignment.py` does it: the
//! active-marker deck's on/off events (`activeMarkerModeChanged`) against
//! the first and last mocap frames give offset and clock rate; the start
//! and end are then refined over ±100 ms (5 ms steps) for the smallest mean
//! error. Each trajectory gets its own search.
//!
//! Trajectories compared, on the same samples:
//! * `lhgeo poses`: the solver's per-sample poses (motion model: the pose
//!   at the mean time of the sample's packets);
//!   split into the samples where every station was seen at least twice
//!   and those where one was seen once (whether the motion model can tell
//!   such a sample's motion from the geometry: see
//!   `lhgeo_geometry::estimate::twist_supported`;
//!   `LHGEO_MIN_PACKETS_PER_STATION=2` gives those samples one static pose);
//! * `lhgeo beams`: crossing beams of each sample with lhgeo's geometry
//!   (the sample re-localised with the geometry fixed);
//! * `static poses`, `static beams`: the same with every sample solved as
//!   one static pose (`--motion static`, cflib's model);
//! * `fw-angle beams` (LH2): `lhgeo beams` from the firmware's corrected
//!   angles (its float calibration) instead of the raw angles calibrated in f64;
//! * `cfclient beams`: the same with the geometry cfclient estimated
//!   (the dataset's `system-config.yaml`);
//! * `firmware`: the firmware's own crossing-beam positions (`lhCrossingBeam`
//!   events, cfclient's geometry), what the dataset's paper reports, or its
//!   state estimate (`fixedFrequency`) in the Kalman recordings.
//!
//! ```text
//! LHGEO_POSITIONING_DATASET=/path/to/copy cargo run --release -p lhgeo-cli --example positioning_dataset [-- lh2_crossingBeam_move/log00 …]
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use lhgeo_formats::usd_log::{angle_packets, UsdAngleSource, UsdLog};
use lhgeo_formats::{GroupingOptions, SampleMark, StreamLog, StreamLogHeader, StreamRecord, SystemConfigFile};
use lhgeo_geometry::diagnostics::crossing_beam;
use lhgeo_geometry::estimate::{estimate, EstimateOptions, MotionChoice, Solution};
use lhgeo_geometry::{BsId, Pose, SampleRole, SystemType};
use nalgebra::{Matrix3, Point3, Vector3};

const ENV: &str = "LHGEO_POSITIONING_DATASET";

fn main() {
    let Some(root) = std::env::var_os(ENV).map(PathBuf::from) else {
        println!(
            "skipped: {ENV} is not set. The dataset is not in the repository (no licence); \
             tools/positioning-dataset/README.md says how to get a copy and run this."
        );
        return;
    };
    let data = if root.join("data").is_dir() { root.join("data") } else { root.clone() };
    let mut wanted: Vec<String> = std::env::args().skip(1).collect();
    if wanted.is_empty() {
        wanted = recordings(&data);
    }
    if wanted.is_empty() {
        println!("skipped: no data/<scenario>/logNN with a mocapNN.npy under {}", root.display());
        return;
    }
    println!(
        "{:<34} {:>3} {:>5} {:>5} {:>6} {:>7} | {:<15} {:>6} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "recording",
        "sys",
        "sets",
        "smpl",
        "win ms",
        "solve s",
        "trajectory",
        "scale",
        "rms cm",
        "med cm",
        "p95 cm",
        "rig rms",
        "rig med"
    );
    let mut recs = Vec::new();
    for name in &wanted {
        match run(&data, name) {
            Ok(r) => recs.push(r),
            Err(e) => println!("{name:<34} error: {e}"),
        }
    }
    // held out: each recording's samples re-localised with the geometry
    // solved from another recording of the same setup (the same
    // system-config.yaml), the one with the most samples
    for k in 0..recs.len() {
        let donor = (0..recs.len())
            .filter(|&j| j != k && recs[j].moving && recs[j].setup == recs[k].setup)
            .max_by_key(|&j| recs[j].samples.len());
        if let (true, Some(j)) = (recs[k].moving, donor) {
            let traj: Vec<(f64, Point3<f64>)> = recs[k]
                .samples
                .iter()
                .filter_map(|(t, a)| crossing_beam(&recs[j].geometry, a).map(|c| (*t, c.position)))
                .collect();
            let row = stats_row("held-out beams", compare(&traj, &recs[k].mocap, &recs[k].clock))
                + &format!(" geometry of {}", recs[j].name);
            recs[k].rows.insert(2, row);
        }
    }
    for r in &recs {
        for (k, row) in r.rows.iter().enumerate() {
            let head = if k == 0 { r.head.as_str() } else { "" };
            println!("{head:<64} | {row}");
        }
    }
}

/// Every `logNN` with a `mocapNN.npy` beside it in a directory with a
/// `system-config.yaml` (the Lighthouse recordings; the flow-deck ones have
/// none), as `scenario/logNN`.
fn recordings(data: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let Ok(dirs) = std::fs::read_dir(data) else { return out };
    let mut dirs: Vec<PathBuf> = dirs.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()).collect();
    dirs.sort();
    for d in dirs.into_iter().filter(|d| d.join("system-config.yaml").is_file()) {
        for k in 0..100 {
            let log = d.join(format!("log{k:02}"));
            if log.is_file() && d.join(format!("mocap{k:02}.npy")).is_file() {
                out.push(format!("{}/log{k:02}", d.file_name().unwrap_or_default().to_string_lossy()));
            }
        }
    }
    out
}

/// One recording: its table rows, and what the held-out comparison needs.
struct Rec {
    name: String,
    head: String,
    rows: Vec<String>,
    /// The system-config.yaml text: recordings with the same one share a setup.
    setup: String,
    /// Whether the deck moved (the mocap spans more than 30 cm).
    moving: bool,
    /// lhgeo's geometry in its raw frame.
    geometry: BTreeMap<BsId, Pose>,
    /// Time and angles of every sample the solver used.
    samples: Vec<(f64, BTreeMap<BsId, lhgeo_geometry::BsVectors>)>,
    mocap: Vec<(f64, Point3<f64>)>,
    clock: Clock,
}

fn stats_row(label: &str, c: Option<Comparison>) -> String {
    match c {
        Some(c) => format!(
            "{label:<15} {:>6.3} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2}   ({} points, {:+.0}/{:+.0} ms)",
            c.scale,
            c.sim.0 * 100.0,
            c.sim.1 * 100.0,
            c.sim.2 * 100.0,
            c.rigid.0 * 100.0,
            c.rigid.1 * 100.0,
            c.points,
            c.offsets_ms.0,
            c.offsets_ms.1
        ),
        None => format!("{label:<15} (too few points overlap the mocap)"),
    }
}

fn run(data: &Path, name: &str) -> Result<Rec, String> {
    let log_path = data.join(name);
    let dir = log_path.parent().ok_or("no directory")?;
    let k = name.rsplit("log").next().ok_or("name must end in logNN")?;
    let mocap = read_npy(&dir.join(format!("mocap{k}.npy")))?;
    let config_text = std::fs::read_to_string(dir.join("system-config.yaml")).map_err(|e| e.to_string())?;
    let config = SystemConfigFile::parse(&config_text).map_err(|e| e.to_string())?;
    let bytes = std::fs::read(&log_path).map_err(|e| format!("{}: {e}", log_path.display()))?;
    let log = UsdLog::parse(&bytes).map_err(|e| e.to_string())?;
    let angles = log.lighthouse_packets().map_err(|e| e.to_string())?;
    let system = config.system_type;
    let source = if system == SystemType::Lh2 {
        UsdAngleSource::Recalibrate(config.calibs.clone())
    } else {
        UsdAngleSource::Firmware
    };
    let (session, window, sets) = session_of(&angles, system, &source)?;
    let n = session.samples.len();
    let t = Instant::now();
    // which samples get the twist (lhgeo_geometry::estimate::twist_supported)
    let min_packets = std::env::var("LHGEO_MIN_PACKETS_PER_STATION")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(EstimateOptions::default().motion.min_packets_per_station);
    let solve = |motion: MotionChoice| {
        let mut o = EstimateOptions::default();
        o.motion.model = motion;
        o.motion.min_packets_per_station = min_packets;
        estimate(&session, &o, &mut |_| std::ops::ControlFlow::Continue(())).map_err(|e| format!("estimate: {e}"))
    };
    let solution = solve(MotionChoice::Auto)?;
    let solve_s = t.elapsed().as_secs_f64();
    let static_solution = solve(MotionChoice::Static)?;

    let time_of = |i: usize| -> f64 {
        let s = &session.samples[i];
        if s.observations.is_empty() {
            s.time_s.unwrap_or(f64::NAN)
        } else {
            s.observations.iter().map(|o| o.time_s).sum::<f64>() / s.observations.len() as f64
        }
    };
    // both trajectories in the raw frame (its scale from the deck alone)
    let poses = |sol: &Solution| -> Vec<(f64, Point3<f64>)> {
        sol.world_from_cf
            .iter()
            .map(|(&i, p)| (time_of(i), Point3::from(sol.alignment.raw_pose(p).translation.vector)))
            .collect()
    };
    let raw_bs = |sol: &Solution| -> BTreeMap<BsId, Pose> {
        sol.world_from_bs.iter().map(|(b, p)| (*b, sol.alignment.raw_pose(p))).collect()
    };
    let cf_bs = config.to_system_config().geometries;
    let beams = |geo: &BTreeMap<BsId, Pose>| -> Vec<(f64, Point3<f64>)> {
        solution
            .world_from_cf
            .keys()
            .filter_map(|&i| crossing_beam(geo, &session.samples[i].angles).map(|c| (time_of(i), c.position)))
            .collect()
    };
    let firmware = firmware_positions(&log);

    let markers = log.series("activeMarkerModeChanged").ok_or("no activeMarkerModeChanged events")?;
    if markers.len() < 2 || markers.value(0, 0) != Some(1.0) || markers.value(1, 0) != Some(0.0) {
        return Err("the active-marker events are not on, then off".into());
    }
    let clock = Clock {
        cf_on_s: markers.times_us[0] as f64 * 1e-6,
        cf_off_s: markers.times_us[1] as f64 * 1e-6,
        mocap_duration_s: mocap.last().map_or(0.0, |m| m.0) - mocap[0].0,
    };
    let head = format!(
        "{:<34} {:>3} {:>5} {:>5} {:>6.1} {:>7.2}",
        name,
        if system == SystemType::Lh1 { "LH1" } else { "LH2" },
        sets,
        n,
        window * 1e3,
        solve_s
    );
    // a deck at rest (the jitter recordings) has no trajectory to align
    let finite: Vec<&Point3<f64>> = mocap.iter().map(|m| &m.1).filter(|p| p.x.is_finite()).collect();
    let extent = (0..3)
        .map(|a| {
            let (lo, hi) =
                finite.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), p| (l.min(p[a]), h.max(p[a])));
            hi - lo
        })
        .fold(0.0, f64::max);
    let moving = extent > 0.3;
    let mut rows = Vec::new();
    if moving {
        let mut add =
            |label: &str, traj: &[(f64, Point3<f64>)]| rows.push(stats_row(label, compare(traj, &mocap, &clock)));
        add("lhgeo poses", &poses(&solution));
        // the motion model's poses split by whether every station of the
        // sample was seen at least twice (module docs)
        let twice = |i: usize| {
            let mut c: BTreeMap<BsId, usize> = BTreeMap::new();
            for o in &session.samples[i].observations {
                *c.entry(o.bs).or_default() += 1;
            }
            c.values().all(|&n| n >= 2)
        };
        let split = |sol: &Solution, want: bool| -> Vec<(f64, Point3<f64>)> {
            let all = poses(sol);
            sol.world_from_cf.keys().zip(all).filter(|(i, _)| twice(**i) == want).map(|(_, p)| p).collect()
        };
        add("  stations ≥ 2×", &split(&solution, true));
        add("  a station 1×", &split(&solution, false));
        add("lhgeo beams", &beams(&raw_bs(&solution)));
        add("static poses", &poses(&static_solution));
        add("  stations ≥ 2×", &split(&static_solution, true));
        add("  a station 1×", &split(&static_solution, false));
        add("static beams", &beams(&raw_bs(&static_solution)));
        // LH2: the firmware's float calibration instead of the f64 one
        let firmware_angles = match system {
            SystemType::Lh2 => session_of(&angles, system, &UsdAngleSource::Firmware).ok(),
            SystemType::Lh1 => None,
        };
        if let Some((fs, _, _)) = firmware_angles {
            let o = EstimateOptions::default();
            if let Ok(fsol) = estimate(&fs, &o, &mut |_| std::ops::ControlFlow::Continue(())) {
                let geo = raw_bs(&fsol);
                let traj: Vec<(f64, Point3<f64>)> = fsol
                    .world_from_cf
                    .keys()
                    .filter_map(|&i| {
                        let s = &fs.samples[i];
                        let t =
                            s.observations.iter().map(|o| o.time_s).sum::<f64>() / s.observations.len().max(1) as f64;
                        crossing_beam(&geo, &s.angles).map(|c| (t, c.position))
                    })
                    .collect();
                add("fw-angle beams", &traj);
            }
        }
        add("cfclient beams", &beams(&cf_bs));
        add(firmware.0, &firmware.1);
    } else {
        rows.push(format!(
            "at rest (the mocap spans {:.1} cm): no trajectory for a similarity alignment",
            extent * 100.0
        ));
    }
    rows.push(format!(
        "motion model {} ({} of {} timed samples need it), residual RMS {:.2e} rad, {} of {n} samples used",
        if solution.motion.moving { "on" } else { "off" },
        solution.motion.samples_needing_motion,
        solution.motion.timed_samples,
        solution.diagnostics.residual_rms_rad,
        solution.world_from_cf.len()
    ));
    let samples = solution.world_from_cf.keys().map(|&i| (time_of(i), session.samples[i].angles.clone())).collect();
    Ok(Rec {
        name: name.to_string(),
        head,
        rows,
        setup: config_text.clone(),
        moving,
        geometry: raw_bs(&solution),
        samples,
        mocap,
        clock,
    })
}

/// The session of a log's angle sets as the CLI groups them, with the
/// gauge (module docs); the window and the number of sets.
fn session_of(
    angles: &lhgeo_formats::usd_log::UsdAngles,
    system: SystemType,
    source: &UsdAngleSource,
) -> Result<(lhgeo_geometry::Session, f64, usize), String> {
    let packets = angle_packets(angles, system, source);
    let (lo, hi) = (packets.first().ok_or("no angle sets")?.time_s, packets.last().map_or(0.0, |p| p.time_s));
    let mut records =
        vec![StreamRecord::Sample(SampleMark { id: None, role: SampleRole::Space, start_s: lo, end_s: hi })];
    records.extend(packets.iter().map(|p| StreamRecord::Angles(*p)));
    let stream = StreamLog {
        header: StreamLogHeader { system_type: Some(system), ..Default::default() },
        records,
        skipped_records: 0,
    };
    // the CLI's defaults: the window chosen from the data
    let opts = GroupingOptions { auto_window: true, ..Default::default() };
    let window = lhgeo_formats::grouping::choose_window(&stream.packets()).unwrap_or(opts.window_s);
    let (mut session, _) = stream.to_session(&opts);
    let n = session.samples.len();
    if n < 10 {
        return Err(format!("only {n} samples"));
    }
    // the gauge (module docs)
    for (i, role) in [
        (0, SampleRole::Origin),
        (n / 3, SampleRole::XAxis),
        (2 * n / 3, SampleRole::XyPlane),
        (n - 1, SampleRole::XyPlane),
    ] {
        session.samples[i].role = role;
    }
    Ok((session, window, packets.len()))
}

/// The firmware's positions: crossing beams when logged, else its state estimate.
fn firmware_positions(log: &UsdLog) -> (&'static str, Vec<(f64, Point3<f64>)>) {
    let read = |s: &lhgeo_formats::usd_log::UsdEventSeries, names: [&str; 3]| -> Vec<(f64, Point3<f64>)> {
        let Some(v) = names.iter().map(|n| s.variable(n)).collect::<Option<Vec<usize>>>() else {
            return Vec::new();
        };
        (0..s.len())
            .filter_map(|i| {
                let p = Point3::new(s.value(i, v[0])?, s.value(i, v[1])?, s.value(i, v[2])?);
                Some((s.times_us[i] as f64 * 1e-6, p))
            })
            .collect()
    };
    match log.series("lhCrossingBeam").filter(|s| !s.is_empty()) {
        Some(s) => ("firmware beams", read(s, ["x", "y", "z"])),
        None => match log.series("fixedFrequency") {
            Some(s) => ("firmware EKF", read(s, ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z"])),
            None => ("firmware", Vec::new()),
        },
    }
}

/// The Crazyflie's and the mocap's clocks (module docs).
struct Clock {
    cf_on_s: f64,
    cf_off_s: f64,
    mocap_duration_s: f64,
}

struct Comparison {
    /// Similarity scale (mocap metres per trajectory metre).
    scale: f64,
    /// RMS, median, p95 of the error after the similarity alignment, m.
    sim: (f64, f64, f64),
    /// RMS, median of the error after a rigid alignment, m.
    rigid: (f64, f64),
    points: usize,
    offsets_ms: (f64, f64),
}

fn compare(traj: &[(f64, Point3<f64>)], mocap: &[(f64, Point3<f64>)], clock: &Clock) -> Option<Comparison> {
    let pairs = |start_ms: f64, end_ms: f64| -> Vec<(Point3<f64>, Point3<f64>)> {
        let on = clock.cf_on_s + start_ms * 1e-3;
        let off = clock.cf_off_s + end_ms * 1e-3;
        let rate = clock.mocap_duration_s / (off - on);
        traj.iter()
            .filter(|(t, p)| *t >= on && *t <= off && p.coords.iter().all(|x| x.is_finite()))
            .filter_map(|(t, p)| interpolate(mocap, mocap[0].0 + (t - on) * rate).map(|m| (*p, m)))
            .collect()
    };
    let mean_err = |p: &[(Point3<f64>, Point3<f64>)]| -> f64 {
        match umeyama(p, true) {
            Some(f) => p.iter().map(|(a, b)| (f.apply(a) - b).norm()).sum::<f64>() / p.len() as f64,
            None => f64::INFINITY,
        }
    };
    let mut best = (f64::INFINITY, 0.0, 0.0);
    for i in -20..=20 {
        for j in -20..=20 {
            let (s, e) = (5.0 * f64::from(i), 5.0 * f64::from(j));
            let p = pairs(s, e);
            if p.len() >= 10 {
                let m = mean_err(&p);
                if m < best.0 {
                    best = (m, s, e);
                }
            }
        }
    }
    if !best.0.is_finite() {
        return None;
    }
    let p = pairs(best.1, best.2);
    let sim = umeyama(&p, true)?;
    let rigid = umeyama(&p, false)?;
    let errs = |f: &Similarity| -> Vec<f64> {
        let mut e: Vec<f64> = p.iter().map(|(a, b)| (f.apply(a) - b).norm()).collect();
        e.sort_by(f64::total_cmp);
        e
    };
    let (es, er) = (errs(&sim), errs(&rigid));
    let rms = |e: &[f64]| (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    let q = |e: &[f64], f: f64| e[((e.len() - 1) as f64 * f).round() as usize];
    Some(Comparison {
        scale: sim.scale,
        sim: (rms(&es), q(&es, 0.5), q(&es, 0.95)),
        rigid: (rms(&er), q(&er, 0.5)),
        points: p.len(),
        offsets_ms: (best.1, best.2),
    })
}

/// Linear interpolation of the mocap at `t`, None in gaps (a NaN frame or
/// frames more than 20 ms apart) and outside it.
fn interpolate(mocap: &[(f64, Point3<f64>)], t: f64) -> Option<Point3<f64>> {
    let k = mocap.partition_point(|m| m.0 <= t);
    if k == 0 || k >= mocap.len() {
        return None;
    }
    let (a, b) = (&mocap[k - 1], &mocap[k]);
    if b.0 - a.0 > 0.020 || !a.1.coords.iter().chain(b.1.coords.iter()).all(|x| x.is_finite()) {
        return None;
    }
    let w = (t - a.0) / (b.0 - a.0);
    Some(Point3::from(a.1.coords * (1.0 - w) + b.1.coords * w))
}

/// `y ≈ scale · R x + t`.
struct Similarity {
    scale: f64,
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Similarity {
    fn apply(&self, x: &Point3<f64>) -> Point3<f64> {
        Point3::from(self.r * x.coords * self.scale + self.t)
    }
}

/// Umeyama's least-squares similarity (rigid when `with_scale` is false)
/// taking the first points of `pairs` onto the second.
fn umeyama(pairs: &[(Point3<f64>, Point3<f64>)], with_scale: bool) -> Option<Similarity> {
    let n = pairs.len() as f64;
    if pairs.len() < 3 {
        return None;
    }
    let mx = pairs.iter().map(|(x, _)| x.coords).sum::<Vector3<f64>>() / n;
    let my = pairs.iter().map(|(_, y)| y.coords).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var_x = 0.0;
    for (x, y) in pairs {
        let (dx, dy) = (x.coords - mx, y.coords - my);
        cov += dy * dx.transpose();
        var_x += dx.norm_squared();
    }
    cov /= n;
    var_x /= n;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = Matrix3::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let scale = if with_scale { (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / var_x } else { 1.0 };
    let t = my - r * mx * scale;
    Some(Similarity { scale, r, t })
}

/// A numpy `.npy` file of little-endian f64 rows `[time ms, x, y, z, …]`
/// (what the dataset's collect_data.py saves): (time s, position m) per row.
fn read_npy(path: &Path) -> Result<Vec<(f64, Point3<f64>)>, String> {
    let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let bad = |why: &str| format!("{}: {why}", path.display());
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err(bad("not a .npy file"));
    }
    let (hlen, start) = match b[6] {
        1 => (usize::from(u16::from_le_bytes([b[8], b[9]])), 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        _ => return Err(bad("unknown .npy version")),
    };
    let header = std::str::from_utf8(b.get(start..start + hlen).ok_or_else(|| bad("header cut short"))?)
        .map_err(|_| bad("header is not text"))?;
    if !header.contains("'descr': '<f8'") || !header.contains("'fortran_order': False") {
        return Err(bad("expected little-endian f64 in C order"));
    }
    let shape = header.split("'shape': (").nth(1).and_then(|s| s.split(')').next()).ok_or_else(|| bad("no shape"))?;
    let dims: Vec<usize> = shape.split(',').filter_map(|d| d.trim().parse().ok()).collect();
    let [rows, cols] = dims[..] else { return Err(bad("expected a 2-D array")) };
    if cols < 4 {
        return Err(bad("expected at least 4 columns (time, x, y, z)"));
    }
    let body = &b[start + hlen..];
    if body.len() < rows * cols * 8 {
        return Err(bad("data cut short"));
    }
    let f = |i: usize| f64::from_le_bytes(body[8 * i..8 * i + 8].try_into().unwrap_or([0; 8]));
    Ok((0..rows)
        .map(|r| (f(r * cols) * 1e-3, Point3::new(f(r * cols + 1), f(r * cols + 2), f(r * cols + 3))))
        .collect())
}
