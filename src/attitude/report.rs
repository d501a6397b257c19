//! What the attitude filter reports: its errors and, per update, how each sensor was used.

use core::fmt;

use nalgebra::Vector3;

use super::config::ConfigError;
use super::state::Faults;
use crate::Real;

/// Which input an error or rejection is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    /// The gyroscope sample.
    Gyroscope,
    /// The accelerometer sample.
    Accelerometer,
    /// The magnetometer sample.
    Magnetometer,
}

/// An error of the attitude filter. Whenever a call returns one, the filter state is exactly what it was before.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum AttitudeError {
    /// The configuration is invalid.
    Config(ConfigError),
    /// An input holds NaN or an infinity.
    NonFinite(Input),
    /// A vector input has zero norm (or too small to normalise).
    ZeroNorm(Input),
    /// A reading beyond the plausible range ([`AttitudeConfig::max_gyro_rps`](super::AttitudeConfig::max_gyro_rps), [`AttitudeConfig::max_acc_mps2`](super::AttitudeConfig::max_acc_mps2)).
    OutOfRange(Input),
    /// Time did not advance: the sample at `t_ns` is not later than the time `previous_ns` it continues from (the
    /// estimate's, or for a measurement its previous measurement's; a measurement may also not precede the
    /// estimate).
    NonPositiveTimeStep {
        /// The time the interval starts at, ns.
        previous_ns: i64,
        /// The time of the rejected sample, ns.
        t_ns: i64,
    },
    /// The interval from `previous_ns` to `t_ns` exceeds [`AttitudeConfig::max_dt_s`](super::AttitudeConfig::max_dt_s); re-initialise after such
    /// a gap.
    TimeStepTooLarge {
        /// The time the interval starts at, ns.
        previous_ns: i64,
        /// The time of the rejected sample, ns.
        t_ns: i64,
    },
    /// A state's covariance is not symmetric positive definite, or its quaternion is not a unit quaternion.
    InvalidState,
    /// The call needs an initialised filter (give it a measurement first, or a state).
    NotInitialized,
    /// A numerical failure (a covariance lost positive definiteness); the step was discarded.
    Numerical,
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Gyroscope => "gyroscope",
            Self::Accelerometer => "accelerometer",
            Self::Magnetometer => "magnetometer",
        })
    }
}

impl fmt::Display for AttitudeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(e) => e.fmt(f),
            Self::NonFinite(i) => write!(f, "the {i} input is not finite (NaN or infinity)"),
            Self::ZeroNorm(i) => write!(f, "the {i} vector has zero norm and gives no direction"),
            Self::OutOfRange(i) => {
                write!(f, "the {i} reading is beyond its plausible range (max_gyro_rps, max_acc_mps2)")
            }
            Self::NonPositiveTimeStep { previous_ns, t_ns } => {
                write!(f, "time did not advance: sample at {t_ns} ns after {previous_ns} ns")
            }
            Self::TimeStepTooLarge { previous_ns, t_ns } => {
                write!(f, "the interval from {previous_ns} ns to {t_ns} ns exceeds max_dt_s; re-initialise after a gap")
            }
            Self::InvalidState => {
                f.write_str("the state is invalid: non-finite, non-unit quaternion or covariance not SPD")
            }
            Self::NotInitialized => f.write_str("the filter is not initialised yet"),
            Self::Numerical => f.write_str("numerical failure: the covariance lost positive definiteness"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AttitudeError {}

impl From<ConfigError> for AttitudeError {
    fn from(e: ConfigError) -> Self {
        Self::Config(e)
    }
}

/// How a direction sensor was used by an update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum VectorUse {
    /// It entered the measurement.
    Used,
    /// No sample was given.
    Absent,
    /// Its norm was outside the configured gate (\[Kang18\] App. A.7, the vector selector).
    RejectedNorm,
    /// The magnetometer was nearly parallel to the accelerometer: no heading information.
    RejectedParallel,
    /// The measurement failed the χ² gate on the normalised innovation.
    RejectedInnovation,
    /// Not used because the accelerometer was rejected (the magnetometer alone does not enter).
    NotUsable,
    /// Gathered for the next update ([`AttitudeConfig::update_rate_hz`](super::AttitudeConfig::update_rate_hz)).
    Pending,
    /// The accelerometer is stuck (bit-identical readings while the body turns) or saturated (at its range, or
    /// pinned beyond 2 g); [`FaultDetection`](super::FaultDetection).
    RejectedFault,
    /// The magnetometer reading is not explained by the hard-iron model ([`HardIron`](super::HardIron)): the
    /// body-fixed offset is still too uncertain (the body has not turned enough to separate it from the earth's
    /// field), or the reading is inconsistent with the model (a magnet passing by, a field that changed).
    RejectedUnexplained,
}

/// What one measurement update did: a value returned by every update (diagnostics, no logging in the core).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: Real + serde::Serialize", deserialize = "T: Real + serde::Deserialize<'de>"))
)]
pub struct UpdateReport<T> {
    /// This call initialised the filter from its measurement (the gyro sample was not integrated).
    pub initialized: bool,
    /// How the accelerometer was used.
    pub acc: VectorUse,
    /// How the magnetometer was used.
    pub mag: VectorUse,
    /// Degrees of freedom of the measurement: 3 (Wahba, gravity and field), 2 (gravity only) or 0 (no update).
    pub dof: u8,
    /// The innovation `δ = Log(Y·R̂ᵀ)` (\[Kang18\] Eq. (4.3.48)), world frame, rad. With `dof = 2` its z component is
    /// zero (the rotation tilting the measured gravity onto the up axis).
    pub innovation: Vector3<T>,
    /// The normalised innovation squared `δᵀ·P_yy⁻¹·δ` (χ² with `dof` degrees of freedom when consistent).
    pub nis: T,
    /// Bit `i` set: gyro axis `i` was clipped at this sample (all three for a stuck gyro; [`FaultDetection`](super::FaultDetection)).
    pub gyro_clipped_axes: u8,
    /// The gyro is stuck at this sample ([`FaultDetection`](super::FaultDetection)).
    pub gyro_stuck: bool,
    /// The orientation was reset from the measurement after inconsistent innovations ([`FaultDetection`](super::FaultDetection)).
    pub reset: bool,
}

impl<T: Real> UpdateReport<T> {
    /// The report with the faults of its sample.
    pub(super) fn with_faults(self, faults: Faults) -> Self {
        Self { gyro_clipped_axes: faults.clipped_axes, gyro_stuck: faults.gyro_stuck, ..self }
    }

    pub(super) fn empty(acc: VectorUse, mag: VectorUse) -> Self {
        Self {
            initialized: false,
            acc,
            mag,
            dof: 0,
            innovation: Vector3::zeros(),
            nis: T::zero(),
            gyro_clipped_axes: 0,
            gyro_stuck: false,
            reset: false,
        }
    }
}
