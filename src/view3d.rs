//! The 3D view's math, without a web API: what the solved geometry looks
//! like from an orbiting perspective camera, as a list of 2D strokes, dots and
//! markers that `ui::view3d` paints on a canvas. Also the view's own state
//! (camera, selection) and its reducer, picking, the caption, and the clamp
//! that keeps absurd positions (non-finite, or beyond [`ROOM_BOUND_M`]) out of
//! every picture, the SVG top view's included. Host-tested.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};

use lhgeo_geometry::describe::{station_label, station_number};
use lhgeo_geometry::{BsId, Pose, SampleRole, SystemType};
use nalgebra::{Isometry3, Perspective3, Point3, Vector3};

use crate::messages::{JobResult, Outcome, Suggestion};

/// Farther than this from the origin (on any axis) is not a room: such a
/// position is listed as out of range instead of drawn.
pub const ROOM_BOUND_M: f64 = 1000.0;
/// At most this many grid lines per axis, whatever the room's size.
pub const MAX_GRID_LINES: usize = 40;
/// Vertical field of view of the camera.
pub const CAMERA_FOV_Y_RAD: f64 = 50.0 * PI / 180.0;
/// Length of a station's field-of-view frustum along its optical axis, m.
pub const FRUSTUM_LENGTH_M: f64 = 0.35;
/// Crossing-beam error above which a sample is drawn red (as the tables).
pub const BAD_BEAM_M: f64 = 0.010;
/// Screen distance within which a click picks a station marker, px.
pub const PICK_STATION_PX: f64 = 14.0;
/// Screen distance within which a click picks a sample, px.
pub const PICK_SAMPLE_PX: f64 = 7.0;
const MIN_DISTANCE_M: f64 = 0.05;
const MAX_DISTANCE_M: f64 = 4.0 * ROOM_BOUND_M;

/// `p` when it can be drawn: finite and within the room bound.
pub fn in_range(p: [f64; 3]) -> Option<Point3<f64>> {
    p.iter().all(|v| v.is_finite() && v.abs() <= ROOM_BOUND_M).then(|| Point3::from(p))
}

/// Grid lines covering `lo..=hi` at a round spacing (1, 2, 5 × 10ⁿ m, at
/// least 1 m) that keeps their number at most [`MAX_GRID_LINES`]. Empty for
/// non-finite or reversed bounds, so no input can ask for a billion lines.
pub fn grid_lines(lo: f64, hi: f64) -> (f64, Vec<f64>) {
    if !(lo.is_finite() && hi.is_finite()) || hi < lo {
        return (1.0, vec![]);
    }
    let span = hi - lo;
    let mut step = 1.0;
    'search: for decade in [1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12] {
        for m in [1.0, 2.0, 5.0] {
            step = m * decade;
            if span / step + 2.0 <= MAX_GRID_LINES as f64 {
                break 'search;
            }
        }
    }
    let (first, last) = ((lo / step).floor(), (hi / step).ceil());
    if last - first + 1.0 > MAX_GRID_LINES as f64 {
        return (step, vec![]);
    }
    let (first, last) = (first as i64, last as i64);
    (step, (first..=last).map(|i| i as f64 * step).collect())
}

/// Half a station's field of view across and along the sweep (+Y and +Z
/// of its frame), rad: LH2 150°×110°, LH1 120°×120°.
pub fn half_fov(system: SystemType) -> (f64, f64) {
    match system {
        SystemType::Lh1 => (60f64.to_radians(), 60f64.to_radians()),
        _ => (75f64.to_radians(), 55f64.to_radians()),
    }
}

/// The largest uncertainty ellipsoid is drawn about this long (its major
/// semi-axis), m, once scaled.
pub const ELLIPSOID_SHOWN_M: f64 = 0.25;
/// Segments of each of an ellipsoid's three principal ellipses.
const ELLIPSE_SEGMENTS: usize = 32;

/// The factor (1, 2 or 5 × 10ⁿ, at least 1) that brings the largest 1σ
/// semi-axis among `major_sigmas_m` to about [`ELLIPSOID_SHOWN_M`]: real
/// uncertainties are millimetres, invisible at room scale.
pub fn ellipsoid_scale(major_sigmas_m: impl Iterator<Item = f64>) -> f64 {
    let largest = major_sigmas_m.filter(|v| v.is_finite() && *v > 0.0).fold(0.0, f64::max);
    if largest == 0.0 {
        return 1.0;
    }
    let want = ELLIPSOID_SHOWN_M / largest;
    let p = 10f64.powf(want.log10().floor());
    let k = [5.0, 2.0, 1.0].into_iter().map(|m| m * p).find(|k| *k <= want).unwrap_or(p);
    k.max(1.0)
}

/// Points of the principal ellipse of `u` (1σ, m) in the plane of axes
/// `i` and `j`, around `centre`, scaled by `scale`.
fn ellipse(centre: Point3<f64>, u: &([f64; 3], [Vector3<f64>; 3]), i: usize, j: usize, scale: f64) -> Vec<Point3<f64>> {
    (0..=ELLIPSE_SEGMENTS)
        .map(|k| {
            let t = 2.0 * PI * k as f64 / ELLIPSE_SEGMENTS as f64;
            centre + scale * (u.1[i] * (u.0[i] * t.cos()) + u.1[j] * (u.0[j] * t.sin()))
        })
        .collect()
}

/// How well a station is known, which its colour says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StationState {
    /// Solved, no notes.
    Good,
    /// Solved with notes (weakly observed, one station).
    Weak,
    /// Not estimated: loaded from a system config as it is.
    NotSolved,
}

/// A station the view draws.
#[derive(Clone, Debug, PartialEq)]
pub struct StationMark {
    pub id: BsId,
    pub position: Point3<f64>,
    /// The far corners of its field of view at [`FRUSTUM_LENGTH_M`] along
    /// its optical axis (+X of its frame), world frame, in ring order.
    pub frustum: Option<[Point3<f64>; 4]>,
    pub state: StationState,
    /// Its notes in words (empty: none).
    pub notes: String,
    /// Its 1σ position uncertainty: standard deviations, m, along world
    /// axes (unit vectors), largest first.
    pub uncertainty: Option<([f64; 3], [Vector3<f64>; 3])>,
}

/// A used sample the view draws.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleMark {
    /// Index in the solved session.
    pub index: usize,
    /// What the user knows it by ("#12": the capture document's id, else
    /// its 1-based position in the file).
    pub name: String,
    pub role: SampleRole,
    pub position: Point3<f64>,
    /// Stations whose observation the solve used.
    pub stations: Vec<BsId>,
    /// Stations whose observation the solve rejected as an outlier.
    pub rejected_stations: Vec<BsId>,
    pub error_m: Option<f64>,
}

/// What the view shows of one result, built once per result.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    /// Drawable stations, by id.
    pub stations: Vec<StationMark>,
    pub samples: Vec<SampleMark>,
    /// Used samples shared by each pair of stations (lower id first).
    pub links: BTreeMap<(BsId, BsId), usize>,
    /// Stations that saw samples but have no geometry.
    pub unsolved: Vec<BsId>,
    /// Stations whose position is non-finite or beyond the room bound.
    pub out_of_range_stations: Vec<BsId>,
    /// Used samples whose position is non-finite or beyond the room bound.
    pub out_of_range_samples: usize,
    /// Box around everything drawn, the origin included.
    pub min: Point3<f64>,
    pub max: Point3<f64>,
    /// Uncertainty ellipsoids are drawn this many times their 1σ size, so
    /// that the largest is visible beside the room ([`ellipsoid_scale`]).
    pub ellipsoid_scale: f64,
    /// Where one more sample would help the weakest station most (the
    /// suggest engine's answer for a live session), world metres.
    pub suggestions: Vec<Point3<f64>>,
    /// One station: the other candidate geometry, drawn dashed beside the
    /// picked one (position and field-of-view corners).
    pub other_candidate: Vec<(BsId, Point3<f64>, Option<[Point3<f64>; 4]>)>,
    /// A geometry compared with this one (crate::compare): its name and
    /// stations, drawn dashed, each joined to its counterpart here.
    pub compared: Option<(String, Vec<(BsId, Point3<f64>)>)>,
    /// Lines a teaching step draws (crate::teach): a sample's rays to both
    /// of its mirror poses, the chain's joins.
    pub guides: Vec<(Point3<f64>, Point3<f64>)>,
    /// What a teaching step's dashed poses and guide lines are, in words
    /// (replaces the one-station candidate's sentence in the caption).
    pub legend: Option<String>,
    /// The simulated drone (classroom mode): its centre and the ends of its
    /// four arms, the first along its +x (where it points).
    pub drone: Option<(Point3<f64>, [Point3<f64>; 4])>,
}

/// Half the span of the drawn drone, m: a Crazyflie is some 10 cm across
/// its motors; drawn twice that, so it stands out in a room.
pub const DRONE_ARM_M: f64 = 0.1;

/// The far corners of the field of view of a station at `world_from_bs`,
/// [`FRUSTUM_LENGTH_M`] along its optical axis (+X of its frame), in ring
/// order.
pub fn station_frustum(world_from_bs: &Pose, system: SystemType) -> [Point3<f64>; 4] {
    let (h, v) = half_fov(system);
    let (ty, tz) = (h.tan(), v.tan());
    let l = FRUSTUM_LENGTH_M;
    let position = Point3::from(world_from_bs.translation.vector);
    [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)]
        .map(|(sy, sz)| position + world_from_bs.rotation * Vector3::new(l, sy * l * ty, sz * l * tz))
}

/// Radius of the ring that marks a suggested sample position, m.
pub const SUGGESTION_RING_M: f64 = 0.15;

fn rotation_ok(p: &Isometry3<f64>) -> bool {
    p.rotation.coords.iter().all(|v| v.is_finite())
}

impl Scene {
    /// The scene with `suggestions` drawn where the user should sample next
    /// (those out of range are left out).
    pub fn with_suggestions(mut self, suggestions: &[Suggestion]) -> Scene {
        self.suggestions = suggestions.iter().filter_map(|s| in_range(s.position_m)).collect();
        self
    }

