//! The estimating thread's work on one sample: [`Estimating::process`] takes a sample, the
//! source it came from (for a simulated truth) and its feeds (the sinks' ends, the live base
//! pose), and hands the estimate on. The thread around it (`EstimatingThread`, in [`super`])
//! only polls the source and calls it, sample by sample, oldest first. Its tests drive the
//! daemon on a scripted source (tests/it/daemon_estimating.rs): in this crate's unit tests
//! they would build the whole estimating path a second time for the unit-test harness.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use glam::DVec3;

use super::actuation::ActuationStream;
use super::base_pose::BasePoseStream;
use super::controller::Controller;
use super::overload::Overload;
use super::setpoints::ActuationClock;
use super::sink::{RecordRoom, SinkFeed};
use super::source::Source;
use super::summary::Timing;
use super::{DaemonConfig, DaemonError, Event, Hooks, Shared, UncertaintyConfig};
use crate::dynamics::ModalObserver;
use crate::estimator::{ErrorEstimator, EstimateError, Estimator};
use crate::internal::{ActuatedLoads, InternalLoad};
use crate::output::{ShapeRecord, Uncertainty, estimate_flags, flags};
use crate::rod::Rod;
use crate::sensor::WrenchSample;
use crate::shape::RodShape;
use crate::uncertainty::{CovarianceEstimator, ShapeCovariance};

/// One sample's feeds: where its estimate goes, the base pose it is estimated under and
/// the source it came from (a simulated one knows the truth).
pub(crate) struct Feeds<'a> {
    /// The source of the sample (its `true_tip` and `true_shape`).
    pub source: &'a dyn Source,
    /// The sinks' ends (none in a test).
    pub sinks: &'a mut [SinkFeed],
    /// `--base-pose`: the newest base orientation, taken per sample without waiting.
    pub base_pose: Option<&'a mut BasePoseStream>,
    /// `--actuation`: the newest actuators' values, taken per sample without waiting.
    pub actuation: Option<&'a mut ActuationStream>,
}

/// The covariance of each estimate (`--uncertainty`): one propagator per configuration of
/// the front, each with its covariance buffer.
struct Covariance {
    propagators: Vec<CovarianceEstimator>,
    covariances: Vec<ShapeCovariance>,
    method: &'static str,
    sources: u8,
    max_tip_sigma: f64,
}

/// The internal loads along the shape, for the strain limit and `--internal`.
struct Loads {
    rod: Rod,
    loads: Vec<InternalLoad>,
    strain_limit: bool,
    internal: bool,
    /// An actuated rod's: the backbone's share of every configuration's shape (its strains
    /// are the backbone's), built once; empty for a rod without actuators.
    actuated: Vec<ActuatedLoads>,
    /// Each tendon's force at every point (published with `--internal`).
    tendons: Vec<DVec3>,
    /// The tendons' names, shared with every record that carries their forces.
    tendon_names: Arc<[(usize, String)]>,
}

impl Loads {
    /// With a `[section] max_strain` or `--internal`: the buffers for the largest
    /// configuration, and an actuated rod's tables for each of `shapes`.
    fn new(rod: &Rod, config: &DaemonConfig, shapes: &[RodShape], max_points: usize) -> Option<Self> {
        let strain_limit = rod.section.and_then(|s| s.max_strain).is_some();
        (strain_limit || config.internal).then(|| Self {
            rod: rod.clone(),
            loads: vec![InternalLoad::default(); max_points],
            strain_limit,
            internal: config.internal,
            actuated: shapes
                .iter()
                .filter_map(|s| ActuatedLoads::new(rod, s.positions.len()))
                .collect(),
            tendons: vec![DVec3::ZERO; max_points * rod.actuators.len()],
            tendon_names: crate::internal::tendon_names(rod).into(),
        })
    }
}

/// With `--error-estimate`: every configuration's second grid, and the target.
struct Errors {
    estimators: Vec<ErrorEstimator>,
    /// The planned tip error, m: above it a sample is `inaccurate`.
    target: f64,
}

