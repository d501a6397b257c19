//! Online hard-iron estimation (beyond the thesis): a magnet or ferrous part attached to the sensor adds a
//! body-fixed field `b` to the earth's, so that the measured norm and dip change with the orientation and a
//! heading computed from the raw reading turns with the body.
//!
//! The model, with `S` the strapdown frame ([`Auxiliary::strap_from_body`](super::Auxiliary::strap_from_body), the
//! gyro-integrated orientation, which drifts slowly from the world frame but whose short-term rotations are exact
//! to the gyro's accuracy): the world-fixed field seen in the strapdown frame, `m_S`, is constant (up to the drift
//! of `S` and slow changes of the environment) and the reading is
//!
//! `m_body = Sᵀ·m_S + b + w`,
//!
//! linear in the six unknowns `x = [m_S, b]` with `H = [Sᵀ, I₃]`: a linear Kalman filter. Rotation makes `Sᵀ`
//! change and the two parts separable; while the body does not turn, the offset stays as uncertain as it was and
//! its variance enters the heading measurement's (so the heading holds on the gyro until the field is explained).
//! A reading the model cannot explain (a magnet passing by, a field that changes) fails the χ² test on the
//! innovation and is neither learnt from nor used; a field that stays unexplained for
//! [`AttitudeConfig::mag_new_field_time_s`](super::AttitudeConfig::mag_new_field_time_s) while agreeing with
//! itself becomes the new world field (the offset is kept). Heading from the offset-corrected field: the relative
//! formulation needs only relative rotations, so a heading error of the filter does not bias the offset.
//! (The hard-iron model of magnetometer calibration: e.g. D. Gebre-Egziabher et al., *Calibration of strapdown
//! magnetometers in magnetic field domain*, J. Aerospace Eng. 19(2), 2006; here learnt online from the gyro's
//! relative rotations instead of a sphere fit.)

use nalgebra::{Matrix3, Matrix6, SMatrix, Vector3, Vector6};

use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, Real};

/// Tuning of the online hard-iron estimator. Every magnitude is relative to the norm of the first magnetometer
/// reading, so the tuning does not depend on the magnetometer's unit.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
pub struct HardIron<T> {
    /// Standard deviation of the offset before any rotation, per axis, relative to the first reading's norm.
    /// Default 1.0 (a magnet as strong as the earth's field is as plausible as none).
    pub initial_offset_std: T,
    /// Measurement noise per axis, relative (sensor noise and unmodelled soft iron). Default 0.03.
    pub noise: T,
    /// Random walk of the world field in the strapdown frame, relative per √s: the strapdown frame's drift and
    /// slow changes of the environment. Default 0.01.
    pub field_random_walk: T,
    /// Random walk of the offset, relative per √s. Default 0.001.
    pub offset_random_walk: T,
    /// A reading whose innovation's normalised square exceeds this (χ², 3 degrees of freedom) is not explained by
    /// the model: neither learnt from nor used. Default 16 (a probability of 0.1% when consistent).
    pub nis_gate: T,
    /// The heading uses the corrected field only once the offset's standard deviation, relative to the field's
    /// norm, is below this (its error is a bias common to every update, which repeated updates do not average
    /// out). Default 0.03.
    pub max_offset_std: T,
    /// How long an error of the offset persists, s: the heading updates within that time share it, so each
    /// carries the offset's direction variance times the number of updates in it (`T/h`), and together they
    /// carry it once. Default 10.
    pub offset_error_time_s: T,
    /// Before the offset is learnt the raw reading is used while a zero offset is plausible,
    /// `b̂ᵀ·P_b⁻¹·b̂` below this (χ², 3 degrees of freedom). Default 11.34 (99%).
    pub zero_offset_gate: T,
}

impl<T: Real> Default for HardIron<T> {
    fn default() -> Self {
        Self {
            initial_offset_std: c(1.0),
            noise: c(0.03),
            field_random_walk: c(0.01),
            offset_random_walk: c(1e-3),
            nis_gate: c(16.0),
            max_offset_std: c(0.03),
            offset_error_time_s: c(2.0),
            zero_offset_gate: c(11.34),
        }
    }
}

/// The hard-iron estimator's state: the world field in the strapdown frame and the body-fixed offset, in the
/// magnetometer's unit, with their covariance.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct HardIronState<T: Real> {
    /// The world-fixed field expressed in the strapdown frame, `m_S`.
    pub field_strap: Vector3<T>,
    /// The body-fixed offset `b` (hard iron), body frame.
    pub offset_body: Vector3<T>,
    /// Covariance of `[m_S, b]`.
    pub covariance: Matrix6<T>,
    /// The norm of the first reading: the scale of the relative tuning.
    pub scale: T,
    /// How long the readings have been unexplained by the model while agreeing with each other, s, and the
    /// offset-corrected reading (strapdown frame) they agree with.
    pub unexplained: (T, Vector3<T>),
    /// The offset has been learnt (its standard deviation fell below [`HardIron::max_offset_std`] once).
    pub learnt: bool,
}

/// What the estimator made of one reading.
#[derive(Clone, Copy, Debug)]
pub(super) struct Corrected<T> {
    /// The offset-corrected reading, body frame.
    pub(super) field_body: Vector3<T>,
    /// The variance of its direction added by the offset's uncertainty, rad² (the offset's largest variance over
    /// the squared norm).
    pub(super) direction_var: T,
    /// How many updates share that error (at least one): the heading measurement's variance grows by
    /// `direction_var·shared`.
    pub(super) shared: T,
    /// The model explained the reading (the χ² test passed).
    pub(super) explained: bool,
}

