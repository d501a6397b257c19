//! The reduced problem of `A_i·X = Y·B_i` (\[Kang18\] Sec. 3.3): the quadratic form in the rotations after
//! the translations are eliminated, its cost, gradient, Hessian and step bound, and the local geometric descent.

use super::*;

/// The column-major `vec` of a 3×3 matrix written at `offset` of an 18-vector, read back as a matrix.
pub(super) fn unvec<T: Real>(v: &SVector<T, 18>, offset: usize) -> Matrix3<T> {
    Matrix3::from_column_slice(&v.as_slice()[offset..offset + 9])
}

/// The reduced problem (3.3.9): the cost of `(R_X, R_Y)` with the translations eliminated, built once from the
/// pairs in `O(N)`; each evaluation of the cost, gradient and Hessian is then `O(1)` in `N`.
#[derive(Debug, Clone)]
pub struct Problem<T: Real> {
    /// `λ_i` of (3.3.9): eigenvalues of `H̃` (non-negative up to rounding).
    lambda: SVector<T, 18>,
    /// `|λ|_max`, for the step bound of App. A.4.
    lambda_abs_max: T,
    /// `P_0..P_18` and `Q_0..Q_18`; index 0 holds the linear term `f̃ = [vec P₀ᵀ; vec Q₀ᵀ]`.
    p: [Matrix3<T>; 19],
    q: [Matrix3<T>; 19],
    /// The constant `c` of (3.3.9).
    constant: T,
    /// A bound on the magnitude of the terms of `J` on SO(3)×SO(3), for its rounding error.
    cost_scale: T,
    /// `H₂₂⁻¹·H₁₂ᵀ` and `H₂₂⁻¹·f₂`, for the translations (A.2.2).
    trans_gain: SMatrix<T, 6, 18>,
    trans_offset: Vector6<T>,
}

/// First and second derivatives at a point (App. A.3).
struct Local<T: Real> {
    gradient: Vector6<T>,
    hessian: Matrix6<T>,
}

/// The outcome of one local descent ([`Problem::descend`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalRun<T: Real> {
    /// The rotation of `X` reached.
    pub rot_x: UnitQuaternion<T>,
    /// The rotation of `Y` reached.
    pub rot_y: UnitQuaternion<T>,
    /// The reduced cost `J` there (3.3.9).
    pub cost: T,
    /// Iterations done.
    pub iterations: usize,
    /// Whether the step tolerance was met.
    pub converged: bool,
}

