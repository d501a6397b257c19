//! The MSCKF filter: state, clone window, augmentation, update and marginalisation (Shelley 2014 Secs. 6.2–6.6),
//! with fixed-capacity storage: at most `N` clones and an error state of at most `D` entries (`D ≥ 22 + 6N`), all
//! inline (no heap). Matrix products run on views of that storage with `gemm`, so nothing allocates.
//!
//! Error-state layout (0-based): `δθ 0..3, δp 3..6, δv 6..9, δb_g 9..12, δb_a 12..15`, then the optional
//! calibration blocks in this order when enabled: extrinsic rotation `δφ` (3) and translation `δp_bc` (3), time
//! offset `δt_d` (1); then the clones, `(δθ_i, δp_i)` each (6). A disabled block has no entries, so adding a block
//! is a configuration change ([`Layout`]).
//!
//! The time offset enters as in Li and Mourikis (2014): a clone is taken at `t_cam + t_d`, and its Jacobian with
//! respect to `t_d` is `(ω_world, v_world)` at that instant; the measurement then depends on `t_d` only through the
//! clones' correlations.

use core::fmt;

use nalgebra::{Dyn, Isometry3, SMatrix, Translation3, UnitQuaternion, Vector2, Vector3};

use super::chi2::{chi2_95, chi2_999};
use super::measurement::{nullspace_project, pixel_jacobians_first_estimate, triangulate, TriangulationConfig};
use super::propagation::{
    process_noise, propagate_mean, transition, FirstEstimate, ImuNoiseDensities, ImuReading, ImuState,
};
use crate::camera::PinholeRadTan;
use crate::lie::so3;
use crate::linalg::cholesky_in_place;
use crate::{c, Real};

/// Where each block of the error state starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Extrinsic rotation `δφ` (3), when estimated.
    pub extrinsic_rotation: Option<usize>,
    /// Extrinsic translation (3), when estimated.
    pub extrinsic_translation: Option<usize>,
    /// Time offset (1), when estimated.
    pub time_offset: Option<usize>,
    /// First entry of the clones.
    pub clones: usize,
}

impl Layout {
    /// The layout for the enabled blocks.
    pub fn new(estimate_extrinsics: bool, estimate_time_offset: bool) -> Self {
        let mut next = 15;
        let mut take = |on: bool, n: usize| {
            on.then(|| {
                let at = next;
                next += n;
                at
            })
        };
        let extrinsic_rotation = take(estimate_extrinsics, 3);
        let extrinsic_translation = take(estimate_extrinsics, 3);
        let time_offset = take(estimate_time_offset, 1);
        Layout { extrinsic_rotation, extrinsic_translation, time_offset, clones: next }
    }
}

/// Settings of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MsckfConfig<T> {
    /// IMU noise densities.
    pub imu_noise: ImuNoiseDensities<T>,
    /// Gravity, m/s² (world z up).
    pub gravity_mps2: T,
    /// Pixel noise standard deviation, px.
    pub pixel_noise_px: T,
    /// Estimate the camera–IMU rotation and translation.
    pub estimate_extrinsics: bool,
    /// Estimate the camera–IMU time offset.
    pub estimate_time_offset: bool,
    /// Reject a feature whose NIS exceeds the χ² 95% quantile (with the pixel noise, errata 3).
    pub chi2_gate: bool,
    /// Triangulation settings.
    pub triangulation: TriangulationConfig<T>,
    /// First-estimate Jacobians (Huang, Mourikis and Roumeliotis 2010; OpenVINS's default): the transition is
    /// evaluated at the propagated values before any update, and a clone's measurement Jacobians at its pose
    /// when it was cloned, so that the linearised system keeps the four unobservable directions (yaw and
    /// position) and the filter does not become over-confident in them.
    pub first_estimate_jacobians: bool,
}

/// Why a call failed; the filter is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MsckfError {
    /// `D` is too small for `N` clones with the enabled blocks.
    Capacity,
    /// A reading's time does not increase, or a value is not finite.
    BadInput,
    /// The window holds `N` clones already; marginalise first.
    WindowFull,
    /// A clone id is not in the window.
    UnknownClone,
    /// The covariance lost positive definiteness (the update was discarded).
    Numerical,
}

impl fmt::Display for MsckfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            MsckfError::Capacity => "the error-state capacity D is below 22 + 6N for the enabled blocks",
            MsckfError::BadInput => "an IMU reading is not after the previous one, or not finite",
            MsckfError::WindowFull => "the clone window is full",
            MsckfError::UnknownClone => "an observation names a clone that is not in the window",
            MsckfError::Numerical => "the update lost positive definiteness and was discarded",
        })
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MsckfError {}

/// A cloned IMU pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClonedPose<T: Real> {
    /// Identifier given at augmentation (e.g. the frame index).
    pub id: u64,
    /// IMU-clock time of the clone (`t_cam + t_d`), s.
    pub t_s: T,
    /// The IMU pose then (the current estimate).
    pub world_from_body: Isometry3<T>,
    /// The pose when it was cloned (its first estimate, for first-estimate Jacobians).
    pub first_estimate: Isometry3<T>,
}

/// One observation of a feature: the clone and the distorted pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackObservation<T: Real> {
    /// The clone's id.
    pub clone_id: u64,
    /// The pixel.
    pub uv_px: Vector2<T>,
}

/// Settings of an iterated update ([`Msckf::finish_iteration`]): the update is relinearised (features
/// re-triangulated, residuals and Jacobians recomputed at the new estimate) while its correction is large.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationConfig<T> {
    /// Passes at most (1: the plain EKF update). Default 4.
    pub max_iterations: usize,
    /// A first correction whose largest entry is below this is applied at once (its linearisation error is
    /// negligible): rad, m, m/s, rad/s, m/s², s alike. Default 0.03 (1.7°, 3 cm): on simulated EuRoC runs
    /// started at the truth almost no update iterates, while the large corrections after an initial error of
    /// a few degrees do (a threshold of 2e-3 doubled the update time for no gain in accuracy).
    pub relinearize_above: T,
    /// Stop when the correction moves by less than this between passes (largest entry). Default 1e-4.
    pub tolerance: T,
}