/// The moving estimate (`--dynamics`) and the bound of the quasi-static error from the rod's
/// motion (a rod with `[dynamics]`): one modal filter per configuration of the front
/// (their tables differ by the points), the state handed on when the configuration changes.
struct Moving {
    /// `--dynamics`: the published shape is the corrected one, with the velocities.
    correct: bool,
    /// `dynamic_error` above this (m) flags a sample `dynamic` (`None`: no bound published).
    threshold: Option<f64>,
    observers: Vec<ModalObserver>,
    velocities: Vec<DVec3>,
    /// The configuration whose filter holds the newest state.
    current: usize,
}

/// Everything the estimating thread keeps from sample to sample, built once per run.
pub(crate) struct Estimating {
    estimators: Vec<Estimator>,
    shapes: Vec<RodShape>,
    covariance: Option<Covariance>,
    loads: Option<Loads>,
    moving: Option<Moving>,
    errors: Option<Errors>,
    /// A fixed base orientation's gravity (`DaemonConfig::gravity`).
    gravity: Option<DVec3>,
    /// Before the first base pose: the fixed orientation's gravity, else the rod file's.
    fallback_gravity: DVec3,
    max_pose_age: Duration,
    /// With live actuation: this sample's values (`actuators` of them; zeros before the
    /// first), and how old they may be before the sample is `stale_actuation`.
    actuation: [f64; crate::rod::MAX_ACTUATORS],
    actuators: usize,
    max_actuation_age: Duration,
    actuation_clock: ActuationClock,
    /// The rod's length, m, and the acceleration at its far end from the base's rotation
    /// above which a sample is flagged `rotating_base`, m/s².
    length: f64,
    rotation_limit: f64,
    budget_ns: f64,
    controller: Controller,
    overload: Overload,
    /// The room of `rec`: what the run and its sinks need.
    room: RecordRoom,
    rec: ShapeRecord,
    max_deviation: Option<f64>,
    after_estimate: Option<fn(u64)>,
}

impl Estimating {
    /// The estimators (and with `uncertainty` the propagators) of every configuration of the
    /// front, for a sensor of sample period `period` s, of a configuration that
    /// [`super::Daemon::validate`] passed.
    pub(crate) fn new(
        rod: &Rod,
        config: &DaemonConfig,
        uncertainty: Option<&UncertaintyConfig>,
        period: f64,
        hooks: Hooks,
    ) -> Result<Self, DaemonError> {
        let covariance = match uncertainty {
            None => None,
            Some(u) => {
                let propagators: Vec<CovarianceEstimator> = config
                    .front
                    .iter()
                    .map(|m| CovarianceEstimator::new(rod, m.scheme, m.segments, &u.sources, u.method))
                    .collect::<Result<_, _>>()?;
                let covariances = propagators.iter().map(CovarianceEstimator::new_covariance).collect();
                let sources = propagators.first().map_or(0, |p| Uncertainty::source_bits(p.sources()));
                Some(Covariance {
                    propagators,
                    covariances,
                    method: u.method.name(),
                    sources,
                    max_tip_sigma: u.max_tip_sigma,
                })
            }
        };
        let estimators: Vec<Estimator> = config
            .front
            .iter()
            .map(|m| Estimator::new(rod, m.scheme, m.segments))
            .collect::<Result<_, _>>()?;
        let shapes: Vec<RodShape> = estimators.iter().map(Estimator::new_shape).collect();
        let max_points = max_segments(config) + 1;
        // The strain limit costs a pass over the points only when the rod file sets one, the
        // internal loads only when asked for (`internal`).
        let loads = Loads::new(rod, config, &shapes, max_points);
        let moving = match config.dynamics || config.dynamic_error.is_some() {
            false => None,
            true => Some(Moving {
                correct: config.dynamics,
                threshold: config.dynamic_error.map(|t| t * rod.length),
                observers: config
                    .front
                    .iter()
                    .map(|m| ModalObserver::new(rod, m.segments, period))
                    .collect::<Result<_, _>>()?,
                velocities: vec![DVec3::ZERO; max_points],
                current: config.start,
            }),
        };
        let errors = match config.error_estimate {
            None => None,
            Some(t) => Some(Errors {
                estimators: config
                    .front
                    .iter()
                    .map(|m| ErrorEstimator::new(rod, m.scheme, m.segments))
                    .collect::<Result<_, _>>()?,
                target: t * rod.length,
            }),
        };
        let room = RecordRoom {
            max_points,
            covariance: covariance.is_some(),
            internal_points: if config.internal { max_points } else { 0 },
            tendon_forces: if config.internal {
                max_points * rod.actuators.len()
            } else {
                0
            },
            velocities: moving.is_some(),
            ..RecordRoom::default()
        };
        Ok(Self {
            estimators,
            shapes,
            covariance,
            loads,
            moving,
            errors,
            gravity: config.gravity,
            fallback_gravity: config.gravity.unwrap_or(rod.default_gravity()),
            max_pose_age: config.max_pose_age,
            actuation: [0.0; crate::rod::MAX_ACTUATORS],
            actuators: 0,
            max_actuation_age: config.max_actuation_age,
            actuation_clock: config.actuation_clock,
            length: rod.length,
            rotation_limit: super::base_pose::rotating_base_limit(rod),
            budget_ns: config.budget_ns,
            controller: Controller::new(config.front.clone(), config.start, config.budget_ns, config.pinned),
            // The measured cost of a sample, and whether to shed (overload.rs: judged only
            // after the warm-up, from the median of the newest estimates).
            overload: Overload::new(period * 1e9, config.budget_ns, config.ring_seconds * 1e9),
            room,
            rec: room.record(),
            max_deviation: None,
            after_estimate: hooks.after_estimate,
        })
    }