impl<T: Real> Problem<T> {
    /// Builds the quadratic form of (3.3.7) in `η = [vec R_X; vec R_Y; p_X; p_Y]` and eliminates the translations
    /// (App. A.2). With `K_i = [I⊗R_Ai, −(R_Biᵀ⊗I), 0, 0]` and `T_i = [0, −(p_Biᵀ⊗I), R_Ai, −I]`:
    /// `H = Σ (K_iᵀK_i + ζ·T_iᵀT_i)`, `f = ζ·Σ T_iᵀ p_Ai`, `r = ½ζ·Σ ‖p_Ai‖²`; then
    /// `H̃ = H₁₁ − H₁₂H₂₂⁻¹H₁₂ᵀ`, `f̃ = f₁ − H₁₂H₂₂⁻¹f₂`, `c = r − ½f₂ᵀH₂₂⁻¹f₂` (A.2.2) and `H̃ = VΛVᵀ`.
    pub fn new(a: &[Isometry3<T>], b: &[Isometry3<T>], zeta: T) -> Result<Self, AxybError> {
        check_pairs(a, b)?;
        if !(zeta > T::zero() && zeta.is_finite()) {
            return Err(AxybError::Config(ConfigError { field: "translation_weight", requirement: "finite and > 0" }));
        }
        let n: T = c(a.len() as f64);
        let mut h = SMatrix::<T, 24, 24>::zeros();
        let mut f = SVector::<T, 24>::zeros();
        let mut r = T::zero();
        for (ai, bi) in a.iter().zip(b) {
            let ra = rotation_matrix(&ai.rotation);
            let rb = rotation_matrix(&bi.rotation);
            // K_iᵀK_i: the diagonal blocks are I₉ (orthogonal Kronecker factors), the off-diagonal one
            // −(I⊗R_A)ᵀ(R_Bᵀ⊗I) = −(R_Bᵀ⊗R_Aᵀ).
            for bj in 0..3 {
                for bk in 0..3 {
                    let s = rb[(bk, bj)]; // (R_Bᵀ)[bj, bk]
                    for i in 0..3 {
                        for j in 0..3 {
                            let v = -s * ra[(j, i)]; // (R_Aᵀ)[i, j]
                            h[(3 * bj + i, 9 + 3 * bk + j)] += v;
                            h[(9 + 3 * bk + j, 3 * bj + i)] += v;
                        }
                    }
                }
            }
            let pa = ai.translation.vector;
            let pb = bi.translation.vector;
            let mut t = SMatrix::<T, 3, 24>::zeros();
            for j in 0..3 {
                for i in 0..3 {
                    t[(i, 9 + 3 * j + i)] = -pb[j];
                }
            }
            t.fixed_view_mut::<3, 3>(0, 18).copy_from(&ra);
            t.fixed_view_mut::<3, 3>(0, 21).copy_from(&(-Matrix3::identity()));
            h += t.tr_mul(&t) * zeta;
            f += t.tr_mul(&pa) * zeta;
            r += pa.norm_squared() * zeta * c(0.5);
        }
        for i in 0..18 {
            h[(i, i)] += n;
        }
        let h22: Matrix6<T> = h.fixed_view::<6, 6>(18, 18).into_owned();
        let h12: SMatrix<T, 18, 6> = h.fixed_view::<18, 6>(0, 18).into_owned();
        let f1: SVector<T, 18> = f.fixed_rows::<18>(0).into_owned();
        let f2: Vector6<T> = f.fixed_rows::<6>(18).into_owned();
        // H₂₂ = ζ·Σ [R_A, −I]ᵀ[R_A, −I] is positive definite iff the translations are determined (Prop. 3.4).
        // Relative to its scale, a pivot below √ε means they are not.
        let undetermined = |relative_pivot: f64| AxybError::UndeterminedTranslation {
            relative_pivot,
            threshold: to_f64(T::sqrt_eps()),
        };
        let l22 = cholesky_lower(&h22).ok_or(undetermined(0.0))?;
        let diag_min =
            (0..6).map(|i| l22[(i, i)] * l22[(i, i)]).fold(T::max_value().unwrap_or(T::one()), |m, v| m.min(v));
        if diag_min < T::sqrt_eps() * n * zeta {
            return Err(undetermined(to_f64(diag_min / (n * zeta))));
        }
        let trans_gain = cholesky_solve(&l22, &h12.transpose());
        let trans_offset = cholesky_solve(&l22, &f2);
        let mut h_red: SMatrix<T, 18, 18> = h.fixed_view::<18, 18>(0, 0).into_owned() - h12 * trans_gain;
        h_red = (h_red + h_red.transpose()) * c::<T>(0.5);
        let f_red = f1 - h12 * trans_offset;
        let constant = r - f2.dot(&trans_offset) * c(0.5);
        let eig = nalgebra::SymmetricEigen::try_new(h_red, T::default_epsilon(), 100_000)
            .ok_or(AxybError::NumericalFailure)?;
        let mut p = [Matrix3::zeros(); 19];
        let mut q = [Matrix3::zeros(); 19];
        p[0] = unvec(&f_red, 0).transpose();
        q[0] = unvec(&f_red, 9).transpose();
        let mut lambda = SVector::<T, 18>::zeros();
        for i in 0..18 {
            let col: SVector<T, 18> = eig.eigenvectors.column(i).into_owned();
            // Column i of V is [vec(P_iᵀ); vec(Q_iᵀ)], so that tr(P_i R_X) = vec(P_iᵀ)ᵀ vec(R_X).
            p[i + 1] = unvec(&col, 0).transpose();
            q[i + 1] = unvec(&col, 9).transpose();
            lambda[i] = eig.eigenvalues[i];
        }
        let lambda_abs_max = lambda.iter().fold(T::zero(), |m, v| m.max(v.abs()));
        if !lambda_abs_max.is_finite() {
            return Err(AxybError::NumericalFailure);
        }
        let cost_scale = constant.abs()
            + lambda.iter().fold(T::zero(), |s, v| s + v.abs()) * c(6.0)
            + (p[0].norm() + q[0].norm()) * c::<T>(3.0).sqrt();
        Ok(Problem { lambda, lambda_abs_max, p, q, constant, cost_scale, trans_gain, trans_offset })
    }

    /// The reduced cost `J(R_X, R_Y)` (3.3.9).
    pub fn cost(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>) -> T {
        let mut j = self.constant + (self.p[0] * rot_x).trace() + (self.q[0] * rot_y).trace();
        for i in 0..18 {
            let g = (self.p[i + 1] * rot_x).trace() + (self.q[i + 1] * rot_y).trace();
            j += self.lambda[i] * g * g * c(0.5);
        }
        j
    }

