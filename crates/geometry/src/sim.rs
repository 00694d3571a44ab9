//! Seeded scene simulator: base stations, a Crazyflie trajectory and the
//! calibrated angles the deck would measure — for tests, benchmarks and the
//! classroom demo.
//!
//! Frames: **world** = room frame, floor at z = 0, the origin sample at the
//! world origin, the x-axis sample on +X at [`SceneConfig::reference_distance`].
//! Base-station and deck frames as in the crate docs. Units: metres, radians.
//!
//! Determinism: everything is drawn from `ChaCha8Rng`s seeded with
//! [`SceneConfig::seed`]; the same config gives the same scene on every
//! platform (native and wasm32). The outliers (item 5) come from their own
//! stream of that seed, so a scene and its twin without outliers share the
//! trajectory and every noise draw: their errors compare pairwise.
//!
//! Measurement model of one (sample, base station):
//! 1. visibility of the deck centre: in front (`x > 0`), `|h| ≤ h_fov`,
//!    `|v| ≤ v_fov`, range in `[min_range, max_range]`, incidence (angle between
//!    the deck normal and the direction to the base station) `≤ max_incidence`;
//! 2. random dropout with probability `dropout`;
//! 3. space / verification samples keep at most `max_bs_per_space_sample`
//!    base stations (a random subset, like the firmware's matched stream);
//! 4. exact LH1 angles of the four sensors, then Gaussian noise of σ
//!    ([`NoiseModel`]) added to the LH1 angles or to the two LH2 sweep angles;
//!    reference samples (origin, x-axis, xy-plane) are averages of
//!    `reference_averaging` packets, so their σ is divided by its square root;
//! 5. outliers (reflections) in space and verification samples: with
//!    probability `outliers.fraction` one sensor of the block gets both
//!    angles offset by values uniform in `±outliers.max_offset`. Reference
//!    samples get none: a reflected packet of a static recording is dropped
//!    by the import's median/MAD filter before averaging.
//!
//! A sample needs ≥ 2 visible base stations (like the firmware's
//! `minBsLhMtchStm = 2`); space samples that would see fewer are redrawn.
//!
//! ## Entry points
//! * [`simulate`]`(&SceneConfig) -> SimulatedSession`: a [`Session`] plus the
//!   truth (`scene.world_from_bs`, `true_world_from_cf` per sample, outlier
//!   blocks) and [`SimulatedSession::errors_in_raw_frame`] to score an
//!   estimate in the raw (origin cf) frame.
//! * Presets (the benchmark scenes): [`SceneConfig::preset_a`],
//!   [`SceneConfig::preset_b`], [`SceneConfig::preset_c`],
//!   [`SceneConfig::preset_outliers`], [`SceneConfig::preset_multi_room`],
//!   [`SceneConfig::preset_16_bs`].
//! * Live stream of a simulated deck: [`Scene::visible_angles`] (exact),
//!   [`Scene::noisy_visible_angles`], [`Scene::visible_raw_sweeps`] /
//!   [`Scene::noisy_visible_raw_sweeps`] (raw LH2 sweeps through each
//!   station's calibration, [`crate::calibration`]).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::seq::index::sample as sample_indices;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::calibration::raw_of_bs_vectors;
use crate::model::{lh1_of_lh2, lh1_of_point, lh2_of_lh1, Lh2Sweeps};
use crate::types::{
    BsId, BsVectors, Calibration, CalibrationSweep, DeckGeometry, Lh1Angles, Pose, Sample, SampleRole, Session,
};

/// Base stations evenly spaced on a horizontal ring, all aimed at one point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ring {
    /// Number of base stations (ids 0..count).
    pub count: usize,
    /// Ring radius, m.
    pub radius: f64,
    /// Mounting height above the floor, m.
    pub height: f64,
    /// Ring centre on the floor `(x, y)`, m.
    pub center: [f64; 2],
    /// Point every base station is aimed at (world), m.
    pub aim_at: [f64; 3],
    /// Uniform position jitter, ± m per axis.
    pub jitter_position: f64,
    /// Uniform aiming jitter, ± rad about each axis.
    pub jitter_angle: f64,
    /// Angle of base station 0 on the ring, rad (from +X, counter-clockwise).
    pub phase: f64,
}

/// Where the base stations are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum BsLayout {
    /// A ring, see [`Ring`].
    Ring(Ring),
    /// Explicit `world_from_bs` per id.
    Custom(BTreeMap<BsId, Pose>),
}

/// Angle domain the measurement noise is added in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum NoiseDomain {
    /// σ on each LH1 angle (h, v).
    Lh1,
    /// σ on each LH2 sweep angle (a₁, a₂), then converted to LH1.
    Lh2,
}

/// Gaussian measurement noise.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseModel {
    /// Standard deviation, rad.
    pub sigma: f64,
    /// Domain it is added in.
    pub domain: NoiseDomain,
}

/// Reflections: a fraction of the (sample, BS) blocks has one sensor off.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OutlierModel {
    /// Probability per (sample, BS) block, 0..=1.
    pub fraction: f64,
    /// Maximum offset of each angle of the affected sensor, rad.
    pub max_offset: f64,
}

/// Field of view and range of a base station.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Visibility {
    /// Half field of view, horizontal, rad (default 75°).
    pub h_fov: f64,
    /// Half field of view, vertical, rad (default 55°).
    pub v_fov: f64,
    /// Minimum range, m.
    pub min_range: f64,
    /// Maximum range, m.
    pub max_range: f64,
    /// Maximum angle between the deck normal and the direction to the BS, rad (default 80°).
    pub max_incidence: f64,
}

