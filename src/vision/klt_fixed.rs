//! The Lucas–Kanade window sums in fixed point (the scheme of OpenCV's `calcOpticalFlowPyrLK`: bilinear weights in
//! 14 bits, intensities as 16-bit integers, products summed in 32 bits), written as plain loops over rows padded to
//! whole groups of 8 columns so that the compiler maps them onto 16-bit SIMD multiply-adds (`pmaddwd` on x86-64,
//! `smlad`/`vmlal` on Arm) without `unsafe`.
//!
//! Every value is an exact integer, so that the result does not depend on how the sums are ordered or vectorised.
//! The bounds that keep them exact:
//! - a sampled intensity is `Σ wᵢ·pᵢ` (weights of 14 bits summing to 2¹⁴, pixels of 8) shifted to [`FRAC_BITS`]
//!   fractional bits: at most 255·2³ = 2040;
//! - a gradient is the difference of two intensities two pixels apart (twice the central difference): |g| ≤ 2040;
//! - a window has at most 21 × 21 = 441 pixels, so that a sum of products is at most 441 · 2040² = 1.835·10⁹ <
//!   2³¹ − 1, in `i32` without overflow.

use super::image::Level;
use super::klt::MAX_HALF_WINDOW;

/// Fractional bits of a sampled intensity (an eighth of a grey level, a quantisation error of σ = 0.036 grey levels,
/// far below the sensors' noise; the bound of the module's sums sets it).
pub(super) const FRAC_BITS: u32 = 3;
const WEIGHT_BITS: u32 = 14;
const SHIFT: u32 = WEIGHT_BITS - FRAC_BITS;
const ROUND: i32 = 1 << (SHIFT - 1);
const ONE: f32 = (1 << WEIGHT_BITS) as f32;
/// Row stride of the window arrays: the widest sampled row (the template's `2·MAX_HALF_WINDOW + 3` columns) in whole
/// groups of 8, and room for the gradients' reads two columns past a padded row.
const COLS: usize = 32;
const MAX_ROWS: usize = 2 * MAX_HALF_WINDOW + 3;
/// Coordinates are clamped to this far outside an image before they are made integers (a point further out samples
/// the edge pixels all the same).
const FAR: f32 = 1.0e6;

/// A grid of unit spacing from its first point: the integer pixel left of and above it, and the four bilinear
/// weights that every point of the grid shares.
#[derive(Clone, Copy, Debug)]
pub(super) struct Grid {
    x: isize,
    y: isize,
    /// Weights of the pixels `(x, y)`, `(x + 1, y)`, `(x, y + 1)`, `(x + 1, y + 1)`; they sum to 2¹⁴.
    w: [i16; 4],
}

impl Grid {
    /// The grid whose first point is `(x0, y0)` (pixels of the level; a non-finite coordinate is taken as 0).
    pub(super) fn new(x0: f32, y0: f32) -> Self {
        let clamp = |v: f32| if v.is_finite() { v.clamp(-FAR, FAR) } else { 0.0 };
        let (x0, y0) = (clamp(x0), clamp(y0));
        // (Floor and rounding by conversions: |x0|, |y0| ≤ FAR, and the weights are in [0, 2¹⁴].)
        let floor = |v: f32| {
            let i = v as i32;
            i - i32::from((i as f32) > v)
        };
        let (fx, fy) = (floor(x0), floor(y0));
        let (ax, ay) = (x0 - fx as f32, y0 - fy as f32);
        let round = |v: f32| (v * ONE + 0.5) as i16;
        let w00 = round((1.0 - ax) * (1.0 - ay));
        let w01 = round(ax * (1.0 - ay));
        let w10 = round((1.0 - ax) * ay);
        Self { x: fx as isize, y: fy as isize, w: [w00, w01, w10, (1i16 << WEIGHT_BITS) - w00 - w01 - w10] }
    }
}

