//! Small dense linear algebra shared by the rt-loop's IK and the worker's QP solver, written out so
//! that it runs in place, without allocation, on preallocated matrices.

use nalgebra::{DMatrix, DVector};

/// In-place Cholesky factor `L` (lower triangle) of a symmetric positive definite matrix; the
/// upper triangle is left as it was. False if the matrix is not positive definite (or not
/// finite).
pub fn cholesky_in_place(a: &mut DMatrix<f64>) -> bool {
    let n = a.nrows();
    for j in 0..n {
        let mut s = a[(j, j)];
        for p in 0..j {
            s -= a[(j, p)] * a[(j, p)];
        }
        if s <= 0.0 || !s.is_finite() {
            return false;
        }
        let l = s.sqrt();
        a[(j, j)] = l;
        for i in (j + 1)..n {
            let mut s = a[(i, j)];
            for p in 0..j {
                s -= a[(i, p)] * a[(j, p)];
            }
            a[(i, j)] = s / l;
        }
    }
    true
}

/// Solves `L L' x = b` in place, `L` the lower triangle of `l` (from [`cholesky_in_place`]).
pub fn cholesky_solve(l: &DMatrix<f64>, b: &mut DVector<f64>) {
    let n = l.nrows();
    for i in 0..n {
        let mut s = b[i];
        for p in 0..i {
            s -= l[(i, p)] * b[p];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for p in (i + 1)..n {
            s -= l[(p, i)] * b[p];
        }
        b[i] = s / l[(i, i)];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn it_solves_a_positive_definite_system_and_refuses_an_indefinite_one() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let x = DVector::from_row_slice(&[1.0, -2.0, 0.5]);
        let mut b = &a * &x;
        let mut l = a.clone();
        assert!(cholesky_in_place(&mut l));
        cholesky_solve(&l, &mut b);
        assert!((b - x).norm() < 1e-12);
        let mut indefinite = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(!cholesky_in_place(&mut indefinite));
    }
}