impl Default for Visibility {
    fn default() -> Self {
        Visibility {
            h_fov: 75f64.to_radians(),
            v_fov: 55f64.to_radians(),
            min_range: 0.2,
            max_range: 8.0,
            max_incidence: 80f64.to_radians(),
        }
    }
}

/// Everything that defines a simulated calibration session.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneConfig {
    /// RNG seed.
    pub seed: u64,
    /// Base stations.
    pub layout: BsLayout,
    /// Flight volume (world), lower corner, m.
    pub volume_min: [f64; 3],
    /// Flight volume (world), upper corner, m.
    pub volume_max: [f64; 3],
    /// Number of space samples.
    pub space_samples: usize,
    /// Number of verification samples.
    pub verification_samples: usize,
    /// Number of xy-plane samples (on z = 0, off the X axis).
    pub xy_plane_samples: usize,
    /// Distance of the x-axis sample from the origin, m (default 1).
    pub reference_distance: f64,
    /// Yaw of the deck at the origin sample, rad.
    pub origin_yaw: f64,
    /// Maximum roll/pitch of space samples, rad.
    pub max_tilt: f64,
    /// Measurement noise.
    pub noise: NoiseModel,
    /// Packets averaged per reference sample (σ / √n); 1 = single shot.
    pub reference_averaging: usize,
    /// Probability a visible BS is missing from a sample.
    pub dropout: f64,
    /// Reflections.
    pub outliers: OutlierModel,
    /// Field of view and range.
    pub visibility: Visibility,
    /// At most this many BS per space / verification sample (`None` = all).
    pub max_bs_per_space_sample: Option<usize>,
    /// Deck geometry.
    pub deck: DeckGeometry,
}

impl Default for SceneConfig {
    /// Scene A of the benchmark (see [`SceneConfig::preset_a`]).
    fn default() -> Self {
        SceneConfig::preset_a()
    }
}

impl SceneConfig {
    /// Benchmark scene A: 4 BS on a 2.9 m ring 3 m high over a 4×4×2 m
    /// volume, 200 space + 20 verification samples, σ = 4e-5 rad in the LH2
    /// domain, 5 % dropouts, ≤ 4 BS per sample.
    pub fn preset_a() -> Self {
        SceneConfig {
            seed: 1,
            layout: BsLayout::Ring(Ring {
                count: 4,
                radius: 2.9,
                height: 3.0,
                center: [0.0, 0.0],
                aim_at: [0.0, 0.0, 0.5],
                jitter_position: 0.2,
                jitter_angle: 5f64.to_radians(),
                phase: std::f64::consts::FRAC_PI_4,
            }),
            volume_min: [-2.0, -2.0, 0.0],
            volume_max: [2.0, 2.0, 2.0],
            space_samples: 200,
            verification_samples: 20,
            xy_plane_samples: 1,
            reference_distance: 1.0,
            origin_yaw: 0.0,
            max_tilt: 20f64.to_radians(),
            noise: NoiseModel { sigma: 4e-5, domain: NoiseDomain::Lh2 },
            reference_averaging: 1,
            dropout: 0.05,
            outliers: OutlierModel::default(),
            visibility: Visibility::default(),
            max_bs_per_space_sample: Some(4),
            deck: DeckGeometry::default(),
        }
    }

    /// Benchmark scene B: 8 BS on a 5 m ring over an 8×8×2.5 m volume,
    /// 400 space + 40 verification samples, ≤ 4 BS per sample.
    pub fn preset_b() -> Self {
        let mut c = SceneConfig::preset_a();
        c.seed = 2;
        c.layout = BsLayout::Ring(Ring {
            count: 8,
            radius: 5.0,
            height: 3.0,
            center: [0.0, 0.0],
            aim_at: [0.0, 0.0, 0.5],
            jitter_position: 0.2,
            jitter_angle: 5f64.to_radians(),
            phase: 0.0,
        });
        c.volume_min = [-4.0, -4.0, 0.0];
        c.volume_max = [4.0, 4.0, 2.5];
        c.space_samples = 400;
        c.verification_samples = 40;
        c
    }

    /// Benchmark scene C: as A with σ = 2e-4 rad in the LH1 domain.
    pub fn preset_c() -> Self {
        let mut c = SceneConfig::preset_a();
        c.seed = 3;
        c.noise = NoiseModel { sigma: 2e-4, domain: NoiseDomain::Lh1 };
        c
    }

    /// Outlier scene: as A with 5 % of the (sample, BS) blocks having one
    /// sensor off by up to 3°.
    pub fn preset_outliers() -> Self {
        let mut c = SceneConfig::preset_a();
        c.seed = 4;
        c.outliers = OutlierModel { fraction: 0.05, max_offset: 3f64.to_radians() };
        c
    }

    /// Multi-room chain: 9 BS in three rooms along +X (12 × 4 m), 4 m range,
    /// so the origin (in the first room) sees only its room's stations and the
    /// others must be chained.
    pub fn preset_multi_room() -> Self {
        let mut c = SceneConfig::preset_a();
        c.seed = 5;
        let mut bs = BTreeMap::new();
        let mut id: BsId = 0;
        for room in 0..3 {
            let x0 = 4.0 * room as f64;
            for (dx, y) in [(-1.8, 1.8), (1.8, 1.8), (0.0, -1.8)] {
                let pos = Point3::new(x0 + dx, y, 2.7);
                bs.insert(id, aimed(&pos, &Point3::new(x0, 0.0, 0.5)));
                id += 1;
            }
        }
        c.layout = BsLayout::Custom(bs);
        c.volume_min = [-1.5, -1.5, 0.0];
        c.volume_max = [9.5, 1.5, 1.8];
        c.space_samples = 300;
        c.verification_samples = 20;
        c.visibility.max_range = 4.0;
        c
    }

