//! The MSCKF engine (Shelley 2014 Secs. 6.2–6.6): state, clone window, augmentation, propagation and
//! marginalisation here; the update (`msckf/update.rs`, its Kalman step `msckf/kalman.rs`) and the QR compression (`msckf/compression.rs`) are
//! further `impl` blocks of [`Msckf`]. At most `N` clones and an error state of at most `D ≥ 22 + 6N` entries
//! (checked at compile time), all inline (no heap). Matrix products run on views of that storage with `gemm`, so
//! nothing allocates. [`Vio`](super::vio::Vio) drives it with a window policy; this is the toolkit underneath.
//!
//! The error-state layout is [`Layout`] (module [`layout`](super::layout)).
//!
//! The time offset enters as in Li and Mourikis (2014): a clone is taken at `t_cam + t_d`, and its Jacobian with
//! respect to `t_d` is `(ω_world, v_world)` at that instant; the measurement then depends on `t_d` only through the
//! clones' correlations.

use core::fmt;

use nalgebra::{Isometry3, SMatrix, Translation3, Vector2, Vector3};

use super::imu_shape::{shaped_transition, ImuShape};
use super::landmark::{insert_block, remove_block, LandmarkParametrization};
use super::layout::{Capacity, Layout, ACCEL_BIAS, GYRO_BIAS, IMU_DIM, IMU_SHAPE_DIM, POS, THETA, VEL};
use super::propagation::{process_noise, propagate_mean, propagate_rates, transition, FirstEstimate, ImuState};
pub use super::settings::{InitialStd, IterationConfig, MsckfConfig, RollingShutter};
use super::state::{ClonedPose, Estimate, FilterState};
use crate::camera::PinholeRadTan;
use crate::imu::{duration_s, ImuSample};
use crate::{c, ConfigError, Real};

/// What [`Msckf::marginalize_oldest`] did to the anchored landmarks of the clone it removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AnchorChanges {
    /// Landmarks moved to the newest clone.
    pub moved: usize,
    /// Landmarks that could not be moved (one clone left, or the transform was not numerically usable) and
    /// were marginalised.
    pub dropped: usize,
}

/// Which input a [`MsckfError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Input {
    /// The gyroscope reading.
    Gyroscope,
    /// The accelerometer reading.
    Accelerometer,
    /// A pixel of an observation.
    Pixel,
    /// The standard deviation of the zero-velocity measurement.
    VelocitySigma,
    /// The mean gyro reading of a standstill.
    StandstillGyro,
    /// The standard deviation of the standstill's gyro-bias measurement.
    StandstillGyroSigma,
}

impl fmt::Display for Input {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Input::Gyroscope => "gyroscope reading",
            Input::Accelerometer => "accelerometer reading",
            Input::Pixel => "pixel",
            Input::VelocitySigma => "zero-velocity standard deviation",
            Input::StandstillGyro => "standstill gyro reading",
            Input::StandstillGyroSigma => "standstill gyro-bias standard deviation",
        })
    }
}

/// Why a call failed; the filter is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum MsckfError {
    /// A sample's time is not after the filter's.
    TimeNotIncreasing {
        /// The filter's time, ns.
        previous_ns: i64,
        /// The sample's time, ns.
        t_ns: i64,
    },
    /// An input is NaN or infinite.
    NonFinite(Input),
    /// A standard deviation is not positive.
    NotPositive(Input),
    /// The window holds all `capacity` clones already; marginalise first.
    WindowFull {
        /// `N`.
        capacity: usize,
    },
    /// An observation names a clone that is not in the window.
    UnknownClone {
        /// The id.
        id: u64,
    },
    /// The covariance lost positive definiteness (the update was discarded).
    Numerical,
}

