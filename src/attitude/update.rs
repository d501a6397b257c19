//! The measurement update (\[Kang18\] Sec. 4.3.4.3, Eqs. (4.3.43)–(4.3.50)): the bias at rest, then gravity and
//! the magnetic field, as the Wahba measurement or as gravity followed by a heading; and the Kalman correction they
//! share.

use nalgebra::{SMatrix, SVector, Vector3};

use super::config::MagUpdate;
use super::filter::{
    renormalized, symmetrized, unit, AttitudeError, AttitudeFilter, AttitudeState, Faults, Input, MagReference,
    UpdateReport, VectorUse,
};
use super::hard_iron::HardIronState;
use super::preprocess::Gravity;
use super::wahba::{self, DirectionObservation};
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, Real};

impl<T: Real> AttitudeFilter<T> {
    /// The measurement update (\[Kang18\] Eqs. (4.3.43)–(4.3.50)), with the preprocessing beyond the thesis that
    /// the configuration enables.
    pub(super) fn correct(
        &self,
        state: &mut AttitudeState<T>,
        acc_body_mps2: &Vector3<T>,
        mag_body: Option<&Vector3<T>>,
        dt_s: T,
        rate_sq: T,
        faults: &Faults,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        let acc = unit(acc_body_mps2, Input::Accelerometer)?;
        let mag = mag_body.map(|m| unit(m, Input::Magnetometer)).transpose()?;
        let lowpass_before = state.aux.acc_lowpass_strap;
        let mut gravity = self.preprocess(&mut state.aux, acc_body_mps2, acc, dt_s)?;
        super::faults::apply_to_gravity(&mut state.aux, &mut gravity, acc, lowpass_before, faults);
        self.measure(state, gravity, mag, dt_s, rate_sq)
    }

    /// The updates from a preprocessed gravity direction and magnetometer (direction, norm), standing for the
    /// interval `dt_s`: the bias at rest, then gravity and the field (Wahba or gravity-then-heading), then the χ²
    /// gate. `rate_sq` is the mean squared angular rate over the interval, rad²/s² (the magnetometer's timing
    /// noise). Works in place on the caller's working copy (the caller discards it on an error).
    #[inline(never)]
    pub(super) fn measure(
        &self,
        next: &mut AttitudeState<T>,
        gravity: Gravity<T>,
        mag: Option<(Vector3<T>, T)>,
        dt_s: T,
        rate_sq: T,
    ) -> Result<UpdateReport<T>, AttitudeError> {
        let Gravity { up_body, gate_norm, resting, stuck, .. } = gravity;
        if resting {
            self.rest_bias_update(next, dt_s)?;
        }
        if stuck {
            let mag_use = if mag.is_some() { VectorUse::NotUsable } else { VectorUse::Absent };
            return Ok(UpdateReport::empty(VectorUse::RejectedFault, mag_use));
        }
        if !self.acc_passes_gate(gate_norm) {
            let mag_use = if mag.is_some() { VectorUse::NotUsable } else { VectorUse::Absent };
            return Ok(UpdateReport::empty(VectorUse::RejectedNorm, mag_use));
        }
        let (mag, mut mag_var, heading_var) = self.hard_iron(next, &up_body, mag, dt_s, rate_sq)?;
        // The offset has just been learnt: the heading the raw readings gave is as uncertain as the difference.
        next.covariance[(2, 2)] += heading_var;
        let (mag_dir, mag_use) = match mag {
            Err(rejected) => (None, rejected),
            Ok(None) => (None, VectorUse::Absent),
            Ok(Some((dir, norm))) => match self.check_mag(next, &up_body, &dir, norm, dt_s) {
                VectorUse::Used => (Some(dir), VectorUse::Used),
                other => (None, other),
            },
        };
        let acc_var = self.config.acc_direction_noise_density * self.config.acc_direction_noise_density / dt_s;
        mag_var += self.config.mag_direction_noise_density * self.config.mag_direction_noise_density / dt_s;
        if let Some(sigma_t) = self.config.mag_time_std_s {
            mag_var += rate_sq * sigma_t * sigma_t;
        }
        // What a χ² gate restores if it rejects the update.
        let before = self.config.nis_gate.map(|_| (next.world_from_body, next.gyro_bias_rps, next.covariance));
        let (nis, dof, innovation) = match (mag_dir, next.mag_reference, self.config.mag_update) {
            (Some(mag_dir), Some(reference), MagUpdate::Wahba) => {
                let (nis, innovation) = self.wahba_update(next, &up_body, &mag_dir, &reference, acc_var, mag_var)?;
                (nis, 3, innovation)
            }
            (mag_dir, _, _) => {
                let (mut nis, mut innovation) = self.gravity_update(next, &up_body, acc_var)?;
                let mut dof = 2;
                if let Some((psi, heading_nis)) =
                    mag_dir.map(|m| heading_update(next, &m, mag_var)).transpose()?.flatten()
                {
                    nis += heading_nis;
                    innovation.z = psi;
                    dof = 3;
                }
                (nis, dof, innovation)
            }
        };
        let mut report = UpdateReport { dof, innovation, nis, ..UpdateReport::empty(VectorUse::Used, mag_use) };
        if self.config.nis_gate.is_some_and(|gate| nis > gate) {
            report.acc = VectorUse::RejectedInnovation;
            if report.mag == VectorUse::Used {
                report.mag = VectorUse::RejectedInnovation;
            }
            report.dof = 0;
            if let Some((q, b, p)) = before {
                next.world_from_body = q;
                next.gyro_bias_rps = b;
                next.covariance = p;
            }
        }
        report.reset = self.maybe_reset(next, &gravity, mag_dir.as_ref(), nis, dof, dt_s)?;
        Ok(report)
    }