/// The points of a warped template in 16.16 fixed point: the grown window's first point `centre + M·(f, f)`
/// (`f = −h − 1`) and the steps `M·(1, 0)` and `M·(0, 1)`, each rounded once; point `(i, j)` is
/// `first + i·step_x + j·step_y`, exact integers from there (wrapping where a hostile map sends a point off the
/// range: the pixels are then read clamped, and the track fails its tests).
#[derive(Clone, Copy, Debug)]
pub(super) struct WarpGrid {
    first: (i32, i32),
    step_x: (i32, i32),
    step_y: (i32, i32),
}

impl WarpGrid {
    pub(super) fn new(centre: (f32, f32), m: &[f32; 4], side: usize) -> Self {
        // (Rounded half away from zero by the conversion, which saturates far out; not finite is 0.)
        let fixed = |v: f32| {
            let t = if v.is_finite() { v.clamp(-FAR, FAR) * 65536.0 } else { 0.0 };
            (t + if t >= 0.0 { 0.5 } else { -0.5 }) as i32
        };
        let f = -((side / 2) as f32) - 1.0;
        let first = (fixed(centre.0 + (m[0] + m[1]) * f), fixed(centre.1 + (m[2] + m[3]) * f));
        Self { first, step_x: (fixed(m[0]), fixed(m[2])), step_y: (fixed(m[1]), fixed(m[3])) }
    }

    /// Point `(i, j)` of the grid.
    pub(super) fn at(&self, i: usize, j: usize) -> (i32, i32) {
        let (i, j) = (i as i32, j as i32);
        let c = |f: i32, a: i32, b: i32| f.wrapping_add(i.wrapping_mul(a)).wrapping_add(j.wrapping_mul(b));
        (c(self.first.0, self.step_x.0, self.step_y.0), c(self.first.1, self.step_x.1, self.step_y.1))
    }
}

/// The four bilinear weights (14 bits, summing to 2¹⁴) of a 16.16 point: from the 14 bits of its fraction,
/// `(2¹⁴ − a)(2¹⁴ − b)`, `a(2¹⁴ − b)`, `(2¹⁴ − a)b` rounded and the last the remainder.
#[inline(always)]
fn bilinear_weights(x: i32, y: i32) -> [i32; 4] {
    const S: i32 = 1 << WEIGHT_BITS;
    let (a, b) = ((x >> 2) & (S - 1), (y >> 2) & (S - 1));
    let round = |v: i32| (v + (S >> 1)) >> WEIGHT_BITS;
    let w00 = round((S - a) * (S - b));
    let w01 = round(a * (S - b));
    let w10 = round((S - a) * b);
    [w00, w01, w10, S - w00 - w01 - w10]
}

/// The template's sums, in the integer units of the module: `Σt, Σt², Σgx·t, Σgy·t, Σgx², Σgx·gy, Σgy²`.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct TemplateSums {
    pub t: i32,
    pub tt: i32,
    pub gx_t: i32,
    pub gy_t: i32,
    pub gxx: i32,
    pub gxy: i32,
    pub gyy: i32,
}

/// One iteration's sums over the new image's window `w`: `Σw, Σgx·w, Σgy·w`, and `Σw², Σw·t` when asked.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct WindowSums {
    pub w: i32,
    pub gx_w: i32,
    pub gy_w: i32,
    pub ww: i32,
    pub w_t: i32,
}

/// The template window and its gradients (rows of [`COLS`], zero past the window's columns), and the sampled rows.
#[derive(Clone, Debug)]
pub(super) struct FixedScratch {
    ext: [i16; MAX_ROWS * COLS],
    t: [i16; MAX_ROWS * COLS],
    gx: [i16; MAX_ROWS * COLS],
    gy: [i16; MAX_ROWS * COLS],
    /// All ones in the window's columns, zero past them (for `&`).
    mask: [i16; COLS],
    side: usize,
}

impl Default for FixedScratch {
    fn default() -> Self {
        let z = [0i16; MAX_ROWS * COLS];
        Self { ext: z, t: z, gx: z, gy: z, mask: [0; COLS], side: 0 }
    }
}

