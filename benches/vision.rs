//! The front end (`liefuse::vision::Tracker`) on a rendered 752×480 sequence (`vio::render::PlaneScene`: a textured
//! plane 4 m ahead, the camera swinging left and right and turning, 20 frames there and back, played in a loop so
//! that the state stays continuous): one `track` per frame with 150 tracks, with and without the rotation prior;
//! and its parts (the pyramid of one frame; FAST over the whole image). Beside it, the crate `optical-flow-lk` 0.6
//! (`TrackerContext`: the new frame's pyramid, then pyramidal LK with its forward-backward check) tracking the
//! same 150 points per frame (our tracker's, from the same start, with the same rotation prediction) with the same
//! window (11×11), levels (4), iterations (20) and round-trip threshold (0.5 px): tracking only, where ours also
//! detects and runs its RANSAC.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::{fast, pyramid_bytes, GrayImage, Pyramid, Tracker, TrackerConfig};

/// Pixel positions, as `optical-flow-lk` takes them.
type Pixels = Vec<(f32, f32)>;

const W: usize = 752;
const H: usize = 480;

/// The frames (image, camera orientation from the first) of a swing there and back: 1 cm and 0.3° per frame.
fn sequence() -> Vec<(Vec<u8>, UnitQuaternion<f64>)> {
    let camera = PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
    let scene = PlaneScene { camera, width: W, height: H, distance_m: 4.0, texture_unit_m: 0.01 };
    let steps: Vec<i32> = (0..10).chain((1..=10).rev()).collect();
    steps
        .iter()
        .map(|&k| {
            let r = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3f64.to_radians() * k as f64, 0.0));
            (scene.render(&r, &Vector3::new(0.01 * k as f64, 0.0, 0.0), 1.0), r)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let frames = sequence();
    let camera = PinholeRadTan { fx: 458.0f32, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
    let config = TrackerConfig::new(camera, W, H);
    for with_prior in [true, false] {
        let mut tracker = Tracker::<Vec<u8>, 256>::with_buffers(config).expect("a valid configuration");
        let (mut k, mut t_ns) = (0usize, 0i64);
        let mut previous = frames[0].1;
        let name = if with_prior { "track 752x480, 150 tracks, gyro prior" } else { "track 752x480, 150 tracks" };
        c.bench_function(name, |b| {
            b.iter(|| {
                let (image, r) = &frames[k % frames.len()];
                let prior = (r * previous.inverse()).cast::<f32>();
                t_ns += 50_000_000;
                let view = GrayImage::new(image, W, H, W).expect("a valid image");
                let report = tracker.track(&view, t_ns, with_prior.then_some(&prior)).expect("tracked");
                previous = *r;
                k += 1;
                black_box(report)
            })
        });
    }
    // The peer: the points our tracker holds before each frame, and their rotation-predicted starts.
    let mut tracker = Tracker::<Vec<u8>, 256>::with_buffers(config).expect("a valid configuration");
    let mut points: Vec<(Pixels, Pixels)> = Vec::new();
    for (k, (image, r)) in frames.iter().cycle().take(2 * frames.len()).enumerate() {
        let previous = frames[(k + frames.len() - 1) % frames.len()].1;
        let rotation = (r * previous.inverse()).cast::<f32>();
        let before: Vec<(f32, f32)> = tracker.tracks().iter().map(|t| (t.uv_px.x, t.uv_px.y)).collect();
        let predicted = tracker
            .tracks()
            .iter()
            .map(|t| {
                let p = rotation * t.xy_normalized.push(1.0);
                (camera.fx * p.x / p.z + camera.cx, camera.fy * p.y / p.z + camera.cy)
            })
            .collect();
        if k >= frames.len() {
            points.push((before, predicted));
        }
        let view = GrayImage::new(image, W, H, W).expect("a valid image");
        tracker.track(&view, 50_000_000 * (k as i64 + 1), (k > 0).then_some(&rotation)).expect("tracked");
    }
    let images: Vec<image::GrayImage> = frames
        .iter()
        .map(|(pixels, _)| image::GrayImage::from_raw(W as u32, H as u32, pixels.clone()).expect("the size"))
        .collect();
    let params = optical_flow_lk::TrackParams {
        window_size: 11,
        max_iterations: 20,
        min_eigen_threshold: optical_flow_lk::DEFAULT_MIN_EIGEN_THRESHOLD,
    };
    let mut context = optical_flow_lk::TrackerContext::new();
    context.advance(&images[images.len() - 1], 4);
    let mut k = 0usize;
    c.bench_function("optical-flow-lk 0.6: pyramid + track_fb of 150 points, 752x480, rotation prediction", |b| {
        b.iter(|| {
            let (before, predicted) = &points[k % points.len()];
            context.advance(&images[k % images.len()], 4);
            let results = context.track_fb(before, Some(predicted), params, 0.5);
            k += 1;
            black_box(results.len())
        })
    });
    let mut pyramid = Pyramid::new(vec![0u8; pyramid_bytes(W, H, 4)], W, H, 4).expect("a pyramid");
    let view = GrayImage::new(&frames[0].0, W, H, W).expect("a valid image");
    c.bench_function("pyramid 752x480, 4 levels", |b| b.iter(|| pyramid.build(black_box(&view))));
    pyramid.build(&view).expect("built");
    c.bench_function("FAST-9 over 752x480 (threshold 20, best 8)", |b| {
        b.iter(|| {
            let mut found = [fast::Corner { x: 0, y: 0, score: 0 }; 8];
            black_box(fast::best_in_rect(&pyramid.level(0), (0, 0, W, H), 20, &mut found))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
