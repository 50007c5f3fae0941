//! Small dense linear algebra shared by the rt-loop's IK and wrench QP and the worker's QP solver,
//! written out so that it runs in place, without allocation, on preallocated matrices of any
//! nalgebra storage (heap `DMatrix` or fixed-size `SMatrix`), on a leading block of them.

use nalgebra::{Dim, IsContiguous, Matrix, RawStorage, RawStorageMut, Vector};

/// A symmetric matrix counts as positive definite when every pivot of its Cholesky factorization
/// is finite and larger than this fraction of one plus its diagonal entry (a relative tolerance:
/// a pivot lost in rounding is not positive).
pub const PIVOT_TOLERANCE: f64 = 1e-14;

/// In-place Cholesky factor `L` (lower triangle) of the leading `k x k` block of the symmetric
/// matrix `a`; the upper triangle and the rest of `a` are left as they were. False if the block is
/// not positive definite ([`PIVOT_TOLERANCE`]) or not finite.
pub fn cholesky_in_place<R: Dim, C: Dim, S: RawStorageMut<f64, R, C> + IsContiguous>(
    a: &mut Matrix<f64, R, C, S>,
    k: usize,
) -> bool {
    // Column by column (left-looking): the pivot from row j of L, then the column below it as
    // the original minus one multiple of each earlier column, divided by the pivot. Every inner
    // loop runs down a column, contiguous in nalgebra's column-major storage, on slices (no index
    // checks in the loop, so it vectorises); each entry's sum is taken in the same order as in the
    // row-by-row form, so the factor is the same to the bit (the active-set solvers built on it
    // take the same steps).
    let rows = a.nrows();
    debug_assert!(k <= rows && k <= a.ncols());
    let data = a.as_mut_slice();
    for j in 0..k {
        let (done, rest) = data.split_at_mut(j * rows);
        let column = &mut rest[..rows];
        let mut s = column[j];
        for p in 0..j {
            let ljp = done[p * rows + j];
            s -= ljp * ljp;
        }
        if !s.is_finite() || s <= PIVOT_TOLERANCE * (1.0 + column[j].abs()) {
            return false;
        }
        let l = s.sqrt();
        column[j] = l;
        let below = &mut column[j + 1..k];
        // The earlier columns four at a time: each entry still takes its subtractions in column
        // order, with a quarter of the loops' overhead and of the entry's loads and stores.
        let earlier = |p: usize| (&done[p * rows + j + 1..p * rows + k], done[p * rows + j]);
        let mut p = 0;
        while p + 4 <= j {
            let [(c0, l0), (c1, l1), (c2, l2), (c3, l3)] = [earlier(p), earlier(p + 1), earlier(p + 2), earlier(p + 3)];
            for ((((x, y0), y1), y2), y3) in below.iter_mut().zip(c0).zip(c1).zip(c2).zip(c3) {
                *x = (((*x - y0 * l0) - y1 * l1) - y2 * l2) - y3 * l3;
            }
            p += 4;
        }
        for p in p..j {
            let (c, ljp) = earlier(p);
            for (x, &y) in below.iter_mut().zip(c) {
                *x -= y * ljp;
            }
        }
        for x in below {
            *x /= l;
        }
    }
    true
}

/// Solves `L L' x = b` in place for the first `k` entries of `b`, `L` the lower triangle of the
/// leading block of `l` (from [`cholesky_in_place`]).
pub fn cholesky_solve<
    R: Dim,
    C: Dim,
    S: RawStorage<f64, R, C> + IsContiguous,
    D: Dim,
    T: RawStorageMut<f64, D> + IsContiguous,
>(
    l: &Matrix<f64, R, C, S>,
    k: usize,
    b: &mut Vector<f64, D, T>,
) {
    let rows = l.nrows();
    let l = l.as_slice();
    let b = &mut b.as_mut_slice()[..k];
    // Forward, by columns: entry i still sees b[i] - l[i,0] b[0] - l[i,1] b[1] - ... in that
    // order, then the division, as the row-by-row form takes it.
    for p in 0..k {
        let column = &l[p * rows..p * rows + k];
        let bp = b[p] / column[p];
        b[p] = bp;
        for (x, &y) in b[p + 1..].iter_mut().zip(&column[p + 1..]) {
            *x -= y * bp;
        }
    }
    // Backward: row i of L' is column i of L, contiguous.
    for i in (0..k).rev() {
        let column = &l[i * rows..i * rows + k];
        let mut s = b[i];
        for (&y, &x) in column[i + 1..].iter().zip(&b[i + 1..]) {
            s -= y * x;
        }
        b[i] = s / column[i];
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
