//! Wahba's problem: the rotation that best maps body-frame directions onto their world-frame counterparts, and the
//! analytic covariance of that solution (\[Kang18\] Sec. 4.3.2 and 4.3.5).

use core::fmt;

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::Real;

/// One direction seen in the body frame whose world-frame counterpart is known.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DirectionObservation<T> {
    /// The measured direction in the body frame `v_i`, a unit vector.
    pub body: Vector3<T>,
    /// The reference direction in the world frame `r_i`, a unit vector.
    pub world: Vector3<T>,
    /// The variance `σ_i²` of `body` along any direction normal to it, rad² (\[Kang18\] Sec. 4.3.2).
    pub variance: T,
}

/// Why Wahba's problem has no unique solution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WahbaError {
    /// Fewer than two non-parallel directions: the rotation about the common axis is not determined.
    Degenerate,
    /// A variance was not finite and positive.
    InvalidVariance,
    /// The SVD did not converge (only with non-finite input).
    Numerical,
}

impl fmt::Display for WahbaError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Degenerate => "Wahba's problem is degenerate: the directions are parallel",
            Self::InvalidVariance => "a direction variance is not finite and positive",
            Self::Numerical => "the SVD of Wahba's problem did not converge",
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for WahbaError {}

fn check_variances<T: Real>(observations: &[DirectionObservation<T>]) -> Result<(), WahbaError> {
    if observations.iter().all(|o| o.variance.is_finite() && o.variance > T::zero()) {
        Ok(())
    } else {
        Err(WahbaError::InvalidVariance)
    }
}

/// Solves `R* = argmin_R Σ (1/σ_i²)·‖r_i − R·v_i‖²` (\[Kang18\] Eq. (4.3.27)) by the SVD method of Markley
/// (\[Kang18\] Eq. (4.3.28)): with `F = Σ w_i·v_i·r_iᵀ = U·Σ·Vᵀ`, `R* = V·D·Uᵀ` and `D = diag(1, 1, det(V·Uᵀ))`
/// (the sign going to the smallest singular value). Returns `world_from_body`.
pub fn solve<T: Real>(observations: &[DirectionObservation<T>]) -> Result<UnitQuaternion<T>, WahbaError> {
    check_variances(observations)?;
    let mut f = Matrix3::zeros();
    for o in observations {
        f += o.body * o.world.transpose() / o.variance;
    }
    // The maximiser of tr(R·F) is the transpose of the maximiser of tr(Rᵀ·F).
    let (r_t, s) = crate::lie::so3::nearest_rotation(&f).ok_or(WahbaError::Numerical)?;
    let r = r_t.transpose();
    let (mut i_min, mut i_max) = (0, 0);
    for i in 1..3 {
        if s[i] < s[i_min] {
            i_min = i;
        }
        if s[i] > s[i_max] {
            i_max = i;
        }
    }
    // The middle singular value vanishes when all directions are parallel.
    let middle = s[0] + s[1] + s[2] - s[i_min] - s[i_max];
    if middle.partial_cmp(&(s[i_max] * T::sqrt_eps())) != Some(core::cmp::Ordering::Greater) {
        return Err(WahbaError::Degenerate);
    }
    Ok(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)))
}

