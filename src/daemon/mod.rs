//! The real-time daemon: sensor in, shape out, every sample, within a per-sample budget.
//!
//! One thread reads, decodes, mounts and estimates, frame by frame in arrival
//! order (the estimating thread, [`Daemon::run`]): a burst of k frames gives k estimates,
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
//! (status line and summary), `controller` (stepping along the planner's front),
//! [`notify`] (systemd's readiness, status and watchdog), [`realtime`] (SCHED_FIFO and pinning),
//! [`wakeup`] (the machine's own wake-up floor, `rodshape bench wakeup`).

pub mod actuation;
pub mod base_pose;
pub mod config;
mod controller;
mod estimating;
pub mod notify;
mod overload;
pub mod realtime;
pub mod setpoints;
pub mod sink;
mod slot;
pub mod source;
pub mod summary;
pub mod wakeup;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;

pub use config::{ConfigError, DEFAULT_MAX_DYNAMIC_ERROR, DaemonConfig, UncertaintyConfig};
pub use controller::{Change, Controller};
use estimating::{Estimating, Feeds};
pub use overload::{COST_WINDOW, WARM_UP_ESTIMATES};
pub use sink::{RunStart, Sink, SinkError, SinkReport, SinkSummary};
use source::{Log, Source};
pub use summary::{Percentiles, StageLatency, Summary};
use summary::{Stages, Timing, us};

use crate::estimator::EstimateError;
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
    /// Estimates flagged `rotating_base` (the live base pose turns fast).
    rotating_base: AtomicU64,
    /// Estimates flagged `stale_actuation` (live actuation too old, or none yet).
    stale_actuation: AtomicU64,
    /// With `--error-estimate`: estimates flagged `inaccurate`, and the largest estimated
    /// tip error (m, as f64 bits: non-negative numbers order as their bits).
    inaccurate: AtomicU64,
    max_error_estimate: AtomicU64,
    /// With a `dynamic_error` bound: estimates flagged `dynamic`.
    dynamic: AtomicU64,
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
    /// The moving estimate (`--dynamics`) could not be built.
    #[error("--dynamics: {0}")]
    Dynamics(#[from] crate::dynamics::DynamicsError),
    /// Live actuation (`--actuation`) with what cannot take it yet, or for a rod that
    /// does not match the stream.
    #[error("--actuation: {0}")]
    Actuation(String),
}

/// The estimating thread's stack, bytes.
const ESTIMATING_STACK: usize = 8 << 20;

/// Functions a run calls on its estimating thread, for tests that watch the thread from
/// inside: passed per run in [`Extras::hooks`], so runs side by side in one process do not
/// see each other's. Plain `fn` pointers: calling one allocates nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct Hooks {
    /// Called just before the loop: `tests/it/no_allocation.rs` starts counting the thread's
    /// allocations with it.
    pub loop_start: Option<fn()>,
    /// Called last, after the loop and the source's `finish`: where that count ends.
    pub loop_end: Option<fn()>,
    /// Called right after each estimate, inside its timed span (so what it spends counts as
    /// the estimate's compute time and cost), with the sample's number:
    /// `tests/it/daemon_cold_start.rs` makes the first estimates of a run slow with it, as a
    /// cold start's are, or every estimate (a real overload).
    pub after_estimate: Option<fn(u64)>,
}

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
    /// `--busy-poll`: the spin stopped (nothing for [`BUSY_SPIN_LIMIT`]) or started again.
    Spinning(bool),
}

/// Most samples one poll of the source may deliver (a read's worth of frames).
pub const MAX_BATCH: usize = 4096;

/// How long the estimating thread waits in one poll of its source.
const POLL_TIMEOUT: Duration = Duration::from_millis(50);

/// `--busy-poll`: after this long without a sample the estimating thread stops spinning
/// and sleeps in its source's poll (a stopped or unplugged sensor does not keep a core busy
/// for nothing); the next sample starts the spin again. Both are said in the log.
pub const BUSY_SPIN_LIMIT: Duration = Duration::from_millis(100);

