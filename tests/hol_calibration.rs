//! \[Hol08\] Ch. 5–6 calibration theory: the acceptance tests of the digest's §9 that need no filter, numbered as
//! there (`t01_…` is test 1). Monte-Carlo scenarios are the thesis's (Sec. 5.1.2 and 5.2.2), with fixed seeds.

mod common;

use common::{normal, normal3, random_rotation, rng};
use liefuse::calib::hol::quaternion::{self as hq, Quat};
use liefuse::calib::hol::{
    camera_imu_rotation_static, hand_eye, imu_to_imu, rotation_axzb, rotation_from_vectors, Gls, HolError,
    ImuPairSample, PoseNoise, QuaternionPair, VectorPair,
};
use liefuse::lie::so3;
use liefuse::nalgebra::{
    DMatrix, Isometry3, Matrix3, Matrix4, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector4,
};

fn rand_quat(r: &mut rand_chacha::ChaCha8Rng) -> Quat<f64> {
    Vector4::new(normal(r), normal(r), normal(r), normal(r))
}

/// Sample covariance of a set of vectors.
fn sample_cov<const D: usize>(xs: &[SVector<f64, D>]) -> SMatrix<f64, D, D> {
    let n = xs.len() as f64;
    let mean = xs.iter().fold(SVector::<f64, D>::zeros(), |m, x| m + x) / n;
    xs.iter().fold(SMatrix::zeros(), |c, x| c + (x - mean) * (x - mean).transpose()) / (n - 1.0)
}

#[test]
fn t01_product_is_a2_and_equals_the_left_and_right_matrices() {
    let mut r = rng(1);
    for _ in 0..100 {
        let (p, q) = (rand_quat(&mut r), rand_quat(&mut r));
        let pv = Vector3::new(p[1], p[2], p[3]);
        let qv = Vector3::new(q[1], q[2], q[3]);
        let s = p[0] * q[0] - pv.dot(&qv);
        let v = q * 0.0 + hq::pure(&(qv * p[0] + pv * q[0] + pv.cross(&qv)));
        let a2 = Vector4::new(s, v[1], v[2], v[3]);
        assert!((hq::mul(&p, &q) - a2).amax() < 1e-14);
        assert!((hq::left(&p) * q - a2).amax() < 1e-14);
        assert!((hq::right(&q) * p - a2).amax() < 1e-14);
    }
}

#[test]
fn t02_left_right_matrix_identities() {
    let mut r = rng(2);
    for _ in 0..100 {
        let (a, b) = (rand_quat(&mut r), rand_quat(&mut r));
        assert!((hq::left(&hq::conj(&a)) - hq::left(&a).transpose()).amax() < 1e-15);
        assert!((hq::right(&hq::conj(&a)) - hq::right(&a).transpose()).amax() < 1e-15);
        assert!((hq::left(&a) * hq::right(&b) - hq::right(&b) * hq::left(&a)).amax() < 1e-13);
        let v = hq::pure(&normal3(&mut r));
        assert!((hq::left(&v) + hq::left(&v).transpose()).amax() < 1e-15);
        assert!((hq::right(&v) + hq::right(&v).transpose()).amax() < 1e-15);
    }
}

#[test]
fn t03_norm_conjugate_and_inverse() {
    let mut r = rng(3);
    for _ in 0..100 {
        let (p, q) = (rand_quat(&mut r), rand_quat(&mut r));
        assert!((hq::mul(&p, &q).norm() - p.norm() * q.norm()).abs() < 1e-13);
        assert!((hq::conj(&hq::mul(&p, &q)) - hq::mul(&hq::conj(&q), &hq::conj(&p))).amax() < 1e-13);
        let inv = hq::conj(&q) / q.norm_squared();
        assert!((hq::mul(&q, &inv) - Vector4::new(1.0, 0.0, 0.0, 0.0)).amax() < 1e-14);
    }
}

#[test]
fn t04_exp_has_no_half_and_log_inverts_it() {
    let v = Vector3::new(0.3f64, -0.2, 0.5);
    let n = v.norm();
    let e = hq::exp(&v);
    assert!((e - Vector4::new(n.cos(), v.x / n * n.sin(), v.y / n * n.sin(), v.z / n * n.sin())).amax() < 1e-15);
    assert_eq!(hq::exp(&Vector3::zeros()), Vector4::new(1.0, 0.0, 0.0, 0.0));
    let e = Vector3::new(0.1, -0.4, 0.25);
    assert!((hq::log(&hq::exp(&(e * 0.5))) * 2.0 - e).amax() < 1e-15);
    let mut r = rng(4);
    for _ in 0..100 {
        let e = normal3(&mut r).normalize() * (3.0 * normal(&mut r).abs().min(1.0));
        assert!((hq::log(&hq::exp(&(e * 0.5))) * 2.0 - e).amax() < 1e-12, "{e}");
    }
}