    /// 16 base stations on a 6 m ring over a 12×12×2.5 m volume, `n` space
    /// samples, ≤ 4 BS per sample, 7 m range.
    pub fn preset_16_bs(n: usize) -> Self {
        let mut c = SceneConfig::preset_a();
        c.seed = 16;
        c.layout = BsLayout::Ring(Ring {
            count: 16,
            radius: 6.0,
            height: 3.0,
            center: [0.0, 0.0],
            aim_at: [0.0, 0.0, 0.5],
            jitter_position: 0.3,
            jitter_angle: 5f64.to_radians(),
            phase: 0.1,
        });
        c.volume_min = [-5.0, -5.0, 0.0];
        c.volume_max = [5.0, 5.0, 2.5];
        c.space_samples = n;
        c.verification_samples = n / 10;
        c.visibility.max_range = 7.0;
        c
    }
}

/// The base stations of a scene (the part that stays when the deck moves).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// True `world_from_bs`.
    pub world_from_bs: BTreeMap<BsId, Pose>,
    /// Plausible LH2 calibrations (magnitudes like real base stations), for raw sweeps.
    pub calibrations: BTreeMap<BsId, Calibration>,
    /// Field of view and range used for visibility.
    pub visibility: Visibility,
    /// Deck geometry.
    pub deck: DeckGeometry,
}

/// A simulated session with its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulatedSession {
    /// What an estimator gets.
    pub session: Session,
    /// The base stations (truth).
    pub scene: Scene,
    /// True `world_from_cf` of every sample, same index as `session.samples`.
    pub true_world_from_cf: Vec<Pose>,
    /// (sample index, BS) blocks that got an outlier.
    pub outlier_blocks: Vec<(usize, BsId)>,
}

/// `world_from_bs` of a base station at `pos` whose optical axis (+X)
/// points at `target`, with +Y horizontal (no roll).
pub fn aimed(pos: &Point3<f64>, target: &Point3<f64>) -> Pose {
    let x = (target - pos).normalize();
    let y = Vector3::z().cross(&x);
    let y = if y.norm() < 1e-9 { Vector3::y() } else { y.normalize() };
    let z = x.cross(&y);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Pose::from_parts(Translation3::from(pos.coords), UnitQuaternion::from_rotation_matrix(&rot))
}

impl Scene {
    /// Place the base stations of `config` (uses its seed; independent of the samples).
    pub fn new(config: &SceneConfig) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x005e_edb5);
        let world_from_bs = match &config.layout {
            BsLayout::Custom(m) => m.clone(),
            BsLayout::Ring(r) => {
                let mut m = BTreeMap::new();
                for i in 0..r.count.min(crate::types::MAX_BASE_STATIONS) {
                    let phi = r.phase + std::f64::consts::TAU * i as f64 / r.count as f64;
                    let j = |rng: &mut ChaCha8Rng, a: f64| if a > 0.0 { rng.random_range(-a..=a) } else { 0.0 };
                    let pos = Point3::new(
                        r.center[0] + r.radius * phi.cos() + j(&mut rng, r.jitter_position),
                        r.center[1] + r.radius * phi.sin() + j(&mut rng, r.jitter_position),
                        r.height + j(&mut rng, r.jitter_position),
                    );
                    let aim = aimed(&pos, &Point3::from(r.aim_at));
                    let jit = UnitQuaternion::from_euler_angles(
                        j(&mut rng, r.jitter_angle),
                        j(&mut rng, r.jitter_angle),
                        j(&mut rng, r.jitter_angle),
                    );
                    m.insert(i as BsId, Pose::from_parts(aim.translation, aim.rotation * jit));
                }
                m
            }
        };
        let calibrations = world_from_bs.keys().map(|&id| (id, random_calibration(&mut rng))).collect();
        Scene { world_from_bs, calibrations, visibility: config.visibility, deck: config.deck }
    }

    /// Exact (noise-free) calibrated angles of every base station that sees
    /// the deck at `world_from_cf`, by [`Visibility`]. This is the live-stream
    /// model of the simulated Crazyflie.
    pub fn visible_angles(&self, world_from_cf: &Pose) -> BTreeMap<BsId, BsVectors> {
        self.world_from_bs
            .iter()
            .filter(|(_, w_bs)| self.is_visible(w_bs, world_from_cf))
            .map(|(&id, w_bs)| (id, angles_of(&self.deck, &(w_bs.inverse() * world_from_cf))))
            .collect()
    }

    /// As [`Scene::visible_angles`] with Gaussian noise (single shot, no
    /// dropouts or outliers): the live angle stream of a simulated deck.
    pub fn noisy_visible_angles<R: Rng>(
        &self,
        world_from_cf: &Pose,
        noise: &NoiseModel,
        rng: &mut R,
    ) -> BTreeMap<BsId, BsVectors> {
        let mut out = self.visible_angles(world_from_cf);
        if noise.sigma > 0.0 && noise.sigma.is_finite() {
            for v in out.values_mut() {
                *v = BsVectors(v.0.map(|a| add_noise(&a, noise, rng)));
            }
        }
        out
    }

    /// As [`Scene::visible_angles`], as raw (uncalibrated) LH2 sweeps of each
    /// sensor via the scene's calibrations and the firmware model
    /// ([`crate::calibration`]).
    pub fn visible_raw_sweeps(&self, world_from_cf: &Pose) -> BTreeMap<BsId, [Lh2Sweeps; 4]> {
        self.visible_angles(world_from_cf)
            .into_iter()
            .map(|(id, v)| {
                let c = self.calibrations.get(&id).copied().unwrap_or_default();
                (id, raw_of_bs_vectors(&c, &v))
            })
            .collect()
    }

    /// As [`Scene::visible_raw_sweeps`] with Gaussian noise of σ on each raw
    /// sweep angle (the domain of `noise` is ignored: raw sweeps are LH2).
    pub fn noisy_visible_raw_sweeps<R: Rng>(
        &self,
        world_from_cf: &Pose,
        noise: &NoiseModel,
        rng: &mut R,
    ) -> BTreeMap<BsId, [Lh2Sweeps; 4]> {
        let mut out = self.visible_raw_sweeps(world_from_cf);
        if let Ok(normal) = Normal::new(0.0, noise.sigma) {
            if noise.sigma > 0.0 {
                for v in out.values_mut() {
                    for s in v.iter_mut() {
                        s.first += normal.sample(rng);
                        s.second += normal.sample(rng);
                    }
                }
            }
        }
        out
    }

    /// Visibility of the deck centre from one base station (module docs, item 1).
    pub fn is_visible(&self, world_from_bs: &Pose, world_from_cf: &Pose) -> bool {
        self.visibility.sees(world_from_bs, world_from_cf)
    }
}