/// The same optimum as [`solve`] for exactly two directions, in closed form (no SVD): the optimal rotation maps
/// the normal `v₁ × v₂` of the body pair onto the normal `r₁ × r₂` of the reference pair exactly (\[Markley88\],
/// and F. L. Markley, *Attitude determination using two vector measurements*, NASA CP-1999-209235), so it is the
/// rotation `R₀` that aligns `v₁ → r₁` and the normals, followed by the rotation about `r₁ × r₂` by
/// `ψ = arg(w₁ + w₂·e^{iΔ})`, where `Δ` is the angle left between `R₀·v₂` and `r₂` and `w_i = 1/σ_i²`: the
/// minimiser of `2w₁(1 − cos ψ) + 2w₂(1 − cos(Δ − ψ))`. Returns `world_from_body`.
pub fn solve_two<T: Real>(
    first: &DirectionObservation<T>,
    second: &DirectionObservation<T>,
) -> Result<UnitQuaternion<T>, WahbaError> {
    check_variances(&[*first, *second])?;
    let (b1, r1) = (first.body, first.world);
    let b3 = b1.cross(&second.body);
    let r3 = r1.cross(&second.world);
    let (nb, nr) = (b3.norm(), r3.norm());
    if nb.partial_cmp(&T::sqrt_eps()) != Some(core::cmp::Ordering::Greater)
        || nr.partial_cmp(&T::sqrt_eps()) != Some(core::cmp::Ordering::Greater)
    {
        return Err(WahbaError::Degenerate);
    }
    let (b3, r3) = (b3 / nb, r3 / nr);
    // R₀ = [r₁, r₃, r₁×r₃]·[b₁, b₃, b₁×b₃]ᵀ (b₁ ⟂ b₃ and r₁ ⟂ r₃, so both triads are orthonormal).
    let mb = Matrix3::from_columns(&[b1, b3, b1.cross(&b3)]);
    let mr = Matrix3::from_columns(&[r1, r3, r1.cross(&r3)]);
    let r0 = mr * mb.transpose();
    let u2 = r0 * second.body;
    let (cos_d, sin_d) = (u2.dot(&second.world), r3.dot(&u2.cross(&second.world)));
    let (w1, w2) = (T::one() / first.variance, T::one() / second.variance);
    let (re, im) = (w1 + w2 * cos_d, w2 * sin_d);
    let norm = (re * re + im * im).sqrt();
    if norm.partial_cmp(&T::zero()) != Some(core::cmp::Ordering::Greater) || !norm.is_finite() {
        return Err(WahbaError::Numerical);
    }
    let (c, s) = (re / norm, im / norm);
    // Rodrigues' formula for the rotation by ψ about r₃.
    let rot_psi = Matrix3::identity() * c + crate::lie::so3::hat(&r3) * s + r3 * r3.transpose() * (T::one() - c);
    let r = rot_psi * r0;
    Ok(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)))
}

fn covariance_of<T: Real>(
    observations: &[DirectionObservation<T>],
    direction: impl Fn(&DirectionObservation<T>) -> Vector3<T>,
) -> Result<Matrix3<T>, WahbaError> {
    check_variances(observations)?;
    let mut information = Matrix3::zeros();
    for o in observations {
        let d = direction(o);
        information += (Matrix3::identity() - d * d.transpose()) / o.variance;
    }
    // Parallel directions leave the information rank-deficient: compare its determinant with the cube of its
    // mean eigenvalue.
    let mean_eig = information.trace() / crate::c::<T>(3.0);
    let threshold = mean_eig * mean_eig * mean_eig * T::sqrt_eps();
    if information.determinant().partial_cmp(&threshold) != Some(core::cmp::Ordering::Greater) {
        return Err(WahbaError::Degenerate);
    }
    let cov = information.try_inverse().ok_or(WahbaError::Degenerate)?;
    Ok((cov + cov.transpose()) * crate::c::<T>(0.5))
}

/// The right-invariant (world-frame) covariance of the Wahba solution, Lemma 4.2 (\[Kang18\] Eq. (4.3.56)):
/// `W = (Σ (1/σ_i²)·(I − r_i·r_iᵀ))⁻¹`. It does not depend on the attitude. This is the `W` of the filter:
/// the solution `Y` satisfies `Y = Exp(w)·R` with `w ~ N(0, W)` (\[Kang18\] Eq. (4.3.33)).
pub fn covariance_world<T: Real>(observations: &[DirectionObservation<T>]) -> Result<Matrix3<T>, WahbaError> {
    covariance_of(observations, |o| o.world)
}

/// The left-invariant (body-frame) covariance of the Wahba solution, Proposition 4.1 (\[Kang18\] Eq. (4.3.54)), with
/// `Ā·r_i` approximated by the measured `v_i`: `(Σ (1/σ_i²)·(I − v_i·v_iᵀ))⁻¹`. For noise-free directions it
/// equals `Rᵀ·W·R` (\[Kang18\] Lemma 4.2).
pub fn covariance_body<T: Real>(observations: &[DirectionObservation<T>]) -> Result<Matrix3<T>, WahbaError> {
    covariance_of(observations, |o| o.body)
}
