//! The unscented transform on SO(3)×R³: the weights, the sigma points and the weighted intrinsic mean of
//! rotations (\[Kang18\] Sec. 4.2, Eqs. (4.3.34)–(4.3.37), Algorithm 5, App. A.5).

use nalgebra::{Matrix6, UnitQuaternion, Vector3};

use super::filter::AttitudeState;
use crate::lie::so3;
use crate::linalg::cholesky_lower;
use crate::{c, Real};

/// Number of sigma points of the time update, `2·6 + 1` (\[Kang18\] Eqs. (4.3.34)–(4.3.37)).
pub const SIGMA_POINTS: usize = 13;

/// Derived coefficients of the unscented transform (\[Kang18\] Eqs. (A.5.13)–(A.5.14), N_x = 6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UkfWeights<T> {
    /// Sigma-point scale `γ = √(N_x + λ) = α·√6`.
    pub gamma: T,
    /// Mean weight of the centre point, `w_m⁰ = 1 − 1/α²`.
    pub mean_center: T,
    /// Covariance weight of the centre point, `w_c⁰ = w_m⁰ + 1 − α² + β`.
    pub cov_center: T,
    /// Weight of each of the 12 other points, `1/(12·α²)` for mean and covariance.
    pub other: T,
}

impl<T: Real> UkfWeights<T> {
    /// The weights for scaling `alpha` and prior parameter `beta`.
    pub fn new(alpha: T, beta: T) -> Self {
        let a2 = alpha * alpha;
        let mean_center = T::one() - T::one() / a2;
        Self {
            gamma: alpha * c::<T>(6.0).sqrt(),
            mean_center,
            cov_center: mean_center + T::one() - a2 + beta,
            other: T::one() / (c::<T>(12.0) * a2),
        }
    }
}

/// The rotation and bias parts of the 13 sigma points.
pub type SigmaPoints<T> = ([UnitQuaternion<T>; SIGMA_POINTS], [Vector3<T>; SIGMA_POINTS]);

/// The 13 sigma points of a state: `(R̂, b̂)`, then `(Exp(±γ·s_i^R)·R̂, b̂ ± γ·s_i^b)` for the columns `s_i` of the
/// lower Cholesky factor of `P` (\[Kang18\] Eqs. (4.3.34)–(4.3.37), (4.2.3)). Fails if `P` is not positive definite.
pub fn sigma_points<T: Real>(state: &AttitudeState<T>, gamma: T) -> Option<SigmaPoints<T>> {
    Some(sigma_points_from_factor(state, &cholesky_lower(&state.covariance)?, gamma, None))
}

/// [`sigma_points`] from a known lower Cholesky factor `l` of the covariance.
/// The rotations are right-multiplied by `then` (`Exp(±γ·s)·R̂·then`), which saves a product per point when the
/// time update composes them with the same increment next.
pub(super) fn sigma_points_from_factor<T: Real>(
    state: &AttitudeState<T>,
    l: &Matrix6<T>,
    gamma: T,
    then: Option<&UnitQuaternion<T>>,
) -> SigmaPoints<T> {
    let base = then.map_or(state.world_from_body, |t| state.world_from_body * t);
    let mut rot = [base; SIGMA_POINTS];
    let mut bias = [state.gyro_bias_rps; SIGMA_POINTS];
    for i in 0..6 {
        let s = l.column(i) * gamma;
        let s_rot = Vector3::new(s[0], s[1], s[2]);
        let s_bias = Vector3::new(s[3], s[4], s[5]);
        // Columns 3–5 of the lower-triangular factor have no rotation part: those points keep R̂.
        if s_rot != Vector3::zeros() {
            // Exp(−a) is the conjugate of Exp(a), bit for bit.
            let e = so3::exp(&s_rot);
            rot[1 + i] = e * base;
            rot[7 + i] = e.conjugate() * base;
        }
        bias[1 + i] = state.gyro_bias_rps + s_bias;
        bias[7 + i] = state.gyro_bias_rps - s_bias;
    }
    (rot, bias)
}

/// The weighted intrinsic mean of rotations (\[Kang18\] Algorithm 5) and the deviations `Log(Z_i·T̂⁻¹)` of the
/// points from it. Starting from `rot[0]`, it repeats `T ← Exp(s)·T` with `s = Σ w_i·Log(Z_i·T⁻¹)` at most
/// `iterations` times. Near the mean the iteration contracts by about `σ²` per pass (`σ` the largest deviation:
/// the next pass would move `T` by about `‖s‖·σ²`), so it stops once `‖s‖·σ < √ε`, when the mean is exact to
/// `√ε·σ` and the deviations of that pass, re-centred by `s`, are those of the new mean to first order in `s`.
pub fn rotation_mean<T: Real>(
    rot: &[UnitQuaternion<T>; SIGMA_POINTS],
    weights: &UkfWeights<T>,
    iterations: u8,
) -> (UnitQuaternion<T>, [Vector3<T>; SIGMA_POINTS]) {
    let mut mean = rot[0];
    let mut deviations = [Vector3::zeros(); SIGMA_POINTS];
    let tolerance_sq = T::sqrt_eps() * T::sqrt_eps();
    for _ in 0..iterations {
        let inv = mean.inverse();
        for (d, z) in deviations.iter_mut().zip(rot.iter()) {
            *d = so3::log(&(z * inv));
        }
        let mut step = deviations[0] * weights.mean_center;
        for d in &deviations[1..] {
            step += d * weights.other;
        }
        mean = so3::exp(&step) * mean;
        let spread_sq = deviations.iter().map(|d| d.norm_squared()).fold(T::zero(), |a, b| a.max(b));
        if step.norm_squared() * spread_sq < tolerance_sq {
            for d in deviations.iter_mut() {
                *d -= step;
            }
            return (mean, deviations);
        }
    }
    let inv = mean.inverse();
    for (d, z) in deviations.iter_mut().zip(rot.iter()) {
        *d = so3::log(&(z * inv));
    }
    (mean, deviations)
}
