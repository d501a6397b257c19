//! The intrinsic unscented Kalman filter on SO(3)×R³ (\[Kang18\] Sec. 4.3.4).

use nalgebra::{Matrix6, UnitQuaternion, Vector3, Vector6};

use super::config::{AttitudeConfig, ConfigError};
use super::preprocess::MIN_SIN_ACC_MAG;
pub use super::report::{AttitudeError, Input, UpdateReport, VectorUse};
pub(super) use super::state::Faults;
pub use super::state::{AttitudeState, Auxiliary, FaultState, MagReference, Preintegration, BIAS, THETA};
use super::unscented::{rotation_mean, sigma_points_from_factor, UkfWeights, SIGMA_POINTS};
use super::wahba::{self, DirectionObservation};
use crate::imu::{duration_s, ImuSample};
use crate::lie::so3;
use crate::linalg::cholesky_lower;
use crate::{c, Real};

/// The prior of an unscented update (after its time update, before its measurements) and the cross-covariance
/// `cov(x⁺ before, x⁻)` of that time update: what the smoother keeps per update.
#[derive(Clone, Copy, Debug)]
#[cfg_attr(not(feature = "std"), allow(dead_code))] // (the smoother is std)
pub(super) struct Prior<T: Real> {
    pub(super) world_from_body: UnitQuaternion<T>,
    pub(super) gyro_bias_rps: Vector3<T>,
    pub(super) covariance: Matrix6<T>,
    pub(super) cross: Matrix6<T>,
}

impl<T: Real> Prior<T> {
    fn of(state: &AttitudeState<T>, cross: Matrix6<T>) -> Self {
        Self {
            world_from_body: state.world_from_body,
            gyro_bias_rps: state.gyro_bias_rps,
            covariance: state.covariance,
            cross,
        }
    }
}

/// The gyro increment of a time update: one sample `(ω, h)`, or the samples gathered in the state's `pending`.
enum Increment<'a, T: Real> {
    Sample(&'a Vector3<T>, T),
    Preintegrated,
}

/// Removes the rounding drift of a product of unit quaternions.
pub(super) fn renormalized<T: Real>(q: UnitQuaternion<T>) -> UnitQuaternion<T> {
    UnitQuaternion::new_normalize(q.into_inner())
}

/// The same to first order, `q·(3 − ‖q‖²)/2`, without a square root or division: for the per-sample products,
/// whose norm drifts from one by a few ε per step, it brings the norm back to one within rounding.
pub(super) fn renormalized_fast<T: Real>(q: UnitQuaternion<T>) -> UnitQuaternion<T> {
    let q = q.into_inner();
    UnitQuaternion::new_unchecked(q * ((c::<T>(3.0) - q.norm_squared()) * c(0.5)))
}

/// The symmetric part of a covariance (rounding makes the products of an update slightly asymmetric).
pub(super) fn symmetrized<T: Real>(p: Matrix6<T>) -> Matrix6<T> {
    (p + p.transpose()) * c::<T>(0.5)
}

pub(super) fn unit<T: Real>(v: &Vector3<T>, input: Input) -> Result<(Vector3<T>, T), AttitudeError> {
    if !v.iter().all(|x| x.is_finite()) {
        return Err(AttitudeError::NonFinite(input));
    }
    let n = v.norm();
    if n.partial_cmp(&c::<T>(1e-18)) != Some(core::cmp::Ordering::Greater) || !n.is_finite() {
        return Err(AttitudeError::ZeroNorm(input));
    }
    Ok((v / n, n))
}

/// What [`unit`] accepts, without computing the direction (no square root or division when the squared norm is
/// representable): for a reading that is only validated where it is gathered.
pub(super) fn check_unit<T: Real>(v: &Vector3<T>, input: Input) -> Result<(), AttitudeError> {
    let n_sq = v.norm_squared();
    if n_sq > c::<T>(1e-36) && n_sq.is_finite() {
        return Ok(());
    }
    unit(v, input).map(|_| ())
}

