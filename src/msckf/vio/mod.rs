//! [`Vio`]: the MSCKF as one estimator, `VioConfig → VioState → propagate / update_frame → FrameReport`, no_std,
//! fixed capacity (`N` clones, error state `D ≥ 22 + 6N`, `M` feature tracks), no allocation. It owns what a
//! caller used to drive by hand: the IMU buffer, the window policy, the track table, the iterated update, the
//! zero-velocity update and all scratch. The firmware, the CLI and Python run this same type.
//!
//! Policy (Shelley 2014 Sec. 6.5.1, 6.6, in OpenVINS's order), at each image:
//! 1. propagate through the buffered IMU samples to `t_img = t_cam + t̂_d` (the last step interpolated);
//! 2. a frame detected as a standstill ([`ZeroVelocityConfig`]) gets a zero-velocity update;
//! 3. the image's clone is added and its pixels appended to their tracks;
//! 4. once the window holds more than [`VioConfig::window`] clones (or [`VioConfig::first_update_clones`]), the
//!    tracks not seen in this image (lost) and those that include the oldest clone (forced) are used in one stacked
//!    update if they have at least [`VioConfig::min_track_length`] observations, at most
//!    [`VioConfig::max_tracks_per_update`] of them (the rest carried to the next image, forced ones losing their
//!    oldest observation), and an update whose correction is large is relinearised ([`VioConfig::iteration`]);
//! 5. the oldest clone is marginalised when the window is over-full.
//!
//! Transactional: a call that returns an error has changed nothing (inputs are checked before anything moves).
//!
//! ```
//! use liefuse::imu::ImuSample;
//! use liefuse::msckf::propagation::ImuState;
//! use liefuse::msckf::vio::{FeatureObservation, Frame, Vio, VioConfig, VioError, VioStart};
//! use liefuse::nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};
//!
//! // 8 clones (a window of 7), error state 22 + 6·8 = 70, 64 tracks; f32 works the same way.
//! let config = VioConfig::<f64> { window: 7, ..VioConfig::default() };
//! let imu = ImuState {
//!     t_ns: 0,
//!     world_from_body: UnitQuaternion::identity(),
//!     pos_world_m: Vector3::zeros(),
//!     vel_world_mps: Vector3::zeros(),
//!     gyro_bias_rps: Vector3::zeros(),
//!     accel_bias_mps2: Vector3::zeros(),
//! };
//! let start = VioStart { imu, imu_from_cam: Isometry3::identity(), time_offset_s: 0.0 };
//! let mut vio = Box::new(Vio::<f64, 8, 70, 64>::new(config, &start)?);
//! let at_rest = |t_ns| ImuSample { t_ns, gyr_body_rps: Vector3::zeros(), acc_body_mps2: Vector3::new(0.0, 0.0, 9.81) };
//! let pixels = [FeatureObservation { feature_id: 7, uv_px: Vector2::new(320.0, 240.0) }];
//! for k in 0..=50 {
//!     vio.propagate(&at_rest(k * 2_500_000))?; // 400 Hz
//! }
//! let report = vio.update_frame(&Frame { t_cam_ns: 100_000_000, observations: &pixels })?;
//! assert_eq!(report.clone_id, 0);
//! assert_eq!(vio.imu_state().t_ns, 100_000_000);
//! // Time going backwards is refused, and nothing changes.
//! assert!(matches!(vio.propagate(&at_rest(0)), Err(VioError::ImuTimeNotIncreasing { .. })));
//! # Ok::<(), VioError>(())
//! ```

mod config;
mod standstill;
mod types;

pub use config::{VioConfig, VioError, VioStart, ZeroVelocityConfig};
pub use standstill::detect_standstill;
pub use types::{FeatureObservation, Frame, FrameReport, LandmarkReport, PolicyState, Standstill, Track, VioState};

use nalgebra::{Isometry3, Vector2, Vector3};

use super::filter::{Input, Msckf, MsckfError, TrackObservation, UpdateStats};
use super::layout::Capacity;
use super::propagation::ImuState;
use crate::imu::{duration_s, ns_from_s, ImuSample};
use crate::Real;

/// IMU samples the estimator buffers (those not yet propagated, and those since the last image for the standstill
/// detector): 1.28 s at 400 Hz. When it is full the oldest sample is propagated through at once.
pub const IMU_BUFFER: usize = 512;

