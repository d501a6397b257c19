//! SO(3): exp/log, hat/vee, adjoint and the Jacobians, with property tests and finite-difference checks.

mod common;

use common::*;
use liefuse::lie::so3;
use liefuse::nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use std::f64::consts::PI;

fn config() -> ProptestConfig {
    ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0003), ..ProptestConfig::with_cases(512) }
}

#[test]
fn exp_log_round_trip_over_the_angle_range() {
    // Spec test 1: θ ∈ [1e-9, π − 1e-6].
    let mut r = rng(1);
    for i in 0..2000 {
        let angle =
            if i % 2 == 0 { 1e-9 * 10f64.powf(9.0 * (i as f64) / 2000.0) } else { (PI - 1e-6) * (i as f64) / 2000.0 };
        let phi = rotation_vector_with_angle(&mut r, angle.max(1e-9));
        let back = so3::log(&so3::exp(&phi));
        assert!((back - phi).norm() < 1e-12 * phi.norm().max(1.0), "seed 1 i {i}: {phi} -> {back}");
    }
}

#[test]
fn log_at_a_half_turn_satisfies_the_antipodal_formula() {
    // Spec test 1: at tr R = −1, ‖r‖ = π and I + (2/π²)[r]² = R.
    let mut r = rng(2);
    for _ in 0..100 {
        let axis = normal3(&mut r).normalize();
        let q = so3::exp(&(axis * PI));
        let phi = so3::log(&q);
        assert!((phi.norm() - PI).abs() < 1e-12);
        let k = so3::hat(&phi);
        let m = Matrix3::identity() + k * k * (2.0 / (PI * PI));
        assert!((m - q.to_rotation_matrix().into_inner()).abs().max() < 1e-12);
    }
}

#[test]
fn exp_matches_the_rodrigues_matrix_of_the_thesis() {
    // Kang 2018 Eq. (2.2.4): exp([r]) = I + sin‖r‖/‖r‖ [r] + (1 − cos‖r‖)/‖r‖² [r]².
    for phi in rotation_test_points(3).into_iter().skip(1) {
        let t = phi.norm();
        let k = so3::hat(&phi);
        let rod = Matrix3::identity() + k * (t.sin() / t) + k * k * ((1.0 - t.cos()) / (t * t));
        assert!((rod - so3::exp(&phi).to_rotation_matrix().into_inner()).abs().max() < 1e-12);
    }
}

#[test]
fn hat_and_vee_are_inverse_and_hat_is_the_cross_product() {
    let mut r = rng(4);
    for _ in 0..100 {
        let a = normal3(&mut r);
        let b = normal3(&mut r);
        assert_eq!(so3::vee(&so3::hat(&a)), a);
        assert!((so3::hat(&a) * b - a.cross(&b)).norm() < 1e-14);
    }
}

#[test]
fn left_jacobian_is_first_order_and_the_right_multiplied_form_is_not() {
    // Spec test 3: ‖exp([a+δ]) − exp([Q(a)δ])exp([a])‖ = O(‖δ‖²); the right-multiplied version fails.
    let mut r = rng(5);
    for _ in 0..50 {
        let angle = 0.3 + 2.5 * normal(&mut r).abs().min(1.0);
        let a = rotation_vector_with_angle(&mut r, angle);
        let delta = normal3(&mut r) * 1e-6;
        let lhs = so3::exp(&(a + delta)).to_rotation_matrix().into_inner();
        let left = (so3::exp(&(so3::left_jacobian(&a) * delta)) * so3::exp(&a)).to_rotation_matrix().into_inner();
        let wrong = (so3::exp(&a) * so3::exp(&(so3::left_jacobian(&a) * delta))).to_rotation_matrix().into_inner();
        assert!((lhs - left).norm() < 1e-11, "left Jacobian error {}", (lhs - left).norm());
        assert!((lhs - wrong).norm() > 1e-8, "the right-multiplied form should not match");
    }
}

