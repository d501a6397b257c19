//! Landmarks in the MSCKF state (the hybrid MSCKF–SLAM filter, module `msckf::landmark`): the delayed
//! initialisation and the landmark update against the textbook Kalman update of the same linearisation, the block
//! moves of augmentation and marginalisation, the unobservable directions of the first-estimate Jacobians, the
//! state's checks, and the estimator on simulated data.

mod common;

use common::{normal, normal3, random_rotation, rng};
use liefuse::camera::PinholeRadTan;
use liefuse::imu::{ImuNoise, ImuSample};
use liefuse::msckf::filter::{InitialStd, Msckf, MsckfConfig, TrackObservation, UpdateStats};
use liefuse::msckf::landmark::{
    anchored_jacobians, anchored_point, inverse_depth, inverse_depth_jacobians, LandmarkParametrization,
};
use liefuse::msckf::layout::Layout;
use liefuse::msckf::measurement::{pixel_jacobians_landmark, TriangulationConfig};
use liefuse::msckf::propagation::ImuState;
use liefuse::nalgebra::{
    DMatrix, DVector, Isometry3, Matrix2x3, Matrix3, Point3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use liefuse::vio::run::{run, RunOptions};
use liefuse::vio::sim::{simulate, SimConfig};
use liefuse::vio::spline::read_trajectory;

/// 5 clones, 2 landmarks: D ≥ 22 + 6·5 + 3·2.
type Filter = Msckf<f64, 5, 58, 2>;

fn camera() -> PinholeRadTan<f64> {
    PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] }
}

fn config() -> MsckfConfig<f64> {
    MsckfConfig {
        imu_noise: ImuNoise {
            gyro_noise_density: 1.7e-4,
            accel_noise_density: 2e-3,
            gyro_random_walk: 2e-5,
            accel_random_walk: 3e-3,
        },
        gravity_mps2: 9.81,
        pixel_noise_px: 1.0,
        estimate_extrinsics: true,
        extrinsic_rotation_fixed: false,
        estimate_time_offset: false,
        estimate_intrinsics: false,
        estimate_distortion: false,
        estimate_imu_shape: false,
        imu_shape: None,
        chi2_gate: true,
        triangulation: TriangulationConfig::default(),
        first_estimate_jacobians: true,
        translation_gauge: true,
        joseph_form: true,
        landmark_parametrization: LandmarkParametrization::GlobalXyz,
        rolling_shutter: None,
    }
}

fn reading(t_ns: i64) -> ImuSample<f64> {
    ImuSample { t_ns, gyr_body_rps: Vector3::new(0.3, -0.2, 0.5), acc_body_mps2: Vector3::new(0.5, 0.2, 9.9) }
}

/// A filter at a random pose and velocity (seeded) with `clones` clones (ids 0, 1, …), one every 50 ms.
fn filter_with_clones(seed: u64, clones: u64) -> Filter {
    filter_in(config(), seed, clones)
}

/// [`filter_with_clones`] with settings `config`.
fn filter_in(config: MsckfConfig<f64>, seed: u64, clones: u64) -> Filter {
    let mut r = rng(seed);
    let state = ImuState {
        t_ns: 0,
        world_from_body: random_rotation(&mut r),
        pos_world_m: normal3(&mut r),
        vel_world_mps: normal3(&mut r) * 0.5,
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    };
    let std = InitialStd { orientation_rad: 0.02, ..InitialStd::openvins_sim() };
    let mut f = Filter::new(config, camera(), Isometry3::identity(), 0.0, state, &std).unwrap();
    f.propagate(&reading(0)).unwrap();
    for c in 0..clones {
        advance(&mut f, c);
        f.augment(c).unwrap();
    }
    f
}

/// Propagates by 50 ms (10 steps) to the time of clone `c`.
fn advance(f: &mut Filter, c: u64) {
    for k in 0..10 {
        f.propagate(&reading((c as i64 * 10 + k + 1) * 5_000_000)).unwrap();
    }
}

fn dense(f: &Filter) -> DMatrix<f64> {
    let c = f.covariance();
    DMatrix::from_fn(f.dim(), f.dim(), |i, j| c[(i, j)])
}

/// The pixel of `p_world` in a clone, with `noise_px` Gaussian noise.
fn pixel(
    f: &Filter,
    world_from_body: &Isometry3<f64>,
    p_world: &Vector3<f64>,
    r: &mut rand_chacha::ChaCha8Rng,
) -> Vector2<f64> {
    let cam = world_from_body * f.state().mean.imu_from_cam;
    let uv = f.camera().project(&(cam.inverse() * Point3::from(*p_world)).coords).unwrap();
    uv + Vector2::new(normal(r), normal(r)) * 0.5
}

/// A point about 4 m in front of the first clone and its track over every clone.
fn track(f: &Filter, offset: Vector3<f64>, seed: u64) -> (Vector3<f64>, Vec<TrackObservation<f64>>) {
    let mut r = rng(seed);
    let first = f.clones().next().unwrap().world_from_body;
    let p = ((first * f.state().mean.imu_from_cam) * Point3::from(Vector3::new(0.0, 0.0, 4.0) + offset)).coords;
    let obs = f.clones().map(|c| TrackObservation { clone_id: c.id, uv_px: pixel(f, &c.world_from_body, &p, &mut r) });
    (p, obs.collect())
}