/// The MSCKF estimator with at most `N` clones, `M` tracks, `L` landmarks (none by default; see
/// [`VioConfig::max_landmarks`]) and an error state of at most `D ≥ 22 + 6N + 3L` entries.
#[derive(Clone)]
pub struct Vio<T: Real, const N: usize, const D: usize, const M: usize, const L: usize = 0> {
    config: VioConfig<T>,
    msckf: Msckf<T, N, D, L>,
    policy: PolicyState<T, N, M>,
    /// [`VioConfig::max_imu_interval_s`] in ns (derived once).
    max_imu_interval_ns: i64,
}

impl<T: Real, const N: usize, const D: usize, const M: usize, const L: usize> Vio<T, N, D, M, L> {
    /// An estimator at `start` with the configured initial covariance.
    pub fn new(config: VioConfig<T>, start: &VioStart<T>) -> Result<Self, VioError> {
        let () = Capacity::<N, D, L>::OK;
        config.validate(N)?;
        if config.max_landmarks > L {
            let requirement = "at most the estimator's landmark capacity L";
            return Err(VioError::Config(crate::ConfigError { field: "max_landmarks", requirement }));
        }
        let msckf = Msckf::new(
            config.msckf,
            config.camera,
            start.imu_from_cam,
            start.time_offset_s,
            start.imu,
            &config.initial_std,
        )?;
        let seconds = nalgebra::try_convert::<T, f64>(config.max_imu_interval_s).unwrap_or(0.0);
        let max_imu_interval_ns = ns_from_s(seconds).unwrap_or(0);
        Ok(Vio { config, msckf, policy: PolicyState::default(), max_imu_interval_ns })
    }

    /// An estimator that continues from `state` (read with [`Vio::state`]).
    pub fn with_state(config: VioConfig<T>, state: &VioState<T, N, D, M, L>) -> Result<Self, VioError> {
        let start = VioStart {
            imu: state.filter.mean.imu,
            imu_from_cam: state.filter.mean.imu_from_cam,
            time_offset_s: state.filter.mean.time_offset_s,
        };
        let mut vio = Self::new(config, &start)?;
        vio.set_state(state)?;
        Ok(vio)
    }

    /// The state (a copy: it is large).
    pub fn state(&self) -> VioState<T, N, D, M, L> {
        VioState { filter: self.msckf.state().clone(), policy: self.policy.clone() }
    }

    /// Restores a state read with [`Vio::state`]. A state that could not have come from this estimator (counts
    /// beyond the capacities, a non-finite value, a covariance that is not symmetric…: see
    /// [`FilterState::check`](super::state::FilterState::check) and [`PolicyState::check`]) is refused with
    /// [`VioError::InvalidState`], and nothing changes.
    pub fn set_state(&mut self, state: &VioState<T, N, D, M, L>) -> Result<(), VioError> {
        state.policy.check().map_err(VioError::InvalidState)?;
        let layout = self.msckf.layout().clone();
        state.filter.check(|n| layout.dim(n)).map_err(VioError::InvalidState)?;
        if state.filter.mean.clones.iter().flatten().any(|c| c.id >= state.policy.next_clone_id) {
            return Err(VioError::InvalidState("a clone's id is not below next_clone_id"));
        }
        self.msckf.set_state(&state.filter).map_err(VioError::InvalidState)?;
        self.policy.clone_from(&state.policy);
        Ok(())
    }

    /// The settings.
    pub fn config(&self) -> &VioConfig<T> {
        &self.config
    }

    /// The filter underneath (read-only: estimates, covariance, clones).
    pub fn filter(&self) -> &Msckf<T, N, D, L> {
        &self.msckf
    }

    /// The IMU state at the last image (or the start).
    pub fn imu_state(&self) -> &ImuState<T> {
        self.msckf.imu_state()
    }

    /// The estimated camera pose in the IMU frame.
    pub fn imu_from_cam(&self) -> &Isometry3<T> {
        self.msckf.imu_from_cam()
    }

    /// The estimated time offset, s.
    pub fn time_offset_s(&self) -> T {
        self.msckf.time_offset_s()
    }

