//! IMU propagation of the MSCKF (Shelley 2014 Sec. 6.3, App. B), in the crate's conventions: Hamilton quaternion
//! `world_from_body`, world-frame (left) orientation error `R = Exp(δθ)·R̂` (the thesis's global error, Eq. (6.31)),
//! error order `[δθ, δp, δv, δb_g, δb_a]`.
//!
//! Without the IMU shape matrices of the thesis (`T_g`, `T_s`, `T_a`: identity and zero) the estimated rates are
//! `ω̂ = ω_m − b̂_g` and `â = a_m − b̂_a` (Eqs. (6.8), (6.18)); with them, module [`imu_shape`](super::imu_shape)
//! gives the rates and the transition's extra columns, and [`propagate_rates`] the step.

use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

use crate::imu::{duration_s, ImuNoise, ImuSample};
use crate::lie::so3;
use crate::{c, Real};

/// The 15×15 error-state transition of one step.
pub type Matrix15<T> = SMatrix<T, 15, 15>;

/// The IMU part of the state.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImuState<T: Real> {
    /// Time of the estimate, ns (IMU clock).
    pub t_ns: i64,
    /// Orientation, body to world.
    pub world_from_body: UnitQuaternion<T>,
    /// Position of the body (IMU) origin in the world frame, m.
    pub pos_world_m: Vector3<T>,
    /// Velocity in the world frame, m/s.
    pub vel_world_mps: Vector3<T>,
    /// Gyro bias, rad/s.
    pub gyro_bias_rps: Vector3<T>,
    /// Accelerometer bias, m/s².
    pub accel_bias_mps2: Vector3<T>,
}

impl<T: Real> Default for ImuState<T> {
    /// At the world origin, level (identity orientation), still, without biases, at time 0.
    fn default() -> Self {
        ImuState {
            t_ns: 0,
            world_from_body: UnitQuaternion::identity(),
            pos_world_m: Vector3::zeros(),
            vel_world_mps: Vector3::zeros(),
            gyro_bias_rps: Vector3::zeros(),
            accel_bias_mps2: Vector3::zeros(),
        }
    }
}

impl<T: Real + Into<f64>> ImuState<T> {
    /// The same state in another scalar type.
    pub fn cast<U: Real>(&self) -> ImuState<U> {
        ImuState {
            t_ns: self.t_ns,
            world_from_body: crate::cast_rotation(&self.world_from_body),
            pos_world_m: self.pos_world_m.map(crate::cast),
            vel_world_mps: self.vel_world_mps.map(crate::cast),
            gyro_bias_rps: self.gyro_bias_rps.map(crate::cast),
            accel_bias_mps2: self.accel_bias_mps2.map(crate::cast),
        }
    }
}

/// `dq/dt = ½·q ⊗ (0, ω)`, as a quaternion.
fn q_dot<T: Real>(q: &Quaternion<T>, omega: &Vector3<T>) -> Quaternion<T> {
    q * Quaternion::new(T::zero(), omega.x, omega.y, omega.z) * c::<T>(0.5)
}

/// One propagation step from `a` to `b` (`dt = b.t − a.t > 0`), gravity `g_world` (e.g. `(0, 0, −9.81)`).
///
/// Orientation: the relative rotation by 4th-order Runge–Kutta on `dq/dt = ½ q ⊗ ω̂(t)` with `ω̂` linear between
/// the readings (Eqs. (6.11)–(6.17), Hamilton form). Velocity and position: the trapezoidal "lever arm" terms
/// `ŝ = Δt/2·(ΔR·â_b + â_a)`, `ŷ = Δt/2·ŝ` (Eqs. (6.29)–(6.30)), `v' = v + R·ŝ + gΔt` (6.24),
/// `p' = p + vΔt + R·ŷ + ½gΔt²` (6.26). Returns the new state and the transition `Φ` at the state ([`transition`]);
/// [`propagate_mean`] is the state alone, for a caller that linearises elsewhere (first estimates).
pub fn propagate<T: Real>(
    state: &ImuState<T>,
    a: &ImuSample<T>,
    b: &ImuSample<T>,
    g_world: &Vector3<T>,
) -> (ImuState<T>, Matrix15<T>) {
    let next = propagate_mean(state, a, b, g_world);
    let acc_b = b.acc_body_mps2 - state.accel_bias_mps2;
    let phi = transition(&FirstEstimate::of(state), &next, &acc_b, duration_s(a.t_ns, b.t_ns), g_world);
    (next, phi)
}