/// The first `seconds` of the EuRoC V1_01 trajectory (`tests/data/trajectories`, attribution in its README).
fn v1_01_first_seconds(seconds: f64) -> Vec<liefuse::vio::spline::TimedPose> {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/trajectories/euroc_mav_V1_01_easy.txt");
    let traj = read_trajectory(&path).unwrap();
    let t0 = traj[0].t_s;
    traj.into_iter().filter(|p| p.t_s < t0 + seconds).collect()
}

/// Puts the 2 × 3 block `b` of pixel row pair `k` of `h` at column `at`.
fn put(h: &mut DMatrix<f64>, k: usize, at: usize, b: &Matrix2x3<f64>) {
    h.view_mut((2 * k, at), (2, 3)).copy_from(b);
}

/// The track's stacked rows `[H_x | H_f]` and residuals at the current state and the point `p_f` (the
/// first-estimate Jacobians of `add_track`), over `dim` state columns and 3 more for the feature.
fn stacked(f: &Filter, obs: &[TrackObservation<f64>], p_f: &Vector3<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let layout: &Layout = f.layout();
    let dim = f.dim();
    let mut h = DMatrix::zeros(2 * obs.len(), dim + 3);
    let mut res = DVector::zeros(2 * obs.len());
    let imu_from_cam = f.state().mean.imu_from_cam;
    for (k, o) in obs.iter().enumerate() {
        let i = f.clones().position(|c| c.id == o.clone_id).unwrap();
        let c = f.clones().nth(i).unwrap();
        let j = pixel_jacobians_landmark(&camera(), &c.world_from_body, &c.first_estimate, &imu_from_cam, p_f, p_f)
            .unwrap();
        put(&mut h, k, layout.clone_theta(i).start, &j.d_theta);
        put(&mut h, k, layout.clone_pos(i).start, &j.d_pos);
        put(&mut h, k, layout.extrinsic_rotation.clone().unwrap().start, &j.d_rot_extrinsic);
        put(&mut h, k, layout.extrinsic_translation.clone().unwrap().start, &j.d_pos_extrinsic);
        put(&mut h, k, dim, &j.d_feature);
        let e = o.uv_px - j.uv_px;
        res[2 * k] = e.x;
        res[2 * k + 1] = e.y;
    }
    (h, res)
}

/// The textbook update `K = PHᵀ(HPHᵀ + σ²I)⁻¹`: the posterior covariance and the correction.
fn kalman(p: &DMatrix<f64>, h: &DMatrix<f64>, r: &DVector<f64>, sigma2: f64) -> (DMatrix<f64>, DVector<f64>) {
    // (Joseph form: with the diffuse prior `P − K S Kᵀ` cancels 10⁶ m² down to 10⁻² m² and loses the landmark's
    // variances.)
    let s = h * p * h.transpose() + DMatrix::identity(h.nrows(), h.nrows()) * sigma2;
    let k = p * h.transpose() * s.try_inverse().unwrap();
    let b = DMatrix::identity(p.nrows(), p.nrows()) - &k * h;
    (&b * p * b.transpose() + &k * k.transpose() * sigma2, k * r)
}

#[test]
fn delayed_initialisation_and_update_equal_the_joint_update_with_a_diffuse_prior() {
    // Module `msckf::landmark`: the Q₁ part of a track initialises the landmark, its Q₂ part updates the state.
    // Together they are the Kalman update of the whole track on the state augmented with the feature under an
    // uninformative prior (the limit of a prior V·I as V grows): the same
    // covariance (every block, the landmark's cross-covariances included) and the same landmark and clone means.
    let mut f = filter_with_clones(11, 4);
    let (truth, obs) = track(&f, Vector3::new(0.3, -0.2, 0.0), 12);
    let p0 = dense(&f);
    let dim = p0.nrows();
    let clone0 = f.clones().next().unwrap().world_from_body;
    assert!(f.initialize_landmark(77, &obs).unwrap());
    assert_eq!(f.landmark_count(), 1);
    assert_eq!(f.dim(), dim + 3);
    let lm = *f.landmarks().next().unwrap();
    assert_eq!(lm.feature_id, 77);
    let p_f = lm.first_estimate_m;
    assert!((p_f - truth).norm() < 0.2, "triangulated {p_f} against {truth}");
    let mut stats = UpdateStats::default();
    f.begin_update();
    assert!(f.add_track(&obs, &mut stats).unwrap());
    f.finish_update().unwrap();

    // The reference, linearised at the same point.
    let mut g = filter_with_clones(11, 4);
    let (h, res) = stacked(&g, &obs, &p_f);
    // Under the prior V·I the posterior differs from the uninformative limit by O(1/V); V = 10⁴ and 2·10⁴
    // extrapolate it away (larger V loses the landmark's variances to rounding), leaving O(1/V²) ≈ 1e-11.
    let joint = |v: f64| {
        let mut p_aug = DMatrix::zeros(dim + 3, dim + 3);
        p_aug.view_mut((0, 0), (dim, dim)).copy_from(&p0);
        p_aug.view_mut((dim, dim), (3, 3)).fill_diagonal(v);
        kalman(&p_aug, &h, &res, 1.0)
    };
    let ((p1, dx1), (p2, dx2)) = (joint(1e4), joint(2e4));
    let (p_ref, dx) = (&p2 * 2.0 - p1, &dx2 * 2.0 - dx1);
    let p_new = dense(&f);
    let err = (&p_new - &p_ref).amax();
    assert!(err < 1e-8 * p_ref.amax(), "covariance differs by {err:e} (largest entry {:e})", p_ref.amax());
    let landmark = f.landmarks().next().unwrap().pos_world_m;
    let expected = p_f + Vector3::new(dx[dim], dx[dim + 1], dx[dim + 2]);
    assert!((landmark - expected).norm() < 1e-6, "landmark at {landmark}, expected {expected}");
    let at = f.layout().clone_pos(0).start;
    let moved = f.clones().next().unwrap().world_from_body.translation.vector - clone0.translation.vector;
    assert!((moved - Vector3::new(dx[at], dx[at + 1], dx[at + 2])).norm() < 1e-9);
    // The landmark's own variance is what the track's geometry gives (cm at 4 m over 15 cm of baseline), and P
    // stays symmetric positive semi-definite.
    assert!(p_new.symmetric_eigenvalues().min() > -1e-12 * p_new.amax());
    // g untouched: the same filter without the landmark.
    assert_eq!(g.landmark_count(), 0);
    assert!(!g.marginalize_landmark(77));
    let _ = &mut g;
}

