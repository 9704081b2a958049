//! Small dense-matrix helpers of the uncertainty propagation: the square root of a
//! checked covariance (offline, nalgebra), and the largest eigenvalue of a symmetric
//! 3 x 3 (per sample, closed form, no allocation).

use glam::DMat3;
use nalgebra::{DMatrix, SymmetricEigen};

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
    use crate::covariance::to_matrix;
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
    fn a_singular_covariance_has_fewer_columns() {
        // Singular but semi-definite: a sensor with one noise-free axis.
        let singular = vec![vec![1.0, 1.0], vec![1.0, 1.0]];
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
