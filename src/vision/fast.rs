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
    score_at(level.pixels, y * level.width + x, &circle_offsets(level.width), threshold)
}

/// The offsets of the circle's pixels from the centre in an image of `width` columns.
fn circle_offsets(width: usize) -> [isize; 16] {
    CIRCLE.map(|(dx, dy)| dy as isize * width as isize + dx as isize)
}

/// [`score`] at index `centre` of `px` with the circle's offsets.
#[inline(always)]
fn score_at(px: &[u8], centre: usize, offsets: &[isize; 16], threshold: u8) -> Option<u8> {
    let p = i16::from(px[centre]);
    let t = i16::from(threshold);
    let at = |k: usize| i16::from(px[(centre as isize + offsets[k]) as usize]) - p;
    // 1: darker than the centre by more than t; 2: brighter.
    let class = |d: i16| u8::from(d < -t) | (u8::from(d > t) << 1);
    // An arc of 9 of the 16 holds at least one pixel of every opposite pair (k, k + 8), all of one class: the
    // pairs reject most pixels after a few reads (the test order of Rosten's and OpenCV's FAST-9).
    let mut d = [0i16; 16];
    let mut mask = 0b11u8;
    for k in [0usize, 2, 4, 6, 1, 3, 5, 7] {
        d[k] = at(k);
        d[k + 8] = at(k + 8);
        mask &= class(d[k]) | class(d[k + 8]);
        if mask == 0 {
            return None;
        }
    }
    // Nine in a row of the surviving class (around the circle).
    let has_arc = |bit: u8| {
        let mut run = 0;
        for k in 0..16 + 8 {
            if class(d[k & 15]) & bit != 0 {
                run += 1;
                if run >= 9 {
                    return true;
                }
            } else {
                run = 0;
            }
        }
        false
    };
    if !(mask & 1 != 0 && has_arc(1) || mask & 2 != 0 && has_arc(2)) {
        return None;
    }
    // The score: the largest over the 16 starts of the smallest difference along 9 pixels, for either sign. The
    // minima (and maxima) of 9 in a row by doubling: of 2, of 4, of 8, then the ninth.
    let mut e = [0i16; 32];
    e[..16].copy_from_slice(&d);
    e[16..].copy_from_slice(&d);
    let (mut lo2, mut hi2) = ([0i16; 30], [0i16; 30]);
    for k in 0..30 {
        lo2[k] = e[k].min(e[k + 1]);
        hi2[k] = e[k].max(e[k + 1]);
    }
    let (mut lo4, mut hi4) = ([0i16; 28], [0i16; 28]);
    for k in 0..28 {
        lo4[k] = lo2[k].min(lo2[k + 2]);
        hi4[k] = hi2[k].max(hi2[k + 2]);
    }
    let (mut best_bright, mut best_dark) = (i16::MIN, i16::MIN);
    for start in 0..16 {
        let lo = lo4[start].min(lo4[start + 4]).min(e[start + 8]);
        let hi = hi4[start].max(hi4[start + 4]).max(e[start + 8]);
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

/// The widest rectangle [`best_in_rect`] searches, pixels.
pub const MAX_RECT_WIDTH: usize = 2048;

/// The `K` best-scoring corners (threshold `threshold`) of the rectangle `[x0, x1) × [y0, y1)` of `level`, clamped
/// to [`BORDER`] from the edges (and to [`MAX_RECT_WIDTH`] wide), best first, with non-maximum suppression over the
/// 3×3 neighbourhood (a corner is kept only if no neighbour scores higher; of equal neighbours, the first in row
/// order). Returns how many were found (at most `K`). The scores are computed once per pixel, in three rolling rows.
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
    let x1 = x1.min(level.width.saturating_sub(BORDER + 1)).min(x0 + MAX_RECT_WIDTH - 2);
    let y1 = y1.min(level.height.saturating_sub(BORDER + 1));
    if x1 <= x0 || y1 <= y0 {
        return 0;
    }
    // Scores of rows y − 1, y, y + 1 over the columns x0 − 1 ..= x1 (0: not a corner; a corner scores ≥ threshold,
    // so store score + 1).
    let width = x1 - x0 + 2;
    let mut rows = [[0u8; MAX_RECT_WIDTH]; 3];
    let offsets = circle_offsets(level.width);
    let row_scores = |y: usize, row: &mut [u8; MAX_RECT_WIDTH]| {
        let start = y * level.width + x0 - 1;
        for (i, v) in row[..width].iter_mut().enumerate() {
            *v = score_at(level.pixels, start + i, &offsets, threshold).map_or(0, |s| s.saturating_add(1));
        }
    };
    row_scores(y0 - 1, &mut rows[0]);
    row_scores(y0, &mut rows[1]);
    let mut n = 0;
    for y in y0..y1 {
        let (above, here, below) = ((y - y0) % 3, (y - y0 + 1) % 3, (y - y0 + 2) % 3);
        row_scores(y + 1, &mut rows[below]);
        let (a, h, b) = (&rows[above], &rows[here], &rows[below]);
        for i in 1..width - 1 {
            let s = h[i];
            if s == 0 || (n == K && s <= out[K - 1].score.saturating_add(1)) {
                continue;
            }
            // Beaten by a higher neighbour, or an equal one earlier in row order.
            let beaten = a[i - 1] >= s
                || a[i] >= s
                || a[i + 1] >= s
                || h[i - 1] >= s
                || h[i + 1] > s
                || b[i - 1] > s
                || b[i] > s
                || b[i + 1] > s;
            if beaten {
                continue;
            }
            let mut j = n.min(K - 1);
            out[j] = Corner { x: (x0 - 1 + i) as u16, y: y as u16, score: s - 1 };
            while j > 0 && out[j - 1].score < out[j].score {
                out.swap(j - 1, j);
                j -= 1;
            }
            n = (n + 1).min(K);
        }
    }
    n
}
