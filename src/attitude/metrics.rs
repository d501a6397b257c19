//! Orientation error metrics of the BROAD benchmark (Laidig et al., *BROAD — A Benchmark for Robust Inertial
//! Orientation Estimation*, Data 6(7):72, 2021, Sec. 4).

use nalgebra::UnitQuaternion;

use crate::{c, Real};

/// The three BROAD errors of one sample, rad.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientationError<T> {
    /// Total error `2·acos(min(1, |e_w|))`.
    pub total_rad: T,
    /// Heading error `2·atan(|e_z / e_w|)` (rotation about the world vertical).
    pub heading_rad: T,
    /// Inclination error `2·acos(min(1, √(e_w² + e_z²)))` (tilt of the vertical axis).
    pub inclination_rad: T,
}

/// The BROAD errors of `estimate` against `reference`, both `world_from_body` in ENU, from the error quaternion in
/// the world frame `e = q_est ⊗ q_ref⁻¹`.
pub fn orientation_error<T: Real>(estimate: &UnitQuaternion<T>, reference: &UnitQuaternion<T>) -> OrientationError<T> {
    let e = (estimate * reference.inverse()).into_inner();
    let (w, z) = (e.w.abs(), e.k.abs());
    let two = c::<T>(2.0);
    OrientationError {
        total_rad: two * w.min(T::one()).acos(),
        heading_rad: two * z.atan2(w),
        inclination_rad: two * (w * w + z * z).sqrt().min(T::one()).acos(),
    }
}

/// Accumulates the root-mean-square of the three errors over samples.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RmsAccumulator {
    sum_total: f64,
    sum_heading: f64,
    sum_inclination: f64,
    count: usize,
}

impl RmsAccumulator {
    /// Adds one sample's errors.
    pub fn add<T: Real>(&mut self, e: &OrientationError<T>) {
        let f = |x: T| -> f64 { nalgebra::try_convert(x).unwrap_or(f64::NAN) };
        self.sum_total += f(e.total_rad) * f(e.total_rad);
        self.sum_heading += f(e.heading_rad) * f(e.heading_rad);
        self.sum_inclination += f(e.inclination_rad) * f(e.inclination_rad);
        self.count += 1;
    }

    /// The number of samples added.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The RMS errors, rad, or `None` before the first sample.
    pub fn rms(&self) -> Option<OrientationError<f64>> {
        (self.count > 0).then(|| {
            let n = self.count as f64;
            OrientationError {
                total_rad: libm_sqrt(self.sum_total / n),
                heading_rad: libm_sqrt(self.sum_heading / n),
                inclination_rad: libm_sqrt(self.sum_inclination / n),
            }
        })
    }
}

fn libm_sqrt(x: f64) -> f64 {
    nalgebra::ComplexField::sqrt(x)
}
