//! Forward-map fits: Levenberg-Marquardt over the `rk4` map of the continuous rod,
//! in `ln k` (positive by construction, scale-free), from full shapes, tip poses or
//! centreline markers. This is the only file that touches `levenberg-marquardt`.

use std::cell::{Cell, RefCell};

use glam::{DMat3, DVec3};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra as lm;
use nalgebra::{DMatrix, DVector};

use super::actuation::GainLayout;
use super::linear::{condition, normal_inverse, sandwich, scaled_singular_values};
use super::residuals::{interpolate_positions, rotation_vector};
use super::{
    Component, ComponentFit, FitResiduals, IdentifyError, IdentifySettings, MarkerSample, NotIdentifiable, ProfileFit,
    ProfileModel, ShapeSample, StiffnessEstimate, TipSample, check_wrench_weight, outliers,
};
use crate::estimator::Estimator;
use crate::rod::{Profile, Rod};
use crate::scheme::Scheme;
use crate::wrench::BaseWrench;

/// Relative step of the central differences in `ln k`.
const DIFFERENCE_STEP: f64 = 1e-5;

/// The residual of every row for a trial step where the forward map failed.
const REJECTED_STEP_RESIDUAL: f64 = 1e12;

/// Largest accepted `|R^T R - I|` of a measured tip frame.
use crate::shape::{MEASURED_ROTATION_TOLERANCE as ORTHONORMALITY_TOLERANCE, orthonormality_error};

/// What a forward fit is fitted to.
#[derive(Clone, Copy, Debug)]
pub enum Observations<'a> {
    /// Full shapes (positions and frames at evenly spaced points); all the same size.
    Shapes(&'a [ShapeSample]),
    /// Tip poses (position, and the frame when the tracker gives it).
    Tips(&'a [TipSample]),
    /// Centreline marker positions: bending only, twist is not identified.
    Markers {
        /// Arc length of each marker from the base, m, increasing, in `(0, L]`.
        arc_lengths: &'a [f64],
        /// The samples, each with one position per marker.
        samples: &'a [MarkerSample],
    },
}

impl Observations<'_> {
    fn len(&self) -> usize {
        match self {
            Observations::Shapes(s) => s.len(),
            Observations::Tips(s) => s.len(),
            Observations::Markers { samples, .. } => samples.len(),
        }
    }

    fn wrench(&self, i: usize) -> (BaseWrench, f64) {
        match self {
            Observations::Shapes(s) => (s[i].wrench, s[i].weight),
            Observations::Tips(s) => (s[i].wrench, s[i].weight),
            Observations::Markers { samples, .. } => (samples[i].wrench, samples[i].weight),
        }
    }
}

/// How far a running fit has got, for a progress display.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Forward-map evaluations of the whole sample set so far (Jacobian columns included).
    pub evaluations: usize,
    /// The budget ([`IdentifySettings::max_evaluations`], Jacobians not counted).
    pub max_evaluations: usize,
    /// Current sum of squared normalised residuals.
    pub cost: f64,
}

/// A first guess of the bending stiffness (N·m²) from tip or marker data, by the
/// small-deflection formula on the straight rod (`w(s) = int_0^s (s - x) m_perp(x) dx / k`,
/// tip angle `int_0^L m_perp dx / k`). Within a factor of about two for deflections up
/// to half the length: good enough to start [`profile_by_forward_fit`] (which works in
/// `ln k`). `None` when the data show no deflection.
pub fn rough_stiffness(rod: &Rod, observations: &Observations) -> Option<f64> {
    const STEPS: usize = 64;
    let l = rod.length;
    // Integrals of the straight rod's bending moment up to s: int (s - x) m_perp(x) dx and int m_perp.
    let integrals = |w: &BaseWrench, s: f64| -> (f64, f64) {
        let h = s / STEPS as f64;
        let (mut deflection, mut angle) = (glam::DVec2::ZERO, glam::DVec2::ZERO);
        for i in 0..=STEPS {
            let x = i as f64 * h;
            let c = if i == 0 || i == STEPS { 0.5 } else { 1.0 };
            let m = w.moment - (DVec3::X * x).cross(w.force);
            let perp = glam::DVec2::new(m.y, m.z);
            deflection += perp * ((s - x) * c * h);
            angle += perp * (c * h);
        }
        (deflection.length(), angle.length())
    };
    // c = 1/k by least squares over (predicted per unit compliance, measured) pairs.
    let (mut pm, mut pp) = (0.0, 0.0);
    let mut add = |predicted: f64, measured: f64| {
        pm += predicted * measured;
        pp += predicted * predicted;
    };
    match observations {
        Observations::Shapes(samples) => {
            for s in *samples {
                let (d, _) = integrals(&s.wrench, l);
                let t = s.shape.tip();
                add(d, t.y.hypot(t.z));
            }
        }
        Observations::Tips(samples) => {
            for s in *samples {
                let (d, a) = integrals(&s.wrench, l);
                add(d, s.position.y.hypot(s.position.z));
                if let Some(r) = s.rotation {
                    let v = rotation_vector(&r);
                    add(a * l, v.y.hypot(v.z) * l);
                }
            }
        }
        Observations::Markers { arc_lengths, samples } => {
            for s in *samples {
                for (sm, p) in arc_lengths.iter().zip(&s.positions) {
                    let (d, _) = integrals(&s.wrench, *sm);
                    add(d, p.y.hypot(p.z));
                }
            }
        }
    }
    let c = pm / pp;
    (c.is_finite() && c > 0.0).then(|| 1.0 / c)
}