impl Visibility {
    /// Does the station at `world_from_bs` see a deck at `world_from_cf`
    /// (range, field of view, incidence on the deck; module docs, item 1)?
    pub fn sees(&self, world_from_bs: &Pose, world_from_cf: &Pose) -> bool {
        let vis = self;
        let p = world_from_bs.inverse() * Point3::from(world_from_cf.translation.vector);
        let range = p.coords.norm();
        if p.x <= 0.0 || range < vis.min_range || range > vis.max_range {
            return false;
        }
        let a = lh1_of_point(&p);
        if a.horizontal.abs() > vis.h_fov || a.vertical.abs() > vis.v_fov {
            return false;
        }
        let normal = world_from_cf.rotation * Vector3::z();
        let to_bs = (world_from_bs.translation.vector - world_from_cf.translation.vector).normalize();
        normal.dot(&to_bs) >= vis.max_incidence.cos()
    }
}

/// Exact LH1 angles of the deck sensors for a deck pose in a BS frame.
pub fn angles_of(deck: &DeckGeometry, bs_from_cf: &Pose) -> BsVectors {
    BsVectors(deck.sensors.map(|s| lh1_of_point(&(bs_from_cf * s))))
}

/// A calibration with the magnitudes of real LH2 base stations
/// (tilt ≈ ±0.05 rad, gibmag ≈ ±0.007, phase of sweep 1 ≈ ±0.006 rad).
pub fn random_calibration<R: Rng>(rng: &mut R) -> Calibration {
    let mut sweep = |tilt_sign: f64, phase: bool| CalibrationSweep {
        phase: if phase { rng.random_range(-0.006..0.006) } else { 0.0 },
        tilt: tilt_sign * rng.random_range(0.04..0.055),
        curve: rng.random_range(-0.1..0.3),
        gibmag: rng.random_range(-0.007..0.007),
        gibphase: rng.random_range(0.0..std::f64::consts::TAU),
        ogeemag: rng.random_range(-0.1..0.0),
        ogeephase: rng.random_range(0.0..1.6),
    };
    let s0 = sweep(-1.0, false);
    let s1 = sweep(1.0, true);
    Calibration { sweeps: [s0, s1], uid: rng.random() }
}

/// Simulate a whole session (module docs). Sample order: origin, x-axis,
/// xy-plane(s), space, verification.
pub fn simulate(config: &SceneConfig) -> SimulatedSession {
    let scene = Scene::new(config);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut orng = ChaCha8Rng::seed_from_u64(config.seed);
    orng.set_stream(1);
    let mut samples = Vec::new();
    let mut truth = Vec::new();
    let mut outlier_blocks = Vec::new();
    let flat = |x: f64, y: f64, yaw: f64| {
        Pose::from_parts(Translation3::new(x, y, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    };

    let mut refs = vec![
        (SampleRole::Origin, flat(0.0, 0.0, config.origin_yaw)),
        (SampleRole::XAxis, flat(config.reference_distance, 0.0, config.origin_yaw + rng.random_range(-0.3..0.3))),
    ];
    for k in 0..config.xy_plane_samples {
        // Near the origin, off the X axis (0.5 ≤ |y| ≤ 1.5 m), inside the
        // volume; redrawn (≤ 50 times) until ≥ 2 base stations see it.
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        let y_max = if sign > 0.0 { config.volume_max[1] } else { -config.volume_min[1] };
        let mut pose = flat(0.0, sign * 0.5, 0.0);
        for _ in 0..50 {
            let y = sign * rng.random_range(0.5..y_max.clamp(0.6, 1.5));
            let x = rng.random_range(
                config.volume_min[0].max(-1.5)..config.volume_max[0].min(1.5).max(config.volume_min[0].max(-1.5) + 0.1),
            );
            pose = flat(x, y, rng.random_range(-3.1..3.1));
            if scene.visible_angles(&pose).len() >= 2 {
                break;
            }
        }
        refs.push((SampleRole::XyPlane, pose));
    }
    // Reference samples are averages of many packets: no dropouts, less
    // noise, and no reflections (the import's median/MAD filter drops a
    // reflected packet from a static recording).
    let ref_config = SceneConfig { dropout: 0.0, outliers: OutlierModel::default(), ..config.clone() };
    let ref_scale = 1.0 / (config.reference_averaging.max(1) as f64).sqrt();
    for (role, pose) in refs {
        let mut draws = Draws { rng: &mut rng, outliers: &mut orng };
        let angles =
            measure(&scene, &ref_config, &pose, ref_scale, None, &mut draws, &mut outlier_blocks, samples.len());
        samples.push(Sample { role, angles, time_s: None, observations: Vec::new() });
        truth.push(pose);
    }

    // A smooth random trajectory through the volume: straight legs of
    // `step` long moves (with jitter) between uniformly drawn waypoints, so
    // every part of a long volume is visited.
    let lo = Vector3::from(config.volume_min);
    let hi = Vector3::from(config.volume_max);
    let draw = |rng: &mut ChaCha8Rng| {
        Vector3::from_fn(|i, _| if hi[i] > lo[i] { rng.random_range(lo[i]..hi[i]) } else { lo[i] })
    };
    let mut pos = (lo + hi) * 0.5;
    let mut waypoint = draw(&mut rng);
    let mut yaw: f64 = 0.0;
    let step = 0.4;
    for role in [SampleRole::Space, SampleRole::Verification] {
        let n = if role == SampleRole::Space { config.space_samples } else { config.verification_samples };
        let mut made = 0;
        let mut attempts = 0;
        while made < n && attempts < 100 * (n + 1) {
            attempts += 1;
            let to = waypoint - pos;
            if to.norm() < step {
                waypoint = draw(&mut rng);
            }
            let dir = if to.norm() > 1e-9 { to.normalize() } else { Vector3::x() };
            let jitter =
                Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5));
            pos += (dir + jitter) * step.min(to.norm().max(0.05));
            for i in 0..3 {
                pos[i] = pos[i].clamp(lo[i], hi[i]);
            }
            yaw += rng.random_range(-0.8..0.8);
            let tilt = config.max_tilt;
            let pose = Pose::from_parts(
                Translation3::from(pos),
                UnitQuaternion::from_euler_angles(rng.random_range(-tilt..=tilt), rng.random_range(-tilt..=tilt), yaw),
            );
            let mut local_outliers = Vec::new();
            let angles = measure(
                &scene,
                config,
                &pose,
                1.0,
                config.max_bs_per_space_sample,
                &mut Draws { rng: &mut rng, outliers: &mut orng },
                &mut local_outliers,
                samples.len(),
            );
            if angles.len() < 2 {
                continue;
            }
            outlier_blocks.extend(local_outliers);
            samples.push(Sample { role, angles, time_s: None, observations: Vec::new() });
            truth.push(pose);
            made += 1;
        }
    }
    SimulatedSession {
        session: Session { deck: config.deck, samples },
        scene,
        true_world_from_cf: truth,
        outlier_blocks,
    }
}

