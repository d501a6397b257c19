//! Configuration of the attitude filter: tuning values with their units and defaults.

pub use super::hard_iron::HardIron;
use crate::{c, Real};

/// How the magnetometer enters the measurement update.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum MagUpdate {
    /// The thesis's measurement: the Wahba solution from gravity and field together, a full orientation with the
    /// covariance of Lemma 4.2 (\[Kang18\] Eqs. (4.3.27)–(4.3.33), (4.3.56)). A disturbed field also tilts it.
    Wahba,
    /// Beyond the thesis: the gravity-direction update first, then a 1-D heading measurement from the horizontal
    /// part of the field that corrects heading and gyro bias only, so that magnetic disturbances never reach the
    /// inclination (as VQF keeps its heading correction apart).
    Heading,
}

/// Rest detection (beyond the thesis): while the gyro and accelerometer stay within thresholds of their low-passed
/// values for long enough, the low-passed gyro reading is a direct measurement of the gyro bias.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
pub struct RestDetection<T> {
    /// Largest deviation of the gyro from its low-passed value, and largest low-passed rate, rad/s. Default 0.035
    /// (2°/s).
    pub gyro_threshold_rps: T,
    /// Largest deviation of the accelerometer from its low-passed value, m/s². Default 0.5.
    pub acc_threshold_mps2: T,
    /// How long both must hold before the bias is measured, s. Default 1.5.
    pub min_duration_s: T,
    /// Time constant of the low-pass filters, s. Default 0.5.
    pub lowpass_time_s: T,
    /// Noise density of the bias measurement at rest, rad/s·√s (per-sample σ = density/√h). Default 1·10⁻³.
    pub bias_noise_density: T,
}

impl<T: Real> Default for RestDetection<T> {
    fn default() -> Self {
        Self {
            gyro_threshold_rps: c(0.035),
            acc_threshold_mps2: c(0.5),
            min_duration_s: c(1.5),
            lowpass_time_s: c(0.5),
            bias_noise_density: c(1e-3),
        }
    }
}

/// Sensor-fault handling (beyond the thesis): clipped and stuck sensors, and the reset of a filter whose innovations
/// stay inconsistent. Every detection is reported in [`UpdateReport`](super::UpdateReport).
///
/// - **Clipped gyro axis**: a reading at the known range (`gyro_range_rps`), or pinned, bit for bit, at a value of at
///   least `pinned_min_rate_rps` for `pinned_samples` samples in a row while another axis changes (a whole repeated
///   reading is a duplicated sample, not clipping). The true rate on that axis is unknown (at least the reading):
///   the missing rate Δ, taken as large as the reading, is the same from sample to sample, so after `n` clipped
///   samples the orientation variance about that axis has grown by `(n·Δ·h)²`; gravity and the field take over.
///   After 10 clipped samples in a row the accelerometer low-pass, whose strapdown frame turns with the clipped
///   rate, is set aside (the raw reading measures gravity) and it restarts when the clipping ends.
/// - **Stuck sensor**: all three axes bit-identical for `stuck_time_s` while the other sensor shows that the body
///   turns. A stuck gyro (the accelerometer direction moved by more than 0.1 rad since it froze) is handled like
///   three clipped axes; a stuck accelerometer (the gyro turns the body about a horizontal axis faster than 0.1 rad/s)
///   is not used ([`VectorUse::RejectedFault`](super::VectorUse::RejectedFault)): the gyro holds the orientation.
/// - **Saturated accelerometer**: a reading at the known range (`acc_range_mps2`) or pinned beyond 2 g is not used
///   and does not enter the low-pass (a shock at the range limit would otherwise tilt the filtered gravity for
///   seconds).
/// - **Reset**: when every update for `reset_after_s` has a normalised innovation squared above `reset_nis` (far
///   outside the χ² band, as after a long clipping) while the measurement can be trusted (the raw accelerometer
///   within 10% of gravity and within 0.1 rad of the low-passed direction), the orientation is set again from the measurement (tilt from
///   gravity, heading kept, or the full Wahba solution with a field), its covariance (and the bias's) to the initial
///   one, and the
///   report says `reset` (as PX4's EKF2 resets its yaw on inconsistent innovations).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
pub struct FaultDetection<T> {
    /// The gyro's measurement range, rad/s, when known: a reading of at least 99.9% of it is clipped. `None`:
    /// clipping is detected as a pinned reading only. Default `None`.
    pub gyro_range_rps: Option<T>,
    /// The accelerometer's measurement range, m/s², when known: a reading of at least 99.9% of it is saturated
    /// and not used (nor fed to the low-pass). `None`: saturation is detected as a reading pinned, bit for bit, at
    /// more than 2 g for `pinned_samples` samples. Default `None`.
    pub acc_range_mps2: Option<T>,
    /// Samples in a row with a bit-identical reading on an axis that mark it clipped. Default 3.
    pub pinned_samples: u32,
    /// The smallest rate, rad/s, that a pinned reading must have to be taken as clipping (a gyro at rest may repeat
    /// a small reading at coarse resolution). Default 2.0.
    pub pinned_min_rate_rps: T,
    /// How long all three axes must stay bit-identical, while the other sensor shows motion, to call a sensor
    /// stuck, s. Default 0.5.
    pub stuck_time_s: T,
    /// The normalised innovation squared above which an update counts as inconsistent. Default 25 (a probability
    /// below 10⁻⁵ for 2 and 3 degrees of freedom).
    pub reset_nis: T,
    /// How long updates must stay inconsistent before the orientation is reset, s. Default 1.0.
    pub reset_after_s: T,
}

