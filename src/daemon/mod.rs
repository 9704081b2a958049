//! The real-time daemon: sensor in, shape out, every sample, within a per-sample budget.
//!
//! One thread reads, decodes, mounts and estimates, frame by frame in arrival
//! order (the estimating thread, [`run`]): a burst of k frames gives k estimates,
//! and there is no slot or hand-off between the port and the estimator. It hands
//! each sample's raw wrench and its estimate to every [`Sink`] through the sink's
//! own bounded lock-free ring ([`sink`]), and wakes each sink thread once per read.
//! It allocates nothing, takes no lock and never waits on a sink: a full ring is
//! counted for that sink alone. Only under real overload (the machine does not keep
//! up with the sensor, and the frames of a read not yet estimated would take longer
//! than the budget to clear) are the oldest shed, counted; the recorder still gets them.
//! Overload is judged from warm estimates only: the run's first [`WARM_UP_ESTIMATES`]
//! are a warm-up (a cold start's slow first estimates are cleared, late, not shed), then
//! a sample's cost is the median of the newest [`COST_WINDOW`] (`overload`).
//!
//! The calling thread prints the log, the status line and the summary, and ends
//! the run on `stop` or after the duration. Modules: [`config`] (what to run, and its
//! checks), [`source`] (where samples come from), [`sink`] (where they go), [`summary`]
//! (status line and summary), `controller` (stepping along the planner's front).

pub mod base_pose;
pub mod config;
mod controller;
mod overload;
mod realtime;
pub mod sink;
pub mod source;
pub mod summary;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;

pub use config::{ConfigError, DaemonConfig, UncertaintyConfig};
pub use controller::{Change, Controller};
pub use overload::{COST_WINDOW, WARM_UP_ESTIMATES};
pub use sink::{Sink, SinkError, SinkReport, SinkSummary};
use source::{Log, Source};
pub use summary::{Percentiles, StageLatency, Summary};
use summary::{Stages, Timing, us};

use crate::estimator::{EstimateError, Estimator};
use crate::output::{ShapeRecord, Uncertainty, estimate_flags, flags};
use crate::rod::Rod;
use crate::sensor::WrenchSample;