    /// Makes room in the record for what the started sinks want, known once they are (before
    /// the first sample): a simulated source's true shape of `true_points`, every point's frame.
    pub(crate) fn reserve(&mut self, true_points: Option<usize>, frames: bool) {
        self.room = RecordRoom {
            true_points,
            frames,
            ..self.room
        };
        self.rec = self.room.record();
    }

    /// The configuration the controller is on.
    pub(crate) fn current(&self) -> crate::plan::Measurement {
        self.controller.current()
    }

    /// The largest distance between an estimated and a true tip so far (simulated sources).
    pub(crate) fn max_deviation(&self) -> Option<f64> {
        self.max_deviation
    }

    /// Sample `i` of the source's last poll (`feeds.source`), with `backlog` samples of that
    /// poll not yet processed (itself included): its raw wrench to every sink that wants it, then shed
    /// (only under real overload), or estimated and handed on. Counts into `shared`,
    /// reports to `events`; returns the estimate's timings, `None` when shed or rejected.
    /// Allocates nothing and never waits.
    pub(crate) fn process(
        &mut self,
        sample: &WrenchSample,
        i: usize,
        backlog: usize,
        feeds: &mut Feeds<'_>,
        shared: &Shared,
        events: &ArrayQueue<Event>,
    ) -> Option<Timing> {
        // Shed the oldest only under real overload: when this read's backlog would not clear
        // within the budget and the machine does not keep up with the sensor (a warm sample
        // costs about its period: the median of the newest, after a warm-up of the run's
        // first estimates); a backlog left by a pause or a cold start is cleared, not shed,
        // unless it would take longer than the rings hold. The raw sample says it was shed
        // (a replay must not run the moving estimate's filter on it either).
        let shed = self.overload.judge(backlog);
        for f in feeds.sinks.iter() {
            f.raw(sample, shed.is_some());
        }
        if let Some(shed) = shed {
            shared.shed.fetch_add(1, Ordering::Relaxed);
            let _ = events.push(Event::Shed {
                seq: sample.sequence,
                backlog,
                keeping_up: shed.keeping_up,
                cost_ns: shed.cost_ns,
            });
            return None;
        }
        let ci = self.controller.index();
        let (gravity, pose_t, stale, rotating) = self.gravity_of(sample, feeds.base_pose.as_deref_mut());
        let stale_actuation = self.actuation_of(sample, feeds.actuation.as_deref_mut());
        let t0 = Instant::now();
        let result = self.estimate(ci, sample, gravity);
        // The error estimate and the moving estimate's filter are part of the estimate:
        // timed with it (the error is the quasi-static shape's, before the filter moves it).
        let (error, dynamic) = match result {
            Ok(()) => {
                let error = self.error_of(ci, sample, gravity);
                (error, self.move_shape(ci, sample, gravity))
            }
            Err(_) => (None, None),
        };
        if let Some(hook) = self.after_estimate {
            hook(sample.sequence);
        }
        let t1 = Instant::now();
        let compute_ns = (t1 - t0).as_nanos() as u64;
        if let Err(e) = result {
            reject(&e, sample, shared, events);
            return None;
        }
        let tip = self.fill_record(ci, feeds.source, sample, i, compute_ns, shared);
        let mut bits = self.rec.flags;
        let tip_sigma = self.covariance_of(ci, &mut bits, shared);
        bits |= self.internal_loads(ci, sample, gravity);
        // With a live base pose every record says the gravity it was estimated under (a
        // replay needs it) and the orientation's time.
        self.rec.gravity = if feeds.base_pose.is_some() { gravity } else { None };
        self.rec.base_pose_t = pose_t;
        bits |= self.record_actuation(stale_actuation, shared);
        bits |= condition_flags(stale, rotating, error, dynamic, shared);
        let error_change = error.and_then(|(e, target)| self.controller.observe_error(e / target));
        // The deadline runs from the frame's arrival to its hand-off; the hand-off itself is
        // a few ring pushes, counted in the estimate below.
        let latency = t1.saturating_duration_since(sample.read_time).as_nanos() as u64;
        if latency as f64 > self.budget_ns {
            bits |= flags::DEADLINE_MISS;
            self.rec.misses = shared.misses.fetch_add(1, Ordering::Relaxed) + 1;
        } else {
            self.rec.misses = shared.misses.load(Ordering::Relaxed);
        }
        self.rec.flags = bits;
        for f in feeds.sinks.iter_mut() {
            f.estimate(&self.rec);
        }
        let t2 = Instant::now();
        shared.estimated.fetch_add(1, Ordering::Relaxed);
        // The measured cost of this sample (its median over the newest judges the backlog: a
        // preempted sample says nothing of the next ones).
        self.overload.record((t2 - t0).as_nanos() as u64);
        // The controller steps on compute time: a cheaper scheme shortens only that. A miss
        // from arrival (a late wake-up, a long read) is flagged and counted above, and
        // stepping down would not have prevented it.
        if let Some(change) = error_change.or_else(|| self.controller.observe(compute_ns as f64)) {
            shared.changes.fetch_add(1, Ordering::Relaxed);
            let _ = events.push(Event::Changed(change));
        }
        Some(Timing {
            decoded_ns: 0,
            estimated_ns: latency,
            handed_ns: t2.saturating_duration_since(sample.read_time).as_nanos() as u64,
            compute_ns,
            flags: bits,
            tip,
            tip_sigma,
        })
    }