#[test]
fn a_landmark_pixel_is_the_kalman_update_with_first_estimate_jacobians() {
    // After the landmark is made, a new clone is cloned (its block goes before the landmark's: the landmark's
    // correlations move with it and the new clone's equal the IMU pose's), and the landmark's pixel in it is the
    // Kalman update of the two rows of `pixel_jacobians_landmark` at the first estimates.
    let mut f = filter_with_clones(21, 4);
    let (truth, obs) = track(&f, Vector3::zeros(), 22);
    assert!(f.initialize_landmark(5, &obs).unwrap());
    let mut stats = UpdateStats::default();
    f.begin_update();
    f.add_track(&obs, &mut stats).unwrap();
    f.finish_update().unwrap();
    advance(&mut f, 4);
    let before = dense(&f);
    let pose_dim = f.layout().dim(4);
    f.augment(4).unwrap();
    let after = dense(&f);
    let new = pose_dim;
    // Old entries under the index move (the landmark goes from pose_dim to pose_dim + 6).
    let moved = |i: usize| if i >= pose_dim { i + 6 } else { i };
    for i in 0..before.nrows() {
        for j in 0..before.nrows() {
            assert_eq!(after[(moved(i), moved(j))], before[(i, j)]);
        }
    }
    for j in 0..before.nrows() {
        for k in 0..6 {
            assert!((after[(new + k, moved(j))] - before[(k, j)]).abs() < 1e-15);
        }
    }
    // The landmark's pixel in the new clone.
    let mut r = rng(23);
    let c = *f.clones().last().unwrap();
    let uv = pixel(&f, &c.world_from_body, &truth, &mut r);
    let lm = *f.landmarks().next().unwrap();
    let imu_from_cam = f.state().mean.imu_from_cam;
    let j = pixel_jacobians_landmark(
        &camera(),
        &c.world_from_body,
        &c.first_estimate,
        &imu_from_cam,
        &lm.pos_world_m,
        &lm.first_estimate_m,
    )
    .unwrap();
    let dim = f.dim();
    let layout = f.layout().clone();
    let mut h = DMatrix::zeros(2, dim);
    put(&mut h, 0, layout.clone_theta(4).start, &j.d_theta);
    put(&mut h, 0, layout.clone_pos(4).start, &j.d_pos);
    put(&mut h, 0, layout.extrinsic_rotation.clone().unwrap().start, &j.d_rot_extrinsic);
    put(&mut h, 0, layout.extrinsic_translation.clone().unwrap().start, &j.d_pos_extrinsic);
    put(&mut h, 0, layout.landmark_range(5, 0).start, &j.d_feature);
    let e = uv - j.uv_px;
    let (p_ref, dx) = kalman(&after, &h, &DVector::from_vec(vec![e.x, e.y]), 1.0);
    f.begin_update();
    assert!(f.add_landmark_observation(5, &TrackObservation { clone_id: 4, uv_px: uv }).unwrap());
    f.finish_update().unwrap();
    let p_new = dense(&f);
    assert!((&p_new - &p_ref).amax() < 1e-9 * p_ref.amax(), "{:e}", (&p_new - &p_ref).amax());
    let at = layout.landmark_range(5, 0).start;
    let moved_by = f.landmarks().next().unwrap().pos_world_m - lm.pos_world_m;
    assert!((moved_by - Vector3::new(dx[at], dx[at + 1], dx[at + 2])).norm() < 1e-9);
    // A pixel far from the prediction is refused by the gate and changes nothing.
    let p_before = dense(&f);
    f.begin_update();
    let far = TrackObservation { clone_id: 4, uv_px: uv + Vector2::new(40.0, -30.0) };
    assert!(!f.add_landmark_observation(5, &far).unwrap());
    f.finish_update().unwrap();
    assert_eq!(dense(&f), p_before);
    // An unknown feature is not a landmark; an unknown clone is an error.
    f.begin_update();
    assert!(!f.add_landmark_observation(6, &TrackObservation { clone_id: 4, uv_px: uv }).unwrap());
    assert!(f.add_landmark_observation(5, &TrackObservation { clone_id: 99, uv_px: uv }).is_err());
    f.abandon_update();
}

