//! The MSCKF's parts against finite differences and exact cases: digest tests A3, A4, B2, B3, B4 (through C2), C2,
//! C3 and C4 (Shelley 2014).

mod common;

use common::{normal, normal3, random_rotation, rng};
use liefuse::camera::PinholeRadTan;
use liefuse::imu::{ImuNoise, ImuSample};
use liefuse::lie::so3;
use liefuse::msckf::chi2::{chi2_95, chi2_999};
use liefuse::msckf::imu_shape::{shaped_transition, Corrected, ImuShape};
use liefuse::msckf::measurement::{nullspace_project, pixel_jacobians, triangulate, TriangulationConfig};
use liefuse::msckf::propagation::{
    correct, process_noise, propagate, propagate_rates, FirstEstimate, ImuState, Matrix15,
};
use liefuse::nalgebra::{
    DMatrix, Dyn, Isometry3, Matrix2x3, Point3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3,
};

fn euroc() -> PinholeRadTan<f64> {
    PinholeRadTan {
        fx: 458.654,
        fy: 457.296,
        cx: 367.215,
        cy: 248.375,
        distortion: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05],
    }
}

fn g() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -9.81)
}

fn random_state(r: &mut rand_chacha::ChaCha8Rng) -> ImuState<f64> {
    ImuState {
        t_ns: 0,
        world_from_body: random_rotation(r),
        pos_world_m: normal3(r),
        vel_world_mps: normal3(r),
        gyro_bias_rps: normal3(r) * 0.05,
        accel_bias_mps2: normal3(r) * 0.2,
    }
}

/// The error between two IMU states, `[Log(R·R̂ᵀ), p − p̂, v − v̂, b_g − b̂_g, b_a − b̂_a]`.
fn difference(a: &ImuState<f64>, b: &ImuState<f64>) -> SMatrix<f64, 15, 1> {
    let mut d = SMatrix::<f64, 15, 1>::zeros();
    d.fixed_rows_mut::<3>(0).copy_from(&so3::log(&(a.world_from_body * b.world_from_body.inverse())));
    d.fixed_rows_mut::<3>(3).copy_from(&(a.pos_world_m - b.pos_world_m));
    d.fixed_rows_mut::<3>(6).copy_from(&(a.vel_world_mps - b.vel_world_mps));
    d.fixed_rows_mut::<3>(9).copy_from(&(a.gyro_bias_rps - b.gyro_bias_rps));
    d.fixed_rows_mut::<3>(12).copy_from(&(a.accel_bias_mps2 - b.accel_bias_mps2));
    d
}

/// The two readings of a 0.01 s step: random rates and specific force about gravity, the second close to the first.
fn step_readings(r: &mut rand_chacha::ChaCha8Rng) -> (ImuSample<f64>, ImuSample<f64>) {
    let a = ImuSample {
        t_ns: 0,
        gyr_body_rps: normal3(r) * 1.5,
        acc_body_mps2: normal3(r) * 3.0 + Vector3::new(0.0, 0.0, 9.81),
    };
    let b = ImuSample {
        t_ns: 10_000_000,
        gyr_body_rps: a.gyr_body_rps + normal3(r) * 0.1,
        acc_body_mps2: a.acc_body_mps2 + normal3(r) * 0.3,
    };
    (a, b)
}