/// The two image rows under row `j` of `grid`, `n` pixels each from its column: borrowed from the level where they
/// are inside it, else gathered into `buf` with the image extended by its edge pixels. The values are the same
/// either way.
#[inline(always)]
fn rows<'b>(
    level: &Level<'b>,
    grid: &Grid,
    j: usize,
    n: usize,
    buf: &'b mut [u8; 2 * (COLS + 1)],
) -> (&'b [u8], &'b [u8]) {
    let (w, h) = (level.width as isize, level.height as isize);
    let y = grid.y + j as isize;
    if grid.x >= 0 && grid.x + n as isize <= w && y >= 0 && y + 1 < h {
        let start = y as usize * level.width + grid.x as usize;
        let pixels: &'b [u8] = level.pixels;
        return (&pixels[start..start + n], &pixels[start + level.width..start + level.width + n]);
    }
    let (top, bottom) = buf.split_at_mut(COLS + 1);
    let (y0, y1) = (y.clamp(0, h - 1) as usize, (y + 1).clamp(0, h - 1) as usize);
    for i in 0..n {
        let x = (grid.x + i as isize).clamp(0, w - 1) as usize;
        top[i] = level.pixels[y0 * level.width + x];
        bottom[i] = level.pixels[y1 * level.width + x];
    }
    (&top[..n], &bottom[..n])
}

/// The `P` interpolated intensities of a row from its two image rows (`P + 1` pixels each).
#[inline(always)]
fn interpolate<const P: usize>(top: &[u8], bottom: &[u8], w: &[i16; 4]) -> [i16; P] {
    let (top, bottom) = (&top[..P + 1], &bottom[..P + 1]);
    let mut out = [0i16; P];
    for i in 0..P {
        let v = i32::from(w[0]) * i32::from(top[i])
            + i32::from(w[1]) * i32::from(top[i + 1])
            + i32::from(w[2]) * i32::from(bottom[i])
            + i32::from(w[3]) * i32::from(bottom[i + 1]);
        out[i] = ((v + ROUND) >> SHIFT) as i16;
    }
    out
}

/// `Σ aᵢ·bᵢ` (a 16-bit multiply-add per pair of lanes).
#[inline(always)]
fn dot<const P: usize>(a: &[i16; P], b: &[i16; P]) -> i32 {
    let mut s = 0i32;
    for i in 0..P {
        s += i32::from(a[i]) * i32::from(b[i]);
    }
    s
}

/// `Σ aᵢ·bᵢ` over the first `P` columns of the first `rows` rows.
#[inline(always)]
fn sum_rows<const P: usize>(a: &[i16; MAX_ROWS * COLS], b: &[i16; MAX_ROWS * COLS], rows: usize) -> i32 {
    let row = |x: &[i16; MAX_ROWS * COLS], o: usize| -> [i16; P] { x[o..o + P].try_into().expect("P ≤ COLS") };
    (0..rows.min(MAX_ROWS)).map(|j| dot(&row(a, j * COLS), &row(b, j * COLS))).sum()
}

/// `Σ aᵢ`.
#[inline(always)]
fn sum<const P: usize>(a: &[i16; P]) -> i32 {
    a.iter().map(|&v| i32::from(v)).sum()
}

/// `aᵢ & bᵢ`, lane by lane (a mask).
#[inline(always)]
fn and<const P: usize>(a: &[i16; P], b: &[i16; P]) -> [i16; P] {
    core::array::from_fn(|i| a[i] & b[i])
}

impl FixedScratch {
    /// Samples the template of `side × side` pixels whose first point is `grid`'s (the window grown by one pixel
    /// on each side is sampled for the gradients) and returns its sums.
    pub(super) fn template(&mut self, level: &Level<'_>, grid: &Grid, side: usize) -> TemplateSums {
        // Sides are odd, 3 to 21: the window's padded width and the grown window's.
        match side {
            0..=5 => self.template_in::<8, 8>(level, grid, side),
            6..=7 => self.template_in::<8, 16>(level, grid, side),
            8..=13 => self.template_in::<16, 16>(level, grid, side),
            14..=15 => self.template_in::<16, 24>(level, grid, side),
            _ => self.template_in::<24, 24>(level, grid, side),
        }
    }

