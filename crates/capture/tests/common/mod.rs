//! Synthetic angle streams from a known scene (lhgeo_geometry::sim): every
//! visible station sends one packet per rotation (≈ 20 ms, slightly
//! different per station, as LH2 channels do) with Gaussian noise.
#![allow(dead_code)]

use std::collections::BTreeMap;

use lhgeo_capture::AnglePacket;
use lhgeo_geometry::sim::{Scene, SceneConfig};
use lhgeo_geometry::{BsId, BsVectors, Lh1Angles, Pose};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub struct Stream {
    pub scene: Scene,
    pub rng: ChaCha8Rng,
    pub sigma: f64,
}

/// Deck pose at (x, y, z), level, yawed by `yaw` rad.
pub fn pose(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Pose::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw))
}

pub fn period(bs: BsId) -> f64 {
    0.02 * (1.0 + 0.004 * f64::from(bs))
}

pub fn phase(bs: BsId) -> f64 {
    0.0047 * f64::from(bs)
}

impl Stream {
    /// Scene A (4 stations on a ring), LH1 noise σ = 1e-4 rad, seeded.
    pub fn new(seed: u64) -> Self {
        Stream { scene: Scene::new(&SceneConfig::preset_a()), rng: ChaCha8Rng::seed_from_u64(seed), sigma: 1e-4 }
    }

    /// Exact angles of every station that sees the deck at `pose`.
    pub fn truth(&self, pose: &Pose) -> BTreeMap<BsId, BsVectors> {
        self.scene.visible_angles(pose)
    }

    fn noisy(&mut self, v: &BsVectors) -> BsVectors {
        let n = Normal::new(0.0, self.sigma).unwrap();
        let mut out = *v;
        for a in out.0.iter_mut() {
            *a = Lh1Angles {
                horizontal: a.horizontal + n.sample(&mut self.rng),
                vertical: a.vertical + n.sample(&mut self.rng),
            };
        }
        out
    }

    /// Packets of a deck whose pose at time t is `pose_at(t)`, for t in [t0, t1), in time order.
    pub fn moving(&mut self, t0: f64, t1: f64, pose_at: impl Fn(f64) -> Pose) -> Vec<AnglePacket> {
        let ids: Vec<BsId> = self.scene.world_from_bs.keys().copied().collect();
        let mut out = Vec::new();
        for bs in ids {
            let (p, ph) = (period(bs), phase(bs));
            let mut n = ((t0 - ph) / p).ceil().max(0.0) as i64;
            loop {
                let t = ph + n as f64 * p;
                if t >= t1 {
                    break;
                }
                if t >= t0 {
                    if let Some(v) = self.truth(&pose_at(t)).get(&bs).copied() {
                        let angles = self.noisy(&v);
                        out.push(AnglePacket { time_s: t, bs, angles, matched: None });
                    }
                }
                n += 1;
            }
        }
        out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
        out
    }

    /// Packets of a deck resting at `pose` for t in [t0, t1).
    pub fn still(&mut self, pose: &Pose, t0: f64, t1: f64) -> Vec<AnglePacket> {
        let p = *pose;
        self.moving(t0, t1, move |_| p)
    }
}

/// Largest |a − b| over all angles of the stations both have.
pub fn max_diff(a: &BTreeMap<BsId, BsVectors>, b: &BTreeMap<BsId, BsVectors>) -> f64 {
    let mut worst: f64 = 0.0;
    for (bs, va) in a {
        if let Some(vb) = b.get(bs) {
            for (x, y) in va.0.iter().zip(vb.0.iter()) {
                worst = worst.max((x.horizontal - y.horizontal).abs()).max((x.vertical - y.vertical).abs());
            }
        }
    }
    worst
}
