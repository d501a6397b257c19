//! The front end (`liefuse::vision`) on synthetic images with known motion: a textured plane seen by a pinhole
//! camera, rendered with 4×4 supersampling, so that every pixel's true position in the next frame is known.

use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector2, Vector3};
use liefuse::vision::fast;
use liefuse::vision::ransac::{two_point, Rng};
use liefuse::vision::{pyramid_bytes, GrayImage, Pyramid, Tracker, TrackerConfig, VisionError};

const W: usize = 752;
const H: usize = 480;

fn camera() -> PinholeRadTan<f32> {
    PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] }
}

/// The grey level of block `(bx, by)`: a hash, 40–199.
fn block(bx: i64, by: i64) -> f64 {
    let mut h = (bx.wrapping_mul(0x9E37_79B9) ^ by.wrapping_mul(0x85EB_CA6B)) as u64;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    40.0 + (h % 160) as f64
}

/// The blocks along one axis around `t` (in block units) with their weights: an edge between blocks is a smooth
/// ramp of half-width 0.15 block (1.35 texture units, about 1.5 pixels at 4 m), so that the texture is band-limited
/// like an image through a lens and a supersampled rendering integrates it without stepping.
fn blocks_1d(t: f64) -> [(i64, f64); 2] {
    let b = t.floor();
    let f = t - b;
    let ramp = |d: f64| {
        // Weight of the neighbour across an edge at distance d (block units) from it: ½ at the edge, 0 at 0.15.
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

/// A texture on the plane: blocks of random grey, 9 texture units wide, with soft edges, plus a smooth wave.
fn texture(x: f64, y: f64) -> f64 {
    let mut v = 0.0;
    for (bx, wx) in blocks_1d(x / 9.0) {
        for (by, wy) in blocks_1d(y / 9.0) {
            v += wx * wy * block(bx, by);
        }
    }
    v + 15.0 * (0.05 * x).sin() * (0.07 * y).cos()
}

/// The image of the plane seen through `map` (pixel → texture coordinates), each pixel the mean of 4×4 samples
/// over its area, times `gain`.
fn render(map: impl Fn(f64, f64) -> (f64, f64), gain: f64) -> Vec<u8> {
    let mut out = vec![0u8; W * H];
    for v in 0..H {
        for u in 0..W {
            let mut sum = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let (x, y) = map(u as f64 + (sx as f64 - 1.5) / 4.0, v as f64 + (sy as f64 - 1.5) / 4.0);
                    sum += texture(x, y);
                }
            }
            out[v * W + u] = (sum / 16.0 * gain).round().clamp(0.0, 255.0) as u8;
        }
    }
    out
}

/// The plane `z = 4 m` in front of the first camera, textured in units of 1 cm; the camera at `cam_from_first`
/// (rotation, then translation of the camera centre in the first camera's frame).
fn render_pose(rotation: &UnitQuaternion<f64>, centre: &Vector3<f64>, gain: f64) -> Vec<u8> {
    let cam = camera();
    let (fx, fy, cx, cy) = (cam.fx as f64, cam.fy as f64, cam.cx as f64, cam.cy as f64);
    render(
        |u, v| {
            // The ray of pixel (u, v) in the first camera's frame, from the camera centre.
            let ray = rotation.inverse() * Vector3::new((u - cx) / fx, (v - cy) / fy, 1.0);
            let s = (4.0 - centre.z) / ray.z;
            let p = centre + ray * s;
            (p.x * 100.0 + 1000.0, p.y * 100.0 + 1000.0)
        },
        gain,
    )
}

/// Where a point seen at `uv` in the first camera (on the plane z = 4) appears in the camera at the pose.
fn reproject(uv: &Vector2<f32>, rotation: &UnitQuaternion<f64>, centre: &Vector3<f64>) -> Vector2<f64> {
    let cam = camera();
    let (fx, fy, cx, cy) = (cam.fx as f64, cam.fy as f64, cam.cx as f64, cam.cy as f64);
    let p = Vector3::new((uv.x as f64 - cx) / fx * 4.0, (uv.y as f64 - cy) / fy * 4.0, 4.0);
    let q = rotation * (p - centre);
    Vector2::new(fx * q.x / q.z + cx, fy * q.y / q.z + cy)
}

fn tracker(config: TrackerConfig) -> Tracker<Vec<u8>, 256> {
    Tracker::with_buffers(config).expect("a valid configuration")
}

