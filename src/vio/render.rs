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

/// A closed room, an axis-aligned box in the world frame (z up) whose six inner faces carry the texture of
/// [`texture`] (each face its own part of it): every ray from inside hits a face, and no face hides another, so
/// a scene point is visible wherever it projects into the image.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct RoomScene {
    /// The corner with the smallest coordinates, m (world).
    pub min_m: Vector3<f64>,
    /// The opposite corner, m.
    pub max_m: Vector3<f64>,
    /// Size of a texture unit on the faces, m (a grey block is 9 units).
    pub texture_unit_m: f64,
}

impl RoomScene {
    /// The room around a set of positions: their bounding box grown by `margin_m` on every side. Texture blocks of
    /// 0.3 m.
    pub fn around(positions: impl IntoIterator<Item = Vector3<f64>>, margin_m: f64) -> Option<Self> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in positions {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        (lo.iter().chain(hi.iter()).all(|v| v.is_finite()) && margin_m > 0.0).then(|| RoomScene {
            min_m: lo - Vector3::repeat(margin_m),
            max_m: hi + Vector3::repeat(margin_m),
            texture_unit_m: 0.3 / 9.0,
        })
    }

    /// Whether `p` is strictly inside.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|a| p[a] > self.min_m[a] && p[a] < self.max_m[a])
    }

    /// The ray `origin + t·direction` from inside: the `t > 0` where it meets a face, and the face (0–5: −x, +x,
    /// −y, +y, −z, +z). `None` from outside or for a zero direction.
    pub fn hit(&self, origin: &Vector3<f64>, direction: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for a in 0..3 {
            let d = direction[a];
            if d == 0.0 {
                continue;
            }
            let (bound, face) = if d > 0.0 { (self.max_m[a], 2 * a + 1) } else { (self.min_m[a], 2 * a) };
            let t = (bound - origin[a]) / d;
            if t > 0.0 && best.is_none_or(|(b, _)| t < b) {
                best = Some((t, face));
            }
        }
        best.filter(|_| self.contains(origin))
    }

    /// The grey level (0–255 before gain) of the point `p` on `face`.
    pub fn shade(&self, p: &Vector3<f64>, face: usize) -> f64 {
        let (a, b) = match face / 2 {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let offset = 1000.0 + 157.0 * face as f64;
        texture(p[a] / self.texture_unit_m + offset, p[b] / self.texture_unit_m + offset)
    }
}

/// Renders a [`RoomScene`] through a distorted camera: the undistorted ray of every sub-pixel sample is found once,
/// here; [`RoomRenderer::render`] then casts them.
#[derive(Clone, Debug)]
pub struct RoomRenderer {
    scene: RoomScene,
    width: usize,
    height: usize,
    /// Per pixel, row-major, `SAMPLES` rays in the camera frame `(x, y, 1)`; NaN where the distortion cannot be
    /// inverted.
    rays: std::vec::Vec<[f32; 2]>,
}

/// Samples per pixel: a 2 × 2 grid over its area.
pub const SAMPLES: usize = 4;

impl RoomRenderer {
    /// The renderer of `scene` for `camera` at `width × height` (OpenCV radial–tangential distortion).
    pub fn new(scene: RoomScene, camera: &PinholeRadTan<f64>, width: usize, height: usize) -> Self {
        let mut rays = std::vec::Vec::with_capacity(width * height * SAMPLES);
        for v in 0..height {
            for u in 0..width {
                for k in 0..SAMPLES {
                    let (du, dv) = ((k % 2) as f64 * 0.5 - 0.25, (k / 2) as f64 * 0.5 - 0.25);
                    let uv = Vector2::new(u as f64 + du, v as f64 + dv);
                    rays.push(match camera.undistort(&uv) {
                        Some(xy) => [xy.x as f32, xy.y as f32],
                        None => [f32::NAN, f32::NAN],
                    });
                }
            }
        }
        RoomRenderer { scene, width, height, rays }
    }

    /// The image at the camera poses `world_from_cam(v)` of each row `v` (one per sample of a pixel, so that poses
    /// spread over the exposure blur the motion, all equal for none; rows at their own times for a rolling
    /// shutter), times `gain`, plus `noise[k]` on pixel `k` (any length; 0 where missing), rounded to 8 bits. Rows
    /// are shared among `threads` threads.
    pub fn render(
        &self,
        world_from_cam: &[[nalgebra::Isometry3<f64>; SAMPLES]],
        gain: f64,
        noise: &[f32],
        threads: usize,
    ) -> std::vec::Vec<u8> {
        let mut out = std::vec![0u8; self.width * self.height];
        let rows_per = self.height.div_ceil(threads.max(1));
        std::thread::scope(|scope| {
            for (chunk, rows) in out.chunks_mut(rows_per * self.width).enumerate() {
                scope.spawn(move || {
                    let v0 = chunk * rows_per;
                    for (i, px) in rows.iter_mut().enumerate() {
                        let k = v0 * self.width + i;
                        let row = (k / self.width).min(world_from_cam.len().saturating_sub(1));
                        let mut sum = 0.0;
                        let mut n = 0.0;
                        for (s, pose) in world_from_cam.get(row).into_iter().flatten().enumerate() {
                            let [x, y] = self.rays[k * SAMPLES + s];
                            if !x.is_finite() {
                                continue;
                            }
                            let d = pose.rotation * Vector3::new(f64::from(x), f64::from(y), 1.0);
                            let o = pose.translation.vector;
                            if let Some((t, face)) = self.scene.hit(&o, &d) {
                                sum += self.scene.shade(&(o + d * t), face);
                                n += 1.0;
                            }
                        }
                        let grey = if n > 0.0 { sum / n } else { 0.0 } * gain
                            + f64::from(noise.get(k).copied().unwrap_or(0.0));
                        *px = grey.round().clamp(0.0, 255.0) as u8;
                    }
                });
            }
        });
        out
    }
}

