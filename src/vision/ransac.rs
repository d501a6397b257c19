//! Outlier rejection with a known rotation: the two-point RANSAC of C. Troiani, A. Martinelli, C. Laugier,
//! D. Scaramuzza, *2-point-based outlier rejection for camera-IMU systems with applications to micro aerial
//! vehicles*, ICRA 2014. With the rotation `R = cam_cur_from_cam_prev` from the gyro, the epipolar constraint of a
//! correspondence `x₁ ↔ x₂` (normalised homogeneous coordinates) `x₂ᵀ·[t]×·R·x₁ = 0` is linear in the translation
//! direction: `t·a = 0` with `a = (R·x₁) × x₂`; two correspondences give `t = a₁ × a₂`. A correspondence is an
//! inlier when `x₂` lies within the threshold of its epipolar line `E·x₁`, `E = [t]×·R` (distance on the normalised
//! image plane). Under a pure rotation every `a` vanishes and every correspondence is an inlier, as it should be.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

/// A small deterministic generator (xorshift64*, S. Vigna 2016): the same input gives the same tracks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Rng(pub u64);

impl Rng {
    /// The next number in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        let mut x = self.0.max(1);
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        ((x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 32) as usize) % n
    }
}

/// Whether `x2` lies within `threshold` of the epipolar line of `x1` under `E = [t]×·R` (normalised image units),
/// given `r1 = R·x1`; compared squared, without a root or a division. A line of no direction (`t` along `r1`) admits
/// every point.
#[inline(always)]
fn within_epipolar(t: &Vector3<f32>, r1: &Vector3<f32>, x2: &Vector3<f32>, threshold: f32) -> bool {
    let line = t.cross(r1);
    let norm_sq = line.x * line.x + line.y * line.y;
    let d = line.dot(x2);
    norm_sq <= f32::EPSILON * f32::EPSILON || d * d <= threshold * threshold * norm_sq
}

/// Marks in `inlier` the correspondences `(x1[k], x2[k])` (normalised coordinates) consistent with one translation
/// direction under `cam_cur_from_cam_prev`, by `iterations` two-point hypotheses; `threshold` is the largest
/// distance from the epipolar line, normalised image units. Returns the number of inliers. With fewer than 3
/// correspondences every one is an inlier.
pub fn two_point(
    x1: &[Vector2<f32>],
    x2: &[Vector2<f32>],
    cam_cur_from_cam_prev: &UnitQuaternion<f32>,
    threshold: f32,
    iterations: usize,
    rng: &mut Rng,
    inlier: &mut [bool],
) -> usize {
    let n = x1.len().min(x2.len()).min(inlier.len());
    let h = |x: &Vector2<f32>| Vector3::new(x.x, x.y, 1.0);
    if n < 3 {
        inlier[..n].fill(true);
        return n;
    }
    // (A matrix once: a quaternion rotation per point and hypothesis took most of the time.)
    let r = cam_cur_from_cam_prev.to_rotation_matrix();
    let rotated = |k: usize| r * h(&x1[k]);
    let a = |k: usize| rotated(k).cross(&h(&x2[k]));
    let count = |t: &Vector3<f32>| (0..n).filter(|&k| within_epipolar(t, &rotated(k), &h(&x2[k]), threshold)).count();
    let (mut best_t, mut best) = (Vector3::zeros(), 0usize);
    for _ in 0..iterations {
        let i = rng.below(n);
        let j = (i + 1 + rng.below(n - 1)) % n;
        let t = a(i).cross(&a(j));
        let norm = t.norm();
        if norm.partial_cmp(&1e-12) != Some(core::cmp::Ordering::Greater) {
            continue;
        }
        let t = t / norm;
        let c = count(&t);
        if c > best {
            (best_t, best) = (t, c);
        }
    }
    if best == 0 {
        // Every pair degenerate (no parallax): nothing to reject.
        inlier[..n].fill(true);
        return n;
    }
    for (k, flag) in inlier.iter_mut().enumerate().take(n) {
        *flag = within_epipolar(&best_t, &rotated(k), &h(&x2[k]), threshold);
    }
    best
}
