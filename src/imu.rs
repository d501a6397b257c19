//! The IMU types that every estimator, reader and the simulator share: one sample with an integer clock, one set
//! of noise densities.
//!
//! Clocks are integers (nanoseconds, `i64`: ±292 years): a filter that runs for days keeps the resolution of its
//! first second (in `f32` seconds one ULP is 0.5 ms after an hour, a tenth of a 200 Hz interval). Durations, which
//! stay small, are scalars ([`duration_s`]).

use nalgebra::Vector3;

use crate::{c, Real};

/// Nanoseconds per second.
pub const NS_PER_S: i64 = 1_000_000_000;

/// One IMU sample: the time it was taken and the two readings, in the IMU (body) frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImuSample<T: Real> {
    /// Time of the sample on the IMU clock, ns.
    pub t_ns: i64,
    /// Angular rate, rad/s.
    pub gyr_body_rps: Vector3<T>,
    /// Specific force, m/s² (about `+g` on the up axis at rest).
    pub acc_body_mps2: Vector3<T>,
}

impl<T: Real> Default for ImuSample<T> {
    /// Time 0, zero readings.
    fn default() -> Self {
        ImuSample { t_ns: 0, gyr_body_rps: Vector3::zeros(), acc_body_mps2: Vector3::zeros() }
    }
}

impl<T: Real> ImuSample<T> {
    /// Whether both readings are finite.
    pub fn is_finite(&self) -> bool {
        self.gyr_body_rps.iter().chain(self.acc_body_mps2.iter()).all(|v| v.is_finite())
    }

    /// The sample at `t_ns` between `self` and `next`, linearly interpolated (Shelley 2014 Sec. 7.2.2); `t_ns` is
    /// clamped to the interval.
    pub fn interpolate(&self, next: &Self, t_ns: i64) -> Self {
        let span = next.t_ns - self.t_ns;
        let s = if span > 0 {
            (duration_s::<T>(self.t_ns, t_ns) / duration_s::<T>(0, span)).max(T::zero()).min(T::one())
        } else {
            T::one()
        };
        ImuSample {
            t_ns,
            gyr_body_rps: self.gyr_body_rps + (next.gyr_body_rps - self.gyr_body_rps) * s,
            acc_body_mps2: self.acc_body_mps2 + (next.acc_body_mps2 - self.acc_body_mps2) * s,
        }
    }
}

/// The continuous-time noise densities of an IMU (SI), as Kalibr and OpenVINS give them.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ImuNoise<T> {
    /// Gyro white noise, rad/s/√Hz.
    pub gyro_noise_density: T,
    /// Accelerometer white noise, m/s²/√Hz.
    pub accel_noise_density: T,
    /// Gyro bias random walk, rad/s²/√Hz.
    pub gyro_random_walk: T,
    /// Accelerometer bias random walk, m/s³/√Hz.
    pub accel_random_walk: T,
}

impl<T: Real> ImuNoise<T> {
    /// Checks that every density is finite and positive.
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        crate::config::positive(self.gyro_noise_density, "gyro_noise_density")?;
        crate::config::positive(self.accel_noise_density, "accel_noise_density")?;
        crate::config::positive(self.gyro_random_walk, "gyro_random_walk")?;
        crate::config::positive(self.accel_random_walk, "accel_random_walk")
    }

    /// The same densities in another scalar type.
    pub fn cast<U: Real>(&self) -> ImuNoise<U>
    where
        T: Into<f64>,
    {
        ImuNoise {
            gyro_noise_density: c(self.gyro_noise_density.into()),
            accel_noise_density: c(self.accel_noise_density.into()),
            gyro_random_walk: c(self.gyro_random_walk.into()),
            accel_random_walk: c(self.accel_random_walk.into()),
        }
    }
}

/// `to_ns − from_ns` in seconds. The difference is taken in integers first, so it is exact whatever the clock's
/// value, and rounded once to `T`.
#[inline]
pub fn duration_s<T: Real>(from_ns: i64, to_ns: i64) -> T {
    let d = to_ns.wrapping_sub(from_ns);
    if d > -NS_PER_S && d < NS_PER_S {
        // The usual case, a sample interval: the same value as below (whole seconds zero), without the 64-bit
        // division, a library call on 32-bit targets.
        return c::<T>(d as f64 * 1e-9);
    }
    // Whole seconds and the rest separately: exact in f64 for any i64, one rounding to T.
    let (s, ns) = (d / NS_PER_S, d % NS_PER_S);
    c::<T>(s as f64 + ns as f64 * 1e-9)
}

/// A duration in seconds as whole nanoseconds (rounded to the nearest), or `None` when it is not finite or does
/// not fit an `i64`.
#[inline]
pub fn ns_from_s(seconds: f64) -> Option<i64> {
    let ns = seconds * 1e9;
    if ns.is_nan() || ns.abs() >= 9.2e18 {
        return None;
    }
    Some(if ns >= 0.0 { (ns + 0.5) as i64 } else { (ns - 0.5) as i64 })
}

/// Parses a decimal time in seconds (`12.345678901`, `-3`, `1.5e-3`) to whole nanoseconds, exactly for plain
/// decimals of up to nine fractional digits (no binary rounding), and by rounding otherwise. `None` for text that
/// is not a finite number or does not fit.
pub fn parse_seconds_as_ns(text: &str) -> Option<i64> {
    let t = text.trim();
    let (neg, digits) = match t.as_bytes().first()? {
        b'-' => (true, &t[1..]),
        b'+' => (false, &t[1..]),
        _ => (false, t),
    };
    let plain = !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit() || b == b'.');
    if plain && digits.bytes().filter(|b| *b == b'.').count() <= 1 {
        let (int, frac) = digits.split_once('.').unwrap_or((digits, ""));
        if frac.len() <= 9 && !(int.is_empty() && frac.is_empty()) {
            let whole: i64 = if int.is_empty() { 0 } else { int.parse().ok()? };
            let mut f: i64 = if frac.is_empty() { 0 } else { frac.parse().ok()? };
            for _ in frac.len()..9 {
                f *= 10;
            }
            let ns = whole.checked_mul(NS_PER_S)?.checked_add(f)?;
            return Some(if neg { -ns } else { ns });
        }
    }
    let v: f64 = t.parse().ok()?;
    ns_from_s(v)
}
