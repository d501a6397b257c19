//! The front end (`liefuse::vision::Tracker`) on a rendered 752×480 sequence (`vio::render::PlaneScene`: a textured
//! plane 4 m ahead, the camera swinging left and right and turning, 20 frames there and back, played in a loop so
//! that the state stays continuous): one `track` per frame with 150 tracks, with and without the rotation prior;
//! and its parts (the pyramid of one frame; FAST over the whole image).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::{fast, pyramid_bytes, GrayImage, Pyramid, Tracker, TrackerConfig};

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
