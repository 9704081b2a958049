//! The real-time daemon: sensor in, shape out, within a per-sample budget.
//!
//! Three threads:
//!
//! - the source thread reads the sensor (serial I/O, frame sync, reconnects) and
//!   puts each sample into a lock-free single slot (a newer sample replaces an
//!   unread one, which is counted skipped) and, when recording, into the recorder queue;
//! - the estimator thread takes the newest sample, estimates the shape with a
//!   prebuilt estimator (no allocation, no I/O, no lock), measures its compute
//!   time against the budget, and hands a pooled record to the publisher
//!   (when the pool is empty the publish is dropped and counted, the estimator never waits);
//! - the calling thread publishes (stdout JSON lines, UDP, recorder), prints the
//!   status line and the summary, and ends the run.

mod controller;
pub mod mcap_record;
pub mod output;
pub mod source;

use std::io::Write;
use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use hdrhistogram::Histogram;

pub use controller::{Change, Controller};
use output::{Clock, Estimate, flags, status_flags};
use source::{Source, SourceCounters};

use crate::estimator::{EstimateError, Estimator};
use crate::plan::Measurement;
use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::sensor::WrenchSample;

/// How the daemon runs.
#[derive(Clone, Debug)]
pub struct DaemonConfig {
    /// Per-sample compute budget, ns.
    pub budget_ns: f64,
    /// What to step along, cheapest first (the planner's front up to its choice,
    /// or one pinned configuration).
    pub front: Vec<Measurement>,
    /// Start at this index of `front`.
    pub start: usize,
    /// True when the configuration is pinned (`--scheme/--segments`).
    pub pinned: bool,
    /// Write every estimate as a JSON line on stdout.
    pub jsonl: bool,
    /// Send estimates as UDP datagrams to this address, at most `publish_hz` a second.
    pub udp: Option<String>,
    /// Decimation of the UDP stream, Hz.
    pub publish_hz: f64,
    /// Record the raw wrench stream and the published shapes to this file (JSON lines).
    pub record: Option<std::path::PathBuf>,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Print a status line this often.
    pub stats_every: Option<Duration>,
    /// Ask for real-time priority and pin the estimator to the last CPU.
    pub realtime: bool,
}

impl DaemonConfig {
    /// One pinned configuration and a budget; no sinks, no duration, no status line.
    /// Set the other fields with struct update syntax.
    pub fn pinned(scheme: Scheme, segments: usize, budget_ns: f64) -> Self {
        Self {
            budget_ns,
            front: vec![Measurement::unmeasured(scheme, segments)],
            start: 0,
            pinned: true,
            jsonl: false,
            udp: None,
            publish_hz: 60.0,
            record: None,
            duration: None,
            stats_every: None,
            realtime: false,
        }
    }
}

/// Counts the threads share (atomics: no locks on the hot path).
#[derive(Debug, Default)]
struct Shared {
    received: AtomicU64,
    skipped: AtomicU64,
    estimated: AtomicU64,
    misses: AtomicU64,
    rejected_wrench: AtomicU64,
    non_finite_shape: AtomicU64,
    publish_dropped: AtomicU64,
    record_dropped: AtomicU64,
    changes: AtomicU64,
    /// Set by the source thread when it has handed on its last sample.
    source_done: AtomicBool,
    /// The source's CRC errors and lost samples so far (for the status line).
    crc_errors: AtomicU64,
    lost: AtomicU64,
}

