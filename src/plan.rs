//! What accuracy costs in time, measured on this machine: the accuracy and the
//! per-sample time of each (scheme, segments), and a planner that picks the most
//! accurate configuration fitting a per-sample budget (or the cheapest reaching
//! a tip error).
//!
//! Not part of the pure math core: it reads the clock. Accuracy comes from the
//! adaptive [`crate::reference`]; time from a short in-process run of the real
//! estimator (batches of samples timed with `Instant`, warm-up first).

use std::time::{Duration, Instant};

use hdrhistogram::Histogram;
use thiserror::Error;

use crate::estimator::{EstimateError, Estimator};
use crate::reference::{DEFAULT_TOLERANCE, ReferenceError, reference_shape};
use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Why a plan could not be made or answered.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PlanError {
    /// No measured configuration fits the budget.
    #[error(
        "no configuration fits a budget of {budget_ns:.0} ns per sample with safety factor {safety}: the cheapest measured \
         ({cheapest}) takes {cheapest_p99_ns:.0} ns at p99; raise the budget or use a faster machine"
    )]
    NothingFits {
        /// The budget asked for, ns.
        budget_ns: f64,
        /// The safety factor applied to the measured p99.
        safety: f64,
        /// The cheapest configuration measured.
        cheapest: String,
        /// Its p99, ns.
        cheapest_p99_ns: f64,
    },
    /// No measured configuration reaches the tip error asked for.
    #[error(
        "no measured configuration reaches a tip error of {target:e} L; the best measured is {best} with {best_error:e} L"
    )]
    Unreachable {
        /// The tip error asked for, fraction of L.
        target: f64,
        /// The most accurate configuration measured.
        best: String,
        /// Its tip error, fraction of L.
        best_error: f64,
    },
    /// A budget, safety factor or target that is not a positive finite number.
    #[error("{what} = {value}: must be a positive finite number")]
    BadArgument {
        /// Which argument.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// The estimator rejected the rod, segments or a wrench.
    #[error(transparent)]
    Estimate(#[from] EstimateError),
    /// The covariance could not be propagated (its sources do not fit the rod).
    #[error(transparent)]
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
    /// The reference could not be computed.
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// Nothing to measure.
    #[error("no design wrenches or no candidates given")]
    Empty,
}

/// One measured configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measurement {
    /// The scheme.
    pub scheme: Scheme,
    /// Segments.
    pub segments: usize,
    /// Tip position error / L against the reference, worst over the design wrenches.
    pub tip_error: f64,
    /// Worst position error along the rod / L, worst over the design wrenches.
    pub max_error: f64,
    /// Median time per sample, ns.
    pub ns_median: f64,
    /// 99th percentile time per sample, ns.
    pub ns_p99: f64,
}

impl Measurement {
    /// A configuration that was not measured (pinned by the user): errors and times NaN.
    pub fn unmeasured(scheme: Scheme, segments: usize) -> Self {
        Self {
            scheme,
            segments,
            tip_error: f64::NAN,
            max_error: f64::NAN,
            ns_median: f64::NAN,
            ns_p99: f64::NAN,
        }
    }

    /// `scheme/segments`, as used in messages.
    pub fn label(&self) -> String {
        format!("{}/{}", self.scheme, self.segments)
    }
}

/// How long to time each configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TimingOptions {
    /// Warm-up before timing, per configuration.
    pub warmup: Duration,
    /// Timing duration per configuration (at least 50 batches are timed).
    pub duration: Duration,
    /// Each timed batch runs at least this long, so the clock's own cost
    /// (tens of ns per read on a VM) stays a small part of it.
    pub min_batch: Duration,
}

impl TimingOptions {
    /// For the start-up measurement of the daemon: a few ms per configuration.
    pub const QUICK: Self = Self {
        warmup: Duration::from_micros(500),
        duration: Duration::from_millis(4),
        min_batch: Duration::from_micros(2),
    };
    /// For `rodshape sweep`: a quarter of a second per configuration.
    pub const THOROUGH: Self = Self {
        warmup: Duration::from_millis(50),
        duration: Duration::from_millis(250),
        min_batch: Duration::from_micros(2),
    };
}

