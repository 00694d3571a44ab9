//! Reading speed and memory of the file formats, and stream-log grouping
//! time, on synthetic inputs made by the geometry crate's simulator (nothing
//! large is stored in the repository). Plain binary (harness = false), as
//! the geometry crate's benchmarks:
//!
//! ```text
//! cargo bench -p lhgeo-formats --bench read                 # everything
//! cargo bench -p lhgeo-formats --bench read -- session log  # only some
//! cargo bench -p lhgeo-formats --bench read -- file PATH    # read one file on disk
//! cargo bench -p lhgeo-formats --bench read -- write DIR    # write the `big` inputs there
//! ```
//! `file` reads once and exits, for `/usr/bin/time -v` (peak RSS): a session
//! YAML or system config is parsed, a stream log parsed and grouped.
//! Filters: `session` (cflib session YAML, also with a comment on top, which
//! makes the general YAML parser read it), `config` (system config YAML),
//! `log` (stream log, JSON Lines), `grouping` (`StreamLog::to_session`),
//! `big` (the 22 MB session and 54 MB log only, with `session`/`log`/`grouping`).
//!
//! For every size it prints the input size, the best parse time of the
//! repetitions, the throughput in MB/s (10⁶ bytes per second) and the peak
//! of heap memory allocated during one parse per MB of input (a counting
//! global allocator: live bytes at the peak minus live bytes before).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use lhgeo_formats::{parse_session_yaml, write_session_yaml, FileKind, GroupingOptions, StreamLog, SystemConfigFile};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{Session, SystemConfig};

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            let now = LIVE.fetch_add(l.size(), Ordering::Relaxed) + l.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, new) };
        if !q.is_null() {
            if new >= l.size() {
                let now = LIVE.fetch_add(new - l.size(), Ordering::Relaxed) + new - l.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                LIVE.fetch_sub(l.size() - new, Ordering::Relaxed);
            }
        }
        q
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Best time (s) of repetitions filling about `budget_s`, at least 2 runs
/// (1 when a single run is longer than the budget), and the peak heap
/// growth of the first run (bytes).
fn measure<T>(budget_s: f64, mut f: impl FnMut() -> T) -> (f64, usize) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let t0 = Instant::now();
    let out = f();
    let first = t0.elapsed().as_secs_f64();
    let peak = PEAK.load(Ordering::Relaxed) - before;
    drop(std::hint::black_box(out));
    let mut best = first;
    let runs = if first > budget_s { 0 } else { ((budget_s / first.max(1e-9)) as usize).clamp(1, 50) };
    for _ in 0..runs {
        let t = Instant::now();
        std::hint::black_box(f());
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, peak)
}

fn row(what: &str, bytes: usize, (t, peak): (f64, usize)) {
    let mb = bytes as f64 / 1e6;
    println!(
        "{what:<34} {mb:>8.2} MB {:>10.1} ms {:>8.1} MB/s   peak heap {:>7.1} MB = {:>5.1} × input",
        t * 1e3,
        mb / t,
        peak as f64 / 1e6,
        peak as f64 / bytes as f64
    );
}

/// 16 stations on a ring, `n` space samples (+ n/10 verification), as the
/// geometry crate's `16bs` preset.
fn session(n: usize) -> (Session, SystemConfig) {
    let sim = simulate(&SceneConfig::preset_16_bs(n));
    let truth = SystemConfig {
        geometries: sim.scene.world_from_bs.clone(),
        calibrations: sim.scene.calibrations.clone(),
        ..Default::default()
    };
    (sim.session, truth)
}

