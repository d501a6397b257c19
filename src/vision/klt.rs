//! Pyramidal Lucas–Kanade tracking of a point, translation only, in the inverse-compositional form (S. Baker,
//! I. Matthews, *Lucas-Kanade 20 years on: a unifying framework*, IJCV 56(3), 2004, Sec. 3.2; J.-Y. Bouguet,
//! *Pyramidal implementation of the Lucas Kanade feature tracker*, Intel, 2000, for the coarse-to-fine scheme).
//!
//! Both patches are divided by their mean before they are compared (the residual `W/W̄ − T/T̄`), which makes the
//! match invariant to a gain (exposure) change between the frames: without it a ±15% exposure drift biases the
//! translation by tenths of a pixel on textured patches. The template's gradients and the 2×2 Gauss–Newton matrix
//! are computed once per level (the inverse-compositional saving); each iteration samples the new image only.
//!
//! The sums are taken in fixed point (`src/vision/klt_fixed.rs`, OpenCV's scheme: 14-bit bilinear weights,
//! 16-bit intensities, exact 32-bit sums), which the compiler vectorises as 16-bit multiply-adds; the step is then
//! formed in floating point from exact integer numerators.

use nalgebra::{ComplexField, Matrix2, Vector2};

use super::image::Level;
use super::image::MAX_LEVELS;
use super::klt_fixed::{FixedScratch, Grid};

/// The largest half-width of the window: `2·MAX_HALF_WINDOW + 1` pixels on a side.
pub const MAX_HALF_WINDOW: usize = 10;

/// The settings of one track.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct KltConfig {
    /// Half-width of the square window, pixels (at every level); 1 to [`MAX_HALF_WINDOW`]. Default 5 (11×11).
    pub half_window: usize,
    /// Gauss–Newton iterations at most per level. Default 20.
    pub max_iterations: usize,
    /// An iteration that moves the point by less than this ends the level, pixels of that level. Default 0.01.
    pub epsilon_px: f32,
    /// The smallest eigenvalue of the template's 2×2 gradient matrix, divided by the window's pixel count, below
    /// which the patch is too flat to track (gradients of the mean-normalised patch, per pixel²). Default 1e-4.
    pub min_eigenvalue: f32,
    /// The largest RMS of the normalised residual `W/W̄ − T/T̄` at the end (a relative intensity); above it the track
    /// is lost. Default 0.1.
    pub max_residual: f32,
}

impl Default for KltConfig {
    fn default() -> Self {
        Self { half_window: 5, max_iterations: 20, epsilon_px: 0.01, min_eigenvalue: 1e-4, max_residual: 0.1 }
    }
}

/// Why a point was not tracked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KltFailure {
    /// The window left the image.
    OutOfImage,
    /// The template has too little texture (smallest eigenvalue below `min_eigenvalue`) or a zero mean.
    Flat,
    /// The iterations diverged or the final residual is above `max_residual`.
    NoMatch,
}

/// The working arrays of one level's iteration (the template and its gradients in fixed point, 7 KB), given by the
/// caller so that tracking many points ([`track_with`]) sets them up once.
#[derive(Clone, Debug, Default)]
pub struct KltScratch(FixedScratch);

/// Tracks `from_px` (level-0 pixels of the pyramid `template`) into the pyramid `target`, starting the search at
/// `guess_px` (level-0 pixels of `target`), coarse to fine over the first `levels` levels of both. Returns the
/// position in `target`, level-0 pixels.
pub fn track<'a>(
    template: &impl Fn(usize) -> Level<'a>,
    target: &impl Fn(usize) -> Level<'a>,
    levels: usize,
    from_px: Vector2<f32>,
    guess_px: Vector2<f32>,
    config: &KltConfig,
) -> Result<Vector2<f32>, KltFailure> {
    track_with(&mut KltScratch::default(), template, target, levels, from_px, guess_px, config)
}

/// [`track`] in the working arrays `scratch` (any content: each level writes what it reads).
pub fn track_with<'a>(
    scratch: &mut KltScratch,
    template: &impl Fn(usize) -> Level<'a>,
    target: &impl Fn(usize) -> Level<'a>,
    levels: usize,
    from_px: Vector2<f32>,
    guess_px: Vector2<f32>,
    config: &KltConfig,
) -> Result<Vector2<f32>, KltFailure> {
    track_levels(scratch, template, target, levels, from_px, guess_px, Start { warp: None, predicted: false }, config)
}