/// RMS and largest distance of the tracks from their true positions, pixels, over the tracks kept.
fn errors(
    t: &Tracker<Vec<u8>, 256>,
    before: &[(u64, Vector2<f32>)],
    rotation: &UnitQuaternion<f64>,
    centre: &Vector3<f64>,
) -> (f64, f64, usize) {
    let (mut sq, mut worst, mut n) = (0.0, 0.0f64, 0);
    for track in t.tracks() {
        let Some((_, uv0)) = before.iter().find(|(id, _)| *id == track.id) else { continue };
        let truth = reproject(uv0, rotation, centre);
        let e = ((track.uv_px.x as f64 - truth.x).powi(2) + (track.uv_px.y as f64 - truth.y).powi(2)).sqrt();
        sq += e * e;
        worst = worst.max(e);
        n += 1;
    }
    ((sq / n.max(1) as f64).sqrt(), worst, n)
}

fn snapshot(t: &Tracker<Vec<u8>, 256>) -> Vec<(u64, Vector2<f32>)> {
    t.tracks().iter().map(|k| (k.id, k.uv_px)).collect()
}

#[test]
fn the_first_frame_fills_the_grid_with_spread_corners() {
    let config = TrackerConfig::new(camera(), W, H);
    let mut t = tracker(config);
    let image = render_pose(&UnitQuaternion::identity(), &Vector3::zeros(), 1.0);
    let report = t.track(&GrayImage::new(&image, W, H, W).unwrap(), 0, None).unwrap();
    assert_eq!(report.new, 150, "{report:?}");
    assert_eq!(t.tracks().len(), 150);
    // At least min_distance apart, and in at least 40 of the 48 cells.
    let tracks = t.tracks();
    for (i, a) in tracks.iter().enumerate() {
        for b in &tracks[..i] {
            assert!((a.uv_px - b.uv_px).norm() >= 15.0, "{a:?} and {b:?}");
        }
    }
    let mut cells = std::collections::HashSet::new();
    for k in tracks {
        cells.insert(((k.uv_px.x as usize) / 94, (k.uv_px.y as usize) / 80));
    }
    assert!(cells.len() >= 40, "{} cells", cells.len());
    // Identifiers 0..150 in order, undistorted coordinates consistent with the pixels.
    for (i, k) in tracks.iter().enumerate() {
        assert_eq!(k.id, i as u64);
        let back = camera().project(&Vector3::new(k.xy_normalized.x, k.xy_normalized.y, 1.0)).unwrap();
        assert!((back - k.uv_px).norm() < 1e-3);
    }
}

#[test]
fn a_translation_is_tracked_to_a_twentieth_of_a_pixel_even_with_an_exposure_change() {
    for gain in [1.0, 1.15, 0.85] {
        let mut t = tracker(TrackerConfig::new(camera(), W, H));
        let image = render_pose(&UnitQuaternion::identity(), &Vector3::zeros(), 1.0);
        t.track(&GrayImage::new(&image, W, H, W).unwrap(), 0, None).unwrap();
        let before = snapshot(&t);
        // The camera moves 4.4 cm right and 2.9 cm up at 4 m: about 5.0 and 3.3 pixels.
        let centre = Vector3::new(0.044, -0.029, 0.0);
        let image = render_pose(&UnitQuaternion::identity(), &centre, gain);
        let report = t.track(&GrayImage::new(&image, W, H, W).unwrap(), 100_000_000, None).unwrap();
        let (rms, worst, n) = errors(&t, &before, &UnitQuaternion::identity(), &centre);
        println!("gain {gain}: {report:?}, RMS error {rms:.4} px, worst {worst:.4} px over {n} tracks");
        assert!(n >= 140, "{n} tracks kept: {report:?}");
        assert!(rms < 0.05 && worst < 0.2, "gain {gain}: RMS {rms} px, worst {worst} px");
        assert_eq!(report.kept, n);
        assert_eq!(t.tracks().len(), 150, "the detector refills to max_tracks");
    }
}

/// Two frames of a turn of the camera by `rotation`, tracked with or without the rotation as the prior: the report,
/// the RMS and largest error, pixels, and the tracks kept.
fn track_turn(rotation: &UnitQuaternion<f64>, with_prior: bool) -> (liefuse::vision::TrackReport, f64, f64, usize) {
    let image0 = render_pose(&UnitQuaternion::identity(), &Vector3::zeros(), 1.0);
    let image1 = render_pose(rotation, &Vector3::zeros(), 1.0);
    let prior = rotation.cast::<f32>();
    let mut t = tracker(TrackerConfig::new(camera(), W, H));
    t.track(&GrayImage::new(&image0, W, H, W).unwrap(), 0, None).unwrap();
    let before = snapshot(&t);
    let report = t.track(&GrayImage::new(&image1, W, H, W).unwrap(), 50_000_000, with_prior.then_some(&prior)).unwrap();
    let (rms, worst, n) = errors(&t, &before, rotation, &Vector3::zeros());
    println!("prior {with_prior}: {report:?}, RMS {rms:.4} px, worst {worst:.4} over {n}");
    (report, rms, worst, n)
}