    /// This sample's gravity: the newest base pose's (stale when too old or none yet), else
    /// the fixed orientation's, else none (the rod file's); with the pose's time, and whether
    /// the base's rotation matters (`rotating_base`).
    fn gravity_of(
        &self,
        sample: &WrenchSample,
        base_pose: Option<&mut BasePoseStream>,
    ) -> (Option<DVec3>, Option<f64>, bool, bool) {
        match base_pose {
            Some(poses) => match poses.newest() {
                Some(p) => (
                    Some(p.gravity),
                    Some(p.t),
                    sample.read_time.saturating_duration_since(p.arrival) > self.max_pose_age,
                    p.rotation_acceleration(self.length) > self.rotation_limit,
                ),
                None => (Some(self.fallback_gravity), None, true, false),
            },
            None => (self.gravity, None, false, false),
        }
    }

    /// With live actuation: this sample's values (zeros before the first), the newest or
    /// those in effect at its timestamp (`actuation_clock`), and whether they are stale:
    /// too old, none yet, unsure (values lost before the next ones), or on the sensor's
    /// clock a sample without a timestamp. Without: none, not stale.
    fn actuation_of(&mut self, sample: &WrenchSample, stream: Option<&mut ActuationStream>) -> bool {
        let Some(stream) = stream else {
            self.actuators = 0;
            return false;
        };
        self.actuators = stream.actuators();
        let max_age = self.max_actuation_age;
        let (values, stale) = match (self.actuation_clock, sample.sensor_time_us) {
            (ActuationClock::Sensor, Some(us)) => match stream.in_effect_at(us) {
                Some(h) => (Some(h.values.values), h.unsure || h.age > max_age.as_secs_f64()),
                None => (None, true),
            },
            (ActuationClock::Sensor, None) => (stream.newest().map(|n| n.values), true),
            (ActuationClock::Arrival, _) => match stream.newest() {
                Some(n) => (
                    Some(n.values),
                    sample.read_time.saturating_duration_since(n.arrival) > max_age,
                ),
                None => (None, true),
            },
        };
        match values {
            Some(v) => self.actuation[..v.len()].copy_from_slice(v),
            None => self.actuation[..self.actuators].fill(0.0),
        }
        stale
    }

