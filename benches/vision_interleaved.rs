//! The tracker and `optical-flow-lk` 0.6 interleaved in one process: blocks of 100 frames of each in turn, 15 blocks,
//! the fastest block of each (the machine's drift then cancels out of the ratio). The same rendered swing, 150 tracks
//! and settings as `benches/vision.rs` (ours with the gyro prior; the peer tracking our tracks from the same
//! rotation-predicted starts). `cargo bench --features std --bench vision_interleaved`.

use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::{GrayImage, Tracker, TrackerConfig};
use std::time::Instant;
const W: usize = 752;
const H: usize = 480;
fn main() {
    let camera = PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
    let scene = PlaneScene { camera, width: W, height: H, distance_m: 4.0, texture_unit_m: 0.01 };
    let steps: Vec<i32> = (0..10).chain((1..=10).rev()).collect();
    let frames: Vec<_> = steps
        .iter()
        .map(|&k| {
            let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3f64.to_radians() * k as f64, 0.0));
            (scene.render(&r, &Vector3::new(0.01 * k as f64, 0.0, 0.0), 1.0), r)
        })
        .collect();
    let camera = PinholeRadTan { fx: 458.0f32, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
    let config = TrackerConfig::new(camera, W, H);
    let mut tracker = Tracker::<Vec<u8>, 256>::with_buffers(config).unwrap();
    let mut points = Vec::new();
    let mut previous = frames[0].1;
    for k in 0..40 {
        let (image, r) = &frames[k % frames.len()];
        let prior = (r * previous.inverse()).cast::<f32>();
        let before: Vec<(f32, f32)> = tracker.tracks().iter().map(|t| (t.uv_px.x, t.uv_px.y)).collect();
        let predicted: Vec<(f32, f32)> = tracker
            .tracks()
            .iter()
            .map(|t| {
                let p = prior * t.xy_normalized.push(1.0);
                (camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy)
            })
            .collect();
        if k >= 20 {
            points.push((before, predicted));
        }
        let view = GrayImage::new(image, W, H, W).unwrap();
        tracker.track(&view, 50_000_000 * (k as i64 + 1), Some(&prior)).unwrap();
        previous = *r;
    }
    let images: Vec<image::GrayImage> =
        frames.iter().map(|(p, _)| image::GrayImage::from_raw(W as u32, H as u32, p.clone()).unwrap()).collect();
    let params = optical_flow_lk::TrackParams {
        window_size: 11,
        max_iterations: 20,
        min_eigen_threshold: optical_flow_lk::DEFAULT_MIN_EIGEN_THRESHOLD,
    };
    let mut context = optical_flow_lk::TrackerContext::new();
    context.advance(&images[images.len() - 1], 4);
    let (mut ours, mut peer) = (f64::MAX, f64::MAX);
    let mut t_ns = 1_000_000_000_000i64;
    let mut kk = 0usize;
    for _rep in 0..15 {
        let t0 = Instant::now();
        for _ in 0..100 {
            let (image, r) = &frames[kk % frames.len()];
            let prior = (r * previous.inverse()).cast::<f32>();
            t_ns += 50_000_000;
            let view = GrayImage::new(image, W, H, W).unwrap();
            std::hint::black_box(tracker.track(&view, t_ns, Some(&prior)).unwrap());
            previous = *r;
            kk += 1;
        }
        ours = ours.min(t0.elapsed().as_secs_f64() / 100.0);
        let t0 = Instant::now();
        for k in 0..100 {
            let (before, predicted) = &points[k % points.len()];
            context.advance(&images[k % images.len()], 4);
            std::hint::black_box(context.track_fb(before, Some(predicted), params, 0.5).len());
        }
        peer = peer.min(t0.elapsed().as_secs_f64() / 100.0);
    }
    println!("liefuse {:.3} ms, optical-flow-lk {:.3} ms, ratio {:.2}", ours * 1e3, peer * 1e3, ours / peer);
}