    /// The magnetometer reading through the hard-iron estimator when it is configured
    /// ([`AttitudeConfig::hard_iron`](super::AttitudeConfig::hard_iron)): once the offset is learnt, the
    /// offset-corrected reading and the direction variance its offset's uncertainty adds, with the magnetic
    /// reference following the estimator's world field; before, the raw reading while a zero offset is plausible;
    /// otherwise (or for a reading the model cannot explain) a rejection. Without it, the reading and no variance.
    ///
    /// When the offset is learnt the first time, the heading the raw readings gave (before, while a zero offset
    /// was plausible) was off by up to the angle the offset makes against the horizontal field (and at least the
    /// angle between the raw and the corrected reading now): its square is returned as the heading variance to add,
    /// so that the corrected field corrects the heading without delay.
    #[allow(clippy::type_complexity)]
    fn hard_iron(
        &self,
        next: &mut AttitudeState<T>,
        up_body: &Vector3<T>,
        mag: Option<(Vector3<T>, T)>,
        dt_s: T,
        rate_sq: T,
    ) -> Result<(Result<Option<(Vector3<T>, T)>, VectorUse>, T, T), AttitudeError> {
        let (Some(config), Some((dir, norm))) = (&self.config.hard_iron, mag) else {
            return Ok((Ok(mag), T::zero(), T::zero()));
        };
        let m_body = dir * norm;
        let strap = next.aux.strap_from_body.to_rotation_matrix().into_inner();
        let Some(mut estimator) = next.aux.hard_iron else {
            next.aux.hard_iron = Some(HardIronState::first(config, &strap, &m_body));
            return Ok((Ok(mag), T::zero(), T::zero()));
        };
        let drift = self.config.gyro_scale_noise.map_or(T::zero(), |k| k * k * rate_sq * dt_s);
        let corrected = estimator
            .update(config, &strap, &m_body, (dt_s, drift), self.config.mag_new_field_time_s)
            .ok_or(AttitudeError::Numerical)?;
        if !corrected.explained {
            next.aux.hard_iron = Some(estimator);
            return Ok((Err(VectorUse::RejectedUnexplained), T::zero(), T::zero()));
        }
        if corrected.direction_var > config.max_offset_std * config.max_offset_std {
            // Not learnt yet: the raw reading serves, through the usual gates, while no offset is evident (zero
            // within the estimator's uncertainty), as without the estimator.
            next.aux.hard_iron = Some(estimator);
            return Ok(if estimator.offset_plausibly_zero(config.zero_offset_gate) {
                (Ok(mag), T::zero(), T::zero())
            } else {
                (Err(VectorUse::RejectedUnexplained), T::zero(), T::zero())
            });
        }
        let heading_var = if estimator.learnt {
            T::zero()
        } else {
            estimator.learnt = true;
            let fixed_world = next.world_from_body * corrected.field_body;
            let raw = horizontal_angle(&(next.world_from_body * m_body));
            let d = wrap_pi(raw - horizontal_angle(&fixed_world));
            // The raw readings before were off by up to the offset against the horizontal field, whatever the
            // orientation then: asin(‖b̂‖/‖m_h‖), a quarter turn when the offset is the larger.
            let horizontal = (fixed_world.x * fixed_world.x + fixed_world.y * fixed_world.y).sqrt();
            let ratio = estimator.offset_body.norm() / horizontal;
            let worst = if ratio < T::one() { ratio.asin() } else { T::frac_pi_2() };
            (d * d).max(worst * worst)
        };
        next.aux.hard_iron = Some(estimator);
        let up_strap = strap * up_body;
        let (field_dir, field_norm) = unit(&estimator.field_strap, Input::Magnetometer)?;
        let angle = up_strap.dot(&field_dir).max(-T::one()).min(T::one()).acos();
        next.mag_reference = Some(MagReference { field_angle_rad: angle, norm: field_norm });
        let reading = unit(&corrected.field_body, Input::Magnetometer)?;
        Ok((Ok(Some(reading)), corrected.direction_var * corrected.shared, heading_var))
    }

