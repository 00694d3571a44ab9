//! # lhgeo-geometry
//!
//! Layer: pure numerics. Depends on nalgebra and serde only; never on web
//! APIs, I/O or threads, so the same code runs natively (CLI, tests,
//! benchmarks) and in the wasm web worker.
//!
//! ## Frames (all right-handed, metres, radians)
//! * **world**: the room frame after alignment (origin sample at 0, x-axis
//!   sample on +X, floor samples at z = 0), or the raw solver frame before it.
//! * **bs**: a base station; origin at the rotor centre, +X optical axis
//!   (forward), +Y left, +Z up.
//! * **cf**: the Crazyflie / Lighthouse deck; +X forward, +Y left, +Z up, the
//!   four sensors in the plane z = 0 centred on the origin.
//!
//! Transforms are named `a_from_b`: `p_in_a = a_from_b * p_in_b`.
//! `world_from_bs` has the base station's axes as the columns of its rotation
//! and the base station's position as its translation — exactly what the
//! Crazyflie stores as `rotation_matrix` (rows of R) and `origin`.

pub mod calibration;
pub mod checkpoint;
pub mod describe;
pub mod initial;
pub mod ippe;
pub mod model;
pub mod motion;
pub mod ordered;
pub mod sim;
pub mod single;
pub mod types;

pub use types::*;

// Estimation pipeline (geom-solver): `estimate` is the entry point
// (validate → `initial` → `refine` → `align` → `diagnostics`); `problem`
// holds the parameter layout and gauge, `residual` the angle-domain sweep
// residual with analytic Jacobians, `so3` the pose manifold, `motion` the
// moving-sample model (pose + constant twist at each packet's own time).
pub mod align;
pub mod diagnostics;
pub mod estimate;
// One solve recorded step by step for the page's teaching mode.
pub mod lesson;
pub mod problem;
pub mod refine;
pub mod residual;
pub mod so3;
pub mod suggest;
// Whether a result can be flown with (the CLI's exit status, the page's verdict).
pub mod usable;

pub use estimate::{estimate, EstimateError, EstimateOptions, Estimator, Progress, Solution, Stage};