/// Fits a stiffness profile by Levenberg-Marquardt over the `rk4` forward map
/// (the continuous rod; [`IdentifySettings::segments`] steps, for full shapes a
/// multiple of their segments). Residuals are normalised by
/// [`IdentifySettings::position_sigma`] and [`IdentifySettings::rotation_sigma`]
/// and weighted by each sample's weight; rotation residuals are `log(R_meas^T R)`.
///
/// `rod` gives length, weight, intrinsic strain and, in its stiffness, the starting
/// guess (and the value kept for anything not identified, e.g. twist from markers).
/// A parameter whose `ln k` has Fisher information under 1 at the start (the data
/// cannot tell k from 2.7 k) is held and reported [`NotIdentifiable::Uninformative`];
/// of parameters the data cannot tell apart (condition number above the limit) the
/// one most involved in the weakest direction is held, until the rest is well
/// conditioned. Both are checked again at the solution. Standard errors are
/// cluster-robust (one cluster per sample) from the Jacobian at the solution.
pub fn profile_by_forward_fit(
    rod: &Rod,
    observations: Observations,
    model: ProfileModel,
    settings: &IdentifySettings,
    progress: &mut dyn FnMut(Progress),
) -> Result<ProfileFit, IdentifyError> {
    settings.validate()?;
    model.validate()?;
    let data = Prepared::new(rod, observations, None, settings)?;
    let all: Vec<usize> = (0..observations.len()).collect();
    let (fit, per_sample) = fit_subset(rod, &data, &all, model, settings, progress)?;
    let Some(z) = settings.outlier_threshold else {
        return Ok(fit);
    };
    let rejected = outliers(&per_sample, z);
    if rejected.is_empty() {
        return Ok(fit);
    }
    let kept: Vec<usize> = all.into_iter().filter(|i| !rejected.contains(i)).collect();
    let (mut refit, _) = fit_subset(rod, &data, &kept, model, settings, progress)?;
    refit.rejected = rejected;
    refit.evaluations += fit.evaluations;
    Ok(refit)
}

/// Observations checked and laid out for the residual function.
pub(super) struct Prepared<'a> {
    observations: Observations<'a>,
    /// Each sample's actuation values (one per `[[actuator]]` of the rod), when the
    /// samples were actuated.
    actuation: Option<&'a [Vec<f64>]>,
    /// Forward-map steps.
    segments: usize,
    /// Steps of the forward map per measured segment (full shapes).
    ratio: usize,
    /// Rows of each sample.
    rows: Vec<usize>,
    position_sigma: f64,
    rotation_sigma: f64,
}