    /// At rest the low-passed gyro reading measures the bias: `z = b + w`, `H = [0 I₃]`, with the variance of the
    /// rest detector's bias noise density over `dt_s`.
    fn rest_bias_update(&self, next: &mut AttitudeState<T>, dt_s: T) -> Result<(), AttitudeError> {
        let Some(rest) = &self.config.rest_detection else { return Ok(()) };
        let var = rest.bias_noise_density * rest.bias_noise_density / dt_s;
        let p = next.covariance;
        let innovation = next.aux.gyr_lowpass_rps - next.gyro_bias_rps;
        let p_xy: SMatrix<T, 6, 3> = p.fixed_view::<6, 3>(0, 3).into_owned();
        let s0: SMatrix<T, 3, 3> = p.fixed_view::<3, 3>(3, 3).into_owned();
        let noise = nalgebra::Matrix3::identity() * var;
        kalman_update(next, &p_xy, &s0, &innovation, &noise, &[]).ok_or(AttitudeError::Numerical)?;
        Ok(())
    }

    /// The thesis's measurement: `Y` from Wahba (Eq. (4.3.27), in the closed form of `solve_two`, equal to the SVD
    /// of Eq. (4.3.28)), `W` from Lemma 4.2 (Eq. (4.3.56)), `δ = Log(Y·R̂ᵀ)` (Eq. (4.3.48)); `H = [I₃ 0]`. Returns
    /// the NIS and the innovation.
    fn wahba_update(
        &self,
        next: &mut AttitudeState<T>,
        up_body: &Vector3<T>,
        mag_dir: &Vector3<T>,
        reference: &MagReference<T>,
        acc_var: T,
        mag_var: T,
    ) -> Result<(T, Vector3<T>), AttitudeError> {
        let obs = [
            DirectionObservation { body: *up_body, world: Vector3::z(), variance: acc_var },
            DirectionObservation { body: *mag_dir, world: reference.direction_world(), variance: mag_var },
        ];
        let y = wahba::solve_two(&obs[0], &obs[1]).map_err(|_| AttitudeError::Numerical)?;
        let noise = wahba::covariance_world(&obs).map_err(|_| AttitudeError::Numerical)?;
        let innovation = so3::log(&(y * next.world_from_body.inverse()));
        let p = next.covariance;
        let p_xy: SMatrix<T, 6, 3> = p.fixed_view::<6, 3>(0, 0).into_owned();
        let s0: SMatrix<T, 3, 3> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let nis = kalman_update(next, &p_xy, &s0, &innovation, &noise, &[]).ok_or(AttitudeError::Numerical)?;
        Ok((nis, innovation))
    }