impl<T: Real> Default for FaultDetection<T> {
    fn default() -> Self {
        Self {
            gyro_range_rps: None,
            acc_range_mps2: None,
            pinned_samples: 3,
            pinned_min_rate_rps: c(2.0),
            stuck_time_s: c(0.5),
            reset_nis: c(25.0),
            reset_after_s: c(1.0),
        }
    }
}

/// Tuning of [`AttitudeFilter`](super::AttitudeFilter).
///
/// Noise is given as continuous densities so that one tuning serves any sample rate: with a sample interval `h`,
/// the process noise of one step is `N_k = diag(σ_g²·h·I₃, σ_w²·h·I₃)` (\[Kang18\] Eq. (4.3.40), where the thesis
/// leaves `N_k = diag(c·I, d·I)` as free constants), and the per-sample variance of a measured direction is
/// `σ_i² = density²/h` (\[Kang18\] Sec. 4.3.5, σ₁ and σ₂).
///
/// Optional features are `Option`s: `None` disables them; no sentinel values. The defaults are the choice of
/// `python/benchmarks/tune_cv.py` (coordinate descent over a grid of every option, scored on the seventeen BROAD
/// trials the project has, one parameter set for all of them; its leave-one-trial-out figure is in BENCHMARKS.md);
/// [`AttitudeConfig::thesis`] gives the filter of the thesis (its densities are these defaults).
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(default, deny_unknown_fields, bound(deserialize = "T: Real + serde::Deserialize<'de>"))
)]
pub struct AttitudeConfig<T> {
    /// Gyroscope white-noise density σ_g, rad/s/√Hz. It also absorbs unmodelled gyro errors (scale, misalignment).
    /// Default 2.5·10⁻³.
    pub gyro_noise_density: T,
    /// Gyroscope bias random walk σ_w, rad/s²/√Hz (rad/s per √s). Default 1·10⁻⁵.
    pub gyro_bias_random_walk: T,
    /// Direction noise density of the normalised accelerometer, rad·√s (so that the per-sample standard deviation
    /// at interval `h` is `density/√h` rad). It covers sensor noise and the accelerations of motion. Default 7·10⁻³.
    pub acc_direction_noise_density: T,
    /// Direction noise density of the normalised magnetometer, rad·√s. Default 3·10⁻².
    pub mag_direction_noise_density: T,
    /// The norm of gravity used by the accelerometer norm gate, m/s². Default 9.81.
    pub gravity_mps2: T,
    /// Reject the accelerometer when `|‖a‖/g − 1|` exceeds this fraction (\[Kang18\] App. A.7, the reliability
    /// indicator with threshold γ₁). `None`: never reject on the norm. Default `Some(0.2)`.
    pub acc_norm_gate: Option<T>,
    /// Reject the magnetometer when `|‖m‖/m_ref − 1|` exceeds this fraction, `m_ref` being the field norm learnt at
    /// the first magnetometer sample (\[Kang18\] App. A.7, threshold γ₂). `None`: never reject on the norm.
    /// Default `Some(0.2)`.
    pub mag_norm_gate: Option<T>,
    /// Reject an update whose normalised innovation squared exceeds this χ² value. `None`: no gate.
    /// Default `None` (the norm gates handle disturbances; a χ² gate can lock out a filter that has been wrong).
    pub nis_gate: Option<T>,
    /// The angle φ between the up direction and the magnetic field, rad (\[Kang18\] Eq. (4.3.57); π/2 plus the
    /// magnetic dip). `None`: measured from the first sample with a magnetometer. Default `None`.
    pub mag_field_angle_rad: Option<T>,
    /// Standard deviation of the initial orientation error when the filter initialises itself from a
    /// measurement, rad (each axis). Default 0.1.
    pub initial_attitude_std_rad: T,
    /// Standard deviation of the initial gyro bias (which starts at zero), rad/s (each axis). Default 0.02.
    pub initial_bias_std_rps: T,
    /// Scaling α of the unscented transform, `0 < α ≤ 1`: the sigma points sit at `±α·√6` standard deviations
    /// (\[Kang18\] App. A.5, Eqs. (A.5.13)–(A.5.14), with λ = 6(α² − 1)). Default 0.5.
    pub ukf_alpha: T,
    /// Prior-distribution parameter β of the unscented transform (2 for a Gaussian). Default 2.
    pub ukf_beta: T,
    /// Iterations of the weighted mean on the group (\[Kang18\] Algorithm 5), 1 to 10. Default 3.
    pub mean_iterations: u8,
    /// The largest accepted interval, s, between consecutive samples (and, for
    /// [`update`](super::AttitudeFilter::update) alone, between consecutive measurements). A longer gap is an
    /// error: propagating a gyro sample over it would be meaningless; re-initialise instead. Default 1.0.
    pub max_dt_s: T,
    /// Beyond the thesis: the time constant, s, of a low-pass filter applied to the accelerometer in a strapdown
    /// (gyro-integrated) frame before it measures gravity, which averages out the accelerations of motion (VQF's
    /// approach). The norm gate then applies to the filtered vector. `None`: the raw sample, as in the thesis.
    /// Default `Some(2.0)`.
    pub acc_lowpass_time_s: Option<T>,
    /// How the magnetometer is used. Default [`MagUpdate::Heading`].
    pub mag_update: MagUpdate,
    /// Beyond the thesis: reject the magnetometer when the angle between the field and the (filtered) up direction
    /// differs from the reference angle by more than this, rad. `None`: no dip gate. Default `Some(0.17)` (10°).
    pub mag_dip_gate_rad: Option<T>,
    /// Beyond the thesis: when the magnetometer has been rejected this long, s, while the field stayed consistent
    /// with itself, that field becomes the new reference. `None`: never. Default `Some(20.0)`.
    pub mag_new_field_time_s: Option<T>,
    /// Rest detection and bias measurement at rest. `None`: off, as in the thesis. Default on.
    pub rest_detection: Option<RestDetection<T>>,
    /// Beyond the thesis: rate-proportional process noise for the gyro's scale-factor and misalignment errors,
    /// √s: the orientation noise of a step is `(σ_g² + (k·‖ω − b̂‖)²)·h`, so that the filter trusts gravity more
    /// while the integration of fast rotations accumulates error. `None`: none, as in the thesis. Default `Some(0.01)`.
    pub gyro_scale_noise: Option<T>,
    /// Beyond the thesis: the rate, Hz, at which the unscented time update and the measurement updates run.
    /// [`step`](super::AttitudeFilter::step) integrates every gyro sample into the published orientation and
    /// gathers the samples in between (gyro preintegrated, accelerometer low-passed, magnetometer averaged); an
    /// update's noise stands for the time it gathered, so the tuning does not change. The thesis ran its filter
    /// at 60 Hz; cross-validation on BROAD chose 30 Hz. `None`: every sample. Default `Some(30.0)`.
    pub update_rate_hz: Option<T>,
    /// The largest plausible gyro reading, rad/s: a larger one is an error
    /// ([`AttitudeError::OutOfRange`](super::AttitudeError::OutOfRange)), not a rate (it is garbage, or beyond any
    /// MEMS gyro's range). Default 70 (4000°/s).
    pub max_gyro_rps: T,
    /// The largest plausible accelerometer reading, m/s²: a larger one is an error. Default 400 (about 40 g).
    pub max_acc_mps2: T,
    /// Clipped and stuck sensors and the reset on inconsistent innovations. `None`: off, as in the thesis.
    /// Default on ([`FaultDetection::default`]).
    pub faults: Option<FaultDetection<T>>,
    /// Beyond the thesis: online estimation of a body-fixed magnetic offset (hard iron: a magnet or ferrous part
    /// attached to the sensor), [`HardIron`]. `None`: off. Default `None`.
    pub hard_iron: Option<HardIron<T>>,
    /// Beyond the thesis: the uncertainty of the magnetometer's sample time relative to the gyro's, s. A reading
    /// that is `δt` late points off by `‖ω‖·δt` while the body turns at `ω`, so the direction variance grows by
    /// `(‖ω‖·σ_t)²` and fast rotations lean on the gyro. `None`: none. Default `None`.
    pub mag_time_std_s: Option<T>,
}