/// A read that has not returned for this long is reported (a driver ignoring its timeout).
const STALL_REPORT: Duration = Duration::from_secs(2);

/// One run of the daemon, put together before it starts: what to run ([`DaemonConfig`]),
/// where the estimates go (the sinks) and what else it computes or reads ([`Extras`]), each
/// only when asked for. [`Daemon::validate`] checks it all at once (the command line checks
/// nothing of it again); [`Daemon::run`] checks it and runs it on a source.
#[derive(Default)]
pub struct Daemon {
    /// What to run: the budget, the planner's front, the duration, the gravity.
    pub config: DaemonConfig,
    /// Where the estimates go, each on its own thread (none: only the summary).
    pub sinks: Vec<Box<dyn Sink>>,
    /// The covariance, the live base pose and the test hooks.
    pub extras: Extras,
}

impl Daemon {
    /// A run of `config` with no sinks and no extras.
    pub fn new(config: DaemonConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// These sinks too.
    pub fn with_sinks(mut self, sinks: Vec<Box<dyn Sink>>) -> Self {
        self.sinks.extend(sinks);
        self
    }

    /// With `uncertainty`, each estimate also carries its covariance ([`Extras::uncertainty`]).
    pub fn with_uncertainty(mut self, uncertainty: Option<UncertaintyConfig>) -> Self {
        self.extras.uncertainty = uncertainty;
        self
    }

    /// With `actuation`, each sample is estimated with the newest actuators' values of the
    /// stream ([`Extras::actuation`]).
    pub fn with_actuation(mut self, actuation: Option<actuation::ActuationStream>) -> Self {
        self.extras.actuation = actuation;
        self
    }

    /// With `base_pose`, each sample is estimated under the gravity of the newest base
    /// orientation of the stream ([`Extras::base_pose`]).
    pub fn with_base_pose(mut self, base_pose: Option<base_pose::BasePoseStream>) -> Self {
        self.extras.base_pose = base_pose;
        self
    }

    /// With `notify`, systemd hears when the run is ready, its status and, from the
    /// estimating loop's progress, the watchdog's pings ([`Extras::notify`]).
    pub fn with_notify(mut self, notify: Option<notify::Notifier>) -> Self {
        self.extras.notify = notify;
        self
    }

    /// With `floor`, the misses are said with the machine's floor beside them ([`Extras::floor`]).
    pub fn with_floor(mut self, floor: Option<Percentiles>) -> Self {
        self.extras.floor = floor;
        self
    }

    /// Test hooks on the estimating thread ([`Hooks`]).
    pub fn with_hooks(mut self, hooks: Hooks) -> Self {
        self.extras.hooks = hooks;
        self
    }

    /// These extras (replacing any set before).
    pub fn with_extras(mut self, extras: Extras) -> Self {
        self.extras = extras;
        self
    }

    /// Checks the configuration, the uncertainty's, and that `rod` has what they need (its
    /// mass, for a fixed base orientation or a live base pose).
    pub fn validate(&self, rod: &Rod) -> Result<(), DaemonError> {
        self.config.validate()?;
        if let Some(u) = &self.extras.uncertainty {
            u.validate()?;
        }
        let weighs = self.config.gravity.is_some() || self.extras.base_pose.is_some();
        if weighs && rod.linear_density().is_none() {
            return Err(EstimateError::NoMass.into());
        }
        if let Some(a) = &self.extras.actuation {
            self.validate_actuation(rod, a)?;
        }
        Ok(())
    }

    /// Live actuation needs a rod with the stream's actuators, and is not built yet with
    /// the moving estimate (the internal loads are the backbone's:
    /// `internal::ActuatedLoads`).
    fn validate_actuation(&self, rod: &Rod, a: &actuation::ActuationStream) -> Result<(), DaemonError> {
        let refuse = |m: String| Err(DaemonError::Actuation(m));
        if rod.actuators.len() != a.actuators() {
            return refuse(format!(
                "the stream reads {} values a datagram, the rod has {} [[actuator]] tables",
                a.actuators(),
                rod.actuators.len()
            ));
        }
        if self.config.dynamics || self.config.dynamic_error.is_some() {
            return refuse(
                "with a rod file's [dynamics] (or --dynamics): the moving estimate of an actuated rod is not built yet"
                    .into(),
            );
        }
        Ok(())
    }

    /// Runs the daemon on `rod` until `stop` is set or the duration ends and returns the
    /// summary (the log and the status line go through the `log` facade). Every decoded
    /// sample is estimated (or shed under overload, or rejected, each counted) and handed to
    /// each sink. For simulated sources the summary has the largest distance between the
    /// estimated and the true tip.
    pub fn run(self, rod: &Rod, source: Box<dyn Source>, stop: Arc<AtomicBool>) -> Result<Summary, DaemonError> {
        self.validate(rod)?;
        run_validated(rod, source, self.config, self.sinks, self.extras, stop)
    }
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
    /// `--actuation`: each sample is estimated with the newest actuators' values of this
    /// stream (one per `[[actuator]]` of the rod, in file order), taken from its slot per
    /// sample without waiting or allocating, and carries them in its record. A sample whose
    /// newest values arrived more than [`DaemonConfig::max_actuation_age`] before it, or
    /// that comes before the first (estimated with every value 0), is flagged
    /// `stale_actuation`.
    pub actuation: Option<actuation::ActuationStream>,
    /// systemd's notifications (a `Type=notify` unit): `READY=1` at the first decoded
    /// sample, `STATUS=` with each status line (every second when `stats_every` is `None`,
    /// then not logged), `WATCHDOG=1` every half watchdog interval while the estimating
    /// loop makes progress (none while it is stuck), `STOPPING=1` when the run ends.
    pub notify: Option<notify::Notifier>,
    /// Test hooks on the estimating thread (none by default).
    pub hooks: Hooks,
    /// The machine's wake-up floor, measured before the run ([`wakeup::floor`], as
    /// `rodshape run` does at start-up): the status line and the summary say the misses
    /// with its p99 beside them, `misses N (floor p99 X us)`.
    pub floor: Option<Percentiles>,
}

/// Runs a [`Daemon`] that [`Daemon::validate`] passed.
fn run_validated(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    sinks: Vec<Box<dyn Sink>>,
    extras: Extras,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let Extras {
        uncertainty,
        base_pose,
        actuation,
        notify,
        hooks,
        floor,
    } = extras;
    let period = source.sample_period();
    let mut estimating = Estimating::new(rod, &config, uncertainty.as_ref(), period, hooks)?;
    let max_points = estimating::max_segments(&config) + 1;
    let true_points = source.true_shape().map_or(0, <[_]>::len);
    let capacity = ring_capacity(period, config.ring_seconds);
    let room = sink::RecordRoom {
        max_points,
        true_points: Some(true_points),
        frames: false,
        covariance: uncertainty.is_some(),
        internal_points: if config.internal { max_points } else { 0 },
        tendon_forces: if config.internal {
            max_points * rod.actuators.len()
        } else {
            0
        },
        velocities: config.dynamics,
    };
    let (feeds, sink_threads) = start_sinks(sinks, capacity, room, &sink::RunStart::of(&config, period))?;
    let wants_true_shape = true_points > 0 && feeds.iter().any(sink::SinkFeed::wants_true_shape);
    estimating.reserve(
        wants_true_shape.then_some(true_points),
        feeds.iter().any(sink::SinkFeed::wants_frames),
    );
    let channels = Channels {
        shared: Arc::new(Shared::default()),
        events: Arc::new(ArrayQueue::new(256)),
        timings: Arc::new(ArrayQueue::new(capacity * 2)),
        log: Arc::new(ArrayQueue::new(256)),
        start: Instant::now(),
    };
    let pose_counts = base_pose.as_ref().map(|p| (p.describe().to_owned(), p.counters()));
    let pose_messages = base_pose.as_ref().map(base_pose::BasePoseStream::message_queue);
    let actuation_messages = actuation.as_ref().map(actuation::ActuationStream::message_queue);
    let actuation_counts = actuation.as_ref().map(actuation::ActuationStream::counters);
    let start_line = format!(
        "{}{}{} -> {}/{} (budget {} from arrival to the sinks{}){}",
        source.describe(),
        pose_counts.as_ref().map(|(d, _)| format!(", {d}")).unwrap_or_default(),
        actuation
            .as_ref()
            .map(|a| format!(", {}", a.describe()))
            .unwrap_or_default(),
        config.front[config.start].scheme,
        config.front[config.start].segments,
        us(config.budget_ns),
        if config.pinned { ", pinned" } else { "" },
        if config.realtime { ", real-time requested" } else { "" }
    );
    log::info!("{start_line}");
    if let Some(placement) = source.placement() {
        log::info!("sensor: {placement}");
    }
    let thread = EstimatingThread {
        estimating,
        source,
        feeds,
        base_pose,
        actuation,
        hooks,
        placement: realtime::Placement {
            realtime: config.realtime,
            cpu: config.cpu,
        },
        busy_poll: config.busy_poll,
    };
    let handle = thread.spawn(&channels, Arc::clone(&stop))?;
    let reporter = Reporter {
        channels: &channels,
        period,
        pose_messages,
        actuation_messages,
        actuation_counts,
        pose_counts: pose_counts.map(|(_, c)| c),
        stages: Stages::new(),
        systemd: notify.map(|n| Systemd::new(n, start_line)),
        floor,
        error_estimate: config.error_estimate.is_some(),
        dynamic_error: config.dynamic_error.is_some(),
    };
    reporter
        .run(&config, &sink_threads, &handle, &stop)
        .summary(handle, sink_threads)
}

/// Starts each sink on its thread, with rings of `capacity` and records with `room`.
fn start_sinks(
    sinks: Vec<Box<dyn Sink>>,
    capacity: usize,
    room: sink::RecordRoom,
    run: &sink::RunStart,
) -> Result<(Vec<sink::SinkFeed>, Vec<sink::SinkThread>), DaemonError> {
    let mut feeds = Vec::with_capacity(sinks.len());
    let mut threads = Vec::with_capacity(sinks.len());
    for mut s in sinks {
        s.begin(run).map_err(|e| DaemonError::Io {
            what: format!("starting the {} sink", s.name()),
            message: e.to_string(),
        })?;
        let (feed, thread) = sink::start(s, capacity, room)?;
        feeds.push(feed);
        threads.push(thread);
    }
    Ok((feeds, threads))
}

/// How many items a sink's ring holds: `ring_seconds` of samples, at least 1024.
fn ring_capacity(period: f64, ring_seconds: f64) -> usize {
    let rate = if period.is_finite() && period > 0.0 {
        1.0 / period
    } else {
        1000.0
    };
    ((rate * ring_seconds).ceil() as usize).clamp(1024, 1 << 20)
}

/// What the estimating thread and the calling thread share: counts, events, timings, the
/// source's log (lock-free queues: the estimating thread never waits on them).
struct Channels {
    shared: Arc<Shared>,
    events: Arc<ArrayQueue<Event>>,
    timings: Arc<ArrayQueue<Timing>>,
    log: Arc<Log>,
    start: Instant,
}

/// What the estimating thread hands back when it is done.
struct Finished {
    config: crate::plan::Measurement,
    source: source::SourceCounters,
    source_end: Option<source::SourceEnd>,
    max_tip_deviation: Option<f64>,
    base_pose: Option<base_pose::PoseCounts>,
    actuation: Option<actuation::ActuationCounts>,
}

/// The estimating thread's state: read, decode, mount, estimate, hand on.
struct EstimatingThread {
    estimating: Estimating,
    source: Box<dyn Source>,
    feeds: Vec<sink::SinkFeed>,
    base_pose: Option<base_pose::BasePoseStream>,
    actuation: Option<actuation::ActuationStream>,
    hooks: Hooks,
    placement: realtime::Placement,
    busy_poll: bool,
}

impl EstimatingThread {
    /// Starts the thread; it runs until `stop` is set.
    fn spawn(self, channels: &Channels, stop: Arc<AtomicBool>) -> Result<thread::JoinHandle<Finished>, DaemonError> {
        let (shared, events, timings, log, start) = (
            Arc::clone(&channels.shared),
            Arc::clone(&channels.events),
            Arc::clone(&channels.timings),
            Arc::clone(&channels.log),
            channels.start,
        );
        // The main thread's 8 MiB, not a spawned thread's 2: an unoptimised build's passes
        // (the actuated ones above all) need more than 2 MiB of stack.
        thread::Builder::new()
            .name("rodshape-estimate".into())
            .stack_size(ESTIMATING_STACK)
            .spawn(move || self.run(&shared, &events, &timings, &log, start, &stop))
            .map_err(|_| DaemonError::Thread("estimating"))
    }