    /// Gravity: `δ` tilts the predicted up direction `R̂·v₁` onto `e_z`; `δ_z = 0`; `H = [I₂ 0]` for the raw
    /// sample. The low-passed sample lags: it measures the error of τ seconds ago (the DC group delay of the
    /// filter), `δθ(t − τ) ≈ δθ(t) + τ·R̂·δb`, so `H = [E, τ·E·R̂]` with `E` the first two rows of `I₃`; without the
    /// bias term a bias error would hide in a steady tilt of about `τ·δb`. Returns the NIS and the tilt.
    fn gravity_update(
        &self,
        next: &mut AttitudeState<T>,
        up_body: &Vector3<T>,
        acc_var: T,
    ) -> Result<(T, Vector3<T>), AttitudeError> {
        let p = next.covariance;
        let up_world = next.world_from_body * up_body;
        let tilt = so3::rotation_between_unit(&up_world, &Vector3::z());
        let delta = nalgebra::Vector2::new(tilt.x, tilt.y);
        let (p_xy, s0): (SMatrix<T, 6, 2>, SMatrix<T, 2, 2>) = match self.config.acc_lowpass_time_s {
            None => (p.fixed_view::<6, 2>(0, 0).into_owned(), p.fixed_view::<2, 2>(0, 0).into_owned()),
            Some(tau) => {
                let mut h = SMatrix::<T, 2, 6>::zeros();
                h[(0, 0)] = T::one();
                h[(1, 1)] = T::one();
                let r = next.world_from_body.to_rotation_matrix().into_inner() * tau;
                h.fixed_view_mut::<2, 3>(0, 3).copy_from(&r.fixed_view::<2, 3>(0, 0));
                let p_xy = p * h.transpose();
                (p_xy, h * p_xy)
            }
        };
        let noise = nalgebra::Matrix2::identity() * acc_var;
        let nis = kalman_update(next, &p_xy, &s0, &delta, &noise, &[]).ok_or(AttitudeError::Numerical)?;
        Ok((nis, tilt))
    }
}

/// An angle wrapped into (−π, π].
fn wrap_pi<T: Real>(a: T) -> T {
    let two_pi = T::two_pi();
    let w = a - two_pi * ((a + T::pi()) / two_pi).floor();
    if w == -T::pi() {
        T::pi()
    } else {
        w
    }
}

/// The angle of a world vector's horizontal part east of north, rad.
fn horizontal_angle<T: Real>(v: &Vector3<T>) -> T {
    v.x.atan2(v.y)
}

/// Heading: the rotation ψ about the vertical that brings the horizontal part of `R̂·m̂` onto north,
/// `H = [0 0 1 0 0 0]`, the tilt rows of the gain frozen so that the field cannot tilt the estimate. Returns ψ and
/// the NIS, or `None` (no update) when the field is too close to vertical to give a heading.
fn heading_update<T: Real>(
    next: &mut AttitudeState<T>,
    mag_dir: &Vector3<T>,
    mag_var: T,
) -> Result<Option<(T, T)>, AttitudeError> {
    let m_world = next.world_from_body * mag_dir;
    let horizontal = (m_world.x * m_world.x + m_world.y * m_world.y).sqrt();
    // (Written so that a NaN gives no update, as a small norm does.)
    if horizontal.partial_cmp(&c(0.05)) != Some(core::cmp::Ordering::Greater) {
        return Ok(None);
    }
    let psi = horizontal_angle(&m_world);
    let pc = next.covariance;
    let p_xy: SMatrix<T, 6, 1> = pc.fixed_view::<6, 1>(0, 2).into_owned();
    let s0 = SMatrix::<T, 1, 1>::new(pc[(2, 2)]);
    let noise = SMatrix::<T, 1, 1>::new(mag_var / (horizontal * horizontal));
    let nis = kalman_update(next, &p_xy, &s0, &SVector::<T, 1>::new(psi), &noise, &[0, 1, 3, 4, 5])
        .ok_or(AttitudeError::Numerical)?;
    Ok(Some((psi, nis)))
}

