//! Small dense linear algebra shared by the rt-loop's IK and wrench QP and the worker's QP solver,
//! written out so that it runs in place, without allocation, on preallocated matrices of any
//! nalgebra storage (heap `DMatrix` or fixed-size `SMatrix`), on a leading block of them.

use nalgebra::{Dim, Matrix, RawStorage, RawStorageMut, Vector};

/// A symmetric matrix counts as positive definite when every pivot of its Cholesky factorization
/// is finite and larger than this fraction of one plus its diagonal entry (a relative tolerance:
/// a pivot lost in rounding is not positive).
pub const PIVOT_TOLERANCE: f64 = 1e-14;

/// In-place Cholesky factor `L` (lower triangle) of the leading `k x k` block of the symmetric
/// matrix `a`; the upper triangle and the rest of `a` are left as they were. False if the block is
/// not positive definite ([`PIVOT_TOLERANCE`]) or not finite.
pub fn cholesky_in_place<R: Dim, C: Dim, S: RawStorageMut<f64, R, C>>(a: &mut Matrix<f64, R, C, S>, k: usize) -> bool {
    // Column by column (left-looking): the pivot from row j of L, then the column below it as
    // the original minus one multiple of each earlier column, divided by the pivot. Every inner
    // loop runs down a column, contiguous in nalgebra's column-major storage; each entry's sum is
    // taken in the same order as in the row-by-row form, so the factor is the same to the bit
    // (the active-set solvers built on it take the same steps).
    for j in 0..k {
        let mut s = a[(j, j)];
        for p in 0..j {
            s -= a[(j, p)] * a[(j, p)];
        }
        if !s.is_finite() || s <= PIVOT_TOLERANCE * (1.0 + a[(j, j)].abs()) {
            return false;
        }
        let l = s.sqrt();
        a[(j, j)] = l;
        for p in 0..j {
            let ljp = a[(j, p)];
            for i in (j + 1)..k {
                a[(i, j)] -= a[(i, p)] * ljp;
            }
        }
        for i in (j + 1)..k {
            a[(i, j)] /= l;
        }
    }
    true
}

/// Solves `L L' x = b` in place for the first `k` entries of `b`, `L` the lower triangle of the
/// leading block of `l` (from [`cholesky_in_place`]).
pub fn cholesky_solve<R: Dim, C: Dim, S: RawStorage<f64, R, C>, D: Dim, T: RawStorageMut<f64, D>>(
    l: &Matrix<f64, R, C, S>,
    k: usize,
    b: &mut Vector<f64, D, T>,
) {
    for i in 0..k {
        let mut s = b[i];
        for p in 0..i {
            s -= l[(i, p)] * b[p];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..k).rev() {
        let mut s = b[i];
        for p in (i + 1)..k {
            s -= l[(p, i)] * b[p];
        }
        b[i] = s / l[(i, i)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector, SMatrix, SVector};

    #[test]
    fn it_solves_a_positive_definite_system_and_refuses_an_indefinite_one() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let x = DVector::from_row_slice(&[1.0, -2.0, 0.5]);
        let mut b = &a * &x;
        let mut l = a.clone();
        assert!(cholesky_in_place(&mut l, 3));
        cholesky_solve(&l, 3, &mut b);
        assert!((b - x).norm() < 1e-12);
        let mut indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_in_place(&mut indefinite, 2));
    }

    #[test]
    fn a_leading_block_of_a_fixed_size_matrix_is_factorized_alone() {
        // The 2x2 block is positive definite; the rest (which makes the whole matrix indefinite)
        // is neither read nor written.
        let mut a = SMatrix::<f64, 3, 3>::new(2.0, 1.0, 0.0, 1.0, 2.0, 7.0, 0.0, 7.0, -50.0);
        let original = a;
        assert!(!cholesky_in_place(&mut a.clone(), 3));
        assert!(cholesky_in_place(&mut a, 2));
        assert_eq!(a.column(2), original.column(2));
        assert_eq!(a[(2, 0)], 0.0);
        assert_eq!(a[(2, 1)], 7.0);
        let mut b = SVector::<f64, 3>::new(3.0, 3.0, 5.0);
        cholesky_solve(&a, 2, &mut b);
        assert!((b[0] - 1.0).abs() < 1e-12 && (b[1] - 1.0).abs() < 1e-12);
        assert_eq!(b[2], 5.0);
    }

    #[test]
    fn singular_and_non_finite_matrices_are_not_positive_definite() {
        // Rank one: the second pivot is rounding noise, not a positive number.
        let v = DVector::from_row_slice(&[1.0, 1.0 / 3.0]);
        assert!(!cholesky_in_place(&mut (&v * v.transpose()), 2));
        assert!(!cholesky_in_place(&mut DMatrix::from_row_slice(1, 1, &[f64::NAN]), 1));
        assert!(!cholesky_in_place(&mut DMatrix::from_row_slice(1, 1, &[f64::INFINITY]), 1));
        assert!(!cholesky_in_place(&mut DMatrix::from_row_slice(1, 1, &[0.0]), 1));
        assert!(cholesky_in_place(&mut DMatrix::from_row_slice(1, 1, &[1e-12]), 1));
    }
}