    /// Cost, gradient (A.3.3) and Hessian (A.3.4, corrected) of `J(R_X·Exp(ω_X), R_Y·Exp(ω_Y))` at `ω = 0`,
    /// in the order `(ω_X, ω_Y)`. With `A_i = P_i R_X`: `[α_i] = ½(A_iᵀ − A_i)`, `M_i = ½(A_iᵀ + A_i)`,
    /// `γ_i = tr(P_i R_X) + tr(Q_i R_Y)`, and `β_i`, `N_i` likewise from `Q_i R_Y`:
    /// `s_X = 2·Σ λ_iγ_iα_i + 2α₀`, `𝒜 = Σ λ_i(4α_iα_iᵀ + γ_i(M_i − tr M_i·I)) + (M₀ − tr M₀·I)`,
    /// `ℬ = 4·Σ λ_iα_iβ_iᵀ`, and `∇²J = +[[𝒜, ℬ], [ℬᵀ, 𝒞]]`.
    fn local(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>, with_hessian: bool) -> Local<T> {
        let two = c::<T>(2.0);
        let four = c::<T>(4.0);
        let parts = |pm: &Matrix3<T>, r: &Matrix3<T>| {
            let am = pm * r;
            // [α] = ½(Aᵀ − A): α = vee(Aᵀ) (vee reads only the skew part).
            let alpha = so3::vee(&am.transpose());
            let tr = am.trace();
            let m = (am + am.transpose()) * c::<T>(0.5);
            (alpha, tr, m - Matrix3::identity() * tr)
        };
        let (a0, _, m0) = parts(&self.p[0], rot_x);
        let (b0, _, n0) = parts(&self.q[0], rot_y);
        let mut sx = a0 * two;
        let mut sy = b0 * two;
        let mut haa = m0;
        let mut hbb = n0;
        let mut hab = Matrix3::zeros();
        for i in 0..18 {
            let (ai, trx, mi) = parts(&self.p[i + 1], rot_x);
            let (bi, try_, ni) = parts(&self.q[i + 1], rot_y);
            let lam = self.lambda[i];
            let gamma = trx + try_;
            sx += ai * (two * lam * gamma);
            sy += bi * (two * lam * gamma);
            if with_hessian {
                haa += (ai * ai.transpose() * four + mi * gamma) * lam;
                hbb += (bi * bi.transpose() * four + ni * gamma) * lam;
                hab += ai * bi.transpose() * (four * lam);
            }
        }
        let gradient = Vector6::new(sx.x, sx.y, sx.z, sy.x, sy.y, sy.z);
        let mut hessian = Matrix6::zeros();
        if with_hessian {
            hessian.fixed_view_mut::<3, 3>(0, 0).copy_from(&((haa + haa.transpose()) * c::<T>(0.5)));
            hessian.fixed_view_mut::<3, 3>(3, 3).copy_from(&((hbb + hbb.transpose()) * c::<T>(0.5)));
            hessian.fixed_view_mut::<3, 3>(0, 3).copy_from(&hab);
            hessian.fixed_view_mut::<3, 3>(3, 0).copy_from(&hab.transpose());
        }
        Local { gradient, hessian }
    }

    /// The gradient (A.3.3) of `J(R_X·Exp(ω_X), R_Y·Exp(ω_Y))` at `ω = 0`, order `(ω_X, ω_Y)`.
    pub fn gradient(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>) -> Vector6<T> {
        self.local(rot_x, rot_y, false).gradient
    }

    /// The Hessian (A.3.4, with the corrected sign and the `M₀`, `N₀` terms outside the sum) of
    /// `J(R_X·Exp(ω_X), R_Y·Exp(ω_Y))` at `ω = 0`.
    pub fn hessian(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>) -> Matrix6<T> {
        self.local(rot_x, rot_y, true).hessian
    }