/// Counts the threads share (atomics: no locks on the hot path).
#[derive(Debug, Default)]
struct Shared {
    decoded: AtomicU64,
    estimated: AtomicU64,
    shed: AtomicU64,
    misses: AtomicU64,
    rejected_wrench: AtomicU64,
    non_finite_shape: AtomicU64,
    changes: AtomicU64,
    timings_dropped: AtomicU64,
    non_finite_truth: AtomicU64,
    /// Estimates flagged `unobservable` (`--uncertainty`).
    unobservable: AtomicU64,
    /// The source's CRC errors and lost samples so far (for the status line).
    crc_errors: AtomicU64,
    lost: AtomicU64,
    /// Estimates flagged `stale_gravity` (a live base pose too old, or none yet).
    stale_gravity: AtomicU64,
    /// When the estimating thread last returned from its source, ns since the run's start.
    progress_ns: AtomicU64,
    /// Set by the estimating thread when it has stopped its source.
    done: AtomicBool,
}

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DaemonError {
    /// The configuration is not valid.
    #[error("daemon configuration: {0}")]
    Config(#[from] ConfigError),
    /// An estimator could not be built.
    #[error(transparent)]
    Estimator(#[from] EstimateError),
    /// The uncertainty propagation could not be built (a covariance that is not one).
    #[error(transparent)]
    Uncertainty(#[from] crate::uncertainty::UncertaintyError),
    /// A file or socket could not be opened or written.
    #[error("{what}: {message}")]
    Io {
        /// What failed.
        what: String,
        /// The system's message.
        message: String,
    },
    /// A thread could not be started.
    #[error("cannot start the {0} thread")]
    Thread(&'static str),
}

/// Called on the estimating thread just before its loop, when set. A test hook:
/// `tests/no_allocation.rs` marks the thread with it to count its allocations.
#[doc(hidden)]
pub static ESTIMATOR_LOOP_START: std::sync::OnceLock<fn()> = std::sync::OnceLock::new();

/// Called on the estimating thread right after each estimate, inside its timed span (so
/// what it spends counts as the estimate's compute time and cost), with the sample's
/// number, when set. A test hook: `tests/daemon_cold_start.rs` makes the first estimates of
/// a run slow with it, as a cold start's are, or every estimate (a real overload).
#[doc(hidden)]
pub static AFTER_ESTIMATE: std::sync::OnceLock<fn(u64)> = std::sync::OnceLock::new();

/// Events the estimating thread reports (Copy: no allocation on the hot path).
#[derive(Clone, Copy, Debug)]
enum Event {
    Changed(Change),
    Rejected {
        seq: u64,
        non_finite_shape: bool,
    },
    Shed {
        seq: u64,
        backlog: usize,
        keeping_up: bool,
        /// The cost of a sample the backlog was judged by, ns.
        cost_ns: u64,
    },
}

/// Most samples one poll of the source may deliver (a read's worth of frames).
pub const MAX_BATCH: usize = 4096;

/// How long the estimating thread waits in one poll of its source.
const POLL_TIMEOUT: Duration = Duration::from_millis(50);

/// A read that has not returned for this long is reported (a driver ignoring its timeout).
const STALL_REPORT: Duration = Duration::from_secs(2);

/// Runs the daemon with no sinks (see [`run_with`]).
pub fn run(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    run_with(rod, source, config, Vec::new(), stop)
}

/// Runs the daemon until `stop` is set or the duration ends and returns the
/// summary (logs and the status line go to stderr). Every decoded sample is
/// estimated (or shed under overload, or rejected, each counted) and handed to
/// each sink. For simulated sources the summary has the largest distance between
/// the estimated and the true tip.
pub fn run_with(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    sinks: Vec<Box<dyn Sink>>,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    run_with_extras(rod, source, config, sinks, Extras::default(), stop)
}

/// [`run_with`], each sample estimated under the gravity of the newest base orientation
/// of `base_pose` (`--base-pose`; see [`Extras::base_pose`]).
pub fn run_with_base_pose(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    sinks: Vec<Box<dyn Sink>>,
    base_pose: Option<base_pose::BasePoseStream>,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let extras = Extras {
        base_pose,
        ..Extras::default()
    };
    run_with_extras(rod, source, config, sinks, extras, stop)
}

/// [`run_with`], and with `uncertainty` each estimate also carries its covariance (see
/// [`Extras::uncertainty`]).
pub fn run_with_uncertainty(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    uncertainty: Option<UncertaintyConfig>,
    sinks: Vec<Box<dyn Sink>>,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let extras = Extras {
        uncertainty,
        ..Extras::default()
    };
    run_with_extras(rod, source, config, sinks, extras, stop)
}

/// What a run computes or reads besides the shape, each only when asked for.
#[derive(Default)]
pub struct Extras {
    /// `--uncertainty`: each estimate also carries its covariance (linearised through the
    /// configuration's scheme, or by its sigma points): the position covariance of every
    /// point, the tip frame's rotation covariance and `tip_sigma`, flagged `unobservable`
    /// above [`UncertaintyConfig::max_tip_sigma`]. Allocates nothing per sample either way.
    pub uncertainty: Option<UncertaintyConfig>,
    /// `--base-pose`: each sample is estimated under the gravity of the newest base
    /// orientation of this stream, taken from its slot per sample without waiting or
    /// allocating. A sample whose newest orientation arrived more than
    /// [`DaemonConfig::max_pose_age`] before it, or that comes before the first, is flagged
    /// `stale_gravity` (before the first it takes [`DaemonConfig::gravity`], else the rod
    /// file's). Needs the rod's mass.
    pub base_pose: Option<base_pose::BasePoseStream>,
}

/// [`run_with`] with the [`Extras`] a run asked for.
pub fn run_with_extras(
    rod: &Rod,
    mut source: Box<dyn Source>,
    config: DaemonConfig,
    sinks: Vec<Box<dyn Sink>>,
    extras: Extras,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let Extras {
        uncertainty,
        mut base_pose,
    } = extras;
    config.validate()?;
    if let Some(u) = &uncertainty {
        u.validate()?;
    }
    // With --uncertainty, one propagator (of the run's method) per configuration of the front.
    let mut propagators: Vec<crate::uncertainty::CovarianceEstimator> = match &uncertainty {
        Some(u) => config
            .front
            .iter()
            .map(|m| crate::uncertainty::CovarianceEstimator::new(rod, m.scheme, m.segments, &u.sources, u.method))
            .collect::<Result<_, _>>()?,
        None => Vec::new(),
    };
    let method_name = uncertainty.as_ref().map_or("", |u| u.method.name());
    let mut covariances: Vec<_> = propagators.iter().map(|p| p.new_covariance()).collect();
    let source_bits = propagators.first().map_or(0, |p| Uncertainty::source_bits(p.sources()));
    let max_tip_sigma = uncertainty.as_ref().map_or(f64::INFINITY, |u| u.max_tip_sigma);
    let with_covariance = uncertainty.is_some();
    let mut estimators: Vec<Estimator> = config
        .front
        .iter()
        .map(|m| Estimator::new(rod, m.scheme, m.segments))
        .collect::<Result<_, _>>()?;
    let max_segments = config.front.iter().map(|m| m.segments).max().unwrap_or(1);
    let mut shapes: Vec<_> = estimators.iter().map(|e| e.new_shape()).collect();
    // A fixed base orientation's gravity needs the rod's mass; checked once, not per sample.
    if (config.gravity.is_some() || base_pose.is_some()) && rod.linear_density().is_none() {
        return Err(EstimateError::NoMass.into());
    }
    let gravity = config.gravity;
    // Before the first base pose: the fixed orientation's gravity, else the rod file's.
    let fallback_gravity = gravity.unwrap_or(rod.default_gravity());
    let max_pose_age = config.max_pose_age;
    // The strain limit costs a pass over the points only when the rod file sets one, the
    // internal loads only when asked for (`internal`).
    let strain_limit = rod.section.and_then(|s| s.max_strain).is_some();
    let internal = config.internal;
    let loads_rod = (strain_limit || internal).then(|| rod.clone());
    let mut loads =
        vec![crate::internal::InternalLoad::default(); if loads_rod.is_some() { max_segments + 1 } else { 0 }];
    let internal_points = if internal { max_segments + 1 } else { 0 };
    let period = source.sample_period();
    let rate = if period.is_finite() && period > 0.0 {
        1.0 / period
    } else {
        1000.0
    };
    let capacity = ((rate * config.ring_seconds).ceil() as usize).clamp(1024, 1 << 20);
    let true_points = source.true_shape().map_or(0, <[_]>::len);
    let mut feeds = Vec::with_capacity(sinks.len());
    let mut sink_threads = Vec::with_capacity(sinks.len());
    for sink in sinks {
        let (feed, thread) = sink::start(
            sink,
            capacity,
            max_segments + 1,
            true_points,
            internal_points,
            with_covariance,
        )?;
        feeds.push(feed);
        sink_threads.push(thread);
    }
    let wants_true_shape = true_points > 0 && feeds.iter().any(sink::SinkFeed::wants_true_shape);
    let wants_frames = feeds.iter().any(sink::SinkFeed::wants_frames);
    let shared = Arc::new(Shared::default());
    let events: Arc<ArrayQueue<Event>> = Arc::new(ArrayQueue::new(256));
    let timings: Arc<ArrayQueue<Timing>> = Arc::new(ArrayQueue::new(capacity * 2));
    let log: Arc<Log> = Arc::new(ArrayQueue::new(256));
    let start = Instant::now();
    let pose_counts = base_pose.as_ref().map(|p| (p.describe().to_owned(), p.counters()));
    let pose_messages = base_pose.as_ref().map(base_pose::BasePoseStream::message_queue);
    eprintln!(
        "rodshape: {}{} -> {}/{} (budget {} from arrival to the sinks{}){}",
        source.describe(),
        pose_counts.as_ref().map(|(d, _)| format!(", {d}")).unwrap_or_default(),
        config.front[config.start].scheme,
        config.front[config.start].segments,
        us(config.budget_ns),
        if config.pinned { ", pinned" } else { "" },
        if config.realtime { ", real-time requested" } else { "" }
    );

    // The estimating thread: read, decode, mount, estimate, hand on.
    let estimating = {
        let (shared, events, timings, log, stop) = (
            Arc::clone(&shared),
            Arc::clone(&events),
            Arc::clone(&timings),
            Arc::clone(&log),
            Arc::clone(&stop),
        );
        let mut controller = Controller::new(config.front.clone(), config.start, config.budget_ns, config.pinned);
        // The measured cost of a sample, and whether to shed (overload.rs: judged only
        // after the warm-up, from the median of the newest estimates).
        let mut overload = overload::Overload::new(period * 1e9, config.budget_ns, config.ring_seconds * 1e9);
        let budget = config.budget_ns;
        let realtime = config.realtime;
        thread::Builder::new()
            .name("rodshape-estimate".into())
            .spawn(move || {
                if realtime {
                    source::log(&log, realtime::make_realtime());
                }
                let mut batch: Vec<WrenchSample> = Vec::with_capacity(MAX_BATCH);
                let mut rec = ShapeRecord::with_capacity(max_segments);
                if wants_true_shape {
                    rec.true_positions.reserve_exact(true_points);
                }
                if wants_frames {
                    rec.rotations.reserve_exact(max_segments + 1);
                }
                if with_covariance {
                    rec.position_covariances.reserve_exact(max_segments + 1);
                }
                rec.internal.reserve_exact(internal_points);
                let mut max_deviation: Option<f64> = None;
                if let Some(hook) = ESTIMATOR_LOOP_START.get() {
                    hook();
                }
                while !stop.load(Ordering::Acquire) {
                    batch.clear();
                    source.poll(POLL_TIMEOUT, &mut batch, &log);
                    // What is in the batch counts, whatever a source says it delivered.
                    let n = batch.len();
                    let decoded_at = Instant::now();
                    shared.progress_ns.store(
                        decoded_at.saturating_duration_since(start).as_nanos() as u64,
                        Ordering::Relaxed,
                    );
                    if n == 0 {
                        continue;
                    }
                    shared.decoded.fetch_add(n as u64, Ordering::Relaxed);
                    let faults = source.counters().faults;
                    shared.crc_errors.store(faults.crc_errors, Ordering::Relaxed);
                    shared.lost.store(faults.lost_samples, Ordering::Relaxed);
                    for (i, sample) in batch.iter().enumerate() {
                        for f in &feeds {
                            f.raw(sample);
                        }
                        // Shed the oldest only under real overload: when this read's backlog would
                        // not clear within the budget and the machine does not keep up with the
                        // sensor (a warm sample costs about its period: the median of the newest,
                        // after a warm-up of the run's first estimates); a backlog left by a pause
                        // or a cold start is cleared, not shed, unless it would take longer than
                        // the rings hold.
                        if let Some(shed) = overload.judge(n - i) {
                            shared.shed.fetch_add(1, Ordering::Relaxed);
                            let _ = events.push(Event::Shed {
                                seq: sample.sequence,
                                backlog: n - i,
                                keeping_up: shed.keeping_up,
                                cost_ns: shed.cost_ns,
                            });
                            continue;
                        }
                        let ci = controller.index();
                        let (est, shape) = (&mut estimators[ci], &mut shapes[ci]);
                        // This sample's gravity: the newest base pose's (stale when too old or
                        // none yet), else the fixed orientation's, else the rod file's.
                        let (sample_gravity, pose_t, stale) = match &mut base_pose {
                            Some(poses) => match poses.newest() {
                                Some(p) => (
                                    Some(p.gravity),
                                    Some(p.t),
                                    sample.read_time.saturating_duration_since(p.arrival) > max_pose_age,
                                ),
                                None => (Some(fallback_gravity), None, true),
                            },
                            None => (gravity, None, false),
                        };
                        let t0 = Instant::now();
                        let result = match (propagators.get_mut(ci), sample_gravity) {
                            (Some(p), Some(g)) => {
                                p.estimate_with_gravity(&sample.wrench, g, shape, &mut covariances[ci])
                            }
                            (Some(p), None) => p.estimate(&sample.wrench, shape, &mut covariances[ci]),
                            (None, Some(g)) => est.estimate_with_gravity(&sample.wrench, g, shape),
                            (None, None) => est.estimate(&sample.wrench, shape),
                        };
                        if let Some(hook) = AFTER_ESTIMATE.get() {
                            hook(sample.sequence);
                        }
                        let t1 = Instant::now();
                        // With --uncertainty the propagator's own estimator made the shape.
                        let est: &Estimator = propagators.get(ci).map_or(&*est, |p| p.estimator());
                        let compute_ns = (t1 - t0).as_nanos() as u64;
                        if let Err(e) = result {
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
                            continue;
                        }
                        rec.sample = *sample;
                        rec.scheme = est.scheme();
                        rec.segments = est.segments();
                        rec.compute_ns = compute_ns;
                        rec.positions.clear();
                        rec.positions.extend_from_slice(&shape.positions);
                        rec.tip_rotation = shape.tip_rotation();
                        if wants_frames {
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
                            max_deviation = Some(max_deviation.map_or(d, |m: f64| m.max(d)));
                        }
                        // The viewer's dashed true shape: the newest sample's of this read (the
                        // source keeps one shape; its tip per sample is `true_tip`). Copied for
                        // every sample, as any may be the one a decimated sink takes.
                        rec.true_positions.clear();
                        if wants_true_shape && let Some(truth) = source.true_shape() {
                            rec.true_positions
                                .extend_from_slice(&truth[..truth.len().min(true_points)]);
                        }
                        let diagnostics = est.diagnostics();
                        let mut bits = estimate_flags(sample.status, &diagnostics);
                        let mut tip_sigma = f64::NAN;
                        rec.uncertainty = None;
                        rec.position_covariances.clear();
                        if let Some(cov) = covariances.get(ci)
                            && with_covariance
                        {
                            tip_sigma = cov.tip_sigma();
                            rec.position_covariances.extend_from_slice(&cov.positions);
                            rec.uncertainty = Some(Uncertainty {
                                method: method_name,
                                sources: source_bits,
                                tip_rotation_covariance: cov.tip_rotation,
                                tip_sigma,
                            });
                            // An infinite sigma (a sigma pass overflowed) is not observable either.
                            if tip_sigma.is_nan() || tip_sigma > max_tip_sigma {
                                bits |= flags::UNOBSERVABLE;
                                shared.unobservable.fetch_add(1, Ordering::Relaxed);
                            }
                        }
                        rec.internal.clear();
                        if let Some(r) = &loads_rod {
                            let out = &mut loads[..shape.positions.len()];
                            let g = sample_gravity.unwrap_or(r.default_gravity());
                            if crate::internal::internal_loads(r, &sample.wrench, g, shape, out).is_ok() {
                                if strain_limit && crate::internal::strain_excess(r, out).is_some() {
                                    bits |= flags::STRAIN_LIMIT;
                                }
                                if internal {
                                    rec.internal.extend_from_slice(out);
                                }
                            }
                        }
                        // With a live base pose every record says the gravity it was estimated
                        // under (a replay needs it) and the orientation's time.
                        rec.gravity = if base_pose.is_some() { sample_gravity } else { None };
                        rec.base_pose_t = pose_t;
                        if stale {
                            bits |= flags::STALE_GRAVITY;
                            shared.stale_gravity.fetch_add(1, Ordering::Relaxed);
                        }
                        // The deadline runs from the frame's arrival to its hand-off; the
                        // hand-off itself is a few ring pushes, counted in the estimate below.
                        let latency = t1.saturating_duration_since(sample.read_time).as_nanos() as u64;
                        let miss = latency as f64 > budget;
                        if miss {
                            bits |= flags::DEADLINE_MISS;
                            rec.misses = shared.misses.fetch_add(1, Ordering::Relaxed) + 1;
                        } else {
                            rec.misses = shared.misses.load(Ordering::Relaxed);
                        }
                        rec.flags = bits;
                        for f in &mut feeds {
                            f.estimate(&rec);
                        }
                        let t2 = Instant::now();
                        shared.estimated.fetch_add(1, Ordering::Relaxed);
                        // The measured cost of this sample (its median over the newest judges
                        // the backlog: a preempted sample says nothing of the next ones).
                        overload.record((t2 - t0).as_nanos() as u64);
                        // The controller steps on compute time: a cheaper scheme shortens only that.
                        // A miss from arrival (a late wake-up, a long read) is flagged and counted
                        // above, and stepping down would not have prevented it.
                        if let Some(change) = controller.observe(compute_ns as f64) {
                            shared.changes.fetch_add(1, Ordering::Relaxed);
                            let _ = events.push(Event::Changed(change));
                        }
                        // A long read: wake the sinks on the way, so their rings drain meanwhile.
                        if i % 64 == 63 {
                            for f in &feeds {
                                f.wake();
                            }
                        }
                        let timing = Timing {
                            decoded_ns: decoded_at.saturating_duration_since(sample.read_time).as_nanos() as u64,
                            estimated_ns: latency,
                            handed_ns: t2.saturating_duration_since(sample.read_time).as_nanos() as u64,
                            compute_ns,
                            flags: bits,
                            tip,
                            tip_sigma,
                        };
                        if timings.push(timing).is_err() {
                            shared.timings_dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    for f in &feeds {
                        f.wake();
                    }
                }
                let counters = source.finish();
                let poses = base_pose.as_mut().map(base_pose::BasePoseStream::finish);
                shared.done.store(true, Ordering::Release);
                (controller.current(), counters, max_deviation, feeds, poses)
            })
            .map_err(|_| DaemonError::Thread("estimating"))?
    };

    // Reporting, on this thread.
    let mut stages = Stages::new();
    let mut last_status = Instant::now();
    let mut stall_reported = false;
    let drain = |stages: &mut Stages| {
        while let Some(t) = timings.pop() {
            stages.record(&t);
        }
    };
    let say_pose_messages = || {
        if let Some(m) = &pose_messages {
            while let Some(line) = m.pop() {
                eprintln!("rodshape: {line}");
            }
        }
    };
    loop {
        while let Some(line) = log.pop() {
            eprintln!("rodshape: {line}");
        }
        say_pose_messages();
        report_events(&events, period);
        drain(&mut stages);
        if let Some(every) = config.stats_every
            && last_status.elapsed() >= every
        {
            eprintln!(
                "{}",
                status_line(
                    &stages,
                    last_status.elapsed(),
                    &shared,
                    &sink_threads,
                    pose_counts.as_ref().map(|(_, c)| &**c)
                )
            );
            stages.reset_window();
            last_status = Instant::now();
        }
        let progress = Duration::from_nanos(shared.progress_ns.load(Ordering::Relaxed));
        let quiet = start.elapsed().saturating_sub(progress);
        if quiet > STALL_REPORT && !shared.done.load(Ordering::Acquire) {
            if !stall_reported {
                eprintln!(
                    "rodshape: a read of the sensor has not returned for {} ms (the driver ignores read timeouts?)",
                    quiet.as_millis()
                );
                stall_reported = true;
            }
        } else {
            stall_reported = false;
        }
        if config.duration.is_some_and(|d| start.elapsed() >= d) {
            stop.store(true, Ordering::Release);
        }
        if config.stop_on_sink_error
            && let Some(s) = sink_threads.iter().find(|s| s.failed())
        {
            eprintln!("rodshape: stopping: the {} failed", s.name());
            stop.store(true, Ordering::Release);
        }
        if stop.load(Ordering::Acquire) || estimating.is_finished() {
            break;
        }
        thread::sleep(Duration::from_millis(10));
    }
    stop.store(true, Ordering::Release);
    let (final_config, source_counters, max_tip_deviation, feeds, base_pose_counts) =
        estimating.join().map_err(|_| DaemonError::Thread("estimating"))?;
    drop(feeds);
    while let Some(line) = log.pop() {
        eprintln!("rodshape: {line}");
    }
    say_pose_messages();
    report_events(&events, period);
    drain(&mut stages);
    for t in &sink_threads {
        t.finish();
    }
    let sinks: Vec<SinkSummary> = sink_threads.into_iter().map(sink::SinkThread::join).collect();
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let mut histograms: Vec<(String, hdrhistogram::Histogram<u64>)> = ["decoded", "estimated", "handed", "compute"]
        .into_iter()
        .zip([summary::DECODED, summary::ESTIMATED, summary::HANDED, summary::COMPUTE])
        .map(|(name, i)| (name.to_owned(), stages.total[i].clone()))
        .collect();
    for k in &sinks {
        if let Some(h) = &k.published_histogram {
            histograms.push((format!("written by {}", k.name), h.clone()));
        }
    }
    Ok(Summary {
        elapsed: start.elapsed(),
        decoded: load(&shared.decoded),
        estimated: load(&shared.estimated),
        shed: load(&shared.shed),
        rejected_wrench: load(&shared.rejected_wrench),
        non_finite_shape: load(&shared.non_finite_shape),
        misses: load(&shared.misses),
        flagged: stages.total_flagged,
        changes: load(&shared.changes),
        final_config: (final_config.scheme, final_config.segments),
        compute: Percentiles::of(&stages.total[summary::COMPUTE]),
        stages: StageLatency {
            decoded: Percentiles::of(&stages.total[summary::DECODED]),
            estimated: Percentiles::of(&stages.total[summary::ESTIMATED]),
            handed: Percentiles::of(&stages.total[summary::HANDED]),
        },
        sinks,
        source: source_counters,
        max_tip_deviation,
        timings_dropped: load(&shared.timings_dropped),
        non_finite_truth: load(&shared.non_finite_truth),
        unobservable: load(&shared.unobservable),
        max_tip_sigma: stages.max_tip_sigma,
        stale_gravity: load(&shared.stale_gravity),
        base_pose: base_pose_counts,
        histograms,
    })
}

/// The message for a shed sample; `period` is the sensor's sample period, s.
fn shed_message(seq: u64, backlog: usize, keeping_up: bool, cost_ns: u64, period: f64) -> String {
    if keeping_up {
        format!(
            "sample {seq} shed: {backlog} samples of one read would not clear before the sinks' rings overflow (at {} a sample)",
            us(cost_ns as f64)
        )
    } else {
        format!(
            "sample {seq} shed: {backlog} samples of one read would not clear within the budget, and a sample costs {} against a sample period of {} (overload)",
            us(cost_ns as f64),
            us(period * 1e9)
        )
    }
}

fn report_events(events: &ArrayQueue<Event>, period: f64) {
    while let Some(ev) = events.pop() {
        match ev {
            Event::Changed(c) => eprintln!(
                "rodshape: {} {}/{} -> {}/{} ({})",
                if c.down { "stepping down" } else { "stepping up" },
                c.from.scheme,
                c.from.segments,
                c.to.scheme,
                c.to.segments,
                if c.down {
                    "a run of deadline misses"
                } else {
                    "sustained slack"
                }
            ),
            Event::Rejected { seq, non_finite_shape } => eprintln!(
                "rodshape: sample {seq} not published: {}",
                if non_finite_shape {
                    "the shape overflowed"
                } else {
                    "the wrench is not finite"
                }
            ),
            Event::Shed {
                seq,
                backlog,
                keeping_up,
                cost_ns,
            } => eprintln!("rodshape: {}", shed_message(seq, backlog, keeping_up, cost_ns, period)),
        }
    }
}

fn status_line(
    stages: &Stages,
    window: Duration,
    shared: &Shared,
    sinks: &[sink::SinkThread],
    poses: Option<&base_pose::PoseCounters>,
) -> String {
    let c = Percentiles::of(&stages.window[summary::COMPUTE]);
    let e = Percentiles::of(&stages.window[summary::HANDED]);
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let mut text = format!(
        "rodshape: {:.0} Hz | tip [{:+.3} {:+.3} {:+.3}] m | compute p50 {} p99 {} | arrival->sinks p50 {} p99 {} max {} | misses {} | shed {} | rejected {} | CRC errors {} | lost {}",
        stages.window_estimates as f64 / window.as_secs_f64().max(1e-9),
        stages.last_tip.x,
        stages.last_tip.y,
        stages.last_tip.z,
        us(c.p50),
        us(c.p99),
        us(e.p50),
        us(e.p99),
        us(e.max),
        load(&shared.misses),
        load(&shared.shed),
        load(&shared.rejected_wrench) + load(&shared.non_finite_shape),
        load(&shared.crc_errors),
        load(&shared.lost),
    );
    if !stages.last_tip_sigma.is_nan() {
        text.push_str(&format!(
            " | tip_sigma {:.3e} m | unobservable {}",
            stages.last_tip_sigma,
            load(&shared.unobservable)
        ));
    }
    if let Some(p) = poses {
        text.push_str(&format!(
            " | base poses {} (rejected {}), stale gravity {}",
            p.accepted.load(Ordering::Relaxed),
            p.rejected.load(Ordering::Relaxed),
            load(&shared.stale_gravity)
        ));
    }
    for s in sinks {
        let (dropped, raw_dropped) = s.dropped();
        if dropped + raw_dropped > 0 {
            text.push_str(&format!(" | {} DROPPED {}", s.name(), dropped + raw_dropped));
        }
    }
    text
}

/// True when every decoded sample is accounted for:
/// `decoded = estimated + shed + rejected_wrench + non_finite_shape`.
pub fn accounting_holds(summary: &Summary) -> bool {
    summary.decoded == summary.estimated + summary.shed + summary.rejected_wrench + summary.non_finite_shape
}

#[cfg(test)]
mod tests {
    use super::shed_message;

    #[test]
    fn a_shed_sample_says_why_with_the_cost_it_was_judged_by() {
        assert_eq!(
            shed_message(7, 81, false, 150_000, 1.0 / 7000.0),
            "sample 7 shed: 81 samples of one read would not clear within the budget, and a sample \
             costs 150.0us against a sample period of 142.9us (overload)"
        );
        assert_eq!(
            shed_message(8, 5000, true, 300_000, 1e-3),
            "sample 8 shed: 5000 samples of one read would not clear before the sinks' rings overflow \
             (at 300.0us a sample)"
        );
    }
}