#[test]
fn marginalising_a_landmark_removes_its_block_and_keeps_the_rest() {
    let mut f = filter_with_clones(31, 4);
    let (_, a) = track(&f, Vector3::new(-0.4, 0.1, 0.0), 32);
    let (_, b) = track(&f, Vector3::new(0.5, 0.3, 1.0), 33);
    assert!(f.initialize_landmark(1, &a).unwrap());
    assert!(!f.initialize_landmark(1, &a).unwrap(), "a feature is a landmark once");
    assert!(f.initialize_landmark(2, &b).unwrap());
    let (_, c) = track(&f, Vector3::new(0.0, -0.3, 0.5), 34);
    assert!(!f.initialize_landmark(3, &c).unwrap(), "the capacity is 2");
    let before = dense(&f);
    let at = f.layout().landmark_range(4, 0).start;
    let second = *f.landmarks().nth(1).unwrap();
    assert!(f.marginalize_landmark(1));
    assert!(!f.marginalize_landmark(1));
    assert_eq!(f.landmark_count(), 1);
    assert_eq!(f.landmark_index(2), Some(0));
    assert_eq!(*f.landmarks().next().unwrap(), second);
    let after = dense(&f);
    let kept: Vec<usize> = (0..before.nrows()).filter(|i| !(at..at + 3).contains(i)).collect();
    assert_eq!(after.nrows(), kept.len());
    for (a, &i) in kept.iter().enumerate() {
        for (b, &j) in kept.iter().enumerate() {
            assert_eq!(after[(a, b)], before[(i, j)]);
        }
    }
    // The whole working matrix beyond the active block is zero (no stale landmark entries left behind).
    let full = f.state().cov;
    let dim = f.dim();
    assert!((0..58).all(|i| (dim..58).all(|j| full[(i, j)] == 0.0 && full[(j, i)] == 0.0)));
    // Marginalising the oldest clone keeps the landmark's block, one clone earlier.
    let lm_before = dense(&f);
    f.marginalize_oldest();
    let lm_after = dense(&f);
    let n = lm_after.nrows();
    assert_eq!(
        lm_after.view((n - 3, n - 3), (3, 3)).clone_owned(),
        lm_before.view((lm_before.nrows() - 3, lm_before.nrows() - 3), (3, 3)).clone_owned()
    );
}

#[test]
fn landmark_jacobians_match_finite_differences_and_keep_the_unobservable_directions() {
    // At the current point the Jacobians of `pixel_jacobians_landmark` are the derivatives of the projection
    // (world-frame rotation error of the clone, its position, the landmark's position); at first estimates away
    // from it the clone's position and the landmark's enter with opposite signs, and the pixel is blind to a
    // rotation of the whole world about gravity evaluated at the first estimates (clone θ += e_z·δ, every
    // position p += e_z × p·δ): the yaw and translation directions the filter must not learn.
    let mut r = rng(41);
    let cam = camera();
    for _ in 0..20 {
        let q = random_rotation(&mut r);
        let world_from_body = Isometry3::from_parts(Translation3::from(normal3(&mut r)), q);
        let imu_from_cam = Isometry3::from_parts(
            Translation3::from(normal3(&mut r) * 0.05),
            UnitQuaternion::from_scaled_axis(normal3(&mut r) * 0.05),
        );
        let cam_pose = world_from_body * imu_from_cam;
        let p_f = (cam_pose * Point3::new(normal(&mut r), normal(&mut r), 5.0)).coords;
        let project = |pose: &Isometry3<f64>, p: &Vector3<f64>| {
            let c = (pose * imu_from_cam).inverse() * Point3::from(*p);
            cam.project(&c.coords).unwrap()
        };
        let j = pixel_jacobians_landmark(&cam, &world_from_body, &world_from_body, &imu_from_cam, &p_f, &p_f).unwrap();
        let eps = 1e-6;
        for k in 0..3 {
            let d = Vector3::ith(k, eps);
            let rot = |s: f64| {
                let mut pose = world_from_body;
                pose.rotation = UnitQuaternion::from_scaled_axis(d * s) * pose.rotation;
                project(&pose, &p_f)
            };
            let pos = |s: f64| {
                let mut pose = world_from_body;
                pose.translation.vector += d * s;
                project(&pose, &p_f)
            };
            let feat = |s: f64| project(&world_from_body, &(p_f + d * s));
            let num = |g: &dyn Fn(f64) -> Vector2<f64>| (g(1.0) - g(-1.0)) / (2.0 * eps);
            let tol = 1e-5 * j.d_feature.amax().max(1.0);
            assert!((num(&rot) - j.d_theta.column(k)).amax() < tol * 20.0);
            assert!((num(&pos) - j.d_pos.column(k)).amax() < tol);
            assert!((num(&feat) - j.d_feature.column(k)).amax() < tol);
        }
        // First estimates away from the current point.
        let first_pose = Isometry3::from_parts(
            Translation3::from(world_from_body.translation.vector + normal3(&mut r) * 0.1),
            UnitQuaternion::from_scaled_axis(normal3(&mut r) * 0.02) * q,
        );
        let first_feature = p_f + normal3(&mut r) * 0.3;
        let j =
            pixel_jacobians_landmark(&cam, &world_from_body, &first_pose, &imu_from_cam, &p_f, &first_feature).unwrap();
        assert_eq!(j.d_pos, -j.d_feature);
        let ez = Vector3::z();
        let yaw = j.d_theta * ez
            + j.d_pos * ez.cross(&first_pose.translation.vector)
            + j.d_feature * ez.cross(&first_feature);
        assert!(yaw.amax() < 1e-9 * j.d_theta.amax().max(1.0), "yaw seen: {yaw}");
        let translation = j.d_pos + j.d_feature;
        assert!(translation.amax() == 0.0);
    }
}