#[test]
fn transition_matrix_matches_finite_differences_of_the_propagation() {
    // Digest B3: Φ of one 0.01 s step against central differences of the step, the error applied on the manifold.
    // Φ_pq, Φ_vq and the p/v rows are exact for the discrete step; Φ_q,bg and the rotation-induced bias terms are
    // the trapezoid's, within 2% at Δt = 0.01 s.
    let mut r = rng(61);
    for trial in 0..20 {
        let s = random_state(&mut r);
        let (a, b) = step_readings(&mut r);
        let (next, phi) = propagate(&s, &a, &b, &g());
        let eps = 1e-6;
        let mut fd = Matrix15::zeros();
        for k in 0..15 {
            let mut dx = SMatrix::<f64, 15, 1>::zeros();
            dx[k] = eps;
            let (mut sp, mut sm) = (s, s);
            correct(&mut sp, &dx);
            correct(&mut sm, &-dx);
            let (np, _) = propagate(&sp, &a, &b, &g());
            let (nm, _) = propagate(&sm, &a, &b, &g());
            let col = (difference(&np, &next) - difference(&nm, &next)) / (2.0 * eps);
            fd.set_column(k, &col);
        }
        // Blocks exact for the discrete step (to FD accuracy).
        for (r0, c0) in [(0, 0), (3, 0), (3, 3), (3, 6), (6, 0), (6, 6), (9, 9), (12, 12), (3, 12), (6, 12)] {
            let e = (phi.fixed_view::<3, 3>(r0, c0) - fd.fixed_view::<3, 3>(r0, c0)).amax();
            assert!(e < 1e-6 * (1.0 + fd.fixed_view::<3, 3>(r0, c0).amax()), "trial {trial}: block ({r0},{c0}) {e:e}");
        }
        // The gyro-bias column: the trapezoid against RK4, relative 2e-2 (digest tolerance).
        for r0 in [0, 3, 6] {
            let (an, nu) = (phi.fixed_view::<3, 3>(r0, 9), fd.fixed_view::<3, 3>(r0, 9));
            let rel = (an - nu).amax() / nu.amax().max(1e-12);
            assert!(rel < 2e-2, "trial {trial}: bias block ({r0},9) relative {rel:e}\n{an}\n{nu}");
            // The printed (wrong) sign of the rotation-induced velocity term would fail.
            if r0 == 6 {
                assert!(((-an) - nu).amax() / nu.amax() > 0.5);
            }
        }
        // Nothing else.
        for (r0, c0) in [(0, 3), (0, 6), (0, 12), (6, 3), (9, 0), (12, 0)] {
            assert!(phi.fixed_view::<3, 3>(r0, c0).amax() == 0.0 && fd.fixed_view::<3, 3>(r0, c0).amax() < 1e-7);
        }
    }
}

/// One step through a shape: the corrected rates at both ends, then the shared step.
fn shaped_step(
    s: &ImuState<f64>,
    shape: &ImuShape<f64>,
    a: &ImuSample<f64>,
    b: &ImuSample<f64>,
) -> (ImuState<f64>, (Corrected<f64>, Corrected<f64>)) {
    let inv = shape.inverses().unwrap();
    let (ra, rb) = (shape.correct(&inv, a, s), shape.correct(&inv, b, s));
    let dt = (b.t_ns - a.t_ns) as f64 * 1e-9;
    let next = propagate_rates(
        s,
        b.t_ns,
        dt,
        (&ra.gyr_body_rps, &ra.acc_body_mps2),
        (&rb.gyr_body_rps, &rb.acc_body_mps2),
        &g(),
    );
    (next, (ra, rb))
}

