//! AX = YB calibration (Kang 2018 Ch. 3): the reduced cost, its derivatives, the strictly descending step, the
//! sampler and stopping rules, noise-free exactness, input validation, and the global search against the local
//! one on the thesis's simulation (Sec. 3.5.1). Acceptance tests 19–26 of the digest.

mod common;

use common::{normal, normal3, rng};
use liefuse::calib::axyb::{self, AxybConfig, AxybError, Direction, Method, Problem, RigidityError, Side};
use liefuse::lie::so3;
use liefuse::nalgebra::{Isometry3, Matrix3, Matrix4, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use liefuse::ConfigError;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// A uniform rotation from the corrected Algorithm 2.
fn uniform(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    axyb::uniform_rotation(rng.random::<f64>(), rng.random::<f64>(), rng.random::<f64>())
}

struct Case {
    a: Vec<Isometry3<f64>>,
    b: Vec<Isometry3<f64>>,
    x: Isometry3<f64>,
    y: Isometry3<f64>,
}

/// The simulation of Sec. 3.5.1: uniform R_X, R_Y; ‖p_X‖ = 0.1, ‖p_Y‖ = 1; A_i uniform rotations with
/// translations on a sphere (radius 0.5–2, per case); B_i = Y⁻¹A_iX; rotation noise R ← R·Exp(v), v ~ N(0, (γπ)²I);
/// translation noise p ← p + p∘w, w ~ N(0, γ²I), on A and B (the thesis prints p_A in the B update, erratum 8).
fn thesis_case(rng: &mut ChaCha8Rng, n: usize, gamma: f64) -> Case {
    let x = Isometry3::from_parts(Translation3::from(normal3(rng).normalize() * 0.1), uniform(rng));
    let y = Isometry3::from_parts(Translation3::from(normal3(rng).normalize() * 1.0), uniform(rng));
    let radius = 0.5 + 1.5 * rng.random::<f64>();
    let mut a = Vec::new();
    let mut b = Vec::new();
    let noisy = |rng: &mut ChaCha8Rng, pose: &Isometry3<f64>| {
        let rot = pose.rotation * so3::exp(&(normal3(rng) * (gamma * std::f64::consts::PI)));
        let p = pose.translation.vector;
        let w = normal3(rng) * gamma;
        Isometry3::from_parts(Translation3::from(p + p.component_mul(&w)), rot)
    };
    for _ in 0..n {
        let ai = Isometry3::from_parts(Translation3::from(normal3(rng).normalize() * radius), uniform(rng));
        let bi = y.inverse() * ai * x;
        a.push(noisy(rng, &ai));
        b.push(noisy(rng, &bi));
    }
    Case { a, b, x, y }
}

fn mat(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    q.to_rotation_matrix().into_inner()
}

fn rotation_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

fn translation_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

#[test]
fn reduced_cost_equals_the_full_objective_minimised_over_translations() {
    // Digest test 19: J (3.3.9) with p* (A.2.2) equals (3.3.7), and p* minimises it.
    let mut r = rng(19);
    for trial in 0..20 {
        let n = 12 + trial;
        let case = thesis_case(&mut r, n, 0.05);
        for zeta in [1.0, 0.3, 7.0] {
            let problem = Problem::new(&case.a, &case.b, zeta).unwrap();
            let (qx, qy) = (uniform(&mut r), uniform(&mut r));
            let j = problem.cost(&mat(&qx), &mat(&qy));
            let (x, y) = problem.poses(&qx, &qy);
            let full = axyb::full_cost(&case.a, &case.b, &x, &y, zeta);
            assert!((j - full).abs() <= 1e-9 * full.abs().max(1.0), "trial {trial} ζ {zeta}: J {j} vs full {full}");
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = 1e-3;
                let shift = |s: f64| {
                    let x2 = Isometry3::from_parts(
                        Translation3::from(x.translation.vector + d.fixed_rows::<3>(0) * s),
                        x.rotation,
                    );
                    let y2 = Isometry3::from_parts(
                        Translation3::from(y.translation.vector + d.fixed_rows::<3>(3) * s),
                        y.rotation,
                    );
                    axyb::full_cost(&case.a, &case.b, &x2, &y2, zeta)
                };
                assert!(shift(1.0) > full && shift(-1.0) > full, "p* is not the minimiser (trial {trial}, k {k})");
            }
        }
    }
}

