//! AX = YB calibration (Kang 2018 Ch. 3) on the thesis's simulation (Sec. 3.5.1) at γ = 0.1, N = 12 and 40,
//! each figure the mean over a cycle of 20 seeded cases:
//! the global and local solves, with and without the estimated translation weight, and the parts (reduction,
//! one local descent). Kang 2018 reports 0.16 s per global solve (and, very likely swapped, 12.99 s local;
//! platform not stated).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use liefuse::calib::axyb::{self, AxybConfig, Method, Problem};
use liefuse::lie::so3;
use liefuse::nalgebra::{Isometry3, Translation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A seeded generator, the same on every run.
struct Rng(ChaCha8Rng);
impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0.random::<f64>()
    }
    fn normal3(&mut self) -> Vector3<f64> {
        let mut n = || -> f64 { StandardNormal.sample(&mut self.0) };
        Vector3::new(n(), n(), n())
    }
    fn pose(&mut self, p: f64) -> Isometry3<f64> {
        let q = axyb::uniform_rotation(self.uniform(), self.uniform(), self.uniform());
        Isometry3::from_parts(Translation3::from(self.normal3().normalize() * p), q)
    }
}

fn case(n: usize, gamma: f64, seed: u64) -> (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) {
    let mut r = Rng(ChaCha8Rng::seed_from_u64(seed));
    let (x, y) = (r.pose(0.1), r.pose(1.0));
    let noisy = |r: &mut Rng, m: Isometry3<f64>| {
        let rot = m.rotation * so3::exp(&(r.normal3() * gamma * std::f64::consts::PI));
        let p = m.translation.vector;
        Isometry3::from_parts(Translation3::from(p + p.component_mul(&(r.normal3() * gamma))), rot)
    };
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..n {
        let ai = r.pose(1.2);
        let bi = y.inverse() * ai * x;
        a.push(noisy(&mut r, ai));
        b.push(noisy(&mut r, bi));
    }
    (a, b)
}

/// Benchmarks `f` over a cycle of cases, so that the figure is a mean over problems, not one problem's.
fn cycle<T>(c: &mut Criterion, name: &str, cases: &[T], mut f: impl FnMut(&T)) {
    let mut i = 0;
    c.bench_function(name, |bch| {
        bch.iter(|| {
            i = (i + 1) % cases.len();
            f(black_box(&cases[i]))
        })
    });
}

fn bench(c: &mut Criterion) {
    let thesis = AxybConfig { estimate_translation_weight: false, ..AxybConfig::default() };
    for n in [12, 40] {
        let cases: Vec<_> = (0..20).map(|seed| case(n, 0.1, seed)).collect();
        for (label, cfg) in [("", AxybConfig::default()), ("_fixed_weight", thesis)] {
            cycle(c, &format!("axyb_global{label}_n{n}"), &cases, |(a, b)| {
                black_box(axyb::solve(a, b, Method::Global, &cfg).unwrap());
            });
            cycle(c, &format!("axyb_local{label}_n{n}"), &cases, |(a, b)| {
                black_box(axyb::solve(a, b, Method::Local, &cfg).unwrap());
            });
        }
        cycle(c, &format!("axyb_reduction_n{n}"), &cases, |(a, b)| {
            black_box(Problem::new(a, b, 1.0).unwrap());
        });
        let prepared: Vec<_> =
            cases.iter().map(|(a, b)| (Problem::new(a, b, 1.0).unwrap(), axyb::initial_guess(a, b).unwrap())).collect();
        cycle(c, &format!("axyb_descent_from_guess_n{n}"), &prepared, |(problem, (gx, gy, _))| {
            black_box(problem.descend(gx, gy, &thesis));
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