/// The attitude filter: the intrinsic UKF on SO(3)×R³ of Kang 2018 with the Wahba-problem measurement.
///
/// Call [`step`](Self::step) once per IMU sample (or [`predict`](Self::predict) and
/// [`update`](Self::update) separately). The first accepted accelerometer sample initialises the orientation
/// (from Wahba's problem with a magnetometer, with the heading referenced to magnetic north; from gravity alone
/// otherwise, with zero yaw), unless a state was given with [`with_state`](Self::with_state).
///
/// Beyond the thesis:
/// - noise is parameterised by densities and each sample has its own interval;
/// - without a usable magnetometer sample the update is the 2-D gravity direction measurement (the Wahba
///   measurement in the limit σ₂ → ∞, whose information about the heading is zero), where the thesis's vector
///   selector substitutes the prediction `R̂ᵀ·r₂` and so claims heading information it never measured;
/// - the covariance update uses the Joseph form before the `J_l` correction of Eq. (4.3.50);
/// - every call is transactional: an error leaves the state untouched;
/// - with the default configuration, the robust preprocessing that [`AttitudeConfig`] documents field by field
///   (accelerometer low-pass, heading-only magnetometer, rest detection, rate-proportional noise, updates at a set
///   rate); [`AttitudeConfig::thesis`] turns it all off.
#[derive(Clone, Debug)]
pub struct AttitudeFilter<T: Real> {
    pub(super) config: AttitudeConfig<T>,
    weights: UkfWeights<T>,
    state: Option<AttitudeState<T>>,
    /// The lower Cholesky factor of the state's covariance: the proof that it is positive definite, and the
    /// square root the next time update draws its sigma points from.
    factor: Matrix6<T>,
    /// The accelerometer low-pass coefficients `[h, a₁, a₂, a₃]` for the last sample interval `h` (derived from
    /// the configuration and `h`, so equality ignores it).
    pub(super) lowpass_coefficients: [T; 4],
}

/// Two filters are equal when their configurations and states are (the derived values follow from those).
impl<T: Real> PartialEq for AttitudeFilter<T> {
    fn eq(&self, other: &Self) -> bool {
        self.config == other.config && self.state == other.state
    }
}