/// What happened in a run, for the summary and for tests.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Wall time of the run.
    pub elapsed: Duration,
    /// Samples the source handed to the daemon.
    pub received: u64,
    /// Samples replaced in the slot before the estimator took them.
    pub skipped: u64,
    /// Samples estimated (published or rejected).
    pub estimated: u64,
    /// Estimates over the budget.
    pub misses: u64,
    /// Samples whose wrench was not finite (never published).
    pub rejected_wrench: u64,
    /// Estimates whose shape overflowed (never published).
    pub non_finite_shape: u64,
    /// Estimates published.
    pub published: u64,
    /// Estimates not published because the publisher was behind.
    pub publish_dropped: u64,
    /// Raw samples not recorded because the recorder was behind.
    pub record_dropped: u64,
    /// Published estimates carrying a sensor status flag.
    pub flagged: u64,
    /// Configuration changes.
    pub changes: u64,
    /// The configuration at the end.
    pub final_config: (Scheme, usize),
    /// Compute time per estimate, ns.
    pub compute: Percentiles,
    /// Frame arrival to published, ns.
    pub end_to_end: Percentiles,
    /// The source's counters.
    pub source: SourceCounters,
    /// Largest distance between the estimated and the true tip (simulated sources), m.
    pub max_tip_deviation: Option<f64>,
}

/// Percentiles of a latency histogram, ns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Count.
    pub count: u64,
}

impl Percentiles {
    fn of(h: &Histogram<u64>) -> Self {
        Self {
            p50: h.value_at_quantile(0.5) as f64,
            p99: h.value_at_quantile(0.99) as f64,
            p999: h.value_at_quantile(0.999) as f64,
            max: h.max() as f64,
            count: h.len(),
        }
    }
}

