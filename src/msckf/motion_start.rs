//! A start in motion: the initial state of a sensor that is already moving, from a short window of images and
//! IMU samples. Beyond Shelley 2014, whose filter starts at rest or from a given state; the same two steps as the
//! dynamic initialisers of VINS-Mono and OpenVINS (a linear solve, then a small maximum-likelihood refinement),
//! written for this crate's filter, in the no_std core with fixed capacities (`F` features, `K` images).
//!
//! The unknowns are expressed in the frame `B₀` of the body at the first IMU sample given (time `t₀`): the
//! velocity `v₀`, the gravity vector `g₀` (its norm is known), a correction `δb` of the gyro bias, and the features'
//! positions `f_j`. The IMU, integrated from `t₀` with gravity left out ([`propagate_mean`] with `g = 0`), gives
//! each image `k` at `t_k` its rotation `R_k = R_{B₀B_k}`, its double integral `α_k` and the Jacobian `J_k` of the
//! rotation with respect to the gyro bias (`R_k(b + δb) ≈ R_k(b)·Exp(−J_k δb)`, Forster et al. 2017, Eq. (44));
//! the body's position is then `p_k = v₀ t_k + ½ g₀ t_k² + α_k`.
//!
//! 1. **Linear solve.** A feature of bearing `b = R_k R_BC x̄` (x̄ the undistorted normalised point) lies on the
//!    ray from the camera centre `c_k = p_k + R_k p_BC`: `[b]×(f_j − c_k) = 0`, linear in `(f_j, v₀, g₀)`. Each
//!    feature is eliminated (a 3×3 Schur complement), which leaves a 6×6 system in `(v₀, g₀)`; its rows are
//!    weighted by each feature's depth from a first pass (so the residuals are in pixels), outlying features are
//!    dropped, and `|g₀| = g` is imposed exactly (a quadratic on the sphere: the secular equation).
//! 2. **Refinement.** Gauss–Newton on the reprojection errors (pixel noise σ) over `(v₀, g₀ on the sphere, δb,
//!    f_j)`, features eliminated again; its 8×8 reduced information gives the standard deviations of the start.
//!
//! The start is refused, with the reason, when the window does not make it observable: too few images or
//! features with parallax, a singular system, or standard deviations of the tilt or velocity above the limits
//! ([`MotionStartConfig`]). The accelerometer bias is taken as zero (it is nearly inseparable from the tilt over a
//! second) and the dependence of `α_k` on the gyro bias is neglected.
//!
//! The solve runs in `f64` whatever `T` (a copy of the window; soft-float on a Cortex-M4F, once per start): each
//! feature's Schur complement cancels to a few digits, too few in `f32`.
//!
//! The result is the state at `t₀` in a world frame whose z axis is up (ENU, gravity `−g·z`) and whose heading
//! and origin are the body's at `t₀` (neither is observable).

use nalgebra::{Isometry3, Matrix2x3, Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};

use super::propagation::{propagate_mean, ImuState};
use super::vio::{FeatureObservation, Frame};
use crate::camera::PinholeRadTan;
use crate::imu::{duration_s, ImuSample};
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::{c, ConfigError, Real};

/// Settings of the start in motion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct MotionStartConfig<T> {
    /// Span of the images used, from the first, s. Default 1.0.
    pub window_s: T,
    /// Fewest images. Default 5.
    pub min_images: usize,
    /// Fewest features used (seen in at least [`min_observations`](Self::min_observations) images, with
    /// [`min_parallax_rad`](Self::min_parallax_rad)). Default 15.
    pub min_features: usize,
    /// Fewest observations of a feature for it to be used. Default 3.
    pub min_observations: usize,
    /// Smallest angle between a feature's bearings (rotation removed) for it to be used, rad. Default 0.01.
    pub min_parallax_rad: T,
    /// Largest standard deviation of the gravity direction (the tilt) accepted, rad. Default 0.01 (0.57°).
    pub max_tilt_std_rad: T,
    /// Largest standard deviation of the velocity (any axis) accepted, m/s. Default 0.05.
    pub max_velocity_std_mps: T,
    /// Levenberg–Marquardt iterations of the refinement (each pass), at most. Default 50.
    pub iterations: usize,
}

impl<T: Real> Default for MotionStartConfig<T> {
    fn default() -> Self {
        MotionStartConfig {
            window_s: c(1.0),
            min_images: 5,
            min_features: 15,
            min_observations: 3,
            min_parallax_rad: c(0.01),
            max_tilt_std_rad: c(0.01),
            max_velocity_std_mps: c(0.05),
            iterations: 50,
        }
    }
}

impl<T: Real> MotionStartConfig<T> {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |v: T, field: &'static str| {
            if v > T::zero() && v.is_finite() {
                Ok(())
            } else {
                Err(ConfigError { field, requirement: "finite and positive" })
            }
        };
        positive(self.window_s, "motion_start.window_s")?;
        positive(self.min_parallax_rad, "motion_start.min_parallax_rad")?;
        positive(self.max_tilt_std_rad, "motion_start.max_tilt_std_rad")?;
        positive(self.max_velocity_std_mps, "motion_start.max_velocity_std_mps")?;
        if self.min_images < 3 {
            return Err(ConfigError { field: "motion_start.min_images", requirement: "at least 3" });
        }
        if self.min_observations < 3 {
            return Err(ConfigError { field: "motion_start.min_observations", requirement: "at least 3" });
        }
        if self.min_features < 3 {
            return Err(ConfigError { field: "motion_start.min_features", requirement: "at least 3" });
        }
        Ok(())
    }
}

/// What went wrong, or why the window does not give a start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotionStartError {
    /// A setting is out of range.
    Config(ConfigError),
    /// An IMU sample not after the previous one, or not finite.
    BadImu,
    /// An image not inside the span of the IMU samples given (the samples through the first one after it must
    /// have been given, and at most [`RING`] since), or before the previous image.
    ImageOutOfOrder,
    /// The window holds its `K` images, or spans [`MotionStartConfig::window_s`]: solve it.
    WindowFull,
    /// Fewer images than [`MotionStartConfig::min_images`].
    TooFewImages(usize),
    /// Fewer usable features than [`MotionStartConfig::min_features`].
    TooFewFeatures(usize),
    /// The system in velocity and gravity is singular (no acceleration, or no parallax).
    Singular,
    /// The gravity direction is too uncertain (σ in rad).
    TiltUncertain(f64),
    /// The velocity is too uncertain (largest σ in m/s).
    VelocityUncertain(f64),
}