    // (Not inlined: inlined into the caller's loops, its loads and multiplies are no longer vectorised, 1.5×
    // slower on the tracker's bench.)
    #[inline(never)]
    fn template_in<const P: usize, const PE: usize>(
        &mut self,
        level: &Level<'_>,
        grid: &Grid,
        side: usize,
    ) -> TemplateSums {
        let side = side.min(2 * MAX_HALF_WINDOW + 1);
        self.side = side;
        for (i, m) in self.mask.iter_mut().enumerate() {
            *m = if i < side { -1 } else { 0 };
        }
        let mut buf = [0u8; 2 * (COLS + 1)];
        for j in 0..side + 2 {
            let (top, bottom) = rows(level, grid, j, PE + 1, &mut buf);
            // (The weights read anew in each row, through `black_box`: hoisted out of the loop, the compiler loses
            // that they are 16-bit and multiplies in 32.)
            let row = interpolate::<PE>(top, bottom, &core::hint::black_box(grid.w));
            self.ext[j * COLS..j * COLS + PE].copy_from_slice(&row);
        }
        self.sums::<P>(side)
    }

    /// [`FixedScratch::template`] of the patch seen through an affine map: the template's pixel at offset `x` from
    /// the window's centre is the level's intensity at `centre + M·x` (`m` row-major), bilinear, the image extended
    /// by its edge pixels. The coordinates are in 16.16 fixed point ([`WarpGrid`]), the weights of 14 bits from
    /// their fraction, rounded as the plain template's. `M = I` is [`FixedScratch::template`] at the grid of
    /// `centre − (h + 1, h + 1)`.
    pub(super) fn template_warped(
        &mut self,
        level: &Level<'_>,
        centre: (f32, f32),
        m: &[f32; 4],
        side: usize,
    ) -> TemplateSums {
        if *m == [1.0, 0.0, 0.0, 1.0] {
            let half = (side / 2) as f32;
            return self.template(level, &Grid::new(centre.0 - half - 1.0, centre.1 - half - 1.0), side);
        }
        match side {
            0..=7 => self.template_warped_in::<8>(level, centre, m, side),
            8..=15 => self.template_warped_in::<16>(level, centre, m, side),
            _ => self.template_warped_in::<24>(level, centre, m, side),
        }
    }

