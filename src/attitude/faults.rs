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

/// The accelerometer direction change, rad, and the horizontal rate, rad/s, that show the body turns (stuck
/// detection).
const MOTION_EVIDENCE: f64 = 0.1;
/// `cos(MOTION_EVIDENCE)`.
const MOTION_EVIDENCE_COS: f64 = 0.995_004_165_278_025_8;
/// Samples in a row with a clipped gyro axis after which the accelerometer low-pass, whose strapdown frame turns
/// with the clipped rate, is set aside: the raw reading measures gravity, and the low-pass restarts when the
/// clipping ends. (A few samples, as when a fast rotation repeats a reading by chance, leave it alone: restarting
/// it from a raw sample full of the motion's accelerations cost up to 17° of inclination on BROAD.)
const LONG_CLIP_SAMPLES: u32 = 10;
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

/// Applies a sample's faults to its preprocessed gravity: a stuck or saturated accelerometer reading is kept out of
/// the low-pass (`lowpass_before` is its state before the sample) and not used; during a long gyro clipping the raw
/// reading `raw` (direction, norm) measures instead of the low-passed one.
pub(super) fn apply_to_gravity<T: Real>(
    aux: &mut Auxiliary<T>,
    gravity: &mut Gravity<T>,
    raw: (Vector3<T>, T),
    lowpass_before: Option<[Vector3<T>; 2]>,
    faults: &Faults,
) {
    if faults.acc_stuck {
        aux.acc_lowpass_strap = lowpass_before;
        gravity.stuck = true;
    }
    if faults.long_clip {
        gravity.up_body = raw.0;
        gravity.gate_norm = raw.1;
    }
}

impl<T: Real> AttitudeFilter<T> {
    /// Refuses a sample whose gyro or accelerometer is not finite or beyond its plausible range.
    #[inline(never)]
    pub(super) fn check_sample(&self, sample: &ImuSample<T>) -> Result<(), AttitudeError> {
        check_reading(&sample.gyr_body_rps, Input::Gyroscope, self.config.max_gyro_rps)?;
        check_reading(&sample.acc_body_mps2, Input::Accelerometer, self.config.max_acc_mps2)
    }

    /// Runs the clipping and stuck detectors on one sample of interval `dt_s` (the estimate `world_from_body`
    /// and bias `bias` before it; `up` the direction of its accelerometer reading); adds the orientation variance
    /// of clipped axes to `pending`.
    #[inline(never)]
    #[allow(clippy::too_many_arguments)] // (internal: the parts of a working copy, borrowed separately)
    pub(super) fn detect_faults(
        &self,
        aux: &mut Auxiliary<T>,
        pending: &mut Preintegration<T>,
        world_from_body: &UnitQuaternion<T>,
        bias: &Vector3<T>,
        sample: &ImuSample<T>,
        up: &Vector3<T>,
        dt_s: T,
    ) -> Faults {
        let Some(f) = &self.config.faults else { return Faults::default() };
        let (gyr, acc, up) = (sample.gyr_body_rps, sample.acc_body_mps2, *up);
        let fs = &mut aux.faults;
        // A whole repeated reading (every axis equal to the last: a logger's sample-and-hold, a duplicated packet)
        // is no evidence of clipping, which pins one axis while the others move: the per-axis counts stand still
        // over it. (The stuck detector, below, catches a whole reading that stays.)
        match fs.previous {
            Some((g0, a0)) => {
                if gyr != g0 {
                    for i in 0..3 {
                        fs.gyro_repeats[i] = if gyr[i] == g0[i] { fs.gyro_repeats[i].saturating_add(1) } else { 0 };
                    }
                }
                fs.gyro_frozen = if gyr == g0 { (fs.gyro_frozen.0 + dt_s, fs.gyro_frozen.1) } else { (T::zero(), up) };
                fs.acc_frozen_s = if acc == a0 { fs.acc_frozen_s + dt_s } else { T::zero() };
                if acc != a0 {
                    for i in 0..3 {
                        fs.acc_repeats[i] = if acc[i] == a0[i] { fs.acc_repeats[i].saturating_add(1) } else { 0 };
                    }
                }
            }
            None => fs.gyro_frozen = (T::zero(), up),
        }
        fs.previous = Some((gyr, acc));
        let mut faults = Faults::default();
        let mut restart_lowpass = false;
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
        for i in 0..3 {
            fs.clipped_run[i] =
                if faults.clipped_axes & (1 << i) != 0 { fs.clipped_run[i].saturating_add(1) } else { 0 };
        }
        if faults.clipped_axes != 0 {
            fs.clip_episode = fs.clip_episode.saturating_add(1);
        } else if core::mem::take(&mut fs.clip_episode) >= LONG_CLIP_SAMPLES {
            // A long clipping has ended: the low-pass integrated the readings in a wrongly turned strapdown frame;
            // it restarts from this sample.
            restart_lowpass = true;
        }
        faults.long_clip = fs.clip_episode >= LONG_CLIP_SAMPLES;
        let run = fs.clipped_run;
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
            // The missing rate is unknown but the same from sample to sample: after n clipped samples the error is
            // about n·Δ·h, Δ up to the reading, so its variance grows by Δ²·((n+1)² − n²)·h² per sample.
            let mut v = Vector3::zeros();
            for i in 0..3 {
                if faults.clipped_axes & (1 << i) != 0 {
                    let w = gyr[i].abs().max(f.pinned_min_rate_rps);
                    let n: T = c(f64::from(run[i].saturating_sub(1)));
                    v[i] = w * w * dt_s * dt_s * (n * c(2.0) + T::one());
                }
            }
            let r = world_from_body.to_rotation_matrix().into_inner();
            let added = r * Matrix3::from_diagonal(&v) * r.transpose();
            // Exactly symmetric (the product is so only to rounding), as the covariance it joins.
            pending.fault_cov_world += (added + added.transpose()) * c::<T>(0.5);
        }
        if restart_lowpass {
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
