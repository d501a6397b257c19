//! The feature tracker: `TrackerConfig → Tracker → track(&image, t, rotation prior) → TrackReport`, in buffers given
//! once (two pyramids) and at most `N` tracks, without allocation.
//!
//! Per frame: the pyramid of the new image; every track followed by pyramidal KLT ([`klt`]) from a
//! gyro-predicted start (the previous pixel rotated by `cam_cur_from_cam_prev` at infinite depth, through the
//! camera model), its template seen through the same rotation's local affine map where the patch turns or stretches
//! (a roll of the camera turns every patch by the same angle, which biases a translation-only window by tenths of a
//! pixel per frame, and the bias accumulates along the track), and checked backwards (tracked from the new image to the old, it must land within
//! `forward_backward_px` of where it started); the survivors undistorted and, with a rotation prior, tested by the
//! two-point RANSAC ([`ransac`]); then new FAST-9 corners ([`fast`]) in the grid cells
//! that hold fewer tracks than their share, at least `min_distance_px` from every track.

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};

use super::fast::{self, Corner};
use super::image::{GrayImage, Pyramid, MAX_LEVELS};
use super::klt::{self, KltConfig, KltFailure};
use super::ransac::{self, Rng};
use super::VisionError;
use crate::camera::PinholeRadTan;

/// The most grid cells.
pub const MAX_CELLS: usize = 256;
/// Candidates kept per cell and detection.
const CANDIDATES: usize = 6;

/// The tracker's settings. Every field: meaning, unit, default.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackerConfig {
    /// The camera (distorted pixels to normalised coordinates and back).
    pub camera: PinholeRadTan<f32>,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Tracks kept at most (at most the tracker's `N`). Default 150.
    pub max_tracks: usize,
    /// Grid columns and rows for the detection: each cell gets its share of `max_tracks`. Default 8 × 6.
    pub grid: (usize, usize),
    /// FAST threshold, grey levels; a cell without a corner at it is searched again at `fast_min_threshold`.
    /// Default 20.
    pub fast_threshold: u8,
    /// The lower FAST threshold of the second search. Default 7.
    pub fast_min_threshold: u8,
    /// Smallest distance of a new corner from any track, pixels. Default 15.
    pub min_distance_px: f32,
    /// Pyramid levels, full resolution included (1 to 8). Default 4.
    pub pyramid_levels: usize,
    /// The KLT settings.
    pub klt: KltConfig,
    /// Forward–backward check: the largest distance between a point and its track back, pixels; `None` skips the
    /// check. Default 0.5.
    pub forward_backward_px: Option<f32>,
    /// The two-point RANSAC's largest distance from the epipolar line, pixels (divided by `fx`); `None` skips it.
    /// It runs only with a rotation prior. Default 1.5.
    pub ransac_threshold_px: Option<f32>,
    /// RANSAC hypotheses per frame. Default 64.
    pub ransac_iterations: usize,
    /// Seed of the RANSAC's sampling. Default 1.
    pub seed: u64,
    /// With a rotation prior, a template whose window corners the rotation's local affine map moves by more than
    /// this (pixels) is tracked through that map ([`klt::track_predicted_with`]: the patch turned and stretched as the
    /// rotation alone would, at infinite depth); below it the plain template is as good and cheaper. `None`: never.
    /// Default 0.2.
    #[cfg_attr(feature = "serde", serde(default = "default_warp_min_px"))]
    pub warp_min_px: Option<f32>,
}

#[cfg(feature = "serde")]
fn default_warp_min_px() -> Option<f32> {
    Some(DEFAULT_WARP_MIN_PX)
}

/// The default of [`TrackerConfig::warp_min_px`], pixels.
pub const DEFAULT_WARP_MIN_PX: f32 = 0.2;