    #[inline(never)]
    fn template_warped_in<const P: usize>(
        &mut self,
        level: &Level<'_>,
        centre: (f32, f32),
        m: &[f32; 4],
        side: usize,
    ) -> TemplateSums {
        let side = side.min(2 * MAX_HALF_WINDOW + 1);
        self.side = side;
        for (i, v) in self.mask.iter_mut().enumerate() {
            *v = if i < side { -1 } else { 0 };
        }
        let n = side + 2;
        let grid = WarpGrid::new(centre, m, side);
        // Inside when the four corners are (an affine map's extremes), with the pixel right of and below each.
        let (w, h) = (level.width as i64, level.height as i64);
        let inside = [(0, 0), (n - 1, 0), (0, n - 1), (n - 1, n - 1)].iter().all(|&(i, j)| {
            let (x, y) = grid.at(i, j);
            let (x, y) = (i64::from(x) >> 16, i64::from(y) >> 16);
            x >= 0 && y >= 0 && x + 1 < w && y + 1 < h
        });
        const N: usize = MAX_ROWS + 1;
        for j in 0..n {
            let row = &mut self.ext[j * COLS..(j + 1) * COLS];
            row[n..].fill(0);
            // The row's coordinates and weights (integer lanes, vectorised), then the four pixels of each point.
            let (mut xs, mut ys) = ([0i32; N], [0i32; N]);
            let (x0, y0) = grid.at(0, j);
            for i in 0..N {
                xs[i] = x0.wrapping_add((i as i32).wrapping_mul(grid.step_x.0));
                ys[i] = y0.wrapping_add((i as i32).wrapping_mul(grid.step_x.1));
            }
            let mut weights = [[0i32; 4]; N];
            for i in 0..N {
                weights[i] = bilinear_weights(xs[i], ys[i]);
            }
            if inside {
                let stride = level.width;
                for (i, out) in row[..n].iter_mut().enumerate() {
                    let k = (ys[i] >> 16) as usize * stride + (xs[i] >> 16) as usize;
                    let (p, w) = (&level.pixels[k..k + stride + 2], &weights[i]);
                    let v = w[0] * i32::from(p[0])
                        + w[1] * i32::from(p[1])
                        + w[2] * i32::from(p[stride])
                        + w[3] * i32::from(p[stride + 1]);
                    *out = ((v + ROUND) >> SHIFT) as i16;
                }
            } else {
                let pixel = |x: i64, y: i64| {
                    let (x, y) = (x.clamp(0, w - 1) as usize, y.clamp(0, h - 1) as usize);
                    i32::from(level.pixels[y * level.width + x])
                };
                for (i, out) in row[..n].iter_mut().enumerate() {
                    let (x, y) = (i64::from(xs[i] >> 16), i64::from(ys[i] >> 16));
                    let w = &weights[i];
                    let v = w[0] * pixel(x, y)
                        + w[1] * pixel(x + 1, y)
                        + w[2] * pixel(x, y + 1)
                        + w[3] * pixel(x + 1, y + 1);
                    *out = ((v + ROUND) >> SHIFT) as i16;
                }
            }
        }
        self.sums::<P>(side)
    }

    /// The template's intensities and gradients from the grown window in `ext`, and their sums.
    #[inline(always)]
    fn sums<const P: usize>(&mut self, side: usize) -> TemplateSums {
        let mask: &[i16; P] = self.mask[..P].try_into().expect("P ≤ COLS");
        for j in 0..side {
            let (above, row, below) = (j * COLS, (j + 1) * COLS, (j + 2) * COLS);
            let (e_above, e_row, e_below) =
                (&self.ext[above + 1..above + 1 + P], &self.ext[row..row + P + 2], &self.ext[below + 1..below + 1 + P]);
            let (mut t, mut gx, mut gy) = ([0i16; P], [0i16; P], [0i16; P]);
            for i in 0..P {
                t[i] = e_row[i + 1] & mask[i];
                gx[i] = (e_row[i + 2] - e_row[i]) & mask[i];
                gy[i] = (e_below[i] - e_above[i]) & mask[i];
            }
            let o = j * COLS;
            self.t[o..o + P].copy_from_slice(&t);
            self.gx[o..o + P].copy_from_slice(&gx);
            self.gy[o..o + P].copy_from_slice(&gy);
        }
        // (Passes over the stored rows, one sum each: the compiler vectorises these, not seven sums at once.)
        let (t, gx, gy) = (&self.t, &self.gx, &self.gy);
        TemplateSums {
            t: (0..side).map(|j| sum::<P>(t[j * COLS..j * COLS + P].try_into().expect("P ≤ COLS"))).sum(),
            tt: sum_rows::<P>(t, t, side),
            gx_t: sum_rows::<P>(gx, t, side),
            gy_t: sum_rows::<P>(gy, t, side),
            gxx: sum_rows::<P>(gx, gx, side),
            gxy: sum_rows::<P>(gx, gy, side),
            gyy: sum_rows::<P>(gy, gy, side),
        }
    }

    /// The sums of the new image's `side × side` window whose first point is `grid`'s, against the template last
    /// sampled (of the same side); `full` adds `Σw²` and `Σw·t`.
    pub(super) fn window(&self, level: &Level<'_>, grid: &Grid, full: bool) -> WindowSums {
        match (self.side, full) {
            (0..=7, false) => self.window_in::<8, false>(level, grid),
            (0..=7, true) => self.window_in::<8, true>(level, grid),
            (8..=15, false) => self.window_in::<16, false>(level, grid),
            (8..=15, true) => self.window_in::<16, true>(level, grid),
            (_, false) => self.window_in::<24, false>(level, grid),
            (_, true) => self.window_in::<24, true>(level, grid),
        }
    }