/// [`track_with`] from a start predicted by a motion model (a gyro's rotation): `guess_px` is trusted, so the
/// coarse levels only refine it, and a coarse template that reaches past the image's edge hands the start on
/// unchanged instead of being matched (made partly of repeated edge pixels, which the scene does not show where the
/// point has moved, it can pull the point to the wrong corner of a regular texture: a 36 px error on a rendered
/// room). Without a prediction, [`track_with`] needs those levels to find the motion.
///
/// `target_from_template` (2×2), when given, takes a small offset around `from_px` in the template image to the
/// offset it has in the target, e.g. the Jacobian of the rotation (M. Hwangbo, J.-S. Kim, T. Kanade,
/// *Inertial-aided KLT feature tracking for a moving camera*, IROS 2009): the full-resolution template is seen
/// through it. The translation is still what is estimated; the map removes the patch's rotation and stretch, which
/// bias a translation-only window (a roll of 4° between frames moves the corners of an 11 × 11 window by 0.5 px).
/// A map that cannot be inverted is refused as [`KltFailure::NoMatch`].
#[allow(clippy::too_many_arguments)] // (the inputs of `track_with` and the map)
pub fn track_predicted_with<'a>(
    scratch: &mut KltScratch,
    template: &impl Fn(usize) -> Level<'a>,
    target: &impl Fn(usize) -> Level<'a>,
    levels: usize,
    from_px: Vector2<f32>,
    guess_px: Vector2<f32>,
    target_from_template: Option<&Matrix2<f32>>,
    config: &KltConfig,
) -> Result<Vector2<f32>, KltFailure> {
    // The template's pixel at offset x in the target's frame is the template image's at M·x, M the inverse map.
    let warp = match target_from_template {
        Some(map) => {
            let m = map.try_inverse().filter(|m| m.iter().all(|v| v.is_finite())).ok_or(KltFailure::NoMatch)?;
            Some([m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]])
        }
        None => None,
    };
    let start = Start { warp: warp.as_ref(), predicted: true };
    track_levels(scratch, template, target, levels, from_px, guess_px, start, config)
}

/// How a track starts: the template's map at the full-resolution level, and whether the start is a prediction
/// ([`track_predicted_with`]).
#[derive(Clone, Copy)]
struct Start<'w> {
    warp: Option<&'w [f32; 4]>,
    predicted: bool,
}

#[allow(clippy::too_many_arguments)] // (the inputs of `track_predicted_with`)
fn track_levels<'a>(
    scratch: &mut KltScratch,
    template: &impl Fn(usize) -> Level<'a>,
    target: &impl Fn(usize) -> Level<'a>,
    levels: usize,
    from_px: Vector2<f32>,
    guess_px: Vector2<f32>,
    start: Start<'_>,
    config: &KltConfig,
) -> Result<Vector2<f32>, KltFailure> {
    let levels = levels.clamp(1, MAX_LEVELS);
    let top = levels - 1;
    let scale_top = 1.0 / (1u32 << top) as f32;
    let mut d = (guess_px - from_px) * scale_top;
    for l in (0..=top).rev() {
        let scale = 1.0 / (1u32 << l) as f32;
        // A coarse level too flat to track hands its start on unchanged, as OpenCV's pyramidal LK does (a coarse
        // level that diverges fails the point: going on from its start finds wrong matches). The coarse levels
        // extend the image by its edge pixels, so that a point near an edge still has them (unless the start is
        // a prediction).
        let level = Start { warp: start.warp.filter(|_| l == 0), predicted: start.predicted };
        match track_level(scratch, &template(l), &target(l), from_px * scale, d, level, config, l == 0) {
            Ok(found) => d = found,
            Err(KltFailure::Flat) if l > 0 => {}
            Err(e) => return Err(e),
        }
        if l > 0 {
            d *= 2.0;
        }
    }
    Ok(from_px + d)
}

