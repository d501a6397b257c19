//! The MSCKF's state: its mean ([`Estimate`]: IMU state, camera–IMU calibration, clones, landmarks) with the one
//! box-plus and
//! box-minus of the error-state layout, and the filter state ([`FilterState`]: mean, covariance, the last IMU
//! sample and the first estimates) that a caller can read and restore exactly.

use nalgebra::{Isometry3, Matrix3, SMatrix, SymmetricEigen, UnitQuaternion, Vector3};

use super::imu_shape::ImuShape;
use super::layout::{Layout, ACCEL_BIAS, GYRO_BIAS, IMU, IMU_DIM, POS, THETA, VEL};
use super::propagation::{correct, FirstEstimate, ImuState};
use crate::camera::PinholeRadTan;
use crate::imu::ImuSample;
use crate::lie::so3;
use crate::Real;

/// A cloned IMU pose.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ClonedPose<T: Real> {
    /// Identifier given at augmentation (e.g. the frame index).
    pub id: u64,
    /// IMU-clock time of the clone (`t_cam + t_d`), ns.
    pub t_ns: i64,
    /// The IMU pose then (the current estimate).
    pub world_from_body: Isometry3<T>,
    /// The pose when it was cloned (its first estimate, for first-estimate Jacobians).
    pub first_estimate: Isometry3<T>,
    /// The velocity then (world frame; the current estimate when the clones hold their velocities,
    /// [`Layout::clone_vel`], else the value at cloning), m/s. The rolling shutter moves the pose with it across
    /// the readout. (Serialized clones without it read as zero.)
    #[cfg_attr(feature = "serde", serde(default = "Vector3::zeros"))]
    pub vel_world_mps: Vector3<T>,
    /// The estimated body rate `ω̂` then (Eq. (6.8)), rad/s: the rotation across the readout. (Serialized clones
    /// without it read as zero.)
    #[cfg_attr(feature = "serde", serde(default = "Vector3::zeros"))]
    pub rate_body_rps: Vector3<T>,
}

/// A feature kept in the state (module [`landmark`](super::landmark)): its world position.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Landmark<T: Real> {
    /// The feature id of its track.
    pub feature_id: u64,
    /// The world position (the current estimate), m.
    pub pos_world_m: Vector3<T>,
    /// The point its initialisation was linearised at (the track's triangulation): its first estimate, for
    /// first-estimate Jacobians, m. (Not the initialised mean: at that point the Jacobians of the later pixels
    /// and the initialisation's cross-covariance disagree on the yaw direction, and on OpenVINS's udel_gore
    /// files the yaw NEES rose to 16.)
    pub first_estimate_m: Vector3<T>,
    /// Images in a row whose pixel of it the χ² gate refused (the estimator's policy marginalises it after
    /// [`VioConfig::landmark_refusals`](crate::msckf::vio::VioConfig::landmark_refusals) of them). Serialized
    /// landmarks without it read as 0.
    #[cfg_attr(feature = "serde", serde(default))]
    pub refusals: u32,
    /// The anchored inverse-depth parameters when the landmark is held in that form
    /// ([`LandmarkParametrization::AnchoredInverseDepth`](super::landmark::LandmarkParametrization)); `None`:
    /// global XYZ, the error state is `δp_f`. Serialized landmarks without it are global XYZ.
    #[cfg_attr(feature = "serde", serde(default = "no_anchor"))]
    pub anchor: Option<Anchor<T>>,
}

/// An anchored inverse-depth landmark's parameters (module [`landmark`](super::landmark)): the point in the
/// camera of the anchor clone is `(α, β, 1)/ρ`; its error state is `(δα, δβ, δρ)`. The landmark's
/// `pos_world_m` is kept equal to the world point these give through the anchor clone and the extrinsics.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Anchor<T: Real> {
    /// The id of the anchor clone (a clone in the window).
    pub clone_id: u64,
    /// `(α, β, ρ)`: the normalised image coordinates in the anchor camera and the inverse depth, 1/m.
    pub inv_depth: Vector3<T>,
}

#[cfg(feature = "serde")]
fn no_anchor<T: Real>() -> Option<Anchor<T>> {
    None
}

#[cfg(feature = "serde")]
fn zero<T: Real>() -> T {
    T::zero()
}

#[cfg(feature = "serde")]
fn no_landmarks<T: Real, const L: usize>() -> [Option<Landmark<T>>; L] {
    [None; L]
}

