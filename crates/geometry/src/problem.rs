//! The calibration problem: parameter layout, observations, gauge.
//!
//! ## Objective
//! ```text
//! minimise  Σ_{samples c} Σ_{bs b ∈ c} Σ_{sensors k} Σ_{h,v}  ρ( r_{c,b,k} )
//! r_{c,b,k} = α_meas − α(ᵇˢT_w · ʷT_cf(c) · s_k)        (crate::residual)
//! ```
//! over the poses `world_from_bs` (6 parameters each) and `world_from_cf`
//! (6 per sample), tangent `[ω, ν]` with left rotation perturbation
//! (crate::so3).
//!
//! ## Gauge
//! Problem sample 0 is the gauge: its `world_from_cf` is held constant (the
//! pipeline puts the origin sample there at the identity, so the raw world
//! frame is the deck frame of the origin sample, as in cflib). That removes
//! the 6 rigid degrees of freedom; the scale is (weakly) fixed by the deck's
//! 30 mm × 15 mm sensor baseline and is set exactly afterwards by the
//! x-axis sample (crate::align). Base stations may additionally be held
//! constant (partial refine).
//!
//! ## Sparsity (one row block = one sensor of one (sample, bs) observation)
//! ```text
//!                 BS₀ … BS_b … BS_N   CF₁ … CF_c … CF_M
//! r(c, b, k)  :        [2×6]                [2×6]          (nothing else)
//! ```
//! so the normal matrix is `[U W; Wᵀ V]` with `U`, `V` block diagonal and
//! `W` non-zero only for observed (b, c) pairs; crate::refine eliminates
//! `V` by Schur complement.
//!
//! ## Moving samples (crate::motion)
//! A sample given with per-observation times ([`ProblemSample::times`])
//! has 12 parameters instead of 6 — its reference pose at the mean packet
//! time and a twist `[ω, v]` — and every observation is evaluated at the
//! pose of its own time. Its observations may repeat a station (one per
//! packet). The sparsity stays the same with 6×12 `W` blocks and a 12×12
//! `V` block, so the Schur elimination (and the O(samples) iteration) is
//! unchanged. A weak prior on the twist (crate::motion) enters the cost.

use std::collections::BTreeMap;

use thiserror::Error;

use nalgebra::Vector6;

use crate::motion::{pose_at, prior_scales, Twist};
use crate::ordered::CollectByInsert;
use crate::residual::{MeasuredAngles, MeasuredSweep, PairGeometry, RobustLoss};
use crate::types::{BsId, BsVectors, DeckGeometry, Lh1Angles, Pose, Session};

/// Bad problem layout.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ProblemError {
    /// A problem needs at least one sample (the gauge).
    #[error("the problem has no samples")]
    NoSamples,
    /// A sample has no observation of any of the problem's base stations.
    #[error("sample {session_index} has no observation of the problem's base stations")]
    SampleUnobserved { session_index: usize },
    /// A base station of the problem is seen by no sample.
    #[error("{} is not observed by any sample", crate::describe::station_label(*.0))]
    BaseStationUnobserved(BsId),
    /// The same base station id is listed twice.
    #[error("{} listed twice", crate::describe::station_label(*.0))]
    DuplicateBaseStation(BsId),
    /// A sample index is out of range for the session.
    #[error("sample index {index} out of range (session has {len} samples)")]
    SampleIndexOutOfRange { index: usize, len: usize },
    /// An angle is NaN or infinite.
    #[error("sample {session_index}, {}: non-finite angle", crate::describe::station_label(*.bs))]
    NonFiniteAngle { session_index: usize, bs: BsId },
    /// The state does not match the problem's dimensions.
    #[error("state has {got_bs} bs / {got_cf} cf poses, problem needs {need_bs} / {need_cf}")]
    StateMismatch { need_bs: usize, need_cf: usize, got_bs: usize, got_cf: usize },
}