impl<T: Real> Default for AttitudeConfig<T> {
    fn default() -> Self {
        Self {
            gyro_noise_density: c(2.5e-3),
            gyro_bias_random_walk: c(1e-5),
            acc_direction_noise_density: c(7e-3),
            mag_direction_noise_density: c(3e-2),
            gravity_mps2: c(9.81),
            acc_norm_gate: Some(c(0.2)),
            mag_norm_gate: Some(c(0.2)),
            nis_gate: None,
            mag_field_angle_rad: None,
            initial_attitude_std_rad: c(0.1),
            initial_bias_std_rps: c(0.02),
            ukf_alpha: c(0.5),
            ukf_beta: c(2.0),
            mean_iterations: 3,
            max_dt_s: c(1.0),
            acc_lowpass_time_s: Some(c(2.0)),
            mag_update: MagUpdate::Heading,
            mag_dip_gate_rad: Some(c(0.17)),
            mag_new_field_time_s: Some(c(20.0)),
            rest_detection: Some(RestDetection::default()),
            gyro_scale_noise: Some(c(0.01)),
            update_rate_hz: Some(c(30.0)),
            max_gyro_rps: c(70.0),
            max_acc_mps2: c(400.0),
            faults: Some(FaultDetection::default()),
            hard_iron: None,
            mag_time_std_s: None,
        }
    }
}