/// The mean of the MSCKF's state: everything the error state perturbs.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: serde::Serialize", deserialize = "T: serde::Deserialize<'de>"))
)]
pub struct Estimate<T: Real, const N: usize, const L: usize = 0> {
    /// The IMU state.
    pub imu: ImuState<T>,
    /// The camera's pose in the IMU frame, `p_imu = imu_from_cam · p_cam`.
    pub imu_from_cam: Isometry3<T>,
    /// The time offset, s: `t_imu = t_cam + time_offset_s`.
    pub time_offset_s: T,
    /// The rolling shutter's readout time `t_r`, s ([`RollingShutter`](super::settings::RollingShutter); 0 for
    /// a global shutter). (Serialized states without it read as 0.)
    #[cfg_attr(feature = "serde", serde(default = "zero"))]
    pub readout_time_s: T,
    /// The camera model when the intrinsics or the distortion are estimated (the blocks not estimated keep their
    /// given values in it); `None` when neither is, the filter then projects through the camera it was given.
    /// (Serialized states without it read as `None`.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub intrinsics: Option<PinholeRadTan<T>>,
    /// The IMU's shape matrices when they are estimated or given (module [`imu_shape`](super::imu_shape));
    /// `None`: the ideal IMU. (Serialized states without it read as `None`.)
    #[cfg_attr(feature = "serde", serde(default))]
    pub imu_shape: Option<ImuShape<T>>,
    /// The clones, oldest first; the first `n` are `Some`.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array"))]
    pub clones: [Option<ClonedPose<T>>; N],
    /// The landmarks, in the order of their blocks; the first `n_landmarks` are `Some`. (Serialized states
    /// without them read as none.)
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array", default = "no_landmarks"))]
    pub landmarks: [Option<Landmark<T>>; L],
}

fn v3<T: Real>(dx: &[T], at: usize) -> Vector3<T> {
    Vector3::new(dx[at], dx[at + 1], dx[at + 2])
}

fn rotate<T: Real>(q: &UnitQuaternion<T>, dtheta: &Vector3<T>) -> UnitQuaternion<T> {
    UnitQuaternion::new_normalize((so3::exp(dtheta) * q).into_inner())
}

impl<T: Real, const N: usize, const L: usize> Estimate<T, N, L> {
    /// Box-plus, `x ← x ⊞ δx` (Shelley 2014 Eq. (6.97)): rotations `R ← Exp(δθ)·R` (world-frame error, crate
    /// conventions), the rest additive; `dx` in the layout's order, for the first `n_clones` clones and the
    /// landmarks present.
    pub fn plus(&mut self, layout: &Layout, n_clones: usize, dx: &[T]) {
        correct(&mut self.imu, &SMatrix::<T, IMU_DIM, 1>::from_column_slice(&dx[IMU]));
        if let Some(r) = &layout.extrinsic_rotation {
            self.imu_from_cam.rotation = rotate(&self.imu_from_cam.rotation, &v3(dx, r.start));
        }
        if let Some(r) = &layout.extrinsic_translation {
            self.imu_from_cam.translation.vector += v3(dx, r.start);
        }
        if let Some(i) = layout.time_offset {
            self.time_offset_s += dx[i];
        }
        if let Some(i) = layout.readout_time {
            self.readout_time_s += dx[i];
        }
        if let Some(cam) = self.intrinsics.as_mut() {
            if let Some(r) = &layout.intrinsics {
                cam.fx += dx[r.start];
                cam.fy += dx[r.start + 1];
                cam.cx += dx[r.start + 2];
                cam.cy += dx[r.start + 3];
            }
            if let Some(r) = &layout.distortion {
                for (k, d) in cam.distortion.iter_mut().enumerate() {
                    *d += dx[r.start + k];
                }
            }
        }
        if let (Some(shape), Some(r)) = (self.imu_shape.as_mut(), &layout.imu_shape) {
            shape.add(&dx[r.clone()]);
        }
        for (k, clone) in self.clones.iter_mut().take(n_clones).enumerate() {
            if let Some(cl) = clone.as_mut() {
                cl.world_from_body.rotation =
                    rotate(&cl.world_from_body.rotation, &v3(dx, layout.clone_theta(k).start));
                cl.world_from_body.translation.vector += v3(dx, layout.clone_pos(k).start);
                if let Some(r) = layout.clone_vel(k) {
                    cl.vel_world_mps += v3(dx, r.start);
                }
            }
        }
        let clones = &self.clones;
        let imu_from_cam = &self.imu_from_cam;
        for (j, lm) in self.landmarks.iter_mut().map_while(Option::as_mut).enumerate() {
            let d = v3(dx, layout.landmark_range(n_clones, j).start);
            match lm.anchor.as_mut() {
                None => lm.pos_world_m += d,
                Some(a) => {
                    a.inv_depth += d;
                    let pose = clones.iter().flatten().find(|c| c.id == a.clone_id).map(|c| c.world_from_body);
                    if let Some(p) = pose.and_then(|p| super::landmark::anchored_point(&p, imu_from_cam, &a.inv_depth))
                    {
                        lm.pos_world_m = p;
                    }
                }
            }
        }
    }

