//! The IMU's shape matrices (Shelley 2014 Ch. 4, Eqs. (4.3)–(4.5), (6.8), (6.18); App. B): gyro scale and
//! misalignment `T_g`, gyro g-sensitivity `T_s` and accelerometer scale and misalignment `T_a`, with the readings
//! `ω_m = T_g·ω + T_s·a + b_g + n_g` and `a_m = T_a·a + b_a + n_a` (`a` the body-frame specific force). The
//! estimated rates are `â = T_a⁻¹(a_m − b̂_a)` and `ω̂ = T_g⁻¹(ω_m − T_s·â − b̂_g)` (B.8)–(B.9).
//!
//! As an error-state block (27 entries) the matrices are vectorised row-major, `T⃗ = [T₀₀, T₀₁, …, T₂₂]` (Sec.
//! 6.2.3), in the order `T_g`, `T_s`, `T_a`, with additive error. [`shaped_transition`] is the one-step transition
//! `[Φ | Γ]` of App. B with the sign errors of (B.53), (B.56), (B.59) and (B.62) corrected (digest §3.7): every
//! column follows `Φ_{θ,x} = Δt/2·(R_a·∂ω̂_a/∂x + R_b·∂ω̂_b/∂x)`, `Φ_{v,x} = Δt/2·(R_a·∂â_a/∂x + R_b·∂â_b/∂x) −
//! Δt/2·[f_b]×·Φ_{θ,x}`, `Φ_{p,x} = Δt/2·Φ_{v,x}` (the trapezoid of the propagation, both ends; the thesis takes
//! the rates at `ℓ+1` at both).

use nalgebra::{Matrix3, SMatrix, Vector3};

use super::propagation::{transition, FirstEstimate, ImuState, Matrix15};
use crate::imu::ImuSample;
use crate::lie::so3;
use crate::{c, Real};

/// Entries of the IMU shape block: `T⃗_g`, `T⃗_s`, `T⃗_a` (9 each, row-major).
pub const IMU_SHAPE_DIM: usize = 27;

/// The 15×27 block `Γ` of the transition: the IMU error state's dependence on the shape matrices.
pub type Gamma<T> = SMatrix<T, 15, IMU_SHAPE_DIM>;

/// The IMU's shape matrices.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImuShape<T> {
    /// Gyro scale and misalignment `T_g` (rows), unitless.
    pub gyro_shape: [[T; 3]; 3],
    /// Gyro g-sensitivity `T_s` (rows), rad/s per m/s² (Shelley's "s·rad/m").
    pub gyro_g_sensitivity: [[T; 3]; 3],
    /// Accelerometer scale and misalignment `T_a` (rows), unitless.
    pub accel_shape: [[T; 3]; 3],
}

fn matrix<T: Real>(m: &[[T; 3]; 3]) -> Matrix3<T> {
    Matrix3::from_fn(|r, c| m[r][c])
}

/// The body rates of a reading through a shape: `ω̂`, `â` and the inverses `T_g⁻¹`, `T_a⁻¹` they used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corrected<T: Real> {
    /// `ω̂ = T_g⁻¹(ω_m − T_s·â − b_g)`, rad/s.
    pub gyr_body_rps: Vector3<T>,
    /// `â = T_a⁻¹(a_m − b_a)`, m/s².
    pub acc_body_mps2: Vector3<T>,
}

impl<T: Real + Into<f64>> ImuShape<T> {
    /// The same matrices in another scalar type.
    pub fn cast<U: Real>(&self) -> ImuShape<U> {
        let cast = |m: &[[T; 3]; 3]| m.map(|row| row.map(crate::cast));
        ImuShape {
            gyro_shape: cast(&self.gyro_shape),
            gyro_g_sensitivity: cast(&self.gyro_g_sensitivity),
            accel_shape: cast(&self.accel_shape),
        }
    }
}

impl<T: Real> ImuShape<T> {
    /// The ideal IMU: `T_g = T_a = I`, `T_s = 0`.
    pub fn identity() -> Self {
        let (o, i) = (T::zero(), T::one());
        let identity = [[i, o, o], [o, i, o], [o, o, i]];
        ImuShape { gyro_shape: identity, gyro_g_sensitivity: [[o; 3]; 3], accel_shape: identity }
    }

    /// `T_g`.
    pub fn gyro_shape(&self) -> Matrix3<T> {
        matrix(&self.gyro_shape)
    }

    /// `T_s`.
    pub fn gyro_g_sensitivity(&self) -> Matrix3<T> {
        matrix(&self.gyro_g_sensitivity)
    }

    /// `T_a`.
    pub fn accel_shape(&self) -> Matrix3<T> {
        matrix(&self.accel_shape)
    }

    /// The 27 parameters, `[T⃗_g, T⃗_s, T⃗_a]`, each row-major.
    pub fn params(&self) -> [T; IMU_SHAPE_DIM] {
        let m = [&self.gyro_shape, &self.gyro_g_sensitivity, &self.accel_shape];
        core::array::from_fn(|k| m[k / 9][(k % 9) / 3][k % 3])
    }

    /// Adds `dx` (27 entries in the order of [`ImuShape::params`]).
    pub fn add(&mut self, dx: &[T]) {
        let m = [&mut self.gyro_shape, &mut self.gyro_g_sensitivity, &mut self.accel_shape];
        for (k, m) in m.into_iter().enumerate() {
            for r in 0..3 {
                for col in 0..3 {
                    m[r][col] += dx[9 * k + 3 * r + col];
                }
            }
        }
    }

