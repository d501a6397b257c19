//! Kang's AX = YB solvers (local descent, global search) beside Hol's closed form (Algorithm 6.3: Theorems 5.3
//! and 5.1) on one generator with known truth, the issue-17 one: random X, Y and motions, both `A_i` and `B_i`
//! rotations right-multiplied by `Exp(N(0, σ²I))`, translations scaled by `(1 + N(0, γ²))`, N = 12–40 pairs.
//!
//! `cargo run --release --example axyb_methods [RUNS]` prints, per noise level, the median rotation error (the larger
//! of X's and Y's), the median translation error (likewise) and the mean time per solve of each method.

use std::time::Instant;

use liefuse::calib::axyb::{self, AxybConfig, Method};
use liefuse::calib::hol;
use liefuse::lie::so3;
use liefuse::nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

fn n(r: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(r)
}

fn n3(r: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(n(r), n(r), n(r))
}

fn rotation(r: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(n(r), n(r), n(r), n(r)))
}

fn errors(x: &Isometry3<f64>, y: &Isometry3<f64>, tx: &Isometry3<f64>, ty: &Isometry3<f64>) -> (f64, f64) {
    let rot = |a: &Isometry3<f64>, b: &Isometry3<f64>| so3::log(&(a.rotation.inverse() * b.rotation)).norm();
    let tr = |a: &Isometry3<f64>, b: &Isometry3<f64>| (a.translation.vector - b.translation.vector).norm();
    (rot(x, tx).max(rot(y, ty)).to_degrees(), tr(x, tx).max(tr(y, ty)))
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let runs: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    println!("{runs} runs per level; median rotation error (deg) / translation error (m) / mean ms per solve");
    println!("{:<22} {:>28} {:>28} {:>28}", "sigma, gamma", "Kang global", "Kang local", "Hol closed form (6.3)");
    for (sigma_deg, gamma) in [(0.1, 0.001), (0.5, 0.01), (1.0, 0.01), (2.0, 0.05), (5.0, 0.1)] {
        let sigma = f64::to_radians(sigma_deg);
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mut stats: [(Vec<f64>, Vec<f64>, f64); 3] = core::array::from_fn(|_| (Vec::new(), Vec::new(), 0.0));
        for _ in 0..runs {
            let count = rng.random_range(12..=40);
            let tx = Isometry3::from_parts(Translation3::from(n3(&mut rng) * 0.3), rotation(&mut rng));
            let ty = Isometry3::from_parts(Translation3::from(n3(&mut rng)), rotation(&mut rng));
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for _ in 0..count {
                let bi = Isometry3::from_parts(Translation3::from(n3(&mut rng) * 0.5), rotation(&mut rng));
                let ai = ty * bi * tx.inverse();
                let noisy = |p: &Isometry3<f64>, r: &mut ChaCha8Rng| {
                    Isometry3::from_parts(
                        Translation3::from(p.translation.vector * (1.0 + gamma * n(r))),
                        p.rotation * so3::exp(&(n3(r) * sigma)),
                    )
                };
                a.push(noisy(&ai, &mut rng));
                b.push(noisy(&bi, &mut rng));
            }
            let config = AxybConfig::default();
            for (k, stat) in stats.iter_mut().enumerate() {
                let started = Instant::now();
                let result = match k {
                    0 => axyb::solve(&a, &b, Method::Global, &config).map(|s| (s.x, s.y)).ok(),
                    1 => axyb::solve(&a, &b, Method::Local, &config).map(|s| (s.x, s.y)).ok(),
                    _ => hol::hand_eye(&a, &b, None).map(|s| (s.x, s.y)).ok(),
                };
                stat.2 += started.elapsed().as_secs_f64() * 1e3 / runs as f64;
                if let Some((x, y)) = result {
                    let (er, et) = errors(&x, &y, &tx, &ty);
                    stat.0.push(er);
                    stat.1.push(et);
                }
            }
        }
        let cell = |s: &mut (Vec<f64>, Vec<f64>, f64)| {
            format!("{:.3}° / {:.4} m / {:.3} ms", median(&mut s.0), median(&mut s.1), s.2)
        };
        let [g, l, h] = &mut stats;
        println!("{:<22} {:>28} {:>28} {:>28}", format!("{sigma_deg}°, {gamma}"), cell(g), cell(l), cell(h));
    }
}
