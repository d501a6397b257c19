//! Sensor-fault handling beyond the thesis ([`FaultDetection`]): implausible readings, clipped and stuck sensors,
//! and the reset of a filter whose innovations stay inconsistent.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use super::config::FaultDetection;
use super::filter::{AttitudeError, AttitudeFilter, AttitudeState, Auxiliary, Faults, Input, Preintegration};
use super::preprocess::Gravity;
use super::wahba::{self, DirectionObservation};
use crate::imu::ImuSample;
use crate::lie::so3;
use crate::{c, Real};

/// The correlation time, s, of the rate error assumed on a clipped axis ([`FaultDetection`]).
const CLIPPED_RATE_CORRELATION_S: f64 = 1.0;
/// The accelerometer direction change, rad, and the horizontal rate, rad/s, that show the body turns (stuck
/// detection).
const MOTION_EVIDENCE: f64 = 0.1;
/// `cos(MOTION_EVIDENCE)`.
const MOTION_EVIDENCE_COS: f64 = 0.995_004_165_278_025_8;
/// The smallest reading, in g, that a pinned accelerometer axis must have to be taken as saturated.
const ACC_PINNED_MIN_G: f64 = 2.0;

/// Refuses a vector reading that is not finite or beyond `max` on an axis, naming the sensor.
pub(super) fn check_reading<T: Real>(v: &Vector3<T>, input: Input, max: T) -> Result<(), AttitudeError> {
    if !v.iter().all(|x| x.is_finite()) {
        return Err(AttitudeError::NonFinite(input));
    }
    if v.iter().any(|x| x.abs() > max) {
        return Err(AttitudeError::OutOfRange(input));
    }
    Ok(())
}

impl<T: Real> AttitudeFilter<T> {
    /// Refuses a sample whose gyro or accelerometer is not finite or beyond its plausible range.
    #[inline(never)]
    pub(super) fn check_sample(&self, sample: &ImuSample<T>) -> Result<(), AttitudeError> {
        check_reading(&sample.gyr_body_rps, Input::Gyroscope, self.config.max_gyro_rps)?;
        check_reading(&sample.acc_body_mps2, Input::Accelerometer, self.config.max_acc_mps2)
    }

    /// Runs the clipping and stuck detectors on one sample of interval `dt_s` (the estimate `world_from_body`
    /// and bias `bias` before it); adds the orientation variance of clipped axes to `pending` and restarts the
    /// accelerometer low-pass while the gyro is clipped.
    #[inline(never)]
    pub(super) fn detect_faults(
        &self,
        aux: &mut Auxiliary<T>,
        pending: &mut Preintegration<T>,
        world_from_body: &UnitQuaternion<T>,
        bias: &Vector3<T>,
        sample: &ImuSample<T>,
        dt_s: T,
    ) -> Faults {
        let Some(f) = &self.config.faults else { return Faults::default() };
        let (gyr, acc) = (sample.gyr_body_rps, sample.acc_body_mps2);
        let acc_norm = acc.norm();
        let up = if acc_norm > T::zero() { acc / acc_norm } else { Vector3::z() };
        let fs = &mut aux.faults;
        match fs.previous {
            Some((g0, a0)) => {
                for i in 0..3 {
                    fs.gyro_repeats[i] = if gyr[i] == g0[i] { fs.gyro_repeats[i].saturating_add(1) } else { 0 };
                }
                fs.gyro_frozen = if gyr == g0 { (fs.gyro_frozen.0 + dt_s, fs.gyro_frozen.1) } else { (T::zero(), up) };
                fs.acc_frozen_s = if acc == a0 { fs.acc_frozen_s + dt_s } else { T::zero() };
                for i in 0..3 {
                    fs.acc_repeats[i] = if acc[i] == a0[i] { fs.acc_repeats[i].saturating_add(1) } else { 0 };
                }
            }
            None => fs.gyro_frozen = (T::zero(), up),
        }
        fs.previous = Some((gyr, acc));
        let mut faults = Faults::default();
        for i in 0..3 {
            let w = gyr[i].abs();
            let at_range = f.gyro_range_rps.is_some_and(|r| w >= r * c(0.999));
            let pinned = fs.gyro_repeats[i].saturating_add(1) >= f.pinned_samples && w >= f.pinned_min_rate_rps;
            if at_range || pinned {
                faults.clipped_axes |= 1 << i;
            }
        }
        // cos(0.1 rad): the direction moved by more than 0.1 rad.
        let moved = up.dot(&fs.gyro_frozen.1) < c(MOTION_EVIDENCE_COS);
        if fs.gyro_frozen.0 >= f.stuck_time_s && moved {
            faults.gyro_stuck = true;
            faults.clipped_axes = 0b111;
        }
        if fs.acc_frozen_s >= f.stuck_time_s {
            let rate = gyr - bias;
            faults.acc_stuck = (rate - up * rate.dot(&up)).norm() > c(MOTION_EVIDENCE);
        }
        let acc_pinned = (0..3).any(|i| {
            let a = acc[i].abs();
            f.acc_range_mps2.is_some_and(|r| a >= r * c(0.999))
                || (fs.acc_repeats[i].saturating_add(1) >= f.pinned_samples
                    && a >= self.config.gravity_mps2 * c(ACC_PINNED_MIN_G))
        });
        faults.acc_stuck |= acc_pinned;
        if faults.clipped_axes != 0 {
            let mut v = Vector3::zeros();
            for i in 0..3 {
                if faults.clipped_axes & (1 << i) != 0 {
                    let w = gyr[i].abs().max(f.pinned_min_rate_rps);
                    v[i] = w * w * dt_s * c(CLIPPED_RATE_CORRELATION_S);
                }
            }
            let r = world_from_body.to_rotation_matrix().into_inner();
            let added = r * Matrix3::from_diagonal(&v) * r.transpose();
            // Exactly symmetric (the product is so only to rounding), as the covariance it joins.
            pending.fault_cov_world += (added + added.transpose()) * c::<T>(0.5);
            aux.acc_lowpass_strap = None;
        }
        faults
    }

