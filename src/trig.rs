//! Sine and cosine without the platform's libm: a Taylor series on the argument halved until it is below
//! [`Real::series_angle`], then the double-angle formulas. On a Cortex-M4F the libm `sinf`/`cosf` compute in double
//! precision (soft-float there) and need a large argument reduction; this is smaller and faster, and accurate to
//! about `2ᵏ·ε` for `k` halvings, i.e. `ε·|x|/series_angle` (the angles of this crate are mostly below 2π).

use crate::{c, Real};

/// `(sin x, cos x)`. A non-finite `x` (NaN or infinite) is returned as both, so it stays non-finite.
pub fn sin_cos<T: Real>(x: T) -> (T, T) {
    if !x.is_finite() {
        return (x, x);
    }
    let limit = T::series_angle();
    let mut y = x;
    let mut halvings = 0u32;
    while y.abs() > limit && halvings < 128 {
        y *= c(0.5);
        halvings += 1;
    }
    let y2 = y * y;
    // Through y¹¹/11! and y¹²/12!: the truncation is below rounding for |y| ≤ series_angle.
    let mut s = y
        * (T::one()
            - y2 * (c::<T>(1.0 / 6.0)
                - y2 * (c::<T>(1.0 / 120.0)
                    - y2 * (c::<T>(1.0 / 5040.0) - y2 * (c::<T>(1.0 / 362880.0) - y2 * c::<T>(1.0 / 39916800.0))))));
    let mut co = T::one()
        - y2 * (c::<T>(1.0 / 2.0)
            - y2 * (c::<T>(1.0 / 24.0)
                - y2 * (c::<T>(1.0 / 720.0)
                    - y2 * (c::<T>(1.0 / 40320.0) - y2 * (c::<T>(1.0 / 3628800.0) - y2 * c::<T>(1.0 / 479001600.0))))));
    for _ in 0..halvings {
        let (s2, c2) = (c::<T>(2.0) * s * co, co * co - s * s);
        s = s2;
        co = c2;
    }
    (s, co)
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn matches_the_platform_functions() {
        for i in -4000..=4000 {
            let x = i as f64 * 0.01;
            let (s, c) = sin_cos(x);
            // Error bound ε·|x|/series_angle (0.2 in f64, 0.5 in f32).
            assert!((s - x.sin()).abs() < 1.2e-15 * x.abs().max(1.0), "sin {x}");
            assert!((c - x.cos()).abs() < 1.2e-15 * x.abs().max(1.0), "cos {x}");
            let (s, c) = sin_cos(x as f32);
            assert!((s - (x as f32).sin()).abs() < 5e-7 * (x as f32).abs().max(1.0), "f32 sin {x}");
            assert!((c - (x as f32).cos()).abs() < 5e-7 * (x as f32).abs().max(1.0), "f32 cos {x}");
        }
        assert!(sin_cos(f64::NAN).0.is_nan() && !sin_cos(f32::INFINITY).1.is_finite());
    }
}