/// The Kalman correction by a linear measurement of the error state, `δ = H·[δθ, δb] + w`, `w ~ N(0, W)`, given
/// `P_xy = P·Hᵀ` and `S₀ = H·P·Hᵀ`. With the redrawn symmetric sigma points the unscented quantities are exactly
/// these (\[Kang18\] Eqs. (4.3.46)–(4.3.47) with `H = [I₃ 0]`; a test checks them against the sigma points), so
/// `K = P_xy·(S₀ + W)⁻¹`, `φ = K·δ`, `R̂⁺ = Exp(φ^R)·R̂`, `b̂⁺ = b̂ + φ^b` (Eq. (4.3.49)) and
/// `P⁺ = J_l(φ)·P_ε·J_l(φ)ᵀ` (Eq. (4.3.50)), with `P_ε = A·P·Aᵀ + K·W·Kᵀ`, `A = I − K·H`, in Joseph form
/// (\[Bucy68\]), valid for any gain. The gain rows listed in `frozen` are zeroed (those states are not corrected).
/// Updates `state` in place and returns the NIS, or returns `None` (and leaves `state`) if a matrix lost positive
/// definiteness.
///
/// A measurement of `M < 3` components is padded to three with zero cross-covariance, zero innovation and unit
/// noise, which leaves the gain of the padding zero: one compiled instance serves every size (a firmware image
/// then holds one copy of the 6×6 algebra instead of three).
fn kalman_update<T: Real, const M: usize>(
    state: &mut AttitudeState<T>,
    p_xy: &SMatrix<T, 6, M>,
    s0: &SMatrix<T, M, M>,
    innovation: &SVector<T, M>,
    noise: &SMatrix<T, M, M>,
    frozen: &[usize],
) -> Option<T> {
    let mut p_xy3 = SMatrix::<T, 6, 3>::zeros();
    let mut s03 = nalgebra::Matrix3::zeros();
    let mut noise3 = nalgebra::Matrix3::identity();
    let mut innovation3 = Vector3::zeros();
    p_xy3.fixed_view_mut::<6, M>(0, 0).copy_from(p_xy);
    s03.fixed_view_mut::<M, M>(0, 0).copy_from(s0);
    noise3.fixed_view_mut::<M, M>(0, 0).copy_from(noise);
    innovation3.fixed_rows_mut::<M>(0).copy_from(innovation);
    kalman_update3(state, &p_xy3, &s03, &innovation3, &noise3, frozen)
}

// Not inlined: one copy, called from several places (the call costs nothing next to the 6×6 algebra).
#[inline(never)]
fn kalman_update3<T: Real>(
    state: &mut AttitudeState<T>,
    p_xy: &SMatrix<T, 6, 3>,
    s0: &nalgebra::Matrix3<T>,
    innovation: &Vector3<T>,
    noise: &nalgebra::Matrix3<T>,
    frozen: &[usize],
) -> Option<T> {
    let p = state.covariance;
    let l = cholesky_lower(&(s0 + noise))?;
    let mut gain = cholesky_solve(&l, &p_xy.transpose()).transpose();
    for &row in frozen {
        gain.row_mut(row).fill(T::zero());
    }
    let nis = innovation.dot(&cholesky_solve(&l, innovation));
    let phi = gain * innovation;
    let phi_rot = Vector3::new(phi[0], phi[1], phi[2]);
    // A·P = P − K·H·P = P − K·P_xyᵀ, and A·P·Aᵀ = A·P − (A·P·Hᵀ)·Kᵀ with A·P·Hᵀ = P_xy − K·S₀.
    let ap = p - gain * p_xy.transpose();
    let p_eps = ap - (p_xy - gain * s0) * gain.transpose() + gain * noise * gain.transpose();
    // J_l(φ) = diag(Q(φ^R), I₃) (Eq. (4.3.53)) acts on the rotation rows and columns only.
    let q = so3::left_jacobian(&phi_rot);
    let mut p_post = p_eps;
    let rr = q * p_eps.fixed_view::<3, 3>(0, 0) * q.transpose();
    let rb = q * p_eps.fixed_view::<3, 3>(0, 3);
    p_post.fixed_view_mut::<3, 3>(0, 0).copy_from(&rr);
    p_post.fixed_view_mut::<3, 3>(0, 3).copy_from(&rb);
    p_post.fixed_view_mut::<3, 3>(3, 0).copy_from(&rb.transpose());
    let covariance = symmetrized(p_post);
    if !nis.is_finite() {
        return None;
    }
    state.world_from_body = renormalized(so3::exp(&phi_rot) * state.world_from_body);
    state.gyro_bias_rps += Vector3::new(phi[3], phi[4], phi[5]);
    state.covariance = covariance;
    Some(nis)
}