/// One sample as given to a [`Problem`]: which session sample it is and
/// which of its observations to use.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemSample {
    /// Index into `Session::samples` (kept for reporting only).
    pub session_index: usize,
    /// The observations to use, by base-station id.
    pub observations: Vec<(BsId, BsVectors)>,
    /// Empty: a static sample. Else the time of each observation (s, same
    /// order as `observations`, which may then repeat a station): a moving
    /// sample (module docs). Times spanning less than 1 µs count as static.
    pub times: Vec<f64>,
    /// Empty, or (a moving sample only) per observation when each LH2 sweep
    /// crossed each sensor, `[sensor][first, second]`, s relative to the
    /// observation's time: such a sample is fitted in the sweep domain, each
    /// sweep at its own time (crate::motion).
    pub sweep_offsets: Vec<[[f64; 2]; 4]>,
}

impl ProblemSample {
    /// A static sample.
    pub fn new(session_index: usize, observations: Vec<(BsId, BsVectors)>) -> Self {
        ProblemSample { session_index, observations, times: Vec::new(), sweep_offsets: Vec::new() }
    }
}

/// Parameters of a [`Problem`], in its index order.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    /// `world_from_bs` for problem base station `i` (ids in [`Problem::bs_ids`] order).
    pub world_from_bs: Vec<Pose>,
    /// `world_from_cf` for problem sample `j` (a moving sample's at its reference time).
    pub world_from_cf: Vec<Pose>,
    /// Twist `[ω, v]` of problem sample `j` (world frame, rad/s and m/s;
    /// crate::motion); zero and unused for static samples.
    pub twist: Vec<Twist>,
}

impl State {
    /// A state with every sample at rest.
    pub fn new(world_from_bs: Vec<Pose>, world_from_cf: Vec<Pose>) -> Self {
        let twist = vec![Vector6::zeros(); world_from_cf.len()];
        State { world_from_bs, world_from_cf, twist }
    }
}

/// The assembled least-squares problem (immutable layout, see module docs).
#[derive(Clone, Debug)]
pub struct Problem {
    pub(crate) deck: DeckGeometry,
    pub(crate) bs_ids: Vec<BsId>,
    pub(crate) sample_session_index: Vec<usize>,
    /// Observation `o`: base-station index.
    pub(crate) obs_bs: Vec<usize>,
    /// Observation `o`: measured angles of the 4 sensors.
    pub(crate) obs_angles: Vec<[Lh1Angles; 4]>,
    /// Observation `o`: their cosines and sines.
    pub(crate) obs_trig: Vec<[MeasuredAngles; 4]>,
    /// Observations of sample `j` are `sample_obs[j].0 .. sample_obs[j].1` (sorted by bs).
    pub(crate) sample_obs: Vec<(usize, usize)>,
    pub(crate) bs_fixed: Vec<bool>,
    pub(crate) cf_fixed: Vec<bool>,
    /// √weight of each sample's residuals (whitening; 1 by default).
    pub(crate) sample_sqrt_weight: Vec<f64>,
    /// Whether sample `j` is moving (12 parameters, crate::motion).
    pub(crate) sample_moving: Vec<bool>,
    /// Observation `o`: time from its sample's reference time, s (0 when static).
    pub(crate) obs_tau: Vec<f64>,
    /// Reference time of sample `j` (mean packet time), s; 0 when static.
    pub(crate) sample_time: Vec<f64>,
    /// Observation `o` of a moving sample with sweep times: fitted in the
    /// LH2 sweep domain (crate::motion).
    pub(crate) obs_sweep: Vec<Option<SweepObservation>>,
}

/// An observation fitted sweep by sweep (crate::motion, "Sweeps at their
/// own time").
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SweepObservation {
    /// Measured (calibrated) sweep angles `[sensor][first, second]`, rad.
    pub(crate) measured: [[f64; 2]; 4],
    /// The same as cosines and sines (the residuals' hot loops).
    pub(crate) measured_trig: [[MeasuredSweep; 2]; 4],
    /// Per sweep, its mean time over the sensors from the sample's reference time, s.
    pub(crate) tau: [f64; 2],
    /// Per sensor and sweep, its time after `tau[k]`, s.
    pub(crate) dtau: [[f64; 2]; 4],
    /// The offsets as given (relative to the observation's time).
    pub(crate) offsets: [[f64; 2]; 4],
}

