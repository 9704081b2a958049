//! Linear least squares of a stiffness profile from full shapes (chain convention),
//! and the statistics shared with the forward fits: column-scaled conditioning and
//! cluster-robust (sandwich) covariance.

use nalgebra::{DMatrix, DVector};

use super::joint::{JointGeometry, all_geometry};
use super::{
    Component, ComponentFit, FitResiduals, IdentifyError, IdentifySettings, NotIdentifiable, ProfileFit, ProfileModel,
    ShapeSample, StiffnessEstimate, outliers,
};
use crate::rod::Rod;

/// `max / min` of singular values (infinite when one is zero, 1 for none).
pub(super) fn condition(sv: &[f64]) -> f64 {
    let max = sv.iter().copied().fold(0.0, f64::max);
    let min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    if sv.is_empty() {
        1.0
    } else if min > 0.0 {
        max / min
    } else {
        f64::INFINITY
    }
}

/// Column norms of `x` and the singular values of `x` with unit columns.
pub(super) fn scaled_singular_values(x: &DMatrix<f64>) -> (DVector<f64>, Vec<f64>) {
    let norms = DVector::from_iterator(x.ncols(), x.column_iter().map(|c| c.norm()));
    if x.ncols() == 0 {
        return (norms, Vec::new());
    }
    let mut scaled = x.clone();
    for (mut c, n) in scaled.column_iter_mut().zip(norms.iter()) {
        if *n > 0.0 {
            c /= *n;
        }
    }
    (norms, scaled.singular_values().iter().copied().collect())
}

/// `(X^T X)^-1` by the SVD of the column-scaled `X` (full column rank assumed: the
/// caller has checked the condition number).
pub(super) fn normal_inverse(x: &DMatrix<f64>, norms: &DVector<f64>) -> DMatrix<f64> {
    let mut scaled = x.clone();
    for (mut c, n) in scaled.column_iter_mut().zip(norms.iter()) {
        c /= *n;
    }
    let svd = scaled.svd(false, true);
    let v_t = svd.v_t.expect("asked for V^T");
    let p = x.ncols();
    let mut inv = DMatrix::zeros(p, p);
    for (k, s) in svd.singular_values.iter().enumerate() {
        let v = v_t.row(k).transpose();
        inv += &v * v.transpose() / (s * s);
    }
    // Undo the column scaling: (D^-1 S^T S D^-1)^-1 = D^-1 (S^T S)^-1 D^-1.
    DMatrix::from_fn(p, p, |i, j| inv[(i, j)] / (norms[i] * norms[j]))
}

/// Cluster-robust covariance `B M B` of a least-squares solution, `B = (X^T X)^-1`,
/// `M = sum_g (X_g^T e_g)(X_g^T e_g)^T` over the clusters (row ranges, one per sample),
/// with the small-sample factor `G/(G-1) (N-1)/(N-p)`. `None` with fewer than two clusters.
pub(super) fn sandwich(
    x: &DMatrix<f64>,
    e: &DVector<f64>,
    bread: &DMatrix<f64>,
    clusters: &[(usize, usize)],
) -> Option<DMatrix<f64>> {
    let g = clusters.len();
    let (n, p) = (x.nrows(), x.ncols());
    if g < 2 || n <= p {
        return None;
    }
    let mut meat = DMatrix::zeros(p, p);
    for &(start, end) in clusters {
        let xg = x.rows(start, end - start);
        let score = xg.transpose() * e.rows(start, end - start);
        meat += &score * score.transpose();
    }
    let factor = g as f64 / (g - 1) as f64 * (n - 1) as f64 / (n - p) as f64;
    Some(bread * meat * bread * factor)
}

