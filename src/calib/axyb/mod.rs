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
//! 5. Before drawing any start, [`Problem::dual_certificate`] (ours, not the thesis's): the Lagrangian of the
//!    problem relaxed to O(3)×O(3) and homogenised, with the multipliers of the first-order conditions at the local
//!    minimum, is positive semi-definite there only if that minimum is global; then no start is drawn
//!    ([`GlobalSearch::dual_certificate`], [`AxybSolution::dual_certified`]). The random starts cost 5–40× the
//!    local solve; the certificate is one 19×19 eigen-decomposition and holds in nearly every solve at the noise
//!    of real calibrations (`tests/axyb.rs`: all of 120 default solves at γ ≤ 0.1, and at γ = 0.2 it is silent
//!    at every local minimum the sampling beats).
//!
//! # Input checks
//!
//! Pairs are validated before anything is computed: equal lengths, at least [`MIN_PAIRS`], finite entries, unit
//! quaternions, and motion that determines the solution: the relative rotations must not all share one axis
//! ([`AxybError::DegenerateMotion`], measured by [`AxybSolution::axis_spread`]), and the translations must be
//! determined (Prop. 3.4's rank condition). Use [`pose_from_matrix`] to check 4×4 matrices for rigidity.
//!
//! The whole module is `no_std` and allocates nothing. On a Cortex-M4F in f32 a global solve of 12 exact pairs
//! takes 1.65 million instructions and 21.7 KB of stack (`examples/firmware`, feature `axyb`; 39.2 million before
//! the dual certificate spared its random starts); on a desktop in f64 see `cargo bench --bench axyb` and
//! BENCHMARKS.md.

use core::fmt;

use nalgebra::{
    Isometry3, Matrix3, Matrix6, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};

pub use crate::lie::se3::{pose_from_matrix, RigidityError};
pub use crate::ConfigError;

mod global_search;
mod problem;
mod solve;

use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, Real};
pub use global_search::{expected_minima_rule, uniform_rotation, unobserved_basin_rule};
use global_search::{Minimum, SplitMix64};
pub use problem::{LocalRun, Problem};
pub use solve::solve;

/// \[Hol08\] Algorithm 6.3 on the same pairs: the closed form of Theorems 5.3 and 5.1 with covariances (see
/// [`crate::calib::hol::hand_eye`]), for comparison with [`solve`] or as its starting point.
pub use crate::calib::hol::hand_eye as hand_eye_hol;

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
    /// The relative rotations (nearly) share one axis, so a rotation about it is undetermined (Prop. 3.1).
    /// `axis_spread` is [`AxybSolution::axis_spread`]; [`AxybConfig::min_axis_spread`] is the threshold.
    DegenerateMotion {
        /// Ratio of the second to the first singular value of the relative-rotation scatter (0 when every motion
        /// is about one axis, 1 for an isotropic spread).
        axis_spread: f64,
    },
    /// The translations are undetermined: the rank condition of Prop. 3.4 fails, the block `H₂₂ = ζ·Σ [R_A, −I]ᵀ
    /// [R_A, −I]` of the quadratic form is (numerically) singular.
    UndeterminedTranslation {
        /// The smallest squared pivot of the Cholesky factor of `H₂₂` relative to its scale `N·ζ` (0 when the
        /// factorisation fails).
        relative_pivot: f64,
        /// The threshold it must reach, `√ε` of the scalar type.
        threshold: f64,
    },
    /// A configuration value is out of its range.
    Config(ConfigError),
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
            AxybError::UndeterminedTranslation { relative_pivot, threshold } => write!(
                f,
                "the translations are undetermined (Prop. 3.4): relative pivot {relative_pivot:.3e} below \
                 {threshold:.3e}; the rotations of A must not all be the same"
            ),
            AxybError::Config(e) => e.fmt(f),
            AxybError::NumericalFailure => f.write_str("a matrix decomposition did not converge"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AxybError {}

/// Search direction of the local descent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Direction {
    /// Newton's direction (3.3.18) where the Hessian is positive definite, steepest descent elsewhere.
    Newton,
    /// Steepest descent (3.3.17) throughout.
    SteepestDescent,
}