#[test]
fn t05_rotation_matrix_b1_rotates_and_is_rodrigues() {
    let mut r = rng(5);
    for _ in 0..100 {
        let axis = normal3(&mut r).normalize();
        let alpha = 3.0 * normal(&mut r);
        let q = Vector4::new((alpha / 2.0).cos(), 0.0, 0.0, 0.0) + hq::pure(&(axis * (alpha / 2.0).sin()));
        let x = normal3(&mut r);
        let rotated = hq::vector_part(&hq::mul(&hq::mul(&q, &hq::pure(&x)), &hq::conj(&q)));
        let rm = hq::rotation_matrix(&q);
        assert!((rm * x - rotated).amax() < 1e-13);
        let s = so3::hat(&axis);
        let rodrigues = Matrix3::identity() + s * alpha.sin() + s * s * (1.0 - alpha.cos());
        assert!((rm - rodrigues).amax() < 1e-14);
    }
}

#[test]
fn t06_euler_angles_b2() {
    let q = Vector4::new(0.949555f64, -0.257859, 0.058857, -0.168491);
    let (psi, theta, phi): (f64, f64, f64) = hq::euler_zyx(&(q / q.norm()));
    assert!((psi - 0.3).abs() < 1e-5 && (theta + 0.2).abs() < 1e-5 && (phi - 0.5).abs() < 1e-5, "{psi} {theta} {phi}");
    // The product R^x_φ R^y_θ R^z_ψ with the passive elementary matrices equals (B.1) of that quaternion.
    let (cp, sp, ct, st, cf, sf) =
        (0.3f64.cos(), 0.3f64.sin(), (-0.2f64).cos(), (-0.2f64).sin(), 0.5f64.cos(), 0.5f64.sin());
    let rz = Matrix3::new(cp, sp, 0.0, -sp, cp, 0.0, 0.0, 0.0, 1.0);
    let ry = Matrix3::new(ct, 0.0, -st, 0.0, 1.0, 0.0, st, 0.0, ct);
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cf, sf, 0.0, -sf, cf);
    assert!((rx * ry * rz - hq::rotation_matrix(&(q / q.norm()))).amax() < 1e-5);
    let yaw = 0.7f64;
    let (psi, theta, phi) = hq::euler_zyx(&Vector4::new((yaw / 2.0).cos(), 0.0, 0.0, -(yaw / 2.0).sin()));
    assert!((psi - yaw).abs() < 1e-15 && theta.abs() < 1e-15 && phi.abs() < 1e-15);
    let (psi, _, _): (f64, f64, f64) = hq::euler_zyx(&hq::exp(&(Vector3::z() * 0.15)));
    assert!((psi + 0.3).abs() < 1e-15);
}

#[test]
fn t07_cross_product_matrix() {
    let mut r = rng(7);
    for _ in 0..100 {
        let (a, b) = (normal3(&mut r), normal3(&mut r));
        assert!((so3::hat(&a) * b - a.cross(&b)).amax() < 1e-15);
    }
}

#[test]
fn t08_and_t40_delta_quaternion_moments_5_32_with_the_eighth() {
    let sigma = 0.05f64;
    let mut r = rng(8);
    let draws: Vec<Vector4<f64>> = (0..100_000).map(|_| hq::exp(&(normal3(&mut r) * sigma * 0.5))).collect();
    let cov = sample_cov(&draws);
    let theory = hq::delta_quaternion_covariance(&(Matrix3::identity() * sigma * sigma));
    assert!((theory[(0, 0)] - 6.0 * sigma.powi(4) / 64.0).abs() < 1e-20);
    assert!(((cov[(0, 0)] - theory[(0, 0)]) / theory[(0, 0)]).abs() < 0.05, "{} vs {}", cov[(0, 0)], theory[(0, 0)]);
    for k in 1..4 {
        assert!(((cov[(k, k)] - theory[(k, k)]) / theory[(k, k)]).abs() < 0.02);
    }
    // (5.32a) E δq0 ≈ 1 − E‖θ‖²/8: the printed "1 − E‖θ‖²" is eight times too far from 1.
    let mean0 = draws.iter().map(|q| q[0]).sum::<f64>() / draws.len() as f64;
    let predicted = 1.0 - 3.0 * sigma * sigma / 8.0;
    assert!(((1.0 - mean0) - (1.0 - predicted)).abs() < 0.03 * (1.0 - predicted), "{mean0}");
}