    /// Puts this sample's actuation values in the record; its flag (counted) when they
    /// are `stale`.
    fn record_actuation(&mut self, stale: bool, shared: &Shared) -> u32 {
        self.rec.actuation.clear();
        self.rec.actuation.extend_from_slice(&self.actuation[..self.actuators]);
        if !stale {
            return 0;
        }
        shared.stale_actuation.fetch_add(1, Ordering::Relaxed);
        flags::STALE_ACTUATION
    }

    /// The shape of configuration `ci` (with its covariance under `--uncertainty`; with
    /// live actuation, actuated, the covariance that of the actuated rod).
    fn estimate(&mut self, ci: usize, sample: &WrenchSample, gravity: Option<DVec3>) -> Result<(), EstimateError> {
        let shape = &mut self.shapes[ci];
        if self.actuators > 0 {
            let values = &self.actuation[..self.actuators];
            return match &mut self.covariance {
                Some(c) => {
                    c.propagators[ci].estimate_actuated(&sample.wrench, gravity, values, shape, &mut c.covariances[ci])
                }
                None => self.estimators[ci].estimate_actuated(&sample.wrench, gravity, values, shape),
            };
        }
        match (&mut self.covariance, gravity) {
            (Some(c), Some(g)) => {
                c.propagators[ci].estimate_with_gravity(&sample.wrench, g, shape, &mut c.covariances[ci])
            }
            (Some(c), None) => c.propagators[ci].estimate(&sample.wrench, shape, &mut c.covariances[ci]),
            (None, Some(g)) => self.estimators[ci].estimate_with_gravity(&sample.wrench, g, shape),
            (None, None) => self.estimators[ci].estimate(&sample.wrench, shape),
        }
    }

    /// With `--error-estimate`: the tip error of configuration `ci`'s shape of this sample,
    /// m (into the record), with the target. A second grid that fails where the estimate
    /// did not (it cannot for a checked sample) gives no estimate.
    fn error_of(&mut self, ci: usize, sample: &WrenchSample, gravity: Option<DVec3>) -> Option<(f64, f64)> {
        let errors = self.errors.as_mut()?;
        let e = errors.estimators[ci]
            .tip_error(
                &sample.wrench,
                gravity,
                &self.actuation[..self.actuators],
                &self.shapes[ci],
            )
            .ok();
        self.rec.error_estimate = e;
        e.map(|e| (e, errors.target))
    }

