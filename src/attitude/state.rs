//! The attitude filter's state: the estimate on SO(3)×R³ with its covariance (\[Kang18\] Sec. 4.3.1) and what the
//! preprocessing beyond the thesis remembers (low-pass, rest and fault detectors, gathered samples).

use nalgebra::{Matrix3, Matrix6, UnitQuaternion, Vector3};

use super::hard_iron::HardIronState;
use crate::Real;

/// Rows/columns of the orientation error `δθ` in the 6-D error state `[δθ, δb_g]` (crate conventions).
pub const THETA: core::ops::Range<usize> = 0..3;
/// Rows/columns of the gyro-bias error `δb_g` in the error state.
pub const BIAS: core::ops::Range<usize> = 3..6;

/// The reference magnetic field in the world frame: its angle from the up axis and its norm. The horizontal part
/// points north, so the reference direction is `r₂ = (0, sin φ, cos φ)` in ENU (\[Kang18\] Eq. (4.3.57)).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MagReference<T> {
    /// Angle φ between up and the field, rad (π/2 plus the dip angle).
    pub field_angle_rad: T,
    /// Norm of the field, in the unit of the magnetometer samples.
    pub norm: T,
}

impl<T: Real> AttitudeState<T> {
    /// The orientation as `[w, x, y, z]` (Hamilton, body to ENU): the crate's exchange order. (nalgebra stores
    /// quaternion coordinates as `[x, y, z, w]`; `UnitQuaternion::coords` is in that storage order.)
    /// It is the current orientation ([`current_world_from_body`](Self::current_world_from_body)).
    pub fn world_from_body_wxyz(&self) -> [T; 4] {
        let q = self.current_world_from_body().into_inner();
        [q.w, q.i, q.j, q.k]
    }
}

impl<T: Real> MagReference<T> {
    /// The unit reference direction `r₂` in the world (ENU) frame.
    pub fn direction_world(&self) -> Vector3<T> {
        let (s, co) = crate::trig::sin_cos(self.field_angle_rad);
        Vector3::new(T::zero(), s, co)
    }
}

/// The filter's estimate: the state `(R, b)` of the group 𝓜 = SO(3)×R³ and its right-invariant covariance
/// (\[Kang18\] Sec. 4.3.1), plus the magnetic reference learnt at initialisation.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct AttitudeState<T: Real> {
    /// Time of the estimate on the IMU clock, ns: the last sample integrated or measured.
    pub t_ns: i64,
    /// Time of the last measurement update (accelerometer sample), ns: the next measurement stands for the
    /// interval since, which scales its noise (see [`AttitudeConfig`](super::AttitudeConfig)).
    pub measurement_t_ns: i64,
    /// Orientation, body to world (ENU).
    pub world_from_body: UnitQuaternion<T>,
    /// Gyroscope bias, rad/s, body frame: the true rate is `gyr − bias`.
    pub gyro_bias_rps: Vector3<T>,
    /// Covariance of the error `[δθ, δb_g]` with `R = Exp(δθ)·R̂`, `b = b̂ + δb_g` (rad², rad²/s, rad²/s²).
    pub covariance: Matrix6<T>,
    /// The magnetic reference, once a magnetometer sample has been seen.
    pub mag_reference: Option<MagReference<T>>,
    /// The preprocessing state beyond the thesis (accelerometer low-pass, rest and disturbance detection).
    pub aux: Auxiliary<T>,
    /// The samples gathered since the last unscented update when the updates run at a lower rate than the
    /// samples ([`AttitudeConfig::update_rate_hz`](super::AttitudeConfig::update_rate_hz)); empty otherwise.
    pub pending: Preintegration<T>,
}

impl<T: Real> AttitudeState<T> {
    /// A state at time `t_ns` (its estimate and its last measurement) with the given estimate and covariance, no
    /// magnetic reference and fresh preprocessing.
    pub fn new(
        t_ns: i64,
        world_from_body: UnitQuaternion<T>,
        gyro_bias_rps: Vector3<T>,
        covariance: Matrix6<T>,
    ) -> Self {
        Self {
            t_ns,
            measurement_t_ns: t_ns,
            world_from_body,
            gyro_bias_rps,
            covariance,
            mag_reference: None,
            aux: Auxiliary::new(world_from_body),
            pending: Preintegration::empty(),
        }
    }

    /// The current orientation: [`world_from_body`](Self::world_from_body) (the estimate at the last unscented
    /// update, where `covariance` applies) followed by the gyro samples integrated since.
    pub fn current_world_from_body(&self) -> UnitQuaternion<T> {
        if self.pending.dt_s == T::zero() {
            self.world_from_body
        } else {
            self.world_from_body * self.pending.delta
        }
    }
}