#[test]
fn a_fast_rotation_needs_the_gyro_prior() {
    // 6° about the camera's y axis between frames: about 48 pixels of image motion, beyond the pyramid's reach.
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 6f64.to_radians(), 0.0));
    let (with, without) = (track_turn(&rotation, true), track_turn(&rotation, false));
    // With the prior, the tracks that stay in view (about 7% of the image leaves it) follow, with no gross error:
    // the turn also scales the image by up to ±10% across it, which a translation-only window follows to a few
    // tenths of a pixel only (a turn of 1.5°, below, is tracked to a twentieth).
    assert!(with.3 >= 125, "{with:?}");
    assert!(with.1 < 0.2 && with.2 < 0.5, "{with:?}");
    assert!(with.0.ransac_ran && with.0.rejected_ransac <= 2, "{with:?}");
    assert!(without.3 < with.3 / 4, "without the prior {without:?}");
}

#[test]
fn a_slow_rotation_is_tracked_to_a_twentieth_of_a_pixel_with_or_without_the_prior() {
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.4f64.to_radians(), 1.5f64.to_radians(), 0.0));
    for with_prior in [true, false] {
        let (report, rms, worst, n) = track_turn(&rotation, with_prior);
        assert!(n >= 135 && rms < 0.05 && worst < 0.2, "prior {with_prior}: {report:?}, RMS {rms}, worst {worst}");
    }
}

#[test]
fn the_ransac_rejects_correspondences_off_their_epipolar_lines() {
    let mut rng = Rng(7);
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.02f32, -0.05, 0.01));
    let t = Vector3::new(0.3f32, -0.1, 0.05);
    let (mut x1, mut x2, mut truth) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..120 {
        let p = Vector3::new(rng.below(2000) as f32 / 1000.0 - 1.0, rng.below(1500) as f32 / 1000.0 - 0.75, 1.0)
            * (2.0 + rng.below(6000) as f32 / 1000.0);
        let q = rotation * p + t;
        x1.push(Vector2::new(p.x / p.z, p.y / p.z));
        let mut b = Vector2::new(q.x / q.z, q.y / q.z);
        let outlier = k % 6 == 0;
        if outlier {
            b += Vector2::new(rng.below(200) as f32 / 1000.0 - 0.1, rng.below(200) as f32 / 1000.0 - 0.1);
        }
        x2.push(b);
        truth.push(!outlier);
    }
    let mut inlier = vec![false; x1.len()];
    let n = two_point(&x1, &x2, &rotation, 2.0 / 458.0, 64, &mut rng, &mut inlier);
    let missed = inlier.iter().zip(&truth).filter(|(i, t)| **t && !**i).count();
    let admitted = inlier.iter().zip(&truth).filter(|(i, t)| !**t && **i).count();
    assert_eq!(missed, 0, "inliers rejected");
    // An outlier that happens to move along its epipolar line cannot be seen: at most one of 20 here.
    assert!(admitted <= 1, "{admitted} outliers admitted");
    assert_eq!(n, inlier.iter().filter(|i| **i).count());
}

#[test]
fn fast_finds_the_corners_of_a_square_and_nothing_on_a_flat_image() {
    let (w, h) = (64usize, 64usize);
    let mut pixels = vec![50u8; w * h];
    for y in 20..40 {
        for x in 24..44 {
            pixels[y * w + x] = 200;
        }
    }
    let mut pyramid = Pyramid::new(vec![0u8; pyramid_bytes(w, h, 1)], w, h, 1).unwrap();
    pyramid.build(&GrayImage::new(&pixels, w, h, w).unwrap()).unwrap();
    let mut found = [fast::Corner { x: 0, y: 0, score: 0 }; 8];
    let n = fast::best_in_rect(&pyramid.level(0), (0, 0, w, h), 20, &mut found);
    assert_eq!(n, 4, "{:?}", &found[..n]);
    for (cx, cy) in [(24, 20), (43, 20), (24, 39), (43, 39)] {
        assert!(
            // FAST fires on the pixels next to a corner, up to 2 pixels inside it.
            found[..n].iter().any(|c| (i32::from(c.x) - cx).abs() <= 2 && (i32::from(c.y) - cy).abs() <= 2),
            "no corner near ({cx}, {cy}): {:?}",
            &found[..n]
        );
    }
    let flat = vec![128u8; w * h];
    pyramid.build(&GrayImage::new(&flat, w, h, w).unwrap()).unwrap();
    assert_eq!(fast::best_in_rect(&pyramid.level(0), (0, 0, w, h), 1, &mut found), 0);
}