/// J along right perturbations of both rotations.
fn perturbed_cost(problem: &Problem<f64>, rx: &Matrix3<f64>, ry: &Matrix3<f64>, w: &Vector6<f64>) -> f64 {
    let ex = mat(&so3::exp(&w.fixed_rows::<3>(0).into_owned()));
    let ey = mat(&so3::exp(&w.fixed_rows::<3>(3).into_owned()));
    problem.cost(&(rx * ex), &(ry * ey))
}

#[test]
fn gradient_and_hessian_match_finite_differences() {
    // Digest test 20, with the corrected Hessian (+ sign, M₀ and N₀ outside the sum).
    let mut r = rng(20);
    for trial in 0..30 {
        let case = thesis_case(&mut r, 20, 0.02 * (trial % 6) as f64);
        let problem = Problem::new(&case.a, &case.b, 1.0).unwrap();
        let (qx, qy) =
            if trial % 3 == 0 { (case.x.rotation, case.y.rotation) } else { (uniform(&mut r), uniform(&mut r)) };
        let (rx, ry) = (mat(&qx), mat(&qy));
        let g = problem.gradient(&rx, &ry);
        let h = problem.hessian(&rx, &ry);
        let eps = 1e-5;
        let mut g_fd = Vector6::zeros();
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = eps;
            g_fd[k] = (perturbed_cost(&problem, &rx, &ry, &d) - perturbed_cost(&problem, &rx, &ry, &-d)) / (2.0 * eps);
        }
        let scale = g.amax().max(1.0);
        assert!((g - g_fd).amax() < 1e-6 * scale, "trial {trial}: gradient {g} vs FD {g_fd}");
        let e = 1e-4;
        let mut h_fd = Matrix6::zeros();
        for i in 0..6 {
            for j in 0..6 {
                let mut di = Vector6::zeros();
                let mut dj = Vector6::zeros();
                di[i] = e;
                dj[j] = e;
                let f = |w: Vector6<f64>| perturbed_cost(&problem, &rx, &ry, &w);
                h_fd[(i, j)] = (f(di + dj) - f(di - dj) - f(-di + dj) + f(-di - dj)) / (4.0 * e * e);
            }
        }
        let scale = h.amax().max(1.0);
        assert!((h - h_fd).amax() < 1e-5 * scale, "trial {trial}: Hessian\n{h}\nvs FD\n{h_fd}");
        // The printed sign (−) would be far off.
        assert!((-h - h_fd).amax() > 1e-2 * scale || h.amax() < 1e-9);
    }
}

#[test]
fn every_iteration_descends_strictly_from_a_thousand_uniform_starts() {
    // Digest test 21: with c of App. A.4, J(k+1) < J(k), for steepest descent and Newton.
    let mut r = rng(21);
    let cases: Vec<Case> = (0..10).map(|k| thesis_case(&mut r, 12 + 3 * k, 0.1)).collect();
    let mut steps = 0usize;
    for start in 0..1000 {
        let case = &cases[start % cases.len()];
        let problem = Problem::new(&case.a, &case.b, 1.0).unwrap();
        let direction = if start % 2 == 0 { Direction::Newton } else { Direction::SteepestDescent };
        let config = AxybConfig { direction, max_iterations: 1, newton_polish: false, ..AxybConfig::default() };
        let (mut qx, mut qy) = (uniform(&mut r), uniform(&mut r));
        let mut j = problem.cost(&mat(&qx), &mat(&qy));
        for it in 0..15 {
            let run = problem.descend(&qx, &qy, &config);
            let moved = qx.angle_to(&run.rot_x) + qy.angle_to(&run.rot_y);
            if moved < 1e-9 {
                break;
            }
            assert!(run.cost < j, "start {start} iteration {it} ({direction:?}): J {} after {j}", run.cost);
            steps += 1;
            (qx, qy, j) = (run.rot_x, run.rot_y, run.cost);
        }
    }
    assert!(steps > 10_000, "only {steps} steps checked");
}