#[test]
fn a_state_with_landmarks_round_trips_and_bad_ones_are_refused() {
    let mut f = filter_with_clones(51, 4);
    let (_, a) = track(&f, Vector3::zeros(), 52);
    assert!(f.initialize_landmark(9, &a).unwrap());
    let state = f.state().clone();
    let json = serde_json::to_string(&state).unwrap();
    let back: liefuse::msckf::state::FilterState<f64, 5, 58, 2> = serde_json::from_str(&json).unwrap();
    assert_eq!(back.mean.landmarks, state.mean.landmarks);
    assert_eq!(back.n_landmarks, 1);
    let mut g = filter_with_clones(99, 1);
    g.set_state(&back).unwrap();
    assert_eq!(dense(&g), dense(&f));
    assert_eq!(g.landmark_index(9), Some(0));
    // A second landmark with the same feature id, a count that does not match, a non-finite position.
    let mut bad = state.clone();
    bad.mean.landmarks[1] = bad.mean.landmarks[0];
    bad.n_landmarks = 2;
    assert!(g.set_state(&bad).is_err());
    let mut bad = state.clone();
    bad.n_landmarks = 0;
    assert!(g.set_state(&bad).is_err());
    let mut bad = state.clone();
    if let Some(l) = bad.mean.landmarks[0].as_mut() {
        l.pos_world_m.x = f64::NAN;
    }
    assert!(g.set_state(&bad).is_err());
    assert_eq!(dense(&g), dense(&f), "a refused state changes nothing");
    // A state saved without landmarks (the fields absent) reads as none.
    let plain = serde_json::to_value(filter_with_clones(51, 4).state()).unwrap();
    let mut plain = plain.as_object().unwrap().clone();
    plain.remove("n_landmarks");
    if let Some(mean) = plain.get_mut("mean").and_then(|m| m.as_object_mut()) {
        mean.remove("landmarks");
    }
    let read: liefuse::msckf::state::FilterState<f64, 5, 58, 2> =
        serde_json::from_value(serde_json::Value::Object(plain)).unwrap();
    assert_eq!(read.n_landmarks, 0);
    assert!(read.mean.landmarks.iter().all(Option::is_none));
}

#[test]
fn landmarks_lower_the_error_on_simulated_flight_and_stay_consistent() {
    // 5 seeds of 40 s of EuRoC V1_01 from the true start (the protocol of `msckf_filter`'s accuracy test), the
    // pure MSCKF against 30 landmarks: with global-XYZ landmarks the mean position and orientation RMSE are
    // lower, landmarks are made, updated and lost, and the mean NEES stays near its 3 degrees of freedom (not
    // over-confident: the landmark's first estimate is the point its initialisation was linearised at; at the
    // corrected point the yaw NEES reached 16 on OpenVINS's udel_gore files). The same landmarks in anchored
    // inverse depth are re-anchored, stay consistent and are less accurate in orientation than global XYZ: the
    // measurement behind the default (BENCHMARKS.md, "Issue 20").
    let short = v1_01_first_seconds(42.0);
    let xyz = RunOptions { landmarks: 30, joseph_form: false, ..RunOptions::default() };
    let anchored = RunOptions { landmark_parametrization: LandmarkParametrization::AnchoredInverseDepth, ..xyz };
    let mut pure = [0.0; 2];
    let mut hybrid = [[0.0; 4]; 2];
    for seed in 1..=5 {
        let sim = simulate(&short, &SimConfig::default(), seed).unwrap();
        let a = run(&sim.dataset, &RunOptions::default()).unwrap();
        pure[0] += a.position_rmse_m / 5.0;
        pure[1] += a.orientation_rmse_deg / 5.0;
        for (k, options) in [&xyz, &anchored].into_iter().enumerate() {
            let b = run(&sim.dataset, options).unwrap();
            let sum = |f: fn(&liefuse::msckf::vio::LandmarkReport) -> usize| {
                b.reports.iter().map(|r| f(&r.landmarks)).sum::<usize>()
            };
            let (made, updated, lost, moved) =
                (sum(|l| l.initialized), sum(|l| l.updated), sum(|l| l.lost), sum(|l| l.reanchored));
            println!(
                "seed {seed} {:?}: pure {:.3} m {:.3} deg; landmarks {:.3} m {:.3} deg NEES {:.2}/{:.2} (made {made}, updated {updated}, lost {lost}, re-anchored {moved})",
                options.landmark_parametrization, a.position_rmse_m, a.orientation_rmse_deg, b.position_rmse_m, b.orientation_rmse_deg, b.nees_orientation, b.nees_position
            );
            assert!(made > 30 && updated > 5 * made && lost > 0);
            assert_eq!(moved > 0, k == 1, "only anchored landmarks move");
            assert!(b.reports.iter().all(|r| r.landmarks.count <= 30));
            for (m, v) in hybrid[k].iter_mut().zip([
                b.position_rmse_m,
                b.orientation_rmse_deg,
                b.nees_orientation,
                b.nees_position,
            ]) {
                *m += v / 5.0;
            }
        }
    }
    println!("pure {pure:?}, with landmarks (XYZ, anchored) {hybrid:?}");
    let [xyz, anchored] = hybrid;
    assert!(xyz[0] < pure[0] && xyz[1] < pure[1], "pure {pure:?}, landmarks {xyz:?}");
    assert!(xyz[1] < anchored[1], "XYZ {xyz:?}, anchored {anchored:?}");
    for h in hybrid {
        assert!((1.5..5.0).contains(&h[2]) && h[3] < 5.0, "NEES {h:?}");
    }
}