    /// Counts inconsistent updates (`nis` above the threshold, with `dof > 0`) over `dt_s` and, once they have
    /// lasted [`FaultDetection::reset_after_s`], sets the orientation again from the measurement: the tilt from
    /// gravity with the heading kept, or the Wahba solution with a usable field. Returns whether it reset.
    #[inline(never)]
    pub(super) fn maybe_reset(
        &self,
        next: &mut AttitudeState<T>,
        gravity: &Gravity<T>,
        mag_dir: Option<&Vector3<T>>,
        nis: T,
        dof: u8,
        dt_s: T,
    ) -> Result<bool, AttitudeError> {
        let (up_body, trusted) = (&gravity.up_body, gravity.trusted);
        let Some(f): Option<&FaultDetection<T>> = self.config.faults.as_ref() else { return Ok(false) };
        if dof == 0 {
            return Ok(false);
        }
        let fs = &mut next.aux.faults;
        // Only a measurement that can be trusted proves the state wrong: the raw accelerometer near gravity and
        // along the low-passed direction (a low-pass still full of a shock or of stale readings is no proof).
        fs.inconsistent_s = if nis > f.reset_nis && trusted { fs.inconsistent_s + dt_s } else { T::zero() };
        if fs.inconsistent_s < f.reset_after_s {
            return Ok(false);
        }
        fs.inconsistent_s = T::zero();
        let tilt = so3::rotation_between_unit(&(next.world_from_body * up_body), &Vector3::z());
        let mut q = super::filter::renormalized(so3::exp(&tilt) * next.world_from_body);
        if let (Some(m), Some(reference)) = (mag_dir, next.mag_reference) {
            let obs = [
                DirectionObservation { body: *up_body, world: Vector3::z(), variance: T::one() },
                DirectionObservation { body: *m, world: reference.direction_world(), variance: T::one() },
            ];
            q = wahba::solve_two(&obs[0], &obs[1]).map_err(|_| AttitudeError::Numerical)?;
        }
        next.world_from_body = q;
        // The bias absorbed part of the inconsistent innovations: its variance goes back to the initial one too
        // (the estimate is kept; rest detection and the next updates correct it).
        let a2 = self.config.initial_attitude_std_rad * self.config.initial_attitude_std_rad;
        let b2 = self.config.initial_bias_std_rps * self.config.initial_bias_std_rps;
        next.covariance = nalgebra::Matrix6::from_diagonal(&nalgebra::Vector6::new(a2, a2, a2, b2, b2, b2));
        Ok(true)
    }
}
