//! The checks on a covariance given in a file (square, finite, symmetric, positive
//! semi-definite), shared by the rod file's stiffness covariance, the mounting's sensor
//! noise and the uncertainty propagation. A leaf: it depends on nothing else of the crate.

use nalgebra::{DMatrix, SymmetricEigen};

/// Relative tolerance of the symmetry check: `|a_ij - a_ji| <= SYMMETRY_TOLERANCE max|a|`
/// (a matrix written in decimal keeps its symmetry far better than this).
pub const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Relative tolerance of the semi-definiteness check: the smallest eigenvalue may be
/// as low as `-PSD_TOLERANCE` times the largest (round-off of a singular matrix).
pub const PSD_TOLERANCE: f64 = 1e-9;

/// A 6 x 6 matrix as rows (a wrench covariance: rows and columns `fx, fy, fz, mx, my, mz`).
pub type Matrix6 = [[f64; 6]; 6];

/// The covariance with these standard deviations on its diagonal, zero elsewhere.
pub fn diagonal(sigma: [f64; 6]) -> Matrix6 {
    let mut m = [[0.0; 6]; 6];
    for i in 0..6 {
        m[i][i] = sigma[i] * sigma[i];
    }
    m
}

/// What is wrong with a covariance matrix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CovarianceProblem {
    /// Not `n` rows of `n` numbers.
    #[error("{rows} rows, row lengths {row_lengths:?}; expected {expected} rows of {expected} numbers")]
    Shape {
        /// Rows found.
        rows: usize,
        /// Length of each row.
        row_lengths: Vec<usize>,
        /// Rows (and columns) expected.
        expected: usize,
    },
    /// An entry is NaN or infinite.
    #[error("entry [{row}][{col}] = {value} is not finite")]
    NonFinite {
        /// Row, 0-based.
        row: usize,
        /// Column, 0-based.
        col: usize,
        /// The value.
        value: f64,
    },
    /// `a_ij != a_ji`.
    #[error("not symmetric: [{row}][{col}] = {a} but [{col}][{row}] = {b}")]
    NotSymmetric {
        /// Row, 0-based.
        row: usize,
        /// Column, 0-based.
        col: usize,
        /// `a_ij`.
        a: f64,
        /// `a_ji`.
        b: f64,
    },
    /// A negative eigenvalue: no distribution has this covariance.
    #[error("not positive semi-definite: eigenvalue {eigenvalue:e} (the largest is {largest:e})")]
    NotPositiveSemiDefinite {
        /// The smallest eigenvalue.
        eigenvalue: f64,
        /// The largest eigenvalue.
        largest: f64,
    },
}

/// Checks that `rows` is an `n x n` symmetric positive semi-definite matrix of finite numbers.
pub fn check_covariance(rows: &[Vec<f64>], n: usize) -> Result<(), CovarianceProblem> {
    if rows.len() != n || rows.iter().any(|r| r.len() != n) {
        return Err(CovarianceProblem::Shape {
            rows: rows.len(),
            row_lengths: rows.iter().map(Vec::len).collect(),
            expected: n,
        });
    }
    to_matrix(rows).map(|_| ())
}

/// [`check_covariance`] for a 6 x 6 array.
pub fn check_covariance6(m: &Matrix6) -> Result<(), CovarianceProblem> {
    let rows: Vec<Vec<f64>> = m.iter().map(|r| r.to_vec()).collect();
    check_covariance(&rows, 6)
}

/// The checked matrix (square rows assumed), symmetrised.
#[allow(clippy::needless_range_loop)] // indices as in the matrix formulas
pub(crate) fn to_matrix(rows: &[Vec<f64>]) -> Result<DMatrix<f64>, CovarianceProblem> {
    let n = rows.len();
    for (i, r) in rows.iter().enumerate() {
        for (j, v) in r.iter().enumerate() {
            if !v.is_finite() {
                return Err(CovarianceProblem::NonFinite {
                    row: i,
                    col: j,
                    value: *v,
                });
            }
        }
    }
    let scale = rows.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    for i in 0..n {
        for j in 0..i {
            let (a, b) = (rows[i][j], rows[j][i]);
            if (a - b).abs() > SYMMETRY_TOLERANCE * scale {
                return Err(CovarianceProblem::NotSymmetric { row: i, col: j, a, b });
            }
        }
    }
    let m = DMatrix::from_fn(n, n, |i, j| 0.5 * (rows[i][j] + rows[j][i]));
    if n > 0 {
        let eig = SymmetricEigen::new(m.clone());
        let largest = eig.eigenvalues.max();
        let smallest = eig.eigenvalues.min();
        if smallest < -PSD_TOLERANCE * largest.max(0.0) || (largest <= 0.0 && smallest < 0.0) {
            return Err(CovarianceProblem::NotPositiveSemiDefinite {
                eigenvalue: smallest,
                largest,
            });
        }
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariance_checks_name_the_problem() {
        let ok = vec![vec![1.0, 0.5], vec![0.5, 1.0]];
        assert!(check_covariance(&ok, 2).is_ok());
        assert!(matches!(
            check_covariance(&ok, 3),
            Err(CovarianceProblem::Shape { expected: 3, .. })
        ));
        let asym = vec![vec![1.0, 0.5], vec![0.4, 1.0]];
        let e = check_covariance(&asym, 2).unwrap_err();
        assert!(e.to_string().contains("not symmetric"), "{e}");
        let indefinite = vec![vec![1.0, 2.0], vec![2.0, 1.0]];
        let e = check_covariance(&indefinite, 2).unwrap_err();
        assert!(e.to_string().contains("not positive semi-definite"), "{e}");
        let nan = vec![vec![1.0, f64::NAN], vec![f64::NAN, 1.0]];
        assert!(matches!(
            check_covariance(&nan, 2),
            Err(CovarianceProblem::NonFinite { row: 0, col: 1, .. })
        ));
        // Singular but semi-definite is fine: a sensor with one noise-free axis.
        let singular = vec![vec![1.0, 1.0], vec![1.0, 1.0]];
        assert!(check_covariance(&singular, 2).is_ok());
    }
}