/// Median and p99 time per sample of an estimator, ns, cycling through `wrenches`.
///
/// Samples are timed in batches of `b` consecutive estimates (b chosen so a batch
/// takes at least `min_batch`); each batch gives one per-sample time, batch / b.
pub fn time_estimator(
    est: &mut Estimator,
    wrenches: &[BaseWrench],
    options: &TimingOptions,
) -> Result<(f64, f64), PlanError> {
    let mut shape = est.new_shape();
    let timed = time_wrenches(wrenches, options, |w| Ok(est.estimate(w, &mut shape)?));
    std::hint::black_box(&shape);
    timed
}

/// Median and p99 time per sample of `one` (one sample's work), ns, cycling through
/// `wrenches`: [`time_batches`]'s batches.
fn time_wrenches(
    wrenches: &[BaseWrench],
    options: &TimingOptions,
    mut one: impl FnMut(&BaseWrench) -> Result<(), PlanError>,
) -> Result<(f64, f64), PlanError> {
    if wrenches.is_empty() {
        return Err(PlanError::Empty);
    }
    let mut k = 0usize;
    time_batches(options, |count| {
        for _ in 0..count {
            one(&wrenches[k % wrenches.len()])?;
            k = k.wrapping_add(1);
        }
        Ok(())
    })
}

/// Median and p99 time per sample of a shape and its covariance by either method
/// ([`crate::uncertainty::CovarianceEstimator`]: linear or sigma-point), ns, cycling
/// through `wrenches`: [`time_estimator`]'s batches.
pub fn time_covariance(
    est: &mut crate::uncertainty::CovarianceEstimator,
    wrenches: &[BaseWrench],
    options: &TimingOptions,
) -> Result<(f64, f64), PlanError> {
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    time_wrenches(wrenches, options, |w| Ok(est.estimate(w, &mut shape, &mut cov)?))
}

/// Median and p99 time per sample of a shape and its own error estimate
/// ([`crate::estimator::ErrorEstimator`], the second grid's pass), ns, cycling through
/// `wrenches`: [`time_estimator`]'s batches.
pub fn time_error_estimate(
    est: &mut Estimator,
    errors: &mut crate::estimator::ErrorEstimator,
    wrenches: &[BaseWrench],
    options: &TimingOptions,
) -> Result<(f64, f64), PlanError> {
    let (mut shape, mut sum) = (est.new_shape(), 0.0);
    let timed = time_wrenches(wrenches, options, |w| {
        est.estimate(w, &mut shape)?;
        sum += errors.tip_error(w, None, &[], &shape)?;
        Ok(())
    });
    std::hint::black_box(sum);
    timed
}

/// Median and p99 time per sample of a moving estimate (`run --dynamics`): the shape, the
/// sample into the modal filter ([`crate::dynamics::ModalObserver`]) and the shape
/// corrected by it, with the points' velocities, ns, cycling through `wrenches`.
pub fn time_moving(
    est: &mut Estimator,
    observer: &mut crate::dynamics::ModalObserver,
    gravity: glam::DVec3,
    wrenches: &[BaseWrench],
    options: &TimingOptions,
) -> Result<(f64, f64), PlanError> {
    let mut shape = est.new_shape();
    let mut velocities = vec![glam::DVec3::ZERO; shape.positions.len()];
    let timed = time_wrenches(wrenches, options, |w| {
        est.estimate(w, &mut shape)?;
        observer.update(w, gravity);
        observer.correct(&mut shape, &mut velocities);
        Ok(())
    });
    std::hint::black_box((&shape, &velocities));
    timed
}