#[test]
fn t25_generalised_least_squares() {
    let mut r = rng(25);
    let x_true = SVector::<f64, 4>::new(0.5, -1.0, 2.0, 0.25);
    let hs: Vec<SMatrix<f64, 3, 4>> = (0..20).map(|_| SMatrix::from_fn(|_, _| normal(&mut r))).collect();
    let covs: Vec<Matrix3<f64>> = (0..20)
        .map(|_| {
            let l = Matrix3::from_fn(
                |i, j| if i >= j { normal(&mut r) * 0.3 + if i == j { 1.0 } else { 0.0 } } else { 0.0 },
            );
            l * l.transpose()
        })
        .collect();
    let mut exact = Gls::<f64, 4>::new();
    for (h, c) in hs.iter().zip(&covs) {
        exact.add_block(h, &(h * x_true), c).unwrap();
    }
    assert!((exact.solve().unwrap().x - x_true).amax() < 1e-12);
    // Monte Carlo with Cov e_t = σ² Σ_t.
    let sigma2: f64 = 0.04;
    let (mut xs, mut v_unbiased, mut v_ml) = (Vec::new(), 0.0, 0.0);
    let mut unit_cov = SMatrix::<f64, 4, 4>::zeros();
    for _ in 0..4000 {
        let mut g = Gls::<f64, 4>::new();
        for (h, c) in hs.iter().zip(&covs) {
            let l = c.cholesky().unwrap().l();
            let e = l * normal3(&mut r) * sigma2.sqrt();
            g.add_block(h, &(h * x_true + e), c).unwrap();
        }
        let s = g.solve().unwrap();
        xs.push(s.x);
        v_unbiased += s.sigma2;
        v_ml += s.cost / s.rows as f64;
        unit_cov = s.unit_covariance;
    }
    let mc = sample_cov(&xs);
    let theory = unit_cov * sigma2;
    for k in 0..4 {
        assert!(
            ((mc[(k, k)] - theory[(k, k)]) / theory[(k, k)]).abs() < 0.08,
            "{k}: {} vs {}",
            mc[(k, k)],
            theory[(k, k)]
        );
    }
    let (v_unbiased, v_ml) = (v_unbiased / 4000.0, v_ml / 4000.0);
    assert!((v_unbiased - sigma2).abs() < 0.02 * sigma2, "{v_unbiased}");
    // V/n_e is low by (n_e − n_x)/n_e = 56/60.
    assert!((v_ml - sigma2 * 56.0 / 60.0).abs() < 0.02 * sigma2, "{v_ml}");
    // Rank-deficient rows are refused.
    let mut flat = Gls::<f64, 2>::new();
    for k in 0..5 {
        flat.add_row(&SVector::<f64, 2>::new(1.0, 2.0), k as f64);
    }
    assert_eq!(flat.solve().unwrap_err(), HolError::Unobservable);
}

/// The thesis's Theorem 5.2 scenario: q^{ab} = 2^{−½}(1, 1, 0, 0), v^b = ±e_i.
fn horn_scenario(noise: Option<(&mut rand_chacha::ChaCha8Rng, f64)>) -> Vec<VectorPair<f64>> {
    let q = Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt();
    let rm = hq::rotation_matrix(&q);
    let mut noise = noise;
    let mut out = Vec::new();
    for s in [1.0, -1.0] {
        for k in 0..3 {
            let v_b0 = Vector3::from_fn(|i, _| if i == k { s } else { 0.0 });
            let (mut v_a, mut v_b) = (rm * v_b0, v_b0);
            let mut cov = Matrix3::zeros();
            if let Some((r, sigma)) = noise.as_mut() {
                v_a += normal3(r) * *sigma;
                v_b += normal3(r) * *sigma;
                cov = Matrix3::identity() * *sigma * *sigma;
            }
            out.push(VectorPair { v_a, v_b, cov_a: cov, cov_b: cov });
        }
    }
    out
}

#[test]
fn t26_horn_noise_free_recovers_the_rotation_with_eigenvalues_6_and_minus_2() {
    let est = rotation_from_vectors(&horn_scenario(None)).unwrap();
    let q = Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt();
    assert!((est.q_ab - q).amax() < 1e-14, "{}", est.q_ab);
    assert!((est.eigenvalues - Vector4::new(6.0, -2.0, -2.0, -2.0)).amax() < 1e-13, "{}", est.eigenvalues);
    assert!(est.cost < 1e-28);
    // Parallel vectors do not determine it.
    let mut par = horn_scenario(None);
    for p in &mut par {
        p.v_b = Vector3::x();
        p.v_a = Vector3::x();
    }
    assert_eq!(rotation_from_vectors(&par).unwrap_err(), HolError::Unobservable);
}