#[test]
fn landmark_updates_per_frame_are_bounded_by_the_setting() {
    // `max_landmark_updates`: at most that many landmark pixels per update (the oldest landmarks first), the
    // rest skipped with their landmarks kept; 0 is refused as a setting.
    let short = v1_01_first_seconds(20.0);
    let sim = simulate(&short, &SimConfig::default(), 3).unwrap();
    let options =
        RunOptions { landmarks: 30, max_landmark_updates: Some(5), joseph_form: false, ..RunOptions::default() };
    let r = run(&sim.dataset, &options).unwrap();
    assert!(r.reports.iter().all(|f| f.landmarks.updated + f.landmarks.rejected <= 5));
    let skipped: usize = r.reports.iter().map(|f| f.landmarks.skipped).sum();
    assert!(skipped > 100, "skipped {skipped}");
    assert!(r.reports.iter().any(|f| f.landmarks.count > 5), "landmarks beyond the bound stay in the state");
    let zero = RunOptions { max_landmark_updates: Some(0), ..options };
    assert!(run(&sim.dataset, &zero).is_err());
}

/// The map from an anchored filter's error state to the global-XYZ one (`δp_f = F_λ·δλ + F_θ·δθ_A + δp_A +
/// F_φ·δφ + F_p·δp_bc` at each anchored landmark's rows, the identity elsewhere), at the first estimates the
/// filter linearises at.
fn anchored_to_xyz(f: &Filter) -> DMatrix<f64> {
    let dim = f.dim();
    let layout = f.layout().clone();
    let n = f.clone_count();
    let ext = f.state().mean.imu_from_cam;
    let mut j = DMatrix::identity(dim, dim);
    for (l, lm) in f.landmarks().enumerate() {
        let a = lm.anchor.expect("an anchored landmark");
        let k = f.clones().position(|c| c.id == a.clone_id).unwrap();
        let anchor = f.clones().nth(k).unwrap();
        let g = anchored_jacobians(&anchor.first_estimate, &ext, &lm.first_estimate_m).unwrap();
        let at = layout.landmark_range(n, l).start;
        j.view_mut((at, 0), (3, dim)).fill(0.0);
        j.view_mut((at, at), (3, 3)).copy_from(&g.d_inv_depth);
        j.view_mut((at, layout.clone_theta(k).start), (3, 3)).copy_from(&g.d_theta);
        j.view_mut((at, layout.clone_pos(k).start), (3, 3)).fill_diagonal(1.0);
        if let (Some(rot), Some(pos)) = (layout.extrinsic_rotation.clone(), layout.extrinsic_translation.clone()) {
            j.view_mut((at, rot.start), (3, 3)).copy_from(&g.d_rot_extrinsic);
            j.view_mut((at, pos.start), (3, 3)).copy_from(&g.d_pos_extrinsic);
        }
    }
    j
}

/// `J·P_anchored·Jᵀ` against `P_xyz` (largest difference relative to the largest entry), and the landmarks' world
/// points.
fn compare_forms(xyz: &Filter, anchored: &Filter) -> (f64, f64) {
    let j = anchored_to_xyz(anchored);
    let (px, pa) = (dense(xyz), dense(anchored));
    let implied = &j * &pa * j.transpose();
    let cov = (&implied - &px).amax() / px.amax();
    let points = xyz
        .landmarks()
        .zip(anchored.landmarks())
        .fold(0.0f64, |m, (a, b)| m.max((a.pos_world_m - b.pos_world_m).norm()));
    (cov, points)
}