/// What a sample with its covariance costs over the shape alone, for one scheme.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CovarianceCost {
    /// The scheme.
    pub scheme: Scheme,
    /// The shape alone, median ns a sample.
    pub shape_ns: f64,
    /// The shape and its covariance, median ns a sample.
    pub with_ns: f64,
}

impl CovarianceCost {
    /// `with_ns / shape_ns`, at least 1: the factor the scheme's measured times are
    /// multiplied by when the daemon plans with `--uncertainty`.
    pub fn factor(&self) -> f64 {
        (self.with_ns / self.shape_ns).max(1.0)
    }
}

/// [`CovarianceCost`] of every scheme of [`Scheme::ALL`] at `segments`, measured on this
/// machine over `wrenches` with the covariance of `sources` by `method`: the methods'
/// costs differ by scheme (`rk4`'s sensitivity pass is its own, the others' the generic
/// jet pass; docs/uncertainty.md), so the daemon plans each scheme with its own.
pub fn covariance_costs(
    rod: &Rod,
    wrenches: &[BaseWrench],
    sources: &crate::uncertainty::Sources,
    method: crate::uncertainty::Method,
    segments: usize,
    timing: &TimingOptions,
) -> Result<Vec<CovarianceCost>, PlanError> {
    Scheme::ALL
        .into_iter()
        .map(|scheme| {
            let mut plain = Estimator::new(rod, scheme, segments)?;
            let mut with = crate::uncertainty::CovarianceEstimator::new(rod, scheme, segments, sources, method)?;
            Ok(CovarianceCost {
                scheme,
                shape_ns: time_estimator(&mut plain, wrenches, timing)?.0,
                with_ns: time_covariance(&mut with, wrenches, timing)?.0,
            })
        })
        .collect()
}

/// Warm up, then time batches of `run(count)` samples long enough for the clock: the
/// median and p99 of the per-sample time over the batches, ns.
fn time_batches(
    options: &TimingOptions,
    mut run: impl FnMut(usize) -> Result<(), PlanError>,
) -> Result<(f64, f64), PlanError> {
    let start = Instant::now();
    let mut count = 0usize;
    while start.elapsed() < options.warmup || count == 0 {
        run(1)?;
        count += 1;
    }
    let per_sample = start.elapsed().as_secs_f64() / count as f64;
    let batch = ((options.min_batch.as_secs_f64() / per_sample).ceil() as usize).max(1);
    let mut hist = Histogram::<u64>::new_with_bounds(1, 3_600_000_000_000_000, 3).expect("valid histogram bounds");
    let start = Instant::now();
    let mut batches = 0;
    while start.elapsed() < options.duration || batches < 50 {
        let t0 = Instant::now();
        run(batch)?;
        let ps = (t0.elapsed().as_nanos() as f64 * 1000.0 / batch as f64).max(1.0);
        hist.saturating_record(ps as u64);
        batches += 1;
    }
    Ok((
        hist.value_at_quantile(0.5) as f64 / 1000.0,
        hist.value_at_quantile(0.99) as f64 / 1000.0,
    ))
}

/// Design wrenches for a rod when the user gives none: loads that bend the
/// tip by about half the length in 3-D (tip force `P = 2 EI / L^2`, so
/// alpha = P L^2 / EI = 2), with moments of a tenth of `P L`. For L = 1, EI = 1
/// the first is the standard 3-D case (docs/MODEL.md).
pub fn design_wrenches(rod: &Rod) -> Vec<BaseWrench> {
    let l = rod.length;
    let k = rod.stiffness_at(0.0);
    let p = 2.0 * k.y.min(k.z) / (l * l);
    vec![
        BaseWrench::from_array([0.0, p, 0.25 * p, 0.05 * p * l, 0.15 * p * l, 0.0]),
        BaseWrench::from_array([0.1 * p, -0.5 * p, p, 0.1 * p * l, 0.0, 0.2 * p * l]),
    ]
}