#[test]
fn t27_horn_jacobians_5_17_agree_with_finite_differences_and_the_kronecker_form() {
    let mut r = rng(27);
    let mut pairs = horn_scenario(Some((&mut r, 0.05)));
    for p in pairs.iter_mut() {
        p.cov_a = Matrix3::identity();
        p.cov_b = Matrix3::identity();
    }
    let est = rotation_from_vectors(&pairs).unwrap();
    let h = 1e-6;
    for t in 0..pairs.len() {
        let (ja, jb) = est.jacobians(&pairs[t]);
        for (which, j) in [(0, ja), (1, jb)] {
            for k in 0..3 {
                let shifted = |d: f64| {
                    let mut p = pairs.clone();
                    if which == 0 {
                        p[t].v_a[k] += d;
                    } else {
                        p[t].v_b[k] += d;
                    }
                    rotation_from_vectors(&p).unwrap().q_ab
                };
                let fd = (shifted(h) - shifted(-h)) / (2.0 * h);
                assert!((fd - j.column(k)).amax() < 1e-6, "pair {t} side {which} axis {k}: {fd} vs {}", j.column(k));
            }
        }
        // The thesis's form: −[q̂ᵀ ⊗ (λ1 I − A)†][I4 ⊗ (v^b)_R][D_v v_L], D_v v_L = [e⁰_R; …; e³_R][0; I3].
        let lambda = est.eigenvalues[0];
        let a =
            pairs.iter().fold(Matrix4::zeros(), |m, p| m - hq::left(&hq::pure(&p.v_a)) * hq::right(&hq::pure(&p.v_b)));
        // (λ1 I − A)† from the eigen-decomposition of λ1 I − A itself (its null eigenvalue left out).
        let m = Matrix4::identity() * lambda - a;
        let eig = m.symmetric_eigen();
        let pinv = (0..4).filter(|&i| eig.eigenvalues[i].abs() > 1e-9).fold(Matrix4::zeros(), |p, i| {
            let x = eig.eigenvectors.column(i);
            p + x * x.transpose() / eig.eigenvalues[i]
        });
        let kron = |x: &DMatrix<f64>, y: &DMatrix<f64>| x.kronecker(y);
        let q_t = DMatrix::from_row_slice(1, 4, est.q_ab.as_slice());
        let first = kron(&q_t, &DMatrix::from_column_slice(4, 4, pinv.as_slice()));
        let vb_r = hq::right(&hq::pure(&pairs[t].v_b));
        let second = kron(&DMatrix::identity(4, 4), &DMatrix::from_column_slice(4, 4, vb_r.as_slice()));
        let mut d_v_l = DMatrix::zeros(16, 3);
        for i in 0..4 {
            let e_i = Vector4::from_fn(|r, _| if r == i { 1.0 } else { 0.0 });
            let block = hq::right(&e_i).fixed_columns::<3>(1).into_owned();
            d_v_l.view_mut((4 * i, 0), (4, 3)).copy_from(&block);
        }
        let thesis = -(first * second * d_v_l);
        let ours = DMatrix::from_column_slice(4, 3, ja.as_slice());
        assert!((&thesis - &ours).amax() < 1e-12, "{thesis} {ours}");
    }
}

#[test]
fn t28_horn_monte_carlo_matches_the_thesis_covariance() {
    let mut r = rng(28);
    let sigma = 1e-2; // Σ = 1e-4 I3
    let (mut qs, mut mean_theory, mut mean_s2) = (Vec::new(), Matrix4::zeros(), 0.0);
    let m = 10_000;
    for _ in 0..m {
        let est = rotation_from_vectors(&horn_scenario(Some((&mut r, sigma)))).unwrap();
        qs.push(est.q_ab);
        mean_theory += est.covariance / m as f64;
        mean_s2 += est.sigma2 / m as f64;
    }
    let q = Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt();
    let mean = qs.iter().fold(Vector4::zeros(), |a, x| a + x) / m as f64;
    assert!((mean - q).amax() < 1e-4, "biased: {mean}");
    let mc = sample_cov(&qs) * 1e5;
    let q_th = Matrix4::new(0.625, -0.625, 0.0, 0.0, -0.625, 0.625, 0.0, 0.0, 0.0, 0.0, 1.25, 0.0, 0.0, 0.0, 0.0, 1.25);
    for (i, j) in [(0, 0), (1, 1), (0, 1), (2, 2), (3, 3)] {
        assert!(
            ((mc[(i, j)] - q_th[(i, j)]) / q_th[(i, j)]).abs() < 0.05,
            "MC ({i},{j}) {} vs {}",
            mc[(i, j)],
            q_th[(i, j)]
        );
        let th = mean_theory[(i, j)] * 1e5;
        assert!(((th - q_th[(i, j)]) / q_th[(i, j)]).abs() < 0.02, "(5.19) ({i},{j}) {th}");
    }
    assert!(mc[(2, 3)].abs() < 0.05 && mc[(0, 2)].abs() < 0.05);
    assert!((mean_s2 - sigma * sigma).abs() < 0.03 * sigma * sigma, "E σ̂² = {mean_s2}");
}