#[test]
fn noise_free_pairs_are_solved_to_machine_precision() {
    // Digest test 22: the initial guess is exact without noise, the descent keeps it with J ≈ 0, and both
    // methods return X and Y to rounding.
    let mut r = rng(22);
    for trial in 0..20 {
        let n = [3, 4, 12, 40][trial % 4];
        let case = thesis_case(&mut r, n, 0.0);
        let (gx, gy, spread) = axyb::initial_guess(&case.a, &case.b).unwrap();
        assert!(gx.angle_to(&case.x.rotation) < 1e-12 && gy.angle_to(&case.y.rotation) < 1e-12, "trial {trial}");
        assert!(spread > 0.02);
        for method in [Method::Local, Method::Global] {
            let s = axyb::solve(&case.a, &case.b, method, &AxybConfig::default()).unwrap();
            let (ex, ey) = (rotation_error(&s.x, &case.x), rotation_error(&s.y, &case.y));
            let (tx, ty) = (translation_error(&s.x, &case.x), translation_error(&s.y, &case.y));
            assert!(ex < 1e-12 && ey < 1e-12, "trial {trial} {method:?}: rotation errors {ex:e} {ey:e}");
            assert!(tx < 1e-12 && ty < 1e-12, "trial {trial} {method:?}: translation errors {tx:e} {ty:e}");
            assert!(s.cost < 1e-24, "trial {trial}: cost {:e}", s.cost);
            assert!(s.residuals.mean_rotation_rad < 1e-12 && s.residuals.mean_translation < 1e-12);
            assert!(s.hessian_eigenvalues[0] > 0.0, "a strict minimum");
        }
    }
}

#[test]
fn uniform_sampler_is_a_rotation_with_the_haar_angle_distribution() {
    // Digest test 23: det = +1, angle density (1 − cos θ)/π, mean π/2 + 2/π = 2.2074 rad.
    let mut r = rng(23);
    let n = 200_000;
    let mut sum = 0.0;
    let mut below = [0usize; 3];
    let quantiles = [1.0, 2.0, 2.8];
    for _ in 0..n {
        let q = uniform(&mut r);
        let m = mat(&q);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        let theta = q.angle();
        sum += theta;
        for (k, t) in quantiles.iter().enumerate() {
            if theta < *t {
                below[k] += 1;
            }
        }
    }
    let mean = sum / n as f64;
    let expected = std::f64::consts::FRAC_PI_2 + 2.0 / std::f64::consts::PI;
    // σ(θ) = √(π²/3 + 2 − mean²) = 0.646; five standard errors.
    assert!((mean - expected).abs() < 5.0 * 0.646 / (n as f64).sqrt(), "mean angle {mean} vs {expected}");
    for (k, t) in quantiles.iter().enumerate() {
        let cdf = (t - t.sin()) / std::f64::consts::PI;
        let got = below[k] as f64 / n as f64;
        assert!((got - cdf).abs() < 5.0 * (cdf * (1.0 - cdf) / n as f64).sqrt(), "P(θ < {t}) = {got}, expected {cdf}");
    }
}