impl<'a> Prepared<'a> {
    pub(super) fn new(
        rod: &Rod,
        observations: Observations<'a>,
        actuation: Option<&'a [Vec<f64>]>,
        settings: &IdentifySettings,
    ) -> Result<Self, IdentifyError> {
        if observations.len() == 0 {
            return Err(IdentifyError::NoSamples {
                what: "the fit has no samples of this kind".into(),
            });
        }
        if let Some(values) = actuation
            && values.len() != observations.len()
        {
            return Err(IdentifyError::Unsupported(format!(
                "{} samples but {} sets of actuation values: one set per sample",
                observations.len(),
                values.len()
            )));
        }
        for i in 0..observations.len() {
            let (w, weight) = observations.wrench(i);
            check_wrench_weight(i, &w, weight)?;
        }
        let mut segments = settings.segments;
        let mut ratio = 1;
        let rows: Vec<usize> = match observations {
            Observations::Shapes(samples) => {
                let expected = samples[0].shape.positions.len();
                for (i, s) in samples.iter().enumerate() {
                    let got = s.shape.positions.len();
                    if got != expected || s.shape.rotations.len() != got || got < 2 {
                        return Err(IdentifyError::ShapeSize {
                            sample: i,
                            expected,
                            got: got.min(s.shape.rotations.len()),
                        });
                    }
                    check_finite_frames(i, "shape", &s.shape.positions, &s.shape.rotations)?;
                }
                let n = expected - 1;
                ratio = settings.segments.div_ceil(n);
                segments = n * ratio;
                vec![6 * n; samples.len()]
            }
            Observations::Tips(samples) => samples
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    check_finite_frames(i, "tip", &[s.position], s.rotation.as_slice())?;
                    Ok(if s.rotation.is_some() { 6 } else { 3 })
                })
                .collect::<Result<_, IdentifyError>>()?,
            Observations::Markers { arc_lengths, samples } => {
                let bad = |problem: String| IdentifyError::BadMarkers {
                    arc_lengths: arc_lengths.to_vec(),
                    problem,
                };
                if arc_lengths.is_empty() {
                    return Err(bad("no markers".into()));
                }
                if !arc_lengths
                    .iter()
                    .all(|s| s.is_finite() && *s > 0.0 && *s <= rod.length * (1.0 + 1e-12))
                {
                    return Err(bad(format!(
                        "every arc length must be in (0, L] = (0, {}] m",
                        rod.length
                    )));
                }
                if !arc_lengths.windows(2).all(|w| w[0] < w[1]) {
                    return Err(bad("arc lengths must increase from base to tip".into()));
                }
                for (i, s) in samples.iter().enumerate() {
                    if s.positions.len() != arc_lengths.len() {
                        return Err(IdentifyError::ShapeSize {
                            sample: i,
                            expected: arc_lengths.len(),
                            got: s.positions.len(),
                        });
                    }
                    check_finite_frames(i, "markers", &s.positions, &[])?;
                }
                vec![3 * arc_lengths.len(); samples.len()]
            }
        };
        Ok(Self {
            observations,
            actuation,
            segments,
            ratio,
            rows,
            position_sigma: settings.position_sigma,
            rotation_sigma: settings.rotation_sigma,
        })
    }

    pub(super) fn len(&self) -> usize {
        self.observations.len()
    }

    /// Sample `i`'s actuation values (none for a passive fit).
    pub(super) fn actuation(&self, i: usize) -> Option<&[f64]> {
        self.actuation.map(|a| a[i].as_slice())
    }

    pub(super) fn has_orientation(&self) -> bool {
        match self.observations {
            Observations::Shapes(_) => true,
            Observations::Tips(s) => s.iter().any(|t| t.rotation.is_some()),
            Observations::Markers { .. } => false,
        }
    }
}

fn check_finite_frames(sample: usize, field: &str, p: &[DVec3], r: &[DMat3]) -> Result<(), IdentifyError> {
    let bad = |problem: String| IdentifyError::BadSample {
        sample,
        field: field.into(),
        problem,
    };
    if !p.iter().all(|p| p.is_finite()) {
        return Err(bad("has a position that is not finite".into()));
    }
    for m in r {
        let err = orthonormality_error(m);
        if err.is_nan() || err > ORTHONORMALITY_TOLERANCE {
            return Err(bad(format!(
                "has a frame that is not a rotation (|R^T R - I| = {err:.1e}, at most {ORTHONORMALITY_TOLERANCE:.0e})"
            )));
        }
    }
    Ok(())
}

/// The residuals of a subset of samples at some parameters.
#[derive(Default)]
struct Evaluation {
    /// Normalised, weighted residual rows, sample after sample.
    rows: Vec<f64>,
    /// Unnormalised position errors, m.
    position_errors: Vec<f64>,
    /// Unnormalised rotation errors, rad.
    rotation_errors: Vec<f64>,
}

/// What a forward fit's parameters are; the residual model is the same for all.
#[derive(Clone, Copy)]
pub(super) enum Unknowns<'a> {
    /// The stiffness profile, `ln k` (3 components x model parameters), then `ln EA`
    /// with the stretch.
    Stiffness(ProfileModel),
    /// Actuator gains, each over its scale (`super::actuation`).
    Gains(&'a GainLayout),
}

impl Unknowns<'_> {
    /// The rod these parameter values describe.
    fn trial_rod(&self, rod: &Rod, x: &[f64]) -> Result<Rod, IdentifyError> {
        match self {
            Unknowns::Stiffness(model) => rod_with(rod, *model, x),
            Unknowns::Gains(layout) => layout.rod_with(rod, x),
        }
    }

    /// The group parameter `j` belongs to, for the per-group condition numbers: the
    /// stiffness component (the stretch is group 3), the actuator's place in the fit.
    fn group(&self, j: usize) -> usize {
        match self {
            Unknowns::Stiffness(model) => j / model.parameter_count(),
            Unknowns::Gains(layout) => layout.group(j),
        }
    }
}

