//! Wahba's problem and its analytic covariance: spec tests 5–8 of the Kang 2018 digest.

mod common;

use common::*;
use liefuse::attitude::wahba::{self, DirectionObservation, WahbaError};
use liefuse::lie::so3;
use liefuse::nalgebra::{Matrix3, Vector3};

const SIGMA1: f64 = 0.01;
const SIGMA2: f64 = 0.0158;
const PHI: f64 = 2.4;

/// The thesis axes: r₁ = (0, 1, 0) (negative gravity), r₂ = (0, cos φ, sin φ) (Eq. (4.3.57)).
fn thesis_references() -> [Vector3<f64>; 2] {
    [Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, PHI.cos(), PHI.sin())]
}

fn observations(body: [Vector3<f64>; 2]) -> [DirectionObservation<f64>; 2] {
    let r = thesis_references();
    [
        DirectionObservation { body: body[0], world: r[0], variance: SIGMA1 * SIGMA1 },
        DirectionObservation { body: body[1], world: r[1], variance: SIGMA2 * SIGMA2 },
    ]
}

#[test]
fn noise_free_directions_give_the_exact_rotation_with_det_one_for_any_weights() {
    let mut r = rng(21);
    let refs = thesis_references();
    for _ in 0..500 {
        let truth = random_rotation(&mut r);
        let body = [truth.inverse() * refs[0], truth.inverse() * refs[1]];
        let mut obs = observations(body);
        let q = wahba::solve(&obs).unwrap();
        assert!(angle_between(&q, &truth) < 1e-12);
        assert!((q.to_rotation_matrix().into_inner().determinant() - 1.0).abs() < 1e-12);
        // Normalised weights w_i = σ_tot²/σ_i² give the same solution.
        let tot = 1.0 / (1.0 / obs[0].variance + 1.0 / obs[1].variance);
        for o in obs.iter_mut() {
            o.variance /= tot;
        }
        assert!(angle_between(&wahba::solve(&obs).unwrap(), &truth) < 1e-12);
    }
}

#[test]
fn parallel_directions_are_rejected() {
    let obs = [
        DirectionObservation { body: Vector3::z(), world: Vector3::z(), variance: 1.0 },
        DirectionObservation { body: Vector3::z(), world: Vector3::z(), variance: 2.0 },
    ];
    assert_eq!(wahba::solve(&obs), Err(WahbaError::Degenerate));
    assert_eq!(wahba::covariance_world(&obs), Err(WahbaError::Degenerate));
    let mut bad = obs;
    bad[1].world = Vector3::x();
    bad[1].variance = f64::NAN;
    assert_eq!(wahba::solve(&bad), Err(WahbaError::InvalidVariance));
}

#[test]
fn lemma_4_2_covariance_matches_the_thesis_closed_form_and_values() {
    // Spec test 6: W₁₁ = 7.13992e-5, W₂₂ = 6.66333e-4, W₂₃ = −1.09169e-4, W₃₃ = 1.0e-4 (thesis simulation).
    let refs = thesis_references();
    let w = wahba::covariance_world(&observations(refs)).unwrap();
    let (s1, s2, s, c) = (SIGMA1 * SIGMA1, SIGMA2 * SIGMA2, PHI.sin(), PHI.cos());
    let closed =
        Matrix3::new(s1 * s2 / (s1 + s2), 0.0, 0.0, 0.0, (s2 + s1 * c * c) / (s * s), s1 * c / s, 0.0, s1 * c / s, s1);
    assert!((w - closed).abs().max() < 1e-15);
    assert!((w[(0, 0)] - 7.13992e-5).abs() < 1e-10);
    assert!((w[(1, 1)] - 6.66333e-4).abs() < 1e-9);
    assert!((w[(1, 2)] - -1.09169e-4).abs() < 1e-9);
    assert!((w[(2, 2)] - 1.0e-4).abs() < 1e-12);
}