#[test]
fn anchored_inverse_depth_jacobians_match_finite_differences() {
    // `inverse_depth_jacobians` (world point → (α, β, ρ) in an anchor camera) and `anchored_jacobians` (back)
    // against central differences on the manifold (world-frame rotation errors of the anchor, IMU-frame ones of
    // the extrinsics), the two maps inverse to each other; and the pixel of an anchored landmark through the
    // chain `∂z/∂p_f·∂p_f/∂(λ, anchor, extrinsics)` at first estimates away from the current point is blind to a
    // rotation of the world about gravity and to a translation (λ does not move with the world).
    let mut r = rng(61);
    let cam = camera();
    let eps = 1e-6;
    for _ in 0..20 {
        let anchor = Isometry3::from_parts(Translation3::from(normal3(&mut r)), random_rotation(&mut r));
        let ext = Isometry3::from_parts(
            Translation3::from(normal3(&mut r) * 0.05),
            UnitQuaternion::from_scaled_axis(normal3(&mut r) * 0.05),
        );
        let p = ((anchor * ext) * Point3::new(normal(&mut r), normal(&mut r), 3.0 + normal(&mut r).abs())).coords;
        let g = inverse_depth_jacobians(&anchor, &ext, &p).unwrap();
        assert_eq!(inverse_depth(&anchor, &ext, &p), Some(g.inv_depth));
        let back = anchored_point(&anchor, &ext, &g.inv_depth).unwrap();
        assert!((back - p).norm() < 1e-12 * p.norm().max(1.0), "round trip {back} against {p}");
        let f = anchored_jacobians(&anchor, &ext, &p).unwrap();
        assert!((g.d_point * f.d_inv_depth - Matrix3::identity()).amax() < 1e-10);
        for k in 0..3 {
            let d = Vector3::ith(k, 1.0);
            let num3 = |h: &dyn Fn(f64) -> Vector3<f64>| (h(eps) - h(-eps)) / (2.0 * eps);
            let rot = |pose: &Isometry3<f64>, s: f64| {
                let mut q = *pose;
                q.rotation = UnitQuaternion::from_scaled_axis(d * s) * q.rotation;
                q
            };
            let shift = |pose: &Isometry3<f64>, s: f64| {
                let mut q = *pose;
                q.translation.vector += d * s;
                q
            };
            let lam = |a: &Isometry3<f64>, e: &Isometry3<f64>, x: &Vector3<f64>| {
                inverse_depth_jacobians(a, e, x).unwrap().inv_depth
            };
            let pt = |a: &Isometry3<f64>, e: &Isometry3<f64>, l: &Vector3<f64>| anchored_point(a, e, l).unwrap();
            let l0 = g.inv_depth;
            let tol = |m: &Matrix3<f64>| 1e-6 * m.amax().max(1.0);
            let check = |num: Vector3<f64>, m: &Matrix3<f64>, what: &str| {
                assert!((num - m.column(k)).amax() < tol(m), "{what} column {k}: {num} against {}", m.column(k));
            };
            check(num3(&|s| lam(&anchor, &ext, &(p + d * s))), &g.d_point, "∂λ/∂p_f");
            check(num3(&|s| lam(&rot(&anchor, s), &ext, &p)), &g.d_theta, "∂λ/∂θ_A");
            check(num3(&|s| lam(&shift(&anchor, s), &ext, &p)), &(-g.d_point), "∂λ/∂p_A");
            check(num3(&|s| lam(&anchor, &rot(&ext, s), &p)), &g.d_rot_extrinsic, "∂λ/∂φ");
            check(num3(&|s| lam(&anchor, &shift(&ext, s), &p)), &g.d_pos_extrinsic, "∂λ/∂p_bc");
            check(num3(&|s| pt(&anchor, &ext, &(l0 + d * s))), &f.d_inv_depth, "∂p_f/∂λ");
            check(num3(&|s| pt(&rot(&anchor, s), &ext, &l0)), &f.d_theta, "∂p_f/∂θ_A");
            check(num3(&|s| pt(&shift(&anchor, s), &ext, &l0)), &Matrix3::identity(), "∂p_f/∂p_A");
            check(num3(&|s| pt(&anchor, &rot(&ext, s), &l0)), &f.d_rot_extrinsic, "∂p_f/∂φ");
            check(num3(&|s| pt(&anchor, &shift(&ext, s), &l0)), &f.d_pos_extrinsic, "∂p_f/∂p_bc");
        }
        // The chained pixel row at first estimates (observing clone and anchor away from the current point).
        let observer = Isometry3::from_parts(
            Translation3::from(anchor.translation.vector + normal3(&mut r) * 0.2),
            UnitQuaternion::from_scaled_axis(normal3(&mut r) * 0.05) * anchor.rotation,
        );
        let jitter = |pose: &Isometry3<f64>, r: &mut rand_chacha::ChaCha8Rng| {
            Isometry3::from_parts(
                Translation3::from(pose.translation.vector + normal3(r) * 0.05),
                UnitQuaternion::from_scaled_axis(normal3(r) * 0.01) * pose.rotation,
            )
        };
        let (observer_fe, anchor_fe) = (jitter(&observer, &mut r), jitter(&anchor, &mut r));
        let first_point = p + normal3(&mut r) * 0.1;
        let z = pixel_jacobians_landmark(&cam, &observer, &observer_fe, &ext, &p, &first_point).unwrap();
        let f = anchored_jacobians(&anchor_fe, &ext, &first_point).unwrap();
        let ez = Vector3::z();
        // Yaw: δθ = e_z at both clones, δp = e_z × p at both positions, δλ = 0.
        let yaw = z.d_theta * ez
            + z.d_pos * ez.cross(&observer_fe.translation.vector)
            + z.d_feature * (f.d_theta * ez + ez.cross(&anchor_fe.translation.vector));
        assert!(yaw.amax() < 1e-9 * z.d_theta.amax().max(1.0), "yaw seen: {yaw}");
        let translation = z.d_pos + z.d_feature;
        assert!(translation.amax() == 0.0, "translation seen: {translation}");
    }
}