#[test]
fn shaped_transition_matches_finite_differences_of_the_propagation() {
    // Digest B3 with the IMU shape (App. B): [Φ | Γ] of one 0.01 s step against central differences of the step
    // in all 15 + 27 directions, for shapes drawn with Table 8.4's σ₀ (0.02, 0.001, 0.02). The blocks exact for the
    // discrete step to 1e-6; the bias and shape columns of θ, p, v are the trapezoid's, within 2e-2 relative (the
    // digest's tolerance); App. B's printed sign of the rotation-induced velocity terms would fail.
    let mut r = rng(71);
    let mut worst: f64 = 0.0;
    for trial in 0..20 {
        let s = random_state(&mut r);
        let mut shape = ImuShape::identity();
        let d: Vec<f64> = (0..27).map(|k| normal(&mut r) * if (9..18).contains(&k) { 0.001 } else { 0.02 }).collect();
        shape.add(&d);
        let (a, b) = step_readings(&mut r);
        let (next, (ra, rb)) = shaped_step(&s, &shape, &a, &b);
        let inv = shape.inverses().unwrap();
        let at = FirstEstimate::of(&s);
        let (phi, gamma) = shaped_transition(&at, &next, &shape, &inv, (&ra, &rb), 0.01, &g());
        let eps = 1e-6;
        let mut fd = SMatrix::<f64, 15, 42>::zeros();
        for k in 0..42 {
            let (mut sp, mut sm, mut hp, mut hm) = (s, s, shape, shape);
            if k < 15 {
                let mut dx = SMatrix::<f64, 15, 1>::zeros();
                dx[k] = eps;
                correct(&mut sp, &dx);
                correct(&mut sm, &-dx);
            } else {
                let mut dx = [0.0; 27];
                dx[k - 15] = eps;
                hp.add(&dx);
                dx[k - 15] = -eps;
                hm.add(&dx);
            }
            let (np, _) = shaped_step(&sp, &hp, &a, &b);
            let (nm, _) = shaped_step(&sm, &hm, &a, &b);
            fd.set_column(k, &((difference(&np, &next) - difference(&nm, &next)) / (2.0 * eps)));
        }
        let mut an = SMatrix::<f64, 15, 42>::zeros();
        an.fixed_view_mut::<15, 15>(0, 0).copy_from(&phi);
        an.fixed_view_mut::<15, 27>(0, 15).copy_from(&gamma);
        for (r0, c0) in [(0, 0), (3, 0), (3, 3), (3, 6), (6, 0), (6, 6), (9, 9), (12, 12)] {
            let e = (an.fixed_view::<3, 3>(r0, c0) - fd.fixed_view::<3, 3>(r0, c0)).amax();
            assert!(e < 1e-6 * (1.0 + fd.fixed_view::<3, 3>(r0, c0).amax()), "trial {trial}: block ({r0},{c0}) {e:e}");
        }
        for r0 in [0, 3, 6] {
            for c0 in (9..42).step_by(3) {
                let (x, y) = (an.fixed_view::<3, 3>(r0, c0), fd.fixed_view::<3, 3>(r0, c0));
                let rel = (x - y).amax() / y.amax().max(1e-12);
                worst = worst.max(rel);
                assert!(rel < 2e-2, "trial {trial}: block ({r0},{c0}) relative {rel:e}\n{x}\n{y}");
                // The rotation-induced part of the velocity rows enters with the corrected sign: flipping it fails
                // wherever it is not negligible against the direct part.
                if r0 == 6 && (c0 == 9 || (24..33).contains(&c0)) {
                    let q = an.fixed_view::<3, 3>(0, c0);
                    let f = liefuse::lie::so3::hat(&(next.world_from_body * rb.acc_body_mps2));
                    let flipped = x + f * q * 0.01;
                    assert!((flipped - y).amax() / y.amax() > 0.5, "trial {trial}: ({r0},{c0})");
                }
            }
        }
        // The biases and the shape do not move with the step.
        assert!(fd.fixed_view::<6, 27>(9, 15).amax() < 1e-9 && gamma.fixed_view::<6, 27>(9, 0).amax() == 0.0);
    }
    println!("largest relative error of the trapezoid's bias and shape blocks: {worst:.2e}");
    // With the ideal shape the bias columns are those of the unshaped transition.
    let mut r = rng(72);
    let s = random_state(&mut r);
    let a = ImuSample { t_ns: 0, gyr_body_rps: normal3(&mut r), acc_body_mps2: normal3(&mut r) * 9.0 };
    let b = ImuSample { t_ns: 2_500_000, gyr_body_rps: normal3(&mut r), acc_body_mps2: normal3(&mut r) * 9.0 };
    let ideal = ImuShape::identity();
    let (next, (ra, rb)) = shaped_step(&s, &ideal, &a, &b);
    let (next0, phi0) = propagate(&s, &a, &b, &g());
    assert!(difference(&next, &next0).amax() < 1e-15);
    let inv = ideal.inverses().unwrap();
    let (phi, _) = shaped_transition(&FirstEstimate::of(&s), &next, &ideal, &inv, (&ra, &rb), 0.0025, &g());
    assert!((phi - phi0).amax() < 1e-15, "{}", (phi - phi0).amax());
}

