//! Two-frame calibration `A_i·X = Y·B_i` on SE(3) (\[Kang18\] Ch. 3; Ha, Kang and Park, IEEE TIE 63(4), 2016).
//!
//! Given `N ≥ 3` pairs of rigid motions `(A_i, B_i)`, find the constant rigid motions `X` and `Y` with
//! `A_i·X = Y·B_i`. In robot–world/hand–eye calibration `A_i = cam_from_world` (a calibration target seen by the
//! camera) and `B_i = gripper_from_base` (the robot's forward kinematics, inverted); then `X = world_from_base` and
//! `Y = cam_from_gripper`. This is the convention of OpenCV's `calibrateRobotWorldHandEye`.
//!
//! The objective is `½·Σ ‖A_i·X − Y·B_i‖²` with `‖P − Q‖² = ‖R_P − R_Q‖_F² + ζ·‖p_P − p_Q‖²` (Eq. (3.3.7)),
//! `ζ` = [`AxybConfig::translation_weight`] (units: rotation Frobenius per length², ζ = 1 with metres in the
//! thesis).
//!
//! # Algorithm
//!
//! 1. [`Problem::new`]: the objective is quadratic in `η = [vec R_X; vec R_Y; p_X; p_Y]` (column-major `vec`).
//!    The translations are eliminated in closed form (Eq. (A.2.2)), which leaves the 18×18 quadratic form `H̃`
//!    whose eigen-decomposition gives `J(R_X, R_Y) = ½·Σ λ_i·(tr(P_i R_X) + tr(Q_i R_Y))² + tr(P₀ R_X) +
//!    tr(Q₀ R_Y) + c` (Eq. (3.3.9)): one evaluation of the cost, its gradient and its Hessian is independent of
//!    `N`.
//! 2. [`initial_guess`]: Park and Martin's closed form (Eqs. (3.3.10)–(3.3.11)), projected onto SO(3) (the polar
//!    factor can have `det = −1` at high noise; errata of the digest, item 5).
//! 3. [`Problem::descend`]: local geometric descent on SO(3)×SO(3) with right perturbations
//!    `R ← R·Exp(ω·t)` (Eqs. (3.3.15)–(3.3.16)), the analytic gradient (A.3.3), the Hessian (A.3.4) **with the
//!    corrected sign and the `M₀`, `N₀` terms outside the sum**, Newton direction (3.3.18) when the Hessian is
//!    positive definite and steepest descent (3.3.17) otherwise, and the strictly descending step `t* = −φ'(0)/c`
//!    (Eq. (3.3.14)) with the bound `c ≥ |φ''|` of App. A.4 (not the dimensionally inconsistent one of
//!    Sec. 3.3.3.2). Every iteration lowers `J`, and a run never leaves the basin it starts in.
//! 4. [`solve`] with [`Method::Global`]: the multistart search of Sec. 3.4 (Algorithm 3): batches of starts drawn
//!    uniformly on SO(3)×SO(3) by the subgroup algorithm (Algorithm 2, with the reflection fixed:
//!    `R = −(I − 2xxᵀ)·Rx(θ)`), a local descent from each, minimisers told apart by their geodesic distance, and
//!    the Bayesian stopping rules (3.4.20) and (3.4.21) of Rinnooy Kan and Timmer, both required. The local run
//!    from the initial guess is a candidate too, so the global result is never worse than the local one.
//!
//! # Input checks
//!
//! Pairs are validated before anything is computed: equal lengths, at least [`MIN_PAIRS`], finite entries, unit
//! quaternions, and motion that determines the solution: the relative rotations must not all share one axis
//! ([`AxybError::DegenerateMotion`], measured by [`AxybSolution::axis_spread`]), and the translations must be
//! determined (Prop. 3.4's rank condition). Use [`pose_from_matrix`] to check 4×4 matrices for rigidity.
//!
//! The whole module is `no_std` and allocates nothing. On a Cortex-M4F in f32 a global solve of 12 pairs took
//! 39.2 million instructions and 21.6 KB of stack (`examples/firmware`, feature `axyb`); on a desktop in f64 a
//! local solve takes 40–170 µs and a global one 0.8–2.9 ms (`cargo bench --bench axyb`).

use core::fmt;

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};

pub use crate::lie::se3::{pose_from_matrix, RigidityError};
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, Real};