    /// The scene with the simulated drone at `world_from_cf` (left out when
    /// out of range).
    pub fn with_drone(mut self, world_from_cf: &Pose) -> Scene {
        let t = world_from_cf.translation.vector;
        self.drone = in_range([t.x, t.y, t.z]).filter(|_| rotation_ok(world_from_cf)).map(|c| {
            let arm = |x: f64, y: f64| c + world_from_cf.rotation * Vector3::new(x, y, 0.0) * DRONE_ARM_M;
            (c, [arm(1.0, 0.0), arm(0.0, 1.0), arm(-1.0, 0.0), arm(0.0, -1.0)])
        });
        if let Some((c, _)) = self.drone {
            self.min = self.min.inf(&c);
            self.max = self.max.sup(&c);
        }
        self
    }

    /// The scene with `c`'s stations drawn beside this one's (those out of
    /// range are left out; the box grows to hold the rest).
    pub fn with_comparison(mut self, c: &crate::compare::Comparison) -> Scene {
        let stations: Vec<(BsId, Point3<f64>)> = c
            .world_from_bs
            .iter()
            .filter_map(|(&id, q)| {
                let t = q.translation.vector;
                in_range([t.x, t.y, t.z]).map(|p| (id, p))
            })
            .collect();
        for (_, p) in &stations {
            self.min = self.min.inf(p);
            self.max = self.max.sup(p);
        }
        self.compared = Some((c.name.clone(), stations));
        self
    }

    pub fn from_result(r: &JobResult) -> Scene {
        let loaded = matches!(r.outcome, Outcome::Loaded);
        // the corners at the drawn position (the pose's own, unless that is out of range)
        let corners = |q: &Pose, position: Point3<f64>| {
            let origin = Point3::from(q.translation.vector);
            station_frustum(q, r.system_type).map(|c| position + (c - origin))
        };
        let mut s = Scene::default();
        if let Some(alt) = &r.alternative {
            for (&id, q) in &alt.world_from_bs {
                let t = q.translation.vector;
                if let Some(position) = in_range([t.x, t.y, t.z]) {
                    s.other_candidate.push((id, position, rotation_ok(q).then(|| corners(q, position))));
                }
            }
        }
        for b in &r.base_stations {
            let Some(p) = b.position_m else {
                s.unsolved.push(b.id);
                continue;
            };
            let Some(position) = in_range(p) else {
                s.out_of_range_stations.push(b.id);
                continue;
            };
            let frustum = r.world_from_bs.get(&b.id).filter(|q| rotation_ok(q)).map(|q| corners(q, position));
            let state = if loaded {
                StationState::NotSolved
            } else if b.notes.is_empty() {
                StationState::Good
            } else {
                StationState::Weak
            };
            let notes = b.notes.iter().map(ToString::to_string).collect::<Vec<_>>().join("; ");
            let uncertainty = b
                .uncertainty
                .filter(|u| u.sigmas_m.iter().chain(u.axes.iter().flatten()).all(|v| v.is_finite()))
                .map(|u| (u.sigmas_m, u.axes.map(Vector3::from)));
            s.stations.push(StationMark { id: b.id, position, frustum, state, notes, uncertainty });
        }
        lhgeo_geometry::ordered::sort_by_key(&mut s.stations, |m| m.id);
        s.ellipsoid_scale = ellipsoid_scale(s.stations.iter().filter_map(|m| m.uncertainty.map(|u| u.0[0])));
        for row in &r.samples {
            let Some(p) = row.position_m else { continue };
            let Some(position) = in_range(p) else {
                s.out_of_range_samples += 1;
                continue;
            };
            let (rejected, stations): (Vec<BsId>, Vec<BsId>) =
                row.stations.iter().partition(|id| row.rejected_stations.contains(id));
            for (i, &a) in stations.iter().enumerate() {
                for &b in &stations[i + 1..] {
                    *s.links.entry((a.min(b), a.max(b))).or_default() += 1;
                }
                if !r.base_stations.iter().any(|b| b.id == a) && !s.unsolved.contains(&a) {
                    s.unsolved.push(a);
                }
            }
            let name = r.sample_name(row.index);
            s.samples.push(SampleMark {
                index: row.index,
                name,
                role: row.role,
                position,
                stations,
                rejected_stations: rejected,
                error_m: row.crossing_beam_m,
            });
        }
        s.unsolved.sort_unstable();
        let pts = s
            .stations
            .iter()
            .map(|m| m.position)
            .chain(s.samples.iter().map(|m| m.position))
            .chain(s.other_candidate.iter().map(|c| c.1));
        let (mut min, mut max) = (Point3::origin(), Point3::origin());
        for p in pts {
            min = min.inf(&p);
            max = max.sup(&p);
        }
        s.min = min;
        s.max = max;
        s
    }

    /// Where station `id` is drawn.
    pub fn position_of(&self, id: BsId) -> Option<Point3<f64>> {
        self.station(id).map(|m| m.position)
    }

    fn station(&self, id: BsId) -> Option<&StationMark> {
        self.stations.iter().find(|m| m.id == id)
    }

    fn sample(&self, index: usize) -> Option<&SampleMark> {
        self.samples.iter().find(|m| m.index == index)
    }

    /// The stations `id` shares used samples with, most shared first.
    pub fn links_of(&self, id: BsId) -> Vec<(BsId, usize)> {
        let mut v: Vec<_> = self
            .links
            .iter()
            .filter_map(|(&(a, b), &n)| match (a == id, b == id) {
                (true, _) => Some((b, n)),
                (_, true) => Some((a, n)),
                _ => None,
            })
            .collect();
        lhgeo_geometry::ordered::sort_by(&mut v, |x, y| y.1.cmp(&x.1).then(x.0.cmp(&y.0)));
        v
    }

    /// The floor grid: its spacing (m) and the x and y of its lines, over
    /// everything drawn with half a metre of margin, at one spacing for both.
    pub fn grid(&self) -> (Vec<f64>, Vec<f64>) {
        let step = self.grid_step();
        let lines = |lo: f64, hi: f64| -> Vec<f64> {
            ((lo / step).floor() as i64..=(hi / step).ceil() as i64).map(|i| i as f64 * step).collect()
        };
        (lines(self.min.x - 0.5, self.max.x + 0.5), lines(self.min.y - 0.5, self.max.y + 0.5))
    }

    /// Spacing of [`Scene::grid`], m.
    pub fn grid_step(&self) -> f64 {
        let (sx, _) = grid_lines(self.min.x - 0.5, self.max.x + 0.5);
        let (sy, _) = grid_lines(self.min.y - 0.5, self.max.y + 0.5);
        sx.max(sy)
    }

    /// Where a dragged drone may go: the box of the stations and the origin,
    /// [`DRAG_MARGIN_M`] wider and higher, from the floor up.
    pub fn drag_box(&self) -> (Point3<f64>, Point3<f64>) {
        let (lo, hi) = self
            .stations
            .iter()
            .fold((Point3::origin(), Point3::origin()), |(lo, hi), m| (lo.inf(&m.position), hi.sup(&m.position)));
        let m = DRAG_MARGIN_M;
        (Point3::new(lo.x - m, lo.y - m, 0.0), Point3::new(hi.x + m, hi.y + m, hi.z.max(0.0) + m))
    }

    /// Every point the picture must show.
    fn extent_points(&self) -> impl Iterator<Item = Point3<f64>> + '_ {
        let stations =
            self.stations.iter().flat_map(|m| std::iter::once(m.position).chain(m.frustum.into_iter().flatten()));
        stations.chain(self.samples.iter().map(|m| m.position)).chain([Point3::origin()])
    }

    /// Centre and radius of a sphere around everything drawn.
    pub fn bounds(&self) -> (Point3<f64>, f64) {
        let c = nalgebra::center(&self.min, &self.max);
        (c, ((self.max - self.min).norm() / 2.0).max(1.0))
    }

    /// "3D view: 4 base stations, 120 samples".
    pub fn summary(&self) -> String {
        let mut s = format!(
            "3D view: {} base station{}, {} sample{}",
            self.stations.len(),
            plural(self.stations.len()),
            self.samples.len(),
            plural(self.samples.len())
        );
        let out = self.out_of_range_stations.len() + self.out_of_range_samples;
        if out > 0 {
            s.push_str(&format!(", {out} out of range"));
        }
        s
    }

    /// Which stations and samples are not drawn, in words (empty: none).
    pub fn out_of_range_text(&self) -> String {
        let mut parts: Vec<String> = self.out_of_range_stations.iter().map(|&id| station_label(id)).collect();
        if self.out_of_range_samples > 0 {
            parts.push(format!("{} sample{}", self.out_of_range_samples, plural(self.out_of_range_samples)));
        }
        if parts.is_empty() {
            return String::new();
        }
        format!("Out of range (non-finite or farther than {ROOM_BOUND_M:.0} m, not drawn): {}.", parts.join(", "))
    }
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// An orbit camera: looks at `target` from `distance` away, from the
/// direction given by `yaw` (about world +Z, from +X) and `pitch` (up from
/// the floor plane, ±90° included: the top view).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub target: Point3<f64>,
    pub yaw: f64,
    pub pitch: f64,
    pub distance: f64,
}

/// The fixed views the buttons offer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// From above the front-left corner, everything in view.
    Home,
    /// From above: +X right, +Y up.
    Top,
    /// From −Y: +X right, +Z up.
    Front,
    /// From +X: +Y right, +Z up.
    Side,
}

impl Camera {
    /// The `preset` view of a scene, with all of it in a `w`×`h` viewport:
    /// the nearest distance at which every
    /// drawn point (stations, their fields of view, samples, the origin) is
    /// inside the field of view, with a margin for the markers. (The
    /// corners of the scene's box would leave a ring of stations small.)
    pub fn preset(p: Preset, scene: &Scene, w: f64, h: f64) -> Camera {
        let (target, _) = scene.bounds();
        let (yaw, pitch) = match p {
            Preset::Home => (-120f64.to_radians(), 30f64.to_radians()),
            Preset::Top => (-FRAC_PI_2, FRAC_PI_2),
            Preset::Front => (-FRAC_PI_2, 0.0),
            Preset::Side => (0.0, 0.0),
        };
        let mut c = Camera { target, yaw, pitch, distance: 1.0 };
        let aspect = if w > 0.0 && h > 0.0 { w / h } else { 1.0 };
        let tan_y = (CAMERA_FOV_Y_RAD / 2.0).tan();
        let tan_x = tan_y * aspect;
        let (b, u) = (c.back(), c.up());
        let r = u.cross(&b);
        let mut d: f64 = 1.0;
        for p in scene.extent_points() {
            let q = p - target;
            let z = q.dot(&b);
            d = d.max(z + q.dot(&r).abs() / tan_x).max(z + q.dot(&u).abs() / tan_y);
        }
        c.distance = (d * 1.12).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
        c
    }

