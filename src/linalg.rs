//! Small dense kernels for fixed sizes that the filters call every step: a Cholesky factorisation and its solve,
//! written as plain loops over const-generic sizes so that they unroll (nalgebra's general-purpose versions cost
//! several times more at these sizes).

use nalgebra::SMatrix;

use crate::Real;

/// The lower Cholesky factor `L` with `A = L·Lᵀ`, reading only the lower triangle of `A`; `None` unless `A` is
/// positive definite with finite entries.
pub fn cholesky_lower<T: Real, const N: usize>(a: &SMatrix<T, N, N>) -> Option<SMatrix<T, N, N>> {
    let mut l = SMatrix::<T, N, N>::zeros();
    for j in 0..N {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        // Written so that NaN fails too.
        if !(d > T::zero() && d.is_finite()) {
            return None;
        }
        let l_jj = d.sqrt();
        l[(j, j)] = l_jj;
        let inv = T::one() / l_jj;
        for i in (j + 1)..N {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s * inv;
        }
    }
    Some(l)
}

/// Solves `L·Lᵀ·X = B` for `X` given the lower Cholesky factor `L`.
pub fn cholesky_solve<T: Real, const N: usize, const C: usize>(
    l: &SMatrix<T, N, N>,
    b: &SMatrix<T, N, C>,
) -> SMatrix<T, N, C> {
    let mut x = *b;
    for col in 0..C {
        // Forward substitution L·y = b.
        for i in 0..N {
            let mut s = x[(i, col)];
            for k in 0..i {
                s -= l[(i, k)] * x[(k, col)];
            }
            x[(i, col)] = s / l[(i, i)];
        }
        // Back substitution Lᵀ·x = y.
        for i in (0..N).rev() {
            let mut s = x[(i, col)];
            for k in (i + 1)..N {
                s -= l[(k, i)] * x[(k, col)];
            }
            x[(i, col)] = s / l[(i, i)];
        }
    }
    x
}