#[test]
fn stopping_rules_are_the_thesis_formulas() {
    // Digest test 24: (3.4.20) w(N−1)/(N−w−2) < w + ε with the guard N > w + 2, and (3.4.21) w(w+1)/(N(N−1)) < δ.
    assert!(!axyb::expected_minima_rule(1, 3, 0.5));
    assert!(!axyb::expected_minima_rule(1, 7, 0.5)); // 6/4 = 1.5, not < 1.5
    assert!(axyb::expected_minima_rule(1, 8, 0.5)); // 7/5 = 1.4
    assert!(!axyb::expected_minima_rule(2, 16, 0.5)); // 30/12 = 2.5
    assert!(axyb::expected_minima_rule(2, 17, 0.5)); // 32/13 = 2.46
    assert!(!axyb::unobserved_basin_rule(1, 14, 0.01)); // 2/182
    assert!(axyb::unobserved_basin_rule(1, 15, 0.01)); // 2/210
    assert!(!axyb::unobserved_basin_rule(2, 25, 0.01)); // 6/600 = 0.01, not below
    assert!(axyb::unobserved_basin_rule(2, 26, 0.01));
    assert!(!axyb::unobserved_basin_rule(1, 1, 0.5));
}

#[test]
fn validation_errors_are_the_thesis_metrics() {
    // Digest test 26: (3.6.22)–(3.6.23) on a hand-made perturbation of exact pairs.
    let mut r = rng(26);
    let case = thesis_case(&mut r, 10, 0.0);
    let res = axyb::residuals(&case.a, &case.b, &case.x, &case.y);
    assert!(res.mean_rotation_rad < 1e-12 && res.mean_translation < 1e-12);
    // X rotated by 0.01 rad about its own z axis and moved by 2 cm: every pair's rotation error is 0.01 rad.
    let x2 = Isometry3::from_parts(
        Translation3::from(case.x.translation.vector),
        case.x.rotation * so3::exp(&Vector3::new(0.0, 0.0, 0.01)),
    );
    let res = axyb::residuals(&case.a, &case.b, &x2, &case.y);
    assert!((res.mean_rotation_rad - 0.01).abs() < 1e-12, "{res:?}");
    let x3 = Isometry3::from_parts(
        Translation3::from(case.x.translation.vector + Vector3::new(0.0, 0.02, 0.0)),
        case.x.rotation,
    );
    let res = axyb::residuals(&case.a, &case.b, &x3, &case.y);
    // ‖R_A·δp‖ = ‖δp‖ for every pair.
    assert!((res.mean_translation - 0.02).abs() < 1e-12 && res.mean_rotation_rad < 1e-12, "{res:?}");
}

#[test]
fn bad_input_is_a_clear_error() {
    let mut r = rng(30);
    let case = thesis_case(&mut r, 12, 0.01);
    let cfg = AxybConfig::default();
    let solve = |a: &[Isometry3<f64>], b: &[Isometry3<f64>]| axyb::solve(a, b, Method::Global, &cfg);
    assert_eq!(solve(&case.a[..2], &case.b[..2]).unwrap_err(), AxybError::TooFewPairs { pairs: 2 });
    assert_eq!(solve(&case.a, &case.b[..5]).unwrap_err(), AxybError::LengthMismatch { a: 12, b: 5 });
    let mut a = case.a.clone();
    a[4].translation.vector.y = f64::NAN;
    assert_eq!(solve(&a, &case.b).unwrap_err(), AxybError::NonFinite { side: Side::A, index: 4 });
    let mut b = case.b.clone();
    b[7].rotation = UnitQuaternion::new_unchecked(b[7].rotation.into_inner() * 1.1);
    assert_eq!(solve(&case.a, &b).unwrap_err(), AxybError::NotRigid { side: Side::B, index: 7 });
    let mut b = case.b.clone();
    b[0].translation.vector.x = f64::INFINITY;
    assert_eq!(solve(&case.a, &b).unwrap_err(), AxybError::NonFinite { side: Side::B, index: 0 });
    let bad = AxybConfig { translation_weight: -1.0, ..cfg };
    assert_eq!(
        axyb::solve(&case.a, &case.b, Method::Local, &bad).unwrap_err(),
        AxybError::Config(ConfigError { field: "translation_weight", requirement: "finite and > 0" })
    );
    let bad = AxybConfig { global: liefuse::calib::axyb::GlobalSearch { batch_size: 0, ..cfg.global }, ..cfg };
    assert_eq!(
        axyb::solve(&case.a, &case.b, Method::Global, &bad).unwrap_err(),
        AxybError::Config(ConfigError {
            field: "global.batch_size",
            requirement: "at least 1 and at most global.max_samples"
        })
    );
    // Every message names the problem.
    assert!(AxybError::NonFinite { side: Side::A, index: 4 }.to_string().contains("A[4]"));
}