#[test]
fn jacobians_match_finite_differences_on_the_manifold() {
    for (i, a) in rotation_test_points(6).iter().enumerate() {
        let ctx = format!("seed 6 point {i} |a| = {:e}", a.norm());
        let exp_a_inv = so3::exp(a).inverse();
        let exp_a = so3::exp(a);
        // J_l: Log(Exp(a + δ)·Exp(a)⁻¹) ≈ J_l(a)·δ.
        assert_jacobian(
            &so3::left_jacobian(a),
            |d| so3::log(&(so3::exp(&(a + d)) * exp_a_inv)),
            &Vector3::zeros(),
            1e-7,
            &ctx,
        );
        // J_r: Log(Exp(a)⁻¹·Exp(a + δ)) ≈ J_r(a)·δ.
        assert_jacobian(
            &so3::right_jacobian(a),
            |d| so3::log(&(exp_a_inv * so3::exp(&(a + d)))),
            &Vector3::zeros(),
            1e-7,
            &ctx,
        );
        if a.norm() < PI - 1e-4 {
            // J_l⁻¹: Log(Exp(δ)·Exp(a)) ≈ a + J_l⁻¹(a)·δ;  J_r⁻¹: Log(Exp(a)·Exp(δ)) ≈ a + J_r⁻¹(a)·δ.
            assert_jacobian(
                &so3::left_jacobian_inv(a),
                |d| so3::log(&(so3::exp(d) * exp_a)) - a,
                &Vector3::zeros(),
                1e-6,
                &ctx,
            );
            assert_jacobian(
                &so3::right_jacobian_inv(a),
                |d| so3::log(&(exp_a * so3::exp(d))) - a,
                &Vector3::zeros(),
                1e-6,
                &ctx,
            );
        }
        assert!((so3::left_jacobian(a) * so3::left_jacobian_inv(a) - Matrix3::identity()).abs().max() < 1e-9, "{ctx}");
        // Adjoint: d/dδ Log(R·Exp(δ)·Rᵀ) = Ad_R.
        let ad = so3::adjoint(&exp_a);
        assert_jacobian(&ad, |d| so3::log(&(exp_a * so3::exp(d) * exp_a_inv)), &Vector3::zeros(), 1e-7, &ctx);
    }
}

#[test]
fn jacobian_identities() {
    for a in rotation_test_points(7) {
        let jl = so3::left_jacobian(&a);
        let jr = so3::right_jacobian(&a);
        let r = so3::exp(&a).to_rotation_matrix().into_inner();
        assert!((jl - jr.transpose()).abs().max() < 1e-13, "J_l = J_rᵀ");
        assert!((jl - r * jr).abs().max() < 1e-12, "J_l = R·J_r");
        assert!((jl * a - a).norm() < 1e-12, "J_l(a)·a = a");
    }
}

#[test]
fn rotation_between_unit_maps_from_onto_to() {
    let mut r = rng(8);
    for i in 0..200 {
        let from = normal3(&mut r).normalize();
        let to = match i {
            0 => from,
            1 => -from,
            _ => normal3(&mut r).normalize(),
        };
        let q = so3::exp(&so3::rotation_between_unit(&from, &to));
        assert!((q * from - to).norm() < 1e-12, "i {i}");
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn exp_of_log_is_identity_on_the_group(w in -1.0f64..1.0, x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0) {
        prop_assume!(w * w + x * x + y * y + z * z > 1e-6);
        let q = liefuse::nalgebra::UnitQuaternion::new_normalize(liefuse::nalgebra::Quaternion::new(w, x, y, z));
        let back = so3::exp(&so3::log(&q));
        prop_assert!(back.angle_to(&q) < 1e-12);
        prop_assert!(so3::log(&q).norm() <= PI + 1e-12);
    }

    #[test]
    fn composition_inverse_and_adjoint(ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0,
                                       bx in -3.0f64..3.0, by in -3.0f64..3.0, bz in -3.0f64..3.0) {
        let a = so3::exp(&Vector3::new(ax, ay, az));
        let b = Vector3::new(bx, by, bz);
        // R·R⁻¹ = I
        prop_assert!(so3::log(&(a * a.inverse())).norm() < 1e-14);
        // R·Exp(b)·R⁻¹ = Exp(Ad_R·b)
        let lhs = a * so3::exp(&b) * a.inverse();
        let rhs = so3::exp(&(so3::adjoint(&a) * b));
        prop_assert!(lhs.angle_to(&rhs) < 1e-12);
        // Ad is a homomorphism: Ad(R·S) = Ad(R)·Ad(S)
        let s = so3::exp(&b);
        prop_assert!((so3::adjoint(&(a * s)) - so3::adjoint(&a) * so3::adjoint(&s)).abs().max() < 1e-12);
    }
}

#[test]
fn series_branches_agree_with_the_closed_forms_across_their_thresholds() {
    // exp and log switch to Taylor series below Real::series_angle (0.2 rad in f64, 0.5 in f32).
    let mut r = rng(9);
    for i in 0..4000 {
        let angle = 1e-6 + (i as f64) * 1e-3 / 4.0;
        let axis = normal3(&mut r).normalize();
        let phi = axis * angle;
        let q = so3::exp(&phi);
        let (w, k) = ((angle / 2.0).cos(), (angle / 2.0).sin() / angle);
        let expected = liefuse::nalgebra::Quaternion::new(w, phi.x * k, phi.y * k, phi.z * k);
        assert!((q.into_inner() - expected).norm() < 5e-16, "f64 exp at {angle}");
        let back = so3::log(&q);
        assert!((back - phi).norm() < 8e-16 * angle.max(1.0), "f64 log at {angle}: {}", (back - phi).norm());
        let phi32 = phi.cast::<f32>();
        let q32 = so3::exp(&phi32);
        assert!((q32.into_inner().cast::<f64>() - expected).norm() < 2e-7, "f32 exp at {angle}");
        let back32 = so3::log(&q32);
        assert!((back32.cast::<f64>() - phi).norm() < 3e-7 * angle.max(1.0), "f32 log at {angle}");
    }
}
