//! [`solve`]: the local or global solution, with the re-estimation of the translation weight.

use super::*;

/// Mean squared rotation (Frobenius) and translation residuals `(Σ‖R_A R_X − R_Y R_B‖_F²/N, Σ‖Δp‖²/N)`.
fn mean_squares<T: Real>(a: &[Isometry3<T>], b: &[Isometry3<T>], x: &Isometry3<T>, y: &Isometry3<T>) -> (T, T) {
    let (rx, ry) = (rotation_matrix(&x.rotation), rotation_matrix(&y.rotation));
    let (mut rot, mut trans) = (T::zero(), T::zero());
    for (ai, bi) in a.iter().zip(b) {
        rot += (rotation_matrix(&ai.rotation) * rx - ry * rotation_matrix(&bi.rotation)).norm_squared();
        trans += ((ai * x).translation.vector - (y * bi).translation.vector).norm_squared();
    }
    let n: T = c(a.len() as f64);
    (rot / n, trans / n)
}

/// Solves `A_i·X = Y·B_i` (module documentation). `a` and `b` are the pairs, in the same order.
///
/// With [`AxybConfig::estimate_translation_weight`] (the default) the weight `ζ` is re-estimated from the
/// residuals of the solution, `ζ = mean ‖R_A R_X − R_Y R_B‖_F² / mean ‖R_A p_X + p_A − R_Y p_B − p_Y‖²` (each
/// residual then weighs by the inverse of its variance, as in a maximum-likelihood fit), and the problem is solved
/// again, until `ζ` changes by less than 1% (at most [`MAX_REWEIGHTS`] times). The result then no longer depends
/// on the length unit. Without it, `ζ` = [`AxybConfig::translation_weight`] as in the thesis.
pub fn solve<T: Real>(
    a: &[Isometry3<T>],
    b: &[Isometry3<T>],
    method: Method,
    config: &AxybConfig<T>,
) -> Result<AxybSolution<T>, AxybError> {
    config.validate()?;
    // The initial guess does not depend on ζ: computed (and the motion checked) once for every solve below.
    let (gx, gy, axis_spread) = initial_guess(a, b)?;
    if !(axis_spread >= config.min_axis_spread && axis_spread.is_finite()) {
        return Err(AxybError::DegenerateMotion { axis_spread: to_f64(axis_spread) });
    }
    let guess = (gx, gy, axis_spread);
    let mut zeta = config.translation_weight;
    if !config.estimate_translation_weight {
        return solve_with_weight(a, b, &guess, method, config, zeta, None);
    }
    // The weight is found with local descents, each from the previous solution; the global search then runs
    // once at that weight (again if it moves to another basin, whose residuals give another weight).
    let scale = a.iter().chain(b).fold(T::zero(), |m, p| m + p.translation.vector.norm()) / c((2 * a.len()) as f64);
    let tiny = c::<T>(64.0) * T::default_epsilon();
    let mut solution = solve_with_weight(a, b, &guess, Method::Local, config, zeta, None)?;
    let mut total_iterations = solution.total_iterations;
    let mut reweights = 0;
    for round in 0..2 {
        while reweights < MAX_REWEIGHTS {
            let (rot, trans) = mean_squares(a, b, &solution.x, &solution.y);
            // An exact fit leaves nothing to estimate the noise from.
            if !(rot > tiny * tiny && trans > (tiny * (T::one() + scale)).powi(2)) {
                break;
            }
            let next = (rot / trans).clamp(zeta * c(1e-6), zeta * c(1e6));
            if (next / zeta).ln().abs() < c(0.01) {
                break;
            }
            zeta = next;
            reweights += 1;
            let start = (solution.x.rotation, solution.y.rotation);
            solution = solve_with_weight(a, b, &guess, Method::Local, config, zeta, Some(start))?;
            total_iterations += solution.total_iterations;
        }
        if method == Method::Local {
            break;
        }
        let start = (solution.x.rotation, solution.y.rotation);
        solution = solve_with_weight(a, b, &guess, Method::Global, config, zeta, Some(start))?;
        total_iterations += solution.total_iterations;
        let moved = solution.x.rotation.angle_to(&start.0) + solution.y.rotation.angle_to(&start.1);
        if round == 1 || moved < config.global.same_minimum_rad {
            break;
        }
    }
    solution.total_iterations = total_iterations;
    Ok(solution)
}