    /// With `--dynamics` or a `dynamic_error` bound: the sample into the modal filter; with
    /// `--dynamics` the shape of configuration `ci` corrected by it and the points'
    /// velocities and the correction into the record. Returns the bound and its threshold.
    fn move_shape(&mut self, ci: usize, sample: &WrenchSample, gravity: Option<DVec3>) -> Option<(f64, f64)> {
        self.rec.velocities.clear();
        self.rec.dynamic_correction = None;
        self.rec.dynamic_error = None;
        let m = self.moving.as_mut()?;
        if m.current != ci {
            let high = m.current.max(ci);
            let (low, rest) = m.observers.split_at_mut(high);
            let (from, to) = if m.current < ci {
                (&low[m.current], &mut rest[0])
            } else {
                (&rest[0], &mut low[ci])
            };
            to.take_state(from);
            m.current = ci;
        }
        let observer = &mut m.observers[ci];
        observer.update(&sample.wrench, gravity.unwrap_or(self.fallback_gravity));
        if m.correct {
            let shape = &mut self.shapes[ci];
            let points = shape.positions.len();
            let moved = observer.correct(shape, &mut m.velocities[..points]);
            self.rec.velocities.extend_from_slice(&m.velocities[..points]);
            self.rec.dynamic_correction = Some(moved);
        }
        let threshold = m.threshold?;
        let bound = observer.dynamic_error();
        self.rec.dynamic_error = Some(bound);
        Some((bound, threshold))
    }

    /// Copies the shape of configuration `ci` into the record, with the simulated truth and
    /// the estimator's flags; returns the tip.
    fn fill_record(
        &mut self,
        ci: usize,
        source: &dyn Source,
        sample: &WrenchSample,
        i: usize,
        compute_ns: u64,
        shared: &Shared,
    ) -> DVec3 {
        // With --uncertainty the propagator's own estimator made the shape.
        let est: &Estimator = match &self.covariance {
            Some(c) => c.propagators[ci].estimator(),
            None => &self.estimators[ci],
        };
        let (shape, rec) = (&self.shapes[ci], &mut self.rec);
        rec.sample = *sample;
        rec.scheme = est.scheme();
        rec.segments = est.segments();
        rec.compute_ns = compute_ns;
        rec.positions.clear();
        rec.positions.extend_from_slice(&shape.positions);
        rec.tip_rotation = shape.tip_rotation();
        if self.room.frames {
            rec.rotations.clear();
            rec.rotations.extend_from_slice(&shape.rotations);
        }
        let tip = shape.tip();
        // A simulated truth that overflowed is not a truth to compare with.
        rec.true_tip = source.true_tip(i).filter(|t| {
            let ok = t.is_finite();
            if !ok {
                shared.non_finite_truth.fetch_add(1, Ordering::Relaxed);
            }
            ok
        });
        if let Some(t) = rec.true_tip {
            let d = (t - tip).length();
            self.max_deviation = Some(self.max_deviation.map_or(d, |m: f64| m.max(d)));
        }
        // The viewer's dashed true shape: the newest sample's of this read (the source keeps
        // one shape; its tip per sample is `true_tip`). Copied for every sample, as any may be
        // the one a decimated sink takes.
        rec.true_positions.clear();
        if let Some(wanted) = self.room.true_points
            && let Some(truth) = source.true_shape()
        {
            rec.true_positions.extend_from_slice(&truth[..truth.len().min(wanted)]);
        }
        rec.flags = estimate_flags(sample.status, &est.diagnostics());
        tip
    }

    /// Under `--uncertainty`, the covariance of configuration `ci` into the record (flagged
    /// unobservable above the threshold); returns `tip_sigma`, NaN without.
    fn covariance_of(&mut self, ci: usize, bits: &mut u32, shared: &Shared) -> f64 {
        let rec = &mut self.rec;
        rec.uncertainty = None;
        rec.position_covariances.clear();
        let Some(c) = &self.covariance else {
            return f64::NAN;
        };
        let cov = &c.covariances[ci];
        let tip_sigma = cov.tip_sigma();
        rec.position_covariances.extend_from_slice(&cov.positions);
        rec.uncertainty = Some(Uncertainty {
            method: c.method,
            sources: c.sources,
            tip_rotation_covariance: cov.tip_rotation,
            tip_sigma,
        });
        // An infinite sigma (a sigma pass overflowed) is not observable either.
        if tip_sigma.is_nan() || tip_sigma > c.max_tip_sigma {
            *bits |= flags::UNOBSERVABLE;
            shared.unobservable.fetch_add(1, Ordering::Relaxed);
        }
        tip_sigma
    }

