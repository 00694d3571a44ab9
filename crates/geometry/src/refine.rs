//! Sparse Levenberg–Marquardt refinement of a [`Problem`] (stepwise).
//!
//! ## Method
//! Each iteration linearises the residuals (analytic Jacobians,
//! crate::residual), weights them by the IRLS weights of the robust loss,
//! and solves the damped normal equations
//! ```text
//! [U + λD_U   W      ] [δ_bs]   [g_bs]
//! [Wᵀ         V + λD_V] [δ_cf] = [g_cf]        g = −Jᵀ·diag(w)·r,  D = diag(·) (Marquardt)
//! ```
//! `V` is block diagonal (one 6×6 block per sample), so it is eliminated by
//! Schur complement:
//! ```text
//! S = (U + λD_U) − Σ_c W_c (V_c + λD_c)⁻¹ W_cᵀ,   S δ_bs = g_bs − Σ_c W_c (V_c + λD_c)⁻¹ g_c
//! δ_cf(c) = (V_c + λD_c)⁻¹ (g_c − W_cᵀ δ_bs)
//! ```
//! A moving sample (crate::motion) has a 12×12 `V_c` and 6×12 `W` blocks
//! (summed over its packets of the same station, so each station appears
//! once in the elimination); the formulas are the same.
//! Cost per iteration: O(Σ_c k_c²) for samples seeing k_c stations plus a
//! dense Cholesky of the (6·N_free_bs)² matrix `S`. The step is applied with
//! the pose ⊞ of crate::so3 (left rotation perturbation, `[ω, ν]`).
//! The gain ratio ϱ = (actual decrease)/(predicted decrease) drives λ
//! (Nielsen's rule with a faster decrease: accept if ϱ > 0,
//! λ ← λ·max(1/10, 1 − (2ϱ − 1)³); else λ ← λ·ν, ν ← 2ν). The initial λ is
//! small (1e-7, relative to diag of the normal matrix) because the start is
//! an initial estimate close to the optimum: the weakly observed directions
//! (the raw frame's metric scale rests on the 30 mm deck baseline) have
//! eigenvalues ~1e-9 of the largest, and Marquardt damping above that level
//! makes LM creep along them.
//!
//! Moving samples whose twist the data barely fixes make the joint step
//! nonlinear in their own 12 unknowns. Two measures keep that local: a trial
//! step *settles* each moving sample whose decrease fell well short of its
//! share of the predicted one (a few local LM iterations on that sample, the
//! stations held; [`settle_moving_sample`]), and after a rejected trial the
//! samples that caused most of the shortfall are *frozen*: held out of the
//! joint step and moved only by settling, for the rest of the round. Both
//! only lower the same cost, and a fixed point still has a zero gradient in
//! every parameter. On the lighthouse16 hall they take the refinement from 37
//! to 18 iterations, the stations closer to a full convergence than before.
//!
//! ## Stepwise use
//! ```text
//! let mut refiner = Refiner::new(problem, initial_state, RefineOptions::default())?;
//! while refiner.termination().is_none() {
//!     let info = refiner.step();          // one accepted LM iteration (or termination)
//!     if cancel_requested() { refiner.cancel(); }
//! }
//! let (problem, state, report) = refiner.into_parts();
//! ```
//! or `refiner.run(&mut |info| ControlFlow::Continue(()))`. Not converging is
//! a [`Termination`] in the report, never an error.

use std::ops::ControlFlow;

use nalgebra::{DMatrix, DVector, Matrix2x6, Matrix3, Matrix6, Point3, Rotation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::model::ray_of_lh1;
use crate::motion::{self, add_outer_lower, fill_upper, Matrix12, ObservationMotion, Vector12};
use crate::problem::{Problem, ProblemError, State};
use crate::residual::{MeasuredAngles, PairGeometry, RobustLoss, SensorResidual};
use crate::so3;
use crate::types::{BsId, BsVectors, DeckGeometry, Pose};

/// Refinement errors: bad input only (non-convergence is a [`Termination`]).
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum RefineError {
    /// Problem / state mismatch.
    #[error(transparent)]
    Problem(#[from] ProblemError),
    /// The initial state gives a non-finite cost (e.g. NaN poses).
    #[error("the initial state gives a non-finite cost")]
    NonFiniteInitialCost,
    /// The normal matrix is singular at the solution (unobservable parameters).
    #[error("the normal matrix is singular: some parameters are not observable")]
    Singular,
}

/// LM options. Criteria follow Ceres conventions (`function_tolerance`:
/// relative cost decrease; `parameter_tolerance`: step size).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RefineOptions {
    /// Maximum number of accepted + rejected iterations.
    pub max_iterations: usize,
    /// Converged when an accepted step decreases the cost by less than this
    /// fraction. Default 1e-8: the cost is ≈ σ²·m/2 at the optimum (m
    /// residuals), so the last step changed χ² by less than 1e-8·m/2 (3e-5
    /// for scene A, 4e-3 for 100 000 samples), far below what moves a
    /// parameter by a visible fraction of its σ; 1e-10 only added a
    /// confirming iteration.
    pub function_tolerance: f64,
    /// Converged when the largest step component (rad or m) is below this.
    pub parameter_tolerance: f64,
    /// Initial Marquardt damping λ.
    pub initial_lambda: f64,
    /// Loss applied to every scalar angle residual.
    pub loss: RobustLoss,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            max_iterations: 100,
            function_tolerance: 1e-8,
            parameter_tolerance: 1e-10,
            initial_lambda: 1e-7,
            loss: RobustLoss::Squared,
        }
    }
}

/// Why a test of convergence passed.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum ConvergenceCriterion {
    /// Relative cost decrease `relative_decrease < threshold`.
    FunctionTolerance { relative_decrease: f64, threshold: f64 },
    /// Largest step component `step < threshold`.
    ParameterTolerance { step: f64, threshold: f64 },
    /// The cost is zero to rounding (noise-free data).
    ZeroCost { cost: f64 },
    /// The result the caller keeps stopped moving: the largest change of a
    /// station pose in the aligned world frame (position in m, rotation in
    /// rad at a 1 m lever) in the last accepted step is below `threshold`,
    /// with the cost decreasing by less than 1e-5 relative. The raw frame
    /// can still drift along its scale, which only the deck's 30 mm
    /// baseline observes and the alignment discards (set by the pipeline,
    /// crate::estimate).
    AlignedGeometryTolerance { step: f64, threshold: f64 },
}

/// How the refinement ended.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
#[non_exhaustive]
pub enum Termination {
    /// A convergence test passed.
    Converged { criterion: ConvergenceCriterion },
    /// The iteration limit was hit; the state is the best found.
    MaxIterations { max: usize },
    /// The caller cancelled; the state is the best found so far.
    Cancelled,
    /// No step decreased the cost even with large damping (at the
    /// minimum to rounding, or a very flat valley); the state is the best found.
    Stalled { lambda: f64 },
    /// The cost or the linear system became non-finite.
    NumericalFailure,
}

impl Termination {
    /// The ending's name as its JSON form spells it (`kind`, kebab-case).
    pub fn kind(&self) -> &'static str {
        match self {
            Termination::Converged { .. } => "converged",
            Termination::MaxIterations { .. } => "max-iterations",
            Termination::Cancelled => "cancelled",
            Termination::Stalled { .. } => "stalled",
            Termination::NumericalFailure => "numerical-failure",
        }
    }
}

impl Termination {
    /// The state is a usable estimate (everything but a numerical failure).
    pub fn is_usable(&self) -> bool {
        !matches!(self, Termination::NumericalFailure)
    }
    /// A convergence test passed.
    pub fn is_converged(&self) -> bool {
        matches!(self, Termination::Converged { .. })
    }
}

/// What one [`Refiner::step`] did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Iterations so far (accepted and rejected trial steps).
    pub iteration: usize,
    /// Cost Σρ after the step.
    pub cost: f64,
    /// Damping after the step.
    pub lambda: f64,
    /// Whether a step was accepted.
    pub accepted: bool,
    /// Largest component of the last accepted step (rad or m).
    pub step_max: f64,
    /// Set when the refinement has ended.
    pub termination: Option<Termination>,
}

/// Summary of a refinement.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefineReport {
    /// How it ended (None: still running).
    pub termination: Option<Termination>,
    /// Iterations (accepted and rejected trial steps).
    pub iterations: usize,
    /// Cost at the start.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Number of scalar residuals.
    pub residual_count: usize,
    /// Number of free parameters.
    pub parameter_count: usize,
}

/// Linearised, weighted normal equations in block form (reused buffers).
#[derive(Clone, Debug)]
struct NormalEquations {
    /// Free index of each BS (None = fixed).
    bs_free: Vec<Option<usize>>,
    n_free_bs: usize,
    u: Vec<Matrix6<f64>>,
    g_bs: Vec<Vector6<f64>>,
    v: Vec<Matrix6<f64>>,
    g_cf: Vec<Vector6<f64>>,
    w: Vec<Matrix6<f64>>,
    v_inv: Vec<Matrix6<f64>>,
    s: DMatrix<f64>,
    rhs: DVector<f64>,
    delta_bs: DVector<f64>,
    delta_cf: Vec<Vector6<f64>>,
    scratch_wv: Vec<Matrix6<f64>>,
    cost: f64,
    /// Moving sample `j` → its index `m` in the `m…` arrays.
    motion_index: Vec<Option<usize>>,
    mv: Vec<Matrix12>,
    mg: Vec<Vector12>,
    /// Each moving sample's share `½δᵀ(g + λDδ)` of the predicted decrease of the last solve.
    moving_predicted: Vec<f64>,
    /// Cost of each moving sample at the linearisation point.
    moving_cost: Vec<f64>,
    /// Cholesky factor `L` of each moving sample's damped 12×12 block.
    mv_chol: Vec<Matrix12>,
    mdelta: Vec<Vector12>,
    /// Per moving sample, its range of `(station index, W)` entries (one per station).
    mw_range: Vec<(usize, usize)>,
    mw_bs: Vec<usize>,
    mw: Vec<Matrix6x12>,
    scratch_y: Vec<Matrix12x6>,
}

