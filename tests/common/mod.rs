//! Shared test support: seeded random numbers, random group elements and the manifold Jacobian checker.
#![allow(dead_code)]

use liefuse::lie::so3;
use liefuse::nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A seeded generator; every test names its seed so that a failure can be replayed.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// A standard normal draw.
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// A vector of independent standard normal draws.
pub fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng))
}

/// A uniformly distributed rotation (normalised 4-D Gaussian).
pub fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    let q = liefuse::nalgebra::Quaternion::new(normal(rng), normal(rng), normal(rng), normal(rng));
    UnitQuaternion::new_normalize(q)
}

/// A rotation vector with the given angle about a random axis.
pub fn rotation_vector_with_angle(rng: &mut ChaCha8Rng, angle: f64) -> Vector3<f64> {
    normal3(rng).normalize() * angle
}

/// The angle of the rotation between two orientations, rad.
pub fn angle_between(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    so3::log(&(a * b.inverse())).norm()
}

/// Central finite-difference Jacobian of `f: R^N → R^M` at `x`, where `f` already expresses its output as a
/// tangent vector at the reference point (so the difference is taken on the manifold by the caller's `f`).
pub fn numeric_jacobian<const M: usize, const N: usize>(
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
    x: &SVector<f64, N>,
    eps: f64,
) -> SMatrix<f64, M, N> {
    let mut j = SMatrix::<f64, M, N>::zeros();
    for k in 0..N {
        let mut xp = *x;
        let mut xm = *x;
        xp[k] += eps;
        xm[k] -= eps;
        j.set_column(k, &((f(&xp) - f(&xm)) / (2.0 * eps)));
    }
    j
}

/// Asserts that an analytic Jacobian matches the finite-difference one within `tol` (max abs entry), printing both
/// and the context (e.g. the seed) on failure.
pub fn assert_jacobian<const M: usize, const N: usize>(
    analytic: &SMatrix<f64, M, N>,
    f: impl Fn(&SVector<f64, N>) -> SVector<f64, M>,
    x: &SVector<f64, N>,
    tol: f64,
    context: &str,
) {
    let numeric = numeric_jacobian(f, x, 1e-6);
    let err = (analytic - numeric).abs().max();
    assert!(err < tol, "{context}: Jacobian mismatch {err:e}\nanalytic {analytic}\nnumeric {numeric}");
}

/// Test points for Jacobian checks: identity, tiny, random and near-π rotation vectors (at least five).
pub fn rotation_test_points(seed: u64) -> Vec<Vector3<f64>> {
    let mut r = rng(seed);
    let mut points = vec![Vector3::zeros(), normal3(&mut r) * 1e-8, normal3(&mut r) * 1e-4];
    for _ in 0..6 {
        let angle = 0.1 + 2.9 * (normal(&mut r).abs().min(1.0));
        points.push(rotation_vector_with_angle(&mut r, angle));
    }
    points.push(rotation_vector_with_angle(&mut r, std::f64::consts::PI - 1e-3));
    points.push(rotation_vector_with_angle(&mut r, std::f64::consts::PI - 1e-6));
    assert!(points.len() >= 5, "the test-point list must not be vacuous");
    points
}

/// The time of sample `k` at the interval `h_s`, on the nanosecond clock (rounded to the nearest ns: rates such as
/// 60 Hz have no whole-ns period, so the intervals the filter sees alternate within 1 ns of `h_s`).
pub fn t_ns(k: usize, h_s: f64) -> i64 {
    (k as f64 * h_s * 1e9).round() as i64
}

/// A scratch folder `liefuse-NAME-PID` under the system's temporary folder, emptied when made and removed when the
/// guard drops, unless the test is failing (then it stays for inspection). Keep the guard alive while the folder is
/// used: `let dir = TempDir::new("x"); … dir.join("mav0") …`.
pub struct TempDir(std::path::PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("liefuse-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for TempDir {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}
