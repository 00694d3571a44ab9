//! The Schur-complement normal equations against a dense assembly: the
//! covariance from `refine::covariance` (S⁻¹ and the back-substituted
//! blocks) equals the dense inverse of JᵀJ built from the per-sensor
//! Jacobians, gauge sample removed.

use lhgeo_geometry::problem::{Problem, ProblemSample, State};
use lhgeo_geometry::refine::covariance;
use lhgeo_geometry::residual::{sensor_residual, RobustLoss};
use lhgeo_geometry::sim::{simulate, SceneConfig};
use lhgeo_geometry::{BsId, SampleRole};
use nalgebra::DMatrix;

#[test]
fn schur_covariance_equals_dense_inverse() {
    let mut c = SceneConfig::preset_a();
    c.space_samples = 12;
    c.verification_samples = 0;
    let sim = simulate(&c);
    let raw_bs = sim.true_raw_from_bs();
    let raw_cf = sim.true_raw_from_cf();
    let idx: Vec<usize> =
        (0..sim.session.samples.len()).filter(|&i| sim.session.samples[i].role != SampleRole::Verification).collect();
    let samples: Vec<ProblemSample> = idx
        .iter()
        .map(|&i| ProblemSample {
            session_index: i,
            observations: sim.session.samples[i].angles.iter().map(|(b, v)| (*b, *v)).collect(),
            times: Vec::new(),
            sweep_offsets: Vec::new(),
        })
        .collect();
    let ids: Vec<BsId> = raw_bs.keys().copied().collect();
    let mut p = Problem::new(sim.session.deck, &ids, &samples).unwrap();
    p.set_sample_weight(2, 7.0); // whitening must enter both paths the same way
    let state = State::new(ids.iter().map(|b| raw_bs[b]).collect(), idx.iter().map(|&i| raw_cf[i]).collect());
    let all: Vec<usize> = (0..idx.len()).collect();
    let cov = covariance(&p, &state, &RobustLoss::Squared, &all).unwrap();

    // dense JᵀJ over [bs blocks…, cf blocks of samples 1…]
    let nb = ids.len();
    let ns = idx.len();
    let n = 6 * (nb + ns - 1);
    let mut h = DMatrix::<f64>::zeros(n, n);
    for (j, s) in samples.iter().enumerate() {
        let w = p.sample_weight(j);
        for (b, v) in &s.observations {
            let bi = ids.iter().position(|x| x == b).unwrap();
            for k in 0..4 {
                let r = sensor_residual(
                    &state.world_from_bs[bi],
                    &state.world_from_cf[j],
                    &sim.session.deck.sensors[k],
                    &v.0[k],
                );
                let mut jrow = DMatrix::<f64>::zeros(2, n);
                jrow.view_mut((0, 6 * bi), (2, 6)).copy_from(&r.d_r_d_bs);
                if j > 0 {
                    jrow.view_mut((0, 6 * (nb + j - 1)), (2, 6)).copy_from(&r.d_r_d_cf);
                }
                h += jrow.transpose() * &jrow * w;
            }
        }
    }
    let dense = h.cholesky().unwrap().inverse();
    // map the Schur covariance's blocks onto the dense layout
    let block_of = |dense_block: usize| -> usize {
        if dense_block < nb {
            cov.bs_block[dense_block].unwrap()
        } else {
            cov.cf_block[dense_block - nb + 1].unwrap()
        }
    };
    let mut max_rel = 0.0f64;
    for a in 0..(nb + ns - 1) {
        for b in 0..(nb + ns - 1) {
            let d = dense.view((6 * a, 6 * b), (6, 6));
            let s = cov.matrix.view((6 * block_of(a), 6 * block_of(b)), (6, 6));
            let scale = dense.view((6 * a, 6 * a), (6, 6)).amax().max(dense.view((6 * b, 6 * b), (6, 6)).amax());
            max_rel = max_rel.max((d - s).amax() / scale);
        }
    }
    assert!(max_rel < 1e-6, "max relative difference {max_rel}");
    assert!(cov.cf_block[0].is_none(), "the gauge sample has no covariance");
}