/// The thesis's Theorem 5.3 scenario: q^{ad} = 2^{−½}(1, 1, 0, 0), q^{bc} = 2^{−½}(0, 0, 1, 1), q^{ab}_t = ±e_i.
fn axzb_scenario(noise: Option<(&mut rand_chacha::ChaCha8Rng, f64)>) -> Vec<QuaternionPair<f64>> {
    let q_ad = Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt();
    let q_bc = Vector4::new(0.0, 0.0, 1.0, 1.0) / 2f64.sqrt();
    let mut noise = noise;
    let mut out = Vec::new();
    for s in [1.0, -1.0] {
        for k in 0..4 {
            let q_ab = Vector4::from_fn(|i, _| if i == k { s } else { 0.0 });
            let q_dc = hq::mul(&hq::mul(&hq::conj(&q_ad), &q_ab), &q_bc);
            let (mut a, mut b) = (q_ab, q_dc);
            let mut cov = Matrix3::identity() * 1e-4;
            if let Some((r, sigma)) = noise.as_mut() {
                a = hq::mul(&a, &hq::exp(&(normal3(r) * *sigma * 0.5)));
                b = hq::mul(&b, &hq::exp(&(normal3(r) * *sigma * 0.5)));
                cov = Matrix3::identity() * *sigma * *sigma;
            }
            out.push(QuaternionPair { q_ab: a, q_dc: b, cov_ab: cov, cov_dc: cov });
        }
    }
    out
}

fn same_rotation(a: &Quat<f64>, b: &Quat<f64>) -> f64 {
    (a - b).amax().min((a + b).amax())
}

#[test]
fn t29_axzb_noise_free_recovers_both_rotations_with_sigma1_8() {
    let mut pairs = axzb_scenario(None);
    let est = rotation_axzb(&mut pairs, None).unwrap();
    assert!((est.sigma1 - 8.0).abs() < 1e-13);
    assert!(same_rotation(&est.q_ad, &(Vector4::new(1.0, 1.0, 0.0, 0.0) / 2f64.sqrt())) < 1e-14);
    assert!(same_rotation(&est.q_bc, &(Vector4::new(0.0, 0.0, 1.0, 1.0) / 2f64.sqrt())) < 1e-14);
    assert!(est.cost < 1e-26);
}

#[test]
fn t30_axzb_monte_carlo_matches_5_33() {
    let mut r = rng(30);
    let sigma = 1e-2;
    let m = 10_000;
    let q_bc_true = Vector4::new(0.0, 0.0, 1.0, 1.0) / 2f64.sqrt();
    let (mut xs, mut mean_theory, mut mean_s2) = (Vec::new(), SMatrix::<f64, 8, 8>::zeros(), 0.0);
    for _ in 0..m {
        let mut pairs = axzb_scenario(Some((&mut r, sigma)));
        let est = rotation_axzb(&mut pairs, None).unwrap();
        // The joint sign is fixed by q̂^{ad}'s q0 ≥ 0; q̂^{bc} follows it.
        let flip = if est.q_bc.dot(&q_bc_true) < 0.0 { -1.0 } else { 1.0 };
        assert!(flip > 0.0, "the sign of q_bc follows q_ad's");
        let mut x = SVector::<f64, 8>::zeros();
        x.fixed_rows_mut::<4>(0).copy_from(&est.q_ad);
        x.fixed_rows_mut::<4>(4).copy_from(&est.q_bc);
        xs.push(x);
        mean_theory += est.covariance / m as f64;
        mean_s2 += est.sigma2 / m as f64;
    }
    let mc = sample_cov(&xs) * 1e5;
    let th = mean_theory * 1e5;
    // q^{ad}: 0.31 on the (q0, q1) pair with −0.31 between them, 0.62 on q2 and q3; q^{bc}: the same on (q2, q3)
    // and (q0, q1).
    let expect = [
        (0, 0, 0.3125),
        (1, 1, 0.3125),
        (0, 1, -0.3125),
        (2, 2, 0.625),
        (3, 3, 0.625),
        (4, 4, 0.625),
        (5, 5, 0.625),
        (6, 6, 0.3125),
        (7, 7, 0.3125),
        (6, 7, -0.3125),
    ];
    for (i, j, v) in expect {
        assert!(((mc[(i, j)] - v) / v).abs() < 0.06, "MC ({i},{j}) {} vs {v}", mc[(i, j)]);
        assert!(((th[(i, j)] - v) / v).abs() < 0.03, "(5.33) ({i},{j}) {} vs {v}", th[(i, j)]);
    }
    let cross = mc.fixed_view::<4, 4>(0, 4).amax();
    assert!(cross < 0.02, "q_ad and q_bc are uncorrelated: {cross}");
    assert!((mean_s2 - sigma * sigma).abs() < 0.03 * sigma * sigma, "E σ̂² = {mean_s2}");
}