fn main() {
    // cargo bench passes `--bench` first
    let args: Vec<String> = std::env::args().skip(1).filter(|a| a != "--bench").collect();
    match args.first().map(String::as_str) {
        Some("file") => return file(args.get(1).expect("file PATH")),
        Some("write") => return write(args.get(1).expect("write DIR")),
        _ => {}
    }
    let on = |k: &str| args.is_empty() || args.iter().any(|a| a == k);
    let big = args.iter().any(|a| a == "big");
    // 2 000 space samples give the 2 MB session of the issue; 22 000 the 22 MB one.
    let sizes: &[usize] = if big { &[22_000] } else { &[250, 2_000, 8_000] };
    let log_sizes: &[usize] = if big { &[22_000] } else { &[250, 2_000, 8_000] };

    if on("config") && !big {
        let (_, truth) = session(10);
        let text = SystemConfigFile::from_system_config(&truth, Default::default()).to_yaml();
        row("system config YAML (16 BS)", text.len(), measure(0.5, || SystemConfigFile::parse(&text).unwrap()));
    }
    if on("session") {
        for &n in sizes {
            let (s, _) = session(n);
            let text = write_session_yaml(&s).unwrap();
            let what = format!("session YAML, {} samples", s.samples.len());
            row(&what, text.len(), measure(1.0, || parse_session_yaml(&text).unwrap()));
            // A comment puts the text outside PyYAML's block layout: the
            // general YAML parser reads it (the speed of every other layout).
            let text = format!("# not written by PyYAML\n{text}");
            row("  same, via the YAML parser", text.len(), measure(1.0, || parse_session_yaml(&text).unwrap()));
        }
    }
    if on("log") {
        for &n in log_sizes {
            let (s, _) = session(n);
            let text = StreamLog::from_session(&s).to_jsonl();
            let what = format!("stream log, {} lines", text.lines().count());
            row(&what, text.len(), measure(1.0, || StreamLog::parse(&text).unwrap()));
        }
    }
    if on("grouping") {
        // One mark per sample over 3 copies of each station's packet: the
        // layout `convert` writes, and the most marks per packet.
        let grouping_sizes: &[usize] = if big { &[22_000] } else { &[250, 1_000, 4_000] };
        for &n in grouping_sizes {
            let (s, _) = session(n);
            let log = StreamLog::from_session(&s);
            let packets = log.packets().len();
            let marks = log.active_marks().len();
            let bytes = log.to_jsonl().len();
            let (t, peak) = measure(1.0, || log.to_session(&GroupingOptions::default()));
            println!(
                "grouping {marks:>6} marks × {packets:>7} packets ({:>6.2} MB log) {:>10.1} ms   peak heap {:>7.1} MB",
                bytes as f64 / 1e6,
                t * 1e3,
                peak as f64 / 1e6
            );
        }
    }
}

/// One file on disk, read once (kind from its content); the time and the
/// heap peak, for comparison with the process's peak RSS.
fn file(path: &str) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let text = lhgeo_formats::text_of(&bytes).unwrap();
    let kind = lhgeo_formats::detect(text).unwrap();
    let t = Instant::now();
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let what = match kind {
        FileKind::CflibSession => format!("{} samples", parse_session_yaml(text).unwrap().samples.len()),
        FileKind::StreamLog => {
            let log = StreamLog::parse(text).unwrap();
            let parsed = t.elapsed().as_secs_f64();
            let (s, _) = log.to_session(&GroupingOptions::default());
            format!("{} records, parsed in {:.1} ms, {} samples", log.records.len(), parsed * 1e3, s.samples.len())
        }
        FileKind::SystemConfig => format!("{} stations", SystemConfigFile::parse(text).unwrap().geos.len()),
        FileKind::RawLh2 => format!("{} rotations", lhgeo_formats::parse_raw_lh2(text).rotations.len()),
        FileKind::UsdLog => "a µSD-card log, not measured by this bench".to_owned(),
    };
    let secs = t.elapsed().as_secs_f64();
    let peak = PEAK.load(Ordering::Relaxed) - before;
    println!(
        "{} {path}: {:.2} MB, {what}, {:.1} ms, heap peak {:.1} MB over the {:.1} MB input",
        kind.name(),
        bytes.len() as f64 / 1e6,
        secs * 1e3,
        peak as f64 / 1e6,
        bytes.len() as f64 / 1e6
    );
}

/// The `big` inputs as files (for `file` under `/usr/bin/time -v`).
fn write(dir: &str) {
    let (s, _) = session(22_000);
    let yaml = format!("{dir}/session-22k.yaml");
    std::fs::write(&yaml, write_session_yaml(&s).unwrap()).unwrap();
    let log = format!("{dir}/session-22k.jsonl");
    std::fs::write(&log, StreamLog::from_session(&s).to_jsonl()).unwrap();
    println!("wrote {yaml} and {log}");
}