impl<T: Real> Default for IterationConfig<T> {
    fn default() -> Self {
        IterationConfig { max_iterations: 4, relinearize_above: c(0.03), tolerance: c(1e-4) }
    }
}

/// The estimate at the start of an update (the prior mean of an iterated update).
#[derive(Debug, Clone, Copy)]
struct Prior<T: Real, const N: usize> {
    imu: ImuState<T>,
    imu_from_cam: Isometry3<T>,
    time_offset_s: T,
    clones: [Option<ClonedPose<T>>; N],
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// Tracks offered.
    pub tracks: usize,
    /// Tracks used.
    pub used: usize,
    /// Tracks that could not be triangulated.
    pub not_triangulated: usize,
    /// Tracks rejected by the χ² gate.
    pub rejected: usize,
    /// Rows of the stacked residual before compression.
    pub rows: usize,
}

/// The MSCKF with at most `N` clones and an error state of at most `D` entries.
#[derive(Clone)]
pub struct Msckf<T: Real, const N: usize, const D: usize> {
    config: MsckfConfig<T>,
    layout: Layout,
    camera: PinholeRadTan<T>,
    imu: ImuState<T>,
    imu_from_cam: Isometry3<T>,
    time_offset_s: T,
    clones: [Option<ClonedPose<T>>; N],
    n_clones: usize,
    last_reading: ImuReading<T>,
    /// The propagated IMU values at the current time before any update.
    fej: FirstEstimate<T>,
    cov: SMatrix<T, D, D>,
    // Workspaces.
    work_a: SMatrix<T, D, D>,
    work_b: SMatrix<T, D, D>,
    work_c: SMatrix<T, D, D>,
    // The compressed measurement: an upper-triangular system [T_H | r] of at most D rows, T_H stored transposed
    // (column k holds row k) so that the Householder updates of `add_block` run along contiguous memory.
    comp_h: SMatrix<T, D, D>,
    comp_r: SMatrix<T, D, 1>,
    // Iterated update: the prior mean, the current iterate's offset from it (`x_i ⊖ x̂`), the previous
    // correction and the pass.
    prior: Option<Prior<T, N>>,
    offset: SMatrix<T, D, 1>,
    last_dx: SMatrix<T, D, 1>,
    iteration: usize,
}