impl<T: Real> AttitudeFilter<T> {
    /// A filter that initialises itself from its first accepted measurement.
    pub fn new(config: AttitudeConfig<T>) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self {
            weights: UkfWeights::new(config.ukf_alpha, config.ukf_beta),
            config,
            state: None,
            factor: Matrix6::zeros(),
            lowpass_coefficients: [T::zero(); 4],
        })
    }

    /// A filter that starts from a given state (validated like [`set_state`](Self::set_state)).
    pub fn with_state(config: AttitudeConfig<T>, state: AttitudeState<T>) -> Result<Self, AttitudeError> {
        let mut filter = Self::new(config)?;
        filter.set_state(state)?;
        Ok(filter)
    }

    /// The configuration.
    pub fn config(&self) -> &AttitudeConfig<T> {
        &self.config
    }

    /// The unscented-transform weights derived from the configuration.
    pub fn weights(&self) -> &UkfWeights<T> {
        &self.weights
    }

    /// The state, once initialised.
    pub fn state(&self) -> Option<&AttitudeState<T>> {
        self.state.as_ref()
    }

    /// Whether the filter has a state.
    pub fn is_initialized(&self) -> bool {
        self.state.is_some()
    }

    /// The current orientation estimate, body to world (ENU), once initialised (with gathered samples, the
    /// estimate of the last update followed by their gyro integration).
    pub fn world_from_body(&self) -> Option<UnitQuaternion<T>> {
        self.state.map(|s| s.current_world_from_body())
    }

    /// The gyro-bias estimate, rad/s, once initialised.
    pub fn gyro_bias_rps(&self) -> Option<Vector3<T>> {
        self.state.map(|s| s.gyro_bias_rps)
    }

    /// Replaces the state after checking it: a last measurement no later than the estimate, finite values, a unit quaternion (renormalised when its norm is
    /// within 1e-3 of one), a magnetic reference with a positive norm and an angle in (0, π), and a covariance
    /// that is symmetric positive definite (it is symmetrised), and so for the hard-iron estimator's state when it
    /// has one (finite, a positive scale).
    pub fn set_state(&mut self, state: AttitudeState<T>) -> Result<(), AttitudeError> {
        let q = state.world_from_body.quaternion();
        let q_norm = q.norm();
        let finite = q.coords.iter().all(|x| x.is_finite()) && state.gyro_bias_rps.iter().all(|x| x.is_finite());
        if !finite || (q_norm - T::one()).abs() > c(1e-3) || state.measurement_t_ns > state.t_ns {
            return Err(AttitudeError::InvalidState);
        }
        if let Some(m) = state.mag_reference {
            let ok = m.norm.is_finite()
                && m.norm > T::zero()
                && m.field_angle_rad.is_finite()
                && m.field_angle_rad > T::zero()
                && m.field_angle_rad < T::pi();
            if !ok {
                return Err(AttitudeError::InvalidState);
            }
        }
        let mut state = state;
        if let Some(h) = state.aux.hard_iron.as_mut() {
            h.covariance = symmetrized(h.covariance);
            let values = h.covariance.iter().chain(h.field_strap.iter()).chain(h.offset_body.iter());
            let finite = values.copied().all(|x| x.is_finite()) && h.unexplained.0.is_finite();
            let ok = finite && h.scale.is_finite() && h.scale > T::zero() && cholesky_lower(&h.covariance).is_some();
            if !ok {
                return Err(AttitudeError::InvalidState);
            }
        }
        // A quaternion that is unit to rounding is kept bit for bit, so that a saved state restores exactly; the
        // strapdown frame's too (`AttitudeState::new` copies the orientation there: a strapdown matrix from a
        // quaternion off unit by 1e-3 is no rotation, and made the hard-iron covariance indefinite, found by the
        // fuzz target attitude_calls).
        let unit_or_normalized = |q: UnitQuaternion<T>| -> Option<UnitQuaternion<T>> {
            let n = q.quaternion().norm();
            if !(q.coords.iter().all(|x| x.is_finite()) && (n - T::one()).abs() <= c(1e-3)) {
                None
            } else if (n - T::one()).abs() > c::<T>(8.0) * T::default_epsilon() {
                Some(UnitQuaternion::new_normalize(q.into_inner()))
            } else {
                Some(q)
            }
        };
        let world_from_body = unit_or_normalized(state.world_from_body).ok_or(AttitudeError::InvalidState)?;
        state.aux.strap_from_body = unit_or_normalized(state.aux.strap_from_body).ok_or(AttitudeError::InvalidState)?;
        let covariance = symmetrized(state.covariance);
        self.commit(AttitudeState { world_from_body, covariance, ..state }).map_err(|_| AttitudeError::InvalidState)
    }

    /// Makes `state` the filter's state if its covariance, symmetrised, is positive definite; otherwise leaves
    /// everything as it was.
    /// The covariances the filter computes are exactly symmetric (every update symmetrises); `set_state`
    /// symmetrises what it is given.
    fn commit(&mut self, state: AttitudeState<T>) -> Result<(), AttitudeError> {
        let factor = cholesky_lower(&state.covariance).ok_or(AttitudeError::Numerical)?;
        self.state = Some(state);
        self.factor = factor;
        Ok(())
    }

    /// Forgets the state; the next measurement initialises the filter again.
    pub fn reset(&mut self) {
        self.state = None;
    }

    /// The interval from `previous_ns` to `t_ns`, s, which must be positive and at most
    /// [`AttitudeConfig::max_dt_s`]. The difference is taken in integers (`crate::imu::duration_s`).
    fn interval_s(&self, previous_ns: i64, t_ns: i64) -> Result<T, AttitudeError> {
        if t_ns <= previous_ns {
            return Err(AttitudeError::NonPositiveTimeStep { previous_ns, t_ns });
        }
        // (An interval that does not fit an i64 is too large.)
        let dt_s = t_ns.checked_sub(previous_ns).map(|_| duration_s::<T>(previous_ns, t_ns));
        match dt_s {
            Some(dt_s) if dt_s <= self.config.max_dt_s => Ok(dt_s),
            _ => Err(AttitudeError::TimeStepTooLarge { previous_ns, t_ns }),
        }
    }

    /// Processes one sample: the time update with its gyro reading over the interval since the estimate's time
    /// (the reading is held over it), then the measurement update with its accelerometer and `mag_body` (the
    /// magnetometer, any unit; `None` for a 6-axis IMU or a missing sample). On an uninitialised filter the sample
    /// initialises it at its time instead. With [`AttitudeConfig::update_rate_hz`] the unscented updates run at
    /// that rate and the samples in between are gathered (the returned report then says [`VectorUse::Pending`]).
    pub fn step(
        &mut self,
        sample: &ImuSample<T>,
        mag_body: Option<&Vector3<T>>,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        self.step_recorded(sample, mag_body, None)
    }

    /// [`step`](Self::step), keeping in `record` the prior of the unscented update it ran (if it ran one) and the
    /// cross-covariance of the time update, for the smoother. Inlined into both callers, so that the hot path of
    /// `step` is compiled with `record = None` (one shared copy cost `update_batch` 13% per sample).
    #[inline(always)]
    pub(super) fn step_recorded(
        &mut self,
        sample: &ImuSample<T>,
        mag_body: Option<&Vector3<T>>,
        mut record: Option<&mut Option<Prior<T>>>,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        let Some(state) = self.state.as_ref() else {
            self.check_sample(sample)?;
            return self.initialize(&sample.acc_body_mps2, mag_body, sample.t_ns);
        };
        let dt_s = self.interval_s(state.t_ns, sample.t_ns)?;
        // The measurement stands for the interval since the last one (the same as `dt_s` unless `predict` ran).
        let measurement_dt_s = if state.measurement_t_ns == state.t_ns {
            dt_s
        } else {
            self.interval_s(state.measurement_t_ns, sample.t_ns)?
        };
        self.check_sample(sample)?;
        self.refresh_lowpass(measurement_dt_s);
        let state = self.state.as_ref().ok_or(AttitudeError::NotInitialized)?;
        let Some(rate) = self.config.update_rate_hz else {
            let mut next = *state;
            let bias = next.gyro_bias_rps;
            let (up, _) = unit(&sample.acc_body_mps2, Input::Accelerometer)?;
            let faults =
                self.detect_faults(&mut next.aux, &mut next.pending, &state.world_from_body, &bias, sample, &up, dt_s);
            let mut cross = Matrix6::zeros();
            let want = record.is_some().then_some(&mut cross);
            self.propagate(&mut next, &self.factor, &Increment::Sample(&sample.gyr_body_rps, dt_s), want)?;
            if let Some(r) = record.as_deref_mut() {
                *r = Some(Prior::of(&next, cross));
            }
            self.advance_aux(&mut next.aux, &bias, &sample.gyr_body_rps, dt_s);
            let rate_sq = (sample.gyr_body_rps - bias).norm_squared();
            let report =
                self.correct(&mut next, &sample.acc_body_mps2, mag_body, measurement_dt_s, rate_sq, &faults)?;
            next.t_ns = sample.t_ns;
            next.measurement_t_ns = sample.t_ns;
            self.commit(next)?;
            return Ok(report.with_faults(faults));
        };
        let acc = unit(&sample.acc_body_mps2, Input::Accelerometer)?;
        if let Some(m) = mag_body {
            check_unit(m, Input::Magnetometer)?;
        }
        // Gather the sample into copies of the small parts of the state: gyro preintegration, strapdown frame,
        // low-passes, magnetometer sum.
        let (mut pending, mut aux) = (state.pending, state.aux);
        let faults = self.detect_faults(
            &mut aux,
            &mut pending,
            &state.current_world_from_body(),
            &state.gyro_bias_rps,
            sample,
            &acc.0,
            dt_s,
        );
        let u = (sample.gyr_body_rps - state.gyro_bias_rps) * dt_s;
        let e = so3::exp(&u);
        pending.d_delta_d_bias =
            e.to_rotation_matrix().into_inner().transpose() * pending.d_delta_d_bias - so3::right_jacobian(&u) * dt_s;
        pending.delta = renormalized_fast(pending.delta * e);
        pending.dt_s += dt_s;
        pending.rate_sq_dt += u.norm_squared() / dt_s;
        self.advance_aux_by(&mut aux, &e, &sample.gyr_body_rps, dt_s);
        if let Some(m) = mag_body {
            pending.mag_sum_strap += aux.strap_from_body * m;
            pending.mag_samples += 1;
        }
        let lowpass_before = aux.acc_lowpass_strap;
        let mut gravity = self.preprocess(&mut aux, &sample.acc_body_mps2, acc, measurement_dt_s)?;
        super::faults::apply_to_gravity(&mut aux, &mut gravity, acc, lowpass_before, &faults);
        let finite = pending.delta.coords.iter().chain(pending.d_delta_d_bias.iter()).all(|x| x.is_finite())
            && aux.strap_from_body.coords.iter().all(|x| x.is_finite());
        if !finite {
            return Err(AttitudeError::Numerical);
        }
        // Due when the next sample would overshoot the update interval by more than it undershoots now.
        let interval = T::one() / rate;
        if pending.dt_s + dt_s * c(0.5) < interval {
            // The covariance is unchanged, so is its factor: only the gathered parts and the times are written.
            if let Some(s) = self.state.as_mut() {
                s.pending = pending;
                s.aux = aux;
                s.t_ns = sample.t_ns;
                s.measurement_t_ns = sample.t_ns;
            }
            let mag_use = if mag_body.is_some() { VectorUse::Pending } else { VectorUse::Absent };
            return Ok(UpdateReport::empty(VectorUse::Pending, mag_use).with_faults(faults));
        }
        let mut next = AttitudeState { pending, aux, t_ns: sample.t_ns, measurement_t_ns: sample.t_ns, ..*state };
        let dt_update = next.pending.dt_s;
        let mag_mean = (next.pending.mag_samples > 0).then(|| {
            next.aux.strap_from_body.inverse() * (next.pending.mag_sum_strap / c::<T>(next.pending.mag_samples as f64))
        });
        let mag_mean = mag_mean.map(|m| unit(&m, Input::Magnetometer)).transpose()?;
        let rate_sq = next.pending.rate_sq_dt / dt_update;
        let mut cross = Matrix6::zeros();
        let want = record.is_some().then_some(&mut cross);
        self.propagate(&mut next, &self.factor, &Increment::Preintegrated, want)?;
        if let Some(r) = record {
            *r = Some(Prior::of(&next, cross));
        }
        let report = self.measure(&mut next, gravity, mag_mean, dt_update, rate_sq)?;
        self.commit(next)?;
        Ok(report.with_faults(faults))
    }

    /// A working copy of the state with the unscented time update run over the samples gathered by
    /// [`step`](Self::step), if any, and the Cholesky factor of its covariance, so that [`predict`](Self::predict)
    /// and [`update`](Self::update) continue from a state without pending samples.
    fn flushed(&self) -> Result<(AttitudeState<T>, Matrix6<T>), AttitudeError> {
        let mut state = self.state.ok_or(AttitudeError::NotInitialized)?;
        if state.pending.dt_s == T::zero() {
            return Ok((state, self.factor));
        }
        self.propagate(&mut state, &self.factor, &Increment::Preintegrated, None)?;
        let factor = cholesky_lower(&state.covariance).ok_or(AttitudeError::Numerical)?;
        Ok((state, factor))
    }

    /// The time update alone (\[Kang18\] Sec. 4.3.4.2): integrates the gyro reading, held, from the estimate's
    /// time to `t_ns`, which becomes the estimate's time.
    pub fn predict(&mut self, gyr_body_rps: &Vector3<T>, t_ns: i64) -> Result<(), AttitudeError> {
        let state = self.state.as_ref().ok_or(AttitudeError::NotInitialized)?;
        let dt_s = self.interval_s(state.t_ns, t_ns)?;
        super::faults::check_reading(gyr_body_rps, Input::Gyroscope, self.config.max_gyro_rps)?;
        let (mut next, factor) = self.flushed()?;
        let bias = next.gyro_bias_rps;
        self.propagate(&mut next, &factor, &Increment::Sample(gyr_body_rps, dt_s), None)?;
        self.advance_aux(&mut next.aux, &bias, gyr_body_rps, dt_s);
        next.t_ns = t_ns;
        self.commit(next)
    }

    /// The measurement update alone (\[Kang18\] Sec. 4.3.4.3) by an accelerometer (and magnetometer) sample taken
    /// at `t_ns`. It stands for the interval since the previous measurement, which scales its noise (see
    /// [`AttitudeConfig`]) and must be positive and at most [`AttitudeConfig::max_dt_s`]. `t_ns` may not precede
    /// the estimate's time; a later `t_ns` becomes the estimate's time without a time update (the orientation is
    /// held: call [`predict`](Self::predict) first to integrate the gyro). On an uninitialised filter the sample
    /// initialises it at `t_ns`.
    pub fn update(
        &mut self,
        acc_body_mps2: &Vector3<T>,
        mag_body: Option<&Vector3<T>>,
        t_ns: i64,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        super::faults::check_reading(acc_body_mps2, Input::Accelerometer, self.config.max_acc_mps2)?;
        let Some(state) = self.state.as_ref() else {
            return self.initialize(acc_body_mps2, mag_body, t_ns);
        };
        if t_ns < state.t_ns {
            return Err(AttitudeError::NonPositiveTimeStep { previous_ns: state.t_ns, t_ns });
        }
        let dt_s = self.interval_s(state.measurement_t_ns, t_ns)?;
        self.refresh_lowpass(dt_s);
        let (mut next, _) = self.flushed()?;
        let report = self.correct(&mut next, acc_body_mps2, mag_body, dt_s, T::zero(), &Faults::default())?;
        next.t_ns = t_ns;
        next.measurement_t_ns = t_ns;
        self.commit(next)?;
        Ok(report)
    }

    /// Initialisation (\[Kang18\] Sec. 4.3.4.1): the orientation from Wahba's problem on the first measurement,
    /// taken at `t_ns`.
    fn initialize(
        &mut self,
        acc_body_mps2: &Vector3<T>,
        mag_body: Option<&Vector3<T>>,
        t_ns: i64,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        let (up_body, acc_norm) = unit(acc_body_mps2, Input::Accelerometer)?;
        let mag = mag_body.map(|m| unit(m, Input::Magnetometer)).transpose()?;
        if !self.acc_passes_gate(acc_norm) {
            let mag_use = if mag.is_some() { VectorUse::NotUsable } else { VectorUse::Absent };
            return Ok(UpdateReport::empty(VectorUse::RejectedNorm, mag_use));
        }
        let tilt = so3::exp(&so3::rotation_between_unit(&up_body, &Vector3::z()));
        let (world_from_body, mag_reference, mag_use) = match mag {
            None => (tilt, None, VectorUse::Absent),
            Some((mag_dir, _)) if up_body.cross(&mag_dir).norm() < c(MIN_SIN_ACC_MAG) => {
                (tilt, None, VectorUse::RejectedParallel)
            }
            Some((mag_dir, mag_norm)) => {
                let angle = self.config.mag_field_angle_rad.unwrap_or_else(|| up_body.dot(&mag_dir).acos());
                let reference = MagReference { field_angle_rad: angle, norm: mag_norm };
                let obs = [
                    DirectionObservation { body: up_body, world: Vector3::z(), variance: T::one() },
                    DirectionObservation { body: mag_dir, world: reference.direction_world(), variance: T::one() },
                ];
                let q = wahba::solve_two(&obs[0], &obs[1]).map_err(|_| AttitudeError::Numerical)?;
                (q, Some(reference), VectorUse::Used)
            }
        };
        let a2 = self.config.initial_attitude_std_rad * self.config.initial_attitude_std_rad;
        let b2 = self.config.initial_bias_std_rps * self.config.initial_bias_std_rps;
        let covariance = Matrix6::from_diagonal(&Vector6::new(a2, a2, a2, b2, b2, b2));
        let mut state = AttitudeState::new(t_ns, world_from_body, Vector3::zeros(), covariance);
        state.mag_reference = mag_reference;
        self.commit(state)?;
        Ok(UpdateReport { initialized: true, ..UpdateReport::empty(VectorUse::Used, mag_use) })
    }

    /// The unscented time update (\[Kang18\] Eqs. (4.3.34)–(4.3.42)): sigma points, propagation
    /// `Υ_R = R·Exp((ω − b)·h)`, `Υ_b = b` (Eq. (4.3.38)), group mean (Algorithm 5, Eq. (4.3.39)) and covariance
    /// `Σ w_c·q·qᵀ + N_k` (Eq. (4.3.40)). Over gathered samples the increment of each sigma point is the
    /// preintegrated `ΔR̂·Exp(J·(b_i − b̂))`, exact to first order in `b_i − b̂` (below 10⁻⁹ rad at these sizes).
    /// With `cross`, also the cross-covariance `Σ w_c·s·qᵀ` of the state before (sigma deviations `s`) and after
    /// (deviations `q`), which the Rauch–Tung–Striebel smoother needs.
    #[inline(never)]
    fn propagate(
        &self,
        state: &mut AttitudeState<T>,
        factor: &Matrix6<T>,
        increment: &Increment<'_, T>,
        cross: Option<&mut Matrix6<T>>,
    ) -> Result<(), AttitudeError> {
        let w = &self.weights;
        // `factor` is the lower Cholesky factor of `state.covariance`.
        let then = match increment {
            Increment::Preintegrated => Some(&state.pending.delta),
            Increment::Sample(..) => None,
        };
        let (mut rot, bias) = sigma_points_from_factor(state, factor, w.gamma, then);
        let (dt_s, rate_sq_dt) = match *increment {
            Increment::Sample(gyr_body_rps, dt_s) => {
                for (r, b) in rot.iter_mut().zip(bias.iter()) {
                    *r *= so3::exp(&((gyr_body_rps - b) * dt_s));
                }
                (dt_s, (gyr_body_rps - state.gyro_bias_rps).norm_squared() * dt_s)
            }
            Increment::Preintegrated => {
                let p = &state.pending;
                for (r, b) in rot.iter_mut().zip(bias.iter()) {
                    let db = b - state.gyro_bias_rps;
                    // `r` already holds Exp(±γ·s)·R̂·ΔR̂.
                    *r *= so3::exp(&(p.d_delta_d_bias * db));
                }
                (p.dt_s, p.rate_sq_dt)
            }
        };
        let (mean_rot, deviations) = rotation_mean(&rot, w, self.config.mean_iterations);
        // The bias part of the group mean is exact after one pass: Log((R_i,b_i)(R_T,b_T)⁻¹) = (…, b_i − b_T).
        let mut mean_bias = bias[0] * w.mean_center;
        for b in &bias[1..] {
            mean_bias += b * w.other;
        }
        let mut covariance = Matrix6::zeros();
        for i in 0..SIGMA_POINTS {
            let (dr, db) = (deviations[i], bias[i] - mean_bias);
            let q = Vector6::new(dr.x, dr.y, dr.z, db.x, db.y, db.z);
            let weight = if i == 0 { w.cov_center } else { w.other };
            covariance.syger(weight, &q, &q, T::one());
        }
        // `syger` filled the lower triangle.
        covariance.fill_upper_triangle_with_lower_triangle();
        if let Some(cross) = cross {
            // Point 1 + j sits at +γ·L_j, point 7 + j at −γ·L_j; the centre has no deviation.
            *cross = Matrix6::zeros();
            for j in 0..6 {
                let s = factor.column(j) * w.gamma;
                for (i, sign) in [(1 + j, T::one()), (7 + j, -T::one())] {
                    let (dr, db) = (deviations[i], bias[i] - mean_bias);
                    let q = Vector6::new(dr.x, dr.y, dr.z, db.x, db.y, db.z);
                    *cross += (s * (sign * w.other)) * q.transpose();
                }
            }
        }
        let g2 = self.config.gyro_noise_density * self.config.gyro_noise_density * dt_s;
        // The rate-proportional part enters the tilt (world x, y) only: it is there to let gravity correct the
        // integration of fast rotations sooner, not to hand the heading to the magnetometer.
        let s2 = self.config.gyro_scale_noise.map_or(T::zero(), |k| rate_sq_dt * k * k);
        let w2 = self.config.gyro_bias_random_walk * self.config.gyro_bias_random_walk * dt_s;
        covariance += Matrix6::from_diagonal(&Vector6::new(g2 + s2, g2 + s2, g2, w2, w2, w2));
        let fault = state.pending.fault_cov_world;
        let mut rr = covariance.fixed_view_mut::<3, 3>(0, 0);
        rr += fault;
        if !covariance.iter().all(|x| x.is_finite()) {
            return Err(AttitudeError::Numerical);
        }
        state.world_from_body = renormalized(mean_rot);
        state.gyro_bias_rps = mean_bias;
        state.covariance = covariance;
        state.pending = Preintegration::empty();
        Ok(())
    }
}