type Matrix6x12 = nalgebra::SMatrix<f64, 6, 12>;
type Matrix12x6 = nalgebra::SMatrix<f64, 12, 6>;

impl NormalEquations {
    fn new(problem: &Problem) -> Self {
        let mut n = 0;
        let bs_free: Vec<Option<usize>> = problem
            .bs_fixed
            .iter()
            .map(|&f| {
                if f {
                    None
                } else {
                    n += 1;
                    Some(n - 1)
                }
            })
            .collect();
        let nb = problem.bs_ids.len();
        let ns = problem.sample_count();
        let no = problem.observation_count();
        let mut motion_index = vec![None; ns];
        let mut mw_range = Vec::new();
        let mut mw_bs = Vec::new();
        for (j, &(a, b)) in problem.sample_obs.iter().enumerate() {
            if problem.sample_moving[j] {
                motion_index[j] = Some(mw_range.len());
                let start = mw_bs.len();
                for o in a..b {
                    if mw_bs.len() == start || *mw_bs.last().unwrap_or(&usize::MAX) != problem.obs_bs[o] {
                        mw_bs.push(problem.obs_bs[o]);
                    }
                }
                mw_range.push((start, mw_bs.len()));
            }
        }
        let nm = mw_range.len();
        NormalEquations {
            motion_index,
            mv: vec![Matrix12::zeros(); nm],
            mg: vec![Vector12::zeros(); nm],
            moving_cost: vec![0.0; nm],
            moving_predicted: vec![0.0; nm],
            mv_chol: vec![Matrix12::zeros(); nm],
            mdelta: vec![Vector12::zeros(); nm],
            mw: vec![Matrix6x12::zeros(); mw_bs.len()],
            mw_range,
            mw_bs,
            scratch_y: Vec::with_capacity(16),
            bs_free,
            n_free_bs: n,
            u: vec![Matrix6::zeros(); nb],
            g_bs: vec![Vector6::zeros(); nb],
            v: vec![Matrix6::zeros(); ns],
            g_cf: vec![Vector6::zeros(); ns],
            w: vec![Matrix6::zeros(); no],
            v_inv: vec![Matrix6::zeros(); ns],
            s: DMatrix::zeros(6 * n, 6 * n),
            rhs: DVector::zeros(6 * n),
            delta_bs: DVector::zeros(6 * n),
            delta_cf: vec![Vector6::zeros(); ns],
            scratch_wv: Vec::with_capacity(16),
            cost: 0.0,
        }
    }