    /// Unit vector from the target to the eye.
    fn back(&self) -> Vector3<f64> {
        let (cp, sp) = (self.pitch.cos(), self.pitch.sin());
        Vector3::new(cp * self.yaw.cos(), cp * self.yaw.sin(), sp)
    }

    /// The screen's up direction: the derivative of `back` in pitch, which
    /// is defined at ±90° too (where world +Z is the view direction).
    fn up(&self) -> Vector3<f64> {
        let (cp, sp) = (self.pitch.cos(), self.pitch.sin());
        Vector3::new(-sp * self.yaw.cos(), -sp * self.yaw.sin(), cp)
    }

    pub fn eye(&self) -> Point3<f64> {
        self.target + self.back() * self.distance
    }

    /// Turns the camera about the target (radians); the distance stays.
    pub fn orbit(&mut self, d_yaw: f64, d_pitch: f64) {
        self.yaw = (self.yaw + d_yaw).rem_euclid(2.0 * PI);
        self.pitch = (self.pitch + d_pitch).clamp(-FRAC_PI_2, FRAC_PI_2);
    }

    /// Moves the target with the picture: `dx`, `dy` screen px (right, down)
    /// in a viewport `h` px high.
    pub fn pan(&mut self, dx: f64, dy: f64, h: f64) {
        let m_per_px = 2.0 * self.distance * (CAMERA_FOV_Y_RAD / 2.0).tan() / h.max(1.0);
        let right = self.up().cross(&self.back());
        let t = self.target - right * dx * m_per_px + self.up() * dy * m_per_px;
        self.target = t.map(|v| v.clamp(-ROOM_BOUND_M, ROOM_BOUND_M));
    }

    /// Multiplies the distance to the target (< 1: closer).
    pub fn zoom(&mut self, factor: f64) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance * factor).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
        }
    }
}

/// World → screen for one camera and viewport (CSS px, y down).
pub struct Projector {
    view: Isometry3<f64>,
    proj: Perspective3<f64>,
    near: f64,
    w: f64,
    h: f64,
}

impl Projector {
    pub fn new(c: &Camera, w: f64, h: f64) -> Projector {
        let (w, h) = (w.max(1.0), h.max(1.0));
        let near = (c.distance * 1e-3).max(1e-3);
        Projector {
            view: Isometry3::look_at_rh(&c.eye(), &c.target, &c.up()),
            proj: Perspective3::new(w / h, CAMERA_FOV_Y_RAD, near, c.distance + 4.0 * ROOM_BOUND_M),
            near,
            w,
            h,
        }
    }

    fn screen(&self, v: &Point3<f64>) -> [f64; 2] {
        let n = self.proj.project_point(v);
        [(n.x + 1.0) * 0.5 * self.w, (1.0 - n.y) * 0.5 * self.h]
    }

    fn in_front(&self, v: &Point3<f64>) -> bool {
        -v.z >= self.near
    }

    /// Screen position of `p`; `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        let v = self.view * p;
        self.in_front(&v).then(|| self.screen(&v))
    }

    /// Distance of `p` in front of the camera (for drawing far to near).
    pub fn depth(&self, p: &Point3<f64>) -> f64 {
        -(self.view * p).z
    }

    /// The ray from the eye through screen point (`x`, `y`): its origin and
    /// unit direction in the world frame (the inverse of [`Self::project`]).
    pub fn ray(&self, x: f64, y: f64) -> (Point3<f64>, Vector3<f64>) {
        let tan_y = (self.proj.fovy() / 2.0).tan();
        let (nx, ny) = (2.0 * x / self.w - 1.0, 1.0 - 2.0 * y / self.h);
        let inv = self.view.inverse();
        let d = inv * Vector3::new(nx * tan_y * self.proj.aspect(), ny * tan_y, -1.0);
        (inv * Point3::origin(), d.normalize())
    }

    /// The part of segment `a`–`b` in front of the camera, on screen.
    pub fn segment(&self, a: &Point3<f64>, b: &Point3<f64>) -> Option<([f64; 2], [f64; 2])> {
        let (mut va, mut vb) = (self.view * a, self.view * b);
        match (self.in_front(&va), self.in_front(&vb)) {
            (true, true) => {}
            (false, false) => return None,
            (fa, _) => {
                // cut at the near plane z = −near
                let t = (-self.near - va.z) / (vb.z - va.z);
                let cut = va + (vb - va) * t;
                if fa {
                    vb = cut;
                } else {
                    va = cut;
                }
            }
        }
        Some((self.screen(&va), self.screen(&vb)))
    }
}

/// What is selected in the view.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Selection {
    Station(BsId),
    /// By session index.
    Sample(usize),
}

/// The view's own state: kept in the component, not in the page's state.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewState {
    pub camera: Camera,
    pub selected: Option<Selection>,
    pub colour_by_error: bool,
    /// Viewport, CSS px.
    pub size: (f64, f64),
    /// The preset the camera is at; `None` once the user moved it. A new
    /// result or viewport re-frames a preset and keeps a moved camera.
    pub preset: Option<Preset>,
}

/// What can happen to the view.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ViewAction {
    /// A new result: keep the camera if the user moved it, keep the selection if it still exists.
    Scene,
    /// Drag by screen px.
    Orbit {
        dx: f64,
        dy: f64,
    },
    Pan {
        dx: f64,
        dy: f64,
    },
    Zoom(f64),
    Preset(Preset),
    /// Click at a screen position: pick what is there (nothing: clear).
    Click {
        x: f64,
        y: f64,
    },
    NextStation,
    PreviousStation,
    /// Enter: select the first station when nothing is.
    Activate,
    Clear,
    Resize {
        w: f64,
        h: f64,
    },
    ColourByError(bool),
}

/// Radians per dragged pixel.
pub const ORBIT_RAD_PER_PX: f64 = 0.008;

impl ViewState {
    pub fn new(scene: &Scene, w: f64, h: f64) -> ViewState {
        ViewState {
            camera: Camera::preset(Preset::Home, scene, w, h),
            selected: None,
            colour_by_error: false,
            size: (w, h),
            preset: Some(Preset::Home),
        }
    }

    pub fn reduce(mut self, a: ViewAction, scene: &Scene) -> ViewState {
        let (w, h) = self.size;
        match a {
            ViewAction::Scene => {
                if let Some(p) = self.preset {
                    self.camera = Camera::preset(p, scene, w, h);
                }
                self.selected = self.selected.filter(|s| match *s {
                    Selection::Station(id) => scene.station(id).is_some(),
                    Selection::Sample(i) => scene.sample(i).is_some(),
                });
            }
            ViewAction::Orbit { dx, dy } => {
                self.camera.orbit(-dx * ORBIT_RAD_PER_PX, dy * ORBIT_RAD_PER_PX);
                self.preset = None;
            }
            ViewAction::Pan { dx, dy } => {
                self.camera.pan(dx, dy, h);
                self.preset = None;
            }
            ViewAction::Zoom(f) => {
                self.camera.zoom(f);
                self.preset = None;
            }
            ViewAction::Preset(p) => {
                self.camera = Camera::preset(p, scene, w, h);
                self.preset = Some(p);
            }
            ViewAction::Click { x, y } => self.selected = pick(scene, &Projector::new(&self.camera, w, h), x, y),
            ViewAction::NextStation | ViewAction::PreviousStation => {
                let ids: Vec<BsId> = scene.stations.iter().map(|m| m.id).collect();
                if !ids.is_empty() {
                    let forward = a == ViewAction::NextStation;
                    let at = match self.selected {
                        Some(Selection::Station(id)) => ids.iter().position(|&i| i == id),
                        _ => None,
                    };
                    let n = ids.len();
                    let next = match (at, forward) {
                        (None, true) => 0,
                        (None, false) => n - 1,
                        (Some(i), true) => (i + 1) % n,
                        (Some(i), false) => (i + n - 1) % n,
                    };
                    self.selected = Some(Selection::Station(ids[next]));
                }
            }
            ViewAction::Activate => {
                if self.selected.is_none() {
                    self.selected = scene.stations.first().map(|m| Selection::Station(m.id));
                }
            }
            ViewAction::Clear => self.selected = None,
            ViewAction::Resize { w, h } => {
                self.size = (w, h);
                if let Some(p) = self.preset {
                    self.camera = Camera::preset(p, scene, w, h);
                }
            }
            ViewAction::ColourByError(on) => self.colour_by_error = on,
        }
        self
    }

    /// The selected station, for `data-selected` ("3"; empty: none).
    pub fn selected_station_number(&self) -> String {
        match self.selected {
            Some(Selection::Station(id)) => station_number(id).to_string(),
            _ => String::new(),
        }
    }
}

/// The station marker within [`PICK_STATION_PX`] of (`x`, `y`) nearest to it,
/// else the nearest sample within [`PICK_SAMPLE_PX`].
pub fn pick(scene: &Scene, pr: &Projector, x: f64, y: f64) -> Option<Selection> {
    let d2 = |p: &Point3<f64>| pr.project(p).map(|[sx, sy]| (sx - x).powi(2) + (sy - y).powi(2));
    let nearest = |limit: f64, it: &mut dyn Iterator<Item = (Selection, Option<f64>)>| {
        it.filter_map(|(s, d)| d.filter(|d| *d <= limit * limit).map(|d| (s, d)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(s, _)| s)
    };
    nearest(PICK_STATION_PX, &mut scene.stations.iter().map(|m| (Selection::Station(m.id), d2(&m.position)))).or_else(
        || nearest(PICK_SAMPLE_PX, &mut scene.samples.iter().map(|m| (Selection::Sample(m.index), d2(&m.position)))),
    )
}

/// Screen distance within which a press grabs the simulated drone, px.
pub const PICK_DRONE_PX: f64 = 14.0;
/// How far past the box of the stations and the origin a dragged drone may
/// go, m (a ray that grazes the floor would otherwise send it kilometres off).
pub const DRAG_MARGIN_M: f64 = 1.0;

/// Where the ray from `origin` along `dir` meets the plane through `p` with
/// normal `n`; `None` when it runs (nearly) parallel to it or meets it behind.
pub fn ray_plane(origin: &Point3<f64>, dir: &Vector3<f64>, p: &Point3<f64>, n: &Vector3<f64>) -> Option<Point3<f64>> {
    let along = dir.dot(n);
    if along.abs() < 1e-9 * n.norm() * dir.norm() {
        return None;
    }
    let t = (p - origin).dot(n) / along;
    (t > 0.0 && t.is_finite()).then(|| origin + dir * t)
}

/// The simulated drone's screen position for `v` (None: not drawn, or behind the camera).
pub fn drone_screen(scene: &Scene, v: &ViewState) -> Option<[f64; 2]> {
    let (c, _) = scene.drone.as_ref()?;
    Projector::new(&v.camera, v.size.0, v.size.1).project(c)
}

/// A drag of the simulated drone, from the press that grabbed it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DroneDrag {
    /// The camera and viewport at the press: the drag follows the pointer
    /// on them even if the view re-frames while the drone moves.
    camera: Camera,
    size: (f64, f64),
    /// The drone's centre at the press.
    start: Point3<f64>,
    /// Where the press was: the pointer's position on the drag's plane
    /// (a horizontal move), or on screen (a height change).
    grab: Point3<f64>,
    /// Shift: the drag changes the height instead.
    pub height: bool,
}