#[test]
fn t31_and_t38_axzb_jacobians_5_30_with_sigma1_i8_agree_with_finite_differences() {
    let mut r = rng(31);
    let base = axzb_scenario(Some((&mut r, 0.05)));
    let mut pairs = base.clone();
    let est = rotation_axzb(&mut pairs, None).unwrap();
    let solve = |p: &[QuaternionPair<f64>]| {
        let mut p = p.to_vec();
        let e = rotation_axzb(&mut p, None).unwrap();
        let mut x = SVector::<f64, 8>::zeros();
        x.fixed_rows_mut::<4>(0).copy_from(&e.q_ad);
        x.fixed_rows_mut::<4>(4).copy_from(&e.q_bc);
        x
    };
    let h = 1e-6;
    for t in 0..pairs.len() {
        let (j_ab, j_dc) = est.jacobians(&pairs[t]);
        for (which, j) in [(0, j_ab), (1, j_dc)] {
            for k in 0..4 {
                let shifted = |d: f64| {
                    let mut p = pairs.clone();
                    if which == 0 {
                        p[t].q_ab[k] += d;
                    } else {
                        p[t].q_dc[k] += d;
                    }
                    // No renormalisation inside the derivative: the theorem's A is linear in the quaternions.
                    solve_unnormalised(&p)
                };
                let fd = (shifted(h) - shifted(-h)) / (2.0 * h);
                assert!((fd - j.column(k)).amax() < 1e-7, "pair {t} side {which} entry {k}: {fd} vs {}", j.column(k));
            }
        }
    }
    let _ = solve(&base);
}

/// Theorem 5.3's singular vectors of A for given (not renormalised) quaternions: the map the Jacobians differentiate.
fn solve_unnormalised(p: &[QuaternionPair<f64>]) -> SVector<f64, 8> {
    let a = p.iter().fold(Matrix4::zeros(), |m, x| m + hq::left(&x.q_ab).transpose() * hq::right(&x.q_dc));
    let svd = a.svd(true, true);
    let k = (0..4).max_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j])).unwrap();
    let mut v: Vector4<f64> = svd.v_t.unwrap().row(k).transpose();
    let mut u: Vector4<f64> = svd.u.unwrap().column(k).into_owned();
    if v[0] < 0.0 {
        v = -v;
        u = -u;
    }
    let mut x = SVector::<f64, 8>::zeros();
    x.fixed_rows_mut::<4>(0).copy_from(&v);
    x.fixed_rows_mut::<4>(4).copy_from(&u);
    x
}

/// A rotation vector drawn from N(0, σ²I), as a unit quaternion (right perturbation).
fn perturb(q: &UnitQuaternion<f64>, r: &mut rand_chacha::ChaCha8Rng, sigma: f64) -> UnitQuaternion<f64> {
    q * so3::exp(&(normal3(r) * sigma))
}

#[test]
fn t33_algorithm_6_1_covers_the_truth_in_its_99_percent_interval() {
    // True camera-from-IMU rotation from φ^cb = (−0.23, 0.80, 0.33)°; the crate's imu_from_cam is its inverse.
    let phi = Vector3::new(-0.23f64, 0.80, 0.33).map(f64::to_radians);
    let cam_from_imu = so3::exp(&phi);
    let acc_sigma = 0.13;
    let mut r = rng(33);
    let (mut inside, runs) = (0, 2000);
    let chi2_99_3dof = 11.345;
    for _ in 0..runs {
        let poses: Vec<UnitQuaternion<f64>> = (0..12).map(|_| random_rotation(&mut r)).collect();
        let g_e = Vector3::new(0.0, 0.0, -9.81);
        let acc: Vec<Vector3<f64>> = poses
            .iter()
            .map(|cam_from_target| -(cam_from_imu.inverse() * (cam_from_target * g_e)) + normal3(&mut r) * acc_sigma)
            .collect();
        let est = camera_imu_rotation_static(
            &poses,
            &acc,
            9.81,
            &(Matrix3::identity() * acc_sigma * acc_sigma),
            &Matrix3::zeros(),
        )
        .unwrap();
        let err = so3::log(&(est.imu_from_cam.inverse() * cam_from_imu.inverse()));
        let nees = (err.transpose() * est.imu_from_cam_cov.try_inverse().unwrap() * err)[0];
        inside += usize::from(nees < chi2_99_3dof);
    }
    let coverage = inside as f64 / runs as f64;
    assert!((coverage - 0.99).abs() < 0.01, "coverage {coverage}");
}