    /// Box-minus, `out = self ⊟ other` (the inverse of [`Estimate::plus`]: `δθ = Log(R·R_otherᵀ)`), in the
    /// layout's order for the first `n_clones` clones; entries of disabled blocks are left as they are.
    pub fn minus(&self, other: &Self, layout: &Layout, n_clones: usize, out: &mut [T]) {
        let rot = |a: &UnitQuaternion<T>, b: &UnitQuaternion<T>| so3::log(&(a * b.inverse()));
        let mut put = |at: usize, v: Vector3<T>| out[at..at + 3].copy_from_slice(v.as_slice());
        let (a, b) = (&self.imu, &other.imu);
        put(THETA.start, rot(&a.world_from_body, &b.world_from_body));
        put(POS.start, a.pos_world_m - b.pos_world_m);
        put(VEL.start, a.vel_world_mps - b.vel_world_mps);
        put(GYRO_BIAS.start, a.gyro_bias_rps - b.gyro_bias_rps);
        put(ACCEL_BIAS.start, a.accel_bias_mps2 - b.accel_bias_mps2);
        if let Some(r) = &layout.extrinsic_rotation {
            put(r.start, rot(&self.imu_from_cam.rotation, &other.imu_from_cam.rotation));
        }
        if let Some(r) = &layout.extrinsic_translation {
            put(r.start, self.imu_from_cam.translation.vector - other.imu_from_cam.translation.vector);
        }
        for k in 0..n_clones {
            if let (Some(now), Some(then)) = (self.clones[k], other.clones[k]) {
                put(layout.clone_theta(k).start, rot(&now.world_from_body.rotation, &then.world_from_body.rotation));
                put(
                    layout.clone_pos(k).start,
                    now.world_from_body.translation.vector - then.world_from_body.translation.vector,
                );
                if let Some(r) = layout.clone_vel(k) {
                    put(r.start, now.vel_world_mps - then.vel_world_mps);
                }
            }
        }
        for (j, (now, then)) in self.landmarks.iter().map_while(Option::as_ref).zip(other.landmarks.iter()).enumerate()
        {
            if let Some(then) = then {
                let d = match (now.anchor, then.anchor) {
                    (Some(a), Some(b)) => a.inv_depth - b.inv_depth,
                    _ => now.pos_world_m - then.pos_world_m,
                };
                put(layout.landmark_range(n_clones, j).start, d);
            }
        }
        if let Some(i) = layout.time_offset {
            out[i] = self.time_offset_s - other.time_offset_s;
        }
        if let Some(i) = layout.readout_time {
            out[i] = self.readout_time_s - other.readout_time_s;
        }
        if let (Some(a), Some(b), Some(r)) = (&self.imu_shape, &other.imu_shape, &layout.imu_shape) {
            for (k, (x, y)) in a.params().iter().zip(b.params().iter()).enumerate() {
                out[r.start + k] = *x - *y;
            }
        }
        if let (Some(a), Some(b)) = (&self.intrinsics, &other.intrinsics) {
            let (pa, pb) = (a.params(), b.params());
            for (r, offset) in [(&layout.intrinsics, 0), (&layout.distortion, 4)] {
                if let Some(r) = r {
                    for k in 0..r.len() {
                        out[r.start + k] = pa[offset + k] - pb[offset + k];
                    }
                }
            }
        }
    }
}

