//! The rendered sequence and the peer's inputs that `benches/vision.rs` and `benches/vision_interleaved.rs` share:
//! a textured plane 4 m ahead (`vio::render::PlaneScene`), the camera swinging left and right and turning (1 cm and
//! 0.3° per frame, 20 frames there and back, played in a loop), and the settings of `optical-flow-lk` 0.6 that match
//! the tracker's (11×11 window, 20 iterations).

use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::{GrayImage, Tracker, TrackerConfig};

/// Pixel positions, as `optical-flow-lk` takes them.
pub type Pixels = Vec<(f32, f32)>;

pub const W: usize = 752;
pub const H: usize = 480;

/// EuRoC-like intrinsics, no distortion.
pub fn camera() -> PinholeRadTan<f32> {
    PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] }
}

/// The frames (image, camera orientation from the first) of the swing there and back, the camera also rolling about
/// its optical axis by `roll_deg` per frame (there and back; with a roll the patches turn, and the tracker sees its
/// templates through the rotation's map).
pub fn sequence(roll_deg: f64) -> Vec<(Vec<u8>, UnitQuaternion<f64>)> {
    let c = camera();
    let camera = PinholeRadTan {
        fx: f64::from(c.fx),
        fy: f64::from(c.fy),
        cx: f64::from(c.cx),
        cy: f64::from(c.cy),
        distortion: [0.0; 4],
    };
    let scene = PlaneScene { camera, width: W, height: H, distance_m: 4.0, texture_unit_m: 0.01 };
    let steps: Vec<i32> = (0..10).chain((1..=10).rev()).collect();
    steps
        .iter()
        .map(|&k| {
            let (pan, roll) = (0.3f64.to_radians() * k as f64, roll_deg.to_radians() * k as f64);
            let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, pan, roll));
            (scene.render(&r, &Vector3::new(0.01 * k as f64, 0.0, 0.0), 1.0), r)
        })
        .collect()
}

/// The rotation from the orientation of the frame before `k` (in the loop) to frame `k`'s.
pub fn rotation(frames: &[(Vec<u8>, UnitQuaternion<f64>)], k: usize) -> UnitQuaternion<f32> {
    let previous = frames[(k + frames.len() - 1) % frames.len()].1;
    (frames[k % frames.len()].1 * previous.inverse()).cast::<f32>()
}

/// For each frame of the second pass of the loop: the points a tracker holds before it and their rotation-predicted
/// starts (the peer tracks these); the tracker is left after the two passes.
pub fn peer_points(
    frames: &[(Vec<u8>, UnitQuaternion<f64>)],
    tracker: &mut Tracker<Vec<u8>, 256>,
) -> Vec<(Pixels, Pixels)> {
    let camera = camera();
    let mut points = Vec::new();
    for k in 0..2 * frames.len() {
        let r = rotation(frames, k);
        let before = tracker.tracks().iter().map(|t| (t.uv_px.x, t.uv_px.y)).collect();
        let predicted = tracker
            .tracks()
            .iter()
            .map(|t| {
                let p = r * t.xy_normalized.push(1.0);
                (camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy)
            })
            .collect();
        if k >= frames.len() {
            points.push((before, predicted));
        }
        let view = GrayImage::new(&frames[k % frames.len()].0, W, H, W).expect("a valid image");
        tracker.track(&view, 50_000_000 * (k as i64 + 1), (k > 0).then_some(&r)).expect("tracked");
    }
    points
}

/// The frames as `image` buffers, for the peer.
pub fn peer_images(frames: &[(Vec<u8>, UnitQuaternion<f64>)]) -> Vec<image::GrayImage> {
    frames
        .iter()
        .map(|(pixels, _)| image::GrayImage::from_raw(W as u32, H as u32, pixels.clone()).expect("the size"))
        .collect()
}

/// `optical-flow-lk`'s settings matching the tracker's.
pub fn peer_params() -> optical_flow_lk::TrackParams {
    optical_flow_lk::TrackParams {
        window_size: 11,
        max_iterations: 20,
        min_eigen_threshold: optical_flow_lk::DEFAULT_MIN_EIGEN_THRESHOLD,
    }
}

/// A tracker of the bench's settings.
pub fn tracker() -> Tracker<Vec<u8>, 256> {
    Tracker::with_buffers(TrackerConfig::new(camera(), W, H)).expect("a valid configuration")
}