impl fmt::Display for MsckfError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            MsckfError::TimeNotIncreasing { previous_ns, t_ns } => {
                write!(f, "an IMU sample at t = {t_ns} ns is not after the filter's time {previous_ns} ns")
            }
            MsckfError::NonFinite(i) => write!(f, "the {i} is not finite"),
            MsckfError::NotPositive(i) => write!(f, "the {i} is not positive"),
            MsckfError::WindowFull { capacity } => write!(f, "the clone window is full ({capacity} clones)"),
            MsckfError::UnknownClone { id } => write!(f, "an observation names clone {id}, which is not in the window"),
            MsckfError::Numerical => f.write_str("the update lost positive definiteness and was discarded"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for MsckfError {}

/// One observation of a feature: the clone and the distorted pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackObservation<T: Real> {
    /// The clone's id.
    pub clone_id: u64,
    /// The pixel.
    pub uv_px: Vector2<T>,
}

impl<T: Real> Default for TrackObservation<T> {
    fn default() -> Self {
        TrackObservation { clone_id: 0, uv_px: Vector2::zeros() }
    }
}

/// What an update did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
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

impl UpdateStats {
    /// Adds another update's counts.
    pub fn add(&mut self, other: &UpdateStats) {
        self.tracks += other.tracks;
        self.used += other.used;
        self.not_triangulated += other.not_triangulated;
        self.rejected += other.rejected;
        self.rows += other.rows;
    }
}

/// The scratch of the filter: nothing in it outlives a call, except the iterated update's prior and pass.
#[derive(Clone)]
pub(super) struct Workspace<T: Real, const N: usize, const D: usize, const L: usize> {
    pub(super) work_a: SMatrix<T, D, D>,
    pub(super) work_b: SMatrix<T, D, D>,
    pub(super) work_c: SMatrix<T, D, D>,
    /// A track's stacked Jacobians `[H_f | H_x]` (`2n × 3`, then `2n × dim`, column-major, in its first entries).
    pub(super) rows: SMatrix<T, D, D>,
    /// A track's stacked residuals.
    pub(super) res: SMatrix<T, D, 1>,
    // The compressed measurement: an upper-triangular system [T_H | r] of at most D rows, T_H stored transposed
    // (column k holds row k) so that the Householder updates of `add_block` run along contiguous memory.
    pub(super) comp_h: SMatrix<T, D, D>,
    pub(super) comp_r: SMatrix<T, D, 1>,
    /// The leading columns of the compressed system (in its order) that may hold non-zero entries, and the
    /// dimension they were counted at.
    pub(super) comp_columns: (usize, usize),
    /// `Some(n)` while the system is the `n` rows as they were added (the Joseph form reads any `T_H`, and at most
    /// `dim` rows need no compression; [`Msckf::add_block`]), `None` once it is triangular.
    pub(super) comp_raw: Option<usize>,
    // Iterated update: the prior mean, the current iterate's offset from it (`x_i ⊖ x̂`), the previous
    // correction and the pass.
    pub(super) prior: Option<Estimate<T, N, L>>,
    pub(super) offset: SMatrix<T, D, 1>,
    pub(super) last_dx: SMatrix<T, D, 1>,
    pub(super) iteration: usize,
}

/// The IMU block's transition and noise accumulated over a run of samples ([`Msckf::propagate_samples`]).
struct Accumulated<T: Real> {
    phi: SMatrix<T, IMU_DIM, IMU_DIM>,
    gamma: SMatrix<T, IMU_DIM, IMU_SHAPE_DIM>,
    q: SMatrix<T, IMU_DIM, IMU_DIM>,
    steps: usize,
    /// The mean, first estimate and last reading before the run's first sample taken.
    before: Option<MeanAndReading<T>>,
}

/// The parts of the state that a run of samples steps before the covariance: the IMU mean, its first estimate and
/// the last reading.
type MeanAndReading<T> = (ImuState<T>, FirstEstimate<T>, Option<ImuSample<T>>);

impl<T: Real> Accumulated<T> {
    fn identity() -> Self {
        Accumulated { phi: SMatrix::identity(), gamma: SMatrix::zeros(), q: SMatrix::zeros(), steps: 0, before: None }
    }
}