/// The state after one step of [`propagate`], without the transition.
pub fn propagate_mean<T: Real>(
    state: &ImuState<T>,
    a: &ImuSample<T>,
    b: &ImuSample<T>,
    g_world: &Vector3<T>,
) -> ImuState<T> {
    let (w_a, w_b) = (a.gyr_body_rps - state.gyro_bias_rps, b.gyr_body_rps - state.gyro_bias_rps);
    let (acc_a, acc_b) = (a.acc_body_mps2 - state.accel_bias_mps2, b.acc_body_mps2 - state.accel_bias_mps2);
    propagate_rates(state, b.t_ns, duration_s(a.t_ns, b.t_ns), (&w_a, &acc_a), (&w_b, &acc_b), g_world)
}

/// The step of [`propagate_mean`] from the corrected body rates `(ω̂, â)` at both ends (Eqs. (6.8), (6.18); with
/// the IMU's shape matrices, module [`imu_shape`](super::imu_shape)), to time `t_b_ns`, `dt` after the state.
pub fn propagate_rates<T: Real>(
    state: &ImuState<T>,
    t_b_ns: i64,
    dt: T,
    (w_a, acc_a): (&Vector3<T>, &Vector3<T>),
    (w_b, acc_b): (&Vector3<T>, &Vector3<T>),
    g_world: &Vector3<T>,
) -> ImuState<T> {
    let half = c::<T>(0.5);
    let w_m = (w_a + w_b) * half;
    // RK4 of the relative rotation from the body at a.
    let q0 = Quaternion::identity();
    let k1 = q_dot(&q0, w_a);
    let k2 = q_dot(&(q0 + k1 * (dt * half)), &w_m);
    let k3 = q_dot(&(q0 + k2 * (dt * half)), &w_m);
    let k4 = q_dot(&(q0 + k3 * dt), w_b);
    let dq = UnitQuaternion::new_normalize(q0 + (k1 + k2 * c::<T>(2.0) + k3 * c::<T>(2.0) + k4) * (dt / c::<T>(6.0)));
    let r_a = state.world_from_body.to_rotation_matrix().into_inner();
    let q_b = UnitQuaternion::new_normalize((state.world_from_body * dq).into_inner());
    let dr = dq.to_rotation_matrix().into_inner();
    let s = (dr * acc_b + acc_a) * (dt * half);
    let y = s * (dt * half);
    ImuState {
        t_ns: t_b_ns,
        world_from_body: q_b,
        pos_world_m: state.pos_world_m + state.vel_world_mps * dt + r_a * y + g_world * (dt * dt * half),
        vel_world_mps: state.vel_world_mps + r_a * s + g_world * dt,
        gyro_bias_rps: state.gyro_bias_rps,
        accel_bias_mps2: state.accel_bias_mps2,
    }
}

/// The values a transition is linearised at: the state before a step (orientation, position, velocity).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FirstEstimate<T: Real> {
    /// Orientation, body to world.
    pub world_from_body: UnitQuaternion<T>,
    /// Position, world frame, m.
    pub pos_world_m: Vector3<T>,
    /// Velocity, world frame, m/s.
    pub vel_world_mps: Vector3<T>,
}

impl<T: Real> FirstEstimate<T> {
    /// The orientation, position and velocity of a state.
    pub fn of(state: &ImuState<T>) -> Self {
        FirstEstimate {
            world_from_body: state.world_from_body,
            pos_world_m: state.pos_world_m,
            vel_world_mps: state.vel_world_mps,
        }
    }
}

