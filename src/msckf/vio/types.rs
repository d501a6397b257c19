//! What goes in and out of the estimator: images, reports, and its state (the track table and buffers).

use nalgebra::Vector2;

use super::super::filter::{TrackObservation, UpdateStats};
use super::super::state::FilterState;
use super::IMU_BUFFER;
use crate::imu::ImuSample;
use crate::Real;

/// One observation of a feature in an image.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FeatureObservation<T: Real> {
    /// Identifier of the feature (of its track).
    pub feature_id: u64,
    /// Distorted pixel coordinates `(u, v)`.
    pub uv_px: Vector2<T>,
}

impl<T: Real> Default for FeatureObservation<T> {
    fn default() -> Self {
        FeatureObservation { feature_id: 0, uv_px: Vector2::zeros() }
    }
}

impl<T: Real, const N: usize> Default for Track<T, N> {
    fn default() -> Self {
        Track { feature_id: 0, closed: false, len: 0, observations: [TrackObservation::default(); N] }
    }
}

/// The observations of one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame<'a, T: Real> {
    /// Time of the image, ns (camera clock: `t_imu = t_cam + t_d`).
    pub t_cam_ns: i64,
    /// Its observations, each feature at most once.
    pub observations: &'a [FeatureObservation<T>],
}

/// What the standstill detector decided for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Standstill {
    /// Zero-velocity updates are off, or this is the first image.
    #[default]
    NotTested,
    /// The camera or the IMU moved.
    Moving,
    /// A standstill, and its zero-velocity update was applied.
    Applied,
    /// A standstill by the detector, but the χ² gate refused `v = 0` (or the update failed numerically).
    Refused,
}

/// What one image did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct FrameReport {
    /// The image's time on the IMU clock (its clone's), ns.
    pub t_img_ns: i64,
    /// The id of its clone.
    pub clone_id: u64,
    /// The update's track counts (zero when none ran).
    pub stats: UpdateStats,
    /// Passes of the update (0: none ran; above 1: relinearised).
    pub passes: usize,
    /// Whether the update was discarded because the covariance lost positive definiteness.
    pub update_discarded: bool,
    /// The standstill detector's decision.
    pub standstill: Standstill,
    /// Tracks left for a later update by [`VioConfig::max_tracks_per_update`](super::VioConfig::max_tracks_per_update).
    pub tracks_carried: usize,
    /// Of those, tracks that lost their oldest observation.
    pub tracks_truncated: usize,
    /// Observations not stored because the track table (capacity `M`) was full.
    pub observations_dropped: usize,
    /// Whether the oldest clone was marginalised.
    pub marginalized: bool,
    /// What the landmarks did (all zero with [`VioConfig::max_landmarks`](super::VioConfig::max_landmarks) 0).
    #[cfg_attr(feature = "serde", serde(default))]
    pub landmarks: LandmarkReport,
}

/// What the landmarks (features kept in the state, module [`landmark`](crate::msckf::landmark)) did in one image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct LandmarkReport {
    /// Tracks that outlived the window and became landmarks.
    pub initialized: usize,
    /// Landmark pixels used in the update.
    pub updated: usize,
    /// Landmark pixels refused by the χ² gate (or behind the camera).
    pub rejected: usize,
    /// Landmarks marginalised because their pixel was refused
    /// [`VioConfig::landmark_refusals`](super::VioConfig::landmark_refusals) times in a row.
    pub dropped: usize,
    /// Landmark pixels of this image left out of the update by
    /// [`VioConfig::max_landmark_updates`](super::VioConfig::max_landmark_updates) (the landmarks stay).
    pub skipped: usize,
    /// Landmarks marginalised because this image did not see them (or, anchored ones, because their anchor
    /// left the window and they could not be moved).
    pub lost: usize,
    /// Anchored inverse-depth landmarks moved to the newest clone because their anchor left the window.
    #[cfg_attr(feature = "serde", serde(default))]
    pub reanchored: usize,
    /// Landmarks in the state after the image.
    pub count: usize,
}

/// A feature track in the table.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: serde::Serialize", deserialize = "T: serde::Deserialize<'de>"))
)]
pub struct Track<T: Real, const N: usize> {
    /// The feature's id.
    pub feature_id: u64,
    /// Not seen in the last image (kept for a later update): a new observation of the same id starts a new track.
    pub closed: bool,
    /// Observations held.
    pub len: usize,
    /// Its observations, oldest first (the first `len`).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array"))]
    pub observations: [TrackObservation<T>; N],
}