/// Builds the rod with stiffness `exp(log_k)` (3 components x model parameters, then
/// the uniform stretch EA when it is fitted).
fn rod_with(rod: &Rod, model: ProfileModel, log_k: &[f64]) -> Result<Rod, IdentifyError> {
    let m = model.parameter_count();
    let values: Vec<f64> = log_k.iter().map(|x| x.exp()).collect();
    let bad = |e| IdentifyError::ForwardMap(format!("stiffness left the valid range: {e}"));
    let mut out = rod
        .clone()
        .with_stiffness(
            model.profile(&values[0..m]),
            model.profile(&values[m..2 * m]),
            model.profile(&values[2 * m..3 * m]),
        )
        .map_err(bad)?;
    if let Some(ea) = values.get(3 * m) {
        let k = &out.stiffness;
        out = out
            .clone()
            .with_extension(Some(Profile::Uniform(*ea)), k.shear_y.clone(), k.shear_z.clone())
            .map_err(bad)?;
    }
    Ok(out)
}

/// A starting value of EA (N) for a stretch fit: the prior's, else from the measured
/// tips' distance beyond L under axial force (`EA ~ sum (f_x L)^2 / sum f_x L (|p| - L)`),
/// else 100 times the bending stiffness over L^2 (the Levenberg-Marquardt fit works in
/// `ln EA`, so a rough start is enough).
fn stretch_guess(rod: &Rod, observations: &Observations) -> f64 {
    if let Some(p) = &rod.stiffness.stretch {
        return p.at(0.5);
    }
    let l = rod.length;
    let (mut num, mut den) = (0.0, 0.0);
    let mut add = |w: &BaseWrench, tip: DVec3| {
        let a = w.force.x * l;
        num += a * a;
        den += a * (tip.length() - l);
    };
    match observations {
        Observations::Shapes(s) => s.iter().for_each(|x| add(&x.wrench, x.shape.tip())),
        Observations::Tips(s) => s.iter().for_each(|x| add(&x.wrench, x.position)),
        Observations::Markers { samples, .. } => samples
            .iter()
            .for_each(|x| add(&x.wrench, x.positions.last().copied().unwrap_or(DVec3::X * l))),
    }
    let ea = num / den;
    if ea.is_finite() && ea > 0.0 {
        ea
    } else {
        100.0 * rod.stiffness_at(0.0).max_element() / (l * l)
    }
}

fn evaluate(
    rod: &Rod,
    data: &Prepared,
    subset: &[usize],
    unknowns: Unknowns,
    x: &[f64],
) -> Result<Evaluation, IdentifyError> {
    let trial = unknowns.trial_rod(rod, x)?;
    let mut est =
        Estimator::new(&trial, Scheme::Rk4, data.segments).map_err(|e| IdentifyError::ForwardMap(e.to_string()))?;
    let mut shape = est.new_shape();
    let mut out = Evaluation::default();
    let mut buf = Vec::new();
    let (sp, sr) = (data.position_sigma, data.rotation_sigma);
    for &i in subset {
        let (wrench, weight) = data.observations.wrench(i);
        match data.actuation(i) {
            Some(values) => est.estimate_actuated(&wrench, None, values, &mut shape),
            None => est.estimate(&wrench, &mut shape),
        }
        .map_err(|e| IdentifyError::ForwardMap(format!("sample {i}: {e}")))?;
        let sw = weight.sqrt();
        let position = |out: &mut Evaluation, predicted: DVec3, measured: DVec3| {
            let d = predicted - measured;
            out.rows.extend((d * (sw / sp)).to_array());
            out.position_errors.push(d.length());
        };
        let rotation = |out: &mut Evaluation, predicted: &DMat3, measured: &DMat3| {
            let v = rotation_vector(&(measured.transpose() * *predicted));
            out.rows.extend((v * (sw / sr)).to_array());
            out.rotation_errors.push(v.length());
        };
        match data.observations {
            Observations::Shapes(samples) => {
                let m = &samples[i].shape;
                for k in 1..m.positions.len() {
                    position(&mut out, shape.positions[k * data.ratio], m.positions[k]);
                    rotation(&mut out, &shape.rotations[k * data.ratio], &m.rotations[k]);
                }
            }
            Observations::Tips(samples) => {
                position(&mut out, shape.tip(), samples[i].position);
                if let Some(r) = &samples[i].rotation {
                    rotation(&mut out, &shape.tip_rotation(), r);
                }
            }
            Observations::Markers { arc_lengths, samples } => {
                interpolate_positions(&shape, trial.length, arc_lengths, &mut buf);
                for (p, q) in buf.iter().zip(&samples[i].positions) {
                    position(&mut out, *p, *q);
                }
            }
        }
    }
    Ok(out)
}