/// The transition `Φ` of a step from `a` to `next` (Eqs. (6.37)–(6.40), App. B with the signs of the
/// rotation-induced terms corrected: `Φ_{v,x} = D_{v,x} − Δt/2·[f_b]×·Φ_{θ,x}`, `Φ_{p,x} = Δt/2·Φ_{v,x}`), written
/// with the velocity and position change so that it can be evaluated at first estimates (Huang, Mourikis and
/// Roumeliotis 2010): `Φ_vq = −[v_b − v_a − gΔt]×` (`= −[R_a ŝ]×` at the propagated values),
/// `Φ_pq = −[p_b − p_a − v_aΔt − ½gΔt²]×` (`= −[R_a ŷ]×`). `acc_b` is the bias-corrected specific force at `b`
/// in the body frame.
pub fn transition<T: Real>(
    a: &FirstEstimate<T>,
    next: &ImuState<T>,
    acc_b: &Vector3<T>,
    dt: T,
    g_world: &Vector3<T>,
) -> Matrix15<T> {
    let half = c::<T>(0.5);
    let r_a = a.world_from_body.to_rotation_matrix().into_inner();
    let r_b = next.world_from_body.to_rotation_matrix().into_inner();
    let sum = r_b + r_a;
    let f_b = r_b * acc_b;
    let phi_q_bg = sum * (-dt * half); // (B.49)
    let phi_v_bg = -so3::hat(&f_b) * phi_q_bg * (dt * half); // (B.50)
    let phi_v_ba = sum * (-dt * half); // (B.53), direct term; Φ_{θ,b_a} = 0 without T_s
    let dv = next.vel_world_mps - a.vel_world_mps - g_world * dt;
    let dp = next.pos_world_m - a.pos_world_m - a.vel_world_mps * dt - g_world * (dt * dt * half);
    let mut phi = Matrix15::identity();
    let set = |m: &mut Matrix15<T>, r: usize, col: usize, block: &Matrix3<T>| {
        m.fixed_view_mut::<3, 3>(r, col).copy_from(block);
    };
    set(&mut phi, 0, 9, &phi_q_bg);
    set(&mut phi, 3, 0, &-so3::hat(&dp)); // Φ_pq (6.38)
    set(&mut phi, 3, 6, &(Matrix3::identity() * dt));
    set(&mut phi, 3, 9, &(phi_v_bg * (dt * half)));
    set(&mut phi, 3, 12, &(phi_v_ba * (dt * half)));
    set(&mut phi, 6, 0, &-so3::hat(&dv)); // Φ_vq (6.38)
    set(&mut phi, 6, 9, &phi_v_bg);
    set(&mut phi, 6, 12, &phi_v_ba);
    phi
}

/// The discrete process noise of one step, `Q_d = Δt/2·(Φ·N_c·Φᵀ + N_c)` (Eq. (6.44) with its parentheses
/// restored), `N_c = diag(σ_g²I, 0, σ_a²I, σ_wg²I, σ_wa²I)` (6.41)–(6.42).
pub fn process_noise<T: Real>(phi: &Matrix15<T>, noise: &ImuNoise<T>, dt: T) -> Matrix15<T> {
    let mut n = Matrix15::zeros();
    for i in 0..3 {
        n[(i, i)] = noise.gyro_noise_density * noise.gyro_noise_density;
        n[(6 + i, 6 + i)] = noise.accel_noise_density * noise.accel_noise_density;
        n[(9 + i, 9 + i)] = noise.gyro_random_walk * noise.gyro_random_walk;
        n[(12 + i, 12 + i)] = noise.accel_random_walk * noise.accel_random_walk;
    }
    let q = (phi * n * phi.transpose() + n) * (dt * c::<T>(0.5));
    (q + q.transpose()) * c::<T>(0.5)
}

/// Applies an error-state correction `[δθ, δp, δv, δb_g, δb_a]` to the IMU state (Eq. (6.97)): `R ← Exp(δθ)·R`,
/// the rest additive.
pub fn correct<T: Real>(state: &mut ImuState<T>, dx: &SMatrix<T, 15, 1>) {
    use super::layout::{ACCEL_BIAS, GYRO_BIAS, POS, THETA, VEL};
    let part = |r: core::ops::Range<usize>| Vector3::new(dx[r.start], dx[r.start + 1], dx[r.start + 2]);
    let rotated = so3::exp(&part(THETA)) * state.world_from_body;
    state.world_from_body = UnitQuaternion::new_normalize(rotated.into_inner());
    state.pos_world_m += part(POS);
    state.vel_world_mps += part(VEL);
    state.gyro_bias_rps += part(GYRO_BIAS);
    state.accel_bias_mps2 += part(ACCEL_BIAS);
}