/// One sensor's angles with Gaussian noise in the given domain (the noise of
/// every simulated measurement; the simulated Crazyflie's room uses it too).
pub fn add_noise<R: Rng>(a: &Lh1Angles, noise: &NoiseModel, rng: &mut R) -> Lh1Angles {
    let Ok(normal) = Normal::new(0.0, noise.sigma) else {
        return *a;
    };
    if noise.sigma <= 0.0 {
        return *a;
    }
    match noise.domain {
        NoiseDomain::Lh1 => {
            Lh1Angles { horizontal: a.horizontal + normal.sample(rng), vertical: a.vertical + normal.sample(rng) }
        }
        NoiseDomain::Lh2 => {
            let s = lh2_of_lh1(a);
            lh1_of_lh2(&Lh2Sweeps { first: s.first + normal.sample(rng), second: s.second + normal.sample(rng) })
        }
    }
}

/// The two random streams of a simulation: everything but the outliers, and
/// the outliers (module docs, determinism).
struct Draws<'a> {
    rng: &'a mut ChaCha8Rng,
    outliers: &'a mut ChaCha8Rng,
}

/// Noisy, possibly outlying angles of one sample (module docs, items 1–5).
#[allow(clippy::too_many_arguments)]
fn measure(
    scene: &Scene,
    config: &SceneConfig,
    world_from_cf: &Pose,
    noise_scale: f64,
    max_bs: Option<usize>,
    draws: &mut Draws<'_>,
    outliers: &mut Vec<(usize, BsId)>,
    sample_index: usize,
) -> BTreeMap<BsId, BsVectors> {
    let rng = &mut *draws.rng;
    let mut exact = scene.visible_angles(world_from_cf);
    exact.retain(|_, _| !(config.dropout > 0.0 && rng.random_bool(config.dropout.clamp(0.0, 1.0))));
    if let Some(m) = max_bs {
        if exact.len() > m {
            let keys: Vec<BsId> = exact.keys().copied().collect();
            let keep: Vec<BsId> = sample_indices(rng, keys.len(), m).into_iter().map(|i| keys[i]).collect();
            exact.retain(|k, _| keep.contains(k));
        }
    }
    let noise = NoiseModel { sigma: config.noise.sigma * noise_scale, domain: config.noise.domain };
    let mut out = BTreeMap::new();
    for (id, v) in exact {
        let mut noisy = v.0.map(|a| add_noise(&a, &noise, rng));
        let o = config.outliers;
        let orng = &mut *draws.outliers;
        if o.fraction > 0.0 && o.max_offset > 0.0 && orng.random_bool(o.fraction.clamp(0.0, 1.0)) {
            let k = orng.random_range(0..4);
            noisy[k].horizontal += orng.random_range(-o.max_offset..=o.max_offset);
            noisy[k].vertical += orng.random_range(-o.max_offset..=o.max_offset);
            outliers.push((sample_index, id));
        }
        out.insert(id, BsVectors(noisy));
    }
    out
}

/// Errors of an estimate against the truth, in the raw frame (the origin
/// sample's cf frame), so no alignment is involved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    /// Base-station position error, mean / max, m.
    pub bs_position_mean: f64,
    /// See `bs_position_mean`.
    pub bs_position_max: f64,
    /// Base-station rotation error, mean / max, rad.
    pub bs_rotation_mean: f64,
    /// See `bs_rotation_mean`.
    pub bs_rotation_max: f64,
    /// Deck position error over the samples with a pose, mean / max, m.
    pub cf_position_mean: f64,
    /// See `cf_position_mean`.
    pub cf_position_max: f64,
    /// Base-station position error after the best rigid alignment of the
    /// estimated positions onto the true ones (removes the gauge error of the
    /// single origin sample), mean / max, m.
    pub bs_position_aligned_mean: f64,
    /// See `bs_position_aligned_mean`.
    pub bs_position_aligned_max: f64,
    /// Base stations compared.
    pub bs_compared: usize,
    /// Samples compared.
    pub cf_compared: usize,
    /// Base stations of the truth missing from the estimate.
    pub bs_missing: usize,
}

