//! The standstill detector of the zero-velocity update (beyond Shelley 2014; OpenVINS has the same).

use nalgebra::Vector3;

use super::{FeatureObservation, ZeroVelocityConfig};
use crate::imu::{duration_s, ImuNoise, ImuSample};
use crate::{c, Real};

/// Whether the camera stood still between the previous image (`previous`, sorted by feature id) and this one
/// (`observations`), with the IMU samples `imu` between them (see [`ZeroVelocityConfig`]): returns the mean gyro
/// reading when it did. A camera that moves, turns or vibrates fails one of the two tests; slow smooth motion can
/// pass both, and then the filter's χ² gate on `v = 0` decides. At most `M` common features are compared.
pub fn detect_standstill<T: Real, const M: usize>(
    previous: &[FeatureObservation<T>],
    observations: &[FeatureObservation<T>],
    imu: &[ImuSample<T>],
    pixel_noise_px: T,
    noise: &ImuNoise<T>,
    zv: &ZeroVelocityConfig<T>,
) -> Option<Vector3<T>> {
    let mut shifts = [T::zero(); M];
    let mut n = 0;
    for o in observations {
        if let Ok(i) = previous.binary_search_by_key(&o.feature_id, |p| p.feature_id) {
            if n < M {
                shifts[n] = (o.uv_px - previous[i].uv_px).norm();
                n += 1;
            }
        }
    }
    if n < zv.min_features.max(1) || imu.len() < zv.min_imu_samples.max(2) {
        return None;
    }
    let shifts = &mut shifts[..n];
    shifts.sort_unstable_by(|a, b| a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal));
    let median = shifts[n / 2];
    if !median.is_finite() || median >= zv.disparity_sigmas * pixel_noise_px {
        return None;
    }
    let span: T = duration_s(imu[0].t_ns, imu[imu.len() - 1].t_ns);
    if span <= T::zero() {
        return None;
    }
    let rate = c::<T>((imu.len() - 1) as f64) / span;
    let (gyr_mean, gyr_std) = mean_and_std(imu, |s| s.gyr_body_rps);
    let (_, acc_std) = mean_and_std(imu, |s| s.acc_body_mps2);
    // (A NaN deviation is not quiet.)
    let quiet = |std: Vector3<T>, density: T| std.iter().all(|x| *x <= zv.imu_sigmas * density * rate.sqrt());
    (quiet(gyr_std, noise.gyro_noise_density) && quiet(acc_std, noise.accel_noise_density)).then_some(gyr_mean)
}

/// Mean and per-axis sample standard deviation of one reading over samples (at least 2).
fn mean_and_std<T: Real>(imu: &[ImuSample<T>], f: fn(&ImuSample<T>) -> Vector3<T>) -> (Vector3<T>, Vector3<T>) {
    let n = c::<T>(imu.len() as f64);
    let mean = imu.iter().map(f).fold(Vector3::zeros(), |a, v| a + v) / n;
    let var = imu.iter().map(|s| (f(s) - mean).map(|x| x * x)).fold(Vector3::zeros(), |a, v| a + v) / (n - T::one());
    (mean, var.map(|x| x.sqrt()))
}