    /// The inverses `(T_g⁻¹, T_a⁻¹)`; `None` unless every entry is finite and both are well conditioned (the
    /// smallest singular value above 0.1: a scale that far from 1 is not a shape error).
    pub fn inverses(&self) -> Option<(Matrix3<T>, Matrix3<T>)> {
        if !self.params().iter().all(|v| v.is_finite()) {
            return None;
        }
        let (g, a) = (self.gyro_shape(), self.accel_shape());
        let usable = |m: &Matrix3<T>| m.singular_values().min() > c(0.1);
        if !(usable(&g) && usable(&a)) {
            return None;
        }
        Some((g.try_inverse()?, a.try_inverse()?))
    }

    /// The body rates of `sample` with the biases of `state` (Eqs. (6.8), (6.18)), given the inverses of
    /// [`ImuShape::inverses`].
    pub fn correct(&self, inv: &(Matrix3<T>, Matrix3<T>), sample: &ImuSample<T>, state: &ImuState<T>) -> Corrected<T> {
        let acc = inv.1 * (sample.acc_body_mps2 - state.accel_bias_mps2);
        let gyr = inv.0 * (sample.gyr_body_rps - self.gyro_g_sensitivity() * acc - state.gyro_bias_rps);
        Corrected { gyr_body_rps: gyr, acc_body_mps2: acc }
    }
}

/// `E_k`, the unit matrix of entry `k` of a row-major 3×3 (App. B, (B.14)).
fn unit<T: Real>(k: usize) -> Matrix3<T> {
    let mut e = Matrix3::zeros();
    e[(k / 3, k % 3)] = T::one();
    e
}

/// The transition `Φ` (15×15) and `Γ` (15×27) of one step from `a` (linearisation point `at`) to `next` through
/// the shape `shape` (module documentation). `rates_a`, `rates_b` are the corrected rates at the two ends.
pub fn shaped_transition<T: Real>(
    at: &FirstEstimate<T>,
    next: &ImuState<T>,
    shape: &ImuShape<T>,
    inv: &(Matrix3<T>, Matrix3<T>),
    rates: (&Corrected<T>, &Corrected<T>),
    dt: T,
    g_world: &Vector3<T>,
) -> (Matrix15<T>, Gamma<T>) {
    let (ra, rb) = rates;
    let mut phi = transition(at, next, &rb.acc_body_mps2, dt, g_world);
    let half_dt = dt * c::<T>(0.5);
    let r_a = at.world_from_body.to_rotation_matrix().into_inner();
    let r_b = next.world_from_body.to_rotation_matrix().into_inner();
    let f_b = so3::hat(&(r_b * rb.acc_body_mps2));
    let (gi, ai) = *inv;
    let gi_ts = gi * shape.gyro_g_sensitivity();
    // The θ, v, p rows of a column from the rates' derivatives at both ends: (∂ω̂_a, ∂ω̂_b, ∂â_a, ∂â_b).
    let rows = |dw_a: &Vector3<T>, dw_b: &Vector3<T>, da_a: &Vector3<T>, da_b: &Vector3<T>| {
        let q = (r_a * dw_a + r_b * dw_b) * half_dt;
        let v = (r_a * da_a + r_b * da_b) * half_dt - f_b * q * half_dt;
        (q, v * half_dt, v)
    };
    let put = |m: &mut dyn FnMut(usize, usize, T), col: usize, (q, p, v): (Vector3<T>, Vector3<T>, Vector3<T>)| {
        for i in 0..3 {
            m(i, col, q[i]);
            m(3 + i, col, p[i]);
            m(6 + i, col, v[i]);
        }
    };
    // The bias columns (B.49)–(B.54): ∂ω̂/∂b_g = −T_g⁻¹, ∂â/∂b_a = −T_a⁻¹, ∂ω̂/∂b_a = T_g⁻¹T_sT_a⁻¹.
    let z = Vector3::zeros();
    for j in 0..3 {
        let dw = -gi.column(j).into_owned();
        put(&mut |r, col, v| phi[(r, col)] = v, 9 + j, rows(&dw, &dw, &z, &z));
        let da = -ai.column(j).into_owned();
        let dw = -(gi_ts * da);
        put(&mut |r, col, v| phi[(r, col)] = v, 12 + j, rows(&dw, &dw, &da, &da));
    }
    // The shape columns (B.55)–(B.63): ∂ω̂/∂T_g = −T_g⁻¹E_kω̂, ∂ω̂/∂T_s = −T_g⁻¹E_kâ, ∂â/∂T_a = −T_a⁻¹E_kâ with
    // ∂ω̂/∂T_a = −T_g⁻¹T_s·∂â/∂T_a.
    let mut gamma = Gamma::<T>::zeros();
    for k in 0..9 {
        let e = unit::<T>(k);
        let dw = |w: &Vector3<T>| -(gi * (e * w));
        let cols = rows(&dw(&ra.gyr_body_rps), &dw(&rb.gyr_body_rps), &z, &z);
        put(&mut |r, col, v| gamma[(r, col)] = v, k, cols);
        let cols = rows(&dw(&ra.acc_body_mps2), &dw(&rb.acc_body_mps2), &z, &z);
        put(&mut |r, col, v| gamma[(r, col)] = v, 9 + k, cols);
        let (da_a, da_b) = (-(ai * (e * ra.acc_body_mps2)), -(ai * (e * rb.acc_body_mps2)));
        let cols = rows(&-(gi_ts * da_a), &-(gi_ts * da_b), &da_a, &da_b);
        put(&mut |r, col, v| gamma[(r, col)] = v, 18 + k, cols);
    }
    (phi, gamma)
}
