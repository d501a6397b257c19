//! The compressed measurement of the MSCKF update (digest C5, Shelley 2014 Eqs. (6.87)–(6.92)) in each of its
//! forms: rows kept as they were added (the Joseph form, at most as many as the columns they reach), compressed at
//! the end, compressed when they would outnumber the state, reflected one column at a time or by panels of
//! columns (the blocked reflections need f64, std and blocks of at least 8 rows). Every form gives the textbook
//! update with the full stacked `H`.

mod common;

use common::{normal, rng};
use liefuse::camera::PinholeRadTan;
use liefuse::imu::{ImuNoise, ImuSample};
use liefuse::msckf::filter::{InitialStd, Msckf, MsckfConfig};
use liefuse::msckf::landmark::LandmarkParametrization;
use liefuse::msckf::measurement::TriangulationConfig;
use liefuse::msckf::propagation::ImuState;
use liefuse::nalgebra::{DMatrix, DVector, Isometry3, UnitQuaternion, Vector3};

/// Eight clones, the extrinsics and the time offset: `dim` = 15 + 7 + 48 = 70, room for 100.
type Filter = Msckf<f64, 8, 100>;

fn filter(joseph_form: bool) -> Filter {
    let config = MsckfConfig {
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
        estimate_time_offset: true,
        estimate_intrinsics: false,
        estimate_distortion: false,
        estimate_imu_shape: false,
        imu_shape: None,
        chi2_gate: true,
        triangulation: TriangulationConfig::default(),
        first_estimate_jacobians: true,
        translation_gauge: false,
        joseph_form,
        landmark_parametrization: LandmarkParametrization::GlobalXyz,
        rolling_shutter: None,
    };
    let state = ImuState {
        t_ns: 0,
        world_from_body: UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        pos_world_m: Vector3::new(1.0, -2.0, 0.5),
        vel_world_mps: Vector3::new(0.4, 0.1, -0.2),
        gyro_bias_rps: Vector3::zeros(),
        accel_bias_mps2: Vector3::zeros(),
    };
    let cam = PinholeRadTan { fx: 450.0, fy: 450.0, cx: 370.0, cy: 240.0, distortion: [0.0; 4] };
    let std = InitialStd::openvins_sim();
    let mut f = Filter::new(config, cam, Isometry3::identity(), 0.0, state, &std).unwrap();
    let reading = |t_ns| ImuSample {
        t_ns,
        gyr_body_rps: Vector3::new(0.3, -0.2, 0.5),
        acc_body_mps2: Vector3::new(0.5, 0.2, 9.9),
    };
    let mut t_ns = 0;
    for c in 0..8 {
        for _ in 0..10 {
            t_ns += 5_000_000;
            f.propagate(&reading(t_ns)).unwrap();
        }
        f.augment(c).unwrap();
    }
    f
}

fn dense(f: &Filter) -> DMatrix<f64> {
    let c = f.covariance();
    DMatrix::from_fn(f.dim(), f.dim(), |i, j| c[(i, j)])
}

/// Adds `rows` random rows (zero on the IMU block, as a track's are) in blocks of `block` rows and checks the
/// posterior covariance and the correction of the first clone against the textbook update.
fn check(joseph_form: bool, rows: usize, block: usize, seed: u64) {
    let mut f = filter(joseph_form);
    let p = dense(&f);
    let dim = p.nrows();
    assert_eq!(dim, 70);
    let mut r = rng(seed);
    let h = DMatrix::from_fn(rows, dim, |_, j| if j >= 15 { normal(&mut r) } else { 0.0 });
    let res = DVector::from_fn(rows, |_, _| normal(&mut r) * 0.1);
    let s = &h * &p * h.transpose() + DMatrix::identity(rows, rows);
    let k = &p * h.transpose() * s.clone().try_inverse().unwrap();
    let p_ref = &p - &k * &s * k.transpose();
    let dx = &k * &res;
    let clone0 = *f.clones().next().unwrap();
    f.begin_update();
    let mut at = 0;
    while at < rows {
        let n = block.min(rows - at);
        let h = &h;
        let buf: Vec<f64> = (at..at + n).flat_map(|i| (0..dim).map(move |j| h[(i, j)])).collect();
        f.add_rows(&buf, &res.as_slice()[at..at + n]);
        at += n;
    }
    f.finish_update().unwrap();
    let p_new = dense(&f);
    let case = format!("joseph {joseph_form}, {rows} rows in blocks of {block}");
    let err = (&p_new - &p_ref).amax();
    assert!(err < 1e-9 * p.amax(), "{case}: covariance off by {err:e}");
    let moved =
        f.clones().next().unwrap().world_from_body.translation.vector - clone0.world_from_body.translation.vector;
    let first = dim - 48;
    let expected = Vector3::new(dx[first + 3], dx[first + 4], dx[first + 5]);
    assert!(
        (moved - expected).norm() < 1e-9 * expected.norm().max(1e-6),
        "{case}: correction {moved} against {expected}"
    );
    assert!(p_new.symmetric_eigenvalues().min() > -1e-12 * p.amax(), "{case}: not positive semi-definite");
}

#[test]
fn every_form_of_the_compressed_system_gives_the_textbook_update() {
    // The rows reach 55 columns (every one but the IMU block's 15) of 70.
    for joseph_form in [true, false] {
        // 30 rows: kept as they are (Joseph form) or reflected.
        // 62 rows: more than the 55 columns they reach, no more than the state: compressed at the end.
        // 150 rows: compressed when they would outnumber the state, then reflected as they come.
        for rows in [30, 62, 150] {
            // Blocks of 5 rows are reflected one column at a time, of 13 and all at once by panels.
            for block in [5, 13, 150] {
                check(joseph_form, rows, block, 80 + rows as u64 + block as u64);
            }
        }
    }
}