/// Synthetic robot/tracker poses `A_t X = Y B_t` with noise.
fn hand_eye_data(
    r: &mut rand_chacha::ChaCha8Rng,
    x: &Isometry3<f64>,
    y: &Isometry3<f64>,
    n: usize,
    rot_sigma: f64,
    trans_sigma: f64,
) -> (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) {
    let mut a = Vec::new();
    let mut b = Vec::new();
    for _ in 0..n {
        let bi = Isometry3::from_parts(Translation3::from(normal3(r) * 0.5), random_rotation(r));
        let ai = y * bi * x.inverse();
        let noisy = |p: &Isometry3<f64>, r: &mut rand_chacha::ChaCha8Rng| {
            Isometry3::from_parts(
                Translation3::from(p.translation.vector + normal3(r) * trans_sigma),
                perturb(&p.rotation, r, rot_sigma),
            )
        };
        a.push(noisy(&ai, r));
        b.push(noisy(&bi, r));
    }
    (a, b)
}

#[test]
fn t35_and_t42_algorithm_6_3_recovers_q_re_and_q_tc_with_consistent_covariances() {
    let mut r = rng(35);
    let x = Isometry3::from_parts(Translation3::new(0.1, -0.05, 0.2), random_rotation(&mut r));
    let y = Isometry3::from_parts(Translation3::new(1.0, 0.5, -0.3), random_rotation(&mut r));
    // Noise-free: exact.
    let (a, b) = hand_eye_data(&mut r, &x, &y, 12, 0.0, 0.0);
    let est = hand_eye(&a, &b, None).unwrap();
    assert!(so3::log(&(est.x.rotation.inverse() * x.rotation)).norm() < 1e-12);
    assert!(so3::log(&(est.y.rotation.inverse() * y.rotation)).norm() < 1e-12);
    assert!((est.x.translation.vector - x.translation.vector).amax() < 1e-12);
    assert!((est.y.translation.vector - y.translation.vector).amax() < 1e-12);
    // The same through calib::axyb.
    let via_axyb = liefuse::calib::axyb::hand_eye_hol(&a, &b, None).unwrap();
    assert_eq!(via_axyb.x, est.x);
    // With noise: NEES of the rotations and translations over Monte-Carlo runs ≈ their dimensions.
    let (rot_sigma, trans_sigma) = (0.5f64.to_radians(), 0.002);
    let noise = PoseNoise {
        rotation_a: Matrix3::identity() * rot_sigma * rot_sigma,
        rotation_b: Matrix3::identity() * rot_sigma * rot_sigma,
        translation_a: Matrix3::identity() * trans_sigma * trans_sigma,
        translation_b: Matrix3::identity() * trans_sigma * trans_sigma,
    };
    let runs = 500;
    let (mut nees_rx, mut nees_ry, mut nees_p) = (0.0, 0.0, 0.0);
    for _ in 0..runs {
        let (a, b) = hand_eye_data(&mut r, &x, &y, 20, rot_sigma, trans_sigma);
        let est = hand_eye(&a, &b, Some(&noise)).unwrap();
        let ex = so3::log(&(est.x.rotation.inverse() * x.rotation));
        let ey = so3::log(&(est.y.rotation.inverse() * y.rotation));
        nees_rx += (ex.transpose() * est.x_rotation_cov.try_inverse().unwrap() * ex)[0] / runs as f64;
        nees_ry += (ey.transpose() * est.y_rotation_cov.try_inverse().unwrap() * ey)[0] / runs as f64;
        let mut ep = SVector::<f64, 6>::zeros();
        ep.fixed_rows_mut::<3>(0).copy_from(&(est.x.translation.vector - x.translation.vector));
        ep.fixed_rows_mut::<3>(3).copy_from(&(est.y.translation.vector - y.translation.vector));
        nees_p += (ep.transpose() * est.translation_cov.try_inverse().unwrap() * ep)[0] / runs as f64;
    }
    assert!((2.6..3.5).contains(&nees_rx) && (2.6..3.5).contains(&nees_ry), "rotation NEES {nees_rx} {nees_ry}");
    // (5.8) alone ignores the rotation errors (as the thesis does) and gave NEES 11.5 here; with the rotation noise
    // of A_t in the rows and the error of R̂_Y propagated, it is consistent (500 runs: χ²₆ mean 6 ± 0.15).
    assert!((5.2..7.0).contains(&nees_p), "translation NEES {nees_p}");
    assert!(matches!(hand_eye(&a[..2], &b[..2], None), Err(HolError::TooFewPairs { .. })));
}

