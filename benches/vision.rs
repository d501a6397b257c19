//! The front end (`liefuse::vision::Tracker`) on a rendered 752×480 sequence (`vio::render::PlaneScene`: a textured
//! plane 4 m ahead, the camera swinging left and right and turning, 20 frames there and back, played in a loop so
//! that the state stays continuous): one `track` per frame with 150 tracks, with and without the rotation prior;
//! and its parts (the pyramid of one frame; FAST over the whole image). Beside it, the crate `optical-flow-lk` 0.6
//! (`TrackerContext`: the new frame's pyramid, then pyramidal LK with its forward-backward check) tracking the
//! same 150 points per frame (our tracker's, from the same start, with the same rotation prediction) with the same
//! window (11×11), levels (4), iterations (20) and round-trip threshold (0.5 px): tracking only, where ours also
//! detects and runs its RANSAC.

#[path = "common/vision_swing.rs"]
mod swing;

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use liefuse::vision::{fast, pyramid_bytes, GrayImage, Pyramid};
use swing::{H, W};

fn bench(c: &mut Criterion) {
    let frames = swing::sequence(0.0);
    for with_prior in [true, false] {
        let mut tracker = swing::tracker();
        let mut k = 0usize;
        let name = if with_prior { "track 752x480, 150 tracks, gyro prior" } else { "track 752x480, 150 tracks" };
        c.bench_function(name, |b| {
            b.iter(|| {
                let prior = swing::rotation(&frames, k);
                let view = GrayImage::new(&frames[k % frames.len()].0, W, H, W).expect("a valid image");
                let report =
                    tracker.track(&view, 50_000_000 * (k as i64 + 1), with_prior.then_some(&prior)).expect("tracked");
                k += 1;
                black_box(report)
            })
        });
    }
    // The peer: the points our tracker holds before each frame, and their rotation-predicted starts.
    let points = swing::peer_points(&frames, &mut swing::tracker());
    let images = swing::peer_images(&frames);
    let params = swing::peer_params();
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