impl SimulatedSession {
    /// Index of the first origin sample.
    fn origin_index(&self) -> usize {
        self.session.samples.iter().position(|s| s.role == SampleRole::Origin).unwrap_or(0)
    }

    /// True `raw_from_bs`: base-station poses in the origin sample's cf frame.
    pub fn true_raw_from_bs(&self) -> BTreeMap<BsId, Pose> {
        let cf0_from_world = self.true_world_from_cf[self.origin_index()].inverse();
        self.scene.world_from_bs.iter().map(|(&b, p)| (b, cf0_from_world * p)).collect()
    }

    /// True `raw_from_cf` of every sample.
    pub fn true_raw_from_cf(&self) -> Vec<Pose> {
        let cf0_from_world = self.true_world_from_cf[self.origin_index()].inverse();
        self.true_world_from_cf.iter().map(|p| cf0_from_world * p).collect()
    }

    /// Errors of an estimate given in the raw frame.
    pub fn errors_in_raw_frame(&self, raw_from_bs: &BTreeMap<BsId, Pose>, raw_from_cf: &[Option<Pose>]) -> PoseErrors {
        let mut e = PoseErrors::default();
        let truth = self.true_raw_from_bs();
        for (b, t) in &truth {
            let Some(p) = raw_from_bs.get(b) else {
                e.bs_missing += 1;
                continue;
            };
            let dp = (p.translation.vector - t.translation.vector).norm();
            let dr = p.rotation.angle_to(&t.rotation);
            e.bs_position_mean += dp;
            e.bs_position_max = e.bs_position_max.max(dp);
            e.bs_rotation_mean += dr;
            e.bs_rotation_max = e.bs_rotation_max.max(dr);
            e.bs_compared += 1;
        }
        if e.bs_compared > 0 {
            e.bs_position_mean /= e.bs_compared as f64;
            e.bs_rotation_mean /= e.bs_compared as f64;
        }
        let pairs: Vec<(Vector3<f64>, Vector3<f64>)> = truth
            .iter()
            .filter_map(|(b, t)| raw_from_bs.get(b).map(|p| (p.translation.vector, t.translation.vector)))
            .collect();
        if let Some(t_from_e) = rigid_fit(&pairs) {
            for (p, t) in &pairs {
                let d = (t_from_e * Point3::from(*p) - Point3::from(*t)).norm();
                e.bs_position_aligned_mean += d / pairs.len() as f64;
                e.bs_position_aligned_max = e.bs_position_aligned_max.max(d);
            }
        }
        for (p, t) in raw_from_cf.iter().zip(self.true_raw_from_cf()) {
            if let Some(p) = p {
                let dp = (p.translation.vector - t.translation.vector).norm();
                e.cf_position_mean += dp;
                e.cf_position_max = e.cf_position_max.max(dp);
                e.cf_compared += 1;
            }
        }
        if e.cf_compared > 0 {
            e.cf_position_mean /= e.cf_compared as f64;
        }
        e
    }
}

/// A weakly observed station (tests and demos): station `bs` keeps its
/// observations in the first `keep` space samples that see it and loses
/// them in the others; a space sample left with fewer than 2 stations
/// becomes a verification sample (evaluated, not used).
pub fn thin_station(session: &mut Session, bs: BsId, keep: usize) {
    let mut kept = 0;
    for smp in session.samples.iter_mut() {
        if smp.role == SampleRole::Space && smp.angles.contains_key(&bs) {
            kept += 1;
            if kept > keep {
                smp.angles.remove(&bs);
                if smp.angles.len() < 2 {
                    smp.role = SampleRole::Verification;
                }
            }
        }
    }
}

/// The session as one base station would have recorded it (single-station
/// tests and demos): the lowest-id station that every origin, x-axis and
/// xy-plane sample sees is kept, every other station's angles are dropped,
/// and so are samples left without angles. `None` when no station is seen
/// by all reference samples.
pub fn single_station_session(session: &Session) -> Option<(Session, BsId)> {
    let is_reference = |r: SampleRole| matches!(r, SampleRole::Origin | SampleRole::XAxis | SampleRole::XyPlane);
    let mut refs = session.samples.iter().filter(|s| is_reference(s.role));
    let first = refs.next()?;
    let bs = *first.angles.keys().find(|b| refs.clone().all(|s| s.angles.contains_key(b)))?;
    let mut out = session.clone();
    for s in &mut out.samples {
        s.angles.retain(|b, _| *b == bs);
    }
    out.samples.retain(|s| !s.angles.is_empty());
    Some((out, bs))
}