/// The Levenberg-Marquardt problem over the active parameters.
struct Problem<'a, 'p> {
    rod: &'a Rod,
    data: &'a Prepared<'a>,
    subset: &'a [usize],
    unknowns: Unknowns<'a>,
    /// Every parameter; the active ones are overwritten by `set_params`.
    full: Vec<f64>,
    active: Vec<usize>,
    /// Residual rows of the subset.
    rows: usize,
    max_evaluations: usize,
    evaluations: Cell<usize>,
    failure: RefCell<Option<IdentifyError>>,
    progress: RefCell<&'p mut dyn FnMut(Progress)>,
}

impl Problem<'_, '_> {
    fn residuals_at(&self, full: &[f64]) -> Option<Vec<f64>> {
        self.evaluations.set(self.evaluations.get() + 1);
        match evaluate(self.rod, self.data, self.subset, self.unknowns, full) {
            Ok(e) => Some(e.rows),
            Err(e) => {
                *self.failure.borrow_mut() = Some(e);
                None
            }
        }
    }

    /// Central-difference Jacobian of the residuals in the given parameters.
    fn jacobian_of(&self, full: &[f64], columns: &[usize], rows: usize) -> Option<DMatrix<f64>> {
        let mut jac = DMatrix::zeros(rows, columns.len());
        let mut x = full.to_vec();
        for (c, &j) in columns.iter().enumerate() {
            x[j] = full[j] + DIFFERENCE_STEP;
            let plus = self.residuals_at(&x)?;
            x[j] = full[j] - DIFFERENCE_STEP;
            let minus = self.residuals_at(&x)?;
            x[j] = full[j];
            for r in 0..rows {
                jac[(r, c)] = (plus[r] - minus[r]) / (2.0 * DIFFERENCE_STEP);
            }
        }
        Some(jac)
    }
}

impl LeastSquaresProblem<f64, lm::Dyn, lm::Dyn> for Problem<'_, '_> {
    type ResidualStorage = lm::VecStorage<f64, lm::Dyn, lm::U1>;
    type JacobianStorage = lm::VecStorage<f64, lm::Dyn, lm::Dyn>;
    type ParameterStorage = lm::VecStorage<f64, lm::Dyn, lm::U1>;

    fn set_params(&mut self, x: &lm::DVector<f64>) {
        for (k, &j) in self.active.iter().enumerate() {
            self.full[j] = x[k];
        }
    }

    fn params(&self) -> lm::DVector<f64> {
        lm::DVector::from_iterator(self.active.len(), self.active.iter().map(|&j| self.full[j]))
    }

    fn residuals(&self) -> Option<lm::DVector<f64>> {
        // A trial step into absurd stiffness (the forward map overflows) is a bad step,
        // not the end of the fit: a huge residual makes Levenberg-Marquardt reject it and
        // shrink its trust region. (The start was evaluated before the fit began.)
        let r = match self.residuals_at(&self.full) {
            Some(r) => r,
            None => {
                self.failure.borrow_mut().take();
                vec![REJECTED_STEP_RESIDUAL; self.rows]
            }
        };
        let cost = r.iter().map(|v| v * v).sum();
        (self.progress.borrow_mut())(Progress {
            evaluations: self.evaluations.get(),
            max_evaluations: self.max_evaluations,
            cost,
        });
        Some(lm::DVector::from_vec(r))
    }

    fn jacobian(&self) -> Option<lm::DMatrix<f64>> {
        let j = self.jacobian_of(&self.full, &self.active, self.rows)?;
        Some(lm::DMatrix::from_column_slice(j.nrows(), j.ncols(), j.as_slice()))
    }
}

/// Decides which of `candidates` (columns of `jac`) the data identify: information
/// first, then conditioning. Returns the kept columns (indices into `candidates`) and
/// sets the reason for the others.
fn screen(
    jac: &DMatrix<f64>,
    candidates: &[usize],
    settings: &IdentifySettings,
    reasons: &mut [Option<NotIdentifiable>],
) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (c, &j) in candidates.iter().enumerate() {
        let information = jac.column(c).norm();
        if information >= 1.0 {
            kept.push(c);
        } else {
            reasons[j] = Some(NotIdentifiable::Uninformative { information });
        }
    }
    loop {
        if kept.is_empty() {
            return kept;
        }
        let sub = jac.select_columns(&kept);
        let (norms, sv) = scaled_singular_values(&sub);
        let cond = condition(&sv);
        if cond <= settings.max_condition {
            return kept;
        }
        // Hold the parameter that carries most of the weakest direction.
        let mut scaled = sub.clone();
        for (mut col, n) in scaled.column_iter_mut().zip(norms.iter()) {
            col /= *n;
        }
        let svd = scaled.svd(false, true);
        let v_t = svd.v_t.expect("asked for V^T");
        let (weakest, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .expect("at least one column");
        let (worst, _) = v_t
            .row(weakest)
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .expect("at least one column");
        reasons[candidates[kept[worst]]] = Some(NotIdentifiable::IllConditioned {
            condition_number: cond,
            max_condition: settings.max_condition,
        });
        kept.remove(worst);
    }
}