/// Fits a stiffness profile to full shapes in the chain convention: for every sample,
/// joint `i` and component `c`, `(F_i^T tau_i)_c = k_c(s_i) theta_i,c / l` with
/// `k_c(u) = sum_j p_c,j phi_j(u)` ([`ProfileModel::basis`]): linear in the parameters,
/// one weighted least-squares problem per component. Exact on shapes of
/// [`crate::Scheme::Chain`]; first order in `1/n` on shapes of the continuous rod
/// (see the module doc). `rod` gives length, weight and intrinsic strain.
pub fn profile_from_shapes(
    rod: &Rod,
    samples: &[ShapeSample],
    model: ProfileModel,
    settings: &IdentifySettings,
) -> Result<ProfileFit, IdentifyError> {
    settings.validate()?;
    model.validate()?;
    let geometry = all_geometry(rod, samples)?;
    let weights: Vec<f64> = samples.iter().map(|s| s.weight).collect();
    let all: Vec<usize> = (0..samples.len()).collect();
    let (fit, per_sample) = fit_subset(rod, &geometry, &weights, &all, model, settings);
    let Some(z) = settings.outlier_threshold else {
        return Ok(fit);
    };
    let rejected = outliers(&per_sample, z);
    if rejected.is_empty() {
        return Ok(fit);
    }
    let kept: Vec<usize> = all.into_iter().filter(|i| !rejected.contains(i)).collect();
    let (mut fit, _) = fit_subset(rod, &geometry, &weights, &kept, model, settings);
    fit.rejected = rejected;
    Ok(fit)
}

/// The fit on the samples `use_samples`; also each of them's RMS moment residual.
fn fit_subset(
    rod: &Rod,
    geometry: &[Vec<JointGeometry>],
    weights: &[f64],
    use_samples: &[usize],
    model: ProfileModel,
    settings: &IdentifySettings,
) -> (ProfileFit, Vec<f64>) {
    let n = geometry[0].len();
    let m = model.parameter_count();
    let subset = Subset {
        geometry,
        weights,
        use_samples,
        model,
        settings,
        n,
        l: rod.length / n as f64,
        clusters: (0..use_samples.len()).map(|k| (k * n, (k + 1) * n)).collect(),
    };
    let mut phi = vec![0.0; m];
    let mut totals = Totals {
        sum_sq: vec![0.0; use_samples.len()],
        total_sq: 0.0,
        total_rows: 0,
        all_singular_values: Vec::new(),
        covariance: vec![vec![0.0; 3 * m]; 3 * m],
        any_covariance: false,
    };
    let components = Component::ALL.map(|c| subset.fit_component(c, &mut phi, &mut totals));
    let condition_number = (!totals.all_singular_values.is_empty()).then(|| condition(&totals.all_singular_values));
    let per_sample: Vec<f64> = totals.sum_sq.iter().map(|s| (s / (3 * n) as f64).sqrt()).collect();
    let fit = ProfileFit {
        stretch: None,
        model,
        components,
        condition_number,
        residuals: FitResiduals {
            rms_moment: (totals.total_rows > 0).then(|| (totals.total_sq / totals.total_rows as f64).sqrt()),
            ..FitResiduals::default()
        },
        samples: use_samples.len(),
        rejected: Vec::new(),
        evaluations: 0,
        converged: true,
        covariance: totals.any_covariance.then_some(totals.covariance),
    };
    (fit, per_sample)
}

/// One subset's problem: per component, the local moments at the joints against their
/// strains times the profile's basis, weighted.
struct Subset<'a> {
    geometry: &'a [Vec<JointGeometry>],
    weights: &'a [f64],
    use_samples: &'a [usize],
    model: ProfileModel,
    settings: &'a IdentifySettings,
    /// Joints per sample.
    n: usize,
    /// Joint spacing, m.
    l: f64,
    /// Each sample's rows: the clusters of the sandwich covariance.
    clusters: Vec<(usize, usize)>,
}

/// What the components' fits add up to. The components are separate problems: the whole
/// design is block diagonal, its singular values are those of the blocks.
struct Totals {
    /// Per sample of the subset, its squared residuals (unweighted).
    sum_sq: Vec<f64>,
    total_sq: f64,
    total_rows: usize,
    all_singular_values: Vec<f64>,
    /// The `3 m x 3 m` covariance of every parameter (zero where not identified).
    covariance: Vec<Vec<f64>>,
    any_covariance: bool,
}