#[test]
fn left_invariant_covariance_equals_rt_w_r() {
    // Spec test 8, Lemma 4.2: Prop. 4.1's covariance equals Řᵀ·W·Ř.
    let mut r = rng(22);
    let refs = thesis_references();
    for _ in 0..100 {
        let truth = random_rotation(&mut r);
        let obs = observations([truth.inverse() * refs[0], truth.inverse() * refs[1]]);
        let w = wahba::covariance_world(&obs).unwrap();
        let rot = truth.to_rotation_matrix().into_inner();
        let left = wahba::covariance_body(&obs).unwrap();
        assert!((left - rot.transpose() * w * rot).abs().max() < 1e-15);
    }
}

#[test]
fn monte_carlo_covariance_of_the_solution_matches_w() {
    // Spec test 7: ≥ 20,000 random attitudes, Gaussian noise on each vector then normalised; the sample covariance
    // of Log(Y·Řᵀ) is within 3% of W (Frobenius) and its mean below 1e-3 rad per axis.
    let mut r = rng(23);
    let refs = thesis_references();
    let n = 20_000;
    let w = wahba::covariance_world(&observations(refs)).unwrap();
    let mut mean = Vector3::zeros();
    let mut second = Matrix3::zeros();
    for _ in 0..n {
        let truth = random_rotation(&mut r);
        let v1 = (truth.inverse() * refs[0] + normal3(&mut r) * SIGMA1).normalize();
        let v2 = (truth.inverse() * refs[1] + normal3(&mut r) * SIGMA2).normalize();
        let y = wahba::solve(&observations([v1, v2])).unwrap();
        let e = so3::log(&(y * truth.inverse()));
        mean += e;
        second += e * e.transpose();
    }
    mean /= n as f64;
    let cov = second / n as f64 - mean * mean.transpose();
    let rel = (cov - w).norm() / w.norm();
    assert!(rel < 0.03, "relative Frobenius difference {rel}");
    assert!(mean.abs().max() < 1e-3, "mean {mean}");
}

#[test]
fn closed_form_two_vector_solution_equals_the_svd_solution() {
    let mut r = rng(24);
    for i in 0..5000 {
        let truth = random_rotation(&mut r);
        let r1 = normal3(&mut r).normalize();
        let r2 = normal3(&mut r).normalize();
        let noise = if i % 2 == 0 { 0.05 } else { 0.5 };
        let v1 = (truth.inverse() * r1 + normal3(&mut r) * noise).normalize();
        let v2 = (truth.inverse() * r2 + normal3(&mut r) * noise).normalize();
        let var = [1e-4 * (1.0 + normal(&mut r).abs()), 1e-4 * (1.0 + 10.0 * normal(&mut r).abs())];
        let obs = [
            DirectionObservation { body: v1, world: r1, variance: var[0] },
            DirectionObservation { body: v2, world: r2, variance: var[1] },
        ];
        if v1.cross(&v2).norm() < 1e-3 || r1.cross(&r2).norm() < 1e-3 {
            continue;
        }
        let svd = wahba::solve(&obs).unwrap();
        let closed = wahba::solve_two(&obs[0], &obs[1]).unwrap();
        // Optimality: the gradient Σ w_i (R·v_i) × r_i vanishes at the minimiser.
        let grad = |q: &liefuse::nalgebra::UnitQuaternion<f64>| {
            obs.iter().map(|o| (q * o.body).cross(&o.world) / o.variance).sum::<Vector3<f64>>().norm()
                / (1.0 / var[0] + 1.0 / var[1])
        };
        assert!(grad(&closed) < 1e-13, "seed 24 case {i}: gradient {:e} at the closed form", grad(&closed));
        assert!(
            angle_between(&svd, &closed) < 1e-7,
            "seed 24 case {i}: {} (svd gradient {:e})",
            angle_between(&svd, &closed),
            grad(&svd)
        );
    }
    let parallel = DirectionObservation { body: Vector3::z(), world: Vector3::z(), variance: 1.0 };
    assert_eq!(wahba::solve_two(&parallel, &parallel), Err(WahbaError::Degenerate));
}