/// Reference shapes at each segment count, computed once.
struct References<'a> {
    rod: &'a Rod,
    wrenches: &'a [BaseWrench],
    cache: Vec<(usize, Vec<RodShape>)>,
}

impl References<'_> {
    fn get(&mut self, segments: usize) -> Result<&[RodShape], PlanError> {
        if let Some(i) = self.cache.iter().position(|(n, _)| *n == segments) {
            return Ok(&self.cache[i].1);
        }
        let shapes = self
            .wrenches
            .iter()
            .map(|w| reference_shape(self.rod, w, segments, DEFAULT_TOLERANCE).map(|(s, _)| s))
            .collect::<Result<Vec<_>, _>>()?;
        self.cache.push((segments, shapes));
        Ok(&self.cache.last().expect("just pushed").1)
    }
}

/// Tip and worst-point position errors of `a` against `b`, both / L.
pub fn shape_errors(a: &RodShape, b: &RodShape, length: f64) -> (f64, f64) {
    let tip = (a.tip() - b.tip()).length() / length;
    let max = a
        .positions
        .iter()
        .zip(&b.positions)
        .map(|(p, q)| (*p - *q).length())
        .fold(0.0, f64::max)
        / length;
    (tip, max)
}

/// Measures one configuration: its errors (worst over the wrenches) and its time.
fn measure(
    rod: &Rod,
    refs: &mut References,
    scheme: Scheme,
    segments: usize,
    timing: &TimingOptions,
) -> Result<Measurement, PlanError> {
    let mut est = Estimator::new(rod, scheme, segments)?;
    let mut shape = est.new_shape();
    let (mut tip_error, mut max_error) = (0.0f64, 0.0f64);
    let wrenches = refs.wrenches;
    for (w, r) in wrenches.iter().zip(refs.get(segments)?) {
        est.estimate(w, &mut shape)?;
        let (t, m) = shape_errors(&shape, r, rod.length);
        tip_error = tip_error.max(t);
        max_error = max_error.max(m);
    }
    let (ns_median, ns_p99) = time_estimator(&mut est, wrenches, timing)?;
    Ok(Measurement {
        scheme,
        segments,
        tip_error,
        max_error,
        ns_median,
        ns_p99,
    })
}

/// Measures every (scheme, segments) pair, in order; `progress` is called after each.
pub fn sweep(
    rod: &Rod,
    wrenches: &[BaseWrench],
    schemes: &[Scheme],
    segments: &[usize],
    timing: &TimingOptions,
    mut progress: impl FnMut(&Measurement),
) -> Result<Vec<Measurement>, PlanError> {
    if wrenches.is_empty() || schemes.is_empty() || segments.is_empty() {
        return Err(PlanError::Empty);
    }
    let mut refs = References {
        rod,
        wrenches,
        cache: Vec::new(),
    };
    let mut out = Vec::with_capacity(schemes.len() * segments.len());
    for &scheme in schemes {
        for &n in segments {
            let m = measure(rod, &mut refs, scheme, n, timing)?;
            progress(&m);
            out.push(m);
        }
    }
    Ok(out)
}

/// The measurements not beaten in both tip error and p99 time by another.
pub fn pareto_front(measurements: &[Measurement]) -> Vec<Measurement> {
    pareto_front_by(measurements, |m| m.ns_p99)
}

/// The measurements not beaten in both tip error and `time(m)` by another, cheapest first.
pub fn pareto_front_by(measurements: &[Measurement], time: impl Fn(&Measurement) -> f64) -> Vec<Measurement> {
    let mut front: Vec<Measurement> = measurements
        .iter()
        .filter(|m| {
            !measurements.iter().any(|o| {
                time(o) <= time(m) && o.tip_error <= m.tip_error && (time(o) < time(m) || o.tip_error < m.tip_error)
            })
        })
        .copied()
        .collect();
    front.sort_by(|a, b| time(a).total_cmp(&time(b)));
    front
}