#[test]
fn an_anchored_landmark_is_the_xyz_one_reexpressed_through_updates_and_anchor_changes() {
    // The same filter in both forms, the same track and pixels: after the initialisation, the track's update, a
    // landmark pixel, and the anchor's marginalisation (the landmark moves to the newest clone), the anchored
    // covariance mapped to XYZ (`J·P·Jᵀ`, at the first estimates) is the XYZ filter's, and the world points agree
    // to second order in the corrections (the forms differ only in where the update is linear). The extrinsics
    // are not estimated here: the form's Jacobians take them at their current value (as the pixel's do), so
    // once an update moves them `J` is no longer the map the initialisation used. With them estimated, the
    // initialisation alone is compared (exact: nothing has moved yet).
    let anchored = LandmarkParametrization::AnchoredInverseDepth;
    {
        let mut x = filter_in(config(), 31, 4);
        let mut a = filter_in(MsckfConfig { landmark_parametrization: anchored, ..config() }, 31, 4);
        let (_, obs) = track(&x, Vector3::new(0.2, 0.1, 0.0), 32);
        assert!(x.initialize_landmark(8, &obs).unwrap() && a.initialize_landmark(8, &obs).unwrap());
        let (cov, points) = compare_forms(&x, &a);
        println!("initialised, extrinsics estimated: covariance {cov:e}, points {points:e} m");
        assert!(cov < 1e-10 && points < 1e-12);
    }
    let fixed = MsckfConfig { estimate_extrinsics: false, ..config() };
    let mut x = filter_in(fixed, 31, 4);
    let mut a = filter_in(MsckfConfig { landmark_parametrization: anchored, ..fixed }, 31, 4);
    let (truth, obs) = track(&x, Vector3::new(0.2, 0.1, 0.0), 32);
    assert!(x.initialize_landmark(8, &obs).unwrap());
    assert!(a.initialize_landmark(8, &obs).unwrap());
    let lm = *a.landmarks().next().unwrap();
    let anchor = lm.anchor.unwrap();
    assert_eq!(anchor.clone_id, 3, "the newest clone anchors it");
    assert!(x.landmarks().next().unwrap().anchor.is_none());
    let (cov, points) = compare_forms(&x, &a);
    println!("initialised: covariance {cov:e}, points {points:e} m");
    assert!(cov < 1e-10 && points < 1e-12);
    // The anchored form's world point is the inverse-depth parameters through the anchor clone.
    let anchor_pose = a.clones().find(|c| c.id == 3).unwrap().world_from_body;
    let ext = a.state().mean.imu_from_cam;
    assert!((anchored_point(&anchor_pose, &ext, &anchor.inv_depth).unwrap() - lm.pos_world_m).norm() < 1e-12);

    let mut stats = UpdateStats::default();
    let before = x.landmarks().next().unwrap().pos_world_m;
    for f in [&mut x, &mut a] {
        f.begin_update();
        assert!(f.add_track(&obs, &mut stats).unwrap());
        f.finish_update().unwrap();
        advance(f, 4);
        f.augment(4).unwrap();
    }
    let moved = (x.landmarks().next().unwrap().pos_world_m - before).norm();
    let (cov, points) = compare_forms(&x, &a);
    println!("after the track's update and a clone: covariance {cov:e}, points {points:e} m (moved {moved:e} m)");
    assert!(cov < 1e-9 && points < 0.01 * moved);
    let mut r = rng(33);
    let c = *x.clones().last().unwrap();
    let uv = pixel(&x, &c.world_from_body, &truth, &mut r);
    let before = x.landmarks().next().unwrap().pos_world_m;
    // (The forms' means differ at second order; the pixel's projection derivative is taken at the mean: give
    // the XYZ filter the anchored one's point, so that both linearise at the same point.)
    let mut same = x.state().clone();
    same.mean.landmarks[0].as_mut().unwrap().pos_world_m = a.landmarks().next().unwrap().pos_world_m;
    x.set_state(&same).unwrap();
    for f in [&mut x, &mut a] {
        f.begin_update();
        assert!(f.add_landmark_observation(8, &TrackObservation { clone_id: 4, uv_px: uv }).unwrap());
        f.finish_update().unwrap();
    }
    let moved = (x.landmarks().next().unwrap().pos_world_m - before).norm();
    let (cov, points) = compare_forms(&x, &a);
    println!("after a landmark pixel: covariance {cov:e}, points {points:e} m (the landmark moved {moved:e} m)");
    assert!(moved > 1e-4, "the pixel moves the landmark");
    assert!(cov < 1e-9 && points < 0.01 * moved);

    // Clones 0–2 leave (the anchor stays), clone 5 comes, clone 3 (the anchor) leaves: the landmark moves to 5.
    for f in [&mut x, &mut a] {
        for _ in 0..3 {
            assert_eq!(f.marginalize_oldest().moved, 0);
        }
        advance(f, 5);
        f.augment(5).unwrap();
    }
    let point = a.landmarks().next().unwrap().pos_world_m;
    x.marginalize_oldest();
    let changes = a.marginalize_oldest();
    assert_eq!((changes.moved, changes.dropped), (1, 0));
    let lm = *a.landmarks().next().unwrap();
    let anchor = lm.anchor.unwrap();
    assert_eq!(anchor.clone_id, 5);
    assert!((lm.pos_world_m - point).norm() < 1e-15 * point.norm().max(1.0), "the mean stays");
    let new_pose = a.clones().find(|c| c.id == 5).unwrap().world_from_body;
    assert!((anchored_point(&new_pose, &ext, &anchor.inv_depth).unwrap() - point).norm() < 1e-9);
    let (cov, points) = compare_forms(&x, &a);
    println!("after the anchor change: covariance {cov:e}, points {points:e} m");
    assert!(cov < 1e-9 && points < 0.01 * moved);
    let pa = dense(&a);
    assert!(pa.symmetric_eigenvalues().min() > -1e-12 * pa.amax());

    // A state in one form is refused by a filter of the other; with one clone left the landmark cannot move.
    assert!(x.set_state(a.state()).is_err());
    assert_eq!(a.marginalize_oldest().moved, 0, "clone 4 anchors nothing");
    let last = a.marginalize_oldest();
    assert_eq!((last.moved, last.dropped), (0, 1));
    assert_eq!(a.landmark_count(), 0);
}
