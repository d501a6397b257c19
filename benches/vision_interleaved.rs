//! The tracker and `optical-flow-lk` 0.6 interleaved in one process: blocks of 100 frames of each in turn, 15 blocks,
//! the fastest block of each (the machine's drift then cancels out of the ratio). The same rendered swing, 150 tracks
//! and settings as `benches/vision.rs` (ours with the gyro prior; the peer tracking our tracks from the same
//! rotation-predicted starts), and again with the camera rolling by 2° per frame (the tracker's templates then seen
//! through the rotation's map). `cargo bench --features std --bench vision_interleaved`.

#[path = "common/vision_swing.rs"]
mod swing;

use std::time::Instant;

use liefuse::vision::GrayImage;
use swing::{H, W};

fn main() {
    // The swing, then the same swing rolling by 2° per frame (40°/s at 20 Hz), where the tracker sees its templates
    // through the rotation's map and the peer does not.
    for roll_deg in [0.0, 2.0] {
        let (ours, peer) = interleaved(&swing::sequence(roll_deg));
        println!(
            "roll {roll_deg}° per frame: liefuse {:.3} ms, optical-flow-lk {:.3} ms, ratio {:.2}",
            ours * 1e3,
            peer * 1e3,
            ours / peer
        );
    }
}

/// The fastest block's time per frame of ours and of the peer, seconds.
fn interleaved(frames: &[(Vec<u8>, liefuse::nalgebra::UnitQuaternion<f64>)]) -> (f64, f64) {
    let mut tracker = swing::tracker();
    let points = swing::peer_points(frames, &mut tracker);
    let images = swing::peer_images(frames);
    let params = swing::peer_params();
    let mut context = optical_flow_lk::TrackerContext::new();
    context.advance(&images[images.len() - 1], 4);
    let (mut ours, mut peer) = (f64::MAX, f64::MAX);
    // The tracker goes on from where the two passes left it (frame 2·20, at 20 Hz).
    let mut k = 2 * frames.len();
    for _ in 0..15 {
        let t0 = Instant::now();
        for _ in 0..100 {
            let prior = swing::rotation(frames, k);
            let view = GrayImage::new(&frames[k % frames.len()].0, W, H, W).expect("a valid image");
            std::hint::black_box(tracker.track(&view, 50_000_000 * (k as i64 + 1), Some(&prior)).expect("tracked"));
            k += 1;
        }
        ours = ours.min(t0.elapsed().as_secs_f64() / 100.0);
        let t0 = Instant::now();
        for j in 0..100 {
            let (before, predicted) = &points[j % points.len()];
            context.advance(&images[j % images.len()], 4);
            std::hint::black_box(context.track_fb(before, Some(predicted), params, 0.5).len());
        }
        peer = peer.min(t0.elapsed().as_secs_f64() / 100.0);
    }
    (ours, peer)
}