impl TrackerConfig {
    /// The defaults for a camera and image size.
    pub fn new(camera: PinholeRadTan<f32>, width: usize, height: usize) -> Self {
        Self {
            camera,
            width,
            height,
            max_tracks: 150,
            grid: (8, 6),
            fast_threshold: 20,
            fast_min_threshold: 7,
            min_distance_px: 15.0,
            pyramid_levels: 4,
            klt: KltConfig::default(),
            forward_backward_px: Some(0.5),
            ransac_threshold_px: Some(1.5),
            ransac_iterations: 64,
            seed: 1,
            warp_min_px: Some(DEFAULT_WARP_MIN_PX),
        }
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), crate::ConfigError> {
        let bad = |field, requirement| Err(crate::ConfigError { field, requirement });
        self.camera.validate()?;
        if self.max_tracks == 0 {
            return bad("max_tracks", "at least 1");
        }
        if self.grid.0 == 0 || self.grid.1 == 0 || self.grid.0 * self.grid.1 > MAX_CELLS {
            return bad("grid", "at least 1 × 1 and at most 256 cells");
        }
        if self.fast_min_threshold == 0 || self.fast_min_threshold > self.fast_threshold {
            return bad("fast_min_threshold", "at least 1 and at most fast_threshold");
        }
        if !(self.min_distance_px >= 0.0 && self.min_distance_px.is_finite()) {
            return bad("min_distance_px", "finite and ≥ 0");
        }
        if self.pyramid_levels == 0 || self.pyramid_levels > MAX_LEVELS {
            return bad("pyramid_levels", "1 to 8");
        }
        let k = &self.klt;
        if k.half_window == 0 || k.half_window > klt::MAX_HALF_WINDOW {
            return bad("klt.half_window", "1 to 10");
        }
        if k.max_iterations == 0 {
            return bad("klt.max_iterations", "at least 1");
        }
        let positive = |v: f32| v > 0.0 && v.is_finite();
        let eigenvalue_ok = k.min_eigenvalue >= 0.0 && k.min_eigenvalue.is_finite();
        if !(positive(k.epsilon_px) && positive(k.max_residual) && eigenvalue_ok) {
            return bad("klt", "epsilon_px and max_residual finite and > 0, min_eigenvalue finite and ≥ 0");
        }
        if self.forward_backward_px.is_some_and(|v| !positive(v)) {
            return bad("forward_backward_px", "finite and > 0");
        }
        if self.ransac_threshold_px.is_some_and(|v| !positive(v)) {
            return bad("ransac_threshold_px", "finite and > 0");
        }
        if self.warp_min_px.is_some_and(|v| !(v >= 0.0 && v.is_finite())) {
            return bad("warp_min_px", "finite and ≥ 0");
        }
        Ok(())
    }
}

/// One track.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Track {
    /// Its identifier, unique over the tracker's life (0, 1, 2, … in order of detection).
    pub id: u64,
    /// Position in the latest image, distorted pixels (the centre of the top-left pixel is (0, 0)).
    pub uv_px: Vector2<f32>,
    /// The same undistorted: normalised coordinates `(X/Z, Y/Z)`.
    pub xy_normalized: Vector2<f32>,
    /// Frames it has been seen in (1 when new).
    pub length: u32,
}

/// What one frame did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct TrackReport {
    /// Tracks carried over from the previous frame.
    pub kept: usize,
    /// New tracks from the detector.
    pub new: usize,
    /// Lost because the window left the image (or the undistortion failed there).
    pub lost_out_of_image: usize,
    /// Lost because the template was too flat or no match was found.
    pub lost_no_match: usize,
    /// Rejected by the forward–backward check.
    pub rejected_forward_backward: usize,
    /// Rejected by the two-point RANSAC.
    pub rejected_ransac: usize,
    /// Whether the RANSAC ran (a rotation prior and at least 3 tracks).
    pub ransac_ran: bool,
}

/// The tracker: two pyramids in buffers of type `B` (each of [`pyramid_bytes`](super::pyramid_bytes)), at most `N`
/// tracks.
#[derive(Debug)]
pub struct Tracker<B, const N: usize> {
    config: TrackerConfig,
    pyramids: [Pyramid<B>; 2],
    /// Which pyramid holds the latest image.
    latest: usize,
    tracks: [Track; N],
    len: usize,
    next_id: u64,
    last_t_ns: Option<i64>,
    rng: Rng,
}

const EMPTY: Track = Track { id: 0, uv_px: Vector2::new(0.0, 0.0), xy_normalized: Vector2::new(0.0, 0.0), length: 0 };