impl core::fmt::Display for MotionStartError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            MotionStartError::Config(e) => write!(f, "{e}"),
            MotionStartError::BadImu => f.write_str("an IMU sample is not finite or not after the previous one"),
            MotionStartError::ImageOutOfOrder => f.write_str("an image is outside the span of the IMU samples given"),
            MotionStartError::WindowFull => f.write_str("the window is full"),
            MotionStartError::TooFewImages(n) => write!(f, "{n} images in the window, too few"),
            MotionStartError::TooFewFeatures(n) => write!(f, "{n} features with parallax in the window, too few"),
            MotionStartError::Singular => {
                f.write_str("velocity and gravity are not observable (no acceleration or parallax)")
            }
            MotionStartError::TiltUncertain(s) => {
                write!(f, "the gravity direction is uncertain by {:.2} deg, over the limit", s.to_degrees())
            }
            MotionStartError::VelocityUncertain(s) => {
                write!(f, "the velocity is uncertain by {s:.3} m/s, over the limit")
            }
        }
    }
}

/// IMU states kept for images that arrive after later samples.
pub const RING: usize = 16;

/// The result: the state at `t₀` and what it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionStartSolution<T: Real> {
    /// The state at `t₀` (world frame: module documentation), the accelerometer bias zero.
    pub imu: ImuState<T>,
    /// Standard deviation of the gravity direction, rad (largest of its two axes).
    pub tilt_std_rad: T,
    /// Standard deviation of the velocity, m/s (largest axis).
    pub velocity_std_mps: T,
    /// Standard deviation of the gyro bias, rad/s (largest axis).
    pub gyro_bias_std_rps: T,
    /// The norm of gravity the linear solve found before it was imposed, m/s² (a check of the scale).
    pub unconstrained_gravity_mps2: T,
    /// Features used.
    pub features: usize,
    /// Images used.
    pub images: usize,
    /// RMS reprojection error after the refinement, px.
    pub rms_px: T,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
}

#[derive(Debug, Clone, Copy)]
struct Entry<T: Real> {
    sample: ImuSample<T>,
    state: ImuState<T>,
    /// `∂θ/∂b` (the rotation's right perturbation), `∂β/∂b`, `∂α/∂b`.
    jac_bias: Matrix3<T>,
    jac_vel: Matrix3<T>,
    jac_pos: Matrix3<T>,
}

#[derive(Debug, Clone, Copy)]
struct Image<T: Real> {
    t_s: T,
    body0_from_body: Matrix3<T>,
    alpha: Vector3<T>,
    jac_bias: Matrix3<T>,
    jac_alpha: Matrix3<T>,
}

#[derive(Debug, Clone, Copy)]
struct Feature<T: Real, const K: usize> {
    id: u64,
    n: usize,
    image: [u8; K],
    xy: [Vector2<T>; K],
}

/// The start in motion (module documentation) over at most `F` features and `K ≤ 255` images.
#[derive(Debug, Clone)]
pub struct MotionStart<T: Real, const F: usize, const K: usize> {
    config: MotionStartConfig<T>,
    camera: PinholeRadTan<T>,
    imu_from_cam: Isometry3<T>,
    time_offset_s: T,
    gravity_mps2: T,
    pixel_noise_px: T,
    gyro_bias_rps: Vector3<T>,
    ring: [Option<Entry<T>>; RING],
    n_ring: usize,
    t0_ns: Option<i64>,
    images: [Image<T>; K],
    n_images: usize,
    features: [Feature<T, K>; F],
    n_features: usize,
    /// Observations not stored: the feature table was full, or the pixel could not be undistorted.
    pub dropped: usize,
}

impl<T: Real, const F: usize, const K: usize> MotionStart<T, F, K> {
    /// An empty window for a camera (`camera`, `imu_from_cam`, time offset `t_imu = t_cam + t_d`), gravity's norm,
    /// the pixel noise and the gyro bias to start from.
    pub fn new(
        config: MotionStartConfig<T>,
        camera: PinholeRadTan<T>,
        imu_from_cam: Isometry3<T>,
        time_offset_s: T,
        gravity_mps2: T,
        pixel_noise_px: T,
        gyro_bias_rps: Vector3<T>,
    ) -> Result<Self, MotionStartError> {
        config.validate().map_err(MotionStartError::Config)?;
        camera.validate().map_err(MotionStartError::Config)?;
        let bad = |field| MotionStartError::Config(ConfigError { field, requirement: "finite and positive" });
        if !(gravity_mps2 > T::zero() && gravity_mps2.is_finite()) {
            return Err(bad("gravity_mps2"));
        }
        if !(pixel_noise_px > T::zero() && pixel_noise_px.is_finite()) {
            return Err(bad("pixel_noise_px"));
        }
        if K > 255 || K < 3 {
            return Err(MotionStartError::Config(ConfigError { field: "K", requirement: "3 to 255 images" }));
        }
        let image = Image {
            t_s: T::zero(),
            body0_from_body: Matrix3::identity(),
            alpha: Vector3::zeros(),
            jac_bias: Matrix3::zeros(),
            jac_alpha: Matrix3::zeros(),
        };
        let feature = Feature { id: 0, n: 0, image: [0; K], xy: [Vector2::zeros(); K] };
        Ok(MotionStart {
            config,
            camera,
            imu_from_cam,
            time_offset_s,
            gravity_mps2,
            pixel_noise_px,
            gyro_bias_rps,
            ring: [None; RING],
            n_ring: 0,
            t0_ns: None,
            images: [image; K],
            n_images: 0,
            features: [feature; F],
            n_features: 0,
            dropped: 0,
        })
    }

    /// Images held.
    pub fn images(&self) -> usize {
        self.n_images
    }

    /// The time `t₀` of the state a solution gives (the first IMU sample), ns.
    pub fn t0_ns(&self) -> Option<i64> {
        self.t0_ns
    }