    /// The bound `c ≥ |φ''(t)|` for all `t`, along `φ(t) = J(R_X·Exp(ω_X t), R_Y·Exp(ω_Y t))` (App. A.4), with
    /// `W_X = [ω_X]` and `W_Y = [ω_Y]`:
    /// `c = |λ|max·(‖W_X‖_F² + ‖W_Y‖_F²) + √6·|λ|max·√(‖W_X²‖_F² + ‖W_Y²‖_F²) + √3·(‖P₀R_X W_X²‖_F + ‖Q₀R_Y W_Y²‖_F)`.
    pub fn step_bound(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>, direction: &Vector6<T>) -> T {
        let wx = so3::hat(&direction.fixed_rows::<3>(0).into_owned());
        let wy = so3::hat(&direction.fixed_rows::<3>(3).into_owned());
        let (wx2, wy2) = (wx * wx, wy * wy);
        let lam = self.lambda_abs_max;
        lam * (wx.norm_squared() + wy.norm_squared())
            + c::<T>(6.0).sqrt() * lam * (wx2.norm_squared() + wy2.norm_squared()).sqrt()
            + c::<T>(3.0).sqrt() * ((self.p[0] * rot_x * wx2).norm() + (self.q[0] * rot_y * wy2).norm())
    }

    /// A certificate of global optimality by Lagrangian duality: the smallest eigenvalue of the Lagrangian's
    /// Hessian at `(R_X, R_Y)`, relative to the problem's scale. `J = c + f̃ᵀr + ½rᵀH̃r` in `r = [vec R_X; vec R_Y]`
    /// is homogenised with `t² = 1` and the constraints relaxed to `R_kᵀR_k = I` (O(3)): at a critical point the
    /// multipliers are `Λ_k = sym(R_kᵀ·mat((H̃r + f̃)_k))` and `μ = 2c + f̃ᵀr`, and when
    /// `Q = [[H̃ − diag(Λ_X⊗I₃, Λ_Y⊗I₃), f̃], [f̃ᵀ, 2c − μ]] ⪰ 0` every feasible point has
    /// `J = ½r̃ᵀQr̃ + ½(tr Λ_X + tr Λ_Y + μ) ≥ J(R_X, R_Y)`: the point is a global minimiser over SO(3)×SO(3), and no
    /// random start can find a lower one. A negative value beyond rounding means only that this test is silent
    /// (the relaxation is not tight there), not that the point is not the global minimiser.
    pub fn dual_certificate(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>) -> Option<T> {
        let mut r = SVector::<T, 18>::zeros();
        r.fixed_rows_mut::<9>(0).copy_from_slice(rot_x.as_slice());
        r.fixed_rows_mut::<9>(9).copy_from_slice(rot_y.as_slice());
        let mut f = SVector::<T, 18>::zeros();
        f.fixed_rows_mut::<9>(0).copy_from_slice(self.p[0].transpose().as_slice());
        f.fixed_rows_mut::<9>(9).copy_from_slice(self.q[0].transpose().as_slice());
        let mut h = SMatrix::<T, 18, 18>::zeros();
        for i in 0..18 {
            let mut v = SVector::<T, 18>::zeros();
            v.fixed_rows_mut::<9>(0).copy_from_slice(self.p[i + 1].transpose().as_slice());
            v.fixed_rows_mut::<9>(9).copy_from_slice(self.q[i + 1].transpose().as_slice());
            h += v * v.transpose() * self.lambda[i];
        }
        let g = h * r + f;
        let mut q = SMatrix::<T, 19, 19>::zeros();
        q.fixed_view_mut::<18, 18>(0, 0).copy_from(&h);
        for (k, rot) in [(0usize, rot_x), (9, rot_y)] {
            let lambda = rot.transpose() * unvec(&g, k);
            let lambda = (lambda + lambda.transpose()) * c::<T>(0.5);
            // Λ⊗I₃ on the column-major vec: block (i, j) is Λ_ij·I₃.
            for i in 0..3 {
                for j in 0..3 {
                    for d in 0..3 {
                        q[(k + 3 * i + d, k + 3 * j + d)] -= lambda[(i, j)];
                    }
                }
            }
        }
        q.fixed_view_mut::<18, 1>(0, 18).copy_from(&f);
        q.fixed_view_mut::<1, 18>(18, 0).copy_from(&f.transpose());
        q[(18, 18)] = -f.dot(&r);
        let scale = self.lambda_abs_max + f.norm() + self.constant.abs();
        let eig = nalgebra::SymmetricEigen::try_new(q, T::default_epsilon(), 10_000)?;
        let min = eig.eigenvalues.iter().fold(T::max_value().unwrap_or(T::one()), |m, v| m.min(*v));
        (scale > T::zero() && min.is_finite()).then(|| min / scale)
    }

