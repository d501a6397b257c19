//! FAST-9 corners (E. Rosten, T. Drummond, *Machine learning for high-speed corner detection*, ECCV 2006): a pixel
//! is a corner when 9 contiguous pixels of the 16 on the Bresenham circle of radius 3 around it are all brighter
//! than it by more than the threshold `t`, or all darker by more than `t`. Its score is the largest `t` for which
//! it is still a corner (OpenCV's FAST score), so that a corner kept at a low threshold ranks by its contrast.

use super::image::Level;

/// The circle of radius 3, clockwise from the top (column, row offsets).
const CIRCLE: [(i32, i32); 16] = [
    (0, -3),
    (1, -3),
    (2, -2),
    (3, -1),
    (3, 0),
    (3, 1),
    (2, 2),
    (1, 3),
    (0, 3),
    (-1, 3),
    (-2, 2),
    (-3, 1),
    (-3, 0),
    (-3, -1),
    (-2, -2),
    (-1, -3),
];

/// The pixels of a FAST circle must stay inside the image: this far from every edge.
pub const BORDER: usize = 3;

/// The score of `(x, y)` as a FAST-9 corner at threshold `threshold` (the largest threshold at which it is one,
/// `> threshold`), or `None` if it is not a corner. `(x, y)` must be at least [`BORDER`] pixels inside the level.
#[inline]
pub fn score(level: &Level<'_>, x: usize, y: usize, threshold: u8) -> Option<u8> {
    let w = level.width as isize;
    let centre = (y * level.width + x) as isize;
    let px = level.pixels;
    let p = i16::from(px[centre as usize]);
    let t = i16::from(threshold);
    let at = |k: usize| i16::from(px[(centre + CIRCLE[k].1 as isize * w + CIRCLE[k].0 as isize) as usize]) - p;
    // Any arc of 9 of the 16 contains at least two of the four compass points.
    let compass = [at(0), at(4), at(8), at(12)];
    let bright = compass.iter().filter(|&&d| d > t).count();
    let dark = compass.iter().filter(|&&d| d < -t).count();
    if bright < 2 && dark < 2 {
        return None;
    }
    let mut d = [0i16; 16];
    for (k, v) in d.iter_mut().enumerate() {
        *v = at(k);
    }
    // The best arc: the largest over the 16 starts of the smallest difference along 9 pixels, for either sign.
    let (mut best_bright, mut best_dark) = (i16::MIN, i16::MIN);
    for start in 0..16 {
        let (mut lo, mut hi) = (i16::MAX, i16::MIN);
        for k in 0..9 {
            let v = d[(start + k) & 15];
            lo = lo.min(v);
            hi = hi.max(v);
        }
        best_bright = best_bright.max(lo);
        best_dark = best_dark.max(-hi);
    }
    let s = best_bright.max(best_dark);
    // (A difference of 255 at most: the score fits a u8.)
    (s > t).then(|| (s - 1) as u8)
}

/// A corner candidate: position (level-0 pixels) and score.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column, pixels.
    pub x: u16,
    /// Row, pixels.
    pub y: u16,
    /// FAST score.
    pub score: u8,
}

/// The `K` best-scoring corners (threshold `threshold`) of the rectangle `[x0, x1) × [y0, y1)` of `level`, clamped
/// to [`BORDER`] from the edges, best first, with non-maximum suppression over the 3×3 neighbourhood (a corner is
/// kept only if no neighbour scores higher). Returns how many were found (at most `K`).
pub fn best_in_rect<const K: usize>(
    level: &Level<'_>,
    (x0, y0, x1, y1): (usize, usize, usize, usize),
    threshold: u8,
    out: &mut [Corner; K],
) -> usize {
    if K == 0 {
        return 0;
    }
    let (x0, y0) = (x0.max(BORDER + 1), y0.max(BORDER + 1));
    let (x1, y1) = (x1.min(level.width.saturating_sub(BORDER + 1)), y1.min(level.height.saturating_sub(BORDER + 1)));
    let mut n = 0;
    for y in y0..y1 {
        for x in x0..x1 {
            let Some(s) = score(level, x, y, threshold) else { continue };
            if n == K && s <= out[K - 1].score {
                continue;
            }
            // Non-maximum suppression: a neighbour with a higher score (ties broken by position) wins.
            let beaten =
                [(-1i32, -1i32), (0, -1), (1, -1), (-1, 0), (1, 0), (-1, 1), (0, 1), (1, 1)].iter().any(|&(dx, dy)| {
                    let (nx, ny) = ((x as i32 + dx) as usize, (y as i32 + dy) as usize);
                    score(level, nx, ny, threshold).is_some_and(|o| o > s || (o == s && (dy, dx) < (0, 0)))
                });
            if beaten {
                continue;
            }
            // Insert in descending order of score.
            let mut i = n.min(K - 1);
            out[i] = Corner { x: x as u16, y: y as u16, score: s };
            while i > 0 && out[i - 1].score < out[i].score {
                out.swap(i - 1, i);
                i -= 1;
            }
            n = (n + 1).min(K);
        }
    }
    n
}
