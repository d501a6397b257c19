//! The preprocessing beyond the thesis: the accelerometer low-pass in the strapdown frame, rest detection, the
//! magnetometer gates and the acceptance of a new field (see [`AttitudeConfig`](super::AttitudeConfig)).

use nalgebra::{UnitQuaternion, Vector3};

use super::filter::{
    renormalized_fast, unit, AttitudeError, AttitudeFilter, AttitudeState, Auxiliary, Input, MagReference, VectorUse,
};
use crate::lie::so3;
use crate::{c, Real};

/// The smallest angle between the accelerometer and magnetometer directions for the pair to fix a heading: below
/// it (about 3°) the magnetometer is rejected as parallel.
pub(super) const MIN_SIN_ACC_MAG: f64 = 0.05;

/// A preprocessed accelerometer sample: the direction of up in the body frame, the norm the gate tests, and
/// whether the sensor rests.
#[derive(Clone, Copy)]
pub(super) struct Gravity<T> {
    pub(super) up_body: Vector3<T>,
    pub(super) gate_norm: T,
    pub(super) resting: bool,
    /// The accelerometer is stuck or saturated ([`FaultDetection`](super::FaultDetection)): not used.
    pub(super) stuck: bool,
    /// The raw sample is near gravity (within 10%) and along `up_body` (within 0.1 rad): a measurement that can
    /// prove the state wrong (the reset of [`FaultDetection`](super::FaultDetection)).
    pub(super) trusted: bool,
}

/// Coefficients `(a₁, a₂, a₃)` of the second-order Butterworth low-pass filter with cutoff `f_c = √2/(2πτ)`
/// (VQF's definition of the time constant `τ`, S. Butterworth 1930), discretised at interval `h` by the bilinear
/// (trapezoidal) transform with the cutoff prewarped, `g = tan(π·f_c·h)`, in the state-variable form of A. Simper
/// (*Linear trapezoidal integrated state variable filter*, Cytomic technical paper, 2013; V. Zavalishin, *The Art
/// of VA Filter Design*, 2012, Ch. 4): `a₁ = 1/(1 + g(g + k))`, `a₂ = g·a₁`, `a₃ = g·a₂`, `k = 1/Q = √2`. Its transfer
/// function is the bilinear biquad's, but its two states are integrator states (the output and a scaled
/// derivative): well conditioned in `f32` at `f_c·h` of 10⁻⁴ (1 kHz), where the direct form's coefficients
/// `a₁ ≈ −2`, `a₂ ≈ 1` lose the filter to rounding, and still meaningful when `h` changes from sample to sample.
pub(super) fn butterworth2<T: Real>(dt_s: T, tau_s: T) -> (T, T, T) {
    let sqrt2 = c::<T>(core::f64::consts::SQRT_2);
    let fc = sqrt2 / (c::<T>(2.0) * T::pi() * tau_s);
    let (s, co) = crate::trig::sin_cos(T::pi() * fc * dt_s);
    let g = s / co;
    let a1 = T::one() / (T::one() + g * (g + sqrt2));
    let a2 = g * a1;
    (a1, a2, g * a2)
}

/// One step of the low-pass of [`butterworth2`] in its state-variable form: the states `[ic₁, ic₂]` (for a constant
/// input `x` held forever, `[0, x]`) advance by the input `u`; returns the output.
pub(super) fn svf_step<T: Real>(states: &mut [Vector3<T>; 2], u: &Vector3<T>, (a1, a2, a3): (T, T, T)) -> Vector3<T> {
    let [ic1, ic2] = *states;
    let v3 = u - ic2;
    let v1 = ic1 * a1 + v3 * a2;
    let out = ic2 + ic1 * a2 + v3 * a3;
    let two = c::<T>(2.0);
    *states = [v1 * two - ic1, out * two - ic2];
    out
}

/// One step `x ← x + (u − x)·h/(τ + h)` of a first-order low-pass filter with time constant `τ`.
pub(super) fn lowpass<T: Real>(x: &Vector3<T>, u: &Vector3<T>, dt_s: T, tau_s: T) -> Vector3<T> {
    x + (u - x) * (dt_s / (tau_s + dt_s))
}

impl<T: Real> AttitudeFilter<T> {
    /// Advances the strapdown frame and the gyro low-pass of the rest detector by one gyro sample, with the bias
    /// estimate `bias` of the last update.
    pub(super) fn advance_aux(&self, aux: &mut Auxiliary<T>, bias: &Vector3<T>, gyr_body_rps: &Vector3<T>, dt_s: T) {
        self.advance_aux_by(aux, &so3::exp(&((gyr_body_rps - bias) * dt_s)), gyr_body_rps, dt_s);
    }

    /// [`advance_aux`](Self::advance_aux) with the increment `Exp((ω − b̂)·h)` already computed.
    pub(super) fn advance_aux_by(
        &self,
        aux: &mut Auxiliary<T>,
        increment: &UnitQuaternion<T>,
        gyr_body_rps: &Vector3<T>,
        dt_s: T,
    ) {
        aux.strap_from_body = renormalized_fast(aux.strap_from_body * increment);
        if let Some(rest) = &self.config.rest_detection {
            let deviation = (gyr_body_rps - aux.gyr_lowpass_rps).norm();
            aux.gyr_lowpass_rps = lowpass(&aux.gyr_lowpass_rps, gyr_body_rps, dt_s, rest.lowpass_time_s);
            aux.gyro_quiet =
                deviation < rest.gyro_threshold_rps && aux.gyr_lowpass_rps.norm() < rest.gyro_threshold_rps;
        }
    }

