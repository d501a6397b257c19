//! The front end (`liefuse::vision`) on synthetic images with known motion: a textured plane seen by a pinhole
//! camera (`liefuse::vio::render::PlaneScene`), so that every pixel's true position in the next frame is known.

use liefuse::camera::PinholeRadTan;
use liefuse::nalgebra::{UnitQuaternion, Vector2, Vector3};
use liefuse::vio::render::PlaneScene;
use liefuse::vision::fast;
use liefuse::vision::ransac::{two_point, Rng};
use liefuse::vision::{pyramid_bytes, GrayImage, Pyramid, Tracker, TrackerConfig, VisionError};

const W: usize = 752;
const H: usize = 480;

fn camera() -> PinholeRadTan<f32> {
    PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] }
}

/// The plane 4 m in front of the first camera, textured in units of 1 cm.
fn scene() -> PlaneScene {
    let c = camera();
    let camera =
        PinholeRadTan { fx: c.fx as f64, fy: c.fy as f64, cx: c.cx as f64, cy: c.cy as f64, distortion: [0.0; 4] };
    PlaneScene { camera, width: W, height: H, distance_m: 4.0, texture_unit_m: 0.01 }
}

fn render_pose(rotation: &UnitQuaternion<f64>, centre: &Vector3<f64>, gain: f64) -> Vec<u8> {
    scene().render(rotation, centre, gain)
}

fn reproject(uv: &Vector2<f32>, rotation: &UnitQuaternion<f64>, centre: &Vector3<f64>) -> Vector2<f64> {
    scene().reproject(&uv.cast::<f64>(), rotation, centre)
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
    track_turn_with(rotation, with_prior, TrackerConfig::new(camera(), W, H))
}

fn track_turn_with(
    rotation: &UnitQuaternion<f64>,
    with_prior: bool,
    config: TrackerConfig,
) -> (liefuse::vision::TrackReport, f64, f64, usize) {
    let image0 = render_pose(&UnitQuaternion::identity(), &Vector3::zeros(), 1.0);
    let image1 = render_pose(rotation, &Vector3::zeros(), 1.0);
    let prior = rotation.cast::<f32>();
    let mut t = tracker(config);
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
    // the turn also scales the image by up to ±10% across it, which the templates seen through the rotation's map
    // follow to a fortieth of a pixel (a translation-only window, to a few tenths).
    assert!(with.3 >= 125, "{with:?}");
    assert!(with.1 < 0.05 && with.2 < 0.2, "{with:?}");
    assert!(with.0.ransac_ran && with.0.rejected_ransac <= 2, "{with:?}");
    assert!(without.3 < with.3 / 4, "without the prior {without:?}");
}

#[test]
fn a_roll_is_tracked_through_the_rotations_map_and_biases_the_plain_window() {
    // 6° about the optical axis and 2° of pan between frames: the window's corners turn by 0.6 px about its centre.
    let rotation = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 2f64.to_radians(), 6f64.to_radians()));
    let warped = track_turn(&rotation, true);
    let plain =
        track_turn_with(&rotation, true, TrackerConfig { warp_min_px: None, ..TrackerConfig::new(camera(), W, H) });
    assert!(warped.3 >= 120 && plain.3 >= 100, "warped {warped:?}, plain {plain:?}");
    assert!(warped.1 < 0.05 && warped.2 < 0.2, "warped {warped:?}");
    assert!(plain.1 > 3.0 * warped.1, "plain {plain:?} against warped {warped:?}");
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

#[test]
fn tracks_followed_over_ten_frames_drift_by_less_than_a_tenth_of_a_pixel() {
    // The camera moves 1 cm right and turns 0.3° per frame (about 4 pixels per frame), the gyro rotation given.
    let pose = |k: usize| {
        (
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.3f64.to_radians() * k as f64, 0.0)),
            Vector3::new(0.01 * k as f64, 0.0, 0.0),
        )
    };
    let mut t = tracker(TrackerConfig::new(camera(), W, H));
    let first = render_pose(&pose(0).0, &pose(0).1, 1.0);
    t.track(&GrayImage::new(&first, W, H, W).unwrap(), 0, None).unwrap();
    let start = snapshot(&t);
    for k in 1..=10 {
        let (r, c) = pose(k);
        let image = render_pose(&r, &c, 1.0);
        let prior = (r * pose(k - 1).0.inverse()).cast::<f32>();
        t.track(&GrayImage::new(&image, W, H, W).unwrap(), k as i64 * 50_000_000, Some(&prior)).unwrap();
    }
    let (r, c) = pose(10);
    let (rms, worst, n) = errors(&t, &start, &r, &c);
    let lengths = t.tracks().iter().filter(|k| k.length == 11).count();
    println!(
        "after 10 frames: {n} tracks from the first frame (length 11: {lengths}), RMS {rms:.4} px, worst {worst:.4} px"
    );
    assert_eq!(n, lengths);
    assert!(n >= 100 && rms < 0.1 && worst < 0.3, "{n} tracks, RMS {rms}, worst {worst}");
}

#[test]
fn a_predicted_start_near_the_edge_is_not_pulled_to_the_next_corner_of_a_regular_texture() {
    use liefuse::vision::klt::{self, KltConfig};
    // Two consecutive images of liefuse's rendered room (V2_02, images 318 and 319, columns 592–751 and rows
    // 96–223: the right edge is the image's): a corner of the block texture 10 px from the edge, its position in
    // the second image from the ray's room point, and the start predicted by the camera's rotation (1.9 px off: the
    // parallax). Matched at the coarse levels, whose windows are partly edge pixels, the start went 36 px to the
    // next corner of the blocks (the plain `track_with` there still does).
    let read =
        |name: &str| liefuse::vio::euroc::read_gray_png(&std::path::Path::new("tests/data/vision_edge").join(name));
    let (a, b) = (read("frame_a.png").unwrap(), read("frame_b.png").unwrap());
    let (w, h) = (a.width, a.height);
    let pyramid = |pixels: &[u8]| {
        let mut p = Pyramid::new(vec![0u8; pyramid_bytes(w, h, 4)], w, h, 4).unwrap();
        p.build(&GrayImage::new(pixels, w, h, w).unwrap()).unwrap();
        p
    };
    let (pa, pb) = (pyramid(&a.pixels), pyramid(&b.pixels));
    let (la, lb) = (|l| pa.level(l), |l| pb.level(l));
    let (from, guess, truth) = (Vector2::new(141.0, 55.0), Vector2::new(78.31, 62.36), Vector2::new(79.88, 64.22));
    let config = KltConfig::default();
    let found = klt::track_predicted_with(&mut Default::default(), &la, &lb, 4, from, guess, None, &config).unwrap();
    let plain = klt::track_with(&mut Default::default(), &la, &lb, 4, from, guess, &config);
    println!("predicted {:?}, plain {:?}, truth {:?}", found.as_slice(), plain.map(|p| [p.x, p.y]), truth.as_slice());
    assert!((found - truth).norm() < 0.5, "{found} against {truth}");
}