pub use crate::config::ConfigError;
use crate::config::{optional_positive, positive};

impl<T: Real> AttitudeConfig<T> {
    /// Checks every field; the filter constructors call it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive(self.gyro_noise_density, "gyro_noise_density")?;
        positive(self.gyro_bias_random_walk, "gyro_bias_random_walk")?;
        positive(self.acc_direction_noise_density, "acc_direction_noise_density")?;
        positive(self.mag_direction_noise_density, "mag_direction_noise_density")?;
        positive(self.gravity_mps2, "gravity_mps2")?;
        optional_positive(self.acc_norm_gate, "acc_norm_gate")?;
        optional_positive(self.mag_norm_gate, "mag_norm_gate")?;
        optional_positive(self.nis_gate, "nis_gate")?;
        if let Some(phi) = self.mag_field_angle_rad {
            if !(phi.is_finite() && phi > c(1e-3) && phi < T::pi() - c(1e-3)) {
                return Err(ConfigError {
                    field: "mag_field_angle_rad",
                    requirement: "finite and strictly between 0 and π (field not parallel to gravity)",
                });
            }
        }
        positive(self.initial_attitude_std_rad, "initial_attitude_std_rad")?;
        positive(self.initial_bias_std_rps, "initial_bias_std_rps")?;
        if !(self.ukf_alpha.is_finite() && self.ukf_alpha > T::zero() && self.ukf_alpha <= T::one()) {
            return Err(ConfigError { field: "ukf_alpha", requirement: "finite, > 0 and ≤ 1" });
        }
        if !(self.ukf_beta.is_finite() && self.ukf_beta >= T::zero()) {
            return Err(ConfigError { field: "ukf_beta", requirement: "finite and ≥ 0" });
        }
        if !(1..=10).contains(&self.mean_iterations) {
            return Err(ConfigError { field: "mean_iterations", requirement: "between 1 and 10" });
        }
        positive(self.max_dt_s, "max_dt_s")?;
        optional_positive(self.acc_lowpass_time_s, "acc_lowpass_time_s")?;
        optional_positive(self.mag_dip_gate_rad, "mag_dip_gate_rad")?;
        optional_positive(self.mag_new_field_time_s, "mag_new_field_time_s")?;
        optional_positive(self.gyro_scale_noise, "gyro_scale_noise")?;
        optional_positive(self.update_rate_hz, "update_rate_hz")?;
        if let Some(r) = &self.rest_detection {
            positive(r.gyro_threshold_rps, "rest_detection.gyro_threshold_rps")?;
            positive(r.acc_threshold_mps2, "rest_detection.acc_threshold_mps2")?;
            positive(r.min_duration_s, "rest_detection.min_duration_s")?;
            positive(r.lowpass_time_s, "rest_detection.lowpass_time_s")?;
            positive(r.bias_noise_density, "rest_detection.bias_noise_density")?;
        }
        positive(self.max_gyro_rps, "max_gyro_rps")?;
        positive(self.max_acc_mps2, "max_acc_mps2")?;
        if let Some(f) = &self.faults {
            optional_positive(f.gyro_range_rps, "faults.gyro_range_rps")?;
            optional_positive(f.acc_range_mps2, "faults.acc_range_mps2")?;
            if f.pinned_samples < 2 {
                return Err(ConfigError { field: "faults.pinned_samples", requirement: "at least 2" });
            }
            positive(f.pinned_min_rate_rps, "faults.pinned_min_rate_rps")?;
            positive(f.stuck_time_s, "faults.stuck_time_s")?;
            positive(f.reset_nis, "faults.reset_nis")?;
            positive(f.reset_after_s, "faults.reset_after_s")?;
        }
        if let Some(h) = &self.hard_iron {
            positive(h.initial_offset_std, "hard_iron.initial_offset_std")?;
            positive(h.noise, "hard_iron.noise")?;
            positive(h.field_random_walk, "hard_iron.field_random_walk")?;
            positive(h.offset_random_walk, "hard_iron.offset_random_walk")?;
            positive(h.nis_gate, "hard_iron.nis_gate")?;
            positive(h.max_offset_std, "hard_iron.max_offset_std")?;
            positive(h.offset_error_time_s, "hard_iron.offset_error_time_s")?;
            positive(h.zero_offset_gate, "hard_iron.zero_offset_gate")?;
        }
        optional_positive(self.mag_time_std_s, "mag_time_std_s")?;
        Ok(())
    }

    /// The configuration of the thesis's filter: the Wahba measurement of the raw accelerometer and magnetometer
    /// with the vector norm gates only (no low-pass, no dip gate, no rest detection, constant process noise).
    pub fn thesis() -> Self {
        Self {
            acc_lowpass_time_s: None,
            mag_update: MagUpdate::Wahba,
            mag_dip_gate_rad: None,
            mag_new_field_time_s: None,
            rest_detection: None,
            gyro_scale_noise: None,
            update_rate_hz: None,
            faults: None,
            ..Self::default()
        }
    }
}
