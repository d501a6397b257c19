//! Small dense kernels that the filters call every step: a Cholesky factorisation (for fixed sizes, and in place on
//! any square view) and its solve, written as plain loops that unroll at fixed sizes (nalgebra's general-purpose
//! versions cost several times more at these sizes).

use nalgebra::{Dim, Matrix, SMatrix, StorageMut};

use crate::Real;

/// The lower Cholesky factor `L` with `A = L·Lᵀ`, reading only the lower triangle of `A`; `None` unless `A` is
/// positive definite with finite entries.
pub fn cholesky_lower<T: Real, const N: usize>(a: &SMatrix<T, N, N>) -> Option<SMatrix<T, N, N>> {
    let mut l = *a;
    cholesky_in_place(&mut l).then_some(l)
}

/// [`cholesky_lower`] in place, for any square matrix or view (fixed or run-time size): on success the lower
/// triangle holds `L` and the strict upper triangle is zeroed; false (and the matrix partly overwritten) unless
/// it is positive definite with finite entries.
pub fn cholesky_in_place<T: Real, D: Dim, S: StorageMut<T, D, D>>(a: &mut Matrix<T, D, D, S>) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut d = a[(j, j)];
        for k in 0..j {
            d -= a[(j, k)] * a[(j, k)];
        }
        // Written so that NaN fails too.
        if !(d > T::zero() && d.is_finite()) {
            return false;
        }
        let l_jj = d.sqrt();
        a[(j, j)] = l_jj;
        let inv = T::one() / l_jj;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s -= a[(i, k)] * a[(j, k)];
            }
            a[(i, j)] = s * inv;
        }
        for i in 0..j {
            a[(i, j)] = T::zero();
        }
    }
    true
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

/// `aᵀb` over the shorter of the two, summed in four interleaved partial sums (the products of a long dot product
/// then pipeline instead of waiting on one running sum; the rounding differs from a sequential sum's).
pub(crate) fn dot<T: Real>(a: &[T], b: &[T]) -> T {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut s = [T::zero(); 4];
    let (a4, b4) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (a4.remainder(), b4.remainder());
    for (x, y) in a4.zip(b4) {
        for k in 0..4 {
            s[k] += x[k] * y[k];
        }
    }
    let tail = ra.iter().zip(rb).fold(T::zero(), |acc, (x, y)| acc + *x * *y);
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}
