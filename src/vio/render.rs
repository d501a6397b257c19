//! Rendered images with known geometry (the beginning of issue 16's renderer): a textured plane in front of the
//! first camera, seen by a pinhole camera at any pose, each pixel the mean of 4×4 samples over its area. Every
//! pixel's scene point is known, so a tracked corner's true position in every frame is known
//! ([`PlaneScene::reproject`]).
//!
//! The texture is blocks of random grey (9 texture units wide, grey 40–199) with soft edges (a smooth ramp of
//! 0.15 block on each side: band-limited like an image through a lens, so that 4×4 samples integrate it without
//! stepping), plus a smooth wave of ±15 grey levels.

use nalgebra::{UnitQuaternion, Vector2, Vector3};

use crate::camera::PinholeRadTan;

/// The grey level of block `(bx, by)`: a hash of the indices, 40–199.
fn block(bx: i64, by: i64) -> f64 {
    let mut h = (bx.wrapping_mul(0x9E37_79B9) ^ by.wrapping_mul(0x85EB_CA6B)) as u64;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    40.0 + (h % 160) as f64
}

/// The blocks along one axis around `t` (block units) and their weights.
fn blocks_1d(t: f64) -> [(i64, f64); 2] {
    let b = t.floor();
    let f = t - b;
    // The neighbour's weight across an edge at distance d (block units): ½ at the edge, 0 from 0.15 on.
    let ramp = |d: f64| {
        let x = (1.0 - d / 0.15).clamp(0.0, 1.0);
        0.5 * x * x * (3.0 - 2.0 * x)
    };
    let b = b as i64;
    if f < 0.5 {
        let w = ramp(f);
        [(b, 1.0 - w), (b - 1, w)]
    } else {
        let w = ramp(1.0 - f);
        [(b, 1.0 - w), (b + 1, w)]
    }
}

/// The texture at `(x, y)`, texture units.
pub fn texture(x: f64, y: f64) -> f64 {
    let mut v = 0.0;
    for (bx, wx) in blocks_1d(x / 9.0) {
        for (by, wy) in blocks_1d(y / 9.0) {
            v += wx * wy * block(bx, by);
        }
    }
    v + 15.0 * (0.05 * x).sin() * (0.07 * y).cos()
}

/// A textured plane `z = distance_m` in the frame of a first camera (z forward, x right, y down), its texture in
/// units of `texture_unit_m`, seen by `camera` (distortion ignored: a pinhole) at `width × height`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneScene {
    /// The camera.
    pub camera: PinholeRadTan<f64>,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Distance of the plane from the first camera, m.
    pub distance_m: f64,
    /// Size of a texture unit on the plane, m.
    pub texture_unit_m: f64,
}

impl PlaneScene {
    /// The image seen by the camera with orientation `cam_from_first` and centre `centre_in_first_m` (in the first
    /// camera's frame), times `gain` (exposure), rounded to 8 bits.
    pub fn render(
        &self,
        cam_from_first: &UnitQuaternion<f64>,
        centre_in_first_m: &Vector3<f64>,
        gain: f64,
    ) -> std::vec::Vec<u8> {
        let c = &self.camera;
        let first_from_cam = cam_from_first.inverse();
        let mut out = std::vec![0u8; self.width * self.height];
        for v in 0..self.height {
            for u in 0..self.width {
                let mut sum = 0.0;
                for sy in 0..4 {
                    for sx in 0..4 {
                        let (pu, pv) = (u as f64 + (sx as f64 - 1.5) / 4.0, v as f64 + (sy as f64 - 1.5) / 4.0);
                        let ray = first_from_cam * Vector3::new((pu - c.cx) / c.fx, (pv - c.cy) / c.fy, 1.0);
                        let s = (self.distance_m - centre_in_first_m.z) / ray.z;
                        let p = centre_in_first_m + ray * s;
                        sum += texture(p.x / self.texture_unit_m + 1000.0, p.y / self.texture_unit_m + 1000.0);
                    }
                }
                out[v * self.width + u] = (sum / 16.0 * gain).round().clamp(0.0, 255.0) as u8;
            }
        }
        out
    }

    /// Where the scene point seen at pixel `uv_first` by the first camera appears in the camera at the pose.
    pub fn reproject(
        &self,
        uv_first: &Vector2<f64>,
        cam_from_first: &UnitQuaternion<f64>,
        centre_in_first_m: &Vector3<f64>,
    ) -> Vector2<f64> {
        let c = &self.camera;
        let d = self.distance_m;
        let p = Vector3::new((uv_first.x - c.cx) / c.fx * d, (uv_first.y - c.cy) / c.fy * d, d);
        let q = cam_from_first * (p - centre_in_first_m);
        Vector2::new(c.fx * q.x / q.z + c.cx, c.fy * q.y / q.z + c.cy)
    }
}