    /// The internal loads along the shape of configuration `ci`, when the rod file sets a
    /// strain limit or `--internal` asks for them; returns the strain-limit flag.
    fn internal_loads(&mut self, ci: usize, sample: &WrenchSample, gravity: Option<DVec3>) -> u32 {
        self.rec.internal.clear();
        self.rec.tendon_forces.clear();
        let Some(l) = &mut self.loads else {
            return 0;
        };
        let shape = &self.shapes[ci];
        let points = shape.positions.len();
        let out = &mut l.loads[..points];
        let g = gravity.unwrap_or(l.rod.default_gravity());
        let mut bits = 0;
        // Live actuation: the backbone's share (the strains are the backbone's) and each
        // tendon's force.
        let actuated = self.actuators > 0 && l.actuated.len() > ci;
        let tendons = &mut l.tendons[..if actuated { points * self.actuators } else { 0 }];
        let computed = match l.actuated.get_mut(ci) {
            Some(a) if actuated => {
                let values = &self.actuation[..self.actuators];
                a.compute(&sample.wrench, g, values, shape, out, tendons)
            }
            _ => crate::internal::internal_loads(&l.rod, &sample.wrench, g, shape, out),
        };
        if computed.is_ok() {
            if l.strain_limit && crate::internal::strain_excess(&l.rod, out).is_some() {
                bits |= flags::STRAIN_LIMIT;
            }
            if l.internal {
                self.rec.internal.extend_from_slice(out);
                self.rec.tendon_forces.extend_from_slice(tendons);
                if actuated && self.rec.tendon_names.is_none() {
                    // Once per record (a count on the shared names; no allocation).
                    self.rec.tendon_names = Some(Arc::clone(&l.tendon_names));
                }
            }
        }
        bits
    }
}

/// The most segments of any configuration of the front.
pub(crate) fn max_segments(config: &DaemonConfig) -> usize {
    config.front.iter().map(|m| m.segments).max().unwrap_or(1)
}

/// The flags of the sample's conditions, counted: its gravity `stale`, its base `rotating`,
/// its estimated `error` above the target, its `dynamic` error bound above the threshold.
fn condition_flags(
    stale: bool,
    rotating: bool,
    error: Option<(f64, f64)>,
    dynamic: Option<(f64, f64)>,
    shared: &Shared,
) -> u32 {
    let mut bits = 0;
    if let Some((bound, threshold)) = dynamic
        && bound > threshold
    {
        bits |= flags::DYNAMIC;
        shared.dynamic.fetch_add(1, Ordering::Relaxed);
    }
    if stale {
        bits |= flags::STALE_GRAVITY;
        shared.stale_gravity.fetch_add(1, Ordering::Relaxed);
    }
    if rotating {
        bits |= flags::ROTATING_BASE;
        shared.rotating_base.fetch_add(1, Ordering::Relaxed);
    }
    if let Some((e, target)) = error {
        shared.max_error_estimate.fetch_max(e.to_bits(), Ordering::Relaxed);
        if e > target {
            bits |= flags::INACCURATE;
            shared.inaccurate.fetch_add(1, Ordering::Relaxed);
        }
    }
    bits
}

/// A sample the estimator refused (a non-finite wrench, or a shape that came out non-finite):
/// counted by its reason and reported.
fn reject(e: &EstimateError, sample: &WrenchSample, shared: &Shared, events: &ArrayQueue<Event>) {
    let non_finite_shape = matches!(e, EstimateError::NonFiniteShape { .. });
    let counter = if non_finite_shape {
        &shared.non_finite_shape
    } else {
        &shared.rejected_wrench
    };
    counter.fetch_add(1, Ordering::Relaxed);
    let _ = events.push(Event::Rejected {
        seq: sample.sequence,
        non_finite_shape,
    });
}
