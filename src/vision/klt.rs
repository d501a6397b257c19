//! Pyramidal Lucas–Kanade tracking of a point, translation only, in the inverse-compositional form (S. Baker,
//! I. Matthews, *Lucas-Kanade 20 years on: a unifying framework*, IJCV 56(3), 2004, Sec. 3.2; J.-Y. Bouguet,
//! *Pyramidal implementation of the Lucas Kanade feature tracker*, Intel, 2000, for the coarse-to-fine scheme).
//!
//! Both patches are divided by their mean before they are compared (the residual `W/W̄ − T/T̄`), which makes the
//! match invariant to a gain (exposure) change between the frames: without it a ±15% exposure drift biases the
//! translation by tenths of a pixel on textured patches. The template's gradients and the 2×2 Gauss–Newton matrix
//! are computed once per level (the inverse-compositional saving); each iteration samples the new image only.

use nalgebra::{ComplexField, Vector2};

use super::image::Level;
use super::image::MAX_LEVELS;

/// The largest half-width of the window: `2·MAX_HALF_WINDOW + 1` pixels on a side.
pub const MAX_HALF_WINDOW: usize = 10;
const MAX_SIDE: usize = 2 * MAX_HALF_WINDOW + 1;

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

const EXT: usize = MAX_SIDE + 2;
/// The lanes of the residual's sums: the window's arrays are padded with zeros to a multiple of it, and each sum
/// is kept in this many partial sums, which the compiler maps onto SIMD registers where the target has them.
const LANES: usize = 8;
const PADDED: usize = (MAX_SIDE * MAX_SIDE).next_multiple_of(LANES);

/// `Σw, Σgx·w, Σgy·w, Σw², Σw·t` over the padded window, in [`LANES`] partial sums each.
#[inline(always)]
fn window_sums(w: &[f32], t: &[f32], gx: &[f32], gy: &[f32]) -> [f32; 5] {
    let mut acc = [[0f32; LANES]; 5];
    let chunks =
        w.chunks_exact(LANES).zip(t.chunks_exact(LANES)).zip(gx.chunks_exact(LANES).zip(gy.chunks_exact(LANES)));
    for ((w, t), (gx, gy)) in chunks {
        for i in 0..LANES {
            acc[0][i] += w[i];
            acc[1][i] += gx[i] * w[i];
            acc[2][i] += gy[i] * w[i];
            acc[3][i] += w[i] * w[i];
            acc[4][i] += w[i] * t[i];
        }
    }
    acc.map(|lanes| lanes.iter().sum())
}

/// The working arrays of one level's iteration (9 KB, padded to whole SIMD lanes), given by the caller so that tracking many points zeroes them
/// once ([`track_with`]), not at every level of every point.
#[derive(Clone, Debug)]
pub struct KltScratch {
    ext: [f32; EXT * EXT],
    t: [f32; PADDED],
    gx: [f32; PADDED],
    gy: [f32; PADDED],
    w: [f32; PADDED],
}