#[test]
fn motion_about_one_axis_is_rejected_as_degenerate() {
    // Prop. 3.1: with every relative rotation about one axis, a rotation about it is free. Planar motion (a ground
    // robot, a turntable) with small noise must be an error, not an arbitrary member of the family.
    let mut r = rng(31);
    let x = Isometry3::from_parts(Translation3::new(0.05, 0.02, 0.1), uniform(&mut r));
    let y = Isometry3::from_parts(Translation3::new(0.3, -0.2, 0.9), uniform(&mut r));
    for noise in [0.0, 1e-4, 1e-3] {
        let mut a = Vec::new();
        let mut b = Vec::new();
        for _ in 0..20 {
            let yaw = so3::exp(&Vector3::new(0.0, 0.0, 3.0 * normal(&mut r)));
            let ai = Isometry3::from_parts(Translation3::from(normal3(&mut r)), yaw);
            let bi = y.inverse() * ai * x;
            let jitter = so3::exp(&(normal3(&mut r) * noise));
            a.push(Isometry3::from_parts(ai.translation, ai.rotation * jitter));
            b.push(bi);
        }
        let err = axyb::solve(&a, &b, Method::Global, &AxybConfig::default()).unwrap_err();
        assert!(
            matches!(err, AxybError::DegenerateMotion { axis_spread } if axis_spread < 0.02),
            "noise {noise}: {err:?}"
        );
        assert!(err.to_string().contains("degenerate"));
    }
}

#[test]
fn translations_of_motion_about_one_axis_are_undetermined() {
    // Prop. 3.4: the translations are determined iff no (u, v) has R_Ai·u = v for every i; with every relative
    // rotation about one axis u there is one. With the axis-spread check switched off (min_axis_spread 0) the
    // reduced problem itself reports it, with its pivot.
    let mut r = rng(38);
    let x = Isometry3::from_parts(Translation3::new(0.05, 0.02, 0.1), uniform(&mut r));
    let y = Isometry3::from_parts(Translation3::new(0.3, -0.2, 0.9), uniform(&mut r));
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..20 {
        let yaw = so3::exp(&Vector3::new(0.0, 0.0, 3.0 * normal(&mut r)));
        let ai = Isometry3::from_parts(Translation3::from(normal3(&mut r)), yaw);
        b.push(y.inverse() * ai * x);
        a.push(ai);
    }
    let cfg = AxybConfig { min_axis_spread: 0.0, ..AxybConfig::default() };
    match axyb::solve(&a, &b, Method::Local, &cfg).unwrap_err() {
        AxybError::UndeterminedTranslation { relative_pivot, threshold } => {
            assert_eq!(threshold, f64::EPSILON.sqrt());
            assert!((0.0..threshold).contains(&relative_pivot), "pivot {relative_pivot}");
        }
        e => panic!("expected UndeterminedTranslation, got {e:?}"),
    }
    assert!(matches!(axyb::Problem::new(&a, &b, 1.0), Err(AxybError::UndeterminedTranslation { .. })));
}

#[test]
fn matrices_are_checked_for_rigidity() {
    let mut r = rng(32);
    let pose = Isometry3::from_parts(Translation3::from(normal3(&mut r)), uniform(&mut r));
    let m = pose.to_homogeneous();
    let back = axyb::pose_from_matrix(&m).unwrap();
    assert!(back.rotation.angle_to(&pose.rotation) < 1e-12 && translation_error(&back, &pose) < 1e-15);
    let mut bad = m;
    bad[(3, 0)] = 0.1;
    assert_eq!(axyb::pose_from_matrix(&bad), Err(RigidityError::BottomRow));
    let mut bad = m;
    bad[(0, 0)] *= 1.01;
    assert_eq!(axyb::pose_from_matrix(&bad), Err(RigidityError::NotOrthonormal));
    let mut bad = m;
    for i in 0..3 {
        bad[(i, 2)] = -bad[(i, 2)];
    }
    assert_eq!(axyb::pose_from_matrix(&bad), Err(RigidityError::Reflection));
    let mut bad = m;
    bad[(1, 3)] = f64::NAN;
    assert_eq!(axyb::pose_from_matrix(&bad), Err(RigidityError::NonFinite));
    assert_eq!(axyb::pose_from_matrix(&Matrix4::<f64>::zeros()), Err(RigidityError::BottomRow));
}

