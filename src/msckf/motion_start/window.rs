//! The window: the IMU integrated from `t₀` (gravity left out) with the bias Jacobians, the images' poses, the
//! features' undistorted points, and the solve (the module documentation's two steps, [`super::linear`] and
//! [`super::refine`]).

use nalgebra::{Isometry3, Matrix3, SMatrix, UnitQuaternion, Vector2, Vector3};

use super::linear::{concat, median};
use super::refine::{Estimate, Step};
use super::{Entry, Feature, Image, MotionStartConfig, MotionStartError, MotionStartSolution, Window, RING};
use crate::camera::PinholeRadTan;
use crate::imu::{duration_s, ImuSample};
use crate::lie::so3;
use crate::linalg::{cholesky_lower, cholesky_solve};
use crate::msckf::propagation::{propagate_mean, ImuState};
use crate::{c, ConfigError, Real};

impl<T: Real, const F: usize, const K: usize> Window<T, F, K> {
    /// An empty window (see [`MotionStart::new`](super::MotionStart::new)) for a camera (`camera`, `imu_from_cam`, time offset `t_imu = t_cam + t_d`), gravity's norm,
    /// the pixel noise and the gyro bias to start from.
    pub(super) fn new(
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
        Ok(Window {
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

    /// Integrates one IMU sample (after the previous one, finite).
    pub(super) fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), MotionStartError> {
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
    pub(super) fn add_frame(
        &mut self,
        t_cam_ns: i64,
        observations: impl Iterator<Item = (u64, Vector2<T>)>,
    ) -> Result<(), MotionStartError> {
        let offset_ns = crate::imu::ns_from_s(nalgebra::try_convert::<T, f64>(self.time_offset_s).unwrap_or(0.0));
        let t_img_ns = t_cam_ns.saturating_add(offset_ns.unwrap_or(0));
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
        for (id, uv) in observations {
            self.add_observation(index, id, &uv);
        }
        Ok(())
    }

    fn add_observation(&mut self, image: usize, feature_id: u64, uv_px: &Vector2<T>) {
        let Some(xy) = self.camera.undistort(uv_px) else {
            self.dropped += 1;
            return;
        };
        let slot = match self.features[..self.n_features].iter().position(|f| f.id == feature_id) {
            Some(i) => i,
            None if self.n_features < F => {
                self.features[self.n_features].id = feature_id;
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

    /// Solves the window (module documentation).
    pub(super) fn solve(&self) -> Result<MotionStartSolution<T>, MotionStartError> {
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
            if used[j] && !self.feature_system(j, &est, &features[j], &r_bc, &p_bc, sigma_n, None).1 {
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
                    let (e, _) = self.feature_system(j, &est, &features[j], &r_bc, &p_bc, sigma_n, None);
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