/// Least-squares rigid transform `b_from_a` with `b ≈ T·a` for point pairs
/// `(a, b)` (Kabsch); `None` for fewer than 3 pairs.
pub fn rigid_fit(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Pose> {
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let ca = pairs.iter().fold(Vector3::zeros(), |s, p| s + p.0) / n;
    let cb = pairs.iter().fold(Vector3::zeros(), |s, p| s + p.1) / n;
    let h = pairs.iter().fold(Matrix3::zeros(), |m, (a, b)| m + (a - ca) * (b - cb).transpose());
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (v_t.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = v_t.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = cb - rot * ca;
    Some(Pose::from_parts(Translation3::from(t), rot))
}

/// A capture of a moving deck (see [`simulate_moving`]).
///
/// The deck follows a smooth closed curve through the volume (a Lissajous
/// figure: every axis a sinusoid of its own frequency, so the path turns
/// continually), scaled so that its mean speed is `speed_m_s`, while it
/// yaws and tilts sinusoidally. Every base station reports one full
/// rotation at its own rate (`sweep_rate_hz` × (1 ± `rate_spread`)) and
/// phase, as LH2 stations do; a report exists when the station sees the
/// deck at that instant (visibility and dropout as for static samples) and
/// carries the LH2-domain noise of [`SceneConfig::noise`]. The reports are
/// in time order, as the firmware streams them, and are grouped into
/// samples by the time-window rule of the formats crate (a window starts at
/// a packet and takes every packet up to `window_s` after it; a sample
/// needs `min_bs` stations).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionConfig {
    /// Mean speed of the deck centre, m/s.
    pub speed_m_s: f64,
    /// Amplitude of the yaw oscillation, rad (its rate follows the path's).
    pub yaw_amplitude: f64,
    /// Length of the capture, s.
    pub duration_s: f64,
    /// Nominal rotation rate of a base station, Hz (LH2: ≈ 50).
    pub sweep_rate_hz: f64,
    /// Relative spread of the stations' rates (each draws from ±this).
    pub rate_spread: f64,
    /// Grouping window, s.
    pub window_s: f64,
    /// Minimum number of stations in a sample.
    pub min_bs: usize,
    /// LH2 rotor timing: every station turns at its channel's period
    /// (crate::model::lh2_rotor_period_s, instead of `sweep_rate_hz`), each
    /// sweep measures the deck at the instant its plane crosses each sensor,
    /// the noise is on the sweep angles, a packet's time is its second
    /// sweep's (the mean over the sensors) and it carries its sweep offsets.
    /// Off: every packet is one instant, as before.
    pub lh2_sweep_timing: bool,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            speed_m_s: 0.5,
            yaw_amplitude: 1.0,
            duration_s: 20.0,
            sweep_rate_hz: 50.0,
            rate_spread: 0.02,
            window_s: 0.010,
            min_bs: 2,
            lh2_sweep_timing: false,
        }
    }
}

/// A simulated moving capture: the session (static reference samples first,
/// then the grouped moving samples), its truth, and the packet stream.
#[derive(Clone, Debug)]
pub struct MovingSimulation {
    /// Session and truth; `true_world_from_cf` of a moving sample is the
    /// pose at its reference time (the mean of its packet times).
    pub sim: SimulatedSession,
    /// Every report in time order (what a stream log holds).
    pub packets: Vec<crate::types::TimedObservation>,
    /// True twist `[ω, v]` (world frame) of each sample at its reference
    /// time; zero for the static reference samples.
    pub true_twist: Vec<crate::motion::Twist>,
}

/// The deck's trajectory of a [`MotionConfig`] in `config`'s volume.
#[derive(Clone, Debug)]
pub struct Trajectory {
    center: Vector3<f64>,
    amplitude: Vector3<f64>,
    freq: Vector3<f64>,
    phase: Vector3<f64>,
    yaw_amplitude: f64,
    tilt: f64,
}

impl Trajectory {
    /// A path through the middle 70 % of the volume with mean speed `speed`.
    pub fn new(config: &SceneConfig, motion: &MotionConfig) -> Self {
        let lo = Vector3::from(config.volume_min);
        let hi = Vector3::from(config.volume_max);
        let center = (lo + hi) * 0.5 + Vector3::new(0.0, 0.0, 0.0);
        let amplitude = (hi - lo) * 0.35;
        // relative frequencies of a non-repeating figure, scaled to the speed
        let rel = Vector3::new(1.0, 1.37, 0.61);
        let phase = Vector3::new(0.0, 0.9, 2.1);
        let mut t = Trajectory {
            center,
            amplitude,
            freq: rel,
            phase,
            yaw_amplitude: motion.yaw_amplitude,
            tilt: config.max_tilt.min(0.3),
        };
        // mean speed of the unscaled figure over a long span, then rescale
        let n = 2000;
        let span = 200.0;
        let mean: f64 = (0..n).map(|k| t.velocity(span * k as f64 / n as f64).norm()).sum::<f64>() / n as f64;
        if mean > 0.0 {
            t.freq *= motion.speed_m_s / mean;
        }
        t
    }

    /// Position of the deck centre at time `t`, world, m.
    pub fn position(&self, t: f64) -> Vector3<f64> {
        self.center + Vector3::from_fn(|i, _| self.amplitude[i] * (self.freq[i] * t + self.phase[i]).sin())
    }

    /// Velocity at `t`, m/s.
    pub fn velocity(&self, t: f64) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.amplitude[i] * self.freq[i] * (self.freq[i] * t + self.phase[i]).cos())
    }

    /// `world_from_cf` at `t`.
    pub fn pose(&self, t: f64) -> Pose {
        let w = self.freq.x;
        let yaw = self.yaw_amplitude * (0.7 * w * t).sin();
        let roll = self.tilt * (1.3 * w * t + 0.4).sin();
        let pitch = self.tilt * (0.9 * w * t + 1.1).sin();
        Pose::from_parts(Translation3::from(self.position(t)), UnitQuaternion::from_euler_angles(roll, pitch, yaw))
    }

    /// Twist `[ω, v]` at `t` (world frame; ω by a central difference).
    pub fn twist(&self, t: f64) -> crate::motion::Twist {
        let h = 1e-5;
        let r = self.pose(t + h).rotation * self.pose(t - h).rotation.inverse();
        let w = r.scaled_axis() / (2.0 * h);
        let v = self.velocity(t);
        crate::motion::Twist::new(w.x, w.y, w.z, v.x, v.y, v.z)
    }
}

