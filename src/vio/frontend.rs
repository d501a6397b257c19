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

use super::euroc::{read_gray_png, Euroc, OwnedGray};
use super::files::{CameraConfig, FrameRecord};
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

/// The front end fed one image at a time, from any source (a folder, a log): each image is tracked with the
/// gyro's rotation since the last tracked one, or recorded as skipped with its reason.
pub struct FrontendRunner<'a> {
    tracker: Box<Tracker<Vec<u8>, MAX_FRONTEND_TRACKS>>,
    imu: &'a [ImuSample<f64>],
    offset_ns: i64,
    r_bc: UnitQuaternion<f64>,
    previous_ns: Option<i64>,
    out: FrontendRun,
}

impl<'a> FrontendRunner<'a> {
    /// A runner with a tracker made from `config`, the gyro prior from `imu` and `camera` (its time offset and
    /// the camera's orientation in the IMU frame).
    pub fn new(config: &TrackerConfig, imu: &'a [ImuSample<f64>], camera: &CameraConfig) -> Result<Self, VisionError> {
        Ok(Self {
            tracker: Box::new(Tracker::with_buffers(*config)?),
            imu,
            offset_ns: (camera.time_offset_s * 1e9).round() as i64,
            r_bc: camera.imu_from_cam.rotation,
            previous_ns: None,
            out: FrontendRun::default(),
        })
    }

    /// Records image `index` (stamp `t_ns`, camera clock) as left out, with `reason`.
    pub fn skip(&mut self, index: usize, t_ns: i64, reason: String) {
        self.out.skipped.push(SkippedImage { index, t_ns, reason });
    }

    /// Tracks image `index`, decoded in `decode_ms`; `name` (its file or message) prefixes a tracker error. An
    /// image whose stamp does not follow the last tracked one is left out.
    pub fn push(&mut self, index: usize, t_ns: i64, name: &str, image: &OwnedGray, decode_ms: f64) {
        if let Some(p) = self.previous_ns.filter(|&p| t_ns <= p) {
            self.skip(index, t_ns, format!("{name}: stamp {t_ns} ns does not follow the previous image's {p} ns"));
            return;
        }
        let view = match GrayImage::new(&image.pixels, image.width, image.height, image.width) {
            Ok(v) => v,
            Err(e) => return self.skip(index, t_ns, format!("{name}: {e}")),
        };
        let prior = self
            .previous_ns
            .and_then(|p| {
                gyro_rotation(self.imu, p.saturating_add(self.offset_ns), t_ns.saturating_add(self.offset_ns))
            })
            .map(|q| camera_rotation(&q, &self.r_bc).cast::<f32>());
        let started = Instant::now();
        match self.tracker.track(&view, t_ns, prior.as_ref()) {
            Ok(report) => {
                let out = &mut self.out;
                out.track_ms.push(started.elapsed().as_secs_f64() * 1e3);
                out.decode_ms.push(decode_ms);
                out.reports.push(report);
                out.frames.push(FrameRecord {
                    t_cam_ns: t_ns,
                    observations: self
                        .tracker
                        .tracks()
                        .iter()
                        .map(|t| FeatureObservation { feature_id: t.id, uv_px: t.uv_px.cast::<f64>() })
                        .collect(),
                });
                self.previous_ns = Some(t_ns);
            }
            Err(e) => self.skip(index, t_ns, format!("{name}: {e}")),
        }
    }

    /// What the run made.
    pub fn finish(self) -> FrontendRun {
        self.out
    }
}

/// Tracks every image of `euroc` with a tracker made from `config` (its camera and size must be the folder's:
/// [`tracker_config`] makes one); `progress(done, total)` is called after each image.
pub fn track_images(
    euroc: &Euroc,
    config: &TrackerConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<FrontendRun, VisionError> {
    let mut runner = FrontendRunner::new(config, &euroc.imu, &euroc.camera)?;
    let total = euroc.images.len();
    for (index, entry) in euroc.images.iter().enumerate() {
        let started = Instant::now();
        let decoded = read_gray_png(&entry.path);
        let decode_ms = started.elapsed().as_secs_f64() * 1e3;
        match decoded {
            Ok(image) => runner.push(index, entry.t_ns, &entry.path.display().to_string(), &image, decode_ms),
            Err(reason) => runner.skip(index, entry.t_ns, reason),
        }
        progress(index + 1, total);
    }
    Ok(runner.finish())
}

/// The tracker's defaults for the folder's camera and image size.
pub fn tracker_config(euroc: &Euroc) -> TrackerConfig {
    camera_tracker_config(&euroc.camera)
}

/// The tracker's defaults for a camera and its image size.
pub fn camera_tracker_config(c: &CameraConfig) -> TrackerConfig {
    TrackerConfig::new(c.camera.cast::<f32>(), c.image_width as usize, c.image_height as usize)
}