    /// The loop: every sample of every poll, oldest first, until `stop`.
    fn run(
        mut self,
        shared: &Shared,
        events: &ArrayQueue<Event>,
        timings: &ArrayQueue<Timing>,
        log: &Log,
        start: Instant,
        stop: &AtomicBool,
    ) -> Finished {
        if self.placement.realtime || self.placement.cpu.is_some() || self.busy_poll {
            source::log(log, realtime::place(self.placement));
        }
        // `--busy-poll`: spin on the source while it streams (`spinning`), sleep in its poll
        // after BUSY_SPIN_LIMIT without a sample (`idle_since`).
        let busy = self.busy_poll && self.busy_poll_source(log);
        let (mut spinning, mut idle_since) = (busy, None::<Instant>);
        let mut batch: Vec<WrenchSample> = Vec::with_capacity(MAX_BATCH);
        if let Some(hook) = self.hooks.loop_start {
            hook();
        }
        // Until stopped, or until the source ends by itself (a file's end or its bad row).
        while !stop.load(Ordering::Acquire) && self.source.end().is_none() {
            batch.clear();
            let timeout = if spinning { Duration::ZERO } else { POLL_TIMEOUT };
            self.source.poll(timeout, &mut batch, log);
            // What is in the batch counts, whatever a source says it delivered.
            let n = batch.len();
            let decoded_at = Instant::now();
            shared.progress_ns.store(
                decoded_at.saturating_duration_since(start).as_nanos() as u64,
                Ordering::Relaxed,
            );
            if n == 0 {
                if spinning {
                    let since = *idle_since.get_or_insert(decoded_at);
                    if decoded_at.saturating_duration_since(since) >= BUSY_SPIN_LIMIT {
                        spinning = false;
                        let _ = events.push(Event::Spinning(false));
                    } else {
                        std::hint::spin_loop();
                    }
                }
                continue;
            }
            if busy {
                idle_since = None;
                if !spinning {
                    spinning = true;
                    let _ = events.push(Event::Spinning(true));
                }
            }
            shared.decoded.fetch_add(n as u64, Ordering::Relaxed);
            let faults = self.source.counters().faults;
            shared.crc_errors.store(faults.crc_errors, Ordering::Relaxed);
            shared.lost.store(faults.lost_samples, Ordering::Relaxed);
            self.estimate_batch(&batch, decoded_at, shared, events, timings);
            for f in &self.feeds {
                f.wake();
            }
        }
        let source = self.source.finish();
        let base_pose = self.base_pose.as_mut().map(base_pose::BasePoseStream::finish);
        let actuation = self.actuation.as_mut().map(actuation::ActuationStream::finish);
        shared.done.store(true, Ordering::Release);
        if let Some(hook) = self.hooks.loop_end {
            hook();
        }
        Finished {
            config: self.estimating.current(),
            source,
            source_end: self.source.end().cloned(),
            max_tip_deviation: self.estimating.max_deviation(),
            base_pose,
            actuation,
        }
    }