    /// The image's time on the IMU clock with the current time-offset estimate, ns.
    pub fn image_time_ns(&self, t_cam_ns: i64) -> i64 {
        let offset = ns_from_s(nalgebra::try_convert::<T, f64>(self.time_offset_s()).unwrap_or(0.0)).unwrap_or(0);
        t_cam_ns.saturating_add(offset)
    }

    /// Buffers one IMU sample (time strictly after the previous one, readings finite). Samples are propagated
    /// through when an image needs them, or at once when the buffer is full.
    pub fn propagate(&mut self, sample: &ImuSample<T>) -> Result<(), VioError> {
        if !sample.gyr_body_rps.iter().all(|v| v.is_finite()) {
            return Err(VioError::Filter(MsckfError::NonFinite(Input::Gyroscope)));
        }
        if !sample.acc_body_mps2.iter().all(|v| v.is_finite()) {
            return Err(VioError::Filter(MsckfError::NonFinite(Input::Accelerometer)));
        }
        let p = &self.policy;
        let previous_ns = if p.n_imu > 0 {
            p.imu[p.n_imu - 1].t_ns
        } else {
            self.msckf.state().last_sample.map_or(self.msckf.imu_state().t_ns - 1, |s| s.t_ns)
        };
        if sample.t_ns <= previous_ns {
            return Err(VioError::ImuTimeNotIncreasing { previous_ns, t_ns: sample.t_ns });
        }
        let c = &self.config;
        if sample.gyr_body_rps.iter().any(|v| v.abs() > c.max_gyro_rps) {
            return Err(VioError::Saturated(Input::Gyroscope));
        }
        if sample.acc_body_mps2.iter().any(|v| v.abs() > c.max_acc_mps2) {
            return Err(VioError::Saturated(Input::Accelerometer));
        }
        if sample.t_ns.saturating_sub(previous_ns) > self.max_imu_interval_ns {
            return Err(VioError::ImuGap { previous_ns, t_ns: sample.t_ns });
        }
        if self.policy.n_imu == IMU_BUFFER {
            if self.policy.imu_applied == 0 {
                let oldest = self.policy.imu[0];
                self.msckf.propagate(&oldest).map_err(VioError::Filter)?;
            } else {
                self.policy.imu_applied -= 1;
            }
            self.policy.imu.copy_within(1..IMU_BUFFER, 0);
            self.policy.n_imu -= 1;
        }
        let p = &mut self.policy;
        p.imu[p.n_imu] = *sample;
        p.n_imu += 1;
        Ok(())
    }

    /// Processes one image (module documentation): propagation to it, the standstill check, its clone, the
    /// update and the marginalisation. The IMU samples up to the first one after the image must have been given.
    pub fn update_frame(&mut self, frame: &Frame<'_, T>) -> Result<FrameReport, VioError> {
        self.check_pixels(frame)?;
        let t_img_ns = self.image_time_ns(frame.t_cam_ns);
        if self.policy.propagated_to_ns != Some(t_img_ns) {
            self.check_time(t_img_ns)?;
        }
        let mut report = FrameReport { t_img_ns, ..FrameReport::default() };
        let still = self.standstill(frame, t_img_ns);
        self.propagate_to(t_img_ns)?;
        self.policy.propagated_to_ns = None;
        report.standstill = match (self.config.zero_velocity, still) {
            (None, _) => Standstill::NotTested,
            (Some(_), None) if self.policy.n_previous == 0 => Standstill::NotTested,
            (Some(_), None) => Standstill::Moving,
            (Some(zv), Some(gyro)) => match self.msckf.zero_velocity_update(zv.velocity_std_mps, Some(gyro)) {
                Ok(true) => Standstill::Applied,
                Ok(false) | Err(MsckfError::Numerical) => Standstill::Refused,
                Err(e) => return Err(VioError::Filter(e)),
            },
        };
        self.keep_pixels(frame);
        // The image's clone first, then one stacked update, then the oldest clone out (as OpenVINS orders it, so
        // that a window of 11 clones updates over 12 poses and a track's newest pixel is used).
        let clone_id = self.policy.next_clone_id;
        self.policy.next_clone_id += 1;
        report.clone_id = clone_id;
        self.msckf.augment(clone_id).map_err(VioError::Filter)?;
        report.observations_dropped = self.append(frame, clone_id);
        let full = self.msckf.clone_count() > self.config.window;
        let default_first = if self.config.msckf.estimate_imu_shape { 5 } else { self.config.window + 1 };
        let first_update = self.config.first_update_clones.unwrap_or(default_first).min(self.config.window + 1);
        if full || self.msckf.clone_count() >= first_update {
            self.select(clone_id, &mut report);
            let existing = self.msckf.landmark_count();
            self.initialize_landmarks(clone_id, &mut report)?;
            let rejected = self.update(frame, clone_id, existing, &mut report)?;
            self.marginalize_landmarks(frame, &rejected, &mut report);
            if full {
                let moved = self.msckf.marginalize_oldest();
                report.marginalized = true;
                report.landmarks.reanchored = moved.moved;
                report.landmarks.lost += moved.dropped;
                report.landmarks.count = self.msckf.landmark_count();
            }
        }
        self.trim_imu();
        Ok(report)
    }