#[test]
fn global_search_finds_lower_minima_than_the_local_run_and_certifies() {
    // Digest test 25 (relative): global ≤ local always; at high noise the local run from the initial guess
    // sometimes ends in a worse minimum, which the global search finds. Seeds fixed; the cases are printed.
    let mut r = rng(25);
    // The thesis's algorithm (fixed ζ = 1), whose landscape has several basins at high noise.
    let cfg = AxybConfig { estimate_translation_weight: false, ..AxybConfig::default() };
    let mut improved = Vec::new();
    let mut certified = 0;
    let trials = 60;
    for trial in 0..trials {
        let n = 12 + (trial % 29);
        let gamma = 0.2;
        let case = thesis_case(&mut r, n, gamma);
        let local = axyb::solve(&case.a, &case.b, Method::Local, &cfg).unwrap();
        let global = axyb::solve(&case.a, &case.b, Method::Global, &cfg).unwrap();
        assert!(
            global.cost <= local.cost * (1.0 + 1e-12),
            "trial {trial}: global {} > local {}",
            global.cost,
            local.cost
        );
        assert!((global.initial_guess_cost - local.cost).abs() <= 1e-9 * local.cost);
        if global.improved_on_initial_guess {
            improved.push((trial, n, local.cost, global.cost, global.local_minima));
        }
        certified += global.certified as usize;
        assert!(global.converged && local.converged, "trial {trial}");
    }
    for (trial, n, l, g, w) in &improved {
        println!(
            "trial {trial} (N = {n}, γ = 0.2): local from the initial guess J = {l:.4}, global J = {g:.4}, {w} minima"
        );
    }
    println!("{} of {trials} cases improved by the global search; {certified} certified", improved.len());
    assert!(!improved.is_empty(), "no case where the global search beats the local run");
    assert!(certified >= trials * 9 / 10, "only {certified} of {trials} certified");
}

#[test]
fn global_search_is_deterministic_per_seed() {
    let mut r = rng(33);
    let case = thesis_case(&mut r, 20, 0.1);
    let cfg = AxybConfig::default();
    let s1 = axyb::solve(&case.a, &case.b, Method::Global, &cfg).unwrap();
    let s2 = axyb::solve(&case.a, &case.b, Method::Global, &cfg).unwrap();
    assert_eq!(s1, s2);
}

#[test]
fn single_precision_solves_noise_free_pairs() {
    let mut r = rng(34);
    let case = thesis_case(&mut r, 20, 0.0);
    let to32 = |p: &Isometry3<f64>| -> Isometry3<f32> { liefuse::nalgebra::convert(*p) };
    let a: Vec<_> = case.a.iter().map(to32).collect();
    let b: Vec<_> = case.b.iter().map(to32).collect();
    let s = axyb::solve(&a, &b, Method::Global, &AxybConfig::default()).unwrap();
    let x: Isometry3<f64> = liefuse::nalgebra::convert(s.x);
    let y: Isometry3<f64> = liefuse::nalgebra::convert(s.y);
    assert!(rotation_error(&x, &case.x) < 1e-4 && rotation_error(&y, &case.y) < 1e-4);
    assert!(translation_error(&x, &case.x) < 1e-4 && translation_error(&y, &case.y) < 1e-4);
}

