//! The reprojection Jacobians against finite differences.

use nalgebra::{Isometry3, Matrix3, SVector, Vector2, Vector3};
use rand::{RngExt, SeedableRng};

use super::refine::Estimate;
use super::{Feature, Image, MotionStartConfig, Window};
use crate::camera::PinholeRadTan;
use crate::lie::so3;

fn vector(rng: &mut rand_chacha::ChaCha8Rng, scale: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| rng.random_range(-scale..scale))
}

/// The reprojection Jacobians in the feature and in (v₀, gravity direction, δb) against central differences
/// of the residual, at random images and states (fixed seed).
#[test]
fn residual_jacobians_match_finite_differences() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let camera = PinholeRadTan { fx: 458.0, fy: 457.0, cx: 367.0, cy: 248.0, distortion: [0.0; 4] };
    let imu_from_cam = Isometry3::new(vector(&mut rng, 0.1), vector(&mut rng, 1.5));
    let config = MotionStartConfig::default();
    let mut start = Window::<f64, 4, 8>::new(config, camera, imu_from_cam, 0.0, 9.81, 1.0, Vector3::zeros()).unwrap();
    let (r_bc, p_bc) = (imu_from_cam.rotation.to_rotation_matrix().into_inner(), imu_from_cam.translation.vector);
    for trial in 0..20 {
        let image = Image {
            t_s: rng.random_range(0.05..1.0),
            body0_from_body: so3::exp(&vector(&mut rng, 0.5)).to_rotation_matrix().into_inner(),
            alpha: vector(&mut rng, 0.3),
            jac_bias: Matrix3::from_fn(|_, _| rng.random_range(-0.5..0.5)),
            jac_alpha: Matrix3::from_fn(|_, _| rng.random_range(-0.2..0.2)),
        };
        start.images[0] = image;
        start.n_images = 1;
        let est =
            Estimate { v0: vector(&mut rng, 1.0), n: vector(&mut rng, 1.0).normalize(), db: vector(&mut rng, 0.01) };
        // A point in front of the camera, and its (noisy) observation.
        let p_cam = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(2.0..6.0));
        let r_k = start.rotation(&image, &est.db);
        let p_k =
            est.v0 * image.t_s + est.n * 9.81 * image.t_s * image.t_s * 0.5 + image.alpha + image.jac_alpha * est.db;
        let point = r_k * (r_bc * p_cam + p_bc) + p_k;
        let mut feature = Feature { id: 1, n: 1, image: [0; 8], xy: [Vector2::zeros(); 8] };
        feature.xy[0] = Vector2::new(p_cam.x / p_cam.z + 0.01, p_cam.y / p_cam.z - 0.02);
        let sigma = 1.0 / 458.0;
        let (_, j_f, j_theta) = start.residual(&feature, 0, &est, &point, &r_bc, &p_bc, sigma).unwrap();
        let h = 1e-6;
        for i in 0..3 {
            let mut d = Vector3::zeros();
            d[i] = h;
            let plus = start.residual(&feature, 0, &est, &(point + d), &r_bc, &p_bc, sigma).unwrap().0;
            let minus = start.residual(&feature, 0, &est, &(point - d), &r_bc, &p_bc, sigma).unwrap().0;
            let numeric = (plus - minus) / (2.0 * h);
            let err = (numeric - j_f.column(i)).norm() / j_f.column(i).norm().max(1.0);
            assert!(err < 1e-5, "trial {trial}: d/df{i} {numeric} against {}", j_f.column(i));
        }
        for i in 0..8 {
            let mut d = SVector::<f64, 8>::zeros();
            d[i] = h;
            let (mut plus_est, mut minus_est) = (est, est);
            plus_est.apply(&d);
            minus_est.apply(&(-d));
            let plus = start.residual(&feature, 0, &plus_est, &point, &r_bc, &p_bc, sigma).unwrap().0;
            let minus = start.residual(&feature, 0, &minus_est, &point, &r_bc, &p_bc, sigma).unwrap().0;
            let numeric = (plus - minus) / (2.0 * h);
            let err = (numeric - j_theta.column(i)).norm() / j_theta.column(i).norm().max(1.0);
            // δb enters through Exp(−J δb): first order at δb ≠ 0 (the right Jacobian of J·δb left out).
            let tol = if i >= 5 { 2e-2 } else { 1e-5 };
            assert!(err < tol, "trial {trial}: d/dθ{i} {numeric} against {}", j_theta.column(i));
        }
    }
}