/// One LH2 revolution of station `b` starting at `t0` seen by the moving
/// deck ([`MotionConfig::lh2_sweep_timing`]): sweep `k` crosses a sensor
/// when the rotor phase equals the sensor's sweep angle (crate::model),
/// found by fixed-point iteration on the trajectory (converges to < 1e-12 s
/// in a few steps: the angle changes by ~1e-3 rad per ms).
fn swept_packet(
    scene: &Scene,
    traj: &Trajectory,
    b: BsId,
    t0: f64,
    sigma: f64,
    rng: &mut ChaCha8Rng,
) -> crate::types::TimedObservation {
    let period = crate::model::lh2_rotor_period_s(b).unwrap_or(0.02);
    let bs_from_world = scene.world_from_bs[&b].inverse();
    let phase = [2.0 * std::f64::consts::FRAC_PI_3, 4.0 * std::f64::consts::FRAC_PI_3];
    let normal = Normal::new(0.0, sigma.max(0.0)).ok();
    let mut sweeps = [Lh2Sweeps { first: 0.0, second: 0.0 }; 4];
    for (s, sensor) in scene.deck.sensors.iter().enumerate() {
        for k in 0..2 {
            let mut t = t0 + period * phase[k] / (2.0 * std::f64::consts::PI);
            let mut a = 0.0;
            for _ in 0..8 {
                let q = bs_from_world * (traj.pose(t) * sensor);
                let l = lh2_of_lh1(&crate::model::lh1_of_point(&q));
                a = if k == 0 { l.first } else { l.second };
                t = t0 + period * (a + phase[k]) / (2.0 * std::f64::consts::PI);
            }
            let n = normal.map_or(0.0, |d| d.sample(rng));
            if k == 0 {
                sweeps[s].first = a + n;
            } else {
                sweeps[s].second = a + n;
            }
        }
    }
    // the packet's time is the mean second-sweep instant (model::lh2_sweep_offsets_s)
    let mean_second = sweeps.iter().map(|x| x.second).sum::<f64>() / 4.0;
    let time_s = t0 + period * (mean_second + phase[1]) / (2.0 * std::f64::consts::PI);
    crate::types::TimedObservation {
        bs: b,
        time_s,
        angles: BsVectors(sweeps.map(|x| lh1_of_lh2(&x))),
        sweep_offsets_s: Some(crate::model::lh2_sweep_offsets_s(&sweeps, period)),
    }
}

/// Simulate a moving capture (see [`MotionConfig`]): the reference samples
/// of `config` (static, averaged over `reference_averaging` packets), then
/// `motion.duration_s` of streamed reports grouped into space samples.
/// `config.space_samples` and `verification_samples` are not used.
pub fn simulate_moving(config: &SceneConfig, motion: &MotionConfig) -> MovingSimulation {
    let refs = SceneConfig { space_samples: 0, verification_samples: 0, ..config.clone() };
    let mut sim = simulate(&refs);
    let mut true_twist = vec![crate::motion::Twist::zeros(); sim.session.samples.len()];
    let traj = Trajectory::new(config, motion);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(2);
    // every station's report times: own rate and phase
    let mut packets = Vec::new();
    let noise = config.noise;
    let ids: Vec<BsId> = sim.scene.world_from_bs.keys().copied().collect();
    let mut schedule: Vec<(f64, BsId)> = Vec::new();
    for &b in &ids {
        let rate = motion.sweep_rate_hz * (1.0 + rng.random_range(-1.0..=1.0) * motion.rate_spread);
        let period = match crate::model::lh2_rotor_period_s(b) {
            Some(p) if motion.lh2_sweep_timing => p,
            _ => 1.0 / rate.max(1e-3),
        };
        let mut t = rng.random_range(0.0..period);
        while t < motion.duration_s {
            schedule.push((t, b));
            t += period;
        }
    }
    crate::ordered::sort_by(&mut schedule, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for (t, b) in schedule {
        let pose = traj.pose(t);
        let bs = &sim.scene.world_from_bs[&b];
        if !sim.scene.is_visible(bs, &pose) {
            continue;
        }
        if config.dropout > 0.0 && rng.random_bool(config.dropout.clamp(0.0, 1.0)) {
            continue;
        }
        if motion.lh2_sweep_timing {
            // `t` is the rotor's start of this revolution
            packets.push(swept_packet(&sim.scene, &traj, b, t, noise.sigma, &mut rng));
            continue;
        }
        let exact = angles_of(&sim.scene.deck, &(bs.inverse() * pose));
        let angles = BsVectors(exact.0.map(|a| add_noise(&a, &noise, &mut rng)));
        packets.push(crate::types::TimedObservation { bs: b, time_s: t, angles, sweep_offsets_s: None });
    }
    // the time-window rule (formats::grouping::group_by_time, keep last)
    let mut start = 0;
    while start < packets.len() {
        let t0 = packets[start].time_s;
        let mut end = start;
        while end < packets.len() && packets[end].time_s - t0 <= motion.window_s {
            end += 1;
        }
        let obs = &packets[start..end];
        let mut angles = BTreeMap::new();
        for o in obs {
            angles.insert(o.bs, o.angles);
        }
        if angles.len() >= motion.min_bs.max(1) {
            let t_ref = obs.iter().map(|o| o.time_s).sum::<f64>() / obs.len() as f64;
            sim.session.samples.push(Sample {
                role: SampleRole::Space,
                angles,
                time_s: Some(t0),
                observations: obs.to_vec(),
            });
            sim.true_world_from_cf.push(traj.pose(t_ref));
            true_twist.push(traj.twist(t_ref));
        }
        start = end;
    }
    MovingSimulation { sim, packets, true_twist }
}