    /// Propagates through the buffered IMU samples to the image taken at `t_cam_ns` (camera clock), as
    /// [`Vio::update_frame`] does first; a caller that times the update alone calls it before. Returns the image's
    /// IMU-clock time.
    pub fn propagate_to_image(&mut self, t_cam_ns: i64) -> Result<i64, VioError> {
        let t_img_ns = self.image_time_ns(t_cam_ns);
        if self.policy.propagated_to_ns == Some(t_img_ns) {
            return Ok(t_img_ns);
        }
        self.check_time(t_img_ns)?;
        self.propagate_to(t_img_ns)?;
        self.policy.propagated_to_ns = Some(t_img_ns);
        Ok(t_img_ns)
    }

    /// Checks an image's pixels before anything changes.
    fn check_pixels(&self, frame: &Frame<'_, T>) -> Result<(), VioError> {
        for (i, o) in frame.observations.iter().enumerate() {
            if !o.uv_px.iter().all(|v| v.is_finite()) {
                return Err(VioError::NonFinitePixel { feature_id: o.feature_id });
            }
            if frame.observations[..i].iter().any(|p| p.feature_id == o.feature_id) {
                return Err(VioError::DuplicateFeature { feature_id: o.feature_id });
            }
        }
        Ok(())
    }

    /// Checks that an image at `t_img_ns` (IMU clock) is after the estimate and that the IMU is ahead of it.
    fn check_time(&self, t_img_ns: i64) -> Result<(), VioError> {
        let state_ns = self.msckf.imu_state().t_ns;
        if t_img_ns <= state_ns {
            return Err(VioError::FrameNotAfterState { t_img_ns, state_ns });
        }
        let p = &self.policy;
        let latest_ns = (p.n_imu > 0).then(|| p.imu[p.n_imu - 1].t_ns);
        if latest_ns.is_none_or(|l| l <= t_img_ns) {
            return Err(VioError::ImuNotAhead { t_img_ns, latest_ns });
        }
        Ok(())
    }

    /// Propagates through the buffered samples up to `t_img_ns`, the last step to it by interpolation.
    fn propagate_to(&mut self, t_img_ns: i64) -> Result<(), VioError> {
        let p = &mut self.policy;
        let (from, n) = (p.imu_applied, p.n_imu);
        let to = from + p.imu[from..n].partition_point(|s| s.t_ns <= t_img_ns);
        // The last step to the image by interpolation, when the samples stop short of it; one run of samples
        // for the covariance ([`Msckf::propagate_samples`]).
        let reaches = if to > from { p.imu[to - 1].t_ns } else { self.msckf.imu_state().t_ns };
        let interpolated = (reaches < t_img_ns && to < n).then(|| {
            let next = p.imu[to];
            let last = if to > from { p.imu[to - 1] } else { self.msckf.state().last_sample.unwrap_or(next) };
            last.interpolate(&next, t_img_ns)
        });
        let (done, outcome) = self.msckf.propagate_samples(p.imu[from..to].iter().copied().chain(interpolated));
        p.imu_applied += done.min(to - from);
        outcome.map_err(VioError::Filter)
    }

    /// After an image: keeps, of the samples propagated through, only the last (the standstill detector of the
    /// next image starts from it).
    fn trim_imu(&mut self) {
        let p = &mut self.policy;
        if p.imu_applied > 1 {
            let drop = p.imu_applied - 1;
            p.imu.copy_within(drop..p.n_imu, 0);
            p.n_imu -= drop;
            p.imu_applied = 1;
        }
    }