    /// The optimal translations for given rotations, `[p_X; p_Y] = −H₂₂⁻¹(H₁₂ᵀη₁ + f₂)` (A.2.2).
    pub fn translations(&self, rot_x: &Matrix3<T>, rot_y: &Matrix3<T>) -> (Vector3<T>, Vector3<T>) {
        let mut eta1 = SVector::<T, 18>::zeros();
        eta1.fixed_rows_mut::<9>(0).copy_from_slice(rot_x.as_slice());
        eta1.fixed_rows_mut::<9>(9).copy_from_slice(rot_y.as_slice());
        let p = -(self.trans_gain * eta1 + self.trans_offset);
        (p.fixed_rows::<3>(0).into_owned(), p.fixed_rows::<3>(3).into_owned())
    }

    /// Algorithm 1: local descent from `(R_X, R_Y)` with the strictly descending step `t* = −φ'(0)/c` (3.3.14),
    /// `c` from [`Problem::step_bound`], updates `R ← R·Exp(ω·t*)` (3.3.15)–(3.3.16), until the step is below
    /// `step_tolerance_rad` or `max_iterations` is reached.
    pub fn descend(
        &self,
        start_x: &UnitQuaternion<T>,
        start_y: &UnitQuaternion<T>,
        config: &AxybConfig<T>,
    ) -> LocalRun<T> {
        let (mut qx, mut qy) = (*start_x, *start_y);
        let mut converged = false;
        let mut iterations = 0;
        let newton = config.direction == Direction::Newton;
        let j_tol = c::<T>(64.0) * T::default_epsilon() * self.cost_scale;
        while iterations < config.max_iterations {
            let (rx, ry) = (rotation_matrix(&qx), rotation_matrix(&qy));
            let l = self.local(&rx, &ry, newton);
            let g = l.gradient;
            if !g.iter().all(|v| v.is_finite()) {
                break;
            }
            iterations += 1;
            let mut d = -g;
            let mut positive_definite = false;
            if newton {
                if let Some(chol) = cholesky_lower(&l.hessian) {
                    d = -cholesky_solve(&chol, &g);
                    positive_definite = true;
                }
            }
            if positive_definite && config.newton_polish && d.norm() < c(POLISH_RADIUS_RAD) {
                // Near a strict minimum: the full Newton step, kept only if J does not rise (beyond rounding)
                // and the gradient shrinks; this turns the linear rate of the bounded step into a quadratic one.
                let (nx, ny) = Self::stepped(&qx, &qy, &d);
                let (nrx, nry) = (rotation_matrix(&nx), rotation_matrix(&ny));
                let g_new = self.gradient(&nrx, &nry);
                if self.cost(&nrx, &nry) <= self.cost(&rx, &ry) + j_tol && g_new.norm() < g.norm() {
                    (qx, qy) = (nx, ny);
                    if d.norm() < config.step_tolerance_rad {
                        converged = true;
                        break;
                    }
                    continue;
                }
            }
            let slope = g.dot(&d);
            let bound = self.step_bound(&rx, &ry, &d);
            if slope == T::zero() || !(bound > T::zero() && bound.is_finite()) {
                converged = true;
                break;
            }
            let step = d * (-slope / bound);
            (qx, qy) = Self::stepped(&qx, &qy, &step);
            if step.norm() < config.step_tolerance_rad {
                converged = true;
                break;
            }
        }
        let cost = self.cost(&rotation_matrix(&qx), &rotation_matrix(&qy));
        LocalRun { rot_x: qx, rot_y: qy, cost, iterations, converged }
    }

    /// `(R_X·Exp(ω_X), R_Y·Exp(ω_Y))` (3.3.15)–(3.3.16), renormalised.
    fn stepped(
        qx: &UnitQuaternion<T>,
        qy: &UnitQuaternion<T>,
        step: &Vector6<T>,
    ) -> (UnitQuaternion<T>, UnitQuaternion<T>) {
        let (step_x, step_y) = (step.fixed_rows::<3>(0).into_owned(), step.fixed_rows::<3>(3).into_owned());
        (
            UnitQuaternion::new_normalize((qx * so3::exp(&step_x)).into_inner()),
            UnitQuaternion::new_normalize((qy * so3::exp(&step_y)).into_inner()),
        )
    }

    /// `X` and `Y` from their rotations, with the optimal translations (A.2.2).
    pub fn poses(&self, rot_x: &UnitQuaternion<T>, rot_y: &UnitQuaternion<T>) -> (Isometry3<T>, Isometry3<T>) {
        let (px, py) = self.translations(&rotation_matrix(rot_x), &rotation_matrix(rot_y));
        (Isometry3::from_parts(Translation3::from(px), *rot_x), Isometry3::from_parts(Translation3::from(py), *rot_y))
    }
}