/// The fewest pairs with which `A_i·X = Y·B_i` can have a unique solution (Props. 3.2 and 3.4).
pub const MIN_PAIRS: usize = 3;

/// How many distinct local minima the global search keeps (the best ones by cost). The objective of a
/// calibration problem has a handful; finding more than this cancels the certification.
pub const MAX_MINIMA: usize = 32;

/// The most re-solves with a re-estimated translation weight ([`AxybConfig::estimate_translation_weight`]).
pub const MAX_REWEIGHTS: usize = 4;

/// Radius (rad) of the Newton polish ([`AxybConfig::newton_polish`]).
const POLISH_RADIUS_RAD: f64 = 0.3;

/// Which of the two input sequences an error refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The `A_i`.
    A,
    /// The `B_i`.
    B,
}

impl fmt::Display for Side {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Side::A => "A",
            Side::B => "B",
        })
    }
}

/// Why a calibration could not be computed. The problem is never solved silently wrong: every case that would
/// make the answer arbitrary is one of these.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxybError {
    /// `A` and `B` have different lengths.
    LengthMismatch {
        /// Number of `A_i`.
        a: usize,
        /// Number of `B_i`.
        b: usize,
    },
    /// Fewer than [`MIN_PAIRS`] pairs.
    TooFewPairs {
        /// Number of pairs given.
        pairs: usize,
    },
    /// A pose has a non-finite entry.
    NonFinite {
        /// Which sequence.
        side: Side,
        /// Index of the pose.
        index: usize,
    },
    /// A pose's rotation is not a unit quaternion (or, from a matrix, not a rotation).
    NotRigid {
        /// Which sequence.
        side: Side,
        /// Index of the pose.
        index: usize,
    },
    /// The relative rotations (nearly) share one axis, so a rotation about it is undetermined (Prop. 3.1), or the
    /// translations are undetermined (rank condition of Prop. 3.4). `axis_spread` is
    /// [`AxybSolution::axis_spread`]; [`AxybConfig::min_axis_spread`] is the threshold.
    DegenerateMotion {
        /// Ratio of the second to the first singular value of the relative-rotation scatter (0 when every motion
        /// is about one axis, 1 for an isotropic spread).
        axis_spread: f64,
    },
    /// A configuration value is out of its range; the name says which.
    InvalidConfig(&'static str),
    /// An eigen- or singular-value decomposition did not converge (does not happen for finite input).
    NumericalFailure,
}

impl fmt::Display for AxybError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            AxybError::LengthMismatch { a, b } => write!(f, "A has {a} poses but B has {b}"),
            AxybError::TooFewPairs { pairs } => {
                write!(f, "{pairs} pairs given; AX = YB needs at least {MIN_PAIRS} with rotations about different axes")
            }
            AxybError::NonFinite { side, index } => write!(f, "{side}[{index}] has a non-finite entry"),
            AxybError::NotRigid { side, index } => write!(f, "{side}[{index}] is not a rigid motion"),
            AxybError::DegenerateMotion { axis_spread } => write!(
                f,
                "degenerate motion: the relative rotations nearly share one axis (axis spread {axis_spread:.3e}), \
                 so X and Y are not determined; add motions about other axes"
            ),
            AxybError::InvalidConfig(what) => write!(f, "invalid configuration: {what}"),
            AxybError::NumericalFailure => f.write_str("a matrix decomposition did not converge"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AxybError {}

/// Search direction of the local descent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Newton's direction (3.3.18) where the Hessian is positive definite, steepest descent elsewhere.
    Newton,
    /// Steepest descent (3.3.17) throughout.
    SteepestDescent,
}

/// Which algorithm [`solve`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Algorithm 1: one local descent from the initial guess (3.3.10)–(3.3.11).
    Local,
    /// Algorithm 3: the stochastic global search, plus the local run from the initial guess.
    Global,
}

