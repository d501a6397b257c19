//! Images to feature tracks (feature `std`): the [`Tracker`] over a [`Euroc`] folder's images, each image given the
//! gyro's rotation since the previous one, into the [`FrameRecord`]s the estimator takes (and `features.csv`
//! writes).
//!
//! The rotation prior: integrating the gyro from the previous image to this one (the IMU clock is
//! `t_cam + time_offset_s`) gives `body_prev_from_body_cur = ∏ exp(ω·dt)` (samples held over their interval, the
//! bias not removed); with `R_bc` the camera's orientation in the IMU frame,
//! `cam_cur_from_cam_prev = R_bcᵀ · body_prev_from_body_curᵀ · R_bc`. Without IMU samples over the gap the
//! tracker gets no prior (and skips its RANSAC).
//!
//! An image that cannot be read (missing, corrupt, truncated, of the wrong size) is recorded in
//! [`FrontendRun::skipped`] with its file and why, and the run goes on without that frame; the tracker then
//! follows its tracks from the last good image.

use std::time::Instant;

use nalgebra::UnitQuaternion;

use super::euroc::{read_gray_png, Euroc};
use super::files::FrameRecord;
use crate::imu::ImuSample;
use crate::msckf::vio::FeatureObservation;
use crate::vision::{GrayImage, TrackReport, Tracker, TrackerConfig, VisionError};

/// The tracker's capacity: tracks kept at most (`TrackerConfig::max_tracks` may be lower).
pub const MAX_FRONTEND_TRACKS: usize = 400;

/// An image the front end went on without.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedImage {
    /// Its index in `cam0/data.csv`.
    pub index: usize,
    /// Its time stamp, ns.
    pub t_ns: i64,
    /// Why (the message names the file).
    pub reason: String,
}

/// What [`track_images`] made.
#[derive(Debug, Clone, Default)]
pub struct FrontendRun {
    /// One record per image tracked: every track in it (new ones included), distorted pixels.
    pub frames: Vec<FrameRecord>,
    /// The tracker's report per tracked image.
    pub reports: Vec<TrackReport>,
    /// Time of `track` per tracked image (pyramid, KLT, RANSAC, detection), ms; decoding excluded.
    pub track_ms: Vec<f64>,
    /// Time to decode each tracked image, ms.
    pub decode_ms: Vec<f64>,
    /// The images left out.
    pub skipped: Vec<SkippedImage>,
}

/// The rotation `body_prev_from_body_cur` integrated from the gyro samples between `t0_ns` and `t1_ns` (IMU clock;
/// each sample held until the next), or `None` when the samples do not cover the interval.
pub fn gyro_rotation(imu: &[ImuSample<f64>], t0_ns: i64, t1_ns: i64) -> Option<UnitQuaternion<f64>> {
    if imu.is_empty() || t1_ns <= t0_ns || imu[0].t_ns > t0_ns || imu[imu.len() - 1].t_ns < t1_ns {
        return None;
    }
    // The last sample at or before t0.
    let mut k = imu.partition_point(|s| s.t_ns <= t0_ns) - 1;
    let mut q = UnitQuaternion::identity();
    let mut t = t0_ns;
    while t < t1_ns {
        let end = imu.get(k + 1).map_or(t1_ns, |s| s.t_ns.min(t1_ns));
        let dt = (end - t) as f64 * 1e-9;
        q *= UnitQuaternion::from_scaled_axis(imu[k].gyr_body_rps * dt);
        t = end;
        k += 1;
    }
    Some(q)
}

/// The camera rotation `cam_cur_from_cam_prev` from `body_prev_from_body_cur` (module documentation).
pub fn camera_rotation(
    body_prev_from_body_cur: &UnitQuaternion<f64>,
    imu_from_cam: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    imu_from_cam.inverse() * body_prev_from_body_cur.inverse() * imu_from_cam
}

/// Tracks every image of `euroc` with a tracker made from `config` (its camera and size must be the folder's:
/// [`tracker_config`] makes one); `progress(done, total)` is called after each image.
pub fn track_images(
    euroc: &Euroc,
    config: &TrackerConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<FrontendRun, VisionError> {
    let mut tracker: Box<Tracker<Vec<u8>, MAX_FRONTEND_TRACKS>> = Box::new(Tracker::with_buffers(*config)?);
    let offset_ns = (euroc.camera.time_offset_s * 1e9).round() as i64;
    let r_bc = euroc.camera.imu_from_cam.rotation;
    let mut out = FrontendRun::default();
    let mut previous_ns: Option<i64> = None;
    let total = euroc.images.len();
    for (index, entry) in euroc.images.iter().enumerate() {
        let skip = |out: &mut FrontendRun, reason: String| {
            out.skipped.push(SkippedImage { index, t_ns: entry.t_ns, reason });
        };
        let started = Instant::now();
        let decoded = read_gray_png(&entry.path);
        let decode_ms = started.elapsed().as_secs_f64() * 1e3;
        let image = match decoded {
            Ok(i) => i,
            Err(reason) => {
                skip(&mut out, reason);
                progress(index + 1, total);
                continue;
            }
        };
        let view = match GrayImage::new(&image.pixels, image.width, image.height, image.width) {
            Ok(v) => v,
            Err(e) => {
                skip(&mut out, format!("{}: {e}", entry.path.display()));
                progress(index + 1, total);
                continue;
            }
        };
        let prior = previous_ns
            .and_then(|p| gyro_rotation(&euroc.imu, p.saturating_add(offset_ns), entry.t_ns.saturating_add(offset_ns)))
            .map(|q| camera_rotation(&q, &r_bc).cast::<f32>());
        let started = Instant::now();
        match tracker.track(&view, entry.t_ns, prior.as_ref()) {
            Ok(report) => {
                out.track_ms.push(started.elapsed().as_secs_f64() * 1e3);
                out.decode_ms.push(decode_ms);
                out.reports.push(report);
                out.frames.push(FrameRecord {
                    t_cam_ns: entry.t_ns,
                    observations: tracker
                        .tracks()
                        .iter()
                        .map(|t| FeatureObservation { feature_id: t.id, uv_px: t.uv_px.cast::<f64>() })
                        .collect(),
                });
                previous_ns = Some(entry.t_ns);
            }
            Err(e) => skip(&mut out, format!("{}: {e}", entry.path.display())),
        }
        progress(index + 1, total);
    }
    Ok(out)
}

/// The tracker's defaults for the folder's camera and image size.
pub fn tracker_config(euroc: &Euroc) -> TrackerConfig {
    let c = &euroc.camera;
    TrackerConfig::new(c.camera.cast::<f32>(), c.image_width as usize, c.image_height as usize)
}