/// Gyro samples integrated since the last unscented update (beyond the thesis; see
/// [`AttitudeConfig::update_rate_hz`](super::AttitudeConfig::update_rate_hz)), with the Jacobian of the increment with respect to the bias, as in IMU
/// preintegration (C. Forster et al., *On-manifold preintegration for real-time visual-inertial odometry*, IEEE
/// T-RO 33(1), 2017, Eqs. (35), (44)): `ΔR(b̂ + δ) ≈ ΔR̂·Exp(J·δ)`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Preintegration<T: Real> {
    /// `ΔR̂ = Π Exp((ω_k − b̂)·h_k)`.
    pub delta: UnitQuaternion<T>,
    /// `J`, with `J ← Exp(u_k)ᵀ·J − J_r(u_k)·h_k`, `u_k = (ω_k − b̂)·h_k`.
    pub d_delta_d_bias: Matrix3<T>,
    /// The time gathered, s.
    pub dt_s: T,
    /// `Σ ‖ω_k − b̂‖²·h_k`, for the rate-proportional process noise, rad²/s.
    pub rate_sq_dt: T,
    /// The sum of the magnetometer samples rotated into the strapdown frame.
    pub mag_sum_strap: Vector3<T>,
    /// How many magnetometer samples the sum holds.
    pub mag_samples: u32,
    /// Orientation variance added for clipped or stuck gyro axes ([`FaultDetection`](super::FaultDetection)), world frame, rad².
    pub fault_cov_world: Matrix3<T>,
}

impl<T: Real> Preintegration<T> {
    /// Nothing gathered.
    pub fn empty() -> Self {
        Self {
            delta: UnitQuaternion::identity(),
            d_delta_d_bias: Matrix3::zeros(),
            dt_s: T::zero(),
            rate_sq_dt: T::zero(),
            mag_sum_strap: Vector3::zeros(),
            mag_samples: 0,
            fault_cov_world: Matrix3::zeros(),
        }
    }
}

/// The preprocessing state of the filter beyond the thesis. It is part of [`AttitudeState`] so that a saved state
/// restores the filter exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Auxiliary<T: Real> {
    /// The strapdown frame: the orientation integrated from the gyro alone (bias estimate removed), never
    /// corrected. Linear accelerations average out in it, gravity does not.
    pub strap_from_body: UnitQuaternion<T>,
    /// The state `(ic₁, ic₂)` of the second-order low-pass filter of the specific force in the strapdown frame,
    /// m/s² (the trapezoidal state-variable form: `ic₂` is the output, `ic₁` a scaled slope); `None` until the first
    /// sample.
    pub acc_lowpass_strap: Option<[Vector3<T>; 2]>,
    /// The low-passed gyro reading, rad/s (rest detection).
    pub gyr_lowpass_rps: Vector3<T>,
    /// The low-passed accelerometer reading in the body frame, m/s² (rest detection); `None` until the first.
    pub acc_lowpass_body: Option<Vector3<T>>,
    /// Whether the last gyro sample was within the rest thresholds.
    pub gyro_quiet: bool,
    /// How long the sensor has been at rest, s.
    pub rest_duration_s: T,
    /// A field that differs from the reference but agrees with itself, and for how long, s.
    pub mag_candidate: Option<(MagReference<T>, T)>,
    /// The fault detectors' memory ([`FaultDetection`](super::FaultDetection)).
    pub faults: FaultState<T>,
    /// The hard-iron estimator ([`HardIron`](super::HardIron)), from the first magnetometer reading on.
    /// (A saved state without it reads as `None`.)
    pub hard_iron: Option<HardIronState<T>>,
}

/// What the fault detectors ([`FaultDetection`](super::FaultDetection)) remember between samples.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FaultState<T: Real> {
    /// The previous gyro and accelerometer readings; `None` before the first sample.
    pub previous: Option<(Vector3<T>, Vector3<T>)>,
    /// Per gyro axis, how many samples in a row repeated the previous reading bit for bit.
    pub gyro_repeats: [u32; 3],
    /// How long all gyro axes have repeated, s, and the accelerometer direction when they froze.
    pub gyro_frozen: (T, Vector3<T>),
    /// How long all accelerometer axes have repeated, s.
    pub acc_frozen_s: T,
    /// Per accelerometer axis, how many samples in a row repeated the previous reading bit for bit.
    pub acc_repeats: [u32; 3],
    /// Per gyro axis, how many samples in a row have been clipped.
    pub clipped_run: [u32; 3],
    /// How many samples in a row have had a clipped axis.
    pub clip_episode: u32,
    /// How long the updates have been inconsistent (NIS above [`FaultDetection::reset_nis`](super::FaultDetection::reset_nis)), s.
    pub inconsistent_s: T,
}

impl<T: Real> Default for FaultState<T> {
    fn default() -> Self {
        Self {
            previous: None,
            gyro_repeats: [0; 3],
            gyro_frozen: (T::zero(), Vector3::zeros()),
            acc_frozen_s: T::zero(),
            acc_repeats: [0; 3],
            clipped_run: [0; 3],
            clip_episode: 0,
            inconsistent_s: T::zero(),
        }
    }
}

/// The faults found in one sample ([`FaultDetection`](super::FaultDetection)).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Faults {
    /// Bit `i` set: gyro axis `i` is clipped (or the gyro is stuck: all three).
    pub(super) clipped_axes: u8,
    pub(super) gyro_stuck: bool,
    pub(super) acc_stuck: bool,
    /// The gyro has been clipped for a while: the low-pass's strapdown frame turns wrong, the raw reading measures.
    pub(super) long_clip: bool,
}

impl<T: Real> Auxiliary<T> {
    /// Fresh preprocessing whose strapdown frame starts at `world_from_body`.
    pub fn new(world_from_body: UnitQuaternion<T>) -> Self {
        Self {
            strap_from_body: world_from_body,
            acc_lowpass_strap: None,
            gyr_lowpass_rps: Vector3::zeros(),
            acc_lowpass_body: None,
            gyro_quiet: false,
            rest_duration_s: T::zero(),
            mag_candidate: None,
            faults: FaultState::default(),
            hard_iron: None,
        }
    }
}