/// The drag a press at (`x`, `y`) starts: on the drawn drone (within
/// [`PICK_DRONE_PX`] of its centre), else `None` (the press turns the view).
/// `height`: the drag changes the drone's height instead of moving it over
/// the floor.
pub fn grab_drone(scene: &Scene, v: &ViewState, x: f64, y: f64, height: bool) -> Option<DroneDrag> {
    let [sx, sy] = drone_screen(scene, v)?;
    if (sx - x).hypot(sy - y) > PICK_DRONE_PX {
        return None;
    }
    let (start, _) = scene.drone?;
    DroneDrag::from(v.camera, v.size, start, x, y, height)
}

impl DroneDrag {
    fn from(camera: Camera, size: (f64, f64), start: Point3<f64>, x: f64, y: f64, height: bool) -> Option<DroneDrag> {
        let mut d = DroneDrag { camera, size, start, grab: Point3::new(x, y, 0.0), height };
        if !height {
            // a pointer off centre keeps its offset from the drone's centre
            d.grab = d.on_floor_plane(x, y)?;
        }
        Some(d)
    }

    /// The same drag going on from the drone `at` and the pointer at
    /// (`x`, `y`), in the other mode when `height` changed (Shift pressed or
    /// let go mid-drag).
    pub fn again(&self, at: Point3<f64>, x: f64, y: f64, height: bool) -> Option<DroneDrag> {
        DroneDrag::from(self.camera, self.size, at, x, y, height)
    }

    fn projector(&self) -> Projector {
        Projector::new(&self.camera, self.size.0, self.size.1)
    }

    /// Where the pointer's ray meets the horizontal plane at the drone's height.
    fn on_floor_plane(&self, x: f64, y: f64) -> Option<Point3<f64>> {
        let (o, d) = self.projector().ray(x, y);
        ray_plane(&o, &d, &self.start, &Vector3::z())
    }

    /// Where the drone goes with the pointer at (`x`, `y`), clamped to the
    /// stations' box grown by [`DRAG_MARGIN_M`] (and above the floor), to
    /// the millimetre; `None` leaves it where it is (a ray that misses the
    /// plane).
    ///
    /// Over the floor: the pointer's ray meets the horizontal plane at the
    /// drone's height. Height: the pointer's ray meets the vertical plane
    /// through the drone that faces the camera; looking (nearly) straight
    /// down, where that plane is edge-on, a screen pixel is the metres a
    /// pixel spans at the drone's depth.
    pub fn to(&self, scene: &Scene, x: f64, y: f64) -> Option<Point3<f64>> {
        let mut p = self.start;
        if self.height {
            let facing = Vector3::new(self.camera.back().x, self.camera.back().y, 0.0);
            let pr = self.projector();
            if facing.norm() > 0.2 {
                let on = |x: f64, y: f64| {
                    let (o, d) = pr.ray(x, y);
                    ray_plane(&o, &d, &self.start, &facing)
                };
                p.z += on(x, y)?.z - on(self.grab.x, self.grab.y)?.z;
            } else {
                let m_per_px = 2.0 * pr.depth(&self.start) * (CAMERA_FOV_Y_RAD / 2.0).tan() / self.size.1.max(1.0);
                p.z += (self.grab.y - y) * m_per_px;
            }
        } else {
            let hit = self.on_floor_plane(x, y)?;
            p.x += hit.x - self.grab.x;
            p.y += hit.y - self.grab.y;
        }
        let (lo, hi) = scene.drag_box();
        let p = p.sup(&lo).inf(&hi).map(|v| (v * 1e3).round() / 1e3);
        p.iter().all(|v| v.is_finite()).then_some(p)
    }
}

/// The colours of the picture (CSS colours, in [`Ink::css`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Ink {
    Grid,
    AxisX,
    AxisY,
    AxisZ,
    Good,
    Weak,
    NotSolved,
    Origin,
    XAxis,
    XyPlane,
    Space,
    Verification,
    Dimmed,
    ErrorLow,
    ErrorMid,
    ErrorHigh,
    ErrorNone,
    Highlight,
    Link,
    Ray,
    RejectedRay,
    Ellipsoid,
    Suggestion,
    Compared,
    Drone,
}

impl Ink {
    pub fn css(self) -> &'static str {
        match self {
            Ink::Grid => "#dde2e9",
            Ink::Drone => "#222222",
            Ink::AxisX => "#d0342c",
            Ink::AxisY => "#1b8a3a",
            Ink::AxisZ => "#1f5fd6",
            Ink::Good => "#1b7f3b",
            Ink::Weak => "#e8870e",
            Ink::NotSolved => "#7d8798",
            Ink::Origin => "#111111",
            Ink::XAxis => "#d0342c",
            Ink::XyPlane => "#1b8a3a",
            Ink::Space => "rgba(110,122,145,0.6)",
            Ink::Verification => "#6a3fb5",
            Ink::Dimmed => "rgba(150,158,172,0.45)",
            Ink::ErrorLow => "#2e9d4f",
            Ink::ErrorMid => "#d9a400",
            Ink::ErrorHigh => "#d0342c",
            Ink::ErrorNone => "rgba(110,122,145,0.6)",
            Ink::Highlight => "#0a6cff",
            Ink::Link => "rgba(10,108,255,0.75)",
            Ink::Ray => "rgba(106,63,181,0.85)",
            Ink::RejectedRay => "#d0342c",
            Ink::Ellipsoid => "rgba(180,40,140,0.8)",
            Ink::Suggestion => "#0a8f8f",
            Ink::Compared => "#9a5b00",
        }
    }
}

fn role_ink(r: SampleRole) -> Ink {
    match r {
        SampleRole::Origin => Ink::Origin,
        SampleRole::XAxis => Ink::XAxis,
        SampleRole::XyPlane => Ink::XyPlane,
        SampleRole::Space => Ink::Space,
        SampleRole::Verification => Ink::Verification,
    }
}