#[test]
fn rk4_reproduces_the_exponential_for_constant_rate() {
    // Digest A3: constant ω, Δt = 0.01 s, ‖ω‖ ≤ 5 rad/s: the RK4 relative rotation equals Exp(ωΔt) to the
    // truncation of RK4 on dq/dt = ½q⊗ω, whose leading term is the missing x⁵/5! of e^x with x = θ/2 (an angle
    // error of 2·(θ/2)⁵/120: 1.6e-10 at 5 rad/s; the digest's inferred 1e-10 holds up to 4.5 rad/s).
    let mut r = rng(62);
    for _ in 0..100 {
        let w = normal3(&mut r).normalize() * (5.0 * rand::RngExt::random::<f64>(&mut r));
        let s = ImuState { gyro_bias_rps: Vector3::zeros(), ..random_state(&mut r) };
        let a = ImuSample { t_ns: 0, gyr_body_rps: w, acc_body_mps2: Vector3::new(0.0, 0.0, 9.81) };
        let b = ImuSample { t_ns: 10_000_000, ..a };
        let (next, _) = propagate(&s, &a, &b, &g());
        let expected = s.world_from_body * so3::exp(&(w * 0.01));
        let e = so3::log(&(next.world_from_body * expected.inverse())).norm();
        let half = w.norm() * 0.01 / 2.0;
        let bound = 2.0 * half.powi(5) / 120.0;
        assert!(e <= 1.02 * bound + 1e-15, "‖ω‖ = {}: {e:e} vs {bound:e}", w.norm());
        if w.norm() <= 4.5 {
            assert!(e < 1e-10);
        }
        assert!((next.world_from_body.norm() - 1.0).abs() < 1e-15);
    }
}