/// Settings of the global search (Sec. 3.4). The thesis gives none of these values; the defaults are ours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalSearch<T> {
    /// Seed of the sampler (SplitMix64): equal seeds give equal results.
    pub seed: u64,
    /// Uniform starts drawn per batch; the stopping rules are checked after each batch. Default 5.
    pub batch_size: usize,
    /// Budget of uniform starts; reaching it without meeting the rules leaves the result uncertified.
    /// Default 200.
    pub max_samples: usize,
    /// `ε` of rule (3.4.20): stop when the posterior expected number of minima is below `w + ε`. Default 0.5.
    pub expected_minima_slack: T,
    /// `δ` of rule (3.4.21): stop when the posterior expected relative size of the unobserved basins is below
    /// `δ`. Default 0.01.
    pub unobserved_basin_fraction: T,
    /// Two local minimisers are the same when `d(R_X, R_X') + d(R_Y, R_Y')` (geodesic, rad) is below this.
    /// Default 1e-4.
    pub same_minimum_rad: T,
}

/// Settings of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxybConfig<T> {
    /// `ζ` of Eq. (3.3.7), the weight of squared translation errors against squared rotation (Frobenius)
    /// errors; 1 in the thesis with metres. Default 1. With `estimate_translation_weight` it is the first
    /// solve's weight.
    pub translation_weight: T,
    /// Re-estimate `ζ` from the residuals and solve again ([`solve`]). Default true; false is the thesis's
    /// algorithm.
    pub estimate_translation_weight: bool,
    /// Search direction of the local descent. Default [`Direction::Newton`].
    pub direction: Direction,
    /// Iteration cap of one local descent. Default 2000.
    pub max_iterations: usize,
    /// Near a strict minimum (Hessian positive definite, Newton step shorter than 0.3 rad), try the full Newton
    /// step first and keep it when `J` does not rise and `‖∇J‖` falls; otherwise (and always when false) take
    /// the strictly descending step of (3.3.14). Default true: it reaches rounding-level accuracy in a few
    /// iterations where the bounded step converges linearly. Only with [`Direction::Newton`].
    pub newton_polish: bool,
    /// A local descent has converged when its step is shorter than this (rad, on SO(3)×SO(3)). Default 1e-12
    /// for f64 (`√ε`-scaled for f32: 1e-5).
    pub step_tolerance_rad: T,
    /// The input is rejected as degenerate when [`AxybSolution::axis_spread`] is below this. Default 0.02: the
    /// rotations about the second axis must carry at least 2% of the motion.
    pub min_axis_spread: T,
    /// Settings of the global search.
    pub global: GlobalSearch<T>,
}

impl<T: Real> Default for AxybConfig<T> {
    fn default() -> Self {
        let step = if T::sqrt_eps() > c(1e-6) { c(1e-5) } else { c(1e-12) };
        AxybConfig {
            translation_weight: T::one(),
            estimate_translation_weight: true,
            direction: Direction::Newton,
            max_iterations: 2000,
            newton_polish: true,
            step_tolerance_rad: step,
            min_axis_spread: c(0.02),
            global: GlobalSearch {
                seed: 0,
                batch_size: 5,
                max_samples: 200,
                expected_minima_slack: c(0.5),
                unobserved_basin_fraction: c(0.01),
                same_minimum_rad: c(1e-4),
            },
        }
    }
}

impl<T: Real> AxybConfig<T> {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), AxybError> {
        let positive = |x: T| x > T::zero() && x.is_finite();
        if !positive(self.translation_weight) {
            return Err(AxybError::InvalidConfig("translation_weight must be positive and finite"));
        }
        if self.max_iterations == 0 {
            return Err(AxybError::InvalidConfig("max_iterations must be at least 1"));
        }
        if !positive(self.step_tolerance_rad) {
            return Err(AxybError::InvalidConfig("step_tolerance_rad must be positive and finite"));
        }
        if !(self.min_axis_spread >= T::zero() && self.min_axis_spread < T::one()) {
            return Err(AxybError::InvalidConfig("min_axis_spread must be in [0, 1)"));
        }
        let g = &self.global;
        if g.batch_size == 0 || g.max_samples < g.batch_size {
            return Err(AxybError::InvalidConfig("global: need 1 <= batch_size <= max_samples"));
        }
        if !positive(g.expected_minima_slack) {
            return Err(AxybError::InvalidConfig("global: expected_minima_slack must be positive"));
        }
        if !(g.unobserved_basin_fraction > T::zero() && g.unobserved_basin_fraction < T::one()) {
            return Err(AxybError::InvalidConfig("global: unobserved_basin_fraction must be in (0, 1)"));
        }
        if !positive(g.same_minimum_rad) {
            return Err(AxybError::InvalidConfig("global: same_minimum_rad must be positive"));
        }
        Ok(())
    }
}