/// Segment counts the planner tries: roughly x1.5 apart, 1 to 4096.
pub const PLAN_SEGMENTS: [usize; 22] = [
    1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 1024, 1536, 2048, 4096,
];

/// The accuracy and cost of the candidate configurations for one rod, measured
/// on this machine. Build it at start-up with [`Plan::measure`].
#[derive(Clone, Debug)]
pub struct Plan {
    measurements: Vec<Measurement>,
}

impl Plan {
    /// Measures every scheme at [`PLAN_SEGMENTS`], stopping a scheme's ladder once
    /// its median time exceeds `max_ns` (nothing slower can be chosen) or its tip
    /// error falls below `min_error` (nothing more accurate is wanted; 0 for no
    /// limit). With [`TimingOptions::QUICK`] this takes a fraction of a second.
    pub fn measure(
        rod: &Rod,
        wrenches: &[BaseWrench],
        max_ns: f64,
        min_error: f64,
        timing: &TimingOptions,
    ) -> Result<Self, PlanError> {
        if wrenches.is_empty() {
            return Err(PlanError::Empty);
        }
        let mut refs = References {
            rod,
            wrenches,
            cache: Vec::new(),
        };
        let mut measurements = Vec::new();
        for scheme in Scheme::ALL {
            for n in PLAN_SEGMENTS {
                let m = measure(rod, &mut refs, scheme, n, timing)?;
                measurements.push(m);
                if m.ns_median > max_ns || m.tip_error < min_error {
                    break;
                }
            }
        }
        Ok(Self { measurements })
    }

    /// A plan from measurements made elsewhere (e.g. by [`sweep`]).
    pub fn from_measurements(measurements: Vec<Measurement>) -> Result<Self, PlanError> {
        if measurements.is_empty() {
            return Err(PlanError::Empty);
        }
        Ok(Self { measurements })
    }

    /// Every measurement.
    pub fn measurements(&self) -> &[Measurement] {
        &self.measurements
    }

    /// The Pareto front, cheapest first: what a daemon steps along.
    pub fn front(&self) -> Vec<Measurement> {
        pareto_front(&self.measurements)
    }

    /// The most accurate configuration (least tip error) whose p99 times `safety`
    /// fits in `budget_ns`; ties go to the cheaper.
    pub fn best_within(&self, budget_ns: f64, safety: f64) -> Result<Measurement, PlanError> {
        positive("budget_ns", budget_ns)?;
        positive("safety", safety)?;
        self.measurements
            .iter()
            .filter(|m| m.ns_p99 * safety <= budget_ns)
            .min_by(|a, b| a.tip_error.total_cmp(&b.tip_error).then(a.ns_p99.total_cmp(&b.ns_p99)))
            .copied()
            .ok_or_else(|| {
                let cheapest = self.cheapest();
                PlanError::NothingFits {
                    budget_ns,
                    safety,
                    cheapest: cheapest.label(),
                    cheapest_p99_ns: cheapest.ns_p99,
                }
            })
    }

    /// The cheapest configuration (least p99) whose tip error is at most `tip_error` (/ L).
    pub fn cheapest_reaching(&self, tip_error: f64) -> Result<Measurement, PlanError> {
        positive("tip_error", tip_error)?;
        self.measurements
            .iter()
            .filter(|m| m.tip_error <= tip_error)
            .min_by(|a, b| a.ns_p99.total_cmp(&b.ns_p99))
            .copied()
            .ok_or_else(|| {
                let best = self
                    .measurements
                    .iter()
                    .min_by(|a, b| a.tip_error.total_cmp(&b.tip_error))
                    .expect("a plan is never empty");
                PlanError::Unreachable {
                    target: tip_error,
                    best: best.label(),
                    best_error: best.tip_error,
                }
            })
    }

    fn cheapest(&self) -> &Measurement {
        self.measurements
            .iter()
            .min_by(|a, b| a.ns_p99.total_cmp(&b.ns_p99))
            .expect("a plan is never empty")
    }
}