/// [`solve`] with a fixed weight `ζ`, from the checked initial guess `(R_X, R_Y, axis spread)`. `start`, when
/// given, is one more start of a local descent (for [`Method::Local`] the only one; the initial guess's run is
/// still made, for `initial_guess_cost`).
fn solve_with_weight<T: Real>(
    a: &[Isometry3<T>],
    b: &[Isometry3<T>],
    guess: &(UnitQuaternion<T>, UnitQuaternion<T>, T),
    method: Method,
    config: &AxybConfig<T>,
    zeta: T,
    start: Option<(UnitQuaternion<T>, UnitQuaternion<T>)>,
) -> Result<AxybSolution<T>, AxybError> {
    let (gx, gy, axis_spread) = *guess;
    let problem = Problem::new(a, b, zeta)?;
    let from_guess = problem.descend(&gx, &gy, config);
    let mut total_iterations = from_guess.iterations;
    let mut best = from_guess;
    if let Some((sx, sy)) = start {
        let run = problem.descend(&sx, &sy, config);
        total_iterations += run.iterations;
        if method == Method::Local || run.cost < best.cost {
            best = run;
        }
    }
    let (mut samples, mut distinct, mut certified) = (0, 0, false);
    // Rounding leaves the certificate's smallest eigenvalue a few ε below zero at an exact minimiser.
    let certificate_tolerance = T::sqrt_eps() * c(10.0);
    let dual = |run: &LocalRun<T>| {
        run.converged
            && problem
                .dual_certificate(&rotation_matrix(&run.rot_x), &rotation_matrix(&run.rot_y))
                .is_some_and(|m| m >= -certificate_tolerance)
    };
    let mut dual_certified = method == Method::Global && dual(&best);
    if dual_certified && config.global.dual_certificate {
        certified = true;
    } else if method == Method::Global {
        let g = &config.global;
        let (eps, delta) = (to_f64(g.expected_minima_slack), to_f64(g.unobserved_basin_fraction));
        let mut rng = SplitMix64(g.seed);
        let mut minima: [Option<Minimum<T>>; MAX_MINIMA] = [None; MAX_MINIMA];
        let mut overflow = false;
        while samples < g.max_samples {
            for _ in 0..g.batch_size.min(g.max_samples - samples) {
                let (sx, sy) = (rng.rotation(), rng.rotation());
                let run = problem.descend(&sx, &sy, config);
                total_iterations += run.iterations;
                samples += 1;
                let same = |m: &Minimum<T>| {
                    m.run.rot_x.angle_to(&run.rot_x) + m.run.rot_y.angle_to(&run.rot_y) < g.same_minimum_rad
                };
                if let Some(m) = minima.iter_mut().flatten().find(|m| same(m)) {
                    m.count += 1;
                    if run.cost < m.run.cost {
                        m.run = run;
                    }
                    continue;
                }
                distinct += 1;
                let slot = match minima.iter().position(Option::is_none) {
                    Some(free) => Some(free),
                    None => {
                        overflow = true;
                        // Keep the best MAX_MINIMA: replace the worst if the new one is better.
                        let (worst, worst_cost) = minima
                            .iter()
                            .enumerate()
                            .filter_map(|(i, m)| m.map(|m| (i, m.run.cost)))
                            .fold((0, -T::max_value().unwrap_or(T::one())), |acc, x| if x.1 > acc.1 { x } else { acc });
                        (run.cost < worst_cost).then_some(worst)
                    }
                };
                if let Some(slot) = slot {
                    minima[slot] = Some(Minimum { run, count: 1 });
                }
            }
            if !overflow
                && expected_minima_rule(distinct, samples, eps)
                && unobserved_basin_rule(distinct, samples, delta)
            {
                certified = true;
                break;
            }
        }
        for m in minima.iter().flatten() {
            if m.run.cost < best.cost {
                best = m.run;
            }
        }
        dual_certified = dual(&best);
    }
    let (x, y) = problem.poses(&best.rot_x, &best.rot_y);
    let cost = full_cost(a, b, &x, &y, zeta);
    let guess_poses = problem.poses(&from_guess.rot_x, &from_guess.rot_y);
    let initial_guess_cost = full_cost(a, b, &guess_poses.0, &guess_poses.1, zeta);
    // "Improved" means a different minimum with a lower cost, not the same one polished further.
    let moved = best.rot_x.angle_to(&from_guess.rot_x) + best.rot_y.angle_to(&from_guess.rot_y)
        >= config.global.same_minimum_rad;
    let improved_on_initial_guess = moved && cost < initial_guess_cost;
    let hessian = problem.hessian(&rotation_matrix(&best.rot_x), &rotation_matrix(&best.rot_y));
    let mut hessian_eigenvalues = nalgebra::SymmetricEigen::try_new(hessian, T::default_epsilon(), 10_000)
        .ok_or(AxybError::NumericalFailure)?
        .eigenvalues;
    hessian_eigenvalues.as_mut_slice().sort_unstable_by(|p, q| p.partial_cmp(q).unwrap_or(core::cmp::Ordering::Equal));
    Ok(AxybSolution {
        x,
        y,
        cost,
        translation_weight: zeta,
        iterations: best.iterations,
        total_iterations,
        converged: best.converged,
        method,
        samples,
        local_minima: distinct,
        certified,
        dual_certified,
        initial_guess_cost,
        improved_on_initial_guess,
        axis_spread,
        hessian_eigenvalues,
        residuals: residuals(a, b, &x, &y),
    })
}