impl Default for KltScratch {
    fn default() -> Self {
        let z = [0f32; PADDED];
        Self { ext: [0f32; EXT * EXT], t: z, gx: z, gy: z, w: z }
    }
}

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
    let levels = levels.clamp(1, MAX_LEVELS);
    let top = levels - 1;
    let scale_top = 1.0 / (1u32 << top) as f32;
    let mut d = (guess_px - from_px) * scale_top;
    for l in (0..=top).rev() {
        let scale = 1.0 / (1u32 << l) as f32;
        // A coarse level too flat to track hands its start on unchanged, as OpenCV's pyramidal LK does (a coarse
        // level that diverges fails the point: going on from its start finds wrong matches). The coarse levels
        // extend the image by its edge pixels, so that a point near an edge still has them.
        match track_level(scratch, &template(l), &target(l), from_px * scale, d, config, l == 0) {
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
/// `final_level` applies the residual test.
fn track_level(
    scratch: &mut KltScratch,
    template: &Level<'_>,
    target: &Level<'_>,
    centre: Vector2<f32>,
    d0: Vector2<f32>,
    config: &KltConfig,
    final_level: bool,
) -> Result<Vector2<f32>, KltFailure> {
    let h = config.half_window.clamp(1, MAX_HALF_WINDOW);
    let side = 2 * h + 1;
    let n = side * side;
    let hf = h as f32;
    // The template and its central-difference gradients need one more pixel around the window (at the final
    // level; the coarse ones sample the image extended by its edges).
    if final_level && !template.contains(centre.x, centre.y, hf + 2.0) {
        return Err(KltFailure::OutOfImage);
    }
    // The template on the window grown by one pixel (for the central differences), in one grid sampling.
    let ext_side = side + 2;
    let KltScratch { ext, t, gx, gy, w } = scratch;
    template.sample_grid(centre.x - hf - 1.0, centre.y - hf - 1.0, ext_side, &mut ext[..ext_side * ext_side]);
    let mut sum = 0.0;
    for j in 0..side {
        let (above, row, below) = (j * ext_side, (j + 1) * ext_side, (j + 2) * ext_side);
        for i in 0..side {
            let k = j * side + i;
            t[k] = ext[row + i + 1];
            gx[k] = 0.5 * (ext[row + i + 2] - ext[row + i]);
            gy[k] = 0.5 * (ext[below + i + 1] - ext[above + i + 1]);
            sum += t[k];
        }
    }
    if sum <= 0.0 {
        return Err(KltFailure::Flat);
    }
    let inv_mean = n as f32 / sum;
    // The sums run over whole lanes: the padding is zero in every array (the sampling writes the first n only).
    let m = n.next_multiple_of(LANES);
    let (mut hxx, mut hxy, mut hyy) = (0.0f32, 0.0f32, 0.0f32);
    let (mut sgx_t, mut sgy_t, mut stt) = (0.0f32, 0.0f32, 0.0f32);
    for k in 0..n {
        t[k] *= inv_mean;
        gx[k] *= inv_mean;
        gy[k] *= inv_mean;
        hxx += gx[k] * gx[k];
        hxy += gx[k] * gy[k];
        hyy += gy[k] * gy[k];
        sgx_t += gx[k] * t[k];
        sgy_t += gy[k] * t[k];
        stt += t[k] * t[k];
    }
    for a in [&mut t[n..m], &mut gx[n..m], &mut gy[n..m], &mut w[n..m]] {
        a.fill(0.0);
    }
    // Smallest eigenvalue of [[hxx, hxy], [hxy, hyy]].
    let half_trace = 0.5 * (hxx + hyy);
    let min_eig = half_trace - ComplexField::sqrt(0.25 * (hxx - hyy) * (hxx - hyy) + hxy * hxy);
    // (Written so that a NaN is flat.)
    if (min_eig / n as f32).partial_cmp(&config.min_eigenvalue).is_none_or(|o| o == core::cmp::Ordering::Less) {
        return Err(KltFailure::Flat);
    }
    let det = hxx * hyy - hxy * hxy;
    let (ixx, ixy, iyy) = (hyy / det, -hxy / det, hxx / det);
    let mut d = d0;
    // A coarse level only starts the next one, which refines it: a twentieth of a pixel of its own is enough.
    let epsilon = if final_level { config.epsilon_px } else { config.epsilon_px.max(0.05) };
    let mut residual_sq = f32::INFINITY;
    for _ in 0..config.max_iterations.max(1) {
        let c = centre + d;
        if final_level && !target.contains(c.x, c.y, hf + 1.0) {
            return Err(KltFailure::OutOfImage);
        }
        // (A coarse window wholly outside the image has nothing to match.)
        if !final_level && !target.contains(c.x, c.y, -hf) {
            return Err(KltFailure::OutOfImage);
        }
        target.sample_grid(c.x - hf, c.y - hf, side, &mut w[..n]);
        // With r = w·s − t (s = n/Σw, the mean normalisation): Σgx·r = s·Σgx·w − Σgx·t, and
        // Σr² = s²·Σw² − 2s·Σw·t + Σt², from sums taken in one pass.
        let [sum_w, sgx_w, sgy_w, sww, swt] = window_sums(&w[..m], &t[..m], &gx[..m], &gy[..m]);
        if sum_w <= 0.0 {
            return Err(KltFailure::NoMatch);
        }
        let inv_w = n as f32 / sum_w;
        let (bx, by) = (inv_w * sgx_w - sgx_t, inv_w * sgy_w - sgy_t);
        residual_sq = (inv_w * inv_w * sww - 2.0 * inv_w * swt + stt).max(0.0) / n as f32;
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
    let within = residual_sq.partial_cmp(&(config.max_residual * config.max_residual));
    if final_level && within.is_none_or(|o| o == core::cmp::Ordering::Greater) {
        return Err(KltFailure::NoMatch);
    }
    Ok(d)
}