    /// The IMU samples of the standstill test: from the last one before the previous image through the first one
    /// after this image (`t_img` on the IMU clock).
    fn standstill_samples(&self, t_img_ns: i64) -> &[ImuSample<T>] {
        let p = &self.policy;
        let after = p.imu[..p.n_imu].iter().position(|s| s.t_ns > t_img_ns).unwrap_or(p.n_imu.saturating_sub(1));
        &p.imu[..(after + 1).min(p.n_imu)]
    }

    /// The standstill detector (see [`ZeroVelocityConfig`]) over the IMU samples of the test (the front of the
    /// buffer through the first sample after the image: the last one before the previous image on), and for a
    /// standstill its gyro-bias measurement: the mean reading and its σ (`σ_g²/T` and the residual rate).
    fn standstill(&self, frame: &Frame<'_, T>, t_img_ns: i64) -> Option<(Vector3<T>, T)> {
        let zv = self.config.zero_velocity?;
        if self.policy.n_previous == 0 {
            return None;
        }
        let previous = &self.policy.previous[..self.policy.n_previous];
        let imu = self.standstill_samples(t_img_ns);
        let m = &self.config.msckf;
        let mean = detect_standstill::<T, M>(previous, frame.observations, imu, m.pixel_noise_px, &m.imu_noise, &zv)?;
        // (The detector needs at least two samples spanning a positive time.)
        let span: T = duration_s(imu[0].t_ns, imu[imu.len() - 1].t_ns);
        let g = m.imu_noise.gyro_noise_density;
        Some((mean, (g * g / span + zv.rate_std_rps * zv.rate_std_rps).sqrt()))
    }

    /// Keeps the image's pixels, sorted by feature id, for the next standstill test.
    fn keep_pixels(&mut self, frame: &Frame<'_, T>) {
        if self.config.zero_velocity.is_none() {
            return;
        }
        let p = &mut self.policy;
        let n = frame.observations.len().min(M);
        p.previous[..n].copy_from_slice(&frame.observations[..n]);
        p.previous[..n].sort_unstable_by_key(|o| o.feature_id);
        p.n_previous = n;
    }

    /// Appends the image's pixels to their open tracks (a new track for a new id); returns the observations that
    /// found no room.
    fn append(&mut self, frame: &Frame<'_, T>, clone_id: u64) -> usize {
        let p = &mut self.policy;
        // The open tracks by feature id, for a binary search per observation (the tracks are scattered in memory;
        // a linear scan per observation touched every one of them). A new track needs no entry: an image names a
        // feature once.
        let mut open = [(0u64, 0u32); M];
        let mut n_open = 0;
        for (k, t) in p.tracks[..p.n_tracks].iter().enumerate() {
            if !t.closed {
                open[n_open] = (t.feature_id, k as u32);
                n_open += 1;
            }
        }
        let open = &mut open[..n_open];
        open.sort_unstable_by_key(|e| e.0);
        let mut dropped = 0;
        for o in frame.observations {
            // A landmark's pixel goes to its update, not to a track.
            if self.msckf.landmark_index(o.feature_id).is_some() {
                continue;
            }
            let obs = TrackObservation { clone_id, uv_px: o.uv_px };
            let found = open.binary_search_by_key(&o.feature_id, |e| e.0).ok().map(|i| open[i].1 as usize);
            if let Some(t) = found.map(|k| &mut p.tracks[k]) {
                if t.len < N {
                    t.observations[t.len] = obs;
                    t.len += 1;
                } else {
                    dropped += 1;
                }
            } else if p.n_tracks < M {
                let t = &mut p.tracks[p.n_tracks];
                t.feature_id = o.feature_id;
                t.closed = false;
                t.len = 1;
                t.observations[0] = obs;
                p.n_tracks += 1;
            } else {
                dropped += 1;
            }
        }
        dropped
    }