/// Validation errors of a calibration on a set of pairs (Eqs. (3.6.22)–(3.6.23)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residuals<T> {
    /// `E_geod = (1/N)·Σ ‖Log(R_A R_X (R_Y R_B)⁻¹)‖`, rad (3.6.22).
    pub mean_rotation_rad: T,
    /// `E_t = (1/N)·Σ ‖R_A p_X + p_A − R_Y p_B − p_Y‖`, in the input's length unit (3.6.23).
    pub mean_translation: T,
}

/// The result of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxybSolution<T: Real> {
    /// `X` of `A_i·X = Y·B_i`.
    pub x: Isometry3<T>,
    /// `Y` of `A_i·X = Y·B_i`.
    pub y: Isometry3<T>,
    /// The objective `½·Σ ‖A_i·X − Y·B_i‖²` (3.3.7) at the solution, evaluated on the pairs with the weight
    /// [`AxybSolution::translation_weight`].
    pub cost: T,
    /// The weight `ζ` of the final solve: [`AxybConfig::translation_weight`], or the estimated one.
    pub translation_weight: T,
    /// Iterations of the local descent that ended at the solution.
    pub iterations: usize,
    /// Iterations of all local descents together.
    pub total_iterations: usize,
    /// Whether that local descent met the step tolerance (rather than the iteration cap).
    pub converged: bool,
    /// The algorithm that ran.
    pub method: Method,
    /// Uniform starts drawn by the global search (0 for [`Method::Local`]).
    pub samples: usize,
    /// Distinct local minima found by those starts, `w` of (3.4.20)–(3.4.21) (0 for [`Method::Local`]).
    pub local_minima: usize,
    /// Whether the global search stopped by its Bayesian rules (3.4.20) and (3.4.21), rather than by its sample
    /// budget. Always false for [`Method::Local`].
    pub certified: bool,
    /// The cost (3.3.7) reached by the local descent from the initial guess.
    pub initial_guess_cost: T,
    /// Whether the global search found a lower minimum than the local descent from the initial guess.
    pub improved_on_initial_guess: bool,
    /// How well the motion determines the rotations: the smaller, over the `X` and `Y` sides, of the ratio of the
    /// second to the first singular value of the relative-rotation scatter of Eqs. (3.3.10)–(3.3.11).
    pub axis_spread: T,
    /// Eigenvalues of the Hessian (A.3.4) of `J` at the solution, ascending: all positive at a strict minimum;
    /// the smallest over the largest says how well the rotations are determined.
    pub hessian_eigenvalues: Vector6<T>,
    /// Validation errors (3.6.22)–(3.6.23) on the input pairs.
    pub residuals: Residuals<T>,
}

/// Checks the pairs: lengths, count, finiteness, unit quaternions.
fn check_pairs<T: Real>(a: &[Isometry3<T>], b: &[Isometry3<T>]) -> Result<(), AxybError> {
    if a.len() != b.len() {
        return Err(AxybError::LengthMismatch { a: a.len(), b: b.len() });
    }
    if a.len() < MIN_PAIRS {
        return Err(AxybError::TooFewPairs { pairs: a.len() });
    }
    let unit_tol = c::<T>(1e-6).max(c::<T>(64.0) * T::default_epsilon());
    for (side, poses) in [(Side::A, a), (Side::B, b)] {
        for (index, pose) in poses.iter().enumerate() {
            let q = pose.rotation.quaternion();
            let finite = q.coords.iter().chain(pose.translation.vector.iter()).all(|v| v.is_finite());
            if !finite {
                return Err(AxybError::NonFinite { side, index });
            }
            if (q.norm() - T::one()).abs() > unit_tol {
                return Err(AxybError::NotRigid { side, index });
            }
        }
    }
    Ok(())
}

fn to_f64<T: Real>(x: T) -> f64 {
    x.to_subset().unwrap_or(f64::NAN)
}

fn rotation_matrix<T: Real>(q: &UnitQuaternion<T>) -> Matrix3<T> {
    q.to_rotation_matrix().into_inner()
}