#[test]
fn a_pyramid_halves_each_level_and_keeps_a_constant() {
    let (w, h) = (100usize, 70usize);
    let pixels = vec![77u8; w * h + 5];
    let image = GrayImage::new(&pixels, w, h, w).unwrap();
    let mut pyramid = Pyramid::new(vec![0u8; pyramid_bytes(w, h, 3)], w, h, 3).unwrap();
    pyramid.build(&image).unwrap();
    for (l, (lw, lh)) in [(0, (100, 70)), (1, (50, 35)), (2, (25, 17))] {
        let level = pyramid.level(l);
        assert_eq!((level.width(), level.height()), (lw, lh));
        assert!((0..lh).all(|y| (0..lw).all(|x| level.at(x, y) == 77)));
    }
    // A strided view reads its rows only.
    let mut strided = vec![0u8; 12 * 10];
    for y in 0..10 {
        strided[y * 12..y * 12 + 10].fill(y as u8);
    }
    let view = GrayImage::new(&strided, 10, 10, 12).unwrap();
    assert_eq!(view.row(3), &[3u8; 10]);
    // Refused layouts and sizes.
    assert!(matches!(GrayImage::new(&pixels, w, h, w - 1), Err(VisionError::ImageLayout { .. })));
    assert!(matches!(GrayImage::new(&pixels[..100], w, h, w), Err(VisionError::ImageLayout { .. })));
    assert!(matches!(GrayImage::new(&pixels, 0, h, w), Err(VisionError::ImageLayout { .. })));
    assert!(matches!(Pyramid::new(vec![0u8; 10], w, h, 3), Err(VisionError::BufferTooSmall { .. })));
    assert!(matches!(Pyramid::new(vec![0u8; 100_000], w, h, 5), Err(VisionError::PyramidLevels { .. })));
    let other = GrayImage::new(&strided, 10, 10, 12).unwrap();
    assert!(matches!(pyramid.build(&other), Err(VisionError::ImageSize { .. })));
}

#[test]
fn a_refused_frame_leaves_the_tracker_as_it_was_and_the_same_input_gives_the_same_tracks() {
    let image0 = render_pose(&UnitQuaternion::identity(), &Vector3::zeros(), 1.0);
    let image1 = render_pose(&UnitQuaternion::identity(), &Vector3::new(0.02, 0.01, 0.0), 1.0);
    let run = || {
        let mut t = tracker(TrackerConfig::new(camera(), W, H));
        t.track(&GrayImage::new(&image0, W, H, W).unwrap(), 1_000, None).unwrap();
        let before: Vec<_> = t.tracks().to_vec();
        // Time going backwards, the same time, a wrong size: refused, nothing changes.
        let e = t.track(&GrayImage::new(&image1, W, H, W).unwrap(), 999, None).unwrap_err();
        assert!(matches!(e, VisionError::TimeNotIncreasing { .. }), "{e}");
        assert!(t.track(&GrayImage::new(&image1, W, H, W).unwrap(), 1_000, None).is_err());
        let small = vec![0u8; 100 * 100];
        let e = t.track(&GrayImage::new(&small, 100, 100, 100).unwrap(), 2_000, None).unwrap_err();
        assert!(matches!(e, VisionError::ImageSize { .. }), "{e}");
        assert_eq!(t.tracks(), &before[..]);
        let report = t.track(&GrayImage::new(&image1, W, H, W).unwrap(), 2_000, None).unwrap();
        (report, t.tracks().to_vec())
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    assert!(a.0.kept >= 140, "{:?}", a.0);
}

#[test]
fn invalid_configurations_are_refused() {
    let base = TrackerConfig::new(camera(), W, H);
    for (config, field) in [
        (TrackerConfig { max_tracks: 0, ..base }, "max_tracks"),
        (TrackerConfig { max_tracks: 300, ..base }, "max_tracks"),
        (TrackerConfig { grid: (0, 4), ..base }, "grid"),
        (TrackerConfig { fast_min_threshold: 30, ..base }, "fast_min_threshold"),
        (TrackerConfig { pyramid_levels: 9, ..base }, "pyramid_levels"),
        (TrackerConfig { forward_backward_px: Some(f32::NAN), ..base }, "forward_backward_px"),
        (TrackerConfig { camera: PinholeRadTan { fx: -1.0, ..camera() }, ..base }, "camera.fx"),
    ] {
        match Tracker::<Vec<u8>, 256>::with_buffers(config) {
            Err(VisionError::Config(e)) => assert_eq!(e.field, field),
            other => panic!("{field}: {other:?}"),
        }
    }
}