/// One level: the displacement `d` of the window centred at `centre` (pixels of the level), from the start `d0`;
/// `start` the template's affine map (row-major) and whether `d0` is a prediction ([`track_predicted_with`]);
/// `final_level` applies the residual test.
///
/// The sums are exact integers ([`klt_fixed`](super::klt_fixed)): `T` the template, `W` the new image's window,
/// `G` twice the template's central-difference gradient, in eighths of a grey level. With the mean normalisations
/// `t = T·n/ΣT`, `w = W·n/ΣW`, `g = G/2·n/ΣT`, the Gauss–Newton step of the residual `w − t` is
/// `H⁻¹ Σg(w − t) = 2·H_G⁻¹ (ΣT·ΣGW − ΣW·ΣGT)/ΣW` with `H_G = ΣG Gᵀ`: the numerator is formed in `i64` without
/// rounding, so that the cancellation near convergence loses nothing.
#[allow(clippy::too_many_arguments)] // (one level's inputs)
fn track_level(
    scratch: &mut KltScratch,
    template: &Level<'_>,
    target: &Level<'_>,
    centre: Vector2<f32>,
    d0: Vector2<f32>,
    start: Start<'_>,
    config: &KltConfig,
    final_level: bool,
) -> Result<Vector2<f32>, KltFailure> {
    let h = config.half_window.clamp(1, MAX_HALF_WINDOW);
    let side = 2 * h + 1;
    let n = (side * side) as f32;
    let hf = h as f32;
    // The template and its central-difference gradients need one more pixel around the window (at the final
    // level; the coarse ones sample the image extended by its edges).
    if final_level && !template.contains(centre.x, centre.y, hf + 2.0) {
        return Err(KltFailure::OutOfImage);
    }
    // (A predicted start is handed on past a coarse template that reaches past the edge: `track_predicted_with`.)
    if start.predicted && !final_level && !template.contains(centre.x, centre.y, hf + 1.0) {
        return Err(KltFailure::Flat);
    }
    let fixed = &mut scratch.0;
    let ts = match start.warp {
        Some(m) => fixed.template_warped(template, (centre.x, centre.y), m, side),
        None => fixed.template(template, &Grid::new(centre.x - hf - 1.0, centre.y - hf - 1.0), side),
    };
    if ts.t <= 0 {
        return Err(KltFailure::Flat);
    }
    // The normalised template's matrix is H = c²/4·H_G with c = n/ΣT; its smallest eigenvalue per pixel is
    // compared with the threshold (det/λ_max, stable where the two eigenvalues are far apart).
    let (gxx, gxy, gyy) = (ts.gxx as f32, ts.gxy as f32, ts.gyy as f32);
    let det = i64::from(ts.gxx) * i64::from(ts.gyy) - i64::from(ts.gxy) * i64::from(ts.gxy);
    let max_eig = 0.5 * (gxx + gyy) + ComplexField::sqrt(0.25 * (gxx - gyy) * (gxx - gyy) + gxy * gxy);
    let c = n / ts.t as f32;
    let min_eig = 0.25 * c * c * (det as f32 / max_eig);
    // (Written so that a NaN is flat.)
    if (min_eig / n).partial_cmp(&config.min_eigenvalue).is_none_or(|o| o == core::cmp::Ordering::Less) {
        return Err(KltFailure::Flat);
    }
    let two_over_det = 2.0 / det as f32;
    let (ixx, ixy, iyy) = (gyy * two_over_det, -gxy * two_over_det, gxx * two_over_det);
    let mut d = d0;
    // A coarse level only starts the next one, which refines it: a twentieth of a pixel of its own is enough.
    let epsilon = if final_level { config.epsilon_px } else { config.epsilon_px.max(0.05) };
    let mut last = None;
    for _ in 0..config.max_iterations.max(1) {
        let p = centre + d;
        if final_level && !target.contains(p.x, p.y, hf + 1.0) {
            return Err(KltFailure::OutOfImage);
        }
        // (A coarse window wholly outside the image has nothing to match.)
        if !final_level && !target.contains(p.x, p.y, -hf) {
            return Err(KltFailure::OutOfImage);
        }
        let ws = fixed.window(target, &Grid::new(p.x - hf, p.y - hf), final_level);
        if ws.w <= 0 {
            return Err(KltFailure::NoMatch);
        }
        let (st, sw) = (i64::from(ts.t), i64::from(ws.w));
        let bx = (st * i64::from(ws.gx_w) - sw * i64::from(ts.gx_t)) as f32 / ws.w as f32;
        let by = (st * i64::from(ws.gy_w) - sw * i64::from(ts.gy_t)) as f32 / ws.w as f32;
        last = Some(ws);
        // Inverse compositional: the template's step, inverted onto the estimate.
        let step = Vector2::new(ixx * bx + ixy * by, ixy * bx + iyy * by);
        if !(step.x.is_finite() && step.y.is_finite()) {
            return Err(KltFailure::NoMatch);
        }
        d -= step;
        if step.norm_squared() < epsilon * epsilon {
            break;
        }
    }
    if final_level {
        // The RMS of w − t over the last window sampled: c²·(α²ΣW² − 2αΣWT + ΣT²)/n with α = ΣT/ΣW.
        // (In f32, as the rest: no soft-float double on a Cortex-M4F. The terms are at most 2·10⁹, so the sum is
        // within a few hundred units, far below the threshold of 0.01·(ΣT)²/n.)
        let ws = last.unwrap_or_default();
        let alpha = ts.t as f32 / ws.w as f32;
        let sum_sq = alpha * alpha * ws.ww as f32 - 2.0 * alpha * ws.w_t as f32 + ts.tt as f32;
        let residual_sq = c * c * sum_sq.max(0.0) / n;
        let within = residual_sq.partial_cmp(&(config.max_residual * config.max_residual));
        if within.is_none_or(|o| o == core::cmp::Ordering::Greater) {
            return Err(KltFailure::NoMatch);
        }
    }
    Ok(d)
}