/// The fixed-capacity track table and the other state of the window policy.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: serde::Serialize", deserialize = "T: serde::Deserialize<'de>"))
)]
pub struct PolicyState<T: Real, const N: usize, const M: usize> {
    /// Tracks; the first `n_tracks` are live.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array"))]
    pub tracks: [Track<T, N>; M],
    /// Live tracks.
    pub n_tracks: usize,
    /// The previous image's pixels by feature id, sorted by id (the first `n_previous`).
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array"))]
    pub previous: [FeatureObservation<T>; M],
    /// Entries of `previous`.
    pub n_previous: usize,
    /// Buffered IMU samples, oldest first (the first `n_imu`): the first `imu_applied` are propagated through
    /// already (kept for the standstill detector), the rest are not.
    #[cfg_attr(feature = "serde", serde(with = "crate::serde_array"))]
    pub imu: [ImuSample<T>; IMU_BUFFER],
    /// Entries of `imu`.
    pub n_imu: usize,
    /// Entries at the front of `imu` already propagated through.
    pub imu_applied: usize,
    /// The id of the next clone.
    pub next_clone_id: u64,
    /// The IMU-clock time of the image that [`Vio::propagate_to_image`](super::Vio::propagate_to_image) propagated to, until it is processed.
    pub propagated_to_ns: Option<i64>,
}

impl<T: Real, const N: usize, const M: usize> Default for PolicyState<T, N, M> {
    /// No tracks, no previous image, an empty IMU buffer.
    fn default() -> Self {
        PolicyState {
            tracks: [Track::default(); M],
            n_tracks: 0,
            previous: [FeatureObservation::default(); M],
            n_previous: 0,
            imu: [ImuSample::default(); IMU_BUFFER],
            n_imu: 0,
            imu_applied: 0,
            next_clone_id: 0,
            propagated_to_ns: None,
        }
    }
}

impl<T: Real, const N: usize, const M: usize> PolicyState<T, N, M> {
    /// Checks what the window policy relies on, for a state that comes from outside: counts within the
    /// capacities, live tracks of 1..=N observations of clones older than `next_clone_id`, the previous image's
    /// pixels sorted by id, buffered IMU samples in increasing time with the propagated ones first, all finite.
    pub fn check(&self) -> Result<(), &'static str> {
        if self.n_tracks > M || self.n_previous > M || self.n_imu > IMU_BUFFER || self.imu_applied > self.n_imu {
            return Err("a count exceeds its capacity");
        }
        let tracks_ok = self.tracks[..self.n_tracks].iter().all(|t| {
            (1..=N).contains(&t.len)
                && t.observations[..t.len]
                    .iter()
                    .all(|o| o.clone_id < self.next_clone_id && o.uv_px.iter().all(|v| v.is_finite()))
        });
        if !tracks_ok {
            return Err("a track has no observations, too many, a future clone or a non-finite pixel");
        }
        let previous = &self.previous[..self.n_previous];
        if previous.windows(2).any(|w| w[0].feature_id >= w[1].feature_id)
            || previous.iter().any(|o| !o.uv_px.iter().all(|v| v.is_finite()))
        {
            return Err("the previous image's pixels are not sorted by id, or not finite");
        }
        let imu = &self.imu[..self.n_imu];
        if imu.windows(2).any(|w| w[0].t_ns >= w[1].t_ns) || imu.iter().any(|s| !s.is_finite()) {
            return Err("the buffered IMU samples are not in increasing time, or not finite");
        }
        Ok(())
    }
}

/// Everything the estimator carries from one call to the next: read with [`Vio::state`](super::Vio::state), restored with
/// [`Vio::with_state`](super::Vio::with_state) or [`Vio::set_state`](super::Vio::set_state), after which it continues exactly as the one it was read from.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(bound(serialize = "T: serde::Serialize", deserialize = "T: serde::Deserialize<'de>"))
)]
pub struct VioState<T: Real, const N: usize, const D: usize, const M: usize, const L: usize = 0> {
    /// The filter's mean and covariance.
    pub filter: FilterState<T, N, D, L>,
    /// The window policy's tracks and buffers.
    pub policy: PolicyState<T, N, M>,
}