impl SweepObservation {
    fn new(angles: &[Lh1Angles; 4], tau_obs: f64, offsets: [[f64; 2]; 4]) -> Self {
        let measured = angles.map(|a| {
            let s = crate::model::lh2_of_lh1(&a);
            [s.first, s.second]
        });
        let tau = [0, 1].map(|k| tau_obs + offsets.iter().map(|o| o[k]).sum::<f64>() / 4.0);
        let dtau = offsets.map(|o| [0, 1].map(|k| tau_obs + o[k] - tau[k]));
        let measured_trig = measured.map(|m| m.map(MeasuredSweep::from));
        SweepObservation { measured, measured_trig, tau, dtau, offsets }
    }
}

impl Problem {
    /// Assemble a problem. `bs_ids` are the stations to estimate (sorted on
    /// the way in); observations of other stations are ignored. Sample 0 is
    /// the gauge (held constant).
    pub fn new(deck: DeckGeometry, bs_ids: &[BsId], samples: &[ProblemSample]) -> Result<Self, ProblemError> {
        if samples.is_empty() {
            return Err(ProblemError::NoSamples);
        }
        let mut ids = bs_ids.to_vec();
        ids.sort_unstable();
        for w in ids.windows(2) {
            if w[0] == w[1] {
                return Err(ProblemError::DuplicateBaseStation(w[0]));
            }
        }
        let index_of: BTreeMap<BsId, usize> = ids.iter().enumerate().map(|(i, &b)| (b, i)).collect_by_insert();
        let mut obs_bs = Vec::new();
        let mut obs_angles = Vec::new();
        let mut obs_tau = Vec::new();
        let mut obs_sweep = Vec::new();
        let mut sample_obs = Vec::with_capacity(samples.len());
        let mut sample_moving = Vec::with_capacity(samples.len());
        let mut sample_time = Vec::with_capacity(samples.len());
        let mut seen = vec![false; ids.len()];
        for s in samples {
            let start = obs_bs.len();
            let timed = s.times.len() == s.observations.len() && !s.times.is_empty();
            let swept = timed && s.sweep_offsets.len() == s.observations.len();
            type Obs = (usize, f64, [Lh1Angles; 4], Option<[[f64; 2]; 4]>);
            let mut these: Vec<Obs> = s
                .observations
                .iter()
                .enumerate()
                .filter_map(|(n, (b, v))| {
                    index_of
                        .get(b)
                        .map(|&i| (i, if timed { s.times[n] } else { 0.0 }, v.0, swept.then(|| s.sweep_offsets[n])))
                })
                .collect();
            // by station, then time (the refinement relies on station order)
            crate::ordered::sort_by(&mut these, |a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let (lo, hi) = these.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(x.1), h.max(x.1)));
            let moving = timed && hi - lo >= 1e-6 && lo.is_finite() && hi.is_finite();
            if !moving {
                these.dedup_by_key(|x| x.0);
            }
            if these.is_empty() {
                return Err(ProblemError::SampleUnobserved { session_index: s.session_index });
            }
            let t_ref = if moving { these.iter().map(|x| x.1).sum::<f64>() / these.len() as f64 } else { 0.0 };
            for (i, t, a, off) in these {
                if a.iter().any(|x| !x.horizontal.is_finite() || !x.vertical.is_finite())
                    || off.is_some_and(|o| o.iter().flatten().any(|x| !x.is_finite()))
                {
                    return Err(ProblemError::NonFiniteAngle { session_index: s.session_index, bs: ids[i] });
                }
                seen[i] = true;
                obs_bs.push(i);
                obs_angles.push(a);
                let tau = if moving { t - t_ref } else { 0.0 };
                obs_tau.push(tau);
                obs_sweep.push(off.filter(|_| moving).map(|o| SweepObservation::new(&a, tau, o)));
            }
            sample_obs.push((start, obs_bs.len()));
            sample_moving.push(moving);
            sample_time.push(t_ref);
        }
        if let Some(i) = seen.iter().position(|s| !s) {
            return Err(ProblemError::BaseStationUnobserved(ids[i]));
        }
        let obs_trig =
            obs_angles.iter().map(|a: &[Lh1Angles; 4]| [0, 1, 2, 3].map(|k| MeasuredAngles::from(&a[k]))).collect();
        let mut cf_fixed = vec![false; samples.len()];
        cf_fixed[0] = true;
        Ok(Problem {
            deck,
            bs_fixed: vec![false; ids.len()],
            bs_ids: ids,
            sample_session_index: samples.iter().map(|s| s.session_index).collect(),
            obs_bs,
            obs_angles,
            sample_obs,
            sample_sqrt_weight: vec![1.0; samples.len()],
            obs_trig,
            cf_fixed,
            sample_moving,
            obs_tau,
            sample_time,
            obs_sweep,
        })
    }

    /// Convenience: the given session samples with all their observations;
    /// the estimated stations are every station seen by them. `indices[0]`
    /// is the gauge.
    pub fn from_session(session: &Session, indices: &[usize]) -> Result<Self, ProblemError> {
        let mut samples = Vec::with_capacity(indices.len());
        let mut ids = std::collections::BTreeSet::new();
        for &i in indices {
            let s = session
                .samples
                .get(i)
                .ok_or(ProblemError::SampleIndexOutOfRange { index: i, len: session.samples.len() })?;
            ids.extend(s.angles.keys().copied());
            samples.push(ProblemSample::new(i, s.angles.iter().map(|(&b, v)| (b, *v)).collect()));
        }
        let ids: Vec<BsId> = ids.into_iter().collect();
        Problem::new(session.deck, &ids, &samples)
    }

    /// Base-station ids, ascending; index `i` of the state is `bs_ids()[i]`.
    pub fn bs_ids(&self) -> &[BsId] {
        &self.bs_ids
    }

    /// Session index of each problem sample.
    pub fn sample_session_indices(&self) -> &[usize] {
        &self.sample_session_index
    }

    /// Deck geometry.
    pub fn deck(&self) -> &DeckGeometry {
        &self.deck
    }

    /// Number of samples.
    pub fn sample_count(&self) -> usize {
        self.sample_obs.len()
    }

    /// Number of (sample, bs) observations.
    pub fn observation_count(&self) -> usize {
        self.obs_bs.len()
    }

    /// Whether problem sample `j` is moving (12 parameters, module docs).
    pub fn is_moving(&self, j: usize) -> bool {
        self.sample_moving.get(j).copied().unwrap_or(false)
    }

    /// Number of moving samples.
    pub fn moving_count(&self) -> usize {
        self.sample_moving.iter().filter(|m| **m).count()
    }

    /// Reference time of problem sample `j` (mean packet time, s; 0 when static).
    pub fn sample_time(&self, j: usize) -> f64 {
        self.sample_time.get(j).copied().unwrap_or(0.0)
    }

    /// Problem sample `j` as a [`ProblemSample`] (bs ids, times of a moving sample).
    pub fn problem_sample(&self, j: usize) -> ProblemSample {
        let (a, b) = self.sample_obs.get(j).copied().unwrap_or((0, 0));
        let observations = (a..b).map(|o| (self.bs_ids[self.obs_bs[o]], BsVectors(self.obs_angles[o]))).collect();
        let times = if self.is_moving(j) {
            (a..b).map(|o| self.sample_time[j] + self.obs_tau[o]).collect()
        } else {
            Vec::new()
        };
        let sweep_offsets: Vec<[[f64; 2]; 4]> = (a..b).filter_map(|o| self.obs_sweep[o].map(|s| s.offsets)).collect();
        let sweep_offsets = if sweep_offsets.len() == b - a { sweep_offsets } else { Vec::new() };
        ProblemSample { session_index: self.sample_session_index[j], observations, times, sweep_offsets }
    }

    /// Time of observation `o` from its sample's reference time, s.
    pub fn observation_tau(&self, o: usize) -> f64 {
        self.obs_tau.get(o).copied().unwrap_or(0.0)
    }

    /// Observations of problem sample `j`: `(bs index, angles)`.
    pub fn observations_of(&self, j: usize) -> impl Iterator<Item = (usize, &[Lh1Angles; 4])> + '_ {
        let (a, b) = self.sample_obs.get(j).copied().unwrap_or((0, 0));
        (a..b).map(move |o| (self.obs_bs[o], &self.obs_angles[o]))
    }

    /// Hold base station `index` constant (or free it again).
    pub fn set_bs_fixed(&mut self, index: usize, fixed: bool) {
        if let Some(f) = self.bs_fixed.get_mut(index) {
            *f = fixed;
        }
    }

    /// Hold base station `id` constant; returns false if it is not in the problem.
    pub fn fix_base_station(&mut self, id: BsId) -> bool {
        match self.bs_ids.binary_search(&id) {
            Ok(i) => {
                self.bs_fixed[i] = true;
                true
            }
            Err(_) => false,
        }
    }

    /// Weight the residuals of problem sample `j` by `weight` (> 0): the
    /// ratio of the reference angle variance to this sample's, e.g. the
    /// number of packets averaged into it. Residuals, costs and robust
    /// scales are then in whitened units (`√w · r`, the noise of a weight-1 sample).
    pub fn set_sample_weight(&mut self, j: usize, weight: f64) {
        if let Some(w) = self.sample_sqrt_weight.get_mut(j) {
            if weight.is_finite() && weight > 0.0 {
                *w = weight.sqrt();
            }
        }
    }

    /// Weight of problem sample `j`.
    pub fn sample_weight(&self, j: usize) -> f64 {
        self.sample_sqrt_weight.get(j).map(|w| w * w).unwrap_or(1.0)
    }

    /// Whether base station `index` is held constant.
    pub fn is_bs_fixed(&self, index: usize) -> bool {
        self.bs_fixed.get(index).copied().unwrap_or(false)
    }

    /// Number of scalar residuals (8 per observation).
    pub fn residual_count(&self) -> usize {
        8 * self.obs_bs.len()
    }

    /// Number of free parameters (a moving sample's twist counts 6 more).
    pub fn parameter_count(&self) -> usize {
        let moving_free = self.sample_moving.iter().zip(&self.cf_fixed).filter(|(m, f)| **m && !**f).count();
        6 * (self.bs_fixed.iter().filter(|f| !**f).count()
            + self.cf_fixed.iter().filter(|f| !**f).count()
            + moving_free)
    }

    /// Check that a state fits this problem.
    pub fn check_state(&self, state: &State) -> Result<(), ProblemError> {
        if state.world_from_bs.len() != self.bs_ids.len()
            || state.world_from_cf.len() != self.sample_obs.len()
            || state.twist.len() != self.sample_obs.len()
        {
            return Err(ProblemError::StateMismatch {
                need_bs: self.bs_ids.len(),
                need_cf: self.sample_obs.len(),
                got_bs: state.world_from_bs.len(),
                got_cf: state.world_from_cf.len(),
            });
        }
        Ok(())
    }

    /// Whether observation `o` is fitted in the LH2 sweep domain.
    pub fn is_sweep_observation(&self, o: usize) -> bool {
        self.obs_sweep.get(o).is_some_and(Option::is_some)
    }

    /// The 8 whitened residuals `√w·[h₀, v₀, …, h₃, v₃]` of observation `o`
    /// (`√w·[a₁, a₂]` per sensor for a sweep-domain observation).
    #[inline]
    pub(crate) fn observation_residuals(&self, state: &State, sample: usize, o: usize) -> [f64; 8] {
        if let Some(sw) = &self.obs_sweep[o] {
            return self.sweep_residuals(state, sample, o, sw);
        }
        let cf = if self.sample_moving[sample] {
            pose_at(&state.world_from_cf[sample], &state.twist[sample], self.obs_tau[o])
        } else {
            state.world_from_cf[sample]
        };
        let pg = PairGeometry::new(&state.world_from_bs[self.obs_bs[o]], &cf);
        let sw = self.sample_sqrt_weight[sample];
        let mut out = [0.0; 8];
        for k in 0..4 {
            let r = pg.residual_fast(&self.deck.sensors[k], &self.obs_trig[o][k]);
            out[2 * k] = sw * r.x;
            out[2 * k + 1] = sw * r.y;
        }
        out
    }

    fn sweep_residuals(&self, state: &State, sample: usize, o: usize, sw: &SweepObservation) -> [f64; 8] {
        let twist = &state.twist[sample];
        let v = nalgebra::Vector3::new(twist[3], twist[4], twist[5]);
        let bs = &state.world_from_bs[self.obs_bs[o]];
        let w = self.sample_sqrt_weight[sample];
        let mut out = [0.0; 8];
        for k in 0..2 {
            let pg = PairGeometry::new(bs, &pose_at(&state.world_from_cf[sample], twist, sw.tau[k]));
            for s in 0..4 {
                let shift = v * sw.dtau[s][k];
                out[2 * s + k] = w * pg
                    .sweep_residual_and_gradient(&self.deck.sensors[s], &shift, k, sw.measured_trig[s][k])
                    .residual;
            }
        }
        out
    }

    /// Robust cost Σ ρ(rᵢ) at `state` (state must fit, see [`Problem::check_state`]).
    pub fn cost(&self, state: &State, loss: &RobustLoss) -> f64 {
        (0..self.sample_count()).map(|j| self.sample_cost(state, loss, j)).sum()
    }

    /// Sample `j`'s share of [`Problem::cost`]: its residuals, and its twist prior if moving.
    #[inline]
    pub(crate) fn sample_cost(&self, state: &State, loss: &RobustLoss, j: usize) -> f64 {
        let (a, b) = self.sample_obs[j];
        let mut cost = 0.0;
        for o in a..b {
            for r in self.observation_residuals(state, j, o) {
                cost += loss.rho(r);
            }
        }
        if self.sample_moving[j] {
            cost += self.prior_cost(state, j);
        }
        cost
    }

    /// The twist prior's cost of a moving sample (crate::motion; never robust).
    #[inline]
    pub(crate) fn prior_cost(&self, state: &State, j: usize) -> f64 {
        let sc = prior_scales();
        (0..6).map(|i| 0.5 * (sc[i] * state.twist[j][i]).powi(2)).sum()
    }

    /// Every (whitened) residual in layout order (sample, bs ascending, sensor, h/v).
    pub fn residuals(&self, state: &State) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.residual_count());
        for (j, &(a, b)) in self.sample_obs.iter().enumerate() {
            for o in a..b {
                out.extend_from_slice(&self.observation_residuals(state, j, o));
            }
        }
        out
    }

    /// Per observation: (sample index, bs index, RMS of its 8 residuals, max |r|).
    pub fn observation_stats(&self, state: &State) -> Vec<ObservationStat> {
        let mut out = Vec::with_capacity(self.obs_bs.len());
        for (j, &(a, b)) in self.sample_obs.iter().enumerate() {
            for o in a..b {
                let r = self.observation_residuals(state, j, o);
                let ss: f64 = r.iter().map(|x| x * x).sum();
                let mx = r.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                let sw = self.sample_sqrt_weight[j];
                out.push(ObservationStat {
                    sample: j,
                    bs: self.obs_bs[o],
                    rms_rad: (ss / 8.0).sqrt() / sw,
                    max_abs_rad: mx / sw,
                    sum_sq_whitened: ss,
                    max_abs_whitened: mx,
                });
            }
        }
        out
    }
}

/// Residual summary of one (sample, bs) observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObservationStat {
    /// Problem sample index.
    pub sample: usize,
    /// Problem base-station index.
    pub bs: usize,
    /// RMS of the 8 angle residuals, rad.
    pub rms_rad: f64,
    /// Largest |residual|, rad.
    pub max_abs_rad: f64,
    /// Σ of the squared whitened residuals (`w·r²`).
    pub sum_sq_whitened: f64,
    /// Largest whitened |residual| (`√w·|r|`).
    pub max_abs_whitened: f64,
}

/// Robust noise estimate σ̂ = 1.4826 · median |rᵢ| over all residuals, rad
/// (consistent for Gaussian noise, insensitive to < 50 % outliers).
pub fn robust_sigma(residuals: &mut [f64]) -> f64 {
    if residuals.is_empty() {
        return 0.0;
    }
    for r in residuals.iter_mut() {
        *r = r.abs();
    }
    let mid = residuals.len() / 2;
    let (_, m, _) = residuals.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    1.4826 * *m
}
