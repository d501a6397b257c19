//! Borrowed grayscale images and image pyramids in buffers sized once (no allocation per frame).

use super::VisionError;

/// The most pyramid levels (full resolution included).
pub const MAX_LEVELS: usize = 8;

/// Levels up to this width are smoothed through a row buffer on the stack (separably); wider ones pixel by pixel.
const ROW_BUFFER: usize = 4096;

/// A borrowed 8-bit grayscale image: `height` rows of `width` pixels, row `y` starting at `y·stride`.
#[derive(Clone, Copy, Debug)]
pub struct GrayImage<'a> {
    pixels: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> GrayImage<'a> {
    /// A view of `pixels`; refused when a dimension is zero, `stride < width`, or the rows do not fit.
    pub fn new(pixels: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self, VisionError> {
        let needed = height.checked_sub(1).and_then(|r| r.checked_mul(stride)).and_then(|n| n.checked_add(width));
        if width == 0 || height == 0 || stride < width || needed.is_none_or(|n| n > pixels.len()) {
            return Err(VisionError::ImageLayout { width, height, stride, bytes: pixels.len() });
        }
        Ok(Self { pixels, width, height, stride })
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Row `y` (its `width` pixels).
    pub fn row(&self, y: usize) -> &'a [u8] {
        &self.pixels[y * self.stride..y * self.stride + self.width]
    }
}

/// One level of a pyramid: `height` rows of `width` pixels, packed.
#[derive(Clone, Copy, Debug)]
pub struct Level<'a> {
    pub(super) pixels: &'a [u8],
    pub(super) width: usize,
    pub(super) height: usize,
}

impl Level<'_> {
    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixel at column `x`, row `y` (inside the level).
    #[inline(always)]
    pub fn at(&self, x: usize, y: usize) -> u8 {
        self.pixels[y * self.width + x]
    }

    /// Whether `(x, y)` is at least `margin` pixels inside the level, so that a bilinear sample within `margin − 1`
    /// of it stays inside.
    #[inline(always)]
    pub fn contains(&self, x: f32, y: f32, margin: f32) -> bool {
        x >= margin && y >= margin && x <= self.width as f32 - 1.0 - margin && y <= self.height as f32 - 1.0 - margin
    }

    /// Bilinear interpolation at `(x, y)`, which must satisfy `0 ≤ x < width − 1`, `0 ≤ y < height − 1`
    /// ([`contains`](Self::contains) with a margin of at least 0).
    #[inline(always)]
    pub fn bilinear(&self, x: f32, y: f32) -> f32 {
        // (Truncation is the floor for the non-negative coordinates allowed here.)
        let (x0, y0) = (x as usize, y as usize);
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * self.width + x0;
        let (p00, p01) = (f32::from(self.pixels[i]), f32::from(self.pixels[i + 1]));
        let (p10, p11) = (f32::from(self.pixels[i + self.width]), f32::from(self.pixels[i + self.width + 1]));
        let top = p00 + (p01 - p00) * ax;
        let bottom = p10 + (p11 - p10) * ax;
        top + (bottom - top) * ay
    }
}

/// The width and height of level `l` of an image of `width × height` (each halved, rounded down, per level).
pub const fn level_size(width: usize, height: usize, l: usize) -> (usize, usize) {
    (width >> l, height >> l)
}

/// The bytes a pyramid of `levels` levels of a `width × height` image needs.
pub const fn pyramid_bytes(width: usize, height: usize, levels: usize) -> usize {
    let mut total = 0;
    let mut l = 0;
    while l < levels {
        let (w, h) = level_size(width, height, l);
        total += w * h;
        l += 1;
    }
    total
}

/// An image pyramid in a buffer given once: level 0 is a copy of the image, level `l + 1` the level `l` smoothed
/// by the binomial kernel `[1 2 1]/4` in each direction and taken at every second pixel (edges clamped), so that
/// pixel `(x, y)` of level `l` is centred on pixel `(2ˡx, 2ˡy)` of level 0.
#[derive(Debug)]
pub struct Pyramid<B> {
    buffer: B,
    width: usize,
    height: usize,
    levels: usize,
}

impl<B: AsRef<[u8]> + AsMut<[u8]>> Pyramid<B> {
    /// A pyramid for `width × height` images with `levels` levels (1 to [`MAX_LEVELS`], each at least 8×8
    /// pixels) in `buffer`, which must hold [`pyramid_bytes`].
    pub fn new(buffer: B, width: usize, height: usize, levels: usize) -> Result<Self, VisionError> {
        let (w, h) = level_size(width, height, levels.saturating_sub(1));
        if levels == 0 || levels > MAX_LEVELS || w < 8 || h < 8 {
            return Err(VisionError::PyramidLevels { width, height, levels });
        }
        let needed = pyramid_bytes(width, height, levels);
        if buffer.as_ref().len() < needed {
            return Err(VisionError::BufferTooSmall { needed, given: buffer.as_ref().len() });
        }
        Ok(Self { buffer, width, height, levels })
    }

    /// The number of levels.
    pub fn levels(&self) -> usize {
        self.levels
    }