    /// Linearise at `state`: fills U, V, W, g and the cost.
    ///
    /// The blocks are accumulated from the point gradient of each sensor
    /// (crate::residual::PointGradient) instead of its two 2×6 Jacobians.
    /// With `g = ∂r/∂p_w` (2×3, rows scaled by √w of the loss and the sample
    /// weight), `H = gᵀg` (3×3) and `β = gᵀr` per sensor, the deck block
    /// is `P_cᵀ H P_c` with `P_c = [−ŝ, I]` (ŝ = hat of `R_c·s`), and the
    /// station's lever `P_b = [d̂, −I]` differs from `−P_c` only by
    /// `E = [ĉ, 0]`, `c = t_c − t_b`, the same for the four sensors of an
    /// observation. So per observation, with `H_o = ΣH`, `N = ΣHŝ`,
    /// `Q = Σŝᵀ(Hŝ)`, `X = ĉN`, `Y = −ĉH_o`, `Z = Yĉ` (per residual row
    /// with `a = g × s`: `gᵀŝ = aᵀ`, so N gains `w·g aᵀ` and Q `w·a aᵀ`):
    /// ```text
    /// V_o = P_cᵀHP_c  = [[Q, −Nᵀ], [−N, H_o]]
    /// W_o = P_bᵀHP_c  = [[X − Q, Nᵀ + Y], [N, −H_o]]
    /// U_o = P_bᵀHP_b  = [[Q − X − Xᵀ + Z, −Nᵀ − Y], [−N − Yᵀ, H_o]]
    /// Jᵀr: cf [Σ s×β, Σβ],  bs −[Σ s×β, Σβ] − [c × Σβ, 0]
    /// ```
    /// (about a third of the multiplications of the dense products; the
    /// test `factored_normal_equations_match_dense` checks it against them).
    fn linearize(&mut self, problem: &Problem, state: &State, loss: &RobustLoss) {
        for m in self.u.iter_mut() {
            *m = Matrix6::zeros();
        }
        for g in self.g_bs.iter_mut() {
            *g = Vector6::zeros();
        }
        let mut cost = 0.0;
        for (j, &(a, b)) in problem.sample_obs.iter().enumerate() {
            if let Some(m) = self.motion_index[j] {
                let c = self.linearize_moving(problem, state, loss, j, m);
                self.moving_cost[m] = c;
                cost += c;
                continue;
            }
            let cf_free = !problem.cf_fixed[j];
            let sw = problem.sample_sqrt_weight[j];
            let mut v = Matrix6::zeros();
            let mut g_c = Vector6::zeros();
            for o in a..b {
                let bi = problem.obs_bs[o];
                let bs_free = !problem.bs_fixed[bi];
                let pg = PairGeometry::new(&state.world_from_bs[bi], &state.world_from_cf[j]);
                let c = state.world_from_cf[j].translation.vector - state.world_from_bs[bi].translation.vector;
                // upper triangles of the symmetric H and Q, all of N
                let mut hu = [0.0; 6];
                let mut qu = [0.0; 6];
                let mut n_o = Matrix3::zeros();
                let mut beta_o = Vector3::zeros();
                let mut sxb_o = Vector3::zeros();
                for k in 0..4 {
                    let p = pg.residual_and_point_gradient_fast(&problem.deck.sensors[k], &problem.obs_trig[o][k]);
                    let r = p.residual * sw;
                    cost += loss.rho(r.x) + loss.rho(r.y);
                    for (row, ri) in [(0, r.x), (1, r.y)] {
                        // one residual row: H += w·g gᵀ, with a = g × s:
                        // Hŝ gets w·g aᵀ and ŝᵀHŝ gets w·a aᵀ (gᵀŝ = aᵀ)
                        let wt = loss.weight(ri);
                        let g: Vector3<f64> = p.d_r_d_point.row(row).transpose() * sw;
                        let a = g.cross(&p.s_w);
                        let wg = g * wt;
                        let wa = a * wt;
                        add_outer_upper(&mut hu, &wg, &g);
                        add_outer_upper(&mut qu, &wa, &a);
                        n_o += wg * a.transpose();
                        beta_o += wg * ri;
                        sxb_o -= wa * ri; // s × (w·r·g) = −w·r·a
                    }
                }
                let sym = |m: &[f64; 6]| Matrix3::new(m[0], m[1], m[2], m[1], m[3], m[4], m[2], m[4], m[5]);
                let (h_o, q_o) = (sym(&hu), sym(&qu));
                let mut gamma = Vector6::zeros();
                gamma.fixed_rows_mut::<3>(0).copy_from(&sxb_o);
                gamma.fixed_rows_mut::<3>(3).copy_from(&beta_o);
                let c_hat = so3::hat(&c);
                let nt = n_o.transpose();
                if cf_free {
                    let mut k6 = Matrix6::zeros();
                    k6.fixed_view_mut::<3, 3>(0, 0).copy_from(&q_o);
                    k6.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-nt));
                    k6.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-n_o));
                    k6.fixed_view_mut::<3, 3>(3, 3).copy_from(&h_o);
                    v += k6;
                    g_c -= gamma;
                }
                let mut w = Matrix6::zeros();
                if bs_free {
                    let x = c_hat * n_o;
                    let y = -(c_hat * h_o);
                    let z = y * c_hat;
                    let mut u = Matrix6::zeros();
                    u.fixed_view_mut::<3, 3>(0, 0).copy_from(&(q_o - x - x.transpose() + z));
                    u.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-nt - y));
                    u.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-n_o - y.transpose()));
                    u.fixed_view_mut::<3, 3>(3, 3).copy_from(&h_o);
                    self.u[bi] += u;
                    // g_bs −= P_bᵀβ summed = −γ − [c × Σβ, 0]
                    let cxb = c.cross(&beta_o);
                    let mut jtr = -gamma;
                    for i in 0..3 {
                        jtr[i] -= cxb[i];
                    }
                    self.g_bs[bi] -= jtr;
                    if cf_free {
                        w.fixed_view_mut::<3, 3>(0, 0).copy_from(&(x - q_o));
                        w.fixed_view_mut::<3, 3>(0, 3).copy_from(&(nt + y));
                        w.fixed_view_mut::<3, 3>(3, 0).copy_from(&n_o);
                        w.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-h_o));
                    }
                }
                self.w[o] = w;
            }
            self.v[j] = v;
            self.g_cf[j] = g_c;
        }
        self.cost = cost;
    }

    /// The blocks of moving sample `j` (motion index `m`) from the dense
    /// 2×6 / 2×12 sensor Jacobians (crate::motion); returns its cost.
    fn linearize_moving(&mut self, problem: &Problem, state: &State, loss: &RobustLoss, j: usize, m: usize) -> f64 {
        let (wa, wb) = self.mw_range[m];
        for w in &mut self.mw[wa..wb] {
            *w = Matrix6x12::zeros();
        }
        let (a, b) = problem.sample_obs[j];
        for o in a..b {
            self.w[o] = Matrix6::zeros();
        }
        let mut wi = wa;
        let (u, g_bs, mw, mw_bs) = (&mut self.u, &mut self.g_bs, &mut self.mw, &self.mw_bs);
        let (v, g, cost) = moving_sample_system(problem, state, loss, j, true, &mut |bi, rows| {
            while mw_bs[wi] != bi {
                wi += 1;
            }
            let mut ub = rows.u;
            fill_upper(&mut ub);
            u[bi] += ub;
            g_bs[bi] += rows.gb;
            mw[wi] += rows.w;
        });
        self.mv[m] = v;
        self.mg[m] = g;
        cost
    }

    /// Schur elimination of moving sample `j` (motion index `m`) into `S`
    /// and the reduced right-hand side; None if its block is not positive
    /// definite. With the damped block `V = L Lᵀ` and `Y_i = L⁻¹ W_iᵀ`
    /// (12×6 per station), `W_i V⁻¹ W_kᵀ = Y_iᵀ Y_k` and `W_i V⁻¹ g =
    /// Y_iᵀ (L⁻¹ g)`: triangular solves instead of the inverse, and half
    /// the products of `(W V⁻¹) Wᵀ`.
    fn eliminate_moving(&mut self, lambda: f64, m: usize) -> Option<()> {
        let mut vd = self.mv[m];
        for d in 0..12 {
            vd[(d, d)] += lambda * damping_diag(self.mv[m][(d, d)]);
        }
        let l = cholesky12(&vd)?;
        self.mv_chol[m] = l;
        if self.n_free_bs == 0 {
            return Some(());
        }
        let (wa, wb) = self.mw_range[m];
        self.scratch_y.clear();
        for i in wa..wb {
            self.scratch_y.push(forward_substitute(&l, &self.mw[i].transpose()));
        }
        let z = forward_substitute(&l, &self.mg[m]);
        for i1 in wa..wb {
            let Some(f1) = self.bs_free[self.mw_bs[i1]] else { continue };
            let y1 = self.scratch_y[i1 - wa];
            {
                let mut r = self.rhs.fixed_rows_mut::<6>(6 * f1);
                r -= y1.transpose() * z;
            }
            // one entry per station, ascending: the lower block triangle
            for i2 in i1..wb {
                let Some(f2) = self.bs_free[self.mw_bs[i2]] else { continue };
                let prod = self.scratch_y[i2 - wa].transpose() * y1;
                let mut blk = self.s.fixed_view_mut::<6, 6>(6 * f2, 6 * f1);
                blk -= prod;
            }
        }
        Some(())
    }

    /// `V⁻¹ x` of moving sample `m` from its factor (after [`Self::eliminate_moving`]).
    fn moving_solve(&self, m: usize, x: &Vector12) -> Vector12 {
        let l = &self.mv_chol[m];
        back_substitute_transposed(l, &forward_substitute(l, x))
    }

    /// `V⁻¹` of moving sample `m` (covariances only).
    fn moving_inverse(&self, m: usize) -> Matrix12 {
        let mut inv = Matrix12::zeros();
        for c in 0..12 {
            let mut e = Vector12::zeros();
            e[c] = 1.0;
            inv.set_column(c, &self.moving_solve(m, &e));
        }
        inv
    }

    /// Back-substitution of moving sample `m`: its step and predicted decrease.
    fn back_substitute_moving(&mut self, lambda: f64, m: usize) -> f64 {
        let (wa, wb) = self.mw_range[m];
        let mut rhs = self.mg[m];
        for i in wa..wb {
            if let Some(f) = self.bs_free[self.mw_bs[i]] {
                rhs -= self.mw[i].transpose() * self.delta_bs.fixed_rows::<6>(6 * f);
            }
        }
        let d = self.moving_solve(m, &rhs);
        let mut ld = Vector12::zeros();
        for k in 0..12 {
            ld[k] = lambda * damping_diag(self.mv[m][(k, k)]) * d[k];
        }
        self.mdelta[m] = d;
        0.5 * d.dot(&(self.mg[m] + ld))
    }

    /// Solve the damped system for δ. Returns the predicted cost decrease,
    /// or None if a block or S is not positive definite.
    ///
    /// A sample with `frozen[j]` is held for this step, like a fixed one
    /// (see [`Refiner::step`]); `frozen` may be empty.
    fn solve(&mut self, problem: &Problem, lambda: f64, frozen: &[bool]) -> Option<f64> {
        let nf = self.n_free_bs;
        self.s.fill(0.0);
        self.rhs.fill(0.0);
        for (bi, fi) in self.bs_free.iter().enumerate() {
            if let Some(f) = *fi {
                let mut blk = self.u[bi];
                for d in 0..6 {
                    blk[(d, d)] += lambda * damping_diag(self.u[bi][(d, d)]);
                }
                self.s.fixed_view_mut::<6, 6>(6 * f, 6 * f).copy_from(&blk);
                self.rhs.fixed_rows_mut::<6>(6 * f).copy_from(&self.g_bs[bi]);
            }
        }
        for (j, &(a, b)) in problem.sample_obs.iter().enumerate() {
            if problem.cf_fixed[j] || frozen.get(j) == Some(&true) {
                continue;
            }
            if let Some(m) = self.motion_index[j] {
                self.eliminate_moving(lambda, m)?;
                continue;
            }
            let mut vd = self.v[j];
            for d in 0..6 {
                vd[(d, d)] += lambda * damping_diag(self.v[j][(d, d)]);
            }
            let v_inv = vd.cholesky()?.inverse();
            self.v_inv[j] = v_inv;
            if nf == 0 {
                continue;
            }
            self.scratch_wv.clear();
            for o in a..b {
                self.scratch_wv.push(self.w[o] * v_inv);
            }
            let g_c = self.g_cf[j];
            for (i1, o1) in (a..b).enumerate() {
                let Some(f1) = self.bs_free[problem.obs_bs[o1]] else { continue };
                let wv1 = self.scratch_wv[i1];
                {
                    let mut r = self.rhs.fixed_rows_mut::<6>(6 * f1);
                    r -= wv1 * g_c;
                }
                // observations are sorted by station, so o2 ≥ o1 ⇒ f2 ≥ f1: fill the
                // lower block triangle only (Cholesky reads the lower triangle)
                for (i2, o2) in (o1..b).enumerate() {
                    let Some(f2) = self.bs_free[problem.obs_bs[o2]] else { continue };
                    let prod = self.scratch_wv[i1 + i2] * self.w[o1].transpose();
                    let mut blk = self.s.fixed_view_mut::<6, 6>(6 * f2, 6 * f1);
                    blk -= prod;
                }
            }
        }
        if nf > 0 {
            let chol = self.s.clone().cholesky()?;
            self.delta_bs.copy_from(&chol.solve(&self.rhs));
        }
        let mut predicted = 0.0;
        for (bi, fi) in self.bs_free.iter().enumerate() {
            if let Some(f) = *fi {
                let d: Vector6<f64> = self.delta_bs.fixed_rows::<6>(6 * f).into_owned();
                let mut ld = Vector6::zeros();
                for k in 0..6 {
                    ld[k] = lambda * damping_diag(self.u[bi][(k, k)]) * d[k];
                }
                predicted += 0.5 * d.dot(&(self.g_bs[bi] + ld));
            }
        }
        for (j, &(a, b)) in problem.sample_obs.iter().enumerate() {
            if problem.cf_fixed[j] || frozen.get(j) == Some(&true) {
                self.delta_cf[j] = Vector6::zeros();
                if let Some(m) = self.motion_index[j] {
                    self.mdelta[m] = Vector12::zeros();
                }
                continue;
            }
            if let Some(m) = self.motion_index[j] {
                let pj = self.back_substitute_moving(lambda, m);
                self.moving_predicted[m] = pj;
                predicted += pj;
                continue;
            }
            let mut rhs = self.g_cf[j];
            for o in a..b {
                if let Some(f) = self.bs_free[problem.obs_bs[o]] {
                    rhs -= self.w[o].transpose() * self.delta_bs.fixed_rows::<6>(6 * f);
                }
            }
            let d = self.v_inv[j] * rhs;
            let mut ld = Vector6::zeros();
            for k in 0..6 {
                ld[k] = lambda * damping_diag(self.v[j][(k, k)]) * d[k];
            }
            predicted += 0.5 * d.dot(&(self.g_cf[j] + ld));
            self.delta_cf[j] = d;
        }
        if predicted.is_finite() {
            Some(predicted)
        } else {
            None
        }
    }

    fn apply(&self, problem: &Problem, state: &State, out: &mut State) -> f64 {
        let mut step_max = 0.0f64;
        for (bi, fi) in self.bs_free.iter().enumerate() {
            out.world_from_bs[bi] = match *fi {
                Some(f) => {
                    let d: Vector6<f64> = self.delta_bs.fixed_rows::<6>(6 * f).into_owned();
                    step_max = step_max.max(d.amax());
                    so3::oplus(&state.world_from_bs[bi], &d)
                }
                None => state.world_from_bs[bi],
            };
        }
        for j in 0..problem.sample_count() {
            out.twist[j] = state.twist[j];
            if let (Some(m), false) = (self.motion_index[j], problem.cf_fixed[j]) {
                let d = &self.mdelta[m];
                // the twist's step counts by its effect over a 10 ms lever
                let dm = (0..6).map(|i| d[i].abs()).fold(0.0, f64::max);
                let dt = (6..12).map(|i| d[i].abs()).fold(0.0, f64::max);
                step_max = step_max.max(dm).max(0.01 * dt);
                let (p, t) = motion::oplus(&state.world_from_cf[j], &state.twist[j], d);
                out.world_from_cf[j] = p;
                out.twist[j] = t;
                continue;
            }
            out.world_from_cf[j] = if problem.cf_fixed[j] {
                state.world_from_cf[j]
            } else {
                step_max = step_max.max(self.delta_cf[j].amax());
                so3::oplus(&state.world_from_cf[j], &self.delta_cf[j])
            };
        }
        step_max
    }
}