fn fit_subset(
    rod: &Rod,
    data: &Prepared,
    subset: &[usize],
    model: ProfileModel,
    settings: &IdentifySettings,
    progress: &mut dyn FnMut(Progress),
) -> Result<(ProfileFit, Vec<f64>), IdentifyError> {
    if subset.is_empty() {
        return Err(IdentifyError::NoSamples {
            what: "every sample was rejected as an outlier".into(),
        });
    }
    let m = model.parameter_count();
    let setup = set_up(rod, data, model, settings);
    let Fitted {
        solved,
        evaluation,
        residuals,
        evaluations,
        converged,
    } = fit_from(
        rod,
        data,
        subset,
        Unknowns::Stiffness(model),
        setup,
        3,
        settings,
        progress,
    )?;
    let fit = ProfileFit {
        model,
        components: solved.components(m),
        stretch: settings.fit_stretch.then(|| solved.estimate(3 * m)),
        condition_number: solved.overall,
        residuals,
        samples: subset.len(),
        rejected: Vec::new(),
        evaluations,
        converged,
        covariance: solved.covariance_of_k(m),
    };
    Ok((fit, per_sample_rms(data, subset, &evaluation.rows)))
}

/// A forward fit at its solution.
pub(super) struct Fitted {
    /// The parameters and what the data identify of them.
    pub(super) solved: Solved,
    /// The residuals at the solution.
    evaluation: Evaluation,
    /// Their summary.
    pub(super) residuals: FitResiduals,
    /// Forward-map evaluations of the sample set.
    pub(super) evaluations: usize,
    /// Whether Levenberg-Marquardt converged.
    pub(super) converged: bool,
}

/// The one forward fit: from `setup`, screen the candidates at the start, run
/// Levenberg-Marquardt over those kept, screen again at the solution and take the
/// cluster-robust covariance there (`groups`: how many groups [`Unknowns::group`] counts).
#[allow(clippy::too_many_arguments)]
pub(super) fn fit_from(
    rod: &Rod,
    data: &Prepared,
    subset: &[usize],
    unknowns: Unknowns,
    setup: Setup,
    groups: usize,
    settings: &IdentifySettings,
    progress: &mut dyn FnMut(Progress),
) -> Result<Fitted, IdentifyError> {
    let Setup {
        start,
        mut reasons,
        candidates,
    } = setup;
    let rows: usize = subset.iter().map(|&i| data.rows[i]).sum();
    let mut problem = Problem {
        rod,
        data,
        subset,
        unknowns,
        full: start.clone(),
        active: Vec::new(),
        rows,
        max_evaluations: settings.max_evaluations,
        evaluations: Cell::new(0),
        failure: RefCell::new(None),
        progress: RefCell::new(progress),
    };
    let jac0 = problem
        .jacobian_of(&start, &candidates, rows)
        .ok_or_else(|| problem.take_failure())?;
    let kept = screen(&jac0, &candidates, settings, &mut reasons);
    problem.active = kept.iter().map(|&c| candidates[c]).collect();
    let (problem, converged) = solve(problem, settings)?;
    // At the solution: check again, then the covariance of what is left.
    let evaluation = evaluate(rod, data, subset, unknowns, &problem.full)?;
    let solved = problem.screen_at_solution(&evaluation, settings, reasons, groups)?;
    let (rms_position, max_position) = rms_and_max(&evaluation.position_errors);
    let (rms_rotation, max_rotation) = rms_and_max(&evaluation.rotation_errors);
    Ok(Fitted {
        solved,
        residuals: FitResiduals {
            rms_moment: None,
            rms_position,
            max_position,
            rms_rotation,
            max_rotation,
        },
        evaluation,
        evaluations: problem.evaluations.get(),
        converged,
    })
}

/// Where a fit starts: every parameter (`3 m` ln k, then ln EA with the stretch), the
/// reasons already known for some to be left out, and the candidates for fitting.
pub(super) struct Setup {
    pub(super) start: Vec<f64>,
    pub(super) reasons: Vec<Option<NotIdentifiable>>,
    /// Indices into `start`: every parameter but the twist's when no sample has an orientation.
    pub(super) candidates: Vec<usize>,
}