#[test]
fn t36_and_t41_algorithm_6_4_rotation_by_5_2_and_lever_arm_by_5_1() {
    let mut r = rng(36);
    let b_from_t = random_rotation(&mut r);
    let lever_t = Vector3::new(0.12, -0.04, 0.30);
    let (dt, n) = (0.01, 400);
    let g_e = Vector3::new(0.0, 0.0, -9.81);
    let (gyr_sigma, acc_sigma) = (0.002, 0.02);
    // The reference t rotates with a smooth rate about all axes and translates along a smooth path.
    let omega = |t: f64| Vector3::new(1.5 * (1.1 * t).sin(), 1.2 * (0.7 * t + 1.0).cos(), 0.9 * (1.7 * t).sin());
    let mut world_from_t = UnitQuaternion::identity();
    let mut samples = Vec::new();
    for k in 0..n {
        let t = k as f64 * dt;
        let w = omega(t);
        let w_dot = (omega(t + 1e-5) - omega(t - 1e-5)) / 2e-5;
        let t_acc_world = Vector3::new((0.8 * t).sin(), (0.5 * t).cos(), 0.3 * (1.3 * t).sin());
        let f_t = world_from_t.inverse() * (t_acc_world - g_e);
        let s = so3::hat(&w);
        let f_b = b_from_t * (f_t + (so3::hat(&w_dot) + s * s) * lever_t);
        samples.push(ImuPairSample {
            t_s: t,
            gyr_b: b_from_t * w + normal3(&mut r) * gyr_sigma,
            acc_b: f_b + normal3(&mut r) * acc_sigma,
            gyr_t: w + normal3(&mut r) * gyr_sigma * 0.1,
            acc_t: f_t + normal3(&mut r) * acc_sigma * 0.1,
        });
        world_from_t *= so3::exp(&(w * dt));
    }
    let est = imu_to_imu(
        &samples,
        &(Matrix3::identity() * gyr_sigma * gyr_sigma),
        &(Matrix3::identity() * acc_sigma * acc_sigma),
    )
    .unwrap();
    let q_true = hq::from_unit(&b_from_t);
    assert!(same_rotation(&est.rotation.q_ab, &q_true) < 2e-3, "{} vs {q_true}", est.rotation.q_ab);
    let err = est.lever_arm.x - lever_t;
    let sd = est.lever_arm.unit_covariance.diagonal().map(f64::sqrt);
    assert!(err.iter().zip(sd.iter()).all(|(e, s)| e.abs() < 4.0 * s + 2e-3), "lever arm error {err}, σ {sd}");
    assert!(err.norm() < 0.01, "lever arm {} vs {lever_t}", est.lever_arm.x);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let mut pairs = horn_scenario(None);
    pairs[2].v_a.x = f64::NAN;
    assert_eq!(rotation_from_vectors(&pairs).unwrap_err(), HolError::NonFinite);
    assert!(matches!(rotation_from_vectors(&pairs[..1]), Err(HolError::TooFewPairs { .. })));
    let mut q = axzb_scenario(None);
    q[0].q_dc[1] = f64::INFINITY;
    assert_eq!(rotation_axzb(&mut q, None).unwrap_err(), HolError::NonFinite);
    let mut g = Gls::<f64, 3>::new();
    let err = g.add_block(&Matrix3::identity(), &Vector3::zeros(), &(-Matrix3::identity())).unwrap_err();
    assert_eq!(err, HolError::CovarianceNotPositive);
    let same_axis: Vec<Isometry3<f64>> = (0..5)
        .map(|k| Isometry3::from_parts(Translation3::new(k as f64, 0.0, 0.0), so3::exp(&(Vector3::z() * k as f64))))
        .collect();
    assert!(hand_eye(&same_axis, &same_axis, None).is_err());
}

#[test]
fn f32_matches_f64_on_the_same_poses() {
    let mut r = rng(99);
    let x = Isometry3::from_parts(Translation3::new(0.1, -0.05, 0.2), random_rotation(&mut r));
    let y = Isometry3::from_parts(Translation3::new(1.0, 0.5, -0.3), random_rotation(&mut r));
    let (a, b) = hand_eye_data(&mut r, &x, &y, 15, 0.2f64.to_radians(), 0.001);
    let e64 = hand_eye(&a, &b, None).unwrap();
    let a32: Vec<Isometry3<f32>> = a.iter().map(|p| p.cast()).collect();
    let b32: Vec<Isometry3<f32>> = b.iter().map(|p| p.cast()).collect();
    let e32 = hand_eye(&a32, &b32, None).unwrap();
    let d_rot = so3::log(&(e32.x.rotation.cast::<f64>().inverse() * e64.x.rotation)).norm();
    let d_p = (e32.y.translation.vector.cast::<f64>() - e64.y.translation.vector).amax();
    assert!(d_rot < 1e-4 && d_p < 1e-4, "{d_rot} {d_p}");
}