/// The normal equations of moving sample `j` at `state`: its 12×12 block
/// `V` and gradient `g` (with the twist prior of crate::motion) and its cost
/// (residuals and prior). With `stations`, each observation of a free station
/// also hands its station sums to `station_sums(station index, rows)`; without,
/// the stations are treated as fixed (no station sums are formed).
fn moving_sample_system(
    problem: &Problem,
    state: &State,
    loss: &RobustLoss,
    j: usize,
    stations: bool,
    station_sums: &mut dyn FnMut(usize, &MovingRows),
) -> (Matrix12, Vector12, f64) {
    let (a, b) = problem.sample_obs[j];
    let cf_free = !problem.cf_fixed[j];
    let sw = problem.sample_sqrt_weight[j];
    let mut rows = MovingRows::new(cf_free);
    let mut cost = 0.0;
    for o in a..b {
        let bi = problem.obs_bs[o];
        rows.start_observation(stations && !problem.bs_fixed[bi]);
        if let Some(swo) = &problem.obs_sweep[o] {
            // sweep domain, each sweep at its own time (crate::motion)
            let tw = &state.twist[j];
            let vel = Vector3::new(tw[3], tw[4], tw[5]);
            for k in 0..2 {
                let om = ObservationMotion::new(&state.world_from_cf[j], tw, swo.tau[k]);
                let pg = PairGeometry::new(&state.world_from_bs[bi], om.pose());
                for s in 0..4 {
                    let sr =
                        om.sweep_in(&pg, &vel, &problem.deck.sensors[s], k, swo.dtau[s][k], swo.measured_trig[s][k]);
                    cost += rows.add(loss, sr.residual * sw, &(sr.d_r_d_motion * sw), &(sr.d_r_d_bs * sw));
                }
            }
        } else {
            let om = ObservationMotion::new(&state.world_from_cf[j], &state.twist[j], problem.obs_tau[o]);
            let pg = PairGeometry::new(&state.world_from_bs[bi], om.pose());
            for k in 0..4 {
                let sr = om.sensor_in(&pg, &problem.deck.sensors[k], &problem.obs_trig[o][k]);
                for row in 0..2 {
                    let jm = sr.d_r_d_motion.row(row).transpose() * sw;
                    let jb = sr.d_r_d_bs.row(row).transpose() * sw;
                    cost += rows.add(loss, sr.residual[row] * sw, &jm, &jb);
                }
            }
        }
        if rows.bs_free {
            station_sums(bi, &rows);
        }
    }
    let (mut v, mut g) = (rows.v, rows.g);
    fill_upper(&mut v);
    if cf_free {
        let sc = motion::prior_scales();
        for i in 0..6 {
            v[(6 + i, 6 + i)] += sc[i] * sc[i];
            g[6 + i] -= sc[i] * sc[i] * state.twist[j][i];
        }
    }
    cost += problem.prior_cost(state, j);
    (v, g, cost)
}

/// Local Levenberg–Marquardt iterations on moving sample `j` alone, the
/// stations held at their poses in `state`; returns the sample's new cost
/// (`cost` is its cost now).
///
/// Why: a moving sample whose twist the data barely fixes (two packets, one
/// per station: its twist absorbs the inter-station geometry, see
/// crate::estimate::moving_problem_sample) lies in a curved valley of its 12
/// unknowns. The joint step overshoots across it, so its cost rises while the
/// stations' part of the step is good: on the lighthouse16 hall a handful of
/// such samples made whole steps fail (λ raised from 2e-11 to 1.5 before one
/// passed) or zig-zag for ten iterations. Settling them against the trial
/// stations is cheap (a 12×12 system each) and only lowers the cost, so the
/// joint step stays a descent step of the same cost function.
fn settle_moving_sample(
    problem: &Problem,
    state: &mut State,
    loss: &RobustLoss,
    j: usize,
    mut cost: f64,
    lambda: f64,
) -> f64 {
    let mut lambda = lambda;
    for _ in 0..SETTLE_ITERATIONS {
        let (v, g, _) = moving_sample_system(problem, state, loss, j, false, &mut |_, _| {});
        let (mut accepted, mut converged) = (false, false);
        for _ in 0..4 {
            let mut vd = v;
            for d in 0..12 {
                vd[(d, d)] += lambda * damping_diag(v[(d, d)]);
            }
            let Some(ch) = vd.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let (pose, twist) = (state.world_from_cf[j], state.twist[j]);
            let (p, t) = motion::oplus(&pose, &twist, &ch.solve(&g));
            state.world_from_cf[j] = p;
            state.twist[j] = t;
            let c = problem.sample_cost(state, loss, j);
            if c < cost {
                converged = cost - c <= SETTLE_TOLERANCE * cost;
                cost = c;
                lambda = (lambda * 0.1).max(1e-15);
                accepted = true;
                break;
            }
            state.world_from_cf[j] = pose;
            state.twist[j] = twist;
            lambda *= 10.0;
        }
        if !accepted || converged {
            break;
        }
    }
    cost
}

/// At most this many local iterations in [`settle_moving_sample`].
const SETTLE_ITERATIONS: usize = 20;
/// See [`Refiner::candidate_cost`].
const SETTLE_SHARE: f64 = 0.01;
/// [`settle_moving_sample`] stops when an iteration lowers the sample's
/// cost by less than this fraction.
const SETTLE_TOLERANCE: f64 = 1e-6;

/// The weighted residual rows of one moving sample, summed: the sample's
/// 12×12 block `V` and gradient `g` over all its observations, and the
/// current observation's station block `U`, gradient `g_b` and coupling `W`.
/// Sweep-domain and angle-domain rows go through the same [`MovingRows::add`].
/// `V` and `U` are summed on their lower triangle only ([`fill_upper`] completes them).
struct MovingRows {
    cf_free: bool,
    bs_free: bool,
    v: Matrix12,
    g: Vector12,
    u: Matrix6<f64>,
    gb: Vector6<f64>,
    w: Matrix6x12,
}

impl MovingRows {
    fn new(cf_free: bool) -> Self {
        MovingRows {
            cf_free,
            bs_free: false,
            v: Matrix12::zeros(),
            g: Vector12::zeros(),
            u: Matrix6::zeros(),
            gb: Vector6::zeros(),
            w: Matrix6x12::zeros(),
        }
    }

    /// A new observation (station free or not): clears its station sums.
    #[inline]
    fn start_observation(&mut self, bs_free: bool) {
        self.bs_free = bs_free;
        self.u = Matrix6::zeros();
        self.gb = Vector6::zeros();
        self.w = Matrix6x12::zeros();
    }

    /// One whitened residual `r` with its rows `jm = ∂r/∂[pose, twist]` and
    /// `jb = ∂r/∂[ω_b, ν_b]` (both as columns): adds `w·jjᵀ` and `−w·r·j`
    /// with the loss's IRLS weight `w`; returns `ρ(r)`.
    #[inline(always)]
    fn add(&mut self, loss: &RobustLoss, r: f64, jm: &Vector12, jb: &Vector6<f64>) -> f64 {
        let wt = loss.weight(r);
        if self.cf_free {
            add_outer_lower(&mut self.v, wt, jm);
            self.g -= jm * (wt * r);
        }
        if self.bs_free {
            add_outer_lower(&mut self.u, wt, jb);
            self.gb -= jb * (wt * r);
            if self.cf_free {
                self.w.ger(wt, jb, jm, 1.0);
            }
        }
        loss.rho(r)
    }
}