fn positive(what: &'static str, value: f64) -> Result<(), PlanError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(PlanError::BadArgument { what, value })
    }
}

/// How much slower than its measured p99 a configuration is assumed to run in the daemon
/// (other load on a shared machine, cache misses between samples): the planner keeps this
/// factor between a configuration's measured p99 and the budget.
pub const SAFETY: f64 = 2.0;

/// What the daemon starts with: the front it steps along and where on it it starts.
#[derive(Clone, Debug)]
pub struct StartPlan {
    /// The front (the Pareto-optimal configurations), cheapest first, up to the chosen one
    /// (past it with error estimates: [`Plan::for_daemon_with`]).
    pub front: Vec<Measurement>,
    /// The chosen configuration: the cheapest reaching the asked tip error if it fits the
    /// budget with [`SAFETY`], else the most accurate that fits.
    pub choice: Measurement,
    /// Its index in `front` (the last, but with error estimates).
    pub start: usize,
    /// True when the asked tip error is reached within the budget.
    pub reaches: bool,
}

impl Plan {
    /// The daemon's start: measure this machine, then choose as [`StartPlan`] says. The
    /// configurations are measured for errors down to a tenth of `tip_error` (so a cheaper
    /// one can be stepped to without a new measurement).
    pub fn for_daemon(rod: &Rod, budget_ns: f64, tip_error: f64) -> Result<StartPlan, PlanError> {
        Self::for_daemon_with(rod, budget_ns, tip_error, &[], false)
    }

    /// [`Plan::for_daemon`] for a sample that also carries its covariance: each scheme's
    /// times multiplied by its [`CovarianceCost::factor`] (a scheme missing from `costs`
    /// by the largest of them) before choosing.
    pub fn for_daemon_with_costs(
        rod: &Rod,
        budget_ns: f64,
        tip_error: f64,
        costs: &[CovarianceCost],
    ) -> Result<StartPlan, PlanError> {
        Self::for_daemon_with(rod, budget_ns, tip_error, costs, false)
    }

    /// [`Plan::for_daemon_with_costs`] (no covariance: `costs` empty), and with
    /// `error_estimates` for a sample whose own error is estimated too
    /// ([`Plan::with_error_estimates`]): the front then goes on past the choice to the finer
    /// configurations that fit the budget, for inaccurate samples to step to.
    pub fn for_daemon_with(
        rod: &Rod,
        budget_ns: f64,
        tip_error: f64,
        costs: &[CovarianceCost],
        error_estimates: bool,
    ) -> Result<StartPlan, PlanError> {
        positive("tip_error", tip_error)?;
        let least = costs.iter().map(CovarianceCost::factor).fold(f64::INFINITY, f64::min);
        let least = if least.is_finite() { least } else { 1.0 };
        let least = if error_estimates { least * 1.5 } else { least };
        let mut plan = Plan::measure(
            rod,
            &design_wrenches(rod),
            budget_ns / least,
            tip_error * 0.1,
            &TimingOptions::QUICK,
        )?;
        if !costs.is_empty() {
            plan = plan.with_costs(costs);
        }
        if !error_estimates {
            return plan.start(budget_ns, tip_error);
        }
        let plan = plan.with_error_estimates();
        let mut start = plan.start(budget_ns, tip_error)?;
        let last = start.front[start.start];
        let finer = plan
            .front()
            .into_iter()
            .filter(|m| m.tip_error < last.tip_error && m.ns_p99 > last.ns_p99 && m.ns_p99 * SAFETY <= budget_ns);
        start.front.extend(finer);
        Ok(start)
    }