/// Which algorithm [`solve`] runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Method {
    /// Algorithm 1: one local descent from the initial guess (3.3.10)–(3.3.11).
    Local,
    /// Algorithm 3: the stochastic global search, plus the local run from the initial guess.
    Global,
}

/// Settings of the global search (Sec. 3.4). The thesis gives none of these values; the defaults are ours.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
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
    /// Skip the random starts when the local minimum reached from the initial guess (or the given start) carries
    /// a dual certificate of global optimality ([`AxybSolution::dual_certified`]). Default true; false runs the
    /// thesis's sampling whatever the certificate says.
    pub dual_certificate: bool,
}

/// The defaults of [`AxybConfig::default`]'s global search.
impl<T: Real> Default for GlobalSearch<T> {
    fn default() -> Self {
        AxybConfig::default().global
    }
}

/// Settings of the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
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
                dual_certificate: true,
            },
        }
    }
}

impl<T: Real> AxybConfig<T> {
    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), AxybError> {
        let positive = |x: T| x > T::zero() && x.is_finite();
        if !positive(self.translation_weight) {
            return Err(AxybError::Config(ConfigError { field: "translation_weight", requirement: "finite and > 0" }));
        }
        if self.max_iterations == 0 {
            return Err(AxybError::Config(ConfigError { field: "max_iterations", requirement: "at least 1" }));
        }
        if !positive(self.step_tolerance_rad) {
            return Err(AxybError::Config(ConfigError { field: "step_tolerance_rad", requirement: "finite and > 0" }));
        }
        if !(self.min_axis_spread >= T::zero() && self.min_axis_spread < T::one()) {
            return Err(AxybError::Config(ConfigError { field: "min_axis_spread", requirement: "in [0, 1)" }));
        }
        let g = &self.global;
        if g.batch_size == 0 || g.max_samples < g.batch_size {
            return Err(AxybError::Config(ConfigError {
                field: "global.batch_size",
                requirement: "at least 1 and at most global.max_samples",
            }));
        }
        if !positive(g.expected_minima_slack) {
            return Err(AxybError::Config(ConfigError {
                field: "global.expected_minima_slack",
                requirement: "finite and > 0",
            }));
        }
        if !(g.unobserved_basin_fraction > T::zero() && g.unobserved_basin_fraction < T::one()) {
            return Err(AxybError::Config(ConfigError {
                field: "global.unobserved_basin_fraction",
                requirement: "in (0, 1)",
            }));
        }
        if !positive(g.same_minimum_rad) {
            return Err(AxybError::Config(ConfigError {
                field: "global.same_minimum_rad",
                requirement: "finite and > 0",
            }));
        }
        Ok(())
    }
}

/// Validation errors of a calibration on a set of pairs (Eqs. (3.6.22)–(3.6.23)).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Residuals<T> {
    /// `E_geod = (1/N)·Σ ‖Log(R_A R_X (R_Y R_B)⁻¹)‖`, rad (3.6.22).
    pub mean_rotation_rad: T,
    /// `E_t = (1/N)·Σ ‖R_A p_X + p_A − R_Y p_B − p_Y‖`, in the input's length unit (3.6.23).
    pub mean_translation: T,
}

/// The result of [`solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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
    /// budget, or needed no sampling because its minimum is [`AxybSolution::dual_certified`]. Always false for
    /// [`Method::Local`].
    pub certified: bool,
    /// Whether the solution carries a certificate of global optimality by Lagrangian duality
    /// (`Problem::dual_certificate`: the Lagrangian of the O(3)-relaxed problem is positive semi-definite at it).
    /// Checked for [`Method::Global`] only (false for [`Method::Local`]).
    pub dual_certified: bool,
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