impl Subset<'_> {
    /// Component `c`'s fit: its parameters identified (with their standard errors) or why
    /// not, adding its residuals, singular values and covariance to `totals`. `phi` is room
    /// for the basis.
    fn fit_component(&self, c: Component, phi: &mut [f64], totals: &mut Totals) -> ComponentFit {
        let ci = c.index();
        let m = self.model.parameter_count();
        let (x, y, support) = self.design(ci, phi);
        let mut parameters: Vec<Option<StiffnessEstimate>> = vec![None; m];
        let kept = self.kept_by_strain(&x, &support, &mut parameters);
        let mut condition_number = None;
        if !kept.is_empty() {
            condition_number = Some(self.solve(ci, (&x, &y), &kept, &mut parameters, totals));
        }
        ComponentFit {
            component: c,
            parameters: parameters
                .into_iter()
                .map(|p| p.expect("every parameter decided"))
                .collect(),
            condition_number,
        }
    }

    /// Component `ci`'s weighted design and right-hand side, and per column the sum of
    /// w phi_j^2: the RMS strain seen by parameter j.
    fn design(&self, ci: usize, phi: &mut [f64]) -> (DMatrix<f64>, DVector<f64>, Vec<f64>) {
        let (n, m) = (self.n, self.model.parameter_count());
        let rows = self.use_samples.len() * n;
        let mut x = DMatrix::zeros(rows, m);
        let mut y = DVector::zeros(rows);
        let mut support = vec![0.0; m];
        for (k, &s) in self.use_samples.iter().enumerate() {
            let sw = self.weights[s].sqrt();
            for (i, g) in self.geometry[s].iter().enumerate() {
                self.model.basis(i as f64 / n as f64, phi);
                let r = k * n + i;
                for j in 0..m {
                    x[(r, j)] = sw * phi[j] * g.angles[ci] / self.l;
                    support[j] += self.weights[s] * phi[j] * phi[j];
                }
                y[r] = sw * g.moment[ci];
            }
        }
        (x, y, support)
    }

    /// The columns whose RMS strain reaches `min_strain`; the others are decided here, not
    /// identifiable.
    fn kept_by_strain(
        &self,
        x: &DMatrix<f64>,
        support: &[f64],
        parameters: &mut [Option<StiffnessEstimate>],
    ) -> Vec<usize> {
        let min_strain = self.settings.min_strain;
        let mut kept = Vec::new();
        for j in 0..support.len() {
            let rms_strain = if support[j] > 0.0 {
                x.column(j).norm() / support[j].sqrt()
            } else {
                0.0
            };
            if rms_strain >= min_strain {
                kept.push(j);
            } else {
                parameters[j] = Some(StiffnessEstimate::NotIdentifiable(NotIdentifiable::SmallStrain {
                    rms_strain,
                    min_strain,
                }));
            }
        }
        kept
    }

    /// Least squares on the `kept` columns of `(x, y)`, unless ill-conditioned: decides
    /// their parameters and adds to `totals`; returns the condition number.
    fn solve(
        &self,
        ci: usize,
        (x, y): (&DMatrix<f64>, &DVector<f64>),
        kept: &[usize],
        parameters: &mut [Option<StiffnessEstimate>],
        totals: &mut Totals,
    ) -> f64 {
        let (n, m) = (self.n, self.model.parameter_count());
        let max_condition = self.settings.max_condition;
        let xk = x.select_columns(kept);
        let (norms, sv) = scaled_singular_values(&xk);
        let cond = condition(&sv);
        if cond.is_nan() || cond > max_condition {
            for &j in kept {
                parameters[j] = Some(StiffnessEstimate::NotIdentifiable(NotIdentifiable::IllConditioned {
                    condition_number: cond,
                    max_condition,
                }));
            }
            return cond;
        }
        let bread = normal_inverse(&xk, &norms);
        let beta = &bread * (xk.transpose() * y);
        let e = y - &xk * &beta;
        let cov = sandwich(&xk, &e, &bread, &self.clusters);
        if let Some(cov) = &cov {
            totals.any_covariance = true;
            for (qa, &a) in kept.iter().enumerate() {
                for (qb, &b) in kept.iter().enumerate() {
                    totals.covariance[ci * m + a][ci * m + b] = cov[(qa, qb)];
                }
            }
        }
        for (q, &j) in kept.iter().enumerate() {
            parameters[j] = Some(StiffnessEstimate::Identified {
                value: beta[q],
                std_error: cov.as_ref().map(|c| c[(q, q)].max(0.0).sqrt()),
            });
        }
        for (k, &s) in self.use_samples.iter().enumerate() {
            let part = e.rows(k * n, n).norm_squared() / self.weights[s];
            totals.sum_sq[k] += part;
            totals.total_sq += part;
        }
        totals.total_rows += self.use_samples.len() * n;
        totals.all_singular_values.extend(sv);
        cond
    }
}