fn us(ns: f64) -> String {
    if ns >= 1e6 {
        format!("{:.1}ms", ns / 1e6)
    } else {
        format!("{:.1}us", ns / 1e3)
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.source.faults;
        writeln!(f, "rodshape run summary ({:.1} s)", self.elapsed.as_secs_f64())?;
        writeln!(
            f,
            "  samples: {} received, {} estimated, {} skipped (newer arrived first), {} published, {} publish dropped",
            self.received, self.estimated, self.skipped, self.published, self.publish_dropped
        )?;
        writeln!(
            f,
            "  rejected: {} non-finite wrenches, {} non-finite shapes; {} flagged by sensor status",
            self.rejected_wrench, self.non_finite_shape, self.flagged
        )?;
        writeln!(
            f,
            "  deadline misses: {}; configuration changes: {}; final {}/{}",
            self.misses, self.changes, self.final_config.0, self.final_config.1
        )?;
        for (name, p) in [("compute", &self.compute), ("end-to-end", &self.end_to_end)] {
            writeln!(
                f,
                "  {name}: p50 {} p99 {} p99.9 {} max {} (n = {})",
                us(p.p50),
                us(p.p99),
                us(p.p999),
                us(p.max),
                p.count
            )?;
        }
        write!(
            f,
            "  sensor: {} frames, {} CRC errors, {} bytes skipped, {} sync losses, {} lost (timestamps), \
             {} non-finite, {} skipped by the reader, {} reconnects",
            s.frames,
            s.crc_errors,
            s.bytes_skipped,
            s.sync_losses,
            s.lost_samples,
            s.non_finite,
            self.source.skipped,
            self.source.reconnects
        )?;
        if self.record_dropped > 0 {
            write!(f, "\n  recorder dropped {} raw samples", self.record_dropped)?;
        }
        if let Some(d) = self.max_tip_deviation {
            write!(f, "\n  largest distance from the true tip: {d:.3e} m")?;
        }
        Ok(())
    }
}

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DaemonError {
    /// An estimator could not be built.
    #[error(transparent)]
    Estimator(#[from] EstimateError),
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

const POOL: usize = 64;

/// Called on the estimator thread just before its loop, when set. A test hook:
/// `tests/no_allocation.rs` marks the thread with it to count its allocations.
#[doc(hidden)]
pub static ESTIMATOR_LOOP_START: std::sync::OnceLock<fn()> = std::sync::OnceLock::new();

/// Events the estimator thread reports (Copy: no allocation on the hot path).
#[derive(Clone, Copy, Debug)]
enum Event {
    Changed(Change),
    Rejected { seq: u64, non_finite_shape: bool },
}

/// Sinks beside [`DaemonConfig`]'s, off the real-time path.
#[derive(Default)]
pub struct Sinks {
    /// The live viewer's tap (`rodshape run --viewer`).
    pub viewer: Option<crate::viewer::ViewerTap>,
}

/// Runs the daemon until `stop` is set or the duration ends and returns the
/// summary (logs and the status line go to stderr). For simulated sources the
/// summary has the largest distance between the estimated and the true tip.
pub fn run(
    rod: &Rod,
    source: Box<dyn Source>,
    config: DaemonConfig,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    run_with(rod, source, config, Sinks::default(), stop)
}

/// [`run`] with extra sinks.
pub fn run_with(
    rod: &Rod,
    mut source: Box<dyn Source>,
    config: DaemonConfig,
    sinks: Sinks,
    stop: Arc<AtomicBool>,
) -> Result<Summary, DaemonError> {
    let mut estimators: Vec<Estimator> = config
        .front
        .iter()
        .map(|m| Estimator::new(rod, m.scheme, m.segments))
        .collect::<Result<_, _>>()?;
    let max_segments = config.front.iter().map(|m| m.segments).max().unwrap_or(1);
    let mut shapes: Vec<_> = estimators.iter().map(|e| e.new_shape()).collect();
    let shared = Arc::new(Shared::default());
    let slot: Arc<ArrayQueue<WrenchSample>> = Arc::new(ArrayQueue::new(1));
    let free: Arc<ArrayQueue<Box<Estimate>>> = Arc::new(ArrayQueue::new(POOL));
    let ready: Arc<ArrayQueue<Box<Estimate>>> = Arc::new(ArrayQueue::new(POOL));
    for _ in 0..POOL {
        let _ = free.push(Box::new(Estimate::with_capacity(max_segments)));
    }
    let events: Arc<ArrayQueue<Event>> = Arc::new(ArrayQueue::new(256));
    let raw: Arc<ArrayQueue<WrenchSample>> = Arc::new(ArrayQueue::new(8192));
    let recording = config.record.is_some();
    let (mut viewer, true_shapes) = match sinks.viewer {
        Some(tap) => {
            let (sink, shapes) = crate::viewer::ViewerSink::new(tap, source.true_shape().map_or(0, |s| s.len()));
            (Some(sink), Some(shapes))
        }
        None => (None, None),
    };
    let (log_tx, log_rx) = mpsc::channel::<String>();
    let clock = Clock::new();
    let start = Instant::now();
    let publisher_thread = thread::current();
    eprintln!(
        "rodshape: {} -> {}/{} (budget {}{}){}",
        source.describe(),
        config.front[config.start].scheme,
        config.front[config.start].segments,
        us(config.budget_ns),
        if config.pinned { ", pinned" } else { "" },
        if config.realtime { ", real-time requested" } else { "" }
    );

    // The estimator thread.
    let estimator_thread = {
        let (shared, slot, free, ready, events) = (
            Arc::clone(&shared),
            Arc::clone(&slot),
            Arc::clone(&free),
            Arc::clone(&ready),
            Arc::clone(&events),
        );
        let mut controller = Controller::new(config.front.clone(), config.start, config.budget_ns, config.pinned);
        let budget = config.budget_ns;
        let realtime = config.realtime;
        let log = log_tx.clone();
        let publisher_thread = publisher_thread.clone();
        thread::Builder::new()
            .name("rodshape-estimator".into())
            .spawn(move || {
                if realtime {
                    let _ = log.send(make_realtime());
                }
                drop(log);
                if let Some(hook) = ESTIMATOR_LOOP_START.get() {
                    hook();
                }
                loop {
                    let Some(sample) = slot.pop() else {
                        // The last sample the source hands on is still estimated.
                        if shared.source_done.load(Ordering::Acquire) {
                            break;
                        }
                        thread::park_timeout(Duration::from_millis(20));
                        continue;
                    };
                    let i = controller.index();
                    let (est, shape) = (&mut estimators[i], &mut shapes[i]);
                    let t0 = Instant::now();
                    let result = est.estimate(&sample.wrench, shape);
                    let compute_ns = t0.elapsed().as_nanos() as u64;
                    shared.estimated.fetch_add(1, Ordering::Relaxed);
                    let miss = compute_ns as f64 > budget;
                    if miss {
                        shared.misses.fetch_add(1, Ordering::Relaxed);
                    }
                    if let Some(change) = controller.observe(compute_ns as f64) {
                        shared.changes.fetch_add(1, Ordering::Relaxed);
                        let _ = events.push(Event::Changed(change));
                    }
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
                    let Some(mut rec) = free.pop() else {
                        shared.publish_dropped.fetch_add(1, Ordering::Relaxed);
                        continue;
                    };
                    rec.sample = sample;
                    rec.scheme = est.scheme();
                    rec.segments = est.segments();
                    rec.compute_ns = compute_ns;
                    rec.positions.clear();
                    rec.positions.extend_from_slice(&shape.positions);
                    rec.tip_rotation = shape.tip_rotation();
                    rec.true_tip = None;
                    rec.flags = status_flags(sample.status)
                        | if miss { flags::DEADLINE_MISS } else { 0 }
                        | if est.diagnostics().corrector_converged() {
                            0
                        } else {
                            flags::CORRECTOR_RESIDUAL
                        }
                        | if est.diagnostics().unresolved {
                            flags::UNRESOLVED
                        } else {
                            0
                        };
                    // `ready` has the pool's capacity: this push cannot fail.
                    let _ = ready.push(rec);
                    publisher_thread.unpark();
                }
                controller.current()
            })
            .map_err(|_| DaemonError::Thread("estimator"))?
    };

    // The source thread.
    let source_thread = {
        let (shared, slot, raw, stop) = (
            Arc::clone(&shared),
            Arc::clone(&slot),
            Arc::clone(&raw),
            Arc::clone(&stop),
        );
        let estimator = estimator_thread.thread().clone();
        let log = log_tx.clone();
        let true_tips: Arc<ArrayQueue<(u64, glam::DVec3)>> = Arc::new(ArrayQueue::new(POOL * 4));
        let tips = Arc::clone(&true_tips);
        let handle = thread::Builder::new()
            .name("rodshape-source".into())
            .spawn(move || {
                while !stop.load(Ordering::Acquire) {
                    let Some(sample) = source.next(Duration::from_millis(200), &log) else {
                        continue;
                    };
                    shared.received.fetch_add(1, Ordering::Relaxed);
                    let faults = source.counters().faults;
                    shared.crc_errors.store(faults.crc_errors, Ordering::Relaxed);
                    shared.lost.store(faults.lost_samples, Ordering::Relaxed);
                    if let Some((_, tip)) = source.truth() {
                        tips.force_push((sample.sequence, tip));
                    }
                    if let (Some(shapes), Some(shape)) = (&true_shapes, source.true_shape()) {
                        shapes.put(sample.sequence, shape);
                    }
                    if recording && raw.push(sample).is_err() {
                        shared.record_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                    if slot.force_push(sample).is_some() {
                        shared.skipped.fetch_add(1, Ordering::Relaxed);
                    }
                    estimator.unpark();
                }
                let counters = source.finish();
                shared.source_done.store(true, Ordering::Release);
                estimator.unpark();
                counters
            })
            .map_err(|_| DaemonError::Thread("source"))?;
        (handle, true_tips)
    };
    let (source_thread, true_tips) = source_thread;
    drop(log_tx);

    // Publishing, on this thread.
    let mut publisher = Publisher::new(&config, rod, clock)?;
    let mut last_status = Instant::now();
    let mut interval = Interval::new();
    let mut truth = Truth {
        recent: Vec::with_capacity(POOL * 4),
        max_deviation: None,
    };
    loop {
        let mut busy = false;
        while let Ok(line) = log_rx.try_recv() {
            eprintln!("rodshape: {line}");
        }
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
            }
        }
        while let Some(s) = raw.pop() {
            busy = true;
            publisher.record_raw(&s)?;
        }
        while let Some(rec) = ready.pop() {
            busy = true;
            let rec = truth.publish(rec, &true_tips, &mut publisher, &mut interval)?;
            if let Some(v) = &mut viewer {
                v.publish(&rec, shared.misses.load(Ordering::Relaxed));
            }
            let _ = free.push(rec);
        }
        publisher.tick()?;
        if let Some(every) = config.stats_every {
            if last_status.elapsed() >= every {
                eprintln!("{}", interval.status_line(last_status.elapsed(), &shared));
                interval.reset_window();
                last_status = Instant::now();
            }
        }
        let timed_out = config.duration.is_some_and(|d| start.elapsed() >= d);
        if timed_out {
            stop.store(true, Ordering::Release);
        }
        if stop.load(Ordering::Acquire) {
            break;
        }
        if !busy {
            thread::park_timeout(Duration::from_millis(5));
        }
    }
    // Drain: the source stops first, then the estimator finishes what is in the slot.
    let source_counters = source_thread.join().unwrap_or_default();
    estimator_thread.thread().unpark();
    let final_config = estimator_thread.join().map_err(|_| DaemonError::Thread("estimator"))?;
    while let Some(s) = raw.pop() {
        publisher.record_raw(&s)?;
    }
    while let Some(rec) = ready.pop() {
        truth.publish(rec, &true_tips, &mut publisher, &mut interval)?;
    }
    publisher.finish()?;
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let summary = Summary {
        elapsed: start.elapsed(),
        received: load(&shared.received),
        skipped: load(&shared.skipped),
        estimated: load(&shared.estimated),
        misses: load(&shared.misses),
        rejected_wrench: load(&shared.rejected_wrench),
        non_finite_shape: load(&shared.non_finite_shape),
        published: interval.total_published,
        publish_dropped: load(&shared.publish_dropped),
        record_dropped: load(&shared.record_dropped),
        flagged: interval.total_flagged,
        changes: load(&shared.changes),
        final_config: (final_config.scheme, final_config.segments),
        compute: Percentiles::of(&interval.compute_total),
        end_to_end: Percentiles::of(&interval.e2e_total),
        source: source_counters,
        max_tip_deviation: truth.max_deviation,
    };
    Ok(summary)
}

/// The true tips a simulated source reported, matched to estimates by sequence.
struct Truth {
    recent: Vec<(u64, glam::DVec3)>,
    max_deviation: Option<f64>,
}

impl Truth {
    /// Attaches the true tip (if known), publishes one estimate, hands the record back.
    fn publish(
        &mut self,
        mut rec: Box<Estimate>,
        incoming: &ArrayQueue<(u64, glam::DVec3)>,
        publisher: &mut Publisher,
        interval: &mut Interval,
    ) -> Result<Box<Estimate>, DaemonError> {
        while let Some(t) = incoming.pop() {
            if self.recent.len() == self.recent.capacity() {
                self.recent.remove(0);
            }
            self.recent.push(t);
        }
        let tip = *rec.positions.last().expect("a shape has points");
        if let Some(i) = self.recent.iter().rposition(|(seq, _)| *seq == rec.sample.sequence) {
            let truth = self.recent[i].1;
            rec.true_tip = Some(truth);
            let d = (truth - tip).length();
            self.max_deviation = Some(self.max_deviation.map_or(d, |m| m.max(d)));
        }
        publisher.publish(&rec)?;
        let e2e = Instant::now()
            .saturating_duration_since(rec.sample.host_time)
            .as_nanos() as u64;
        interval.record(rec.compute_ns, e2e, rec.flags, tip);
        Ok(rec)
    }
}

/// Latency histograms: the whole run and the current status window.
struct Interval {
    compute_total: Histogram<u64>,
    e2e_total: Histogram<u64>,
    compute_window: Histogram<u64>,
    e2e_window: Histogram<u64>,
    total_published: u64,
    total_flagged: u64,
    window_published: u64,
    last_tip: glam::DVec3,
}

impl Interval {
    fn new() -> Self {
        let h = || Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds");
        Self {
            compute_total: h(),
            e2e_total: h(),
            compute_window: h(),
            e2e_window: h(),
            total_published: 0,
            total_flagged: 0,
            window_published: 0,
            last_tip: glam::DVec3::ZERO,
        }
    }

    fn record(&mut self, compute_ns: u64, e2e_ns: u64, flag_bits: u32, tip: glam::DVec3) {
        self.last_tip = tip;
        for (h, v) in [
            (&mut self.compute_total, compute_ns),
            (&mut self.compute_window, compute_ns),
            (&mut self.e2e_total, e2e_ns),
            (&mut self.e2e_window, e2e_ns),
        ] {
            h.saturating_record(v.max(1));
        }
        self.total_published += 1;
        self.window_published += 1;
        if flag_bits & !(flags::DEADLINE_MISS | flags::CORRECTOR_RESIDUAL | flags::UNRESOLVED) != 0 {
            self.total_flagged += 1;
        }
    }

    fn reset_window(&mut self) {
        self.compute_window.reset();
        self.e2e_window.reset();
        self.window_published = 0;
    }

    fn status_line(&self, window: Duration, shared: &Shared) -> String {
        let c = Percentiles::of(&self.compute_window);
        let e = Percentiles::of(&self.e2e_window);
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        format!(
            "rodshape: {:.0} Hz | tip [{:+.3} {:+.3} {:+.3}] m | compute p50 {} p99 {} max {} | e2e p50 {} p99 {} max {} | misses {} | skipped {} | rejected {} | dropped {} | CRC errors {} | lost {}",
            self.window_published as f64 / window.as_secs_f64().max(1e-9),
            self.last_tip.x,
            self.last_tip.y,
            self.last_tip.z,
            us(c.p50),
            us(c.p99),
            us(c.max),
            us(e.p50),
            us(e.p99),
            us(e.max),
            load(&shared.misses),
            load(&shared.skipped),
            load(&shared.rejected_wrench) + load(&shared.non_finite_shape),
            load(&shared.publish_dropped),
            load(&shared.crc_errors),
            load(&shared.lost),
        )
    }
}

/// The sinks: stdout lines, UDP datagrams (decimated), the recorder (flushed each second).
struct Publisher {
    clock: Clock,
    line: String,
    stdout: Option<std::io::BufWriter<std::io::Stdout>>,
    udp: Option<(UdpSocket, String)>,
    udp_period: Duration,
    last_udp: Option<Instant>,
    udp_errors: u64,
    record: Option<(std::io::BufWriter<std::fs::File>, String)>,
    /// The recorder when the file ends in `.mcap`.
    mcap: Option<mcap_record::McapRecorder>,
    last_flush: Instant,
}

fn mcap_error(e: mcap_record::McapRecordError) -> DaemonError {
    DaemonError::Io {
        what: "cannot record".into(),
        message: e.to_string(),
    }
}

impl Publisher {
    fn new(config: &DaemonConfig, rod: &Rod, clock: Clock) -> Result<Self, DaemonError> {
        let io = |what: String| {
            move |e: std::io::Error| DaemonError::Io {
                what,
                message: e.to_string(),
            }
        };
        let udp = match &config.udp {
            None => None,
            Some(addr) => {
                let socket = UdpSocket::bind("0.0.0.0:0").map_err(io("cannot open a UDP socket".into()))?;
                socket
                    .set_nonblocking(true)
                    .map_err(io("cannot make the UDP socket non-blocking".into()))?;
                Some((socket, addr.clone()))
            }
        };
        let is_mcap = |p: &std::path::Path| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
        let mcap = match &config.record {
            Some(path) if is_mcap(path) => Some(
                mcap_record::McapRecorder::create(
                    path,
                    &rod.to_toml_string(),
                    config.budget_ns,
                    clock.unix(Instant::now()),
                )
                .map_err(mcap_error)?,
            ),
            _ => None,
        };
        let record = match &config.record {
            Some(path) if !is_mcap(path) => {
                let file = std::fs::File::create(path).map_err(io(format!("cannot create {}", path.display())))?;
                let mut w = std::io::BufWriter::new(file);
                let header = serde_json::json!({
                    "type": "header", "format": "rodshape-recording", "version": 1,
                    "rod": rod.to_toml_string(), "budget_ns": config.budget_ns,
                    "start_unix": clock.unix(Instant::now()),
                });
                writeln!(w, "{header}").map_err(io(format!("cannot write {}", path.display())))?;
                Some((w, path.display().to_string()))
            }
            _ => None,
        };
        Ok(Self {
            clock,
            line: String::with_capacity(64 * 1024),
            stdout: config.jsonl.then(|| std::io::BufWriter::new(std::io::stdout())),
            udp,
            udp_period: Duration::from_secs_f64(1.0 / config.publish_hz.max(1e-3)),
            last_udp: None,
            udp_errors: 0,
            record,
            mcap,
            last_flush: Instant::now(),
        })
    }

    fn publish(&mut self, e: &Estimate) -> Result<(), DaemonError> {
        output::estimate_json(&mut self.line, e, self.clock.unix(e.sample.host_time));
        if let Some(m) = &mut self.mcap {
            m.shape(e, self.clock.unix(e.sample.host_time)).map_err(mcap_error)?;
        }
        if let Some(out) = &mut self.stdout {
            // A closed stdout (`| head`) ends the output, not the daemon.
            if writeln!(out, "{}", self.line).and_then(|_| out.flush()).is_err() {
                self.stdout = None;
            }
        }
        if let Some((socket, addr)) = &self.udp {
            let due = self
                .last_udp
                .is_none_or(|t| e.sample.host_time.saturating_duration_since(t) >= self.udp_period);
            if due {
                self.last_udp = Some(e.sample.host_time);
                if socket.send_to(self.line.as_bytes(), addr.as_str()).is_err() {
                    self.udp_errors += 1;
                }
            }
        }
        if let Some((w, path)) = &mut self.record {
            // Shape lines carry their type first, like every recorder line.
            writeln!(w, "{{\"type\":\"shape\",{}", &self.line[1..]).map_err(|err| DaemonError::Io {
                what: format!("cannot write {path}"),
                message: err.to_string(),
            })?;
        }
        Ok(())
    }

    fn record_raw(&mut self, s: &WrenchSample) -> Result<(), DaemonError> {
        if let Some(m) = &mut self.mcap {
            m.wrench(s, &self.clock).map_err(mcap_error)?;
        }
        if let Some((w, path)) = &mut self.record {
            output::wrench_json(&mut self.line, s, &self.clock);
            writeln!(w, "{}", self.line).map_err(|err| DaemonError::Io {
                what: format!("cannot write {path}"),
                message: err.to_string(),
            })?;
        }
        Ok(())
    }

    /// Flushes the recorder once a second: a kill loses at most the last second.
    fn tick(&mut self) -> Result<(), DaemonError> {
        if self.last_flush.elapsed() >= Duration::from_secs(1) {
            self.last_flush = Instant::now();
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<(), DaemonError> {
        if let Some(m) = &mut self.mcap {
            m.flush().map_err(mcap_error)?;
        }
        if let Some((w, path)) = &mut self.record {
            w.flush().map_err(|err| DaemonError::Io {
                what: format!("cannot write {path}"),
                message: err.to_string(),
            })?;
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), DaemonError> {
        if self.udp_errors > 0 {
            eprintln!("rodshape: {} UDP datagrams could not be sent", self.udp_errors);
        }
        self.flush()?;
        if let Some(m) = &mut self.mcap {
            m.finish().map_err(mcap_error)?;
        }
        Ok(())
    }
}

/// Asks for SCHED_FIFO priority and pins the calling thread to the last CPU;
/// returns what happened, for the log.
fn make_realtime() -> String {
    // SAFETY: plain system calls on the calling thread with valid arguments.
    unsafe {
        let cpus = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpus - 1, &mut set);
        let pinned = libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0;
        let param = libc::sched_param { sched_priority: 50 };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
        format!(
            "estimator thread: {}; {}",
            if fifo {
                "real-time priority SCHED_FIFO 50".to_owned()
            } else {
                format!(
                    "real-time priority not permitted ({}; needs CAP_SYS_NICE or an rtprio limit), normal priority",
                    std::io::Error::last_os_error()
                )
            },
            if pinned {
                format!("pinned to CPU {}", cpus - 1)
            } else {
                "not pinned".to_owned()
            }
        )
    }
}