#[test]
fn estimated_translation_weight_makes_the_result_independent_of_the_length_unit() {
    // Metres to millimetres: with ζ estimated from the residuals, rotations are unchanged and translations scale;
    // with the thesis's fixed ζ = 1 the answer changes with the unit.
    let mut r = rng(35);
    let case = thesis_case(&mut r, 25, 0.05);
    let mm = |p: &Isometry3<f64>| Isometry3::from_parts(Translation3::from(p.translation.vector * 1000.0), p.rotation);
    let a_mm: Vec<_> = case.a.iter().map(mm).collect();
    let b_mm: Vec<_> = case.b.iter().map(mm).collect();
    let cfg = AxybConfig::default();
    let s_m = axyb::solve(&case.a, &case.b, Method::Global, &cfg).unwrap();
    // Start the millimetre solve from the weight that corresponds to ζ = 1 in metres.
    let cfg_mm = AxybConfig { translation_weight: 1e-6, ..cfg };
    let s_mm = axyb::solve(&a_mm, &b_mm, Method::Global, &cfg_mm).unwrap();
    assert!(rotation_error(&s_m.x, &s_mm.x) < 1e-6 && rotation_error(&s_m.y, &s_mm.y) < 1e-6);
    assert!(
        translation_error(&mm(&s_m.y), &s_mm.y) < 1e-3,
        "{} vs {}",
        s_m.y.translation.vector,
        s_mm.y.translation.vector
    );
    assert!((s_mm.translation_weight * 1e6 / s_m.translation_weight - 1.0).abs() < 0.05);
    let fixed = AxybConfig { estimate_translation_weight: false, ..cfg };
    let f_m = axyb::solve(&case.a, &case.b, Method::Global, &fixed).unwrap();
    let f_mm = axyb::solve(&a_mm, &b_mm, Method::Global, &fixed).unwrap();
    assert!(rotation_error(&f_m.y, &f_mm.y) > 1e-3, "a fixed ζ weighs the units differently");
}