    /// Integrates one IMU sample (after the previous one, finite).
    pub fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), MotionStartError> {
        if !sample.is_finite() {
            return Err(MotionStartError::BadImu);
        }
        let entry = match self.last() {
            None => {
                self.t0_ns = Some(sample.t_ns);
                let state = ImuState {
                    t_ns: sample.t_ns,
                    world_from_body: UnitQuaternion::identity(),
                    pos_world_m: Vector3::zeros(),
                    vel_world_mps: Vector3::zeros(),
                    gyro_bias_rps: self.gyro_bias_rps,
                    accel_bias_mps2: Vector3::zeros(),
                };
                let zero = Matrix3::zeros();
                Entry { sample: *sample, state, jac_bias: zero, jac_vel: zero, jac_pos: zero }
            }
            Some(last) if sample.t_ns > last.sample.t_ns => step(&last, sample),
            Some(_) => return Err(MotionStartError::BadImu),
        };
        if self.n_ring == RING {
            self.ring.copy_within(1..RING, 0);
            self.n_ring -= 1;
        }
        self.ring[self.n_ring] = Some(entry);
        self.n_ring += 1;
        Ok(())
    }

    fn last(&self) -> Option<Entry<T>> {
        self.n_ring.checked_sub(1).and_then(|i| self.ring[i])
    }

    /// Adds one image (its time on the camera clock, its observations); [`MotionStartError::WindowFull`] once
    /// the window holds `K` images or spans [`MotionStartConfig::window_s`] (the image is not added).
    pub fn add_frame(&mut self, frame: &Frame<'_, T>) -> Result<(), MotionStartError> {
        let offset_ns = crate::imu::ns_from_s(nalgebra::try_convert::<T, f64>(self.time_offset_s).unwrap_or(0.0));
        let t_img_ns = frame.t_cam_ns.saturating_add(offset_ns.unwrap_or(0));
        let t0 = self.t0_ns.ok_or(MotionStartError::ImageOutOfOrder)?;
        let t_s: T = duration_s(t0, t_img_ns);
        if self.n_images == K || (self.n_images > 0 && t_s - self.images[0].t_s > self.config.window_s) {
            return Err(MotionStartError::WindowFull);
        }
        if self.n_images > 0 && t_s <= self.images[self.n_images - 1].t_s {
            return Err(MotionStartError::ImageOutOfOrder);
        }
        // The ring entry at or before the image, and the sample after it.
        let ring = &self.ring[..self.n_ring];
        let k = ring.iter().rposition(|e| e.is_some_and(|e| e.sample.t_ns <= t_img_ns));
        let (Some(k), true) = (k, t_s > T::zero()) else { return Err(MotionStartError::ImageOutOfOrder) };
        let (Some(before), Some(Some(after))) = (ring[k], ring.get(k + 1)) else {
            return Err(MotionStartError::ImageOutOfOrder);
        };
        let at = if before.sample.t_ns == t_img_ns {
            before
        } else {
            step(&before, &before.sample.interpolate(&after.sample, t_img_ns))
        };
        let index = self.n_images;
        self.images[index] = Image {
            t_s,
            body0_from_body: at.state.world_from_body.to_rotation_matrix().into_inner(),
            alpha: at.state.pos_world_m,
            jac_bias: at.jac_bias,
            jac_alpha: at.jac_pos,
        };
        self.n_images += 1;
        for o in frame.observations {
            self.add_observation(index, o);
        }
        Ok(())
    }

    fn add_observation(&mut self, image: usize, o: &FeatureObservation<T>) {
        let Some(xy) = self.camera.undistort(&o.uv_px) else {
            self.dropped += 1;
            return;
        };
        let slot = match self.features[..self.n_features].iter().position(|f| f.id == o.feature_id) {
            Some(i) => i,
            None if self.n_features < F => {
                self.features[self.n_features].id = o.feature_id;
                self.features[self.n_features].n = 0;
                self.n_features += 1;
                self.n_features - 1
            }
            None => {
                self.dropped += 1;
                return;
            }
        };
        let f = &mut self.features[slot];
        // (An id seen twice in one image keeps its first pixel.)
        if f.n > 0 && usize::from(f.image[f.n - 1]) == image {
            return;
        }
        f.image[f.n] = image as u8;
        f.xy[f.n] = xy;
        f.n += 1;
    }

    /// The window in `f64` (the IMU ring left out: the solve does not read it).
    fn to_f64(&self) -> MotionStart<f64, F, K>
    where
        T: Into<f64>,
    {
        let m3 = |m: &Matrix3<T>| m.map(Into::<f64>::into);
        let v3 = |v: &Vector3<T>| v.map(Into::<f64>::into);
        let c = &self.config;
        MotionStart {
            config: MotionStartConfig {
                window_s: c.window_s.into(),
                min_images: c.min_images,
                min_features: c.min_features,
                min_observations: c.min_observations,
                min_parallax_rad: c.min_parallax_rad.into(),
                max_tilt_std_rad: c.max_tilt_std_rad.into(),
                max_velocity_std_mps: c.max_velocity_std_mps.into(),
                iterations: c.iterations,
            },
            camera: self.camera.cast(),
            imu_from_cam: Isometry3::from_parts(
                nalgebra::Translation3::from(v3(&self.imu_from_cam.translation.vector)),
                crate::cast_rotation(&self.imu_from_cam.rotation),
            ),
            time_offset_s: self.time_offset_s.into(),
            gravity_mps2: self.gravity_mps2.into(),
            pixel_noise_px: self.pixel_noise_px.into(),
            gyro_bias_rps: v3(&self.gyro_bias_rps),
            ring: [None; RING],
            n_ring: 0,
            t0_ns: self.t0_ns,
            images: self.images.map(|i| Image {
                t_s: i.t_s.into(),
                body0_from_body: m3(&i.body0_from_body),
                alpha: v3(&i.alpha),
                jac_bias: m3(&i.jac_bias),
                jac_alpha: m3(&i.jac_alpha),
            }),
            n_images: self.n_images,
            features: self.features.map(|f| Feature {
                id: f.id,
                n: f.n,
                image: f.image,
                xy: f.xy.map(|v| v.map(Into::<f64>::into)),
            }),
            n_features: self.n_features,
            dropped: self.dropped,
        }
    }

    /// Solves the window (module documentation), in `f64` whatever `T`: each feature's Schur complement cancels
    /// to a few digits, too few in `f32`.
    pub fn solve(&self) -> Result<MotionStartSolution<T>, MotionStartError>
    where
        T: Into<f64>,
    {
        let s = self.to_f64().solve_here()?;
        let t = |v: f64| -> T { c(v) };
        Ok(MotionStartSolution {
            imu: s.imu.cast(),
            tilt_std_rad: t(s.tilt_std_rad),
            velocity_std_mps: t(s.velocity_std_mps),
            gyro_bias_std_rps: t(s.gyro_bias_std_rps),
            unconstrained_gravity_mps2: t(s.unconstrained_gravity_mps2),
            features: s.features,
            images: s.images,
            rms_px: t(s.rms_px),
            iterations: s.iterations,
        })
    }

    /// [`solve`](Self::solve) in `T`.
    fn solve_here(&self) -> Result<MotionStartSolution<T>, MotionStartError> {
        let cfg = &self.config;
        if self.n_images < cfg.min_images {
            return Err(MotionStartError::TooFewImages(self.n_images));
        }
        let mut used = [false; F];
        let r_bc = self.imu_from_cam.rotation.to_rotation_matrix().into_inner();
        let p_bc = self.imu_from_cam.translation.vector;
        let cos_min = cfg.min_parallax_rad.cos();
        for (u, f) in used.iter_mut().zip(&self.features[..self.n_features]) {
            if f.n < cfg.min_observations {
                continue;
            }
            let first = self.bearing(f, 0, &r_bc, &Vector3::zeros());
            *u = (1..f.n).any(|i| self.bearing(f, i, &r_bc, &Vector3::zeros()).dot(&first) < cos_min);
        }
        let count = |used: &[bool; F]| used.iter().filter(|&&u| u).count();
        if count(&used) < cfg.min_features {
            return Err(MotionStartError::TooFewFeatures(count(&used)));
        }
        // 1. The linear solve: unweighted, then weighted by depth, then without the outliers.
        let mut weights = [T::one(); F];
        let (x, _) = self.linear(&used, &weights, &r_bc, &p_bc).ok_or(MotionStartError::Singular)?;
        let focal = (self.camera.fx + self.camera.fy) * c(0.5);
        let sigma_n = self.pixel_noise_px / focal;
        for j in 0..self.n_features {
            if !used[j] {
                continue;
            }
            match self.depth(j, &x, &r_bc, &p_bc) {
                Some(d) if d > c(0.05) => weights[j] = T::one() / (d * sigma_n * d * sigma_n),
                _ => used[j] = false,
            }
        }
        let (_, costs) = self.linear(&used, &weights, &r_bc, &p_bc).ok_or(MotionStartError::Singular)?;
        let mut normalised = [T::zero(); F];
        let mut n_used = 0;
        for j in 0..self.n_features {
            if used[j] {
                let dof: T = c((2 * self.features[j].n - 3) as f64);
                normalised[n_used] = costs[j] / dof;
                n_used += 1;
            }
        }
        let median = median(&mut normalised[..n_used]);
        let limit = c::<T>(9.0) * median.max(T::one());
        for j in 0..self.n_features {
            if used[j] && costs[j] / c((2 * self.features[j].n - 3) as f64) > limit {
                used[j] = false;
            }
        }
        if count(&used) < cfg.min_features {
            return Err(MotionStartError::TooFewFeatures(count(&used)));
        }
        let (x, _) = self.linear(&used, &weights, &r_bc, &p_bc).ok_or(MotionStartError::Singular)?;
        let unconstrained_gravity_mps2 = x.fixed_rows::<3>(3).norm();
        let (v0, n0) = self.constrain(&used, &weights, &r_bc, &p_bc).ok_or(MotionStartError::Singular)?;

        // 2. Gauss–Newton on the reprojection errors.
        let mut features = [Vector3::zeros(); F];
        let x0 = concat(&v0, &(n0 * self.gravity_mps2));
        for j in 0..self.n_features {
            if used[j] {
                match self.feature_position(j, &x0, &r_bc, &p_bc) {
                    Some(f) => features[j] = f,
                    None => used[j] = false,
                }
            }
        }
        let mut est = Estimate { v0, n: n0, db: Vector3::zeros() };
        for j in 0..self.n_features {
            if used[j] && !self.feature_cost(j, &est, &features[j], &r_bc, &p_bc, sigma_n).1 {
                used[j] = false;
            }
        }
        if count(&used) < cfg.min_features {
            return Err(MotionStartError::TooFewFeatures(count(&used)));
        }
        let mut iterations = 0;
        let mut cost = self.reprojection(&used, &est, &features, &r_bc, &p_bc, sigma_n, None).0;
        let mut lambda: T = c(1e-3);
        for pass in 0..2 {
            // Levenberg–Marquardt: the damping grows on a refused step and shrinks on an accepted one.
            for _ in 0..cfg.iterations {
                let mut step = Step::default();
                let (_, ok) =
                    self.reprojection(&used, &est, &features, &r_bc, &p_bc, sigma_n, Some((&mut step, lambda)));
                if !ok {
                    return Err(MotionStartError::Singular);
                }
                let mut h = step.h;
                for i in 0..8 {
                    h[(i, i)] += lambda * step.h[(i, i)];
                }
                let l = cholesky_lower(&h).ok_or(MotionStartError::Singular)?;
                let dx = cholesky_solve(&l, &step.g);
                let (mut trial, mut trial_features) = (est, features);
                trial.apply(&dx);
                for j in 0..self.n_features {
                    if used[j] {
                        trial_features[j] = step.back_substitute(j, &dx);
                    }
                }
                let trial_cost = self.reprojection(&used, &trial, &trial_features, &r_bc, &p_bc, sigma_n, None).0;
                iterations += 1;
                // (NaN refuses the step too.)
                if trial_cost.partial_cmp(&cost) != Some(core::cmp::Ordering::Less) {
                    lambda *= c(10.0);
                    if lambda > c(1e6) {
                        break;
                    }
                    continue;
                }
                lambda = (lambda * c(0.1)).max(c(1e-9));
                let converged = cost - trial_cost < c::<T>(1e-6) * cost;
                (est, features, cost) = (trial, trial_features, trial_cost);
                if converged {
                    break;
                }
            }
            if pass == 1 {
                break;
            }
            // Features whose RMS error is over 3σ go, and the refinement runs again.
            let mut dropped = false;
            for j in 0..self.n_features {
                if used[j] {
                    let (e, _) = self.feature_cost(j, &est, &features[j], &r_bc, &p_bc, sigma_n);
                    if e > c::<T>(9.0) * c::<T>(self.features[j].n as f64) {
                        used[j] = false;
                        dropped = true;
                    }
                }
            }
            if count(&used) < cfg.min_features {
                return Err(MotionStartError::TooFewFeatures(count(&used)));
            }
            if !dropped {
                break;
            }
            cost = self.reprojection(&used, &est, &features, &r_bc, &p_bc, sigma_n, None).0;
        }
        // The covariance of (v₀, gravity direction, δb), scaled up by the residual when it is above the noise.
        let mut step = Step::default();
        if !self.reprojection(&used, &est, &features, &r_bc, &p_bc, sigma_n, Some((&mut step, T::zero()))).1 {
            return Err(MotionStartError::Singular);
        }
        let information = step.h;
        let observations: usize = (0..self.n_features).filter(|&j| used[j]).map(|j| self.features[j].n).sum();
        let dof = (2 * observations).saturating_sub(3 * count(&used) + 8).max(1);
        let scale = (cost / c(dof as f64)).max(T::one());
        let l = cholesky_lower(&information).ok_or(MotionStartError::Singular)?;
        let cov = cholesky_solve(&l, &SMatrix::<T, 8, 8>::identity()) * scale;
        let largest = |range: core::ops::Range<usize>| range.map(|i| cov[(i, i)]).fold(T::zero(), T::max).sqrt();
        let tilt_std_rad = {
            let block = cov.fixed_view::<2, 2>(3, 3);
            let (a, b, d) = (block[(0, 0)], block[(0, 1)], block[(1, 1)]);
            let half = (a + d) * c(0.5);
            (half + (((a - d) * c(0.5)).powi(2) + b * b).sqrt()).sqrt()
        };
        let velocity_std_mps = largest(0..3);
        if tilt_std_rad > cfg.max_tilt_std_rad || !tilt_std_rad.is_finite() {
            return Err(MotionStartError::TiltUncertain(nalgebra::try_convert(tilt_std_rad).unwrap_or(f64::NAN)));
        }
        if velocity_std_mps > cfg.max_velocity_std_mps || !velocity_std_mps.is_finite() {
            return Err(MotionStartError::VelocityUncertain(
                nalgebra::try_convert(velocity_std_mps).unwrap_or(f64::NAN),
            ));
        }
        // World from B₀: gravity −g·z, the smallest rotation (heading the body's).
        let down = -Vector3::z();
        let world_from_body0 = so3::exp(&so3::rotation_between_unit(&est.n, &down));
        Ok(MotionStartSolution {
            imu: ImuState {
                t_ns: self.t0_ns.unwrap_or(0),
                world_from_body: world_from_body0,
                pos_world_m: Vector3::zeros(),
                vel_world_mps: world_from_body0 * est.v0,
                gyro_bias_rps: self.gyro_bias_rps + est.db,
                accel_bias_mps2: Vector3::zeros(),
            },
            tilt_std_rad,
            velocity_std_mps,
            gyro_bias_std_rps: largest(5..8),
            unconstrained_gravity_mps2,
            features: count(&used),
            images: self.n_images,
            rms_px: (cost / c((2 * observations).max(1) as f64)).sqrt() * self.pixel_noise_px,
            iterations,
        })
    }

    /// The bearing of observation `i` of `f` in `B₀` (unit), with the rotation corrected by `db`.
    fn bearing(&self, f: &Feature<T, K>, i: usize, r_bc: &Matrix3<T>, db: &Vector3<T>) -> Vector3<T> {
        let image = &self.images[usize::from(f.image[i])];
        let xy = f.xy[i];
        let r = self.rotation(image, db);
        (r * r_bc * Vector3::new(xy.x, xy.y, T::one())).normalize()
    }

    /// `R_k` with the bias correction `db`.
    fn rotation(&self, image: &Image<T>, db: &Vector3<T>) -> Matrix3<T> {
        image.body0_from_body * so3::exp(&(-image.jac_bias * db)).to_rotation_matrix().into_inner()
    }

    /// The known part of the camera centre of an image: `α_k + R_k p_BC`.
    fn centre_offset(&self, image: &Image<T>, p_bc: &Vector3<T>, db: &Vector3<T>) -> Vector3<T> {
        image.alpha + self.rotation(image, db) * p_bc
    }

    /// A feature's accumulated normal equations of the linear solve: `(AᵀA, AᵀB, BᵀB, Aᵀc, Bᵀc, cᵀc)`.
    fn normal_equations(&self, j: usize, r_bc: &Matrix3<T>, p_bc: &Vector3<T>) -> Normal<T> {
        let f = &self.features[j];
        let mut n = Normal::default();
        for i in 0..f.n {
            let image = &self.images[usize::from(f.image[i])];
            let b = self.bearing(f, i, r_bc, &Vector3::zeros());
            let s = Matrix3::identity() - b * b.transpose();
            let d = self.centre_offset(image, p_bc, &Vector3::zeros());
            let (t, half_t2) = (image.t_s, image.t_s * image.t_s * c(0.5));
            let mut bm = SMatrix::<T, 3, 6>::zeros();
            bm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-s * t));
            bm.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-s * half_t2));
            // With A = [b]×: AᵀA = S, AᵀB = [−tS, −½t²S], Aᵀc = S·d (c = [b]×d), B = [−t[b]×, −½t²[b]×].
            n.ata += s;
            n.atb += bm;
            let bt = SMatrix::<T, 6, 3>::from_fn(|r, col| {
                let w = if r < 3 { -t } else { -half_t2 };
                s[(r % 3, col)] * w
            });
            let ws = [t * t, t * half_t2, half_t2 * half_t2];
            for (r0, c0, w) in [(0, 0, ws[0]), (0, 3, ws[1]), (3, 0, ws[1]), (3, 3, ws[2])] {
                let mut block = n.btb.fixed_view_mut::<3, 3>(r0, c0);
                block += s * w;
            }
            let sd = s * d;
            n.atc += sd;
            n.btc += bt * d;
            n.ctc += d.dot(&sd);
        }
        n
    }

    /// The linear solve over the used features with their weights: `x = (v₀, g₀)` and each feature's cost at it.
    fn linear(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(SVector<T, 6>, [T; F])> {
        let (h, g, parts) = self.reduced(used, weights, r_bc, p_bc)?;
        let l = cholesky_lower(&h)?;
        let x = cholesky_solve(&l, &g);
        let mut costs = [T::zero(); F];
        for j in 0..self.n_features {
            if used[j] {
                let (hj, gj, kj) = &parts[j];
                costs[j] = ((x.transpose() * hj * x)[0] - gj.dot(&x) * c(2.0) + *kj) * weights[j];
            }
        }
        Some((x, costs))
    }

    /// The reduced system `H x = g` of the linear solve and each feature's (unweighted) part of it.
    #[allow(clippy::type_complexity)]
    fn reduced(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(SMatrix<T, 6, 6>, SVector<T, 6>, [(SMatrix<T, 6, 6>, SVector<T, 6>, T); F])> {
        let mut h = SMatrix::<T, 6, 6>::zeros();
        let mut g = SVector::<T, 6>::zeros();
        let mut parts = [(SMatrix::<T, 6, 6>::zeros(), SVector::<T, 6>::zeros(), T::zero()); F];
        for j in 0..self.n_features {
            if !used[j] {
                continue;
            }
            let n = self.normal_equations(j, r_bc, p_bc);
            let inv = n.ata.try_inverse()?;
            let hj = n.btb - n.atb.transpose() * inv * n.atb;
            let gj = n.btc - n.atb.transpose() * inv * n.atc;
            let kj = n.ctc - (n.atc.transpose() * inv * n.atc)[0];
            h += hj * weights[j];
            g += gj * weights[j];
            parts[j] = (hj, gj, kj);
        }
        Some((h, g, parts))
    }

    /// The position of feature `j` at `x = (v₀, g₀)` (the linear solve's elimination).
    fn feature_position(
        &self,
        j: usize,
        x: &SVector<T, 6>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<Vector3<T>> {
        let n = self.normal_equations(j, r_bc, p_bc);
        let f = n.ata.try_inverse()? * (n.atc - n.atb * x);
        f.iter().all(|v| v.is_finite()).then_some(f)
    }

    /// The depth of feature `j` along its first bearing at `x`.
    fn depth(&self, j: usize, x: &SVector<T, 6>, r_bc: &Matrix3<T>, p_bc: &Vector3<T>) -> Option<T> {
        let f = self.feature_position(j, x, r_bc, p_bc)?;
        let feat = &self.features[j];
        let image = &self.images[usize::from(feat.image[0])];
        let (v0, g0) = (x.fixed_rows::<3>(0).into_owned(), x.fixed_rows::<3>(3).into_owned());
        let centre =
            v0 * image.t_s + g0 * (image.t_s * image.t_s * c(0.5)) + self.centre_offset(image, p_bc, &Vector3::zeros());
        Some((f - centre).dot(&self.bearing(feat, 0, r_bc, &Vector3::zeros())))
    }

    /// The linear solve with `|g₀| = g` imposed: minimises the reduced quadratic `xᵀHx − 2gᵀx` with `v₀` free and
    /// `g₀ = g·n` on the sphere, by the secular equation of `n`. Returns `(v₀, n)`.
    fn constrain(
        &self,
        used: &[bool; F],
        weights: &[T; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
    ) -> Option<(Vector3<T>, Vector3<T>)> {
        let (h, g, _) = self.reduced(used, weights, r_bc, p_bc)?;
        let hvv = h.fixed_view::<3, 3>(0, 0).into_owned();
        let hvg = h.fixed_view::<3, 3>(0, 3).into_owned();
        let hgg = h.fixed_view::<3, 3>(3, 3).into_owned();
        let (gv, gg) = (g.fixed_rows::<3>(0).into_owned(), g.fixed_rows::<3>(3).into_owned());
        let hvv_inv = hvv.try_inverse()?;
        // In n: G²·nᵀMn − 2G·mᵀn.
        let m = hgg - hvg.transpose() * hvv_inv * hvg;
        let mv = gg - hvg.transpose() * hvv_inv * gv;
        let big_g = self.gravity_mps2;
        let sym: Matrix3<T> = (m + m.transpose()) * (c::<T>(0.5) * big_g * big_g);
        let eig = nalgebra::SymmetricEigen::new(sym);
        let q: Vector3<T> = eig.eigenvectors.transpose() * mv * big_g;
        let mu: Vector3<T> = eig.eigenvalues;
        let mu_min = mu.min();
        // |n(λ)|² = Σ qᵢ²/(μᵢ − λ)² = 1 for λ < μ_min: bisection.
        let norm2 = |lambda: T| (0..3).map(|i| (q[i] / (mu[i] - lambda)).powi(2)).fold(T::zero(), |a, b| a + b);
        let scale = mu.amax().max(q.amax()).max(T::one());
        let (mut lo, mut hi) = (mu_min - scale * c(1e3), mu_min);
        if norm2(lo) > T::one() {
            return None;
        }
        for _ in 0..200 {
            let mid = (lo + hi) * c(0.5);
            if norm2(mid) > T::one() {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let lambda = lo;
        let n_eig = Vector3::from_fn(|i, _| q[i] / (mu[i] - lambda));
        let n: Vector3<T> = (eig.eigenvectors * n_eig).try_normalize(T::default_epsilon())?;
        let v0 = hvv_inv * (gv - hvg * (n * big_g));
        (v0.iter().chain(n.iter()).all(|v| v.is_finite())).then_some((v0, n))
    }

    /// The reprojection cost (in σ², summed) of the used features at `est`, and with `step` the Gauss–Newton
    /// system reduced to the 8 parameters (features eliminated). False if a feature is behind a camera.
    #[allow(clippy::too_many_arguments)]
    fn reprojection(
        &self,
        used: &[bool; F],
        est: &Estimate<T>,
        features: &[Vector3<T>; F],
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
        mut step: Option<(&mut Step<T, F>, T)>,
    ) -> (T, bool) {
        let mut cost = T::zero();
        let mut ok = true;
        for j in 0..self.n_features {
            if !used[j] {
                continue;
            }
            match step.as_mut() {
                None => {
                    let (e, front) = self.feature_cost(j, est, &features[j], r_bc, p_bc, sigma_n);
                    cost += e;
                    ok &= front;
                }
                Some((step, lambda)) => {
                    let (e, front) = self.feature_system(j, est, &features[j], r_bc, p_bc, sigma_n, step, *lambda);
                    cost += e;
                    ok &= front;
                }
            }
        }
        if !ok {
            cost = T::max_value().unwrap_or(cost);
        }
        (cost, ok)
    }

    /// One observation's residual (in σ) and its Jacobians in `(f, θ)`: `None` behind the camera.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn residual(
        &self,
        f: &Feature<T, K>,
        i: usize,
        est: &Estimate<T>,
        point: &Vector3<T>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
    ) -> Option<(Vector2<T>, Matrix2x3<T>, SMatrix<T, 2, 8>)> {
        let image = &self.images[usize::from(f.image[i])];
        let (t, half_t2) = (image.t_s, image.t_s * image.t_s * c(0.5));
        let r_k = self.rotation(image, &est.db);
        let g0 = est.n * self.gravity_mps2;
        let p_k = est.v0 * t + g0 * half_t2 + image.alpha + image.jac_alpha * est.db;
        let q = r_k.transpose() * (point - p_k);
        let p_c = r_bc.transpose() * (q - p_bc);
        if p_c.z <= c(1e-3) {
            return None;
        }
        let z_inv = T::one() / p_c.z;
        let pred = Vector2::new(p_c.x * z_inv, p_c.y * z_inv);
        let d_pi = Matrix2x3::new(z_inv, T::zero(), -p_c.x * z_inv * z_inv, T::zero(), z_inv, -p_c.y * z_inv * z_inv);
        let inv_sigma = T::one() / sigma_n;
        let r = (f.xy[i] - pred) * inv_sigma;
        // r = (x̄ − π(p_C))/σ: dr = −dπ·R_BCᵀ·dq/σ.
        let d_q = -d_pi * r_bc.transpose() * inv_sigma;
        let r_kt = r_k.transpose();
        let j_f = d_q * r_kt;
        let mut j_theta = SMatrix::<T, 2, 8>::zeros();
        j_theta.fixed_view_mut::<2, 3>(0, 0).copy_from(&(j_f * (-t)));
        let basis = tangent_basis(&est.n);
        j_theta.fixed_view_mut::<2, 2>(0, 3).copy_from(&(j_f * basis * (-half_t2 * self.gravity_mps2)));
        j_theta
            .fixed_view_mut::<2, 3>(0, 5)
            .copy_from(&(d_q * (-so3::hat(&q) * image.jac_bias) - j_f * image.jac_alpha));
        Some((r, j_f, j_theta))
    }

    /// A feature's cost (σ², summed over its observations) and whether it is in front of every camera.
    fn feature_cost(
        &self,
        j: usize,
        est: &Estimate<T>,
        point: &Vector3<T>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
    ) -> (T, bool) {
        let f = &self.features[j];
        let mut cost = T::zero();
        for i in 0..f.n {
            match self.residual(f, i, est, point, r_bc, p_bc, sigma_n) {
                Some((r, _, _)) => cost += r.norm_squared(),
                None => return (cost, false),
            }
        }
        (cost, true)
    }

    /// [`feature_cost`](Self::feature_cost) and the feature's part of the reduced Gauss–Newton system, added to `step`.
    #[allow(clippy::too_many_arguments)]
    fn feature_system(
        &self,
        j: usize,
        est: &Estimate<T>,
        point: &Vector3<T>,
        r_bc: &Matrix3<T>,
        p_bc: &Vector3<T>,
        sigma_n: T,
        step: &mut Step<T, F>,
        lambda: T,
    ) -> (T, bool) {
        let f = &self.features[j];
        let (mut aff, mut aft, mut att) =
            (Matrix3::<T>::zeros(), SMatrix::<T, 3, 8>::zeros(), SMatrix::<T, 8, 8>::zeros());
        let (mut bf, mut bt) = (Vector3::<T>::zeros(), SVector::<T, 8>::zeros());
        let mut cost = T::zero();
        for i in 0..f.n {
            let Some((r, jf, jt)) = self.residual(f, i, est, point, r_bc, p_bc, sigma_n) else {
                return (cost, false);
            };
            cost += r.norm_squared();
            aff += jf.transpose() * jf;
            aft += jf.transpose() * jt;
            att += jt.transpose() * jt;
            bf -= jf.transpose() * r;
            bt -= jt.transpose() * r;
        }
        // The step's damping, and a tiny one that keeps a feature with little parallax invertible.
        let damping =
            Matrix3::from_diagonal(&aff.diagonal()) * lambda + Matrix3::identity() * c::<T>(1e-9) * aff.trace();
        let Some(inv) = (aff + damping).try_inverse() else {
            return (cost, false);
        };
        step.h += att - aft.transpose() * inv * aft;
        step.g += bt - aft.transpose() * inv * bf;
        step.back[j] = (inv, aft, bf, *point);
        (cost, true)
    }
}

/// The IMU state and bias Jacobian after one step from `e` to `sample` (gravity left out).
fn step<T: Real>(e: &Entry<T>, sample: &ImuSample<T>) -> Entry<T> {
    let state = propagate_mean(&e.state, &e.sample, sample, &Vector3::zeros());
    let dt: T = duration_s(e.sample.t_ns, sample.t_ns);
    let w = ((e.sample.gyr_body_rps + sample.gyr_body_rps) * c::<T>(0.5) - e.state.gyro_bias_rps) * dt;
    // J_{k+1} = Exp(ω Δt)ᵀ J_k + J_r(ω Δt) Δt.
    let dr = so3::exp(&w).to_rotation_matrix().into_inner();
    let jac_bias = dr.transpose() * e.jac_bias + so3::right_jacobian(&w) * dt;
    // R(b + δb)·a ≈ R·a + R·[a]×·J·δb, integrated as the mean (trapezoid: the same as the mean's).
    let r_a = e.state.world_from_body.to_rotation_matrix().into_inner();
    let r_b = state.world_from_body.to_rotation_matrix().into_inner();
    let acc = |r: &Matrix3<T>, s: &ImuSample<T>, j: &Matrix3<T>| r * so3::hat(&s.acc_body_mps2) * j;
    let d_acc = (acc(&r_a, &e.sample, &e.jac_bias) + acc(&r_b, sample, &jac_bias)) * c::<T>(0.5);
    let jac_vel = e.jac_vel + d_acc * dt;
    let jac_pos = e.jac_pos + e.jac_vel * dt + d_acc * (dt * dt * c::<T>(0.5));
    Entry { sample: *sample, state, jac_bias, jac_vel, jac_pos }
}

fn concat<T: Real>(a: &Vector3<T>, b: &Vector3<T>) -> SVector<T, 6> {
    SVector::<T, 6>::from_fn(|i, _| if i < 3 { a[i] } else { b[i - 3] })
}

/// Two unit vectors orthogonal to the unit `n` and to each other.
fn tangent_basis<T: Real>(n: &Vector3<T>) -> SMatrix<T, 3, 2> {
    let axis = if n.x.abs() < c(0.6) { Vector3::x() } else { Vector3::y() };
    let b1 = n.cross(&axis).normalize();
    let b2 = n.cross(&b1);
    SMatrix::<T, 3, 2>::from_columns(&[b1, b2])
}

fn median<T: Real>(values: &mut [T]) -> T {
    if values.is_empty() {
        return T::zero();
    }
    values.sort_unstable_by(|a, b| a.partial_cmp(b).unwrap_or(core::cmp::Ordering::Equal));
    values[values.len() / 2]
}

#[derive(Debug, Clone, Copy)]
struct Normal<T: Real> {
    ata: Matrix3<T>,
    atb: SMatrix<T, 3, 6>,
    btb: SMatrix<T, 6, 6>,
    atc: Vector3<T>,
    btc: SVector<T, 6>,
    ctc: T,
}

impl<T: Real> Default for Normal<T> {
    fn default() -> Self {
        Normal {
            ata: Matrix3::zeros(),
            atb: SMatrix::zeros(),
            btb: SMatrix::zeros(),
            atc: Vector3::zeros(),
            btc: SVector::zeros(),
            ctc: T::zero(),
        }
    }
}

/// The refined parameters: `v₀`, the gravity direction `n`, the gyro-bias correction.
#[derive(Debug, Clone, Copy)]
struct Estimate<T: Real> {
    v0: Vector3<T>,
    n: Vector3<T>,
    db: Vector3<T>,
}

impl<T: Real> Estimate<T> {
    fn apply(&mut self, dx: &SVector<T, 8>) {
        self.v0 += dx.fixed_rows::<3>(0);
        let basis = tangent_basis(&self.n);
        self.n = (self.n + basis * dx.fixed_rows::<2>(3)).normalize();
        self.db += dx.fixed_rows::<3>(5);
    }
}

/// What a feature needs for its back-substitution: `(A_ff)⁻¹`, `A_fθ`, `b_f` and its position.
type Back<T> = (Matrix3<T>, SMatrix<T, 3, 8>, Vector3<T>, Vector3<T>);

/// The reduced Gauss–Newton system and what each feature needs for its back-substitution.
struct Step<T: Real, const F: usize> {
    h: SMatrix<T, 8, 8>,
    g: SVector<T, 8>,
    back: [Back<T>; F],
}

impl<T: Real, const F: usize> Default for Step<T, F> {
    fn default() -> Self {
        Step {
            h: SMatrix::zeros(),
            g: SVector::zeros(),
            back: [(Matrix3::zeros(), SMatrix::zeros(), Vector3::zeros(), Vector3::zeros()); F],
        }
    }
}

impl<T: Real, const F: usize> Step<T, F> {
    /// Feature `j` after the step `dx` of the parameters: `f + (A_ff)⁻¹(b_f − A_fθ dx)`.
    fn back_substitute(&self, j: usize, dx: &SVector<T, 8>) -> Vector3<T> {
        let (inv, aft, bf, point) = &self.back[j];
        point + inv * (bf - aft * dx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn vector(rng: &mut rand_chacha::ChaCha8Rng, scale: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| rng.random_range(-scale..scale))
    }

    /// The reprojection Jacobians in the feature and in (v₀, gravity direction, δb) against central differences
    /// of the residual, at random images and states (fixed seed).
    #[test]
    fn residual_jacobians_match_finite_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let camera = PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
        let imu_from_cam = Isometry3::new(vector(&mut rng, 0.1), vector(&mut rng, 1.5));
        let config = MotionStartConfig::default();
        let mut start =
            MotionStart::<f64, 4, 8>::new(config, camera, imu_from_cam, 0.0, 9.81, 1.0, Vector3::zeros()).unwrap();
        let (r_bc, p_bc) = (imu_from_cam.rotation.to_rotation_matrix().into_inner(), imu_from_cam.translation.vector);
        for trial in 0..20 {
            let image = Image {
                t_s: rng.random_range(0.05..1.0),
                body0_from_body: so3::exp(&vector(&mut rng, 0.5)).to_rotation_matrix().into_inner(),
                alpha: vector(&mut rng, 0.3),
                jac_bias: Matrix3::from_fn(|_, _| rng.random_range(-0.5..0.5)),
                jac_alpha: Matrix3::from_fn(|_, _| rng.random_range(-0.2..0.2)),
            };
            start.images[0] = image;
            start.n_images = 1;
            let est = Estimate {
                v0: vector(&mut rng, 1.0),
                n: vector(&mut rng, 1.0).normalize(),
                db: vector(&mut rng, 0.01),
            };
            // A point in front of the camera, and its (noisy) observation.
            let p_cam =
                Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(2.0..6.0));
            let r_k = start.rotation(&image, &est.db);
            let p_k = est.v0 * image.t_s
                + est.n * 9.81 * image.t_s * image.t_s * 0.5
                + image.alpha
                + image.jac_alpha * est.db;
            let point = r_k * (r_bc * p_cam + p_bc) + p_k;
            let mut feature = Feature { id: 1, n: 1, image: [0; 8], xy: [Vector2::zeros(); 8] };
            feature.xy[0] = Vector2::new(p_cam.x / p_cam.z + 0.01, p_cam.y / p_cam.z - 0.02);
            let sigma = 1.0 / 458.0;
            let (_, j_f, j_theta) = start.residual(&feature, 0, &est, &point, &r_bc, &p_bc, sigma).unwrap();
            let h = 1e-6;
            for i in 0..3 {
                let mut d = Vector3::zeros();
                d[i] = h;
                let plus = start.residual(&feature, 0, &est, &(point + d), &r_bc, &p_bc, sigma).unwrap().0;
                let minus = start.residual(&feature, 0, &est, &(point - d), &r_bc, &p_bc, sigma).unwrap().0;
                let numeric = (plus - minus) / (2.0 * h);
                let err = (numeric - j_f.column(i)).norm() / j_f.column(i).norm().max(1.0);
                assert!(err < 1e-5, "trial {trial}: d/df{i} {numeric} against {}", j_f.column(i));
            }
            for i in 0..8 {
                let mut d = SVector::<f64, 8>::zeros();
                d[i] = h;
                let (mut plus_est, mut minus_est) = (est, est);
                plus_est.apply(&d);
                minus_est.apply(&(-d));
                let plus = start.residual(&feature, 0, &plus_est, &point, &r_bc, &p_bc, sigma).unwrap().0;
                let minus = start.residual(&feature, 0, &minus_est, &point, &r_bc, &p_bc, sigma).unwrap().0;
                let numeric = (plus - minus) / (2.0 * h);
                let err = (numeric - j_theta.column(i)).norm() / j_theta.column(i).norm().max(1.0);
                // δb enters through Exp(−J δb): first order at δb ≠ 0 (the right Jacobian of J·δb left out).
                let tol = if i >= 5 { 2e-2 } else { 1e-5 };
                assert!(err < tol, "trial {trial}: d/dθ{i} {numeric} against {}", j_theta.column(i));
            }
        }
    }
}