/// Ratio of the second to the first singular value (0 when all are zero).
fn spread<T: Real>(s: &Vector3<T>) -> T {
    let mut s = [s[0], s[1], s[2]];
    s.sort_unstable_by(|x, y| y.partial_cmp(x).unwrap_or(core::cmp::Ordering::Equal));
    if s[0] > T::zero() {
        s[1] / s[0]
    } else {
        T::zero()
    }
}

/// Park and Martin's initial guess (Eqs. (3.3.10)–(3.3.11)) with reference pair `k = 0`, projected onto SO(3),
/// and the axis spread of the motion (see [`AxybSolution::axis_spread`]).
///
/// `R_X` maximises `Σ α_iᵀ R_X β_i` with `[α_i] = Log(R_{A0}ᵀ R_{Ai})`, `[β_i] = Log(R_{B0}ᵀ R_{Bi})`
/// (`R_X β_i = α_i` without noise); `R_Y` likewise with `[α̃_i] = Log(R_{A0} R_{Ai}ᵀ)`, `[β̃_i] = Log(R_{B0} R_{Bi}ᵀ)`.
pub fn initial_guess<T: Real>(
    a: &[Isometry3<T>],
    b: &[Isometry3<T>],
) -> Result<(UnitQuaternion<T>, UnitQuaternion<T>, T), AxybError> {
    check_pairs(a, b)?;
    let (qa0, qb0) = (a[0].rotation, b[0].rotation);
    let mut u = Matrix3::zeros();
    let mut v = Matrix3::zeros();
    for (ai, bi) in a.iter().zip(b).skip(1) {
        let alpha = so3::log(&(qa0.inverse() * ai.rotation));
        let beta = so3::log(&(qb0.inverse() * bi.rotation));
        u += beta * alpha.transpose();
        let alpha_t = so3::log(&(qa0 * ai.rotation.inverse()));
        let beta_t = so3::log(&(qb0 * bi.rotation.inverse()));
        v += beta_t * alpha_t.transpose();
    }
    // (3.3.10): R_X = (UᵀU)^(−1/2)·Uᵀ is the orthogonal polar factor of Uᵀ; projecting Uᵀ onto SO(3) gives it
    // whenever it is a rotation and the nearest rotation otherwise.
    let (rx, s_u) = so3::nearest_rotation(&u.transpose()).ok_or(AxybError::NumericalFailure)?;
    let (ry, s_v) = so3::nearest_rotation(&v.transpose()).ok_or(AxybError::NumericalFailure)?;
    let axis_spread = spread(&s_u).min(spread(&s_v));
    let to_q = |r: Matrix3<T>| UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok((to_q(rx), to_q(ry), axis_spread))
}

/// The objective (3.3.7), `½·Σ (‖R_A R_X − R_Y R_B‖_F² + ζ·‖R_A p_X + p_A − R_Y p_B − p_Y‖²)`, on the pairs.
pub fn full_cost<T: Real>(a: &[Isometry3<T>], b: &[Isometry3<T>], x: &Isometry3<T>, y: &Isometry3<T>, zeta: T) -> T {
    let (rx, ry) = (rotation_matrix(&x.rotation), rotation_matrix(&y.rotation));
    let mut sum = T::zero();
    for (ai, bi) in a.iter().zip(b) {
        let d_rot = rotation_matrix(&ai.rotation) * rx - ry * rotation_matrix(&bi.rotation);
        let d_p = (ai * x).translation.vector - (y * bi).translation.vector;
        sum += d_rot.norm_squared() + zeta * d_p.norm_squared();
    }
    sum * c(0.5)
}

/// The validation errors (3.6.22)–(3.6.23) of `(X, Y)` on the pairs.
pub fn residuals<T: Real>(a: &[Isometry3<T>], b: &[Isometry3<T>], x: &Isometry3<T>, y: &Isometry3<T>) -> Residuals<T> {
    let mut rot = T::zero();
    let mut trans = T::zero();
    for (ai, bi) in a.iter().zip(b) {
        let (left, right) = (ai * x, y * bi);
        rot += so3::log(&(left.rotation * right.rotation.inverse())).norm();
        trans += (left.translation.vector - right.translation.vector).norm();
    }
    let n: T = c(a.len().max(1) as f64);
    Residuals { mean_rotation_rad: rot / n, mean_translation: trans / n }
}