impl<T: Real> HardIronState<T> {
    /// The state after the first reading `m_body` with the strapdown frame `strap` (body to strapdown): no offset
    /// known, `m_S = S·m_body` with the offset's uncertainty, and the correlation `cov(m_S, b) = −S·P_b` that the
    /// constraint `m_S + S·b = S·m_body` implies.
    pub(super) fn first(config: &HardIron<T>, strap: &Matrix3<T>, m_body: &Vector3<T>) -> Self {
        let scale = m_body.norm();
        let var = (config.initial_offset_std * scale).powi(2);
        let noise_var = (config.noise * scale).powi(2);
        let mut covariance = Matrix6::zeros();
        covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * (var + noise_var)));
        covariance.fixed_view_mut::<3, 3>(3, 3).copy_from(&(Matrix3::identity() * var));
        covariance.fixed_view_mut::<3, 3>(0, 3).copy_from(&(strap * (-var)));
        covariance.fixed_view_mut::<3, 3>(3, 0).copy_from(&(strap.transpose() * (-var)));
        Self {
            field_strap: strap * m_body,
            offset_body: Vector3::zeros(),
            covariance,
            scale,
            unexplained: (T::zero(), Vector3::zeros()),
            learnt: false,
        }
    }

    /// The offset's largest variance of the three axes, in the squared unit of the readings.
    pub fn offset_var(&self) -> T {
        self.covariance[(3, 3)].max(self.covariance[(4, 4)]).max(self.covariance[(5, 5)])
    }

    /// Whether a zero offset is within the estimate's uncertainty: `b̂ᵀ·P_b⁻¹·b̂ ≤ gate`.
    pub(super) fn offset_plausibly_zero(&self, gate: T) -> bool {
        let pb = self.covariance.fixed_view::<3, 3>(3, 3).into_owned();
        cholesky_lower(&pb).is_some_and(|l| self.offset_body.dot(&cholesky_solve(&l, &self.offset_body)) <= gate)
    }

    /// One time update over `dt_s` and one measurement update by the reading `m_body` with the strapdown frame
    /// `strap`; with `new_field_time_s`, a reading unexplained that long, consistently, becomes the new world field.
    /// `strap_drift_var` is the variance the strapdown frame's rotation gained over the interval from the gyro's
    /// scale errors, rad² (the filter's rate-proportional noise): the field seen in it drifts by as much.
    /// Returns the corrected reading, or `None` if the arithmetic failed (the state is then unchanged).
    pub(super) fn update(
        &mut self,
        config: &HardIron<T>,
        strap: &Matrix3<T>,
        m_body: &Vector3<T>,
        (dt_s, strap_drift_var): (T, T),
        new_field_time_s: Option<T>,
    ) -> Option<Corrected<T>> {
        let s2 = self.scale * self.scale;
        let mut p = self.covariance;
        let qf = (config.field_random_walk * config.field_random_walk * dt_s + strap_drift_var) * s2;
        let qb = config.offset_random_walk * config.offset_random_walk * s2 * dt_s;
        for i in 0..3 {
            p[(i, i)] += qf;
            p[(i + 3, i + 3)] += qb;
        }
        let mut h = SMatrix::<T, 3, 6>::zeros();
        h.fixed_view_mut::<3, 3>(0, 0).copy_from(&strap.transpose());
        h.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
        let predicted = strap.transpose() * self.field_strap + self.offset_body;
        let innovation = m_body - predicted;
        let noise = Matrix3::identity() * (config.noise * config.noise * s2);
        let p_ht = p * h.transpose();
        let l = cholesky_lower(&(h * p_ht + noise))?;
        let nis = innovation.dot(&cholesky_solve(&l, &innovation));
        if !nis.is_finite() {
            return None;
        }
        let explained = nis <= config.nis_gate;
        let mut next = *self;
        if explained {
            let gain = cholesky_solve(&l, &p_ht.transpose()).transpose();
            let dx: Vector6<T> = gain * innovation;
            let a = Matrix6::identity() - gain * h;
            let post = a * p * a.transpose() + gain * noise * gain.transpose();
            next.covariance = (post + post.transpose()) * c::<T>(0.5);
            next.field_strap += Vector3::new(dx[0], dx[1], dx[2]);
            next.offset_body += Vector3::new(dx[3], dx[4], dx[5]);
            next.unexplained = (T::zero(), Vector3::zeros());
        } else {
            next.covariance = p;
            let corrected_strap = strap * (m_body - self.offset_body);
            let (duration, anchor) = next.unexplained;
            let agrees =
                duration > T::zero() && (corrected_strap - anchor).norm() <= c::<T>(5.0) * config.noise * self.scale;
            next.unexplained = if agrees { (duration + dt_s, anchor) } else { (dt_s, corrected_strap) };
            if new_field_time_s.is_some_and(|t| next.unexplained.0 >= t) {
                // A new homogeneous field: it replaces the world field, with the offset kept.
                next.field_strap = corrected_strap;
                let pb = p.fixed_view::<3, 3>(3, 3).into_owned();
                let mut fresh = Matrix6::zeros();
                fresh.fixed_view_mut::<3, 3>(0, 0).copy_from(&(strap * pb * strap.transpose() + noise));
                fresh.fixed_view_mut::<3, 3>(3, 3).copy_from(&pb);
                fresh.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(strap * pb)));
                fresh.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-(pb * strap.transpose())));
                next.covariance = fresh;
                next.unexplained = (T::zero(), Vector3::zeros());
            }
        }
        cholesky_lower(&next.covariance)?;
        let field_body = m_body - next.offset_body;
        let n2 = field_body.norm_squared();
        if !(n2.is_finite() && n2 > T::zero()) {
            return None;
        }
        *self = next;
        let shared = (config.offset_error_time_s / dt_s).max(T::one());
        Some(Corrected { field_body, direction_var: self.offset_var() / n2, shared, explained })
    }
}