    /// Chooses the tracks of this image's update and moves them to the front of the table, in feature-id order;
    /// `report.stats.tracks` is set to their number. Tracks shorter than `min_track_length` that are lost or
    /// forced are dropped; the tracks over `max_tracks_per_update` are carried.
    fn select(&mut self, clone_id: u64, report: &mut FrameReport) {
        let oldest = self.msckf.clones().next().map(|c| c.id);
        let min_len = self.config.min_track_length;
        let p = &mut self.policy;
        // Lost (not seen in this image) and forced (includes the oldest clone) tracks are due.
        let due = |t: &Track<T, N>| {
            let lost = t.observations[t.len - 1].clone_id != clone_id;
            lost || Some(t.observations[0].clone_id) == oldest
        };
        // Drop the due tracks that are too short; close the lost ones.
        let mut k = 0;
        while k < p.n_tracks {
            let t = &mut p.tracks[k];
            if t.observations[t.len - 1].clone_id != clone_id {
                t.closed = true;
            }
            if due(&p.tracks[k]) && p.tracks[k].len < min_len {
                p.n_tracks -= 1;
                p.tracks.swap(k, p.n_tracks);
            } else {
                k += 1;
            }
        }
        // Due tracks to the front.
        let mut n_due = 0;
        for k in 0..p.n_tracks {
            if due(&p.tracks[k]) {
                p.tracks.swap(k, n_due);
                n_due += 1;
            }
        }
        let mut n_used = n_due;
        if let Some(limit) = self.config.max_tracks_per_update.filter(|l| *l < n_due) {
            // Forced before lost, longer before shorter, then by id.
            let forced = |t: &Track<T, N>| Some(t.observations[0].clone_id) == oldest;
            p.tracks[..n_due].sort_unstable_by_key(|t| (!forced(t), usize::MAX - t.len, t.feature_id));
            n_used = limit;
            for t in &mut p.tracks[limit..n_due] {
                if forced(t) {
                    t.observations.copy_within(1..t.len, 0);
                    t.len -= 1;
                    report.tracks_truncated += 1;
                }
            }
            report.tracks_carried = n_due - limit;
        }
        p.tracks[..n_used].sort_unstable_by_key(|t| t.feature_id);
        report.stats.tracks = n_used;
    }

    /// Makes landmarks of the tracks of this update that reach the oldest clone and are still seen, while
    /// [`VioConfig::max_landmarks`] allows (before the update: their null-space part then joins it as any track's).
    fn initialize_landmarks(&mut self, clone_id: u64, report: &mut FrameReport) -> Result<(), VioError> {
        if self.config.max_landmarks == 0 {
            return Ok(());
        }
        let oldest = self.msckf.clones().next().map(|c| c.id);
        for t in &self.policy.tracks[..report.stats.tracks] {
            if self.msckf.landmark_count() >= self.config.max_landmarks {
                break;
            }
            let obs = &t.observations[..t.len];
            let spans_window = Some(obs[0].clone_id) == oldest && obs[t.len - 1].clone_id == clone_id;
            if spans_window && self.msckf.initialize_landmark(t.feature_id, obs).map_err(VioError::Filter)? {
                report.landmarks.initialized += 1;
            }
        }
        Ok(())
    }