/// Algorithm 2 of \[Kang18\] (the subgroup algorithm), corrected: maps three numbers uniform in `[0, 1)` to a
/// rotation distributed uniformly (Haar) on SO(3). `θ = 2π·u₁`, `v ∈ S²` from `(u₂, u₃)` (`z = 2u₂ − 1`,
/// azimuth `2π·u₃`), `x = (e₁ − v)/‖e₁ − v‖` and `R = −(I − 2xxᵀ)·Rx(θ)` (Eq. (3.4.19) with the sign that makes
/// it a rotation; as printed it is a reflection).
pub fn uniform_rotation<T: Real>(u1: T, u2: T, u3: T) -> UnitQuaternion<T> {
    let two_pi = T::two_pi();
    let theta = two_pi * u1;
    let z = c::<T>(2.0) * u2 - T::one();
    let rho = (T::one() - z * z).max(T::zero()).sqrt();
    let az = two_pi * u3;
    let v = Vector3::new(rho * az.cos(), rho * az.sin(), z);
    let d = Vector3::x() - v;
    let n = d.norm();
    let (s, co) = theta.sin_cos();
    let rx = Matrix3::new(T::one(), T::zero(), T::zero(), T::zero(), co, -s, T::zero(), s, co);
    if n < T::sqrt_eps() {
        // v = e₁: the reflection is about e₁ and −(I − 2e₁e₁ᵀ) = diag(1, −1, −1) = Rx(π).
        let flip = Matrix3::new(
            T::one(),
            T::zero(),
            T::zero(),
            T::zero(),
            -T::one(),
            T::zero(),
            T::zero(),
            T::zero(),
            -T::one(),
        );
        return UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(flip * rx));
    }
    let x = d / n;
    let householder = Matrix3::identity() - x * x.transpose() * c::<T>(2.0);
    let r = -(householder * rx);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r))
}

/// Stopping rule (3.4.20): the posterior expected number of local minima, `w·(N − 1)/(N − w − 2)`, is below
/// `w + ε`, after `N` starts found `w` distinct minima. False while `N ≤ w + 2` (the expectation is unbounded).
pub fn expected_minima_rule(w: usize, n: usize, eps: f64) -> bool {
    if n <= w + 2 {
        return false;
    }
    let (w, n) = (w as f64, n as f64);
    w * (n - 1.0) / (n - w - 2.0) < w + eps
}

/// Stopping rule (3.4.21): the posterior expected relative size of the unobserved basins,
/// `w·(w + 1)/(N·(N − 1))`, is below `δ`.
pub fn unobserved_basin_rule(w: usize, n: usize, delta: f64) -> bool {
    if n < 2 {
        return false;
    }
    let (w, n) = (w as f64, n as f64);
    w * (w + 1.0) / (n * (n - 1.0)) < delta
}

/// The column-major `vec` of a 3×3 matrix written at `offset` of an 18-vector, read back as a matrix.
fn unvec<T: Real>(v: &SVector<T, 18>, offset: usize) -> Matrix3<T> {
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
            return Err(AxybError::InvalidConfig("translation_weight must be positive and finite"));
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
        let l22 = cholesky_lower(&h22).ok_or(AxybError::DegenerateMotion { axis_spread: 0.0 })?;
        let diag_min =
            (0..6).map(|i| l22[(i, i)] * l22[(i, i)]).fold(T::max_value().unwrap_or(T::one()), |m, v| m.min(v));
        if diag_min < T::sqrt_eps() * n * zeta {
            return Err(AxybError::DegenerateMotion { axis_spread: 0.0 });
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

/// SplitMix64 (Steele, Lea and Flood, OOPSLA 2014): a small seeded generator for the sampler, so that the no_std
/// core needs no random-number crate.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    fn uniform<T: Real>(&mut self) -> T {
        c((self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64))
    }

    fn rotation<T: Real>(&mut self) -> UnitQuaternion<T> {
        let (u1, u2, u3) = (self.uniform(), self.uniform(), self.uniform());
        uniform_rotation(u1, u2, u3)
    }
}

/// A local minimum found by the global search, with the number of starts assigned to it.
#[derive(Clone, Copy)]
struct Minimum<T: Real> {
    run: LocalRun<T>,
    count: usize,
}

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
    if method == Method::Global {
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
        initial_guess_cost,
        improved_on_initial_guess,
        axis_spread,
        hessian_eigenvalues,
        residuals: residuals(a, b, &x, &y),
    })
}