impl<T: Real, const N: usize, const D: usize> Msckf<T, N, D> {
    /// A filter at `initial` with the diagonal covariance of the standard deviations given (orientation rad,
    /// position m, velocity m/s, gyro bias rad/s, accelerometer bias m/s², extrinsic rotation rad and translation
    /// m, time offset s).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        config: MsckfConfig<T>,
        camera: PinholeRadTan<T>,
        imu_from_cam: Isometry3<T>,
        time_offset_s: T,
        initial: ImuState<T>,
        initial_reading: ImuReading<T>,
        std_devs: [T; 8],
    ) -> Result<Self, MsckfError> {
        let layout = Layout::new(config.estimate_extrinsics, config.estimate_time_offset);
        if layout.clones + 6 * N > D {
            return Err(MsckfError::Capacity);
        }
        let mut cov = SMatrix::<T, D, D>::zeros();
        let mut set = |start: usize, n: usize, s: T| {
            for i in start..start + n {
                cov[(i, i)] = s * s;
            }
        };
        set(0, 3, std_devs[0]);
        set(3, 3, std_devs[1]);
        set(6, 3, std_devs[2]);
        set(9, 3, std_devs[3]);
        set(12, 3, std_devs[4]);
        if let Some(i) = layout.extrinsic_rotation {
            set(i, 3, std_devs[5]);
        }
        if let Some(i) = layout.extrinsic_translation {
            set(i, 3, std_devs[6]);
        }
        if let Some(i) = layout.time_offset {
            set(i, 1, std_devs[7]);
        }
        Ok(Msckf {
            config,
            layout,
            camera,
            imu: initial,
            imu_from_cam,
            time_offset_s,
            clones: [None; N],
            n_clones: 0,
            last_reading: initial_reading,
            fej: FirstEstimate::of(&initial),
            cov,
            work_a: SMatrix::zeros(),
            work_b: SMatrix::zeros(),
            work_c: SMatrix::zeros(),
            comp_h: SMatrix::zeros(),
            comp_r: SMatrix::zeros(),
            prior: None,
            offset: SMatrix::zeros(),
            last_dx: SMatrix::zeros(),
            iteration: 0,
        })
    }

    /// The active error-state dimension.
    pub fn dim(&self) -> usize {
        self.layout.clones + 6 * self.n_clones
    }

    /// The IMU state.
    pub fn imu_state(&self) -> &ImuState<T> {
        &self.imu
    }

    /// The estimated camera pose in the IMU frame.
    pub fn imu_from_cam(&self) -> &Isometry3<T> {
        &self.imu_from_cam
    }

    /// The estimated time offset, s (`t_imu = t_cam + t_d`).
    pub fn time_offset_s(&self) -> T {
        self.time_offset_s
    }

    /// The covariance of the first 15 entries (IMU error state).
    pub fn imu_covariance(&self) -> SMatrix<T, 15, 15> {
        self.cov.fixed_view::<15, 15>(0, 0).into_owned()
    }

    /// The active covariance (`dim × dim`).
    pub fn covariance(&self) -> nalgebra::MatrixView<'_, T, Dyn, Dyn, nalgebra::U1, nalgebra::Const<D>> {
        let dim = self.dim();
        self.cov.view((0, 0), (dim, dim))
    }

    /// Adds linearised measurement rows `r = H·x̃ + n` (`h` row-major, `r.len()` rows of `dim` entries, noise
    /// `σ²I`) to the compressed system of the current update; `h` is used as scratch. On a later pass of an
    /// iterated update, `r = z − h(x_i)` at the current estimate and `H` there, as for [`Msckf::add_track`].
    pub fn add_rows(&mut self, h: &mut [T], r: &[T]) {
        let dim = self.dim();
        let rows = r.len().min(h.len() / dim.max(1));
        let mut start = 0;
        while start < rows {
            let p = (rows - start).min(D);
            let mut res = [T::zero(); D];
            for i in 0..p {
                let src = &h[(start + i) * dim..(start + i + 1) * dim];
                self.work_c.as_mut_slice()[i * D..i * D + dim].copy_from_slice(src);
                res[i] = r[start + i];
            }
            self.add_block_about_prior(&mut res[..p]);
            start += p;
        }
    }

    /// The clones in the window, oldest first.
    pub fn clones(&self) -> impl Iterator<Item = &ClonedPose<T>> {
        self.clones.iter().take(self.n_clones).flatten()
    }

    /// The number of clones.
    pub fn clone_count(&self) -> usize {
        self.n_clones
    }

    /// Propagates to the reading's time with the previous reading (Shelley 2014 Sec. 6.3); the covariance by
    /// blocks, `P_II ← Φ P_II Φᵀ + Q`, `P_IR ← Φ P_IR` (O(dim), not O(dim³)).
    pub fn propagate(&mut self, reading: &ImuReading<T>) -> Result<(), MsckfError> {
        let finite = reading.gyr_rps.iter().chain(reading.acc_mps2.iter()).all(|v| v.is_finite());
        if reading.t_s <= self.last_reading.t_s || !reading.t_s.is_finite() || !finite {
            return Err(MsckfError::BadInput);
        }
        self.abandon_update();
        let g = Vector3::new(T::zero(), T::zero(), -self.config.gravity_mps2);
        let next = propagate_mean(&self.imu, &self.last_reading, reading, &g);
        let dt = reading.t_s - self.last_reading.t_s;
        let at = if self.config.first_estimate_jacobians { self.fej } else { FirstEstimate::of(&self.imu) };
        let phi = transition(&at, &next, &(reading.acc_mps2 - self.imu.accel_bias_mps2), dt, &g);
        let q = process_noise(&phi, &self.config.imu_noise, dt);
        let dim = self.dim();
        let p_ii: SMatrix<T, 15, 15> = self.cov.fixed_view::<15, 15>(0, 0).into_owned();
        let p_ii = phi * p_ii * phi.transpose() + q;
        self.cov.fixed_view_mut::<15, 15>(0, 0).copy_from(&((p_ii + p_ii.transpose()) * c::<T>(0.5)));
        if dim > 15 {
            let rest = dim - 15;
            // work_b[0..15, 0..rest] = Φ · P_IR
            {
                let src = self.cov.view((0, 15), (15, rest));
                let mut dst = self.work_b.view_mut((0, 0), (15, rest));
                dst.gemm(T::one(), &phi, &src, T::zero());
            }
            for i in 0..15 {
                for j in 0..rest {
                    let v = self.work_b[(i, j)];
                    self.cov[(i, 15 + j)] = v;
                    self.cov[(15 + j, i)] = v;
                }
            }
        }
        self.imu = next;
        self.fej = FirstEstimate::of(&next);
        self.last_reading = *reading;
        Ok(())
    }

    /// Clones the current IMU pose (Eqs. (6.45)–(6.46)), with the time-offset column when `t_d` is estimated.
    pub fn augment(&mut self, id: u64) -> Result<(), MsckfError> {
        if self.n_clones == N {
            return Err(MsckfError::WindowFull);
        }
        self.abandon_update();
        let dim = self.dim();
        let new = dim;
        // J: clone θ = θ, clone p = p, both + (ω_w, v)·δt_d.
        let omega_world = self.imu.world_from_body * (self.last_reading.gyr_rps - self.imu.gyro_bias_rps);
        let v = self.imu.vel_world_mps;
        // Rows of the new block: J·P (6 × dim).
        for j in 0..dim {
            for k in 0..6 {
                let mut s = self.cov[(k, j)];
                if let Some(td) = self.layout.time_offset {
                    let dj = if k < 3 { omega_world[k] } else { v[k - 3] };
                    s += dj * self.cov[(td, j)];
                }
                self.work_b[(k, j)] = s;
            }
        }
        for k in 0..6 {
            for j in 0..dim {
                self.cov[(new + k, j)] = self.work_b[(k, j)];
                self.cov[(j, new + k)] = self.work_b[(k, j)];
            }
        }
        // J·P·Jᵀ (6 × 6) = (J·P)·Jᵀ.
        for a in 0..6 {
            for b in 0..6 {
                let mut s = self.work_b[(a, b)];
                if let Some(td) = self.layout.time_offset {
                    let db = if b < 3 { omega_world[b] } else { v[b - 3] };
                    s += self.work_b[(a, td)] * db;
                }
                self.cov[(new + a, new + b)] = s;
            }
        }
        for a in 0..6 {
            for b in 0..a {
                let m = (self.cov[(new + a, new + b)] + self.cov[(new + b, new + a)]) * c::<T>(0.5);
                self.cov[(new + a, new + b)] = m;
                self.cov[(new + b, new + a)] = m;
            }
        }
        let pose = Isometry3::from_parts(Translation3::from(self.imu.pos_world_m), self.imu.world_from_body);
        // The clone's first estimate is the IMU state's at this time (an update may have run since the
        // propagation), so that both are linearised at the same point.
        let first = Isometry3::from_parts(Translation3::from(self.fej.pos_world_m), self.fej.world_from_body);
        self.clones[self.n_clones] =
            Some(ClonedPose { id, t_s: self.imu.t_s, world_from_body: pose, first_estimate: first });
        self.n_clones += 1;
        Ok(())
    }

    /// Removes the oldest clone from the state and covariance (Sec. 6.6). No-op without clones.
    pub fn marginalize_oldest(&mut self) {
        if self.n_clones == 0 {
            return;
        }
        self.abandon_update();
        let dim = self.dim();
        let start = self.layout.clones;
        // Shift rows and columns start+6.. up by 6.
        for i in 0..dim {
            for j in start..dim - 6 {
                self.cov[(i, j)] = self.cov[(i, j + 6)];
            }
        }
        for i in start..dim - 6 {
            for j in 0..dim - 6 {
                self.cov[(i, j)] = self.cov[(i + 6, j)];
            }
        }
        for i in 0..dim {
            for j in dim - 6..dim {
                self.cov[(i, j)] = T::zero();
                self.cov[(j, i)] = T::zero();
            }
        }
        for k in 1..self.n_clones {
            self.clones[k - 1] = self.clones[k];
        }
        self.clones[self.n_clones - 1] = None;
        self.n_clones -= 1;
    }

    fn clone_index(&self, id: u64) -> Option<usize> {
        self.clones().position(|c| c.id == id)
    }

    /// Starts a stacked update: clears the compressed system and keeps the current estimate as the prior mean.
    /// Within an iterated update (after [`Msckf::finish_iteration`] returned `false`) it starts the next pass at
    /// the new estimate: the tracks added then are re-triangulated and relinearised there, and their residuals
    /// are taken about the prior, `r̃ = z − h(x_i) + H(x_i ⊖ x̂)` (the iterated EKF), without the χ² gate (the
    /// caller passes the tracks the first pass used).
    pub fn begin_update(&mut self) {
        let dim = self.dim();
        for i in 0..dim {
            for j in 0..dim {
                self.comp_h[(i, j)] = T::zero();
            }
            self.comp_r[i] = T::zero();
        }
        self.offset.fill(T::zero());
        match self.prior {
            None => {
                self.prior = Some(Prior {
                    imu: self.imu,
                    imu_from_cam: self.imu_from_cam,
                    time_offset_s: self.time_offset_s,
                    clones: self.clones,
                });
                self.iteration = 0;
            }
            Some(prior) => self.offset_from(&prior),
        }
    }

    /// The pass of the current update (0 for the first, or outside an update).
    pub fn update_pass(&self) -> usize {
        self.iteration
    }

    /// `offset = x ⊖ prior` in the error-state layout.
    fn offset_from(&mut self, prior: &Prior<T, N>) {
        let rot = |a: &UnitQuaternion<T>, b: &UnitQuaternion<T>| so3::log(&(a * b.inverse()));
        let mut put = |at: usize, v: Vector3<T>| {
            for k in 0..3 {
                self.offset[at + k] = v[k];
            }
        };
        put(0, rot(&self.imu.world_from_body, &prior.imu.world_from_body));
        put(3, self.imu.pos_world_m - prior.imu.pos_world_m);
        put(6, self.imu.vel_world_mps - prior.imu.vel_world_mps);
        put(9, self.imu.gyro_bias_rps - prior.imu.gyro_bias_rps);
        put(12, self.imu.accel_bias_mps2 - prior.imu.accel_bias_mps2);
        if let Some(i) = self.layout.extrinsic_rotation {
            put(i, rot(&self.imu_from_cam.rotation, &prior.imu_from_cam.rotation));
        }
        if let Some(i) = self.layout.extrinsic_translation {
            put(i, self.imu_from_cam.translation.vector - prior.imu_from_cam.translation.vector);
        }
        let start = self.layout.clones;
        for k in 0..self.n_clones {
            if let (Some(now), Some(then)) = (self.clones[k], prior.clones[k]) {
                put(start + 6 * k, rot(&now.world_from_body.rotation, &then.world_from_body.rotation));
                put(
                    start + 6 * k + 3,
                    now.world_from_body.translation.vector - then.world_from_body.translation.vector,
                );
            }
        }
        if let Some(i) = self.layout.time_offset {
            self.offset[i] = self.time_offset_s - prior.time_offset_s;
        }
    }

    /// Puts the estimate back to the prior mean (the covariance is only changed when an update completes).
    fn restore_prior_mean(&mut self) {
        if let Some(p) = self.prior {
            self.imu = p.imu;
            self.imu_from_cam = p.imu_from_cam;
            self.time_offset_s = p.time_offset_s;
            self.clones = p.clones;
        }
    }

    /// Drops an unfinished update: the estimate returns to its prior mean. Propagation, augmentation and
    /// marginalisation call it, so that an iterated update left half-way never leaves a moved mean with the
    /// old covariance.
    pub fn abandon_update(&mut self) {
        if self.prior.is_none() {
            return;
        }
        if self.iteration > 0 {
            self.restore_prior_mean();
        }
        self.prior = None;
        self.iteration = 0;
        self.offset.fill(T::zero());
    }

    /// A zero-velocity update for a standstill the caller detected (images without motion and IMU readings
    /// without rotation; Shelley 2014 has none, OpenVINS does the same): the measurement `v = 0` with
    /// `sigma_mps` per axis and, with `gyro = Some((ω̄_m, σ))`, `ω̄_m − b_g = 0` (the mean gyro reading of the
    /// standstill measures the bias, σ its standard deviation). Without it an MSCKF drifts when it stands
    /// still: no track has parallax, so no feature can be triangulated and nothing is updated. Gated with the
    /// χ² 99.9% quantile of the rows used (the gate guards against a standstill detected in slow motion; at 95% a
    /// filter started 3.4° off in tilt, a 3.6σ draw of the Monte-Carlo test, had every zero-velocity update of
    /// its standstill refused, γ ≈ 14–19 on 6 rows, and its velocity ran to 1 m/s); returns whether it was
    /// applied. An update in progress is dropped first.
    pub fn zero_velocity_update(&mut self, sigma_mps: T, gyro: Option<(Vector3<T>, T)>) -> Result<bool, MsckfError> {
        let positive = |v: T| v > T::zero() && v.is_finite();
        if !positive(sigma_mps) || gyro.is_some_and(|(w, sg)| !positive(sg) || !w.iter().all(|v| v.is_finite())) {
            return Err(MsckfError::BadInput);
        }
        self.abandon_update();
        // Rows: (state index, residual, σ).
        let mut rows = [(0usize, T::zero(), T::one()); 6];
        let mut m = 0;
        for i in 0..3 {
            rows[m] = (6 + i, -self.imu.vel_world_mps[i], sigma_mps);
            m += 1;
        }
        if let Some((w, sg)) = gyro {
            for i in 0..3 {
                rows[m] = (9 + i, w[i] - self.imu.gyro_bias_rps[i], sg);
                m += 1;
            }
        }
        // Gate: γ = rᵀ(H P Hᵀ + R)⁻¹ r.
        let mut s = SMatrix::<T, 6, 6>::identity();
        let mut r = SMatrix::<T, 6, 1>::zeros();
        for a in 0..m {
            r[a] = rows[a].1;
            for b in 0..m {
                s[(a, b)] = self.cov[(rows[a].0, rows[b].0)];
            }
            s[(a, a)] += rows[a].2 * rows[a].2;
        }
        let Some(l) = crate::linalg::cholesky_lower(&s) else {
            return Err(MsckfError::Numerical);
        };
        let y = crate::linalg::cholesky_solve(&l, &r);
        let gamma = (0..m).fold(T::zero(), |acc, a| acc + r[a] * y[a]);
        // (A NaN γ is refused too.)
        if !gamma.is_finite() || gamma > chi2_999::<T>(m) {
            return Ok(false);
        }
        // Through the compressed update, each row scaled to the pixel noise the update assumes.
        self.begin_update();
        let dim = self.dim();
        let mut res = [T::zero(); 6];
        for (i, &(at, value, sigma)) in rows.iter().take(m).enumerate() {
            let scale = self.config.pixel_noise_px / sigma;
            let row = &mut self.work_c.as_mut_slice()[i * D..i * D + dim];
            row.fill(T::zero());
            row[at] = scale;
            res[i] = value * scale;
        }
        self.add_block(&mut res[..m]);
        self.finish_update()?;
        Ok(true)
    }

    /// [`Msckf::add_block`] for residuals `r = z − h(x_i)` taken at the current estimate: on a later pass of an
    /// iterated update they become `r̃ = r + H·(x_i ⊖ x̂)`, about the prior (the offset is zero on the first pass).
    fn add_block_about_prior(&mut self, r: &mut [T]) {
        if self.iteration > 0 {
            let dim = self.dim();
            for (i, ri) in r.iter_mut().enumerate() {
                let row = &self.work_c.as_slice()[i * D..i * D + dim];
                *ri = row.iter().zip(&self.offset.as_slice()[..dim]).fold(*ri, |acc, (h, o)| acc + *h * *o);
            }
        }
        self.add_block(r);
    }

    /// Adds the rows `A·x̃ = r` (`p = r.len()` rows, row `i` held in column `i` of `work_c`, its `dim` entries
    /// contiguous; used as scratch) to the compressed system (QR compression, Eqs. (6.87)–(6.92), done as rows
    /// arrive so that the stack is never stored). The system is an upper-triangular `dim × dim` matrix `R` (row
    /// `k` stored as column `k` of `comp_h`) whose empty rows have a zero diagonal. Column by column, a Householder
    /// reflection of `[R_kk; A_·k]` zeroes the new rows' entries and is applied to the rest of row `k` of `R`, of
    /// `A` and to the residuals: one square root per column and block (Givens rotations take one per row), and
    /// every inner loop runs along a contiguous row. What the rows leave is `Q₂ᵀr`, which carries only noise and
    /// is dropped.
    fn add_block(&mut self, r: &mut [T]) {
        let dim = self.dim();
        let p = r.len().min(D);
        let mut v = [T::zero(); D];
        let mut w = [T::zero(); D];
        let a = self.work_c.as_mut_slice();
        let rmat = self.comp_h.as_mut_slice();
        for k in 0..dim {
            let mut sigma = T::zero();
            for (i, vi) in v.iter_mut().enumerate().take(p) {
                *vi = a[i * D + k];
                sigma += *vi * *vi;
            }
            if sigma == T::zero() {
                continue;
            }
            // H = I − β·u·uᵀ with u = [x₀ − α; v] maps [x₀; v] to [α; 0], α = −sign(x₀)·‖[x₀; v]‖.
            let rk = &mut rmat[k * D..k * D + dim];
            let x0 = rk[k];
            let norm = (x0 * x0 + sigma).sqrt();
            let alpha = if x0 > T::zero() { -norm } else { norm };
            let u0 = x0 - alpha;
            let beta = T::one() / (norm * (norm + x0.abs()));
            for (wj, rj) in w[k + 1..dim].iter_mut().zip(&rk[k + 1..]) {
                *wj = u0 * *rj;
            }
            for (i, vi) in v.iter().enumerate().take(p) {
                if *vi != T::zero() {
                    for (wj, aj) in w[k + 1..dim].iter_mut().zip(&a[i * D + k + 1..i * D + dim]) {
                        *wj += *vi * *aj;
                    }
                }
            }
            rk[k] = alpha;
            for (wj, rj) in w[k + 1..dim].iter_mut().zip(rk[k + 1..].iter_mut()) {
                *wj *= beta;
                *rj -= u0 * *wj;
            }
            for (i, vi) in v.iter().enumerate().take(p) {
                if *vi != T::zero() {
                    a[i * D + k] = T::zero();
                    for (aj, wj) in a[i * D + k + 1..i * D + dim].iter_mut().zip(&w[k + 1..dim]) {
                        *aj -= *vi * *wj;
                    }
                }
            }
            let wr = beta * r.iter().zip(&v[..p]).fold(u0 * self.comp_r[k], |acc, (ri, vi)| acc + *ri * *vi);
            self.comp_r[k] -= u0 * wr;
            for (ri, vi) in r.iter_mut().zip(&v[..p]) {
                *ri -= *vi * wr;
            }
        }
    }

    /// Processes one feature track into the compressed system: triangulation, the stacked Jacobians (6.66)–(6.75),
    /// the null-space projection (6.76)–(6.78) and the χ² gate (6.80) with the pixel noise. Returns whether it was
    /// used. `rows_buf` must hold at least `2·len·(dim + 3)` entries and `res_buf` `2·len`.
    pub fn add_track(
        &mut self,
        track: &[TrackObservation<T>],
        stats: &mut UpdateStats,
        rows_buf: &mut [T],
        res_buf: &mut [T],
    ) -> Result<bool, MsckfError> {
        stats.tracks += 1;
        let n = track.len();
        let dim = self.dim();
        let rows = 2 * n;
        if n < 2 || rows_buf.len() < rows * (dim + 3) || res_buf.len() < rows {
            stats.not_triangulated += 1;
            return Ok(false);
        }
        // Cameras of the observing clones.
        let mut cams = [Isometry3::identity(); N];
        let mut uvs = [Vector2::zeros(); N];
        let mut index = [0usize; N];
        if n > N {
            stats.not_triangulated += 1;
            return Ok(false);
        }
        for (k, o) in track.iter().enumerate() {
            let i = self.clone_index(o.clone_id).ok_or(MsckfError::UnknownClone)?;
            index[k] = i;
            let clone = self.clones[i].as_ref().ok_or(MsckfError::UnknownClone)?;
            cams[k] = clone.world_from_body * self.imu_from_cam;
            uvs[k] = o.uv_px;
        }
        let Some(p_f) = triangulate(&self.camera, &cams[..n], &uvs[..n], &self.config.triangulation) else {
            stats.not_triangulated += 1;
            return Ok(false);
        };
        let (h_f_buf, h_x_buf) = rows_buf[..rows * (dim + 3)].split_at_mut(rows * 3);
        h_x_buf.iter_mut().for_each(|v| *v = T::zero());
        let mut h_f = nalgebra::MatrixViewMut::<T, Dyn, Dyn>::from_slice_generic(h_f_buf, Dyn(rows), Dyn(3));
        let mut h_x = nalgebra::MatrixViewMut::<T, Dyn, Dyn>::from_slice_generic(h_x_buf, Dyn(rows), Dyn(dim));
        let r = &mut res_buf[..rows];
        for (k, o) in track.iter().enumerate() {
            let clone = self.clones[index[k]].as_ref().ok_or(MsckfError::UnknownClone)?;
            let geometry =
                if self.config.first_estimate_jacobians { &clone.first_estimate } else { &clone.world_from_body };
            let Some(j) = pixel_jacobians_first_estimate(
                &self.camera,
                &clone.world_from_body,
                geometry,
                &self.imu_from_cam,
                &p_f,
            ) else {
                stats.not_triangulated += 1;
                return Ok(false);
            };
            let e = o.uv_px - j.uv_px;
            let col = self.layout.clones + 6 * index[k];
            for a in 0..2 {
                let row = 2 * k + a;
                r[row] = e[a];
                for b in 0..3 {
                    h_f[(row, b)] = j.d_feature[(a, b)];
                    h_x[(row, col + b)] = j.d_theta[(a, b)];
                    h_x[(row, col + 3 + b)] = j.d_pos[(a, b)];
                    if let Some(er) = self.layout.extrinsic_rotation {
                        h_x[(row, er + b)] = j.d_rot_extrinsic[(a, b)];
                    }
                    if let Some(et) = self.layout.extrinsic_translation {
                        h_x[(row, et + b)] = j.d_pos_extrinsic[(a, b)];
                    }
                }
            }
        }
        if !nullspace_project(&mut h_f, &mut h_x, r) {
            stats.not_triangulated += 1;
            return Ok(false);
        }
        let m = rows - 3;
        // χ² gate: γ = r_oᵀ (H_o P H_oᵀ + σ²I)⁻¹ r_o with m degrees of freedom.
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        if self.config.chi2_gate && self.iteration == 0 {
            // Only the q columns where H_o has an entry count (the track's clones and the extrinsics; never the
            // IMU block): work_c = H_q (m × q), work_a[.., 0..m] = H_qᵀ, work_b = P_qq,
            // work_a[.., m..2m] = X = P_qq·H_qᵀ (q × m), then work_b = S = H_q·X + σ²I (m × m).
            let mut cols = [0usize; D];
            let mut q = 0;
            for j in 0..dim {
                if (0..m).any(|i| h_x[(3 + i, j)] != T::zero()) {
                    cols[q] = j;
                    q += 1;
                }
            }
            for (a, &j) in cols[..q].iter().enumerate() {
                for i in 0..m {
                    let v = h_x[(3 + i, j)];
                    self.work_c[(i, a)] = v;
                    self.work_a[(a, i)] = v;
                }
                for (b, &k) in cols[..q].iter().enumerate() {
                    self.work_b[(b, a)] = self.cov[(k, j)];
                }
            }
            {
                let (hqt, mut x) = self.work_a.columns_range_pair_mut(0..m, m..2 * m);
                let p = self.work_b.view((0, 0), (q, q));
                let hqt = hqt.rows(0, q);
                let mut x = x.rows_mut(0, q);
                x.gemm(T::one(), &p, &hqt, T::zero());
            }
            {
                let hq = self.work_c.view((0, 0), (m, q));
                let x = self.work_a.view((0, m), (q, m));
                let mut s = self.work_b.view_mut((0, 0), (m, m));
                s.gemm(T::one(), &hq, &x, T::zero());
                for i in 0..m {
                    s[(i, i)] += sigma2;
                }
            }
            let mut s = self.work_b.view_mut((0, 0), (m, m));
            if !cholesky_in_place(&mut s) {
                stats.rejected += 1;
                return Ok(false);
            }
            // Solve L y = r_o; γ = ‖y‖².
            let mut y = [T::zero(); D];
            let mut gamma = T::zero();
            for i in 0..m {
                let v = (0..i).fold(r[3 + i], |acc, k| acc - s[(i, k)] * y[k]);
                y[i] = v / s[(i, i)];
                gamma += y[i] * y[i];
            }
            if gamma > chi2_95::<T>(m) {
                stats.rejected += 1;
                return Ok(false);
            }
        }
        // The projected rows 3.. as columns of work_c (free after the gate), added at once.
        for i in 0..m {
            for j in 0..dim {
                self.work_c[(j, i)] = h_x[(3 + i, j)];
            }
        }
        self.add_block_about_prior(&mut r[3..]);
        stats.used += 1;
        stats.rows += m;
        Ok(true)
    }

    /// Applies the compressed update (Eqs. (6.93)–(6.97)): `K = P T_Hᵀ (T_H P T_Hᵀ + σ²I)⁻¹`, the Joseph form
    /// `P ← (I − K T_H) P (I − K T_H)ᵀ + σ² K Kᵀ`, `Δx = K r`, and the corrections of the IMU state, the
    /// calibration and the clones. On a numerical failure nothing changes.
    pub fn finish_update(&mut self) -> Result<(), MsckfError> {
        let single = IterationConfig { max_iterations: 1, ..IterationConfig::default() };
        self.finish_iteration(&single).map(|_| ())
    }

    /// One pass of an iterated update (Gauss–Newton on the stacked, null-space-projected residuals, as in the
    /// iterated EKF): computes `Δx = K r̃` about the prior and moves the estimate to `x̂ ⊕ Δx`. Returns `true`
    /// when the update is complete (the covariance then takes the Joseph form with this pass's `K`): after
    /// `max_iterations` passes, when the first correction is below `relinearize_above`, or when the correction
    /// moved by less than `tolerance`. On `false` the caller runs another `begin_update`, `add_track`…,
    /// `finish_iteration` with the same tracks. On a numerical failure the estimate returns to the prior.
    pub fn finish_iteration(&mut self, settings: &IterationConfig<T>) -> Result<bool, MsckfError> {
        let result = self.finish_pass(settings);
        if !matches!(result, Ok(false)) {
            if result.is_err() {
                self.restore_prior_mean();
            }
            self.prior = None;
            self.iteration = 0;
        }
        result
    }

    fn finish_pass(&mut self, settings: &IterationConfig<T>) -> Result<bool, MsckfError> {
        let dim = self.dim();
        // Compact the non-empty rows of the triangular system to the top.
        let mut m = 0;
        for k in 0..dim {
            if self.comp_h[(k, k)] != T::zero() {
                if m != k {
                    for j in 0..dim {
                        self.comp_h[(j, m)] = self.comp_h[(j, k)];
                        self.comp_h[(j, k)] = T::zero();
                    }
                    self.comp_r[m] = self.comp_r[k];
                    self.comp_r[k] = T::zero();
                }
                m += 1;
            }
        }
        if m == 0 {
            // No rows (or none left on a later pass): the update is dropped, the estimate stays at the prior.
            self.restore_prior_mean();
            return Ok(true);
        }
        let sigma2 = self.config.pixel_noise_px * self.config.pixel_noise_px;
        // comp_h = T_Hᵀ (dim × m) as stored, work_c = T_H (m × dim); work_a = Xᵀ = T_H·P (m × dim, P symmetric);
        // work_b = S = Xᵀ·T_Hᵀ + σ²I (m × m). (Every operand is a unit-stride view: nalgebra's gemm without
        // `std` indexes a view with swapped strides out of bounds.)
        for i in 0..m {
            for j in 0..dim {
                self.work_c[(i, j)] = self.comp_h[(j, i)];
            }
        }
        {
            let th = self.work_c.view((0, 0), (m, dim));
            let p = self.cov.view((0, 0), (dim, dim));
            let mut xt = self.work_a.view_mut((0, 0), (m, dim));
            xt.gemm(T::one(), &th, &p, T::zero());
        }
        {
            let xt = self.work_a.view((0, 0), (m, dim));
            let tht = self.comp_h.view((0, 0), (dim, m));
            let mut s = self.work_b.view_mut((0, 0), (m, m));
            s.gemm(T::one(), &xt, &tht, T::zero());
            for i in 0..m {
                s[(i, i)] += sigma2;
            }
            if !cholesky_in_place(&mut s) {
                return Err(MsckfError::Numerical);
            }
        }
        // Kᵀ = S⁻¹·Xᵀ (m × dim) in place in work_a: column j (row j of X, contiguous) solved by L·y = x and
        // Lᵀ·k = y as column updates (axpy, which vectorises) along contiguous memory: L's columns for the first,
        // and for the second L's rows, copied into the free upper triangle of work_b (column i holds row i of L).
        for i in 0..m {
            for k in 0..i {
                self.work_b[(k, i)] = self.work_b[(i, k)];
            }
        }
        {
            let l = self.work_b.as_slice();
            let kt = self.work_a.as_mut_slice();
            for j in 0..dim {
                let y = &mut kt[j * D..j * D + m];
                for k in 0..m {
                    let col = &l[k * D..k * D + m];
                    let yk = y[k] / col[k];
                    y[k] = yk;
                    for (yi, li) in y[k + 1..].iter_mut().zip(&col[k + 1..]) {
                        *yi -= *li * yk;
                    }
                }
                for i in (0..m).rev() {
                    let col = &l[i * D..i * D + i + 1];
                    let zi = y[i] / col[i];
                    y[i] = zi;
                    for (yk, lk) in y[..i].iter_mut().zip(&col[..i]) {
                        *yk -= *lk * zi;
                    }
                }
            }
        }
        // Δx = K·r.
        let mut dx = [T::zero(); D];
        {
            let kt = self.work_a.as_slice();
            for (j, dxj) in dx.iter_mut().enumerate().take(dim) {
                *dxj = kt[j * D..j * D + m]
                    .iter()
                    .zip(&self.comp_r.as_slice()[..m])
                    .fold(T::zero(), |a, (k, r)| a + *k * *r);
            }
        }
        if !dx[..dim].iter().all(|v| v.is_finite()) {
            return Err(MsckfError::Numerical);
        }
        let largest = dx[..dim].iter().fold(T::zero(), |a, v| a.max(v.abs()));
        let moved = (0..dim).fold(T::zero(), |a, j| a.max((dx[j] - self.last_dx[j]).abs()));
        let done = self.iteration + 1 >= settings.max_iterations
            || (self.iteration == 0 && largest < settings.relinearize_above)
            || (self.iteration > 0 && moved < settings.tolerance);
        if !done {
            self.restore_prior_mean();
            self.apply_correction(&dx);
            for (j, (last, d)) in self.last_dx.iter_mut().zip(dx.iter()).enumerate() {
                *last = if j < dim { *d } else { T::zero() };
            }
            self.iteration += 1;
            return Ok(false);
        }
        // Joseph form, every product a plain gemm: K (comp_h, dim × m, free now) from Kᵀ; B = I − K·T_H
        // (work_b); C = B·P (work_c, T_H no longer needed); Bᵀ in place; P' = C·Bᵀ + σ²·K·Kᵀ (cov).
        for i in 0..dim {
            for j in 0..m {
                self.comp_h[(i, j)] = self.work_a[(j, i)];
            }
        }
        {
            let k = self.comp_h.view((0, 0), (dim, m));
            let th = self.work_c.view((0, 0), (m, dim));
            let mut b = self.work_b.view_mut((0, 0), (dim, dim));
            b.fill(T::zero());
            b.fill_diagonal(T::one());
            b.gemm(-T::one(), &k, &th, T::one());
        }
        {
            let b = self.work_b.view((0, 0), (dim, dim));
            let p = self.cov.view((0, 0), (dim, dim));
            let mut cbuf = self.work_c.view_mut((0, 0), (dim, dim));
            cbuf.gemm(T::one(), &b, &p, T::zero());
        }
        for i in 0..dim {
            for j in 0..i {
                let t = self.work_b[(i, j)];
                self.work_b[(i, j)] = self.work_b[(j, i)];
                self.work_b[(j, i)] = t;
            }
        }
        {
            let cbuf = self.work_c.view((0, 0), (dim, dim));
            let bt = self.work_b.view((0, 0), (dim, dim));
            let k = self.comp_h.view((0, 0), (dim, m));
            let kt = self.work_a.view((0, 0), (m, dim));
            let mut p = self.cov.view_mut((0, 0), (dim, dim));
            p.gemm(T::one(), &cbuf, &bt, T::zero());
            p.gemm(sigma2, &k, &kt, T::one());
        }
        for i in 0..dim {
            for j in 0..i {
                let v = (self.cov[(i, j)] + self.cov[(j, i)]) * c::<T>(0.5);
                self.cov[(i, j)] = v;
                self.cov[(j, i)] = v;
            }
        }
        self.restore_prior_mean();
        self.apply_correction(&dx);
        Ok(true)
    }

    /// The corrections (6.97) of the IMU state, the calibration and the clones by `dx`.
    fn apply_correction(&mut self, dx: &[T; D]) {
        let v3 = |i: usize| Vector3::new(dx[i], dx[i + 1], dx[i + 2]);
        let mut imu_dx = SMatrix::<T, 15, 1>::zeros();
        for i in 0..15 {
            imu_dx[i] = dx[i];
        }
        super::propagation::correct(&mut self.imu, &imu_dx);
        if let Some(i) = self.layout.extrinsic_rotation {
            let q = so3::exp(&v3(i)) * self.imu_from_cam.rotation;
            self.imu_from_cam.rotation = UnitQuaternion::new_normalize(q.into_inner());
        }
        if let Some(i) = self.layout.extrinsic_translation {
            self.imu_from_cam.translation.vector += v3(i);
        }
        if let Some(i) = self.layout.time_offset {
            self.time_offset_s += dx[i];
        }
        let start = self.layout.clones;
        for (k, clone) in self.clones.iter_mut().take(self.n_clones).enumerate() {
            if let Some(cl) = clone.as_mut() {
                let at = start + 6 * k;
                let q = so3::exp(&v3(at)) * cl.world_from_body.rotation;
                cl.world_from_body.rotation = UnitQuaternion::new_normalize(q.into_inner());
                cl.world_from_body.translation.vector += v3(at + 3);
            }
        }
    }
}