    /// Recomputes the low-pass coefficients when the sample interval changed.
    pub(super) fn refresh_lowpass(&mut self, dt_s: T) {
        if let Some(tau) = self.config.acc_lowpass_time_s {
            if self.lowpass_coefficients[0] != dt_s {
                let (a1, a2, a3) = butterworth2(dt_s, tau);
                self.lowpass_coefficients = [dt_s, a1, a2, a3];
            }
        }
    }

    pub(super) fn acc_passes_gate(&self, acc_norm: T) -> bool {
        self.config.acc_norm_gate.is_none_or(|gate| (acc_norm / self.config.gravity_mps2 - T::one()).abs() <= gate)
    }

    /// The accelerometer sample low-passed with time constant `tau` in the strapdown frame and rotated back into
    /// the body frame: the direction the gravity update uses and the norm its gate tests.
    pub(super) fn lowpassed_gravity(
        &self,
        aux: &mut Auxiliary<T>,
        acc_body_mps2: &Vector3<T>,
        dt_s: T,
        tau: T,
    ) -> Result<(Vector3<T>, T), AttitudeError> {
        let acc_strap = aux.strap_from_body * acc_body_mps2;
        let [h, a1, a2, a3] = self.lowpass_coefficients;
        // `step` and `update` refresh the coefficients for their interval first.
        let (a1, a2, a3) = if h == dt_s { (a1, a2, a3) } else { butterworth2(dt_s, tau) };
        // The states `[ic₁, ic₂]`; start as if the first sample had always been there (the steady state: the
        // output equal to the input, no slope).
        let mut states = aux.acc_lowpass_strap.unwrap_or([Vector3::zeros(), acc_strap]);
        let filtered = svf_step(&mut states, &acc_strap, (a1, a2, a3));
        aux.acc_lowpass_strap = Some(states);
        unit(&(aux.strap_from_body.inverse() * filtered), Input::Accelerometer)
    }

    /// Updates the rest detector with an accelerometer sample; returns whether the sensor is at rest long enough.
    pub(super) fn at_rest(&self, aux: &mut Auxiliary<T>, acc_body_mps2: &Vector3<T>, dt_s: T) -> bool {
        let Some(rest) = &self.config.rest_detection else { return false };
        let previous = aux.acc_lowpass_body.unwrap_or(*acc_body_mps2);
        let quiet = aux.gyro_quiet && (acc_body_mps2 - previous).norm() < rest.acc_threshold_mps2;
        aux.acc_lowpass_body = Some(lowpass(&previous, acc_body_mps2, dt_s, rest.lowpass_time_s));
        aux.rest_duration_s = if quiet { aux.rest_duration_s + dt_s } else { T::zero() };
        aux.rest_duration_s >= rest.min_duration_s
    }

    /// Decides whether a magnetometer sample is usable: the parallel test, the norm and dip gates against the
    /// reference, and the acceptance of a new field that has persisted (`mag_new_field_time_s`). May set or
    /// replace the reference.
    pub(super) fn check_mag(
        &self,
        state: &mut AttitudeState<T>,
        up_body: &Vector3<T>,
        dir: &Vector3<T>,
        norm: T,
        dt_s: T,
    ) -> VectorUse {
        if up_body.cross(dir).norm() < c(MIN_SIN_ACC_MAG) {
            return VectorUse::RejectedParallel;
        }
        let angle = up_body.dot(dir).acos();
        let measured = MagReference { field_angle_rad: self.config.mag_field_angle_rad.unwrap_or(angle), norm };
        let Some(reference) = state.mag_reference else {
            // The first magnetometer sample (after a gravity-only start) defines the reference.
            state.mag_reference = Some(measured);
            return VectorUse::Used;
        };
        let agrees = |r: &MagReference<T>| {
            self.config.mag_norm_gate.is_none_or(|gate| (norm / r.norm - T::one()).abs() <= gate)
                && self.config.mag_dip_gate_rad.is_none_or(|gate| (angle - r.field_angle_rad).abs() <= gate)
        };
        if agrees(&reference) {
            state.aux.mag_candidate = None;
            return VectorUse::Used;
        }
        let Some(new_field_time) = self.config.mag_new_field_time_s else { return VectorUse::RejectedNorm };
        let candidate = match state.aux.mag_candidate {
            Some((c_ref, duration)) if agrees(&c_ref) => (c_ref, duration + dt_s),
            _ => (MagReference { field_angle_rad: angle, norm }, T::zero()),
        };
        if candidate.1 >= new_field_time {
            state.mag_reference = Some(MagReference { field_angle_rad: angle, norm });
            state.aux.mag_candidate = None;
            VectorUse::Used
        } else {
            state.aux.mag_candidate = Some(candidate);
            VectorUse::RejectedNorm
        }
    }

    /// The per-sample preprocessing of an accelerometer sample (whose direction and norm `acc` holds): the
    /// direction the gravity update will use, the norm its gate tests, and whether the sensor rests.
    pub(super) fn preprocess(
        &self,
        aux: &mut Auxiliary<T>,
        acc_body_mps2: &Vector3<T>,
        acc: (Vector3<T>, T),
        dt_s: T,
    ) -> Result<Gravity<T>, AttitudeError> {
        let (up_body, gate_norm) = match self.config.acc_lowpass_time_s {
            Some(tau) => self.lowpassed_gravity(aux, acc_body_mps2, dt_s, tau)?,
            None => acc,
        };
        let resting = self.at_rest(aux, acc_body_mps2, dt_s);
        let trusted = acc.0.dot(&up_body) > c(0.995) && (acc.1 / self.config.gravity_mps2 - T::one()).abs() < c(0.1);
        Ok(Gravity { up_body, gate_norm, resting, stuck: false, trusted })
    }
}