    // (Not inlined, as the template.)
    #[inline(never)]
    fn window_in<const P: usize, const FULL: bool>(&self, level: &Level<'_>, grid: &Grid) -> WindowSums {
        let mask: &[i16; P] = self.mask[..P].try_into().expect("P ≤ COLS");
        let mut s = WindowSums::default();
        let mut buf = [0u8; 2 * (COLS + 1)];
        for j in 0..self.side {
            let (top, bottom) = rows(level, grid, j, P + 1, &mut buf);
            let w = interpolate::<P>(top, bottom, &core::hint::black_box(grid.w));
            let o = j * COLS;
            let row = |a: &[i16; MAX_ROWS * COLS]| -> [i16; P] { a[o..o + P].try_into().expect("P ≤ COLS") };
            let (wm, gx, gy) = (and(&w, mask), row(&self.gx), row(&self.gy));
            s.w += sum(&wm);
            s.gx_w += dot(&w, &gx);
            s.gy_w += dot(&w, &gy);
            if FULL {
                s.ww += dot(&w, &wm);
                s.w_t += dot(&w, &row(&self.t));
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::ransac::Rng;

    /// The sums by their definitions, in `i64`, from pixels fetched one by one with the image extended by its edges.
    fn reference(level: &Level<'_>, t_grid: &Grid, w_grid: &Grid, side: usize) -> (TemplateSums, WindowSums) {
        let pixel = |x: isize, y: isize| {
            let (x, y) = (x.clamp(0, level.width as isize - 1), y.clamp(0, level.height as isize - 1));
            i64::from(level.pixels[y as usize * level.width + x as usize])
        };
        let sample = |g: &Grid, i: isize, j: isize| {
            let (x, y) = (g.x + i, g.y + j);
            let w = g.w.map(i64::from);
            let v = w[0] * pixel(x, y) + w[1] * pixel(x + 1, y) + w[2] * pixel(x, y + 1) + w[3] * pixel(x + 1, y + 1);
            (v + i64::from(ROUND)) >> SHIFT
        };
        let (mut t, mut w) = ([0i64; 7], [0i64; 5]);
        for j in 0..side as isize {
            for i in 0..side as isize {
                let tv = sample(t_grid, i + 1, j + 1);
                let gx = sample(t_grid, i + 2, j + 1) - sample(t_grid, i, j + 1);
                let gy = sample(t_grid, i + 1, j + 2) - sample(t_grid, i + 1, j);
                let wv = sample(w_grid, i, j);
                for (s, v) in t.iter_mut().zip([tv, tv * tv, gx * tv, gy * tv, gx * gx, gx * gy, gy * gy]) {
                    *s += v;
                }
                for (s, v) in w.iter_mut().zip([wv, gx * wv, gy * wv, wv * wv, wv * tv]) {
                    *s += v;
                }
            }
        }
        let c = |v: i64| i32::try_from(v).expect("the module's bound");
        (
            TemplateSums {
                t: c(t[0]),
                tt: c(t[1]),
                gx_t: c(t[2]),
                gy_t: c(t[3]),
                gxx: c(t[4]),
                gxy: c(t[5]),
                gyy: c(t[6]),
            },
            WindowSums { w: c(w[0]), gx_w: c(w[1]), gy_w: c(w[2]), ww: c(w[3]), w_t: c(w[4]) },
        )
    }

    fn assert_same(a: (TemplateSums, WindowSums), b: (TemplateSums, WindowSums), what: &str) {
        let t = |s: TemplateSums| [s.t, s.tt, s.gx_t, s.gy_t, s.gxx, s.gxy, s.gyy];
        let w = |s: WindowSums| [s.w, s.gx_w, s.gy_w, s.ww, s.w_t];
        assert_eq!((t(a.0), w(a.1)), (t(b.0), w(b.1)), "{what}");
    }

    /// The front end's own generator (deterministic), as a plain function of its state.
    fn next(rng: &mut Rng) -> u64 {
        rng.below(1 << 31) as u64
    }

    #[test]
    fn the_sums_are_their_definitions_inside_at_the_edges_and_outside() {
        let (width, height) = (61usize, 43usize);
        let mut state = Rng(7);
        let pixels: Vec<u8> = (0..width * height).map(|_| next(&mut state) as u8).collect();
        let level = Level { pixels: &pixels, width, height };
        let mut scratch = FixedScratch::default();
        for case in 0..3000 {
            let side = 3 + 2 * (next(&mut state) as usize % 10);
            let coordinate = |s: &mut Rng, n: usize| (next(s) % 1_000_000) as f32 / 1e6 * (n as f32 + 30.0) - 15.0;
            let (x, y) = (coordinate(&mut state, width), coordinate(&mut state, height));
            let (dx, dy) = (coordinate(&mut state, 6) - 3.0, coordinate(&mut state, 6) - 3.0);
            let (t_grid, w_grid) = (Grid::new(x - 1.0, y - 1.0), Grid::new(x + dx, y + dy));
            let template = scratch.template(&level, &t_grid, side);
            let window = scratch.window(&level, &w_grid, true);
            let partial = scratch.window(&level, &w_grid, false);
            assert_eq!([partial.w, partial.gx_w, partial.gy_w], [window.w, window.gx_w, window.gy_w]);
            let what = format!("case {case}: side {side} at ({x}, {y}) + ({dx}, {dy})");
            assert_same((template, window), reference(&level, &t_grid, &w_grid, side), &what);
        }
    }

    #[test]
    fn the_largest_window_on_the_hardest_pattern_does_not_overflow() {
        // Columns alternating in pairs between 0 and 255 give the largest gradients; the new image bright where
        // they are positive makes Σgx·w as large as it gets.
        let (width, height) = (40usize, 30usize);
        let template: Vec<u8> = (0..width * height).map(|k| if (k % width) / 2 % 2 == 0 { 0 } else { 255 }).collect();
        let level = Level { pixels: &template, width, height };
        let mut scratch = FixedScratch::default();
        let grid = Grid::new(5.0, 3.0);
        let sums = scratch.template(&level, &grid, 21);
        let expected = reference(&level, &grid, &grid, 21);
        assert_same((sums, scratch.window(&level, &grid, true)), expected, "21 × 21");
        assert!(sums.gxx > 1_000_000_000, "{sums:?}");
    }

    #[test]
    fn fixed_point_sampling_follows_the_bilinear_interpolation() {
        let (width, height) = (32usize, 32usize);
        let mut state = Rng(3);
        let pixels: Vec<u8> = (0..width * height).map(|_| next(&mut state) as u8).collect();
        let level = Level { pixels: &pixels, width, height };
        let mut scratch = FixedScratch::default();
        for _ in 0..200 {
            let (x, y) =
                ((next(&mut state) % 10_000) as f32 / 1e3 + 5.0, (next(&mut state) % 10_000) as f32 / 1e3 + 5.0);
            let sums = scratch.template(&level, &Grid::new(x - 1.0, y - 1.0), 3);
            let mut exact = 0.0;
            for j in 0..3 {
                for i in 0..3 {
                    exact += level.bilinear(x + i as f32, y + j as f32);
                }
            }
            let fixed = sums.t as f32 / (1 << FRAC_BITS) as f32;
            assert!((fixed - exact).abs() < 9.0 * 0.5 / (1 << FRAC_BITS) as f32 + 1e-3, "{fixed} against {exact}");
        }
    }

    #[test]
    fn the_warped_template_is_its_definition_and_the_plain_one_under_the_identity() {
        let (width, height) = (61usize, 43usize);
        let mut state = Rng(11);
        let pixels: Vec<u8> = (0..width * height).map(|_| next(&mut state) as u8).collect();
        let level = Level { pixels: &pixels, width, height };
        let mut scratch = FixedScratch::default();
        let unit = |s: &mut Rng| (next(s) % 1_000_000) as f32 / 1e6;
        for case in 0..2000 {
            let side = 3 + 2 * (next(&mut state) as usize % 10);
            let half = (side / 2) as f32;
            let (x, y) =
                (unit(&mut state) * (width as f32 + 20.0) - 10.0, unit(&mut state) * (height as f32 + 20.0) - 10.0);
            let what = format!("case {case}: side {side} at ({x}, {y})");
            let plain = scratch.template(&level, &Grid::new(x - half - 1.0, y - half - 1.0), side);
            let warped = scratch.template_warped(&level, (x, y), &[1.0, 0.0, 0.0, 1.0], side);
            assert_same((plain, WindowSums::default()), (warped, WindowSums::default()), &what);
            // A rotation by up to 0.3 rad and a scale within ±20%, against sums taken pixel by pixel.
            let (angle, scale) = (0.6 * unit(&mut state) - 0.3, 0.8 + 0.4 * unit(&mut state));
            let (c, s) = (scale * angle.cos(), scale * angle.sin());
            let m = [c, -s, s, c + 0.1 * unit(&mut state)];
            let sums = scratch.template_warped(&level, (x, y), &m, side);
            let pixel = |px: isize, py: isize| {
                let (px, py) = (px.clamp(0, width as isize - 1), py.clamp(0, height as isize - 1));
                i64::from(pixels[py as usize * width + px as usize])
            };
            // The points in 16.16 fixed point from the rounded first point and steps, in i64; the weights from
            // the fraction's top 14 bits.
            let grid = WarpGrid::new((x, y), &m, side);
            let sample = |i: isize, j: isize| {
                let (i, j) = (i as i64, j as i64);
                let px = i64::from(grid.first.0) + i * i64::from(grid.step_x.0) + j * i64::from(grid.step_y.0);
                let py = i64::from(grid.first.1) + i * i64::from(grid.step_x.1) + j * i64::from(grid.step_y.1);
                let (ix, iy) = (px.div_euclid(65536), py.div_euclid(65536));
                let (a, b) = (px.rem_euclid(65536) >> 2, py.rem_euclid(65536) >> 2);
                let s = 1i64 << 14;
                let w00 = ((s - a) * (s - b) + s / 2) >> 14;
                let w01 = (a * (s - b) + s / 2) >> 14;
                let w10 = ((s - a) * b + s / 2) >> 14;
                let w11 = s - w00 - w01 - w10;
                let (ix, iy) = (ix as isize, iy as isize);
                let v = w00 * pixel(ix, iy)
                    + w01 * pixel(ix + 1, iy)
                    + w10 * pixel(ix, iy + 1)
                    + w11 * pixel(ix + 1, iy + 1);
                (v + i64::from(ROUND)) >> SHIFT
            };
            // The rounded grid is within 2⁻¹⁶ px per step of the map's points.
            let (fx, fy) = (grid.first.0 as f32 / 65536.0, grid.first.1 as f32 / 65536.0);
            let f = -half - 1.0;
            assert!((fx - (x + (m[0] + m[1]) * f)).abs() < 1e-3 && (fy - (y + (m[2] + m[3]) * f)).abs() < 1e-3);
            let mut t = [0i64; 7];
            for j in 0..side as isize {
                for i in 0..side as isize {
                    let tv = sample(i + 1, j + 1);
                    let gx = sample(i + 2, j + 1) - sample(i, j + 1);
                    let gy = sample(i + 1, j + 2) - sample(i + 1, j);
                    for (s, v) in t.iter_mut().zip([tv, tv * tv, gx * tv, gy * tv, gx * gx, gx * gy, gy * gy]) {
                        *s += v;
                    }
                }
            }
            let got = [sums.t, sums.tt, sums.gx_t, sums.gy_t, sums.gxx, sums.gxy, sums.gyy].map(i64::from);
            assert_eq!(got, t, "{what}, warp {m:?}");
        }
    }
}