/// The fit's start from the rod's stiffness (sampled by the model, in logarithms) and the
/// stretch's guess; without measured orientations the twist is not a candidate.
fn set_up(rod: &Rod, data: &Prepared, model: ProfileModel, settings: &IdentifySettings) -> Setup {
    let m = model.parameter_count();
    let k = &rod.stiffness;
    let extra = usize::from(settings.fit_stretch);
    let mut start: Vec<f64> = Vec::with_capacity(3 * m + extra);
    for p in [&k.twist, &k.bend_y, &k.bend_z] {
        start.extend(model.sample(p).into_iter().map(f64::ln));
    }
    if settings.fit_stretch {
        start.push(stretch_guess(rod, &data.observations).ln());
    }
    let mut reasons: Vec<Option<NotIdentifiable>> = vec![None; 3 * m + extra];
    let mut candidates: Vec<usize> = (0..3 * m + extra).collect();
    if !data.has_orientation() {
        for r in reasons.iter_mut().take(m) {
            *r = Some(NotIdentifiable::NoOrientation);
        }
        candidates.retain(|j| *j >= m);
    }
    Setup {
        start,
        reasons,
        candidates,
    }
}

/// Runs Levenberg-Marquardt over the problem's active parameters (none: nothing to run).
/// Returns the problem at its solution and whether it converged (false: it ran out of
/// patience); a failed forward map or a non-finite step is an error.
fn solve<'a, 'p>(
    problem: Problem<'a, 'p>,
    settings: &IdentifySettings,
) -> Result<(Problem<'a, 'p>, bool), IdentifyError> {
    if problem.active.is_empty() {
        return Ok((problem, true));
    }
    let patience = (settings.max_evaluations / (problem.active.len() + 1)).max(1);
    let (problem, report) = LevenbergMarquardt::new()
        .with_tol(1e-12)
        .with_patience(patience)
        .minimize(problem);
    match report.termination {
        TerminationReason::User(_) => Err(problem.take_failure()),
        TerminationReason::LostPatience => Ok((problem, false)),
        TerminationReason::Numerical(what) => Err(IdentifyError::ForwardMap(format!(
            "Levenberg-Marquardt met a non-finite {what}"
        ))),
        _ => Ok((problem, true)),
    }
}

/// The parameters at the solution and what the data identify of them, with how well.
pub(super) struct Solved {
    /// Every parameter (ln k then ln EA, or the gains over their scales).
    pub(super) full: Vec<f64>,
    /// Why each parameter not identified was left out.
    pub(super) reasons: Vec<Option<NotIdentifiable>>,
    /// The identified parameters (indices into `full`), in the covariance's order.
    identified: Vec<usize>,
    /// The cluster-robust covariance of the identified parameters, when it can be had.
    cov: Option<DMatrix<f64>>,
    /// The column-scaled condition number of all identified parameters together.
    pub(super) overall: Option<f64>,
    /// The same per group ([`Unknowns::group`]: stiffness component, actuator), of its
    /// identified parameters.
    pub(super) per_group: Vec<Option<f64>>,
}

impl Problem<'_, '_> {
    /// The error the forward map left when it failed (a generic one when it left none).
    fn take_failure(&self) -> IdentifyError {
        self.failure
            .borrow_mut()
            .take()
            .unwrap_or_else(|| IdentifyError::ForwardMap("the forward map failed".into()))
    }

    /// Screens the fitted parameters again at the solution (`evaluation` is there) and
    /// gives the kept ones their conditioning and their covariance, the samples its clusters.
    fn screen_at_solution(
        &self,
        evaluation: &Evaluation,
        settings: &IdentifySettings,
        mut reasons: Vec<Option<NotIdentifiable>>,
        groups: usize,
    ) -> Result<Solved, IdentifyError> {
        let full = self.full.clone();
        let fitted = &self.active;
        let e = DVector::from_vec(evaluation.rows.clone());
        let mut identified = Vec::new();
        let mut cov = None;
        let mut overall = None;
        let mut per_group: Vec<Option<f64>> = vec![None; groups];
        if !fitted.is_empty() {
            let jac = self
                .jacobian_of(&full, fitted, self.rows)
                .ok_or_else(|| self.take_failure())?;
            let kept = screen(&jac, fitted, settings, &mut reasons);
            identified = kept.iter().map(|&c| fitted[c]).collect::<Vec<_>>();
            if !kept.is_empty() {
                let jk = jac.select_columns(&kept);
                let (norms, sv) = scaled_singular_values(&jk);
                overall = Some(condition(&sv));
                for (g, slot) in per_group.iter_mut().enumerate() {
                    let cols: Vec<usize> = (0..kept.len())
                        .filter(|&q| self.unknowns.group(identified[q]) == g)
                        .collect();
                    if !cols.is_empty() {
                        *slot = Some(condition(&scaled_singular_values(&jk.select_columns(&cols)).1));
                    }
                }
                let bread = normal_inverse(&jk, &norms);
                cov = sandwich(&jk, &(-e.clone()), &bread, &clusters(self.data, self.subset));
            }
        }
        Ok(Solved {
            full,
            reasons,
            identified,
            cov,
            overall,
            per_group,
        })
    }
}