impl<T: Real, const N: usize, const D: usize, const L: usize> FilterState<T, N, D, L> {
    /// Checks what the filter relies on, for a state that comes from outside (e.g. deserialized): at most `N`
    /// clones, the first `n_clones` present and the rest absent, the same for the `L` landmarks, a finite mean with unit quaternions, a finite
    /// symmetric covariance with a non-negative diagonal in its used block (`dim` entries, given by the layout) and
    /// zeros outside it. Returns what is wrong.
    pub fn check(&self, dim_of: impl Fn(usize) -> usize) -> Result<(), &'static str> {
        if self.n_clones > N {
            return Err("more clones than the capacity N");
        }
        let clones = &self.mean.clones;
        if clones[..self.n_clones].iter().any(Option::is_none) || clones[self.n_clones..].iter().any(Option::is_some) {
            return Err("the clones present do not match n_clones");
        }
        let landmarks = &self.mean.landmarks;
        if self.n_landmarks > L
            || landmarks[..self.n_landmarks].iter().any(Option::is_none)
            || landmarks[self.n_landmarks..].iter().any(Option::is_some)
        {
            return Err("the landmarks present do not match n_landmarks");
        }
        let ids = |j: usize| landmarks[j].map_or(0, |l| l.feature_id);
        if (0..self.n_landmarks).any(|j| (0..j).any(|k| ids(k) == ids(j))) {
            return Err("two landmarks have the same feature id");
        }
        let finite3 = |v: &Vector3<T>| v.iter().all(|x| x.is_finite());
        let unit = |q: &UnitQuaternion<T>| {
            let n = q.coords.norm();
            n.is_finite() && (n - T::one()).abs() < crate::c(1e-3)
        };
        let pose_ok = |p: &Isometry3<T>| unit(&p.rotation) && finite3(&p.translation.vector);
        let imu = &self.mean.imu;
        let imu_ok = unit(&imu.world_from_body)
            && [imu.pos_world_m, imu.vel_world_mps, imu.gyro_bias_rps, imu.accel_bias_mps2].iter().all(finite3);
        let clones_ok = clones.iter().flatten().all(|c| {
            pose_ok(&c.world_from_body)
                && pose_ok(&c.first_estimate)
                && finite3(&c.vel_world_mps)
                && finite3(&c.rate_body_rps)
        }) && landmarks.iter().flatten().all(|l| {
            finite3(&l.pos_world_m)
                && finite3(&l.first_estimate_m)
                && l.anchor.is_none_or(|a| {
                    finite3(&a.inv_depth)
                        && a.inv_depth.z > T::zero()
                        && clones[..self.n_clones].iter().flatten().any(|c| c.id == a.clone_id)
                })
        });
        let fej_ok =
            unit(&self.fej.world_from_body) && finite3(&self.fej.pos_world_m) && finite3(&self.fej.vel_world_mps);
        if !(imu_ok
            && clones_ok
            && fej_ok
            && pose_ok(&self.mean.imu_from_cam)
            && self.mean.time_offset_s.is_finite()
            && self.mean.readout_time_s.is_finite())
        {
            return Err("the mean is not finite or a quaternion is not of unit norm");
        }
        if self.mean.intrinsics.is_some_and(|c| c.validate().is_err()) {
            return Err("the camera model is not valid (a focal length not positive or a parameter not finite)");
        }
        if self.mean.imu_shape.is_some_and(|m| m.inverses().is_none()) {
            return Err("the IMU shape is not finite or T_g or T_a is not well conditioned");
        }
        if self.last_sample.is_some_and(|s| !s.is_finite()) {
            return Err("the last IMU sample is not finite");
        }
        let g = &self.translation_gauge;
        let gauge_ok = g.iter().all(|v| v.is_finite())
            && *g == g.transpose()
            && (0..3).all(|i| g[(i, i)] >= T::zero())
            && SymmetricEigen::new(*g).eigenvalues.iter().all(|v| *v >= -crate::c::<T>(1e-9) * (g.trace() + T::one()));
        if !gauge_ok {
            return Err("the translation gauge is not finite, symmetric and positive semi-definite");
        }
        let dim = dim_of(self.n_clones) + super::layout::LANDMARK_DIM * self.n_landmarks;
        if dim > D {
            return Err("the state's dimension exceeds the capacity D");
        }
        for i in 0..D {
            for j in 0..=i {
                let (a, b) = (self.cov[(i, j)], self.cov[(j, i)]);
                let used = i < dim && j < dim;
                if !(a.is_finite() && a == b) || (!used && a != T::zero()) || (i == j && a < T::zero()) {
                    return Err("the covariance is not finite, symmetric and zero outside its used block");
                }
            }
        }
        Ok(())
    }
}

/// Everything the MSCKF carries from one call to the next (its workspaces aside): read it with
/// [`Msckf::state`](super::filter::Msckf::state) and restore it exactly with
/// [`Msckf::set_state`](super::filter::Msckf::set_state).
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: serde::Serialize", deserialize = "T: serde::Deserialize<'de>"))
)]
pub struct FilterState<T: Real, const N: usize, const D: usize, const L: usize = 0> {
    /// The mean.
    pub mean: Estimate<T, N, L>,
    /// Clones in the window.
    pub n_clones: usize,
    /// Landmarks in the state (states saved before landmarks existed read as 0).
    #[cfg_attr(feature = "serde", serde(default))]
    pub n_landmarks: usize,
    /// The last IMU sample propagated through (`None` before the first).
    pub last_sample: Option<ImuSample<T>>,
    /// The propagated IMU values at the current time before any update (first-estimate Jacobians).
    pub fej: FirstEstimate<T>,
    /// The working error-state covariance `P_r`; its leading `dim × dim` block is used, the rest is zero. The
    /// filter's covariance is `P_r + N·Σ_t·Nᵀ` (`Σ_t` the next field; [`Msckf::covariance`] returns it).
    ///
    /// [`Msckf::covariance`]: super::filter::Msckf::covariance
    pub cov: SMatrix<T, D, D>,
    /// `Σ_t`, the variance of the unobservable global translation moved out of `cov` (module `gauge`): added to
    /// every pair of position blocks (the IMU's and the clones'), m².
    #[cfg_attr(feature = "serde", serde(default = "nalgebra::Matrix3::zeros"))]
    pub translation_gauge: Matrix3<T>,
}
