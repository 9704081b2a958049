//! Small dense-matrix helpers of the uncertainty propagation: the checks on a
//! covariance given in a file, its square root (offline, nalgebra), and the largest
//! eigenvalue of a symmetric 3 x 3 (per sample, closed form, no allocation).

use glam::DMat3;
use nalgebra::{DMatrix, SymmetricEigen};

/// Relative tolerance of the symmetry check: `|a_ij - a_ji| <= SYMMETRY_TOLERANCE max|a|`
/// (a matrix written in decimal keeps its symmetry far better than this).
pub const SYMMETRY_TOLERANCE: f64 = 1e-9;

/// Relative tolerance of the semi-definiteness check: the smallest eigenvalue may be
/// as low as `-PSD_TOLERANCE` times the largest (round-off of a singular matrix).
pub const PSD_TOLERANCE: f64 = 1e-9;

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
pub fn check_covariance6(m: &[[f64; 6]; 6]) -> Result<(), CovarianceProblem> {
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

/// Columns `s_i` with `sum_i s_i s_i^T = m` (m symmetric PSD): `sqrt(lambda_i) v_i` for
/// the eigenpairs of `m` whose eigenvalue is above round-off (`1e-14` of the largest);
/// a singular covariance gives fewer columns than its size.
pub(crate) fn square_root_columns(m: &DMatrix<f64>) -> Vec<Vec<f64>> {
    if m.nrows() == 0 {
        return Vec::new();
    }
    let eig = SymmetricEigen::new(m.clone());
    let largest = eig.eigenvalues.max();
    if largest <= 0.0 {
        return Vec::new();
    }
    (0..m.nrows())
        .filter(|&i| eig.eigenvalues[i] > 1e-14 * largest)
        .map(|i| {
            let s = eig.eigenvalues[i].sqrt();
            eig.eigenvectors.column(i).iter().map(|v| v * s).collect()
        })
        .collect()
}

/// The largest eigenvalue of a symmetric 3 x 3 matrix, in closed form (the
/// trigonometric solution of the characteristic cubic). No allocation.
pub fn largest_eigenvalue(a: &DMat3) -> f64 {
    let (a00, a11, a22) = (a.x_axis.x, a.y_axis.y, a.z_axis.z);
    let (a01, a02, a12) = (
        0.5 * (a.y_axis.x + a.x_axis.y),
        0.5 * (a.z_axis.x + a.x_axis.z),
        0.5 * (a.z_axis.y + a.y_axis.z),
    );
    let p1 = a01 * a01 + a02 * a02 + a12 * a12;
    if p1 == 0.0 {
        return a00.max(a11).max(a22);
    }
    let q = (a00 + a11 + a22) / 3.0;
    let p2 = (a00 - q).powi(2) + (a11 - q).powi(2) + (a22 - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p == 0.0 {
        return q;
    }
    let (b00, b11, b22) = ((a00 - q) / p, (a11 - q) / p, (a22 - q) / p);
    let (b01, b02, b12) = (a01 / p, a02 / p, a12 / p);
    let det = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02);
    let r = (0.5 * det).clamp(-1.0, 1.0);
    q + 2.0 * p * (r.acos() / 3.0).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn largest_eigenvalue_matches_nalgebra() {
        let cases = [
            DMat3::from_cols(
                DVec3::new(2.0, 0.3, -0.1),
                DVec3::new(0.3, 1.0, 0.5),
                DVec3::new(-0.1, 0.5, 4.0),
            ),
            DMat3::from_diagonal(DVec3::new(1e-12, 3e-12, 2e-12)),
            DMat3::from_cols(DVec3::splat(1.0), DVec3::splat(1.0), DVec3::splat(1.0)),
            DMat3::ZERO,
        ];
        for a in cases {
            let m = DMatrix::from_fn(3, 3, |i, j| a.col(j)[i]);
            let want = SymmetricEigen::new(m).eigenvalues.max();
            let got = largest_eigenvalue(&a);
            assert!((got - want).abs() <= 1e-14 * want.abs().max(1e-300), "{got} vs {want}");
        }
    }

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
        assert_eq!(square_root_columns(&to_matrix(&singular).unwrap()).len(), 1);
    }

    #[test]
    fn square_root_columns_rebuild_the_matrix() {
        let rows = vec![vec![4.0, 1.0, 0.5], vec![1.0, 3.0, -0.2], vec![0.5, -0.2, 2.0]];
        let m = to_matrix(&rows).unwrap();
        let cols = square_root_columns(&m);
        for i in 0..3 {
            for j in 0..3 {
                let sum: f64 = cols.iter().map(|c| c[i] * c[j]).sum();
                assert!((sum - rows[i][j]).abs() < 1e-14, "{i}{j}: {sum}");
            }
        }
    }
}