/// Settings of [`render_sequence`]. Every field: meaning, unit, default.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Standard deviation of the sensor noise added to each pixel, grey levels. Default 2.
    pub noise_grey: f64,
    /// Relative amplitude of the exposure change: the gain is `1 + a·sin(2π·t/period)`. Default 0.15.
    pub exposure_amplitude: f64,
    /// Period of the exposure change, s. Default 40.
    pub exposure_period_s: f64,
    /// Exposure time, s: the samples of a pixel are spread over it (motion blur); 0 for none. Default 0.
    pub exposure_s: f64,
    /// Threads that share the rows. Default: the machine's cores.
    pub threads: usize,
    /// Seed of the pixel noise (stream 4 of the simulator's ChaCha8). Default 1.
    pub seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            noise_grey: 2.0,
            exposure_amplitude: 0.15,
            exposure_period_s: 40.0,
            exposure_s: 0.0,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            seed: 1,
        }
    }
}

/// Renders every frame of a simulation (made with `SimConfig::scene` = `Some(scene)`) into a EuRoC / ASL folder
/// `mav0` (images `cam0/data/<t_ns>.png`, the IMU, the sensors and the ground truth: [`super::euroc`]), and the
/// room as `mav0/scene.yaml` (`min_m`, `max_m`, `texture_unit_m`); calls `progress(done, total)` after each image.
pub fn render_sequence(
    simulation: &super::sim::Simulation,
    scene: &RoomScene,
    options: &RenderOptions,
    mav0: &std::path::Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<(), super::files::FileError> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let d = &simulation.dataset;
    let cam = &d.camera;
    let (w, h) = (cam.image_width as usize, cam.image_height as usize);
    // The pixels come from the true camera (the dataset states the nominal one).
    let renderer = RoomRenderer::new(*scene, &simulation.true_camera, w, h);
    let (t_start, t_end) = simulation.spline.time_span();
    let t_start_ns = crate::imu::ns_from_s(t_start).unwrap_or(0);
    let offset_ns = crate::imu::ns_from_s(cam.time_offset_s).unwrap_or(0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(options.seed);
    rng.set_stream(4);
    let mut images = std::vec::Vec::with_capacity(d.frames.len());
    let mut noise = std::vec![0f32; w * h];
    let data = mav0.join("cam0/data");
    std::fs::create_dir_all(&data).map_err(|e| super::files::io_error(&data, None, "cannot create", e))?;
    for (k, frame) in d.frames.iter().enumerate() {
        let t_capture = t_start + (frame.t_cam_ns + offset_ns - t_start_ns) as f64 * 1e-9;
        // Row v exposed at t + (v/h − ½)·t_r (a rolling shutter; the simulator's features are taken the same way),
        // each pixel's samples spread over the exposure.
        let t_r = cam.readout_time_s;
        let poses: std::vec::Vec<[nalgebra::Isometry3<f64>; SAMPLES]> = (0..if t_r == 0.0 { 1 } else { h })
            .map(|v| {
                let t_row = t_capture + (v as f64 / h as f64 - 0.5) * t_r;
                core::array::from_fn(|s| {
                    let t = t_row + options.exposure_s * ((s as f64 + 0.5) / SAMPLES as f64 - 0.5);
                    simulation.spline.evaluate(t.clamp(t_start, t_end)).world_from_body * cam.imu_from_cam
                })
            })
            .collect();
        for n in noise.iter_mut() {
            let z: f64 = StandardNormal.sample(&mut rng);
            *n = (z * options.noise_grey) as f32;
        }
        let gain = 1.0
            + options.exposure_amplitude
                * (2.0 * core::f64::consts::PI * (t_capture - t_start) / options.exposure_period_s).sin();
        let pixels = renderer.render(&poses, gain, &noise, options.threads);
        let path = data.join(format!("{}.png", frame.t_cam_ns));
        super::euroc::write_gray_png(&path, w, h, &pixels)?;
        images.push(super::euroc::ImageEntry { t_ns: frame.t_cam_ns, path });
        progress(k + 1, d.frames.len());
    }
    let euroc = super::euroc::Euroc { imu: d.imu.clone(), images, camera: *cam, groundtruth: d.groundtruth.clone() };
    euroc.write(mav0)?;
    // The scene, for tools that score tracks against it (not part of the layout).
    let (lo, hi) = (scene.min_m, scene.max_m);
    let text = format!(
        "# The rendered room (liefuse::vio::render::RoomScene): an axis-aligned box in the world frame, m.\n\
         min_m: [{}, {}, {}]\nmax_m: [{}, {}, {}]\ntexture_unit_m: {}\n",
        lo.x, lo.y, lo.z, hi.x, hi.y, hi.z, scene.texture_unit_m
    );
    let path = mav0.join("scene.yaml");
    std::fs::write(&path, text).map_err(super::files::io(&path))
}