#[test]
fn a_level_device_at_rest_stays_put() {
    // Digest A4: specific force +g along body z, no rotation: velocity and position unchanged after 10 s.
    let mut s = ImuState {
        t_ns: 0,
        world_from_body: UnitQuaternion::identity(),
        pos_world_m: Vector3::new(1.0, 2.0, 3.0),
        vel_world_mps: Vector3::zeros(),
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    };
    for k in 0..4000 {
        let a = ImuSample {
            t_ns: k * 2_500_000,
            gyr_body_rps: Vector3::zeros(),
            acc_body_mps2: Vector3::new(0.0, 0.0, 9.81),
        };
        let b = ImuSample { t_ns: (k + 1) * 2_500_000, ..a };
        s = propagate(&s, &a, &b, &g()).0;
    }
    assert!(s.vel_world_mps.norm() < 1e-9 && (s.pos_world_m - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-9);
}

#[test]
fn process_noise_is_symmetric_positive_definite_and_scales_with_time() {
    let mut r = rng(63);
    let s = random_state(&mut r);
    let a = ImuSample { t_ns: 0, gyr_body_rps: normal3(&mut r), acc_body_mps2: normal3(&mut r) };
    let b = ImuSample { t_ns: 2_500_000, ..a };
    let (_, phi) = propagate(&s, &a, &b, &g());
    let n = ImuNoise {
        gyro_noise_density: 1.6968e-4,
        accel_noise_density: 2.0e-3,
        gyro_random_walk: 1.9393e-5,
        accel_random_walk: 3.0e-3,
    };
    let q = process_noise(&phi, &n, 0.0025);
    assert!((q - q.transpose()).amax() == 0.0);
    let eig = q.symmetric_eigenvalues();
    assert!(eig.iter().all(|&e| e >= -1e-30), "{eig}");
    // The velocity variance of one step is ≈ σ_a²·Δt.
    assert!((q[(6, 6)] / (2.0e-3f64.powi(2) * 0.0025) - 1.0).abs() < 1e-3);
}

#[test]
fn pixel_jacobians_match_finite_differences() {
    // Digest B1/B2 in this parametrisation: all five blocks against central differences, with distortion.
    let cam = euroc();
    let mut r = rng(64);
    let mut checked = 0;
    for _ in 0..200 {
        let body = Isometry3::from_parts(Translation3::from(normal3(&mut r)), random_rotation(&mut r));
        let extr = Isometry3::from_parts(
            Translation3::from(normal3(&mut r) * 0.05),
            so3::exp(&(normal3(&mut r) * 0.2)) * random_rotation(&mut r),
        );
        // A point 2–6 m in front of the camera, inside the image.
        let world_from_cam = body * extr;
        let p_c = Vector3::new(normal3(&mut r).x * 0.4, normal3(&mut r).y * 0.3, 1.0)
            * (2.0 + 4.0 * rand::RngExt::random::<f64>(&mut r));
        let p_f = (world_from_cam * Point3::from(p_c)).coords;
        let Some(j) = pixel_jacobians(&cam, &body, &extr, &p_f) else { continue };
        let z =
            |b: &Isometry3<f64>, e: &Isometry3<f64>, f: &Vector3<f64>| pixel_jacobians(&cam, b, e, f).unwrap().uv_px;
        let eps = 1e-6;
        let fd = |f: &dyn Fn(&Vector3<f64>) -> Vector2<f64>| {
            let mut m = Matrix2x3::zeros();
            for k in 0..3 {
                let mut d = Vector3::zeros();
                d[k] = eps;
                m.set_column(k, &((f(&d) - f(&-d)) / (2.0 * eps)));
            }
            m
        };
        let rot = |b: &Isometry3<f64>, d: &Vector3<f64>| Isometry3::from_parts(b.translation, so3::exp(d) * b.rotation);
        let tr = |b: &Isometry3<f64>, d: &Vector3<f64>| {
            Isometry3::from_parts(Translation3::from(b.translation.vector + d), b.rotation)
        };
        let cases = [
            (j.d_theta, fd(&|d| z(&rot(&body, d), &extr, &p_f))),
            (j.d_pos, fd(&|d| z(&tr(&body, d), &extr, &p_f))),
            (j.d_rot_extrinsic, fd(&|d| z(&body, &rot(&extr, d), &p_f))),
            (j.d_pos_extrinsic, fd(&|d| z(&body, &tr(&extr, d), &p_f))),
            (j.d_feature, fd(&|d| z(&body, &extr, &(p_f + d)))),
        ];
        for (k, (an, nu)) in cases.iter().enumerate() {
            let rel = (an - nu).amax() / nu.amax();
            assert!(rel < 1e-6, "block {k}: relative {rel:e}\n{an}\n{nu}");
        }
        checked += 1;
    }
    assert!(checked > 150);
}

/// Cameras on an arc looking at the origin region, and a point.
fn scene(r: &mut rand_chacha::ChaCha8Rng, n: usize) -> (Vec<Isometry3<f64>>, Vector3<f64>) {
    let p_f = normal3(r) * 0.5 + Vector3::new(0.0, 0.0, 0.0);
    let cams = (0..n)
        .map(|i| {
            let center = Vector3::new(
                -0.6 + 1.2 * i as f64 / (n - 1) as f64,
                0.1 * normal3(r).y,
                -(3.0 + 10.0 * rand::RngExt::random::<f64>(r)),
            );
            // Look towards +z with small random rotations (camera z forward).
            let rot = so3::exp(&(normal3(r) * 0.05));
            Isometry3::from_parts(Translation3::from(center), rot)
        })
        .collect();
    (cams, p_f)
}

#[test]
fn triangulation_recovers_exact_points_and_fits_noisy_ones() {
    // Digest C2: noise-free, n ≥ 3 poses, points 3–13 m away: < 1e-6 m. With 1 px noise the reprojection RMS is
    // about 1 px.
    let cam = euroc();
    let mut r = rng(65);
    let cfg = TriangulationConfig::default();
    let mut rms_sum = 0.0;
    let mut count = 0;
    for trial in 0..200 {
        let n = 3 + trial % 8;
        let (cams, p_f) = scene(&mut r, n);
        let uvs: Vec<Vector2<f64>> =
            cams.iter().map(|c| cam.project(&c.inverse_transform_point(&Point3::from(p_f)).coords).unwrap()).collect();
        let p = triangulate(&cam, &cams, &uvs, &cfg).expect("noise-free point");
        assert!((p - p_f).norm() < 1e-6, "trial {trial}: error {:e}", (p - p_f).norm());
        let noisy: Vec<Vector2<f64>> =
            uvs.iter().map(|uv| uv + Vector2::new(common::normal(&mut r), common::normal(&mut r))).collect();
        if let Some(p) = triangulate(&cam, &cams, &noisy, &cfg) {
            let sq: f64 = cams
                .iter()
                .zip(&noisy)
                .map(|(c, uv)| {
                    (cam.project(&c.inverse_transform_point(&Point3::from(p)).coords).unwrap() - uv).norm_squared()
                })
                .sum();
            rms_sum += (sq / (2 * n) as f64).sqrt();
            count += 1;
        }
    }
    let rms = rms_sum / count as f64;
    println!("noisy triangulations: {count} of 200, mean reprojection RMS {rms:.3} px");
    assert!(count > 180 && rms > 0.4 && rms < 1.1);
    // One camera, or pixels that no single point explains (opposite corners alternately), are rejected.
    let (cams, _) = scene(&mut r, 4);
    let uv: Vec<Vector2<f64>> =
        (0..4).map(|i| if i % 2 == 0 { Vector2::new(20.0, 20.0) } else { Vector2::new(730.0, 460.0) }).collect();
    assert!(triangulate(&cam, &cams[..1], &uv[..1], &cfg).is_none());
    assert!(triangulate(&cam, &cams, &uv, &cfg).is_none());
}

#[test]
fn nullspace_projection_removes_the_feature() {
    // Digest C3: A·H_f = 0, AᵀA = I (the transformation is orthogonal), 2n − 3 rows remain.
    let mut r = rng(66);
    for n in [2usize, 3, 7, 11] {
        let rows = 2 * n;
        let h_f0 = DMatrix::from_fn(rows, 3, |_, _| common::normal(&mut r));
        // (Columns 2 and 7 zero, as the clones a track does not see: they stay zero.)
        let h_x0 = DMatrix::from_fn(rows, 10, |_, j| if j == 2 || j == 7 { 0.0 } else { common::normal(&mut r) });
        let r0: Vec<f64> = (0..rows).map(|_| common::normal(&mut r)).collect();
        let (mut h_f, mut h_x, mut res) = (h_f0.clone(), h_x0.clone(), r0.clone());
        let ok = {
            let mut vf = h_f.view_mut((0, 0), (rows, 3));
            let mut vx = h_x.view_mut((0, 0), (rows, 10));
            let mut vf: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vf.as_view_mut();
            let mut vx: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vx.as_view_mut();
            nullspace_project(&mut vf, &mut vx, &mut res)
        };
        assert!(ok, "n = {n}");
        for i in 3..rows {
            for j in 0..3 {
                assert!(h_f[(i, j)].abs() < 1e-12);
            }
        }
        // The full transformation Q is orthogonal: norms are kept, and the reduced rows are A·H_x with A = Q[3..].
        let before: f64 = r0.iter().map(|x| x * x).sum();
        let after: f64 = res.iter().map(|x| x * x).sum();
        assert!((before - after).abs() < 1e-10 * before);
        assert!((h_x0.norm() - h_x.norm()).abs() < 1e-10 * h_x0.norm());
        // A is the left null space of H_f: recover A from H_x0 and the reduced rows with least squares would be
        // heavy; instead check A·H_f0 = 0 by projecting H_f0 itself as an extra H_x column.
        let mut h_f1 = h_f0.clone();
        let mut cols = h_f0.clone();
        let mut dummy = vec![0.0; rows];
        {
            let mut vf = h_f1.view_mut((0, 0), (rows, 3));
            let mut vx = cols.view_mut((0, 0), (rows, 3));
            let mut vf: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vf.as_view_mut();
            let mut vx: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vx.as_view_mut();
            assert!(nullspace_project(&mut vf, &mut vx, &mut dummy));
        }
        assert!(cols.rows(3, rows - 3).amax() < 1e-12, "A·H_f ≠ 0");
        assert!(h_x.column(2).amax() == 0.0 && h_x.column(7).amax() == 0.0);
        // Each column is transformed alone: H_f0 projected beside H_x0 is H_f0 projected alone.
        let (mut h_f2, mut both, mut dummy) = (h_f0.clone(), DMatrix::zeros(rows, 13), vec![0.0; rows]);
        both.columns_mut(0, 10).copy_from(&h_x0);
        both.columns_mut(10, 3).copy_from(&h_f0);
        {
            let mut vf = h_f2.view_mut((0, 0), (rows, 3));
            let mut vx = both.view_mut((0, 0), (rows, 13));
            let mut vf: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vf.as_view_mut();
            let mut vx: liefuse::nalgebra::MatrixViewMut<'_, f64, Dyn, Dyn> = vx.as_view_mut();
            assert!(nullspace_project(&mut vf, &mut vx, &mut dummy));
        }
        assert!((both.columns(10, 3) - &cols).amax() < 1e-12 && (both.columns(0, 10) - &h_x).amax() < 1e-12);
    }
}

#[test]
fn chi_square_quantiles_are_the_95_percent_points() {
    // Digest C4 table (scipy), dof = 2n − 3.
    for (dof, x) in [
        (3, 7.815),
        (5, 11.070),
        (7, 14.067),
        (9, 16.919),
        (11, 19.675),
        (13, 22.362),
        (19, 30.144),
        (29, 42.557),
        (57, 75.624),
    ] {
        assert!((chi2_95::<f64>(dof) - x).abs() < 1e-3, "dof {dof}");
    }
    // Beyond the table, Wilson–Hilferty (scipy: 147.673530, 233.994269).
    assert!((chi2_95::<f64>(121) / 147.673530 - 1.0).abs() < 1e-4);
    assert!((chi2_95::<f64>(200) / 233.994269 - 1.0).abs() < 1e-4);
    assert_eq!(chi2_95::<f64>(0), 0.0);
}

#[test]
fn chi_square_999_quantiles_leave_one_in_a_thousand() {
    // The zero-velocity gate's table, checked against the closed-form survival function of even degrees of
    // freedom, P(X > x) = e^{-x/2} Σ_{j<k/2} (x/2)^j / j!, and the normal quantile for one (Φ⁻¹(0.9995)²).
    for dof in [2usize, 4, 6] {
        let x = chi2_999::<f64>(dof) / 2.0;
        let (mut term, mut sum) = (1.0, 0.0);
        for j in 0..dof / 2 {
            if j > 0 {
                term *= x / j as f64;
            }
            sum += term;
        }
        assert!(((-x).exp() * sum / 1e-3 - 1.0).abs() < 1e-7, "dof {dof}");
    }
    assert!((chi2_999::<f64>(1) - 3.290_526_731_491_9_f64.powi(2)).abs() < 1e-6);
    assert!(chi2_999::<f64>(3) > chi2_999::<f64>(2) && chi2_999::<f64>(5) > chi2_999::<f64>(4));
    assert_eq!(chi2_999::<f64>(0), 0.0);
    assert_eq!(chi2_999::<f64>(7), 0.0);
}