    /// The plan with each measurement's times those of a sample whose own error is estimated
    /// too ([`crate::estimator::ErrorEstimator`]): its second grid of `m` segments adds about
    /// `m / n` of the estimate's `n` (a pass costs in proportion to its segments).
    pub fn with_error_estimates(mut self) -> Self {
        for m in &mut self.measurements {
            let other = crate::estimator::ErrorEstimator::other_segments(m.scheme, m.segments);
            let f = 1.0 + other as f64 / m.segments as f64;
            m.ns_median *= f;
            m.ns_p99 *= f;
        }
        self
    }

    /// The plan with each measurement's times multiplied by its scheme's
    /// [`CovarianceCost::factor`] (a scheme missing from `costs` by the largest of them).
    pub fn with_costs(mut self, costs: &[CovarianceCost]) -> Self {
        let most = costs.iter().map(CovarianceCost::factor).fold(1.0, f64::max);
        for m in &mut self.measurements {
            let f = costs
                .iter()
                .find(|c| c.scheme == m.scheme)
                .map_or(most, CovarianceCost::factor);
            m.ns_median *= f;
            m.ns_p99 *= f;
        }
        self
    }

    /// The [`StartPlan`] of an already measured plan.
    pub fn start(&self, budget_ns: f64, tip_error: f64) -> Result<StartPlan, PlanError> {
        let fits = self.best_within(budget_ns, SAFETY)?;
        let (choice, reaches) = match self.cheapest_reaching(tip_error) {
            Ok(c) if c.ns_p99 * SAFETY <= budget_ns => (c, true),
            _ => (fits, false),
        };
        let mut front: Vec<Measurement> = self
            .front()
            .into_iter()
            .filter(|m| m.ns_p99 <= choice.ns_p99 && m.tip_error >= choice.tip_error)
            .collect();
        if !front
            .iter()
            .any(|m| m.scheme == choice.scheme && m.segments == choice.segments)
        {
            front.push(choice);
        }
        front.sort_by(|a, b| a.ns_p99.total_cmp(&b.ns_p99));
        Ok(StartPlan {
            start: front.len() - 1,
            front,
            choice,
            reaches,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(scheme: Scheme, segments: usize, tip_error: f64, ns_p99: f64) -> Measurement {
        Measurement {
            scheme,
            segments,
            tip_error,
            max_error: tip_error,
            ns_median: ns_p99 * 0.8,
            ns_p99,
        }
    }

    fn synthetic() -> Plan {
        Plan::from_measurements(vec![
            m(Scheme::Chain, 100, 1e-3, 5000.0),
            m(Scheme::Chain, 1000, 1e-4, 50000.0),
            m(Scheme::ChainMid, 100, 2e-5, 5500.0),
            m(Scheme::Rk4, 4, 1e-3, 400.0),
            m(Scheme::Rk4, 8, 1e-5, 800.0),
            m(Scheme::Rk4, 16, 6e-7, 1600.0),
        ])
        .unwrap()
    }

    /// With the covariance on, each scheme is planned at its own cost: a cheap shape
    /// whose covariance is dear loses to one whose covariance is cheap.
    #[test]
    fn covariance_costs_scale_each_scheme_by_its_own_factor() {
        let cost = |scheme, with_ns| CovarianceCost {
            scheme,
            shape_ns: 100.0,
            with_ns,
        };
        // Without costs, rk4/16 (6e-7 L, 1600 ns) is the most accurate within 12000 ns.
        assert_eq!(synthetic().best_within(12000.0, 2.0).unwrap().segments, 16);
        // rk4's covariance at x5 (rk4/16: 8000 ns, over 6000 with the safety factor):
        // rk4/8 (4000 ns) is the best that fits; chain-mid at x20 far beyond.
        let plan = synthetic().with_costs(&[cost(Scheme::Rk4, 500.0), cost(Scheme::ChainMid, 2000.0)]);
        let best = plan.best_within(12000.0, 2.0).unwrap();
        assert_eq!((best.scheme, best.segments), (Scheme::Rk4, 8));
        assert_eq!(best.ns_p99, 4000.0);
        // chain, missing from the costs, takes the largest factor (x20).
        let chain = plan.measurements().iter().find(|m| m.scheme == Scheme::Chain).unwrap();
        assert_eq!(chain.ns_p99, 5000.0 * 20.0);
        // A factor below 1 (noise in the timing) counts as 1.
        assert_eq!(cost(Scheme::Rk4, 90.0).factor(), 1.0);
    }

    #[test]
    fn the_daemon_starts_on_the_cheapest_reaching_the_error_else_the_best_that_fits() {
        let plan = synthetic();
        // rk4/16 reaches 1e-6 and fits 4000 ns with the safety factor: chosen, the front
        // below it kept for stepping down, cheapest first.
        let s = plan.start(4000.0, 1e-6).unwrap();
        assert!(s.reaches);
        assert_eq!((s.choice.scheme, s.choice.segments), (Scheme::Rk4, 16));
        assert_eq!(s.start, s.front.len() - 1);
        assert_eq!(s.front[s.start], s.choice);
        assert!(s.front.windows(2).all(|w| w[0].ns_p99 <= w[1].ns_p99));
        assert!(s.front.iter().all(|m| m.tip_error >= s.choice.tip_error));
        // 2000 ns: rk4/16 (1600 ns p99) does not fit twice over; the most accurate that does.
        let s = plan.start(2000.0, 1e-6).unwrap();
        assert!(!s.reaches);
        assert_eq!((s.choice.scheme, s.choice.segments), (Scheme::Rk4, 8));
        assert!(s.choice.ns_p99 * SAFETY <= 2000.0);
        // Nothing fits: the planner's error names the cheapest.
        assert!(plan.start(500.0, 1e-6).is_err());
    }

    #[test]
    fn budget_too_small_is_an_error_naming_the_cheapest() {
        let err = synthetic().best_within(300.0, 1.0).unwrap_err();
        assert!(
            matches!(err, PlanError::NothingFits { ref cheapest, .. } if cheapest == "rk4/4"),
            "{err}"
        );
        assert!(err.to_string().contains("400"));
        // The safety factor counts.
        assert!(synthetic().best_within(700.0, 2.0).is_err());
        assert!(synthetic().best_within(-1.0, 1.0).is_err());
        assert!(synthetic().best_within(f64::NAN, 1.0).is_err());
    }

    #[test]
    fn picks_the_most_accurate_that_fits() {
        let plan = synthetic();
        assert_eq!(plan.best_within(1000.0, 1.0).unwrap().segments, 8);
        assert_eq!(plan.best_within(1000.0, 2.0).unwrap().segments, 4);
        assert_eq!(plan.best_within(1e9, 1.0).unwrap().tip_error, 6e-7);
    }

    #[test]
    fn a_larger_budget_is_never_less_accurate() {
        let plan = synthetic();
        let mut last = f64::INFINITY;
        for budget in (1..2000).map(|i| i as f64 * 50.0) {
            if let Ok(c) = plan.best_within(budget, 1.5) {
                assert!(c.tip_error <= last, "budget {budget}: {c:?}");
                last = c.tip_error;
            }
        }
        assert_eq!(last, 6e-7);
    }

    #[test]
    fn cheapest_reaching_a_tip_error() {
        let plan = synthetic();
        assert_eq!(plan.cheapest_reaching(1e-3).unwrap().label(), "rk4/4");
        assert_eq!(plan.cheapest_reaching(1e-6).unwrap().label(), "rk4/16");
        let err = plan.cheapest_reaching(1e-9).unwrap_err();
        assert!(
            matches!(err, PlanError::Unreachable { ref best, .. } if best == "rk4/16"),
            "{err}"
        );
    }

    #[test]
    fn pareto_front_drops_dominated_configurations() {
        let front = synthetic().front();
        let labels: Vec<String> = front.iter().map(|m| m.label()).collect();
        assert_eq!(labels, ["rk4/4", "rk4/8", "rk4/16"]);
    }
}