/// The MSCKF with at most `N` clones, `L` landmarks (features kept in the state, module
/// [`landmark`](super::landmark); none by default) and an error state of at most `D ≥ 22 + 6N + 3L` entries.
#[derive(Clone)]
pub struct Msckf<T: Real, const N: usize, const D: usize, const L: usize = 0> {
    pub(super) config: MsckfConfig<T>,
    pub(super) layout: Layout,
    pub(super) camera: PinholeRadTan<T>,
    pub(super) state: FilterState<T, N, D, L>,
    pub(super) ws: Workspace<T, N, D, L>,
}

impl<T: Real, const N: usize, const D: usize, const L: usize> Msckf<T, N, D, L> {
    /// A filter at `initial` (time `initial.t_ns`) with the diagonal covariance of `std`. The first IMU sample
    /// given to [`Msckf::propagate`] should be at `initial.t_ns`; a later one is held back to it. The camera model
    /// and the IMU shape, when estimated, start at `camera` and [`MsckfConfig::imu_shape`] (or the ideal IMU); their
    /// blocks need room in `D` beyond the compile-time `22 + 6N + 3L`, refused here (field `calibration blocks`)
    /// when it is missing, as are an invalid camera and a given shape that cannot be inverted.
    pub fn new(
        config: MsckfConfig<T>,
        camera: PinholeRadTan<T>,
        imu_from_cam: Isometry3<T>,
        time_offset_s: T,
        initial: ImuState<T>,
        std: &InitialStd<T>,
    ) -> Result<Self, ConfigError> {
        let () = Capacity::<N, D, L>::OK;
        config.validate()?;
        std.validate()?;
        let layout = Layout::new(config.blocks());
        if layout.dim_with(N, L) > D {
            let requirement = "an error-state capacity D of at least 22 + 6N + 3L, plus 4 for the intrinsics, 4 for \
                               the distortion, 27 for the IMU shape, 3N for a rolling shutter and 1 for its readout time";
            return Err(ConfigError { field: "calibration blocks", requirement });
        }
        camera.validate()?;
        let mut cov = SMatrix::<T, D, D>::zeros();
        let mut set = |range: core::ops::Range<usize>, s: T| {
            for i in range {
                cov[(i, i)] = s * s;
            }
        };
        set(THETA, std.orientation_rad);
        set(POS, std.position_m);
        set(VEL, std.velocity_mps);
        set(GYRO_BIAS, std.gyro_bias_rps);
        set(ACCEL_BIAS, std.accel_bias_mps2);
        if let Some(r) = layout.extrinsic_rotation.clone() {
            set(r, std.extrinsic_rotation_rad);
        }
        if let Some(r) = layout.extrinsic_translation.clone() {
            set(r, std.extrinsic_translation_m);
        }
        if let Some(i) = layout.time_offset {
            set(i..i + 1, std.time_offset_s);
        }
        if let Some(r) = layout.intrinsics.clone() {
            set(r.start..r.start + 2, std.focal_px);
            set(r.start + 2..r.end, std.principal_point_px);
        }
        if let Some(r) = layout.distortion.clone() {
            set(r.start..r.start + 2, std.radial_distortion);
            set(r.start + 2..r.end, std.tangential_distortion);
        }
        if let Some(i) = layout.readout_time {
            set(i..i + 1, std.readout_time_s);
        }
        if let Some(r) = layout.imu_shape.clone() {
            set(r.start..r.start + 9, std.gyro_shape);
            set(r.start + 9..r.start + 18, std.gyro_g_sensitivity);
            set(r.start + 18..r.end, std.accel_shape);
        }
        let imu_shape = if config.estimate_imu_shape {
            Some(config.imu_shape.unwrap_or_else(ImuShape::identity))
        } else {
            config.imu_shape
        };
        let intrinsics = layout.estimates_camera().then_some(camera);
        let mean = Estimate {
            imu: initial,
            imu_from_cam,
            time_offset_s,
            readout_time_s: config.rolling_shutter.map_or(T::zero(), |r| r.readout_time_s),
            intrinsics,
            imu_shape,
            clones: [None; N],
            landmarks: [None; L],
        };
        Ok(Msckf {
            config,
            layout,
            camera,
            state: FilterState {
                mean,
                n_clones: 0,
                n_landmarks: 0,
                last_sample: None,
                fej: FirstEstimate::of(&initial),
                cov,
                translation_gauge: nalgebra::Matrix3::zeros(),
            },
            ws: Workspace {
                work_a: SMatrix::zeros(),
                work_b: SMatrix::zeros(),
                work_c: SMatrix::zeros(),
                rows: SMatrix::zeros(),
                res: SMatrix::zeros(),
                comp_h: SMatrix::zeros(),
                comp_r: SMatrix::zeros(),
                comp_columns: (0, 0),
                comp_raw: None,
                prior: None,
                offset: SMatrix::zeros(),
                last_dx: SMatrix::zeros(),
                iteration: 0,
            },
        })
    }