impl<B: AsRef<[u8]> + AsMut<[u8]>, const N: usize> Tracker<B, N> {
    /// A tracker with two pyramid buffers; refused when the configuration is invalid, `max_tracks > N` or a
    /// buffer is too small.
    pub fn new(config: TrackerConfig, buffers: [B; 2]) -> Result<Self, VisionError> {
        config.validate().map_err(VisionError::Config)?;
        if config.max_tracks > N {
            return Err(VisionError::Config(crate::ConfigError {
                field: "max_tracks",
                requirement: "at most the tracker's capacity N",
            }));
        }
        let [a, b] = buffers;
        let (w, h, l) = (config.width, config.height, config.pyramid_levels);
        let pyramids = [Pyramid::new(a, w, h, l)?, Pyramid::new(b, w, h, l)?];
        Ok(Self {
            config,
            pyramids,
            latest: 0,
            tracks: [EMPTY; N],
            len: 0,
            next_id: 0,
            last_t_ns: None,
            rng: Rng(config.seed.max(1)),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The tracks in the latest image.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks[..self.len]
    }

    /// Tracks into `image`, taken at `t_ns` (after the previous image); `cam_cur_from_cam_prev` is the rotation of
    /// the camera since the previous image if known (from the gyro: the camera at this image from the camera at
    /// the previous one). An error (wrong image size, time not increasing) leaves the tracker as it was.
    pub fn track(
        &mut self,
        image: &GrayImage<'_>,
        t_ns: i64,
        cam_cur_from_cam_prev: Option<&UnitQuaternion<f32>>,
    ) -> Result<TrackReport, VisionError> {
        if let Some(previous_ns) = self.last_t_ns.filter(|&p| t_ns <= p) {
            return Err(VisionError::TimeNotIncreasing { previous_ns, t_ns });
        }
        let spare = 1 - self.latest;
        self.pyramids[spare].build(image)?;
        let mut report = TrackReport::default();
        let mut next = [EMPTY; N];
        let mut n = 0;
        if self.last_t_ns.is_some() {
            n = self.follow(spare, cam_cur_from_cam_prev, &mut next, &mut report);
        }
        report.kept = n;
        n = self.detect(spare, &mut next, n);
        report.new = n - report.kept;
        self.tracks = next;
        self.len = n;
        self.latest = spare;
        self.last_t_ns = Some(t_ns);
        Ok(report)
    }

    /// The tracks of the latest image followed into the pyramid `into`, checked, into `out`; returns their number.
    fn follow(
        &mut self,
        into: usize,
        prior: Option<&UnitQuaternion<f32>>,
        out: &mut [Track; N],
        report: &mut TrackReport,
    ) -> usize {
        let config = self.config;
        let camera = &config.camera;
        let (old, new) = (&self.pyramids[self.latest], &self.pyramids[into]);
        let (old_level, new_level) = (|l| old.level(l), |l| new.level(l));
        let levels = config.pyramid_levels;
        let mut n = 0;
        // The previous normalised position of each survivor, for the RANSAC.
        let mut x_prev = [Vector2::zeros(); N];
        let mut scratch = klt::KltScratch::default();
        let rotation = prior.map(|r| *r.to_rotation_matrix().matrix());
        let reach = (config.klt.half_window + 1) as f32;
        for track in &self.tracks[..self.len] {
            let xy = track.xy_normalized;
            let predicted = rotation.and_then(|r| {
                let (uv, j_h) = camera.project_with_jacobian(&(r * Vector3::new(xy.x, xy.y, 1.0)))?;
                // The map of small offsets: ∂u'/∂u = J_h(R x̄) · R · ∂x̄/∂u, with ∂x̄/∂u = (diag(f)·J_d(x))⁻¹ over a
                // zero third row (the ray x̄ = (x, y, 1)).
                let (_, j_d) = camera.distort(&xy);
                let du_dx = Matrix2::new(camera.fx, 0.0, 0.0, camera.fy) * j_d;
                let map = j_h * r.fixed_columns::<2>(0) * du_dx.try_inverse()?;
                let deformation = (map - Matrix2::identity()).abs().max() * 2.0 * reach;
                let warp = config.warp_min_px.filter(|&limit| deformation > limit).map(|_| map);
                Some((uv, warp))
            });
            let guess = predicted.map_or(track.uv_px, |(uv, _)| uv);
            let warp = predicted.and_then(|(_, w)| w);
            let (from, klt_config) = (track.uv_px, &config.klt);
            let forward = match predicted {
                Some(_) => klt::track_predicted_with(
                    &mut scratch,
                    &old_level,
                    &new_level,
                    levels,
                    from,
                    guess,
                    warp.as_ref(),
                    klt_config,
                ),
                None => klt::track_with(&mut scratch, &old_level, &new_level, levels, from, guess, klt_config),
            };
            let uv = match forward {
                Ok(uv) => uv,
                Err(KltFailure::OutOfImage) => {
                    report.lost_out_of_image += 1;
                    continue;
                }
                Err(_) => {
                    report.lost_no_match += 1;
                    continue;
                }
            };
            if let Some(limit) = config.forward_backward_px {
                // The way back starts where the point came from: the displacement is known, so the two finest
                // levels suffice (the coarse ones would only find it again).
                // Back through the inverse map (a map without one fails the point).
                let back = match (predicted, warp.map(|map| map.try_inverse())) {
                    (Some(_), Some(None)) => Err(KltFailure::NoMatch),
                    (Some(_), inverse) => klt::track_predicted_with(
                        &mut scratch,
                        &new_level,
                        &old_level,
                        levels.min(2),
                        uv,
                        from,
                        inverse.flatten().as_ref(),
                        klt_config,
                    ),
                    (None, _) => {
                        klt::track_with(&mut scratch, &new_level, &old_level, levels.min(2), uv, from, klt_config)
                    }
                };
                if back.map_or(true, |b| (b - track.uv_px).norm_squared() > limit * limit) {
                    report.rejected_forward_backward += 1;
                    continue;
                }
            }
            let Some(xy) = camera.undistort(&uv) else {
                report.lost_out_of_image += 1;
                continue;
            };
            out[n] = Track { id: track.id, uv_px: uv, xy_normalized: xy, length: track.length.saturating_add(1) };
            x_prev[n] = track.xy_normalized;
            n += 1;
        }
        if let (Some(r), Some(threshold)) = (prior, config.ransac_threshold_px) {
            if n >= 3 {
                report.ransac_ran = true;
                let mut x2 = [Vector2::zeros(); N];
                for (k, t) in out[..n].iter().enumerate() {
                    x2[k] = t.xy_normalized;
                }
                let mut inlier = [false; N];
                ransac::two_point(
                    &x_prev[..n],
                    &x2[..n],
                    r,
                    threshold / camera.fx,
                    config.ransac_iterations,
                    &mut self.rng,
                    &mut inlier[..n],
                );
                let mut kept = 0;
                for k in 0..n {
                    if inlier[k] {
                        out[kept] = out[k];
                        kept += 1;
                    }
                }
                report.rejected_ransac = n - kept;
                n = kept;
            }
        }
        n
    }

    /// New corners in the cells of the pyramid `into` that hold fewer than their share of tracks, appended to
    /// `tracks[..n]`; returns the new count.
    fn detect(&mut self, into: usize, tracks: &mut [Track; N], mut n: usize) -> usize {
        let config = self.config;
        let (cols, rows) = config.grid;
        let cells = cols * rows;
        let share = config.max_tracks.div_ceil(cells);
        let (cell_w, cell_h) = (config.width.div_ceil(cols), config.height.div_ceil(rows));
        let cell_of = |uv: &Vector2<f32>| {
            let (cx, cy) =
                ((uv.x.max(0.0) as usize / cell_w).min(cols - 1), (uv.y.max(0.0) as usize / cell_h).min(rows - 1));
            cy * cols + cx
        };
        let mut count = [0u16; MAX_CELLS];
        for t in &tracks[..n] {
            count[cell_of(&t.uv_px)] += 1;
        }
        let level = self.pyramids[into].level(0);
        // KLT needs its window (and the gradient's pixel) inside the image at every level.
        let margin = (config.klt.half_window + 3) as f32;
        let min_d2 = config.min_distance_px * config.min_distance_px;
        // Rounds over the cells: round r gives one more track to every cell that holds r, emptiest first, so that
        // the share is spread before any cell fills up. A cell is searched (FAST) the first time it is due, once per
        // frame; once `max_tracks` are there, no more cell is searched.
        const NOT_SEARCHED: u8 = u8::MAX;
        let mut candidates = [[Corner { x: 0, y: 0, score: 0 }; CANDIDATES]; MAX_CELLS];
        let mut found = [NOT_SEARCHED; MAX_CELLS];
        let mut used = [0u8; MAX_CELLS];
        for round in 0..share {
            for cell in 0..cells {
                if n >= config.max_tracks {
                    return n;
                }
                if usize::from(count[cell]) != round {
                    continue;
                }
                if found[cell] == NOT_SEARCHED {
                    let (x0, y0) = ((cell % cols) * cell_w, (cell / cols) * cell_h);
                    let rect = (x0, y0, x0 + cell_w, y0 + cell_h);
                    let mut k = fast::best_in_rect(&level, rect, config.fast_threshold, &mut candidates[cell]);
                    if k == 0 {
                        k = fast::best_in_rect(&level, rect, config.fast_min_threshold, &mut candidates[cell]);
                    }
                    found[cell] = k as u8;
                }
                while used[cell] < found[cell] {
                    let corner = candidates[cell][usize::from(used[cell])];
                    used[cell] += 1;
                    let uv = Vector2::new(f32::from(corner.x), f32::from(corner.y));
                    if !level.contains(uv.x, uv.y, margin)
                        || tracks[..n].iter().any(|t| (t.uv_px - uv).norm_squared() < min_d2)
                    {
                        continue;
                    }
                    let Some(xy) = config.camera.undistort(&uv) else { continue };
                    tracks[n] = Track { id: self.next_id, uv_px: uv, xy_normalized: xy, length: 1 };
                    self.next_id += 1;
                    count[cell] += 1;
                    n += 1;
                    break;
                }
            }
        }
        n
    }
}

#[cfg(feature = "std")]
impl<const N: usize> Tracker<std::vec::Vec<u8>, N> {
    /// A tracker whose pyramid buffers are allocated here, once.
    pub fn with_buffers(config: TrackerConfig) -> Result<Self, VisionError> {
        let bytes = super::image::pyramid_bytes(config.width, config.height, config.pyramid_levels);
        Self::new(config, [std::vec![0u8; bytes], std::vec![0u8; bytes]])
    }
}