    /// The stacked update over the first `report.stats.tracks` tracks and this image's pixels of the first
    /// `existing` landmarks (iterated while its correction is large); the tracks then leave the table. Returns the
    /// landmarks whose pixel the gate refused (ids, 0 after the last).
    fn update(
        &mut self,
        frame: &Frame<'_, T>,
        clone_id: u64,
        existing: usize,
        report: &mut FrameReport,
    ) -> Result<([u64; L], usize), VioError> {
        let n_used = core::mem::take(&mut report.stats.tracks);
        // This image's landmark pixels (those initialised in this image have theirs in their track), the oldest
        // landmarks first, at most `max_landmark_updates` of them.
        let mut seen = [(0usize, 0u64, Vector2::<T>::zeros()); L];
        let mut n_seen = 0;
        for o in frame.observations {
            if let Some(j) = self.msckf.landmark_index(o.feature_id).filter(|&j| j < existing) {
                if n_seen < L {
                    seen[n_seen] = (j, o.feature_id, o.uv_px);
                    n_seen += 1;
                }
            }
        }
        seen[..n_seen].sort_unstable_by_key(|s| s.0);
        let n_pixels = self.config.max_landmark_updates.map_or(n_seen, |k| k.min(n_seen));
        report.landmarks.skipped = n_seen - n_pixels;
        let mut pixels = [(0u64, Vector2::<T>::zeros()); L];
        for (p, s) in pixels.iter_mut().zip(&seen[..n_pixels]) {
            *p = (s.1, s.2);
        }
        let mut refused = ([0u64; L], 0usize);
        if n_used == 0 && n_pixels == 0 {
            return Ok(refused);
        }
        let mut accepted = [false; M];
        let mut pixel_used = [false; L];
        let mut stats = UpdateStats::default();
        self.msckf.begin_update();
        let mut result = Ok(());
        for (k, t) in self.policy.tracks[..n_used].iter().enumerate() {
            match self.msckf.add_track(&t.observations[..t.len], &mut stats) {
                Ok(used) => accepted[k] = used,
                Err(e) => {
                    result = Err(VioError::Filter(e));
                    break;
                }
            }
        }
        for (k, &(id, uv_px)) in pixels[..n_pixels].iter().enumerate() {
            if result.is_err() {
                break;
            }
            match self.msckf.add_landmark_observation(id, &TrackObservation { clone_id, uv_px }) {
                Ok(true) => {
                    pixel_used[k] = true;
                    report.landmarks.updated += 1;
                }
                Ok(false) => {
                    refused.0[refused.1] = id;
                    refused.1 += 1;
                    report.landmarks.rejected += 1;
                }
                Err(e) => result = Err(VioError::Filter(e)),
            }
        }
        if result.is_ok() {
            loop {
                report.passes = self.msckf.update_pass() + 1;
                match self.msckf.finish_iteration(&self.config.iteration) {
                    Ok(true) => break,
                    Err(MsckfError::Numerical) => {
                        report.update_discarded = true;
                        break;
                    }
                    Ok(false) => {
                        // Relinearise the tracks of the first pass at the new estimate.
                        self.msckf.begin_update();
                        let mut pass_stats = UpdateStats::default();
                        for (k, t) in self.policy.tracks[..n_used].iter().enumerate() {
                            if accepted[k] {
                                if let Err(e) = self.msckf.add_track(&t.observations[..t.len], &mut pass_stats) {
                                    result = Err(VioError::Filter(e));
                                    break;
                                }
                            }
                        }
                        for (k, &(id, uv_px)) in pixels[..n_pixels].iter().enumerate() {
                            if pixel_used[k] && result.is_ok() {
                                let o = TrackObservation { clone_id, uv_px };
                                if let Err(e) = self.msckf.add_landmark_observation(id, &o) {
                                    result = Err(VioError::Filter(e));
                                }
                            }
                        }
                        if result.is_err() {
                            break;
                        }
                    }
                    Err(e) => {
                        result = Err(VioError::Filter(e));
                        break;
                    }
                }
            }
        }
        if result.is_err() {
            self.msckf.abandon_update();
        }
        report.stats = stats;
        // The used tracks leave the table.
        let p = &mut self.policy;
        p.tracks.copy_within(n_used..p.n_tracks, 0);
        p.n_tracks -= n_used;
        result.map(|()| refused)
    }

    /// Marginalises the landmarks this image did not see and those whose pixel was refused
    /// [`VioConfig::landmark_refusals`] times in a row.
    fn marginalize_landmarks(&mut self, frame: &Frame<'_, T>, refused: &([u64; L], usize), report: &mut FrameReport) {
        let refused = &refused.0[..refused.1];
        let ids = self.msckf.landmarks().map(|l| l.feature_id);
        let mut all = [0u64; L];
        let n = all.iter_mut().zip(ids).map(|(slot, id)| *slot = id).count();
        for &id in &all[..n] {
            let was_refused = refused.contains(&id);
            if self.msckf.count_refusal(id, was_refused) >= self.config.landmark_refusals {
                self.msckf.marginalize_landmark(id);
                report.landmarks.dropped += 1;
            }
        }
        let mut j = 0;
        while j < self.msckf.landmark_count() {
            let id = self.msckf.landmarks().nth(j).map_or(0, |l| l.feature_id);
            if frame.observations.iter().any(|o| o.feature_id == id) {
                j += 1;
            } else {
                self.msckf.marginalize_landmark(id);
                report.landmarks.lost += 1;
            }
        }
        report.landmarks.count = self.msckf.landmark_count();
    }
}