#[test]
fn estimated_translation_weight_improves_y_on_the_thesis_simulation() {
    // At γ = 0.1 the rotation pairs are far noisier than the translations, which the fixed ζ = 1 ignores.
    let mut r = rng(36);
    let fixed = AxybConfig { estimate_translation_weight: false, ..AxybConfig::default() };
    let mut err_est = Vec::new();
    let mut err_fixed = Vec::new();
    for _ in 0..100 {
        let n = 12 + (r.random::<u32>() % 29) as usize;
        let case = thesis_case(&mut r, n, 0.1);
        let s = axyb::solve(&case.a, &case.b, Method::Global, &AxybConfig::default()).unwrap();
        let f = axyb::solve(&case.a, &case.b, Method::Global, &fixed).unwrap();
        assert!(s.translation_weight > 1.0, "the weight is estimated: {}", s.translation_weight);
        err_est.push(rotation_error(&s.y, &case.y));
        err_fixed.push(rotation_error(&f.y, &case.y));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    let (m_est, m_fixed) = (median(&mut err_est), median(&mut err_fixed));
    println!(
        "median R_Y error at γ = 0.1: estimated ζ {:.3}°, fixed ζ = 1 {:.3}°",
        m_est.to_degrees(),
        m_fixed.to_degrees()
    );
    assert!(m_est < 0.6 * m_fixed);
}

#[test]
fn extreme_input_is_an_error_or_a_finite_answer_never_a_panic() {
    let mut r = rng(37);
    let case = thesis_case(&mut r, 15, 0.05);
    let cfg = AxybConfig::default();
    // All poses the same: no motion at all.
    let same = vec![case.a[0]; 10];
    assert_eq!(
        axyb::solve(&same, &same, Method::Global, &cfg).unwrap_err(),
        AxybError::DegenerateMotion { axis_spread: 0.0 }
    );
    // Translations whose squares overflow, and tiny ones: the translation weight is re-estimated from the
    // residuals, so the scale cancels and both give the answer (an error here would name its cause, not panic).
    for scale in [1e200, 1e-200] {
        let scaled = |v: &[Isometry3<f64>]| -> Vec<Isometry3<f64>> {
            v.iter()
                .map(|p| Isometry3::from_parts(Translation3::from(p.translation.vector * scale), p.rotation))
                .collect()
        };
        match axyb::solve(&scaled(&case.a), &scaled(&case.b), Method::Global, &cfg) {
            Ok(s) => {
                assert!(s.x.rotation.coords.iter().chain(s.y.rotation.coords.iter()).all(|v| v.is_finite()));
                assert!(rotation_error(&s.x, &case.x) < 0.5, "scale {scale}: a wrong answer");
            }
            Err(e) => panic!("scale {scale}: {e:?}"),
        }
    }
    // Pairs that do not belong together (B shuffled): a finite answer with a large residual, reported.
    let mut b = case.b.clone();
    b.rotate_left(3);
    let s = axyb::solve(&case.a, &b, Method::Global, &cfg).unwrap();
    assert!(s.residuals.mean_rotation_rad > 0.5, "{:?}", s.residuals);
}

#[test]
fn the_dual_certificate_is_sound_and_spares_the_random_starts() {
    // Soundness: wherever the sampling (certificate off) finds a lower minimum than the descent from the initial
    // guess, the certificate at the worse minimum must be silent; wherever it is given, no sampled start goes lower.
    // Usefulness: at the thesis's noise levels with the estimated weight, it is given in most solves, which then
    // draw no random start.
    let mut r = rng(41);
    let sampling = AxybConfig {
        estimate_translation_weight: false,
        global: axyb::GlobalSearch { dual_certificate: false, ..AxybConfig::default().global },
        ..AxybConfig::default()
    };
    let thesis = AxybConfig { estimate_translation_weight: false, ..AxybConfig::default() };
    let (mut silent_where_beaten, mut beaten, mut given) = (0, 0, 0);
    let trials = 60;
    for trial in 0..trials {
        let case = thesis_case(&mut r, 12 + (trial % 29), 0.2);
        let sampled = axyb::solve(&case.a, &case.b, Method::Global, &sampling).unwrap();
        let local = axyb::solve(&case.a, &case.b, Method::Local, &thesis).unwrap();
        let problem = Problem::new(&case.a, &case.b, 1.0).unwrap();
        let at_local = problem.dual_certificate(&mat(&local.x.rotation), &mat(&local.y.rotation)).unwrap();
        if sampled.cost < local.cost * (1.0 - 1e-9) {
            beaten += 1;
            silent_where_beaten += usize::from(at_local < -1e-6);
        }
        let certified = axyb::solve(&case.a, &case.b, Method::Global, &thesis).unwrap();
        if certified.dual_certified {
            given += 1;
            assert!(sampled.cost >= certified.cost * (1.0 - 1e-9), "trial {trial}: a certified minimum was beaten");
            // Given at the descent from the guess, no start is drawn; given only after sampling, the sampling
            // found a better minimum than that descent.
            assert!(certified.samples == 0 || certified.improved_on_initial_guess, "trial {trial}");
        }
    }
    println!("γ = 0.2, ζ = 1: {beaten} of {trials} descents beaten by sampling, the certificate silent at all {silent_where_beaten}; given in {given}");
    assert!(beaten > 0 && silent_where_beaten == beaten);
    // Exact pairs, and the thesis's levels with the estimated weight (the default).
    let exact = thesis_case(&mut r, 20, 0.0);
    let s = axyb::solve(&exact.a, &exact.b, Method::Global, &AxybConfig::default()).unwrap();
    assert!(s.dual_certified && s.certified && s.samples == 0);
    for gamma in [0.01, 0.05, 0.1] {
        let mut count = 0;
        for trial in 0..40 {
            let case = thesis_case(&mut r, 12 + (trial % 29), gamma);
            count += usize::from(
                axyb::solve(&case.a, &case.b, Method::Global, &AxybConfig::default()).unwrap().dual_certified,
            );
        }
        println!("γ = {gamma}: dual-certified in {count} of 40 default solves");
        assert!(count >= 30, "γ = {gamma}: only {count} of 40");
    }
}