    /// Level `l` (`l < levels`).
    pub fn level(&self, l: usize) -> Level<'_> {
        let offset = pyramid_bytes(self.width, self.height, l);
        let (width, height) = level_size(self.width, self.height, l);
        Level { pixels: &self.buffer.as_ref()[offset..offset + width * height], width, height }
    }

    /// Builds the pyramid of `image`, which must have the pyramid's size.
    pub fn build(&mut self, image: &GrayImage<'_>) -> Result<(), VisionError> {
        if image.width() != self.width || image.height() != self.height {
            return Err(VisionError::ImageSize {
                expected: (self.width, self.height),
                got: (image.width(), image.height()),
            });
        }
        let (width, height, levels) = (self.width, self.height, self.levels);
        let buffer = self.buffer.as_mut();
        for y in 0..height {
            buffer[y * width..(y + 1) * width].copy_from_slice(image.row(y));
        }
        for l in 1..levels {
            let (below, here) = buffer.split_at_mut(pyramid_bytes(width, height, l));
            let (bw, bh) = level_size(width, height, l - 1);
            let src = &below[pyramid_bytes(width, height, l - 1)..];
            let (w, h) = level_size(width, height, l);
            if bw <= ROW_BUFFER {
                // Separable: the vertical [1 2 1] of the three source rows into one row of sums, then the
                // horizontal [1 2 1] at every second column.
                let mut sums = [0u16; ROW_BUFFER];
                for y in 0..h {
                    let [r0, r1, r2] =
                        [(2 * y).saturating_sub(1), 2 * y, (2 * y + 1).min(bh - 1)].map(|r| &src[r * bw..(r + 1) * bw]);
                    for (((s, &a), &b), &c) in sums[..bw].iter_mut().zip(r0).zip(r1).zip(r2) {
                        *s = u16::from(a) + 2 * u16::from(b) + u16::from(c);
                    }
                    let out = &mut here[y * w..(y + 1) * w];
                    let edge = |x: usize| {
                        let (l, c, r) = ((2 * x).saturating_sub(1), 2 * x, (2 * x + 1).min(bw - 1));
                        ((u32::from(sums[l]) + 2 * u32::from(sums[c]) + u32::from(sums[r]) + 8) / 16) as u8
                    };
                    // The columns whose three sources are inside, in a loop without clamps (which the compiler
                    // vectorises; at most 4·255·4 + 8 < 2¹⁶, so in 16 bits), and the edge columns apart.
                    let inside = ((bw - 1) / 2).min(w);
                    out[0] = edge(0);
                    for (x, o) in out.iter_mut().enumerate().take(inside).skip(1) {
                        let i = 2 * x;
                        *o = ((sums[i - 1] + 2 * sums[i] + sums[i + 1] + 8) >> 4) as u8;
                    }
                    for (x, o) in out.iter_mut().enumerate().skip(inside.max(1)) {
                        *o = edge(x);
                    }
                }
                continue;
            }
            for y in 0..h {
                let rows = [(2 * y).saturating_sub(1), 2 * y, (2 * y + 1).min(bh - 1)];
                for x in 0..w {
                    let cols = [(2 * x).saturating_sub(1), 2 * x, (2 * x + 1).min(bw - 1)];
                    let mut sum = 0u32;
                    for (ry, wy) in rows.iter().zip([1u32, 2, 1]) {
                        let row = &src[ry * bw..];
                        sum += wy * (u32::from(row[cols[0]]) + 2 * u32::from(row[cols[1]]) + u32::from(row[cols[2]]));
                    }
                    here[y * w + x] = ((sum + 8) / 16) as u8;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_level_is_the_binomial_smoothing_of_the_one_below_at_every_second_pixel() {
        let mut rng = crate::vision::ransac::Rng(11);
        for (width, height) in [(32, 32), (33, 35), (41, 37), (64, 45), (ROW_BUFFER + 3, 34)] {
            let pixels: Vec<u8> = (0..width * height).map(|_| rng.below(256) as u8).collect();
            let levels = 3;
            let mut buffer = std::vec![0u8; pyramid_bytes(width, height, levels)];
            let mut pyramid = Pyramid::new(&mut buffer[..], width, height, levels).expect("a pyramid");
            pyramid.build(&GrayImage::new(&pixels, width, height, width).expect("an image")).expect("built");
            for l in 1..levels {
                let (below, here) = (pyramid.level(l - 1), pyramid.level(l));
                let at = |x: isize, y: isize| {
                    let (x, y) = (x.clamp(0, below.width as isize - 1), y.clamp(0, below.height as isize - 1));
                    u32::from(below.at(x as usize, y as usize))
                };
                for y in 0..here.height {
                    for x in 0..here.width {
                        let (cx, cy) = (2 * x as isize, 2 * y as isize);
                        let mut sum = 0;
                        for (dy, wy) in [(-1, 1), (0, 2), (1, 1)] {
                            for (dx, wx) in [(-1, 1), (0, 2), (1, 1)] {
                                sum += wy * wx * at(cx + dx, cy + dy);
                            }
                        }
                        assert_eq!(u32::from(here.at(x, y)), (sum + 8) / 16, "{width}×{height}, level {l}, ({x}, {y})");
                    }
                }
            }
        }
    }
}