    /// `--busy-poll`: whether the source can spin (said in the log either way).
    fn busy_poll_source(&mut self, log: &Log) -> bool {
        match self.source.busy_poll() {
            Ok(what) => {
                source::log(log, what);
                true
            }
            Err(why) => {
                source::log(
                    log,
                    format!("busy-poll: not for this source ({why}); sleeping in its poll"),
                );
                false
            }
        }
    }

    /// One poll's samples, oldest first: each estimated and handed on, its timing queued.
    fn estimate_batch(
        &mut self,
        batch: &[WrenchSample],
        decoded_at: Instant,
        shared: &Shared,
        events: &ArrayQueue<Event>,
        timings: &ArrayQueue<Timing>,
    ) {
        let n = batch.len();
        let mut feeds = Feeds {
            source: &*self.source,
            sinks: &mut self.feeds,
            base_pose: self.base_pose.as_mut(),
            actuation: self.actuation.as_mut(),
        };
        for (i, sample) in batch.iter().enumerate() {
            let Some(mut timing) = self.estimating.process(sample, i, n - i, &mut feeds, shared, events) else {
                continue;
            };
            // A long read: wake the sinks on the way, so their rings drain meanwhile.
            if i % 64 == 63 {
                for f in feeds.sinks.iter() {
                    f.wake();
                }
            }
            timing.decoded_ns = decoded_at.saturating_duration_since(sample.read_time).as_nanos() as u64;
            if timings.push(timing).is_err() {
                shared.timings_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The calling thread's part: the log, the status line, the stall watchdog, the duration,
/// and at the end the summary.
struct Reporter<'a> {
    channels: &'a Channels,
    period: f64,
    pose_messages: Option<Arc<base_pose::PoseMessages>>,
    actuation_messages: Option<Arc<ArrayQueue<String>>>,
    actuation_counts: Option<Arc<actuation::ActuationCounters>>,
    pose_counts: Option<Arc<base_pose::PoseCounters>>,
    stages: Stages,
    systemd: Option<Systemd>,
    floor: Option<Percentiles>,
    /// `--error-estimate` is on (the summary says what it found).
    error_estimate: bool,
    /// The `dynamic_error` bound is on (the summary counts the `dynamic` estimates).
    dynamic_error: bool,
}

/// What the calling thread tells systemd, and when it last did.
struct Systemd {
    notifier: notify::Notifier,
    /// The run's start line, the status until the first status line.
    start_line: String,
    ready: bool,
    /// The estimating thread's progress (`Shared::progress_ns`) at the last ping, and when.
    pinged_progress: u64,
    pinged_at: Option<Instant>,
    /// A notification could not be sent (said once).
    failed: bool,
}

impl Systemd {
    fn new(notifier: notify::Notifier, start_line: String) -> Self {
        Self {
            notifier,
            start_line,
            ready: false,
            pinged_progress: 0,
            pinged_at: None,
            failed: false,
        }
    }

    /// Sends `state`; a failure is said once and the run goes on.
    fn send(&mut self, state: &str) {
        if let Err(e) = self.notifier.notify(state)
            && !std::mem::replace(&mut self.failed, true)
        {
            log::warn!("cannot notify systemd ({e}); the run goes on");
        }
    }

    /// `READY=1` at the first decoded sample; `WATCHDOG=1` when the estimating thread has
    /// returned from its source since the last ping and half the watchdog interval has
    /// passed: a loop stuck in a read or an estimate pings no more.
    fn step(&mut self, shared: &Shared) {
        if !self.ready && shared.decoded.load(Ordering::Relaxed) > 0 {
            self.ready = true;
            let state = format!("READY=1\nSTATUS={}", notify::one_line(&self.start_line));
            self.send(&state);
        }
        let Some(interval) = self.notifier.watchdog() else {
            return;
        };
        let progress = shared.progress_ns.load(Ordering::Relaxed);
        let due = self.pinged_at.is_none_or(|t| t.elapsed() >= interval / 2);
        if due && progress != self.pinged_progress {
            self.send("WATCHDOG=1");
            self.pinged_progress = progress;
            self.pinged_at = Some(Instant::now());
        }
    }

    fn status(&mut self, line: &str) {
        let state = format!("STATUS={}", notify::one_line(line));
        self.send(&state);
    }
}

impl Reporter<'_> {
    /// Reports until `stop` is set (by the caller, the duration or a failed sink), or the
    /// estimating thread ends.
    fn run(
        mut self,
        config: &DaemonConfig,
        sinks: &[sink::SinkThread],
        estimating: &thread::JoinHandle<Finished>,
        stop: &AtomicBool,
    ) -> Self {
        let start = self.channels.start;
        let shared = &self.channels.shared;
        let mut last_status = Instant::now();
        let mut stall_reported = false;
        // systemd's status follows the status line; without one, every second, unlogged.
        let status_every = config
            .stats_every
            .or(self.systemd.as_ref().map(|_| Duration::from_secs(1)));
        loop {
            self.drain();
            if let Some(s) = self.systemd.as_mut() {
                s.step(shared);
            }
            if let Some(every) = status_every
                && last_status.elapsed() >= every
            {
                let line = status_line(
                    &self.stages,
                    last_status.elapsed(),
                    shared,
                    sinks,
                    self.pose_counts.as_deref(),
                    self.actuation_counts.as_deref(),
                    self.floor.as_ref(),
                );
                if config.stats_every.is_some() {
                    log::info!("{line}");
                }
                if let Some(s) = self.systemd.as_mut() {
                    s.status(&line);
                }
                self.stages.reset_window();
                last_status = Instant::now();
            }
            let progress = Duration::from_nanos(shared.progress_ns.load(Ordering::Relaxed));
            let quiet = start.elapsed().saturating_sub(progress);
            if quiet > STALL_REPORT && !shared.done.load(Ordering::Acquire) {
                if !stall_reported {
                    log::warn!(
                        "a read of the sensor has not returned for {} ms (the driver ignores read timeouts?)",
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
                && let Some(s) = sinks.iter().find(|s| s.failed())
            {
                log::warn!("stopping: the {} failed", s.name());
                stop.store(true, Ordering::Release);
            }
            if stop.load(Ordering::Acquire) || estimating.is_finished() {
                break;
            }
            thread::sleep(Duration::from_millis(10));
        }
        stop.store(true, Ordering::Release);
        if let Some(s) = self.systemd.as_mut() {
            s.send("STOPPING=1\nSTATUS=stopping: flushing the sinks");
        }
        self
    }

    /// Says what the threads queued (the source's log, the base pose's messages, the
    /// events) and takes the timings into the histograms.
    fn drain(&mut self) {
        while let Some(line) = self.channels.log.pop() {
            log::warn!("{line}");
        }
        for m in [&self.pose_messages, &self.actuation_messages].into_iter().flatten() {
            while let Some(line) = m.pop() {
                log::warn!("{line}");
            }
        }
        report_events(&self.channels.events, self.period);
        while let Some(t) = self.channels.timings.pop() {
            self.stages.record(&t);
        }
    }

    /// Joins the estimating thread and the sinks (each flushed) and sums the run up.
    fn summary(
        mut self,
        estimating: thread::JoinHandle<Finished>,
        sink_threads: Vec<sink::SinkThread>,
    ) -> Result<Summary, DaemonError> {
        let finished = estimating.join().map_err(|_| DaemonError::Thread("estimating"))?;
        self.drain();
        for t in &sink_threads {
            t.finish();
        }
        let sinks: Vec<SinkSummary> = sink_threads.into_iter().map(sink::SinkThread::join).collect();
        let (shared, stages) = (&self.channels.shared, &self.stages);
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
            elapsed: self.channels.start.elapsed(),
            decoded: load(&shared.decoded),
            estimated: load(&shared.estimated),
            shed: load(&shared.shed),
            rejected_wrench: load(&shared.rejected_wrench),
            non_finite_shape: load(&shared.non_finite_shape),
            misses: load(&shared.misses),
            flagged: stages.total_flagged,
            changes: load(&shared.changes),
            final_config: (finished.config.scheme, finished.config.segments),
            compute: Percentiles::of(&stages.total[summary::COMPUTE]),
            stages: StageLatency {
                decoded: Percentiles::of(&stages.total[summary::DECODED]),
                estimated: Percentiles::of(&stages.total[summary::ESTIMATED]),
                handed: Percentiles::of(&stages.total[summary::HANDED]),
            },
            sinks,
            source: finished.source,
            source_end: finished.source_end,
            max_tip_deviation: finished.max_tip_deviation,
            timings_dropped: load(&shared.timings_dropped),
            non_finite_truth: load(&shared.non_finite_truth),
            unobservable: load(&shared.unobservable),
            max_tip_sigma: stages.max_tip_sigma,
            stale_gravity: load(&shared.stale_gravity),
            rotating_base: load(&shared.rotating_base),
            errors: self.error_estimate.then(|| summary::ErrorCounts {
                inaccurate: load(&shared.inaccurate),
                max: f64::from_bits(load(&shared.max_error_estimate)),
            }),
            dynamic: self.dynamic_error.then(|| load(&shared.dynamic)),
            base_pose: finished.base_pose,
            actuation: finished.actuation.map(|counts| summary::ActuationSummary {
                counts,
                stale: load(&shared.stale_actuation),
            }),
            floor: self.floor,
            histograms,
        })
    }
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
            Event::Changed(c) => log::info!(
                "{} {}/{} -> {}/{} ({})",
                if c.down { "stepping down" } else { "stepping up" },
                c.from.scheme,
                c.from.segments,
                c.to.scheme,
                c.to.segments,
                c.why
            ),
            Event::Rejected { seq, non_finite_shape } => log::warn!(
                "sample {seq} not published: {}",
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
            } => log::warn!("{}", shed_message(seq, backlog, keeping_up, cost_ns, period)),
            Event::Spinning(true) => log::info!("busy-poll: the sensor streams again; spinning"),
            Event::Spinning(false) => log::warn!(
                "busy-poll: no sample for {} ms; sleeping in the poll until the sensor streams again",
                BUSY_SPIN_LIMIT.as_millis()
            ),
        }
    }
}

fn status_line(
    stages: &Stages,
    window: Duration,
    shared: &Shared,
    sinks: &[sink::SinkThread],
    poses: Option<&base_pose::PoseCounters>,
    actuation: Option<&actuation::ActuationCounters>,
    floor: Option<&Percentiles>,
) -> String {
    let c = Percentiles::of(&stages.window[summary::COMPUTE]);
    let e = Percentiles::of(&stages.window[summary::HANDED]);
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let mut text = format!(
        "{:.0} Hz | tip [{:+.3} {:+.3} {:+.3}] m | compute p50 {} p99 {} | arrival->sinks p50 {} p99 {} max {} | {} | shed {} | rejected {} | CRC errors {} | lost {}",
        stages.window_estimates as f64 / window.as_secs_f64().max(1e-9),
        stages.last_tip.x,
        stages.last_tip.y,
        stages.last_tip.z,
        us(c.p50),
        us(c.p99),
        us(e.p50),
        us(e.p99),
        us(e.max),
        summary::misses_with_floor(load(&shared.misses), floor),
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
        let p = p.snapshot();
        let reasons = match p.reasons() {
            r if r.is_empty() => r,
            r => format!(": {r}"),
        };
        text.push_str(&format!(
            " | base poses {} (rejected {}{reasons}), stale gravity {}, rotating base {}",
            p.accepted,
            p.rejected,
            load(&shared.stale_gravity),
            load(&shared.rotating_base)
        ));
    }
    if let Some(a) = actuation {
        let a = a.snapshot();
        let reasons = match a.reasons() {
            r if r.is_empty() => r,
            r => format!(": {r}"),
        };
        text.push_str(&format!(
            " | actuation {} (rejected {}{reasons}), stale actuation {}",
            a.accepted,
            a.rejected,
            load(&shared.stale_actuation)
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
