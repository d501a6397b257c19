//! SE(3): exp/log, adjoint and Jacobians, with property tests and finite-difference checks.

mod common;

use common::*;
use liefuse::lie::{se3, so3};
use liefuse::nalgebra::{Isometry3, Matrix4, Matrix6, Vector3, Vector6};
use proptest::prelude::*;

fn join(w: &Vector3<f64>, v: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(w.x, w.y, w.z, v.x, v.y, v.z)
}

fn test_points(seed: u64) -> Vec<Vector6<f64>> {
    let mut r = rng(seed);
    let points: Vec<_> = rotation_test_points(seed).iter().map(|w| join(w, &(normal3(&mut r) * 2.0))).collect();
    assert!(points.len() >= 5);
    points
}

/// The matrix exponential of the 4×4 twist by its Taylor series (independent of the closed form).
fn exp_series(xi: &Vector6<f64>) -> Matrix4<f64> {
    let x = se3::hat(xi);
    let mut term = Matrix4::identity();
    let mut sum = Matrix4::identity();
    for k in 1..40 {
        term = term * x / (k as f64);
        sum += term;
    }
    sum
}

#[test]
fn exp_matches_the_matrix_exponential_and_log_inverts_it() {
    // Spec test 2 and Kang 2018 Eqs. (2.2.6)–(2.2.7).
    for (i, xi) in test_points(11).iter().enumerate() {
        let t = se3::exp(xi);
        let m = exp_series(xi);
        assert!((t.to_homogeneous() - m).abs().max() < 1e-10, "point {i}");
        if xi.fixed_rows::<3>(0).norm() < std::f64::consts::PI - 1e-4 {
            let back = se3::log(&t);
            assert!((back - xi).norm() < 1e-9 * xi.norm().max(1.0), "point {i}: {xi} -> {back}");
        }
    }
}

#[test]
fn g_times_g_inverse_is_identity() {
    // Spec test 2: G·G⁻¹ = I to 1e-12 (G is the SO(3) left Jacobian).
    for w in rotation_test_points(12) {
        if w.norm() < std::f64::consts::PI - 1e-4 {
            let e = so3::left_jacobian(&w) * so3::left_jacobian_inv(&w) - liefuse::nalgebra::Matrix3::identity();
            assert!(e.abs().max() < 1e-12);
        }
    }
}

#[test]
fn jacobians_match_finite_differences_on_the_manifold() {
    for (i, xi) in test_points(13).iter().enumerate() {
        let ctx = format!("seed 13 point {i}");
        let t = se3::exp(xi);
        let t_inv = t.inverse();
        assert_jacobian(
            &se3::left_jacobian(xi),
            |d| se3::log(&(se3::exp(&(xi + d)) * t_inv)),
            &Vector6::zeros(),
            1e-6,
            &ctx,
        );
        assert_jacobian(
            &se3::right_jacobian(xi),
            |d| se3::log(&(t_inv * se3::exp(&(xi + d)))),
            &Vector6::zeros(),
            1e-6,
            &ctx,
        );
        if xi.fixed_rows::<3>(0).norm() < std::f64::consts::PI - 1e-3 {
            assert_jacobian(
                &se3::left_jacobian_inv(xi),
                |d| se3::log(&(se3::exp(d) * t)) - xi,
                &Vector6::zeros(),
                1e-5,
                &ctx,
            );
            assert_jacobian(
                &se3::right_jacobian_inv(xi),
                |d| se3::log(&(t * se3::exp(d))) - xi,
                &Vector6::zeros(),
                1e-5,
                &ctx,
            );
            let e = se3::left_jacobian(xi) * se3::left_jacobian_inv(xi) - Matrix6::identity();
            assert!(e.abs().max() < 1e-9, "{ctx}");
        }
        assert_jacobian(&se3::adjoint(&t), |d| se3::log(&(t * se3::exp(d) * t_inv)), &Vector6::zeros(), 1e-6, &ctx);
    }
}

proptest! {
    #![proptest_config(ProptestConfig {
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0004),
        ..ProptestConfig::with_cases(512)
    })]

    #[test]
    fn group_axioms_and_adjoint(w in proptest::array::uniform3(-3.0f64..3.0), v in proptest::array::uniform3(-5.0f64..5.0),
                                w2 in proptest::array::uniform3(-3.0f64..3.0), v2 in proptest::array::uniform3(-5.0f64..5.0)) {
        let a = se3::exp(&join(&Vector3::from(w), &Vector3::from(v)));
        let xi = join(&Vector3::from(w2), &Vector3::from(v2));
        let b = se3::exp(&xi);
        let id = a * a.inverse();
        prop_assert!(se3::log(&id).norm() < 1e-12);
        let lhs: Isometry3<f64> = a * b * a.inverse();
        let rhs = se3::exp(&(se3::adjoint(&a) * xi));
        prop_assert!((lhs.to_homogeneous() - rhs.to_homogeneous()).abs().max() < 1e-9);
        prop_assert!((se3::adjoint(&(a * b)) - se3::adjoint(&a) * se3::adjoint(&b)).abs().max() < 1e-9);
        prop_assert!((se3::vee(&se3::hat(&xi)) - xi).norm() == 0.0);
    }
}