/// Each sample's rows of the subset's residual, as `(first, past the last)`: the clusters
/// of the sandwich covariance.
fn clusters(data: &Prepared, subset: &[usize]) -> Vec<(usize, usize)> {
    let mut start_row = 0;
    subset
        .iter()
        .map(|&i| {
            let c = (start_row, start_row + data.rows[i]);
            start_row = c.1;
            c
        })
        .collect()
}

impl Solved {
    /// Parameter `j`'s estimate: its value `value(x)` with its standard error (from the
    /// covariance of x, `slope` the derivative of the value in x) when identified, else why not.
    pub(super) fn estimate_by(&self, j: usize, value: impl Fn(f64) -> f64, slope: f64) -> StiffnessEstimate {
        match self.identified.iter().position(|&x| x == j) {
            Some(pos) => StiffnessEstimate::Identified {
                value: value(self.full[j]),
                std_error: self
                    .cov
                    .as_ref()
                    .map(|c: &DMatrix<f64>| slope.abs() * c[(pos, pos)].max(0.0).sqrt()),
            },
            None => StiffnessEstimate::NotIdentifiable(
                self.reasons[j]
                    .clone()
                    .unwrap_or(NotIdentifiable::Uninformative { information: 0.0 }),
            ),
        }
    }

    /// Stiffness parameter `j`'s estimate (k = exp x, so its error is k times x's).
    fn estimate(&self, j: usize) -> StiffnessEstimate {
        let k = self.full[j].exp();
        self.estimate_by(j, f64::exp, k)
    }

    /// Twist, bend_y and bend_z: each one's `m` parameters and its condition number.
    fn components(&self, m: usize) -> [ComponentFit; 3] {
        Component::ALL.map(|c| {
            let ci = c.index();
            ComponentFit {
                component: c,
                parameters: (0..m).map(|q| self.estimate(ci * m + q)).collect(),
                condition_number: self.per_group[ci],
            }
        })
    }

    /// The covariance of k (the `3 m` stiffness parameters, not the stretch) from that of
    /// ln k: cov(k_a, k_b) = k_a k_b cov(ln k_a, ln k_b), symmetrised.
    fn covariance_of_k(&self, m: usize) -> Option<Vec<Vec<f64>>> {
        let full = &self.full;
        self.cov.as_ref().map(|c: &DMatrix<f64>| {
            let mut out = vec![vec![0.0; 3 * m]; 3 * m];
            for (pa, &a) in self.identified.iter().enumerate() {
                for (pb, &b) in self.identified.iter().enumerate() {
                    if a < 3 * m && b < 3 * m {
                        out[a][b] = full[a].exp() * full[b].exp() * 0.5 * (c[(pa, pb)] + c[(pb, pa)]);
                    }
                }
            }
            out
        })
    }
}

/// Each sample's RMS residual over its own rows.
fn per_sample_rms(data: &Prepared, subset: &[usize], rows: &[f64]) -> Vec<f64> {
    let mut per_sample = Vec::with_capacity(subset.len());
    let mut start_row = 0;
    for &i in subset {
        let r = &rows[start_row..start_row + data.rows[i]];
        per_sample.push((r.iter().map(|v| v * v).sum::<f64>() / r.len() as f64).sqrt());
        start_row += data.rows[i];
    }
    per_sample
}

/// The RMS and the largest of `v` (none of an empty `v`).
fn rms_and_max(v: &[f64]) -> (Option<f64>, Option<f64>) {
    if v.is_empty() {
        (None, None)
    } else {
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        (Some(rms), Some(v.iter().copied().fold(0.0, f64::max)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rod_with_builds_the_model_profile() {
        let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
        let log_k: Vec<f64> = [0.5, 0.6, 1.0, 2.0, 3.0, 4.0].iter().map(|v: &f64| v.ln()).collect();
        let r = rod_with(&rod, ProfileModel::Taper, &log_k).unwrap();
        assert!((r.stiffness_at(0.5).y - 1.5).abs() < 1e-12);
        assert!((r.stiffness_at(1.0).z - 4.0).abs() < 1e-12);
    }
}