    /// The settings.
    pub fn config(&self) -> &MsckfConfig<T> {
        &self.config
    }

    /// The error-state layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The camera model: the current estimate when the intrinsics or the distortion are estimated, else the one
    /// given.
    pub fn camera(&self) -> &PinholeRadTan<T> {
        self.state.mean.intrinsics.as_ref().unwrap_or(&self.camera)
    }

    /// The state (an update in progress is not part of it: read it between calls).
    pub fn state(&self) -> &FilterState<T, N, D, L> {
        &self.state
    }

    /// Restores a state read with [`Msckf::state`]; the filter then continues exactly as the one it was read
    /// from. An update in progress is dropped. A state that could not have come from this filter (see
    /// [`FilterState::check`]) is refused with what is wrong, and nothing changes.
    pub fn set_state(&mut self, state: &FilterState<T, N, D, L>) -> Result<(), &'static str> {
        let layout = &self.layout;
        state.check(|n| layout.dim(n))?;
        if state.mean.intrinsics.is_some() != layout.estimates_camera() {
            return Err("the camera model is estimated in one of the filter and the state, not in both");
        }
        if layout.imu_shape.is_some() && state.mean.imu_shape.is_none() {
            return Err("the filter estimates the IMU shape and the state has none");
        }
        let anchored = self.config.landmark_parametrization == LandmarkParametrization::AnchoredInverseDepth;
        if state.mean.landmarks.iter().flatten().any(|l| l.anchor.is_some() != anchored) {
            return Err("a landmark's parametrisation is not the filter's");
        }
        self.ws.prior = None;
        self.ws.iteration = 0;
        self.state.clone_from(state);
        Ok(())
    }

    /// The active error-state dimension.
    pub fn dim(&self) -> usize {
        self.layout.dim_with(self.state.n_clones, self.state.n_landmarks)
    }

    /// The IMU state.
    pub fn imu_state(&self) -> &ImuState<T> {
        &self.state.mean.imu
    }

    /// The estimated camera pose in the IMU frame.
    pub fn imu_from_cam(&self) -> &Isometry3<T> {
        &self.state.mean.imu_from_cam
    }

    /// The estimated time offset, s (`t_imu = t_cam + t_d`).
    pub fn time_offset_s(&self) -> T {
        self.state.mean.time_offset_s
    }

    /// The covariance of the IMU error state `[δθ, δp, δv, δb_g, δb_a]`.
    pub fn imu_covariance(&self) -> SMatrix<T, IMU_DIM, IMU_DIM> {
        let mut p = self.state.cov.fixed_view::<IMU_DIM, IMU_DIM>(0, 0).into_owned();
        let mut pos = p.fixed_view_mut::<3, 3>(POS.start, POS.start);
        pos += self.state.translation_gauge;
        p
    }

    /// The covariance of the error state: its leading `dim × dim` block ([`Msckf::dim`]) is used, the rest is
    /// zero. It is `P_r + N·Σ_t·Nᵀ`, the working covariance with the global translation's variance put back
    /// (module `gauge`).
    pub fn covariance(&self) -> SMatrix<T, D, D> {
        let mut p = self.state.cov;
        let (n, l) = (self.state.n_clones, self.translation_landmarks());
        super::gauge::add_translation_block(&self.layout, n, l, &mut p, &self.state.translation_gauge);
        p
    }

    /// The working covariance `P_r` (`dim × dim`) the filter computes with: [`Msckf::covariance`] without the
    /// variance of the global translation. Equal to it outside the position blocks.
    pub fn working_covariance(
        &self,
    ) -> nalgebra::MatrixView<'_, T, nalgebra::Dyn, nalgebra::Dyn, nalgebra::U1, nalgebra::Const<D>> {
        let dim = self.dim();
        self.state.cov.view((0, 0), (dim, dim))
    }

    /// The clones in the window, oldest first.
    pub fn clones(&self) -> impl Iterator<Item = &ClonedPose<T>> {
        self.state.mean.clones.iter().take(self.state.n_clones).flatten()
    }

    /// The number of clones.
    pub fn clone_count(&self) -> usize {
        self.state.n_clones
    }

    /// Propagates to the sample's time with the previous sample (Shelley 2014 Sec. 6.3): [`Msckf::propagate_samples`]
    /// with one sample.
    pub fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), MsckfError> {
        self.propagate_samples(core::iter::once(*sample)).1
    }

    /// Propagates through `samples` in turn (Shelley 2014 Sec. 6.3), each with the previous one; the number
    /// propagated through and, when one was refused, why (those before it are applied, it and the rest are not).
    /// The first sample after construction is taken at the state's time: one at that time only sets the
    /// readings, a later one is held back to it.
    ///
    /// The mean steps sample by sample. The covariance steps once for the whole run of samples: the IMU block's
    /// transition `Ψ = [Φ | Γ]` (Eq. (6.39), `Γ` on the estimated IMU shape, which propagation leaves as it is) and
    /// its noise are accumulated over the steps (`Φ ← Φ_k·Φ`, `Γ ← Φ_k·Γ + Γ_k`, `Q ← Φ_k·Q·Φ_kᵀ + Q_k`), then
    /// `P_II ← Ψ·P_{IS,IS}·Ψᵀ + Q` and `P_IR ← Ψ·P_{IS,R}`: the same covariance as step by step (to rounding),
    /// with the `15 × dim` rows written once per run rather than per sample.
    pub fn propagate_samples(
        &mut self,
        samples: impl IntoIterator<Item = ImuSample<T>>,
    ) -> (usize, Result<(), MsckfError>) {
        let mut acc = Accumulated::<T>::identity();
        let mut done = 0;
        let mut outcome = Ok(());
        for sample in samples {
            if let Err(e) = self.step_mean(&sample, &mut acc) {
                outcome = Err(e);
                break;
            }
            done += 1;
        }
        if acc.steps > 0 && !self.apply_accumulated(&acc) {
            // (Readings of extreme magnitude overflow the covariance: the mean goes back to where the run began.)
            if let Some(before) = acc.before {
                (self.state.mean.imu, self.state.fej, self.state.last_sample) = before;
            }
            return (0, Err(MsckfError::Numerical));
        }
        (done, outcome)
    }

    /// One step of the mean and of the accumulated transition (see [`Msckf::propagate_samples`]).
    fn step_mean(&mut self, sample: &ImuSample<T>, acc: &mut Accumulated<T>) -> Result<(), MsckfError> {
        if !sample.gyr_body_rps.iter().all(|v| v.is_finite()) {
            return Err(MsckfError::NonFinite(Input::Gyroscope));
        }
        if !sample.acc_body_mps2.iter().all(|v| v.is_finite()) {
            return Err(MsckfError::NonFinite(Input::Accelerometer));
        }
        let t_state = self.state.mean.imu.t_ns;
        let (last, first_reading) = match self.state.last_sample {
            Some(last) if sample.t_ns > last.t_ns => (last, false),
            None if sample.t_ns == t_state => (*sample, true),
            None if sample.t_ns > t_state => (ImuSample { t_ns: t_state, ..*sample }, false),
            _ => return Err(MsckfError::TimeNotIncreasing { previous_ns: t_state, t_ns: sample.t_ns }),
        };
        // A sample that is taken drops an update in progress (as every call that changes the state does); one
        // that is refused leaves everything as it was.
        self.abandon_update();
        acc.before.get_or_insert((self.state.mean.imu, self.state.fej, self.state.last_sample));
        if first_reading {
            self.state.last_sample = Some(*sample);
            return Ok(());
        }
        let imu = self.state.mean.imu;
        let g = Vector3::new(T::zero(), T::zero(), -self.config.gravity_mps2);
        let dt = duration_s(last.t_ns, sample.t_ns);
        let at = if self.config.first_estimate_jacobians { self.state.fej } else { FirstEstimate::of(&imu) };
        // The step and its transition `[Φ | Γ]`: without a shape as before it existed; with one through the
        // corrected rates (module `imu_shape`), `Γ` entering where the shape is estimated.
        let (next, phi, gamma) = match self.state.mean.imu_shape {
            None => {
                let next = propagate_mean(&imu, &last, sample, &g);
                (next, transition(&at, &next, &(sample.acc_body_mps2 - imu.accel_bias_mps2), dt, &g), None)
            }
            Some(shape) => {
                let inv = shape.inverses().ok_or(MsckfError::Numerical)?;
                let (ra, rb) = (shape.correct(&inv, &last, &imu), shape.correct(&inv, sample, &imu));
                let rates_a = (&ra.gyr_body_rps, &ra.acc_body_mps2);
                let next = propagate_rates(&imu, sample.t_ns, dt, rates_a, (&rb.gyr_body_rps, &rb.acc_body_mps2), &g);
                let (phi, gamma) = shaped_transition(&at, &next, &shape, &inv, (&ra, &rb), dt, &g);
                (next, phi, self.layout.imu_shape.is_some().then_some(gamma))
            }
        };
        let q = process_noise(&phi, &self.config.imu_noise, dt);
        let phi_acc = phi * acc.phi;
        let q_acc = phi * acc.q * phi.transpose() + q;
        let gamma_acc = gamma.map(|g| phi * acc.gamma + g);
        let finite = |v: &Vector3<T>| v.iter().all(|x| x.is_finite());
        if !(phi_acc.iter().chain(q_acc.iter()).all(|x| x.is_finite())
            && gamma_acc.is_none_or(|g| g.iter().all(|x| x.is_finite()))
            && next.world_from_body.coords.iter().all(|x| x.is_finite())
            && finite(&next.pos_world_m)
            && finite(&next.vel_world_mps))
        {
            // (Readings of extreme magnitude overflow the step; this step has changed nothing.)
            return Err(MsckfError::Numerical);
        }
        acc.phi = phi_acc;
        acc.q = q_acc;
        if let Some(g) = gamma_acc {
            acc.gamma = g;
        }
        acc.steps += 1;
        self.state.mean.imu = next;
        self.state.fej = FirstEstimate::of(&next);
        self.state.last_sample = Some(*sample);
        Ok(())
    }

    /// The covariance through the accumulated transition (see [`Msckf::propagate_samples`]); false, with nothing
    /// changed, when it is not finite.
    fn apply_accumulated(&mut self, acc: &Accumulated<T>) -> bool {
        let (phi, q) = (&acc.phi, &acc.q);
        let shape = self.layout.imu_shape.clone();
        let dim = self.dim();
        let cov = &mut self.state.cov;
        let p_ii: SMatrix<T, IMU_DIM, IMU_DIM> = cov.fixed_view::<IMU_DIM, IMU_DIM>(0, 0).into_owned();
        // P_II ← [Φ Γ]·P_{IS,IS}·[Φ Γ]ᵀ + Q (Eq. (6.39) with Ψ = [Φ_B Γ_imu]).
        let p_ii = match &shape {
            None => phi * p_ii * phi.transpose() + q,
            Some(r) => {
                let gamma = &acc.gamma;
                let p_is = cov.fixed_view::<IMU_DIM, IMU_SHAPE_DIM>(0, r.start).into_owned();
                let p_ss = cov.fixed_view::<IMU_SHAPE_DIM, IMU_SHAPE_DIM>(r.start, r.start).into_owned();
                let m = phi * p_ii + gamma * p_is.transpose();
                let a_s = phi * p_is + gamma * p_ss;
                m * phi.transpose() + a_s * gamma.transpose() + q
            }
        };
        if !p_ii.iter().all(|x| x.is_finite()) {
            return false;
        }
        if dim > IMU_DIM {
            let rest = dim - IMU_DIM;
            // work_b[0..15, 0..rest] = Φ · P_IR (+ Γ · P_SR): the new IMU rows outside the IMU block.
            let mut dst = self.ws.work_b.view_mut((0, 0), (IMU_DIM, rest));
            dst.gemm(T::one(), phi, &cov.view((0, IMU_DIM), (IMU_DIM, rest)), T::zero());
            if let Some(r) = &shape {
                dst.gemm(T::one(), &acc.gamma, &cov.view((r.start, IMU_DIM), (IMU_SHAPE_DIM, rest)), T::one());
            }
            if !dst.iter().all(|x| x.is_finite()) {
                return false;
            }
            for j in 0..rest {
                for i in 0..IMU_DIM {
                    let v = self.ws.work_b[(i, j)];
                    cov[(i, IMU_DIM + j)] = v;
                    cov[(IMU_DIM + j, i)] = v;
                }
            }
        }
        cov.fixed_view_mut::<IMU_DIM, IMU_DIM>(0, 0).copy_from(&((p_ii + p_ii.transpose()) * c::<T>(0.5)));
        true
    }

    /// Clones the current IMU pose (Eqs. (6.45)–(6.46)), with the time-offset column when `t_d` is estimated. The
    /// new block goes after the last clone, before the landmarks.
    pub fn augment(&mut self, id: u64) -> Result<(), MsckfError> {
        if self.state.n_clones == N {
            return Err(MsckfError::WindowFull { capacity: N });
        }
        self.abandon_update();
        // Once a frame, before the new block: the global translation's variance out of `P_r` (module `gauge`).
        self.extract_translation_gauge();
        let new = self.layout.dim(self.state.n_clones);
        let dim = self.dim();
        let n = self.layout.clone_dim;
        insert_block(&mut self.state.cov, dim, new, n);
        // (The new block's rows and columns are zero: J·P over all of them is the new rows, overwritten below
        // in the new block by J·P·Jᵀ.)
        let dim = dim + n;
        let imu = self.state.mean.imu;
        // J: clone θ = θ, clone p = p (and clone v = v), + (ω_w, v, a_w)·δt_d: the IMU's rows 0..n, which are θ,
        // p, v in this order.
        let (rate_body, accel_body) = self.corrected_last_sample();
        let omega_world = imu.world_from_body * rate_body;
        let accel_world = imu.world_from_body * accel_body - Vector3::z() * self.config.gravity_mps2;
        let v = imu.vel_world_mps;
        let d_td = |k: usize| match k {
            0..3 => omega_world[k],
            3..6 => v[k - 3],
            _ => accel_world[k - 6],
        };
        let cov = &mut self.state.cov;
        let work = &mut self.ws.work_b;
        // Rows of the new block: J·P (n × dim).
        for j in 0..dim {
            for k in 0..n {
                let mut s = cov[(k, j)];
                if let Some(td) = self.layout.time_offset {
                    s += d_td(k) * cov[(td, j)];
                }
                work[(k, j)] = s;
            }
        }
        for k in 0..n {
            for j in 0..dim {
                cov[(new + k, j)] = work[(k, j)];
                cov[(j, new + k)] = work[(k, j)];
            }
        }
        // (The IMU's columns 0..n and the time offset's are before `new`: unmoved.)
        // J·P·Jᵀ (n × n) = (J·P)·Jᵀ.
        for a in 0..n {
            for b in 0..n {
                let mut s = work[(a, b)];
                if let Some(td) = self.layout.time_offset {
                    s += work[(a, td)] * d_td(b);
                }
                cov[(new + a, new + b)] = s;
            }
        }
        for a in 0..n {
            for b in 0..a {
                let m = (cov[(new + a, new + b)] + cov[(new + b, new + a)]) * c::<T>(0.5);
                cov[(new + a, new + b)] = m;
                cov[(new + b, new + a)] = m;
            }
        }
        let pose = Isometry3::from_parts(Translation3::from(imu.pos_world_m), imu.world_from_body);
        // The clone's first estimate is the IMU state's at this time (an update may have run since the
        // propagation), so that both are linearised at the same point.
        let fej = &self.state.fej;
        let first = Isometry3::from_parts(Translation3::from(fej.pos_world_m), fej.world_from_body);
        self.state.mean.clones[self.state.n_clones] = Some(ClonedPose {
            id,
            t_ns: imu.t_ns,
            world_from_body: pose,
            first_estimate: first,
            vel_world_mps: v,
            rate_body_rps: rate_body,
        });
        self.state.n_clones += 1;
        Ok(())
    }

    /// Removes the oldest clone from the state and covariance (Sec. 6.6). No-op without clones.
    /// Anchored landmarks of that clone move to the newest clone first (module
    /// [`landmark`](super::landmark)); returns how many moved and how many could not and were marginalised.
    pub fn marginalize_oldest(&mut self) -> AnchorChanges {
        let n = self.state.n_clones;
        if n == 0 {
            return AnchorChanges::default();
        }
        self.abandon_update();
        // Anchored landmarks of the oldest clone move to the newest first (module `landmark`).
        let changes = self.reanchor_from_oldest();
        let dim = self.dim();
        remove_block(&mut self.state.cov, dim, self.layout.clones_start, self.layout.clone_dim);
        let clones = &mut self.state.mean.clones;
        clones.copy_within(1..n, 0);
        clones[n - 1] = None;
        self.state.n_clones -= 1;
        changes
    }

    /// The estimated body rate `ω̂` at the last sample (zero before the first): `ω_m − b̂_g`, or through the IMU
    /// shape (Eq. (6.8)).
    pub fn body_rate(&self) -> Vector3<T> {
        self.corrected_last_sample().0
    }

    /// The last sample corrected with the estimates (zero before the first), `(ω̂, â)` in the body frame: `ω_m −
    /// b̂_g`, `a_m − b̂_a`, or through the IMU shape (Eqs. (6.8), (6.18)).
    fn corrected_last_sample(&self) -> (Vector3<T>, Vector3<T>) {
        let imu = &self.state.mean.imu;
        let Some(last) = self.state.last_sample else {
            return (Vector3::zeros(), Vector3::zeros());
        };
        match self.state.mean.imu_shape.and_then(|m| m.inverses().map(|inv| (m, inv))) {
            Some((shape, inv)) => {
                let s = shape.correct(&inv, &last, imu);
                (s.gyr_body_rps, s.acc_body_mps2)
            }
            None => (last.gyr_body_rps - imu.gyro_bias_rps, last.acc_body_mps2 - imu.accel_bias_mps2),
        }
    }

    /// The rolling shutter's readout time `t_r`: the estimate when it is estimated, the value given, or 0 for a
    /// global shutter, s.
    pub fn readout_time_s(&self) -> T {
        self.state.mean.readout_time_s
    }

    /// The IMU's shape matrices: the estimate when they are estimated, those given, or `None` for the ideal IMU.
    pub fn imu_shape(&self) -> Option<&ImuShape<T>> {
        self.state.mean.imu_shape.as_ref()
    }

    pub(super) fn clone_index(&self, id: u64) -> Option<usize> {
        self.clones().position(|c| c.id == id)
    }
}