/// Cholesky factor `L` (lower, `A = L Lᵀ`) of a symmetric 12×12 `A`, read
/// from its lower triangle; None unless positive definite. Written out for
/// the fixed size: a moving sample's block is factored at every trial step,
/// and nalgebra's generic factorisation and triangular solves (dynamic
/// views, per-column bookkeeping) cost several times the arithmetic.
/// Each column is scaled by one reciprocal of its pivot, and the
/// substitutions below take the twelve reciprocals once per call: a
/// division costs several multiplications, and per trial step a moving
/// sample seeing three stations had about 300 of them here.
#[inline]
fn cholesky12(a: &Matrix12) -> Option<Matrix12> {
    let mut l = Matrix12::zeros();
    for j in 0..12 {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if !(d > 0.0) {
            return None;
        }
        let ljj = d.sqrt();
        let inv = 1.0 / ljj;
        l[(j, j)] = ljj;
        for i in j + 1..12 {
            let mut v = a[(i, j)];
            for k in 0..j {
                v -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = v * inv;
        }
    }
    Some(l)
}

/// The reciprocals of the diagonal of a factor of [`cholesky12`].
#[inline]
fn inverse_diagonal(l: &Matrix12) -> [f64; 12] {
    std::array::from_fn(|i| 1.0 / l[(i, i)])
}

/// `L⁻¹ B` for a factor of [`cholesky12`] (forward substitution, column by column).
#[inline]
fn forward_substitute<const C: usize>(
    l: &Matrix12,
    b: &nalgebra::SMatrix<f64, 12, C>,
) -> nalgebra::SMatrix<f64, 12, C> {
    let inv = inverse_diagonal(l);
    let mut x = *b;
    for c in 0..C {
        for i in 0..12 {
            let mut v = x[(i, c)];
            for k in 0..i {
                v -= l[(i, k)] * x[(k, c)];
            }
            x[(i, c)] = v * inv[i];
        }
    }
    x
}

/// `L⁻ᵀ y` for a factor of [`cholesky12`] (back substitution).
#[inline]
fn back_substitute_transposed(l: &Matrix12, y: &Vector12) -> Vector12 {
    let inv = inverse_diagonal(l);
    let mut x = *y;
    for i in (0..12).rev() {
        let mut v = x[i];
        for k in i + 1..12 {
            v -= l[(k, i)] * x[k];
        }
        x[i] = v * inv[i];
    }
    x
}

/// `m += x yᵀ` on the upper triangle `[00, 01, 02, 11, 12, 22]` of a
/// symmetric 3×3 (x = w·y for the rank-one terms of the normal equations).
#[inline]
fn add_outer_upper(m: &mut [f64; 6], x: &Vector3<f64>, y: &Vector3<f64>) {
    m[0] += x.x * y.x;
    m[1] += x.x * y.y;
    m[2] += x.x * y.z;
    m[3] += x.y * y.y;
    m[4] += x.y * y.z;
    m[5] += x.z * y.z;
}

/// Marquardt scaling with a floor so unobserved directions still get damped.
#[inline]
fn damping_diag(d: f64) -> f64 {
    d.max(1e-9)
}

/// Stepwise LM refiner; owns the problem and the current state.
#[derive(Clone, Debug)]
pub struct Refiner {
    problem: Problem,
    state: State,
    candidate: State,
    options: RefineOptions,
    normal: NormalEquations,
    linearized: bool,
    lambda: f64,
    nu: f64,
    iteration: usize,
    initial_cost: f64,
    cost: f64,
    last_step_max: f64,
    termination: Option<Termination>,
    /// Each moving sample's cost at the last candidate.
    candidate_moving_cost: Vec<f64>,
    /// Samples held out of the joint step (empty: none), see
    /// [`Refiner::freeze_failed_samples`]: their poses and twists only move
    /// by [`settle_moving_sample`], at every trial, so a fixed point of the
    /// iteration is still a stationary point of the whole cost. Cleared when
    /// the cost function changes.
    frozen: Vec<bool>,
}

impl Refiner {
    /// Prepare a refinement from `initial` (checked against the problem).
    pub fn new(problem: Problem, initial: State, options: RefineOptions) -> Result<Self, RefineError> {
        problem.check_state(&initial)?;
        // linearised at once: the first step needs it, and it gives the cost
        let mut normal = NormalEquations::new(&problem);
        normal.linearize(&problem, &initial, &options.loss);
        let cost = normal.cost;
        if !cost.is_finite() {
            return Err(RefineError::NonFiniteInitialCost);
        }
        let moving = normal.moving_cost.len();
        Ok(Refiner {
            candidate: initial.clone(),
            state: initial,
            normal,
            linearized: true,
            lambda: options.initial_lambda,
            nu: 2.0,
            iteration: 0,
            initial_cost: cost,
            cost,
            last_step_max: 0.0,
            termination: None,
            candidate_moving_cost: vec![0.0; moving],
            frozen: Vec::new(),
            options,
            problem,
        })
    }

    /// The problem being refined.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// The current (best) state.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// Current cost.
    pub fn cost(&self) -> f64 {
        self.cost
    }

    /// Set once the refinement has ended.
    pub fn termination(&self) -> Option<Termination> {
        self.termination
    }

    /// Stop: the next [`Refiner::step`] returns at once with `Cancelled`.
    pub fn cancel(&mut self) {
        if self.termination.is_none() {
            self.termination = Some(Termination::Cancelled);
        }
    }

    /// Change the loss (e.g. a new robust scale) and continue from the
    /// current state: clears the termination, keeps the iteration count.
    pub fn set_loss(&mut self, loss: RobustLoss) {
        self.options.loss = loss;
        self.relinearize();
        self.termination = None;
        self.lambda = self.options.initial_lambda;
        self.nu = 2.0;
        self.frozen.clear();
    }

    /// Re-weight problem sample `j` (see [`Problem::set_sample_weight`]) and
    /// continue from the current state (clears the termination).
    pub fn set_sample_weight(&mut self, j: usize, weight: f64) {
        self.problem.set_sample_weight(j, weight);
        self.cost = self.problem.cost(&self.state, &self.options.loss);
        self.linearized = false;
        self.termination = None;
        self.lambda = self.options.initial_lambda;
        self.nu = 2.0;
        self.frozen.clear();
    }

    /// Re-weight several samples at once (see [`Refiner::set_sample_weight`]):
    /// one cost evaluation for all of them.
    pub fn set_sample_weights(&mut self, weights: &[(usize, f64)]) {
        for &(j, w) in weights {
            self.problem.set_sample_weight(j, w);
        }
        self.cost = self.problem.cost(&self.state, &self.options.loss);
        self.linearized = false;
        self.termination = None;
        self.lambda = self.options.initial_lambda;
        self.nu = 2.0;
        self.frozen.clear();
    }

    /// Continue from `state` instead of the current one (a move the caller
    /// made that only lowers the cost, e.g. a change of gauge): keeps the
    /// damping, the frozen samples and the iteration count.
    pub fn set_state(&mut self, state: State) -> Result<(), RefineError> {
        self.problem.check_state(&state)?;
        self.state = state;
        self.relinearize();
        Ok(())
    }

    /// Linearise at the current state (after a change of the cost function).
    fn relinearize(&mut self) {
        self.normal.linearize(&self.problem, &self.state, &self.options.loss);
        self.cost = self.normal.cost;
        self.linearized = true;
    }

    /// Change the relative-cost-decrease tolerance (e.g. tighter for the last round).
    pub fn set_function_tolerance(&mut self, tol: f64) {
        self.options.function_tolerance = tol;
    }

    /// End the refinement as converged by a test the caller made (the
    /// pipeline's aligned-geometry test); no effect once it has ended.
    pub fn mark_converged(&mut self, criterion: ConvergenceCriterion) {
        if self.termination.is_none() {
            self.termination = Some(Termination::Converged { criterion });
        }
    }

    /// Allow `more` further iterations beyond the current count.
    pub fn extend_iterations(&mut self, more: usize) {
        self.options.max_iterations = self.iteration + more;
        if matches!(self.termination, Some(Termination::MaxIterations { .. })) {
            self.termination = None;
        }
    }

    /// Options in use.
    pub fn options(&self) -> &RefineOptions {
        &self.options
    }

    fn info(&self, accepted: bool) -> StepInfo {
        StepInfo {
            iteration: self.iteration,
            cost: self.cost,
            lambda: self.lambda,
            accepted,
            step_max: self.last_step_max,
            termination: self.termination,
        }
    }

    /// One LM iteration: trial steps with increasing damping until one is
    /// accepted (at most 10 trials per call) or the refinement ends.
    pub fn step(&mut self) -> StepInfo {
        if self.termination.is_some() {
            return self.info(false);
        }
        if self.cost <= 1e-28 {
            self.termination =
                Some(Termination::Converged { criterion: ConvergenceCriterion::ZeroCost { cost: self.cost } });
            return self.info(false);
        }
        if !self.linearized {
            self.normal.linearize(&self.problem, &self.state, &self.options.loss);
            self.cost = self.normal.cost;
            self.linearized = true;
        }
        for _ in 0..10 {
            if self.iteration >= self.options.max_iterations {
                self.termination = Some(Termination::MaxIterations { max: self.options.max_iterations });
                return self.info(false);
            }
            self.iteration += 1;
            let Some(predicted) = self.normal.solve(&self.problem, self.lambda, &self.frozen) else {
                self.lambda *= self.nu;
                self.nu *= 2.0;
                if !self.lambda.is_finite() || self.lambda > 1e30 {
                    self.termination = Some(Termination::NumericalFailure);
                    return self.info(false);
                }
                continue;
            };
            let step_max = self.normal.apply(&self.problem, &self.state, &mut self.candidate);
            let new_cost = self.candidate_cost(predicted);
            let actual = self.cost - new_cost;
            let rho = if predicted > 0.0 { actual / predicted } else { -1.0 };
            if new_cost.is_finite() && actual > 0.0 && rho > 0.0 {
                std::mem::swap(&mut self.state, &mut self.candidate);
                let old_cost = self.cost;
                self.cost = new_cost;
                self.last_step_max = step_max;
                self.lambda *= 0.1f64.max(1.0 - (2.0 * rho - 1.0).powi(3));
                self.lambda = self.lambda.max(1e-15);
                self.nu = 2.0;
                self.linearized = false;
                let rel = actual / old_cost.max(1e-300);
                if rel < self.options.function_tolerance {
                    self.termination = Some(Termination::Converged {
                        criterion: ConvergenceCriterion::FunctionTolerance {
                            relative_decrease: rel,
                            threshold: self.options.function_tolerance,
                        },
                    });
                } else if step_max < self.options.parameter_tolerance {
                    self.termination = Some(Termination::Converged {
                        criterion: ConvergenceCriterion::ParameterTolerance {
                            step: step_max,
                            threshold: self.options.parameter_tolerance,
                        },
                    });
                } else if self.cost <= 1e-28 {
                    self.termination =
                        Some(Termination::Converged { criterion: ConvergenceCriterion::ZeroCost { cost: self.cost } });
                }
                return self.info(true);
            }
            // rejected because a few moving samples' own models failed: hold them and retry at this λ
            if new_cost.is_finite() && self.freeze_failed_samples(predicted, actual) {
                continue;
            }
            // rejected: a tiny step that does not decrease the cost means we are at the minimum
            if step_max < self.options.parameter_tolerance {
                self.termination = Some(Termination::Converged {
                    criterion: ConvergenceCriterion::ParameterTolerance {
                        step: step_max,
                        threshold: self.options.parameter_tolerance,
                    },
                });
                return self.info(false);
            }
            self.lambda *= self.nu;
            self.nu *= 2.0;
            if self.lambda > 1e20 {
                self.termination = Some(Termination::Stalled { lambda: self.lambda });
                return self.info(false);
            }
        }
        self.info(false)
    }

    /// Cost of the candidate state, after settling (see
    /// [`settle_moving_sample`]) the frozen samples and every moving sample
    /// whose own decrease fell short of its share of the `predicted` one by
    /// more than [`SETTLE_SHARE`] of the whole: the samples that can decide
    /// whether the trial passes. Each moving sample's cost is kept in
    /// `candidate_moving_cost`.
    fn candidate_cost(&mut self, predicted: f64) -> f64 {
        let (problem, loss, ne) = (&self.problem, &self.options.loss, &self.normal);
        let mut total = 0.0;
        for j in 0..problem.sample_count() {
            let mut c = problem.sample_cost(&self.candidate, loss, j);
            if let (Some(m), false) = (ne.motion_index[j], problem.cf_fixed[j]) {
                let shortfall = ne.moving_predicted[m] - (ne.moving_cost[m] - c);
                let settle = self.frozen.get(j) == Some(&true) || shortfall > SETTLE_SHARE * predicted.abs();
                if settle && c.is_finite() {
                    c = settle_moving_sample(problem, &mut self.candidate, loss, j, c, self.options.initial_lambda);
                }
                self.candidate_moving_cost[m] = c;
            }
            total += c;
        }
        total
    }

    /// After a rejected trial: freeze the moving samples whose own model
    /// failed — each accounts for more than a tenth of the shortfall
    /// `predicted − actual` — and say whether any was newly frozen.
    fn freeze_failed_samples(&mut self, predicted: f64, actual: f64) -> bool {
        let ne = &self.normal;
        let shortfall = predicted - actual;
        if !(shortfall > 0.0) {
            return false;
        }
        if self.frozen.is_empty() {
            self.frozen = vec![false; self.problem.sample_count()];
        }
        let mut any = false;
        for j in 0..self.problem.sample_count() {
            let Some(m) = ne.motion_index[j] else { continue };
            if self.frozen[j] || self.problem.cf_fixed[j] {
                continue;
            }
            let own = ne.moving_predicted[m] - (ne.moving_cost[m] - self.candidate_moving_cost[m]);
            if own > 0.1 * shortfall {
                self.frozen[j] = true;
                any = true;
            }
        }
        any
    }

    /// Step until done; `progress` returning `Break` cancels.
    pub fn run(&mut self, progress: &mut dyn FnMut(&StepInfo) -> ControlFlow<()>) -> RefineReport {
        while self.termination.is_none() {
            let info = self.step();
            if progress(&info).is_break() {
                self.cancel();
            }
        }
        self.report()
    }

    /// Summary so far.
    pub fn report(&self) -> RefineReport {
        RefineReport {
            termination: self.termination,
            iterations: self.iteration,
            initial_cost: self.initial_cost,
            final_cost: self.cost,
            residual_count: self.problem.residual_count(),
            parameter_count: self.problem.parameter_count(),
        }
    }

    /// Give back the problem, the state and the report.
    pub fn into_parts(self) -> (Problem, State, RefineReport) {
        let r = self.report();
        (self.problem, self.state, r)
    }
}

/// Refine to the end with default progress handling (convenience).
pub fn refine(
    problem: Problem,
    initial: State,
    options: RefineOptions,
) -> Result<(Problem, State, RefineReport), RefineError> {
    let mut r = Refiner::new(problem, initial, options)?;
    r.run(&mut |_| ControlFlow::Continue(()));
    Ok(r.into_parts())
}

/// Joint covariance (unscaled: `(JᵀWJ)⁻¹`, multiply by σ²) of the free base
/// stations and of selected samples, from the Schur-reduced normal matrix.
#[derive(Clone, Debug)]
pub struct Covariance {
    /// Row/column block of each BS (None = fixed, zero covariance).
    pub bs_block: Vec<Option<usize>>,
    /// Row/column block of each selected problem sample (None = fixed or not selected).
    pub cf_block: Vec<Option<usize>>,
    /// 6×6 blocks in `[ω, ν]` order.
    pub matrix: DMatrix<f64>,
}

impl Covariance {
    /// 6×6 block of BS `bi`, if free.
    pub fn bs(&self, bi: usize) -> Option<Matrix6<f64>> {
        let b = (*self.bs_block.get(bi)?)?;
        Some(self.matrix.fixed_view::<6, 6>(6 * b, 6 * b).into_owned())
    }
}

/// Covariance of the problem at `state` with `loss` weights; `samples`
/// selects problem samples whose covariance (and cross terms with the
/// stations) is also wanted (e.g. the alignment samples).
///
/// Σ_bs = S⁻¹, Σ_bs,c = −S⁻¹ W_c V_c⁻¹, Σ_c,c' = δ_cc' V_c⁻¹ + V_c⁻¹ W_cᵀ S⁻¹ W_c' V_c'⁻¹.
pub fn covariance(
    problem: &Problem,
    state: &State,
    loss: &RobustLoss,
    samples: &[usize],
) -> Result<Covariance, RefineError> {
    problem.check_state(state)?;
    covariance_in(&mut NormalEquations::new(problem), problem, state, loss, samples)
}

impl Refiner {
    /// [`covariance`] at the current state with the current loss, computed
    /// in the refiner's own buffers: a large problem needs no second set of
    /// normal equations (on 30 000 samples they are about 50 MB). The
    /// buffers keep that linearisation for [`Refiner::predicted_covariance`].
    pub fn covariance(&mut self, samples: &[usize]) -> Result<Covariance, RefineError> {
        let c = covariance_in(&mut self.normal, &self.problem, &self.state, &self.options.loss, samples);
        // the buffers hold the linearisation at the state; the next step re-solves them
        self.linearized = true;
        c
    }
}

impl Refiner {
    /// What one more sample would do: the [`covariance`] (unscaled, raw
    /// frame, with `samples` selected) after adding a space sample at
    /// `raw_from_cf` seen by the problem stations `visible`. Reads the
    /// buffers of the last [`Refiner::covariance`] call (the linearisation at
    /// the current state, solved with λ = 0), so call that first; then any
    /// number of candidates cost no further linearisation. A sample's
    /// information does not depend on what it measures, and its own pose is
    /// eliminated like every other's (crate::suggest has the formulas).
    /// Fixed stations fix the candidate's pose too but gain nothing. A
    /// candidate whose pose the stations cannot fix adds nothing (today's
    /// covariance comes back).
    pub fn predicted_covariance(
        &self,
        raw_from_cf: &Pose,
        visible: &[usize],
        samples: &[usize],
    ) -> Result<Covariance, RefineError> {
        let ne = &self.normal;
        let mut v = Matrix6::zeros();
        // (free index, U_b, W_b) of each visible free station
        let mut blocks: Vec<(usize, Matrix6<f64>, Matrix6<f64>)> = Vec::new();
        for &bi in visible {
            let (Some(free), Some(bs)) = (ne.bs_free.get(bi), self.state.world_from_bs.get(bi)) else {
                continue;
            };
            let pg = PairGeometry::new(bs, raw_from_cf);
            let (mut u, mut w) = (Matrix6::zeros(), Matrix6::zeros());
            for sensor in &self.problem.deck.sensors {
                // Jacobians only: any measured angle gives the same ones
                let j = pg.residual_and_jacobians(sensor, &crate::types::Lh1Angles { horizontal: 0.0, vertical: 0.0 });
                v += j.d_r_d_cf.transpose() * j.d_r_d_cf;
                if free.is_some() {
                    u += j.d_r_d_bs.transpose() * j.d_r_d_bs;
                    w += j.d_r_d_bs.transpose() * j.d_r_d_cf;
                }
            }
            if let Some(f) = free {
                blocks.push((*f, u, w));
            }
        }
        let Some(v_inv) = v.cholesky().map(|c| c.inverse()) else {
            return covariance_from_s(ne, &self.problem, samples, &ne.s);
        };
        // S + U_P − W_P V_P⁻¹ W_Pᵀ (full blocks; the Cholesky reads the lower triangle)
        let mut s = ne.s.clone();
        for (f1, u, w1) in &blocks {
            let mut d = s.fixed_view_mut::<6, 6>(6 * f1, 6 * f1);
            d += u;
            for (f2, _, w2) in &blocks {
                let mut d = s.fixed_view_mut::<6, 6>(6 * f1, 6 * f2);
                d -= w1 * v_inv * w2.transpose();
            }
        }
        covariance_from_s(ne, &self.problem, samples, &s)
    }
}

fn covariance_in(
    ne: &mut NormalEquations,
    problem: &Problem,
    state: &State,
    loss: &RobustLoss,
    samples: &[usize],
) -> Result<Covariance, RefineError> {
    ne.linearize(problem, state, loss);
    ne.solve(problem, 0.0, &[]).ok_or(RefineError::Singular)?;
    covariance_from_s(ne, problem, samples, &ne.s)
}

/// The covariance formulas of [`covariance`] on a solved (λ = 0) `ne`, with
/// the stations' reduced information `s` given (`ne.s`, or it plus a
/// candidate sample's contribution).
fn covariance_from_s(
    ne: &NormalEquations,
    problem: &Problem,
    samples: &[usize],
    s: &DMatrix<f64>,
) -> Result<Covariance, RefineError> {
    let nf = ne.n_free_bs;
    let s_inv =
        if nf > 0 { s.clone().cholesky().ok_or(RefineError::Singular)?.inverse() } else { DMatrix::zeros(0, 0) };
    let mut cf_block = vec![None; problem.sample_count()];
    let mut sel = Vec::new();
    for &j in samples {
        if j < problem.sample_count() && !problem.cf_fixed[j] && cf_block[j].is_none() {
            cf_block[j] = Some(nf + sel.len());
            sel.push(j);
        }
    }
    let n = 6 * (nf + sel.len());
    let mut m = DMatrix::zeros(n, n);
    m.view_mut((0, 0), (6 * nf, 6 * nf)).copy_from(&s_inv);
    // B_c = W_c V_c⁻¹ stacked over free BS (6nf × 6); Σ_bs,c = −S⁻¹ B_c
    let mut cross: Vec<DMatrix<f64>> = Vec::with_capacity(sel.len());
    for &j in &sel {
        let (a, b) = problem.sample_obs[j];
        let mut bc = DMatrix::zeros(6 * nf, 6);
        if let Some(m) = ne.motion_index[j] {
            // the pose part of the 12-vector: its marginal is the leading 6×6
            let (wa, wb) = ne.mw_range[m];
            for i in wa..wb {
                if let Some(f) = ne.bs_free[ne.mw_bs[i]] {
                    let wv = ne.mw[i] * ne.moving_inverse(m);
                    bc.fixed_view_mut::<6, 6>(6 * f, 0).copy_from(&wv.fixed_view::<6, 6>(0, 0));
                }
            }
            cross.push(bc);
            continue;
        }
        for o in a..b {
            if let Some(f) = ne.bs_free[problem.obs_bs[o]] {
                bc.fixed_view_mut::<6, 6>(6 * f, 0).copy_from(&(ne.w[o] * ne.v_inv[j]));
            }
        }
        cross.push(bc);
    }
    for (x, &j) in sel.iter().enumerate() {
        let cb = nf + x;
        let sb = &s_inv * &cross[x]; // 6nf × 6
        m.view_mut((0, 6 * cb), (6 * nf, 6)).copy_from(&(-&sb));
        m.view_mut((6 * cb, 0), (6, 6 * nf)).copy_from(&(-sb.transpose()));
        for (y, &j2) in sel.iter().enumerate() {
            let cb2 = nf + y;
            let mut blk = cross[x].transpose() * &s_inv * &cross[y];
            if j == j2 {
                let vi: Matrix6<f64> = match ne.motion_index[j] {
                    Some(m) => ne.moving_inverse(m).fixed_view::<6, 6>(0, 0).into_owned(),
                    None => ne.v_inv[j],
                };
                for r in 0..6 {
                    for c in 0..6 {
                        blk[(r, c)] += vi[(r, c)];
                    }
                }
            }
            m.view_mut((6 * cb, 6 * cb2), (6, 6)).copy_from(&blk);
        }
    }
    Ok(Covariance { bs_block: ne.bs_free.clone(), cf_block, matrix: m })
}

/// Least-squares intersection of rays `origin + s·dir`: the point minimising
/// the summed squared distances. None if fewer than 2 rays or parallel.
pub fn intersect_rays(rays: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Point3<f64>> {
    if rays.len() < 2 {
        return None;
    }
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (o, d) in rays {
        let d = d.normalize();
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * o;
    }
    let x = a.cholesky()?.solve(&b);
    x.iter().all(|v| v.is_finite()).then(|| Point3::from(x))
}

/// Rigid fit (Kabsch): the `world_from_cf` that best maps `sensor_in_cf`
/// onto `sensor_in_world` in least squares. Works for the planar deck.
pub fn fit_rigid(sensor_in_cf: &[Point3<f64>], sensor_in_world: &[Point3<f64>]) -> Option<Pose> {
    let n = sensor_in_cf.len();
    if n < 3 || n != sensor_in_world.len() {
        return None;
    }
    let cs = sensor_in_cf.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64;
    let cw = sensor_in_world.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n as f64;
    let mut h = Matrix3::zeros();
    for (s, w) in sensor_in_cf.iter().zip(sensor_in_world) {
        h += (w.coords - cw) * (s.coords - cs).transpose();
    }
    let svd = h.svd(true, true);
    let u = svd.u?;
    let vt = svd.v_t?;
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = Rotation3::from_matrix_unchecked(u * d * vt);
    let t = cw - r * cs;
    Some(Pose::from_parts(t.into(), UnitQuaternion::from_rotation_matrix(&r)))
}

/// Initial `world_from_cf` of a sample from known station poses: triangulate
/// each sensor from its rays, then fit the deck rigidly. Needs ≥ 2 known stations.
pub fn initial_cf_pose(world_from_bs: &[(Pose, BsVectors)], deck: &DeckGeometry) -> Option<Pose> {
    if world_from_bs.len() < 2 {
        return None;
    }
    let mut world = [Point3::origin(); 4];
    for (k, w) in world.iter_mut().enumerate() {
        let rays: Vec<(Vector3<f64>, Vector3<f64>)> = world_from_bs
            .iter()
            .map(|(p, v)| (p.translation.vector, p.rotation * ray_of_lh1(&v.0[k]).into_inner()))
            .collect();
        *w = intersect_rays(&rays)?;
    }
    fit_rigid(&deck.sensors, &world)
}

/// Result of solving one deck pose with the stations held fixed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CfPoseFit {
    /// The solved `world_from_cf`.
    pub world_from_cf: Pose,
    /// RMS of its angle residuals, rad.
    pub rms_rad: f64,
    /// Gauss–Newton iterations used.
    pub iterations: usize,
}

/// Solve one sample's `world_from_cf` with the stations fixed (damped
/// Gauss–Newton on the 6×6 system, from `initial`).
pub fn refine_cf_pose(
    world_from_bs: &[(Pose, BsVectors)],
    deck: &DeckGeometry,
    initial: &Pose,
    loss: &RobustLoss,
) -> CfPoseFit {
    let (pose, _, iterations) = refine_one_pose(
        world_from_bs,
        deck,
        initial,
        loss,
        1e-12,
        |cf, bs| PairGeometry::new(bs, cf),
        |sr| sr.d_r_d_cf,
    );
    let n = 8 * world_from_bs.len();
    let ss: f64 = world_from_bs
        .iter()
        .flat_map(|(b, v)| {
            let pg = PairGeometry::new(b, &pose);
            (0..4).map(move |k| pg.residual(&deck.sensors[k], &v.0[k]).norm_squared())
        })
        .sum();
    CfPoseFit { world_from_cf: pose, rms_rad: (ss / n.max(1) as f64).sqrt(), iterations }
}

/// Solve one station's `world_from_bs` with the deck poses fixed (damped
/// Gauss–Newton on the 6×6 system, from `initial`): the counterpart of
/// [`refine_cf_pose`], over `(world_from_cf, angles)` of every sample that
/// sees it. Returns the pose and its cost Σρ.
pub fn refine_bs_pose(
    samples: &[(Pose, BsVectors)],
    deck: &DeckGeometry,
    initial: &Pose,
    loss: &RobustLoss,
) -> (Pose, f64) {
    let (pose, cost, _) =
        refine_one_pose(samples, deck, initial, loss, 1e-9, |bs, cf| PairGeometry::new(bs, cf), |sr| sr.d_r_d_bs);
    (pose, cost)
}

/// The body of [`refine_cf_pose`] and [`refine_bs_pose`]: one pose (deck or
/// station) against fixed partners, each with its measured angles.
/// `pair(unknown, partner)` builds the station–deck geometry with the
/// unknown on its side, and `jacobian` picks the residual's 2×6 Jacobian
/// with respect to it. Stops after 50 iterations, when no damping (×10, at
/// most 8 tries) lowers the cost Σρ, or when the cost falls by less than
/// `relative_tolerance` of itself. Returns the pose, its cost and the
/// iterations run.
fn refine_one_pose(
    partners: &[(Pose, BsVectors)],
    deck: &DeckGeometry,
    initial: &Pose,
    loss: &RobustLoss,
    relative_tolerance: f64,
    pair: impl Fn(&Pose, &Pose) -> PairGeometry,
    jacobian: impl Fn(&SensorResidual) -> Matrix2x6<f64>,
) -> (Pose, f64, usize) {
    // the measured angles' cosines and sines once, not at every evaluation
    let trig: Vec<[MeasuredAngles; 4]> = partners.iter().map(|(_, v)| v.0.map(|a| MeasuredAngles::from(&a))).collect();
    let eval = |unknown: &Pose| -> f64 {
        let mut c = 0.0;
        for ((other, _), m) in partners.iter().zip(&trig) {
            let pg = pair(unknown, other);
            for (sensor, mk) in deck.sensors.iter().zip(m) {
                let r = pg.residual_fast(sensor, mk);
                c += loss.rho(r.x) + loss.rho(r.y);
            }
        }
        c
    };
    let mut pose = *initial;
    let mut cost = eval(&pose);
    let mut lambda = 1e-6;
    let mut it = 0;
    let mut done = false;
    while it < 50 && !done {
        it += 1;
        let mut h = Matrix6::zeros();
        let mut g = Vector6::zeros();
        for ((other, _), m) in partners.iter().zip(&trig) {
            let pg = pair(&pose, other);
            for (sensor, mk) in deck.sensors.iter().zip(m) {
                let sr = pg.residual_and_jacobians_fast(sensor, mk);
                let j = jacobian(&sr);
                let mut jw = j;
                jw.row_mut(0).scale_mut(loss.weight(sr.residual.x));
                jw.row_mut(1).scale_mut(loss.weight(sr.residual.y));
                h += jw.transpose() * j;
                g -= jw.transpose() * sr.residual;
            }
        }
        let mut accepted = false;
        for _ in 0..8 {
            let mut hd = h;
            for d in 0..6 {
                hd[(d, d)] += lambda * damping_diag(h[(d, d)]);
            }
            let Some(ch) = hd.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = ch.solve(&g);
            let cand = so3::oplus(&pose, &delta);
            let c = eval(&cand);
            if c.is_finite() && c <= cost {
                done = cost - c <= relative_tolerance * cost || delta.amax() < 1e-10;
                pose = cand;
                cost = c;
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    (pose, cost, it)
}

/// Look up the known stations of a sample: `(world_from_bs, angles)` pairs.
pub fn known_stations(
    geometry: &std::collections::BTreeMap<BsId, Pose>,
    angles: &std::collections::BTreeMap<BsId, BsVectors>,
) -> Vec<(Pose, BsVectors)> {
    angles.iter().filter_map(|(b, v)| geometry.get(b).map(|p| (*p, *v))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, SceneConfig};

    /// The normal equations as the textbook products of the 2×6 sensor
    /// Jacobians (`residual_and_jacobians`, checked by finite differences
    /// in tests/jacobians.rs): `U = Σ J_bᵀ diag(w) J_b`, `V`, `W` alike,
    /// `g = −Jᵀ diag(w) r`.
    fn dense(problem: &Problem, state: &State, loss: &RobustLoss) -> NormalEquations {
        let mut ne = NormalEquations::new(problem);
        let mut cost = 0.0;
        for (j, &(a, b)) in problem.sample_obs.iter().enumerate() {
            let sw = problem.sample_sqrt_weight[j];
            for o in a..b {
                let bi = problem.obs_bs[o];
                let pg = PairGeometry::new(&state.world_from_bs[bi], &state.world_from_cf[j]);
                let mut w = Matrix6::zeros();
                for k in 0..4 {
                    let sr = pg.residual_and_jacobians(&problem.deck.sensors[k], &problem.obs_angles[o][k]);
                    let (r, jb, jc) = (sr.residual * sw, sr.d_r_d_bs * sw, sr.d_r_d_cf * sw);
                    cost += loss.rho(r.x) + loss.rho(r.y);
                    let wd =
                        nalgebra::Matrix2::from_diagonal(&nalgebra::Vector2::new(loss.weight(r.x), loss.weight(r.y)));
                    if !problem.bs_fixed[bi] {
                        ne.u[bi] += jb.transpose() * wd * jb;
                        ne.g_bs[bi] -= jb.transpose() * wd * r;
                    }
                    if !problem.cf_fixed[j] {
                        ne.v[j] += jc.transpose() * wd * jc;
                        ne.g_cf[j] -= jc.transpose() * wd * r;
                        if !problem.bs_fixed[bi] {
                            w += jb.transpose() * wd * jc;
                        }
                    }
                }
                ne.w[o] = w;
            }
        }
        ne.cost = cost;
        ne
    }

    fn max_rel(a: &[Matrix6<f64>], b: &[Matrix6<f64>]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (x - y).amax() / y.amax().max(1e-300)).fold(0.0, f64::max)
    }

    #[test]
    fn fixed_size_cholesky_matches_nalgebra() {
        for seed in 0..50u32 {
            let f = |i: usize, j: usize| ((seed as f64 + 1.0) * (i as f64 * 0.37 + j as f64 * 1.13)).sin();
            let b = Matrix12::from_fn(f);
            let a = b * b.transpose() + Matrix12::identity() * 1e-3;
            let l = cholesky12(&a).expect("positive definite");
            let reference = a.cholesky().expect("positive definite").unpack();
            assert!((l - reference).amax() <= 1e-12 * reference.amax(), "seed {seed}");
            let w = Matrix12x6::from_fn(|i, j| f(j, i + 3));
            let y = forward_substitute(&l, &w);
            assert!((l * y - w).amax() <= 1e-10 * w.amax(), "seed {seed}");
            let g = Vector12::from_fn(|i, _| f(i, 7));
            let x = back_substitute_transposed(&l, &forward_substitute(&l, &g));
            assert!((a * x - g).amax() <= 1e-8 * g.amax() * a.amax(), "seed {seed}");
        }
        let mut singular = Matrix12::identity();
        singular[(5, 5)] = -1.0;
        assert!(cholesky12(&singular).is_none());
    }

    #[test]
    fn factored_normal_equations_match_dense() {
        let mut config = SceneConfig::preset_a();
        config.space_samples = 30;
        let sim = simulate(&config);
        let indices: Vec<usize> = (0..sim.session.samples.len())
            .filter(|&i| sim.session.samples[i].role != crate::types::SampleRole::Verification)
            .collect();
        let mut problem = Problem::from_session(&sim.session, &indices).unwrap();
        problem.set_sample_weight(1, 7.0);
        problem.set_bs_fixed(2, true);
        // a perturbed state, so residuals are far from zero and some exceed the Huber kink
        let perturb = |p: &Pose, i: usize| {
            let f = i as f64;
            let d = Vector6::new(0.01 * f.sin(), 0.02 * f.cos(), -0.01, 0.03 * (f * 0.7).sin(), -0.02, 0.01 * f.cos());
            so3::oplus(p, &d)
        };
        let state = State {
            world_from_bs: problem
                .bs_ids()
                .iter()
                .enumerate()
                .map(|(i, b)| perturb(&sim.scene.world_from_bs[b], i))
                .collect(),
            world_from_cf: indices
                .iter()
                .enumerate()
                .map(|(i, &s)| perturb(&sim.true_world_from_cf[s], i + 10))
                .collect(),
            twist: vec![Vector6::zeros(); indices.len()],
        };
        for loss in [RobustLoss::Squared, RobustLoss::Huber { scale_rad: 2e-3 }] {
            if let RobustLoss::Huber { scale_rad } = loss {
                let above = problem.residuals(&state).iter().filter(|r| r.abs() > scale_rad).count();
                assert!(above > 10, "the Huber case must reach the linear part ({above} residuals beyond the kink)");
            }
            let mut fast = NormalEquations::new(&problem);
            fast.linearize(&problem, &state, &loss);
            let reference = dense(&problem, &state, &loss);
            assert!((fast.cost - reference.cost).abs() <= 1e-12 * reference.cost);
            assert!(max_rel(&fast.u, &reference.u) < 1e-9, "U {}", max_rel(&fast.u, &reference.u));
            assert!(max_rel(&fast.v[1..], &reference.v[1..]) < 1e-9, "V {}", max_rel(&fast.v, &reference.v));
            assert!(max_rel(&fast.w, &reference.w) < 1e-9, "W {}", max_rel(&fast.w, &reference.w));
            let gmax = |g: &[Vector6<f64>]| g.iter().map(|x| x.amax()).fold(0.0, f64::max);
            for (x, y) in fast.g_bs.iter().zip(&reference.g_bs).chain(fast.g_cf.iter().zip(&reference.g_cf)) {
                assert!((x - y).amax() <= 1e-9 * gmax(&reference.g_bs).max(gmax(&reference.g_cf)));
            }
            // the fixed station and the gauge sample get nothing
            assert_eq!(fast.u[2], Matrix6::zeros());
            assert_eq!(fast.v[0], Matrix6::zeros());
        }
    }
}