/// The colour of a crossing-beam error: green under half the red limit.
pub fn error_ink(e: Option<f64>) -> Ink {
    match e {
        Some(e) if e > BAD_BEAM_M => Ink::ErrorHigh,
        Some(e) if e > BAD_BEAM_M / 2.0 => Ink::ErrorMid,
        Some(e) if e.is_finite() => Ink::ErrorLow,
        _ => Ink::ErrorNone,
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Stroke {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub width: f64,
    pub ink: Ink,
    pub dashed: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Dot {
    pub at: [f64; 2],
    pub radius: f64,
    pub ink: Ink,
}

/// A station: a disc with its number.
#[derive(Clone, Debug, PartialEq)]
pub struct Marker {
    pub id: BsId,
    pub at: [f64; 2],
    pub ink: Ink,
    pub selected: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    pub at: [f64; 2],
    pub text: &'static str,
    pub ink: Ink,
}

/// One picture, in painting order: strokes, then dots, then markers (far
/// to near), then labels. Screen coordinates in CSS px.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Frame {
    pub strokes: Vec<Stroke>,
    pub dots: Vec<Dot>,
    pub markers: Vec<Marker>,
    pub labels: Vec<Label>,
}

/// Paints the scene as `v` sees it.
pub fn frame(scene: &Scene, v: &ViewState) -> Frame {
    let pr = Projector::new(&v.camera, v.size.0, v.size.1);
    let mut f = Frame::default();
    let line = |f: &mut Frame, a: Point3<f64>, b: Point3<f64>, width: f64, ink: Ink, dashed: bool| {
        if let Some((a, b)) = pr.segment(&a, &b) {
            f.strokes.push(Stroke { a, b, width, ink, dashed });
        }
    };
    // Floor grid over the scene, one step of margin.
    let (xs, ys) = scene.grid();
    if let (Some(&x0), Some(&x1), Some(&y0), Some(&y1)) = (xs.first(), xs.last(), ys.first(), ys.last()) {
        for &x in &xs {
            line(&mut f, Point3::new(x, y0, 0.0), Point3::new(x, y1, 0.0), 1.0, Ink::Grid, false);
        }
        for &y in &ys {
            line(&mut f, Point3::new(x0, y, 0.0), Point3::new(x1, y, 0.0), 1.0, Ink::Grid, false);
        }
    }
    // World axes, 1 m.
    let o = Point3::origin();
    for (axis, ink, text) in
        [(Vector3::x(), Ink::AxisX, "x"), (Vector3::y(), Ink::AxisY, "y"), (Vector3::z(), Ink::AxisZ, "z")]
    {
        line(&mut f, o, o + axis, 2.5, ink, false);
        if let Some(at) = pr.project(&(o + axis * 1.1)) {
            f.labels.push(Label { at, text, ink });
        }
    }
    // Fields of view.
    for m in &scene.stations {
        if let Some(c) = &m.frustum {
            let ink = station_ink(m.state);
            for i in 0..4 {
                line(&mut f, m.position, c[i], 1.0, ink, false);
                line(&mut f, c[i], c[(i + 1) % 4], 1.0, ink, false);
            }
        }
    }
    // One station's other candidate: dashed, labelled.
    for (_, position, frustum) in &scene.other_candidate {
        if let Some(c) = frustum {
            for i in 0..4 {
                line(&mut f, *position, c[i], 1.0, Ink::NotSolved, true);
                line(&mut f, c[i], c[(i + 1) % 4], 1.0, Ink::NotSolved, true);
            }
        }
        if let Some(at) = pr.project(position) {
            f.labels.push(Label { at, text: "other candidate", ink: Ink::NotSolved });
        }
    }
    // A compared geometry: a dashed cross per station, joined to its
    // counterpart here by a dashed line (the move).
    if let Some((_, stations)) = &scene.compared {
        for (id, p) in stations {
            let arm = 0.15;
            for axis in [Vector3::x(), Vector3::y(), Vector3::z()] {
                line(&mut f, p - axis * arm, p + axis * arm, 2.0, Ink::Compared, false);
            }
            if let Some(here) = scene.station(*id) {
                line(&mut f, here.position, *p, 1.5, Ink::Compared, true);
            }
        }
    }
    // The simulated drone: four arms, the one it points along in the x axis' red.
    if let Some((c, arms)) = &scene.drone {
        for (i, a) in arms.iter().enumerate() {
            line(&mut f, *c, *a, 3.0, if i == 0 { Ink::AxisX } else { Ink::Drone }, false);
        }
        if let Some(at) = pr.project(&(c + Vector3::new(0.0, 0.0, 0.12))) {
            f.labels.push(Label { at, text: "drone", ink: Ink::Drone });
        }
    }
    // A teaching step's guide lines.
    for (a, b) in &scene.guides {
        line(&mut f, *a, *b, 2.0, Ink::Ray, false);
    }
    // Uncertainty ellipsoids: the three principal ellipses of each.
    for m in &scene.stations {
        if let Some(u) = &m.uncertainty {
            for (i, j) in [(0, 1), (0, 2), (1, 2)] {
                let pts = ellipse(m.position, u, i, j, scene.ellipsoid_scale);
                for w in pts.windows(2) {
                    line(&mut f, w[0], w[1], 1.2, Ink::Ellipsoid, false);
                }
            }
        }
    }
    // Suggested positions: a horizontal ring, dashed down to the floor.
    for q in &scene.suggestions {
        let ring: Vec<Point3<f64>> = (0..=24)
            .map(|k| {
                let t = 2.0 * PI * k as f64 / 24.0;
                q + Vector3::new(t.cos(), t.sin(), 0.0) * SUGGESTION_RING_M
            })
            .collect();
        for w in ring.windows(2) {
            line(&mut f, w[0], w[1], 2.5, Ink::Suggestion, false);
        }
        line(&mut f, *q, Point3::new(q.x, q.y, 0.0), 1.2, Ink::Suggestion, true);
        if let Some(at) = pr.project(&(q + Vector3::new(0.0, 0.0, 0.12))) {
            f.labels.push(Label { at, text: "next", ink: Ink::Suggestion });
        }
    }
    // The selection's links or rays.
    let selected_station = match v.selected {
        Some(Selection::Station(id)) => scene.station(id),
        _ => None,
    };
    if let Some(s) = selected_station {
        let links = scene.links_of(s.id);
        let most = links.iter().map(|l| l.1).max().unwrap_or(1) as f64;
        for (other, n) in links {
            if let Some(o) = scene.station(other) {
                line(&mut f, s.position, o.position, 1.5 + 6.5 * n as f64 / most, Ink::Link, false);
            }
        }
    }
    let selected_sample = match v.selected {
        Some(Selection::Sample(i)) => scene.sample(i),
        _ => None,
    };
    if let Some(s) = selected_sample {
        for (ids, ink, dashed) in [(&s.stations, Ink::Ray, false), (&s.rejected_stations, Ink::RejectedRay, true)] {
            for &id in ids {
                if let Some(b) = scene.station(id) {
                    line(&mut f, s.position, b.position, 1.5, ink, dashed);
                }
            }
        }
    }
    // Samples: highlighted when the selected station saw them.
    for m in &scene.samples {
        let Some(at) = pr.project(&m.position) else { continue };
        let base = if v.colour_by_error { error_ink(m.error_m) } else { role_ink(m.role) };
        let reference = !matches!(m.role, SampleRole::Space);
        let (ink, radius) = match (selected_station, selected_sample) {
            (Some(s), _) if m.stations.contains(&s.id) => (Ink::Highlight, 2.5),
            (Some(_), _) => (Ink::Dimmed, 1.6),
            (_, Some(s)) if s.index == m.index => (Ink::Highlight, 5.0),
            _ => (base, if reference { 4.0 } else { 2.0 }),
        };
        f.dots.push(Dot { at, radius, ink });
    }
    // Markers far to near, so the nearest is on top (and picked first by eye).
    let mut ms: Vec<_> = scene
        .stations
        .iter()
        .filter_map(|m| pr.project(&m.position).map(|at| (pr.depth(&m.position), m, at)))
        .collect();
    lhgeo_geometry::ordered::sort_by(&mut ms, |a, b| b.0.total_cmp(&a.0));
    f.markers = ms
        .into_iter()
        .map(|(_, m, at)| Marker {
            id: m.id,
            at,
            ink: station_ink(m.state),
            selected: selected_station.is_some_and(|s| s.id == m.id),
        })
        .collect();
    f
}

fn station_ink(s: StationState) -> Ink {
    match s {
        StationState::Good => Ink::Good,
        StationState::Weak => Ink::Weak,
        StationState::NotSolved => Ink::NotSolved,
    }
}

/// Screen positions of the stations for `v` (None: behind the camera), by id.
pub fn station_screen(scene: &Scene, v: &ViewState) -> Vec<(BsId, Option<[f64; 2]>)> {
    let pr = Projector::new(&v.camera, v.size.0, v.size.1);
    scene.stations.iter().map(|m| (m.id, pr.project(&m.position))).collect()
}

fn state_words(s: StationState) -> &'static str {
    match s {
        StationState::Good => "well observed",
        StationState::Weak => "weakly observed",
        StationState::NotSolved => "not solved (loaded as it is)",
    }
}

/// One station in words, for the screen-reader list.
pub fn station_text(m: &StationMark) -> String {
    let p = m.position;
    let mut s = format!("{} at ({:.2}, {:.2}, {:.2}) m, {}", station_label(m.id), p.x, p.y, p.z, state_words(m.state));
    if !m.notes.is_empty() {
        s.push_str(": ");
        s.push_str(&m.notes);
    }
    s
}

/// The caption under the view: the selection, then what is not drawn.
pub fn caption(scene: &Scene, v: &ViewState) -> String {
    let mut parts = vec![];
    match v.selected {
        Some(Selection::Station(id)) => {
            let links = scene.links_of(id);
            let seen = scene.samples.iter().filter(|m| m.stations.contains(&id)).count();
            let state = scene.station(id).map_or("", |m| state_words(m.state));
            if links.is_empty() {
                parts.push(format!(
                    "{}: {state}, {seen} sample{}, none shared with another station.",
                    station_label(id),
                    plural(seen)
                ));
            } else {
                let l: Vec<String> =
                    links.iter().map(|&(o, n)| format!("{} ({n} sample{})", station_label(o), plural(n))).collect();
                parts.push(format!(
                    "{}: linked to {}; {state}, {seen} sample{}.",
                    station_label(id),
                    l.join(", "),
                    plural(seen)
                ));
            }
        }
        Some(Selection::Sample(i)) => {
            if let Some(m) = scene.sample(i) {
                let seen: Vec<String> = m.stations.iter().map(|&b| station_label(b)).collect();
                let mut s = format!(
                    "Sample {} ({}) at ({:.2}, {:.2}, {:.2}) m: seen by {}",
                    m.name,
                    lhgeo_capture::role_label(m.role),
                    m.position.x,
                    m.position.y,
                    m.position.z,
                    if seen.is_empty() { "no station".to_owned() } else { seen.join(", ") }
                );
                if !m.rejected_stations.is_empty() {
                    let r: Vec<String> = m.rejected_stations.iter().map(|&b| station_label(b)).collect();
                    s.push_str(&format!("; rejected as outliers: {}", r.join(", ")));
                }
                if let Some(e) = m.error_m {
                    s.push_str(&format!("; crossing-beam error {:.1} mm", e * 1e3));
                }
                s.push('.');
                parts.push(s);
            }
        }
        None => {}
    }
    if !scene.unsolved.is_empty() {
        let u: Vec<String> = scene.unsolved.iter().map(|&b| station_label(b)).collect();
        parts.push(format!("Not solved (no position): {}.", u.join(", ")));
    }
    let out = scene.out_of_range_text();
    if !out.is_empty() {
        parts.push(out);
    }
    if let Some((name, stations)) = &scene.compared {
        parts.push(format!(
            "Brown crosses: {name} ({} station{}), each joined by a dashed line to the same station here.",
            stations.len(),
            plural(stations.len())
        ));
    }
    if let Some((c, _)) = &scene.drone {
        parts.push(format!("The drone at ({:.2}, {:.2}, {:.2}) m, pointing along its red arm.", c.x, c.y, c.z));
    }
    if let Some(l) = &scene.legend {
        parts.push(l.clone());
    } else if !scene.other_candidate.is_empty() {
        parts.push(
            "Dashed: the other candidate geometry (its mirror image); pick it above if the drawn one is wrong."
                .to_owned(),
        );
    }
    if !scene.suggestions.is_empty() {
        let n = scene.suggestions.len();
        parts.push(format!(
            "Rings marked next: {n} place{} where one more sample helps the weakest station most.",
            plural(n)
        ));
    }
    if scene.stations.iter().any(|m| m.uncertainty.is_some()) {
        parts.push(format!("Ellipsoids: each station's 1σ position uncertainty, drawn ×{}.", scene.ellipsoid_scale));
    }
    parts.join(" ")
}

/// Median and 95th percentile of frame times (ms); `None` for no frames.
pub fn frame_stats(ms: &[f64]) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = ms.iter().copied().filter(|t| t.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_unstable_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some((at(0.5), at(0.95)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{BsRow, SampleRow};
    use nalgebra::{Translation3, UnitQuaternion};

    fn row(id: BsId, p: [f64; 3]) -> BsRow {
        BsRow {
            id,
            samples: 0,
            links: 0,
            position_m: Some(p),
            residual_rms_rad: None,
            position_sigma_m: None,
            facing: None,
            notes: vec![],
            uncertainty: None,
        }
    }

    fn sample(index: usize, p: [f64; 3], stations: &[BsId]) -> SampleRow {
        SampleRow {
            index,
            role: SampleRole::Space,
            position_m: Some(p),
            stations: stations.to_vec(),
            rejected: None,
            rejected_stations: vec![],
            crossing_beam_m: Some(0.002),
            residual_rms_rad: None,
        }
    }

    fn result(stations: Vec<BsRow>, samples: Vec<SampleRow>) -> JobResult {
        let world_from_bs = stations
            .iter()
            .filter_map(|b| {
                b.position_m.map(|p| {
                    (b.id, Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), UnitQuaternion::identity()))
                })
            })
            .collect();
        JobResult {
            samples_used: samples.len(),
            base_stations: stations,
            world_from_bs,
            samples,
            ..JobResult::empty("t", Outcome::Solved { termination: None })
        }
    }

    fn four() -> Scene {
        Scene::from_result(&result(
            vec![
                row(0, [-2.0, -2.0, 2.5]),
                row(1, [2.0, -2.0, 2.5]),
                row(2, [2.0, 2.0, 2.5]),
                row(3, [-2.0, 2.0, 2.5]),
            ],
            vec![
                sample(0, [0.0, 0.0, 0.0], &[0, 1, 2]),
                sample(1, [0.5, 0.0, 1.0], &[0, 1]),
                sample(2, [0.0, 0.5, 1.0], &[2, 3]),
            ],
        ))
    }

    #[test]
    fn the_clamp_keeps_absurd_positions_out() {
        assert!(in_range([1.0, -2.0, 3.0]).is_some());
        assert!(in_range([1e300, 0.0, 0.0]).is_none());
        assert!(in_range([f64::NAN, 0.0, 0.0]).is_none());
        assert!(in_range([0.0, f64::NEG_INFINITY, 0.0]).is_none());
        assert!(in_range([0.0, 0.0, 1000.5]).is_none());
        let s = Scene::from_result(&result(
            vec![row(0, [1.0, 1.0, 2.0]), row(1, [1e300, 0.0, 0.0]), row(2, [f64::NAN; 3])],
            vec![sample(0, [0.0; 3], &[0, 1]), sample(1, [f64::INFINITY, 0.0, 0.0], &[0])],
        ));
        assert_eq!(s.stations.len(), 1);
        assert_eq!(s.out_of_range_stations, vec![1, 2]);
        assert_eq!(s.out_of_range_samples, 1);
        assert!(s.max.x <= 1.0 + 1e-12, "bounds ignore what is not drawn: {:?}", s.max);
        assert_eq!(s.summary(), "3D view: 1 base station, 1 sample, 3 out of range");
        let v = ViewState::new(&s, 800.0, 500.0);
        assert!(caption(&s, &v)
            .contains("Out of range (non-finite or farther than 1000 m, not drawn): BS 2, BS 3, 1 sample."));
        let f = frame(&s, &v);
        assert!(f.strokes.len() <= 2 * MAX_GRID_LINES + 3 + 8);
        for st in &f.strokes {
            assert!(st.a.iter().chain(&st.b).all(|c| c.is_finite()), "{st:?}");
        }
    }

    #[test]
    fn grid_lines_are_bounded_for_any_bounds() {
        assert_eq!(grid_lines(-0.5, 2.5), (1.0, vec![-1.0, 0.0, 1.0, 2.0, 3.0]));
        let (step, v) = grid_lines(-1000.0, 1000.0);
        assert!(v.len() <= MAX_GRID_LINES, "{} lines at {step}", v.len());
        assert_eq!(step, 100.0);
        assert!(grid_lines(-1e300, 1e300).1.len() <= MAX_GRID_LINES);
        assert!(grid_lines(f64::NAN, 1.0).1.is_empty());
        assert!(grid_lines(0.0, f64::INFINITY).1.is_empty());
        assert!(grid_lines(3.0, 1.0).1.is_empty());
        // a scene's grid: one spacing for both axes, bounded by the clamp
        let s = Scene::from_result(&result(vec![row(0, [999.0, 2.0, 2.0]), row(1, [-999.0, -3.0, 1.0])], vec![]));
        let (xs, ys) = s.grid();
        assert_eq!(s.grid_step(), 100.0);
        assert!(xs.len() <= MAX_GRID_LINES + 2 && ys.len() == 3, "{xs:?} {ys:?}");
        assert_eq!(four().grid_step(), 1.0);
    }

    #[test]
    fn projects_a_known_point() {
        // Front view from 10 m, looking +Y at the origin: +X right, +Z up.
        let c = Camera { target: Point3::origin(), yaw: -FRAC_PI_2, pitch: 0.0, distance: 10.0 };
        let pr = Projector::new(&c, 800.0, 600.0);
        let centre = pr.project(&Point3::origin()).unwrap();
        assert!((centre[0] - 400.0).abs() < 1e-9 && (centre[1] - 300.0).abs() < 1e-9, "{centre:?}");
        // 1 m right at 10 m: f·1/10 px right, f = (h/2)/tan(fov/2)
        let f = 300.0 / (CAMERA_FOV_Y_RAD / 2.0).tan();
        let p = pr.project(&Point3::new(1.0, 0.0, 0.0)).unwrap();
        assert!((p[0] - (400.0 + f / 10.0)).abs() < 1e-6 && (p[1] - 300.0).abs() < 1e-6, "{p:?}");
        let up = pr.project(&Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((up[1] - (300.0 - f / 10.0)).abs() < 1e-6, "+Z is up on screen: {up:?}");
        // nearer is bigger: 1 m right at 5 m depth
        let near = pr.project(&Point3::new(1.0, -5.0, 0.0)).unwrap();
        assert!((near[0] - (400.0 + f / 5.0)).abs() < 1e-6, "{near:?}");
        assert!(pr.project(&Point3::new(0.0, -20.0, 0.0)).is_none(), "behind the camera");
        assert!((pr.depth(&Point3::new(0.0, 3.0, 0.0)) - 13.0).abs() < 1e-9);
    }

    #[test]
    fn presets_show_the_axes_the_right_way_round() {
        let s = four();
        let pr = |p| {
            let c = Camera::preset(p, &s, 800.0, 600.0);
            let pr = Projector::new(&c, 800.0, 600.0);
            let o = pr.project(&Point3::origin()).unwrap();
            let d = |v: Vector3<f64>| {
                let q = pr.project(&(Point3::origin() + v)).unwrap();
                [q[0] - o[0], q[1] - o[1]]
            };
            (d(Vector3::x()), d(Vector3::y()), d(Vector3::z()))
        };
        let (x, y, _) = pr(Preset::Top);
        assert!(x[0] > 10.0 && x[1].abs() < 1e-6 && y[1] < -10.0 && y[0].abs() < 1e-6, "top: {x:?} {y:?}");
        let (x, _, z) = pr(Preset::Front);
        assert!(x[0] > 10.0 && z[1] < -10.0 && z[0].abs() < 1e-6, "front: {x:?} {z:?}");
        let (_, y, z) = pr(Preset::Side);
        assert!(y[0] > 10.0 && z[1] < -10.0, "side: {y:?} {z:?}");
        // Every preset shows every station, and fills the view (not a far-off speck).
        for p in [Preset::Home, Preset::Top, Preset::Front, Preset::Side] {
            let v = ViewState::new(&s, 800.0, 600.0).reduce(ViewAction::Preset(p), &s);
            let at: Vec<[f64; 2]> = station_screen(&s, &v).into_iter().map(|(_, at)| at.unwrap()).collect();
            for [x, y] in &at {
                assert!((0.0..=800.0).contains(x) && (0.0..=600.0).contains(y), "{p:?}: {x} {y}");
            }
            let span = |i: usize| {
                let v = at.iter().map(|a| a[i]);
                v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
            };
            assert!(span(0) > 0.4 * 800.0 || span(1) > 0.4 * 600.0, "{p:?}: {} × {}", span(0), span(1));
        }
    }

    #[test]
    fn orbit_keeps_the_distance_to_the_target() {
        let mut c = Camera { target: Point3::new(1.0, 2.0, 0.5), yaw: 0.3, pitch: 0.2, distance: 7.0 };
        for (dy, dp) in [(0.5, 0.1), (-2.0, 1.5), (10.0, -4.0), (0.01, 0.0)] {
            c.orbit(dy, dp);
            assert!(((c.eye() - c.target).norm() - 7.0).abs() < 1e-9);
            assert!(c.pitch.abs() <= FRAC_PI_2);
            assert!((c.up().dot(&c.back())).abs() < 1e-12 && (c.up().norm() - 1.0).abs() < 1e-12);
        }
        // pan moves the target, not the view direction; zoom changes only the distance
        let before = c;
        c.pan(30.0, -10.0, 600.0);
        assert_eq!((c.yaw, c.pitch, c.distance), (before.yaw, before.pitch, before.distance));
        assert!((c.target - before.target).norm() > 0.0);
        c.zoom(0.5);
        assert!((c.distance - 3.5).abs() < 1e-12);
        c.zoom(f64::NAN);
        c.zoom(1e-30);
        assert!(c.distance >= MIN_DISTANCE_M);
    }

    #[test]
    fn pan_moves_the_picture_with_the_pointer() {
        let c0 = Camera { target: Point3::origin(), yaw: -1.0, pitch: 0.6, distance: 8.0 };
        let mut c = c0;
        c.pan(50.0, 20.0, 600.0);
        let (p0, p1) = (Projector::new(&c0, 800.0, 600.0), Projector::new(&c, 800.0, 600.0));
        let (a, b) = (p0.project(&c0.target).unwrap(), p1.project(&c0.target).unwrap());
        assert!((b[0] - a[0] - 50.0).abs() < 1e-6 && (b[1] - a[1] - 20.0).abs() < 1e-6, "{a:?} → {b:?}");
    }

    #[test]
    fn segments_are_cut_at_the_near_plane() {
        let c = Camera { target: Point3::origin(), yaw: -FRAC_PI_2, pitch: 0.0, distance: 10.0 };
        let pr = Projector::new(&c, 800.0, 600.0);
        // from in front to far behind the eye (at y = −10)
        let (a, b) = pr.segment(&Point3::new(1.0, 0.0, 0.0), &Point3::new(1.0, -1e3, 0.0)).unwrap();
        assert!(a.iter().chain(&b).all(|v| v.is_finite()));
        assert!(b[0] > a[0], "the cut end goes off to the right: {a:?} {b:?}");
        assert!(pr.segment(&Point3::new(0.0, -11.0, 0.0), &Point3::new(0.0, -30.0, 0.0)).is_none());
    }

    #[test]
    fn picks_the_nearest_marker_then_samples() {
        let s = four();
        let v = ViewState::new(&s, 800.0, 600.0);
        let screen = station_screen(&s, &v);
        let [x, y] = screen[2].1.unwrap();
        let v = v.reduce(ViewAction::Click { x: x + 3.0, y: y - 2.0 }, &s);
        assert_eq!(v.selected, Some(Selection::Station(2)));
        assert_eq!(v.selected_station_number(), "3");
        let pr = Projector::new(&v.camera, 800.0, 600.0);
        let [sx, sy] = pr.project(&s.samples[1].position).unwrap();
        assert_eq!(pick(&s, &pr, sx + 1.0, sy), Some(Selection::Sample(1)));
        let v = v.reduce(ViewAction::Click { x: -500.0, y: -500.0 }, &s);
        assert_eq!(v.selected, None, "a click on nothing clears");
    }

    #[test]
    fn links_count_shared_samples_and_the_caption_names_them() {
        let s = four();
        assert_eq!(s.links_of(0), vec![(1, 2), (2, 1)]);
        assert_eq!(s.links_of(3), vec![(2, 1)]);
        let v = ViewState::new(&s, 800.0, 600.0).reduce(ViewAction::NextStation, &s);
        assert_eq!(v.selected, Some(Selection::Station(0)));
        assert_eq!(caption(&s, &v), "BS 1: linked to BS 2 (2 samples), BS 3 (1 sample); well observed, 2 samples.");
        let f = frame(&s, &v);
        let links: Vec<_> = f.strokes.iter().filter(|t| t.ink == Ink::Link).collect();
        assert_eq!(links.len(), 2);
        assert!(links[0].width > links[1].width, "the wider line carries more samples");
        assert_eq!(f.dots.iter().filter(|d| d.ink == Ink::Highlight).count(), 2, "BS 1's samples");
        assert!(f.markers.iter().any(|m| m.id == 0 && m.selected));
        let v = v.reduce(ViewAction::PreviousStation, &s).reduce(ViewAction::PreviousStation, &s);
        assert_eq!(v.selected, Some(Selection::Station(2)));
        let v = v.reduce(ViewAction::Clear, &s).reduce(ViewAction::Activate, &s);
        assert_eq!(v.selected, Some(Selection::Station(0)));
        let v = v.reduce(ViewAction::Clear, &s);
        assert_eq!(caption(&s, &v), "");
    }

    #[test]
    fn a_selected_sample_has_rays_to_its_stations() {
        let mut r = result(
            vec![row(0, [0.0, 0.0, 2.0]), row(1, [3.0, 0.0, 2.0])],
            vec![sample(0, [1.0, 1.0, 1.0], &[0, 1, 4])],
        );
        r.samples[0].rejected_stations = vec![1];
        r.sample_ids = vec![42];
        let s = Scene::from_result(&r);
        assert_eq!(s.unsolved, vec![4]);
        assert_eq!(s.links, BTreeMap::from([((0, 4), 1)]), "a rejected observation links nothing");
        let mut v = ViewState::new(&s, 800.0, 600.0);
        v.selected = Some(Selection::Sample(0));
        let f = frame(&s, &v);
        assert_eq!(f.strokes.iter().filter(|t| t.ink == Ink::Ray).count(), 1);
        assert_eq!(f.strokes.iter().filter(|t| t.ink == Ink::RejectedRay && t.dashed).count(), 1);
        assert_eq!(
            caption(&s, &v),
            "Sample #42 (space) at (1.00, 1.00, 1.00) m: seen by BS 1, BS 5; rejected as outliers: BS 2; \
             crossing-beam error 2.0 mm. Not solved (no position): BS 5."
        );
    }

    #[test]
    fn ellipsoid_scale_brings_the_largest_to_room_size() {
        assert_eq!(ellipsoid_scale([0.002, 0.001].into_iter()), 100.0, "0.25 m / 2 mm = 125 → 100");
        assert_eq!(ellipsoid_scale([0.0004].into_iter()), 500.0);
        assert_eq!(ellipsoid_scale([0.5].into_iter()), 1.0, "never shrunk");
        assert_eq!(ellipsoid_scale([f64::NAN].into_iter()), 1.0);
        assert_eq!(ellipsoid_scale(std::iter::empty()), 1.0);
        for sigma in [3e-4, 7e-3, 0.04] {
            let k = ellipsoid_scale([sigma].into_iter());
            assert!(k * sigma <= ELLIPSOID_SHOWN_M && k * sigma > ELLIPSOID_SHOWN_M / 5.0, "{sigma}: ×{k}");
        }
    }

    #[test]
    fn ellipsoids_are_drawn_on_the_uncertainty_surface_with_the_scale_stated() {
        use lhgeo_geometry::diagnostics::PositionUncertainty;
        let mut stations = vec![row(0, [-2.0, -2.0, 2.5]), row(1, [2.0, 2.0, 2.5])];
        let axes = [[0.0, 0.0, 1.0], [0.6, 0.8, 0.0], [0.8, -0.6, 0.0]];
        stations[0].uncertainty =
            Some(PositionUncertainty { sigmas_m: [0.004, 0.002, 0.001], axes, major_axis_to_line_of_sight_rad: None });
        let scene = Scene::from_result(&result(stations, vec![]));
        assert_eq!(scene.ellipsoid_scale, 50.0);
        let m = &scene.stations[0];
        let u = m.uncertainty.unwrap();
        for (i, j) in [(0, 1), (0, 2), (1, 2)] {
            for p in ellipse(m.position, &u, i, j, scene.ellipsoid_scale) {
                let d = p - m.position;
                let q: f64 = (0..3).map(|k| (d.dot(&u.1[k]) / (50.0 * u.0[k])).powi(2)).sum();
                assert!((q - 1.0).abs() < 1e-9, "on the 1σ ellipsoid ×50: {q}");
            }
        }
        let v = ViewState::new(&scene, 800.0, 600.0);
        let drawn = frame(&scene, &v).strokes.iter().filter(|s| s.ink == Ink::Ellipsoid).count();
        assert_eq!(drawn, 3 * ELLIPSE_SEGMENTS, "three ellipses for the one station with an uncertainty");
        assert!(caption(&scene, &v).ends_with("Ellipsoids: each station's 1σ position uncertainty, drawn ×50."));
        // no uncertainty, no ellipsoid and no sentence about them
        let plain = Scene::from_result(&result(vec![row(0, [-2.0, -2.0, 2.5]), row(1, [2.0, 2.0, 2.5])], vec![]));
        assert!(frame(&plain, &ViewState::new(&plain, 800.0, 600.0)).strokes.iter().all(|s| s.ink != Ink::Ellipsoid));
        assert!(!caption(&plain, &ViewState::new(&plain, 800.0, 600.0)).contains("Ellipsoids"));
    }

    #[test]
    fn suggestions_are_ringed_where_to_sample_next() {
        let s = |p: [f64; 3]| Suggestion { position_m: p, visible: vec![0, 1], worst_now_m: 0.02, worst_after_m: 0.01 };
        let scene = four().with_suggestions(&[s([0.5, -0.5, 1.0]), s([1e300, 0.0, 0.0]), s([-1.0, 1.0, 1.5])]);
        assert_eq!(
            scene.suggestions,
            vec![Point3::new(0.5, -0.5, 1.0), Point3::new(-1.0, 1.0, 1.5)],
            "out of range left out"
        );
        let v = ViewState::new(&scene, 800.0, 600.0);
        let f = frame(&scene, &v);
        assert_eq!(f.labels.iter().filter(|l| l.ink == Ink::Suggestion).count(), 2);
        assert_eq!(f.strokes.iter().filter(|s| s.ink == Ink::Suggestion && s.dashed).count(), 2, "one drop line each");
        assert!(caption(&scene, &v).contains("Rings marked next: 2 places"), "{}", caption(&scene, &v));
        let none = four();
        assert!(frame(&none, &ViewState::new(&none, 800.0, 600.0)).strokes.iter().all(|s| s.ink != Ink::Suggestion));
    }

    #[test]
    fn frustum_opens_along_the_optical_axis() {
        let mut r = result(vec![row(0, [0.0, 0.0, 2.0])], vec![]);
        // facing −Y: +X of the station frame turned by −90° about Z
        r.world_from_bs.get_mut(&0).unwrap().rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -FRAC_PI_2);
        let s = Scene::from_result(&r);
        let c = s.stations[0].frustum.unwrap();
        for q in c {
            assert!((q.y + FRUSTUM_LENGTH_M).abs() < 1e-9, "{q:?}");
        }
        let half_w = (c[0].x - c[3].x).abs() / 2.0;
        assert!((half_w / FRUSTUM_LENGTH_M - 75f64.to_radians().tan()).abs() < 1e-9);
        let half_h = (c[0].z - c[1].z).abs() / 2.0;
        assert!((half_h / FRUSTUM_LENGTH_M - 55f64.to_radians().tan()).abs() < 1e-9);
    }

    #[test]
    fn colour_by_error_marks_large_errors_red() {
        assert_eq!(error_ink(Some(0.011)), Ink::ErrorHigh);
        assert_eq!(error_ink(Some(0.007)), Ink::ErrorMid);
        assert_eq!(error_ink(Some(0.001)), Ink::ErrorLow);
        assert_eq!(error_ink(None), Ink::ErrorNone);
        assert_eq!(error_ink(Some(f64::NAN)), Ink::ErrorNone);
        let s = four();
        let v = ViewState::new(&s, 800.0, 600.0).reduce(ViewAction::ColourByError(true), &s);
        assert!(frame(&s, &v).dots.iter().all(|d| d.ink == Ink::ErrorLow));
    }

    #[test]
    fn a_new_result_keeps_a_moved_camera_and_a_valid_selection() {
        let s = four();
        let v = ViewState::new(&s, 800.0, 600.0).reduce(ViewAction::Orbit { dx: 40.0, dy: 0.0 }, &s);
        let cam = v.camera;
        let v = v.reduce(ViewAction::NextStation, &s).reduce(ViewAction::Scene, &s);
        assert_eq!(v.camera, cam);
        assert_eq!(v.selected, Some(Selection::Station(0)));
        let empty = Scene::default();
        let v = v.reduce(ViewAction::Preset(Preset::Home), &s).reduce(ViewAction::Scene, &empty);
        assert_eq!(v.selected, None);
        assert_eq!(v.reduce(ViewAction::NextStation, &empty).selected, None);
    }

    #[test]
    fn a_new_viewport_reframes_a_preset_but_not_a_moved_camera() {
        let s = four();
        let v = ViewState::new(&s, 800.0, 500.0).reduce(ViewAction::Preset(Preset::Top), &s);
        let narrow = v.clone().reduce(ViewAction::Resize { w: 300.0, h: 500.0 }, &s);
        assert!(narrow.camera.distance > v.camera.distance, "a narrower view backs off to keep everything in it");
        assert_eq!((narrow.camera.yaw, narrow.camera.pitch), (v.camera.yaw, v.camera.pitch), "still the top view");
        let moved = v.reduce(ViewAction::Zoom(0.5), &s);
        assert_eq!(moved.clone().reduce(ViewAction::Resize { w: 300.0, h: 500.0 }, &s).camera, moved.camera);
    }

    #[test]
    fn frame_stats_are_median_and_p95() {
        assert_eq!(frame_stats(&[]), None);
        let v: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(frame_stats(&v), Some((51.0, 95.0)));
        assert_eq!(frame_stats(&[3.0]), Some((3.0, 3.0)));
    }

    #[test]
    fn one_stations_other_candidate_is_drawn_dashed_and_named_in_the_caption() {
        let mut r = result(vec![row(0, [1.0, 2.0, 2.5])], vec![sample(0, [0.0, 0.0, 0.0], &[0])]);
        let plain = Scene::from_result(&r);
        assert!(plain.other_candidate.is_empty());
        let mirror = Isometry3::from_parts(Translation3::new(-1.0, 2.0, 2.5), UnitQuaternion::identity());
        r.alternative = Some(crate::messages::Candidate {
            world_from_bs: [(0, mirror)].into_iter().collect(),
            floor_tilt_rad: 0.1,
        });
        let s = Scene::from_result(&r);
        assert_eq!(s.other_candidate.len(), 1);
        assert_eq!(s.other_candidate[0].1, Point3::new(-1.0, 2.0, 2.5));
        assert!(s.min.x <= -1.0, "the box holds the other candidate too");
        let v = ViewState::new(&s, 800.0, 600.0);
        let f = frame(&s, &v);
        let dashed_plain =
            frame(&plain, &ViewState::new(&plain, 800.0, 600.0)).strokes.iter().filter(|k| k.dashed).count();
        assert_eq!(f.strokes.iter().filter(|k| k.dashed).count(), dashed_plain + 8, "its field of view, dashed");
        assert!(f.labels.iter().any(|l| l.text == "other candidate"));
        assert!(caption(&s, &v).contains("the other candidate geometry"));
    }

    #[test]
    fn the_simulated_drone_is_drawn_where_it_is_pointing_where_it_points() {
        let s = four();
        let yaw90 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let at = Isometry3::from_parts(Translation3::new(1.0, 2.0, 0.5), yaw90);
        let with = s.clone().with_drone(&at);
        let (c, arms) = with.drone.unwrap();
        assert_eq!(c, Point3::new(1.0, 2.0, 0.5));
        assert!(
            (arms[0] - Point3::new(1.0, 2.0 + DRONE_ARM_M, 0.5)).norm() < 1e-12,
            "its +x arm points along +y at 90° yaw"
        );
        let v = ViewState::new(&with, 800.0, 600.0);
        let f = frame(&with, &v);
        let arms_drawn = f.strokes.iter().filter(|k| k.ink == Ink::Drone).count();
        let red = |f: &Frame| f.strokes.iter().filter(|k| k.ink == Ink::AxisX).count();
        assert_eq!((arms_drawn, red(&f) - red(&frame(&s, &v))), (3, 1), "three arms, the heading in red");
        assert!(f.labels.iter().any(|l| l.text == "drone"));
        assert!(caption(&with, &v).contains("The drone at (1.00, 2.00, 0.50) m"), "{}", caption(&with, &v));
        // a drone out of range is not drawn
        assert!(s.with_drone(&Isometry3::translation(1e300, 0.0, 0.0)).drone.is_none());
    }

    #[test]
    fn a_compared_geometry_is_drawn_beside_with_a_line_to_each_counterpart() {
        let s = four();
        let moved = Isometry3::from_parts(Translation3::new(-2.0, -2.0, 2.6), UnitQuaternion::identity());
        let far = Isometry3::from_parts(Translation3::new(9.0, 0.0, 2.5), UnitQuaternion::identity());
        let c = crate::compare::Comparison {
            name: "drone".into(),
            world_from_bs: [(0, moved), (7, far), (8, Isometry3::translation(1e300, 0.0, 0.0))].into_iter().collect(),
        };
        let with = s.clone().with_comparison(&c);
        let (name, stations) = with.compared.clone().unwrap();
        assert_eq!((name.as_str(), stations.len()), ("drone", 2), "the one out of range is left out");
        assert!(with.max.x >= 9.0, "the box holds the compared stations");
        let v = ViewState::new(&with, 800.0, 600.0);
        let f = frame(&with, &v);
        let base = frame(&s, &v);
        let brown = |f: &Frame| f.strokes.iter().filter(|k| k.ink == Ink::Compared).count();
        assert_eq!(brown(&base), 0);
        // three arms per station, plus one dashed line for station 0 (7 is not in the result)
        assert_eq!(brown(&f), 2 * 3 + 1);
        assert_eq!(f.strokes.iter().filter(|k| k.ink == Ink::Compared && k.dashed).count(), 1);
        assert!(caption(&with, &v).contains("Brown crosses: drone (2 stations)"));
    }

    #[test]
    fn a_ray_through_a_known_pixel_meets_the_plane_where_expected() {
        // From (0, −2, 2), looking down 45° at the origin along +Y.
        let c = Camera { target: Point3::origin(), yaw: -FRAC_PI_2, pitch: FRAC_PI_2 / 2.0, distance: 8f64.sqrt() };
        let pr = Projector::new(&c, 800.0, 600.0);
        let (o, d) = pr.ray(400.0, 300.0);
        assert!((o - Point3::new(0.0, -2.0, 2.0)).norm() < 1e-12, "{o:?}");
        let floor = |x: f64, y: f64| {
            let (o, d) = pr.ray(x, y);
            ray_plane(&o, &d, &Point3::origin(), &Vector3::z()).unwrap()
        };
        assert!((o + d * 8f64.sqrt() - Point3::origin()).norm() < 1e-12);
        assert!(floor(400.0, 300.0).coords.norm() < 1e-12);
        // (1, 0, 0) is 2√2 m deep: f/(2√2) px right of the centre, f = (h/2)/tan(fov/2)
        let f = 300.0 / (CAMERA_FOV_Y_RAD / 2.0).tan();
        let hit = floor(400.0 + f / 8f64.sqrt(), 300.0);
        assert!((hit - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-9, "{hit:?}");
        // and back: any point's pixel casts a ray through it
        let c = Camera { target: Point3::new(0.3, -0.2, 1.0), yaw: 0.7, pitch: 0.4, distance: 6.0 };
        let pr = Projector::new(&c, 1000.0, 500.0);
        let p = Point3::new(-1.2, 0.8, 0.6);
        let [x, y] = pr.project(&p).unwrap();
        let (o, d) = pr.ray(x, y);
        let hit = ray_plane(&o, &d, &p, &Vector3::z()).unwrap();
        assert!((hit - p).norm() < 1e-9, "{hit:?}");
        // no hit along the plane or behind the eye
        assert_eq!(ray_plane(&o, &Vector3::x(), &p, &Vector3::z()), None);
        assert_eq!(ray_plane(&Point3::new(0.0, 0.0, 1.0), &Vector3::z(), &Point3::origin(), &Vector3::z()), None);
    }

    #[test]
    fn a_press_on_the_drone_drags_it_over_the_floor_or_up_and_down_inside_the_room() {
        let s = four();
        let at = Point3::new(0.5, 0.5, 1.0);
        let with = s.clone().with_drone(&Isometry3::translation(at.x, at.y, at.z));
        let v = ViewState::new(&with, 800.0, 600.0);
        let pr = Projector::new(&v.camera, 800.0, 600.0);
        let [sx, sy] = drone_screen(&with, &v).unwrap();
        assert_eq!(pr.project(&at), Some([sx, sy]));
        assert!(grab_drone(&with, &v, sx + PICK_DRONE_PX + 1.0, sy, false).is_none(), "beside it: the view turns");
        assert!(grab_drone(&s, &v, sx, sy, false).is_none(), "no drone, nothing to grab");
        let near = |a: Option<Point3<f64>>, b: Point3<f64>| a.is_some_and(|a| (a - b).norm() < 2e-3);
        // grabbed 5 px off centre: the offset stays, the drone does not jump
        let g = grab_drone(&with, &v, sx + 5.0, sy, false).unwrap();
        assert!(near(g.to(&with, sx + 5.0, sy), at));
        let to = Point3::new(1.2, -0.3, 1.0);
        let [tx, ty] = pr.project(&(to + (g.grab - at))).unwrap();
        let got = g.to(&with, tx, ty);
        assert!(near(got, to), "{got:?}");
        let got = got.unwrap();
        assert_eq!(got, got.map(|v| (v * 1e3).round() / 1e3), "to the millimetre");
        // towards the horizon: kept in the room
        let (lo, hi) = with.drag_box();
        assert_eq!((lo, hi), (Point3::new(-3.0, -3.0, 0.0), Point3::new(3.0, 3.0, 3.5)));
        for y in [0.0, 100.0, sy - 1.0] {
            if let Some(p) = g.to(&with, sx, y) {
                assert!(p == p.sup(&lo).inf(&hi), "{p:?}");
            }
        }
        // shift: up the screen is up in the room, x and y stay
        let g = grab_drone(&with, &v, sx, sy, true).unwrap();
        let up = Point3::new(at.x, at.y, 1.6);
        let [ux, uy] = pr.project(&up).unwrap();
        let got = g.to(&with, ux, uy);
        assert!(near(got, up), "{got:?}");
        let [dx, dy] = pr.project(&Point3::new(at.x, at.y, -1.0)).unwrap();
        assert!(g.to(&with, dx, dy).is_some_and(|p| p.z == 0.0), "not below the floor");
        // looking straight down, height still follows the pointer's rows
        let top = v.clone().reduce(ViewAction::Preset(Preset::Top), &with);
        let [sx, sy] = drone_screen(&with, &top).unwrap();
        let g = grab_drone(&with, &top, sx, sy, true).unwrap();
        let got = g.to(&with, sx, sy - 20.0).unwrap();
        assert!(got.z > at.z && (got.x, got.y) == (at.x, at.y), "{got:?}");
    }
}
