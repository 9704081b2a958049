//! Where estimates go: the [`Sink`] trait, and the thread and ring each sink runs on.
//!
//! The daemon knows no concrete sink. Each sink runs on its own thread behind its
//! own bounded lock-free ring (at least a second of samples), fed by the estimating
//! thread, which never waits: when a ring is full the item is dropped and counted
//! for that sink, so a slow sink (a stdout pipe nobody reads) costs only itself.
//! Records come from a pool per sink, so the estimating thread allocates nothing.
//!
//! A sink that wants the raw samples (the recorder) has a second ring for them alone,
//! [`RAW_RING_FACTOR`] times longer, and its thread writes them first: the raw stream is
//! what a recording exists for. A sink that [`Sink::sheds_estimates`] lets estimates go
//! under load instead (counted `shed`; `replay` recomputes them from the raw samples)
//! before a raw sample would be dropped.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use hdrhistogram::Histogram;

use super::summary::Percentiles;
use crate::output::ShapeRecord;
use crate::sensor::WrenchSample;

/// Why a sink failed. The sink is then stopped (the run goes on) and the message reported.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct SinkError(pub String);

impl SinkError {
    /// From anything printable.
    pub fn new(message: impl std::fmt::Display) -> Self {
        Self(message.to_string())
    }
}

/// What a sink says about itself when it finishes (besides the counts the runner keeps).
#[derive(Clone, Debug, Default)]
pub struct SinkReport {
    /// Lines for the summary (e.g. "recorded 4816 raw samples to rec.jsonl").
    pub lines: Vec<String>,
}

/// What a run is, told to each sink once before its first sample ([`Sink::begin`]): what
/// a recording needs to recompute the run's estimates that no sample says.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunStart {
    /// The sensor's sample period the run estimates with, s (the moving estimate's filter
    /// steps by it).
    pub sample_period: f64,
    /// `--dynamics`: the published shapes are the moving estimate's.
    pub dynamics: bool,
    /// A rod with `[dynamics]`: `dynamic_error` above this fraction of L flags an estimate
    /// `dynamic` (`DaemonConfig::dynamic_error`); `None`: no bound published.
    pub max_dynamic_error: Option<f64>,
}

impl RunStart {
    /// What a run of `config` at the sample period `period` (s) is.
    pub(crate) fn of(config: &super::DaemonConfig, period: f64) -> Self {
        Self {
            sample_period: period,
            dynamics: config.dynamics,
            max_dynamic_error: config.dynamic_error,
        }
    }
}

/// A consumer of the daemon's output, run on its own thread.
///
/// Calls come in the order the estimating thread produced them: for each sample its
/// raw wrench (when [`Sink::wants_raw`]), then its estimate (unless it was rejected,
/// shed or decimated away).
pub trait Sink: Send {
    /// A short name for messages and counts ("stdout", "udp", "recorder", "viewer").
    fn name(&self) -> &str;
    /// True when the sink wants every raw sample (the recorder).
    fn wants_raw(&self) -> bool {
        false
    }
    /// At most this many estimates a second (the rest are decimated, not dropped);
    /// `None`: every estimate.
    fn max_rate_hz(&self) -> Option<f64> {
        None
    }
    /// False when the sink wants no estimates at all (`--record-shapes none`: raw only).
    fn wants_estimates(&self) -> bool {
        true
    }
    /// True when, under load, estimates may be shed (not written, counted) to keep every
    /// raw sample (the recorder: `replay` recomputes them).
    fn sheds_estimates(&self) -> bool {
        false
    }
    /// True when the sink wants the true shape of simulated sources in its estimates.
    fn wants_true_shape(&self) -> bool {
        false
    }
    /// True when the sink wants every point's frame in its estimates
    /// ([`ShapeRecord::rotations`]: a pose per point), not only the tip's.
    fn wants_frames(&self) -> bool {
        false
    }
    /// The run is starting (called once, on the daemon's thread, before the sink's own
    /// thread starts): what it is. An error stops the run before its first sample.
    fn begin(&mut self, _run: &RunStart) -> Result<(), SinkError> {
        Ok(())
    }
    /// One raw sample as the source delivered it (before estimation); `shed`: the daemon
    /// shed it (overload: not estimated, so no estimate follows and the moving estimate's
    /// filter did not take it).
    fn raw(&mut self, _sample: &WrenchSample, _shed: bool) -> Result<(), SinkError> {
        Ok(())
    }
    /// One estimate.
    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError>;
    /// Called at least every [`TICK`] (flushes, keep-alives).
    fn tick(&mut self, _now: Instant) -> Result<(), SinkError> {
        Ok(())
    }
    /// The run ended: write out everything and close.
    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        Ok(SinkReport::default())
    }
    /// How long the daemon waits, at the end of a run, for this sink to write out what
    /// it holds before it gives up on it (a stdout pipe nobody reads must not hold the
    /// run; a recording on a slow disk may take longer).
    fn finish_within(&self) -> Duration {
        Duration::from_secs(2)
    }
}

/// The longest a sink thread sleeps between two [`Sink::tick`]s.
pub const TICK: Duration = Duration::from_millis(50);

/// A raw ring holds this many times a sink's estimate ring (8 s of samples by default).
pub const RAW_RING_FACTOR: usize = 8;

/// At most this many items in a ring: a second at 1 MHz.
const MAX_RING: usize = 1 << 20;

/// Counts a sink's runner keeps (atomics: read by the status line while running).
#[derive(Debug, Default)]
pub struct SinkCounters {
    /// Raw samples handed to the sink.
    pub raw: AtomicU64,
    /// Raw samples dropped: the sink's ring was full.
    pub raw_dropped: AtomicU64,
    /// Estimates handed to the sink.
    pub estimates: AtomicU64,
    /// Estimates dropped: the sink's ring (or pool) was full.
    pub dropped: AtomicU64,
    /// Estimates not offered because of the sink's rate limit.
    pub decimated: AtomicU64,
    /// Estimates shed under load to keep the raw samples ([`Sink::sheds_estimates`]).
    pub shed: AtomicU64,
    /// Items the sink thread has written out (raw and estimates).
    pub written: AtomicU64,
    /// Set when the sink failed (it is then stopped; the run goes on unless told otherwise).
    pub failed: AtomicBool,
}

/// What became of one sink in a run.
#[derive(Clone, Debug, Default)]
pub struct SinkSummary {
    /// The sink's name.
    pub name: String,
    /// Raw samples it received.
    pub raw: u64,
    /// Raw samples dropped because its ring was full.
    pub raw_dropped: u64,
    /// Estimates it received.
    pub estimates: u64,
    /// Estimates dropped because its ring was full.
    pub dropped: u64,
    /// Estimates decimated away by its rate limit.
    pub decimated: u64,
    /// Estimates shed under load to keep every raw sample.
    pub shed: u64,
    /// CPU time its thread took over the run (`None` where the system does not say).
    pub cpu: Option<Duration>,
    /// Frame arrival to the sink having written the estimate, ns.
    pub published: Percentiles,
    /// The histogram behind `published`, ns.
    pub published_histogram: Option<Histogram<u64>>,
    /// The error that stopped it, if one did.
    pub error: Option<String>,
    /// What the sink itself reported.
    pub report: SinkReport,
}

/// The estimating thread's end of one sink.
pub(crate) struct SinkFeed {
    ring: Arc<ArrayQueue<Box<ShapeRecord>>>,
    raw_ring: Option<Arc<ArrayQueue<(WrenchSample, bool)>>>,
    free: Arc<ArrayQueue<Box<ShapeRecord>>>,
    counters: Arc<SinkCounters>,
    thread: thread::Thread,
    wants_estimates: bool,
    wants_true_shape: bool,
    wants_frames: bool,
    period: Option<Duration>,
    last: Option<Instant>,
}

impl SinkFeed {
    /// True when the sink wants every point's frame.
    pub(crate) fn wants_frames(&self) -> bool {
        self.wants_frames
    }

    /// Hands a raw sample on (when the sink wants them), `shed` when the daemon shed it;
    /// never waits.
    pub(crate) fn raw(&self, s: &WrenchSample, shed: bool) {
        let Some(ring) = &self.raw_ring else {
            return;
        };
        if ring.push((*s, shed)).is_ok() {
            self.counters.raw.fetch_add(1, Ordering::Relaxed);
        } else {
            self.counters.raw_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Hands a copy of an estimate on (unless decimated); never waits, never allocates.
    pub(crate) fn estimate(&mut self, e: &ShapeRecord) {
        if !self.wants_estimates {
            return;
        }
        if let Some(p) = self.period {
            let t = e.sample.host_time;
            if self.last.is_some_and(|l| t.saturating_duration_since(l) < p) {
                self.counters.decimated.fetch_add(1, Ordering::Relaxed);
                return;
            }
            self.last = Some(t);
        }
        let Some(mut rec) = self.free.pop() else {
            self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        rec.copy_from(e, self.wants_true_shape, self.wants_frames);
        match self.ring.push(rec) {
            Ok(()) => {
                self.counters.estimates.fetch_add(1, Ordering::Relaxed);
            }
            Err(rec) => {
                let _ = self.free.push(rec);
                self.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// True when the sink wants the true shape of simulated sources.
    pub(crate) fn wants_true_shape(&self) -> bool {
        self.wants_true_shape
    }

    /// Wakes the sink's thread (after a batch).
    pub(crate) fn wake(&self) {
        self.thread.unpark();
    }
}

/// Marks a sink failed and says so at once (not only in the summary: the user may
/// want to stop); returns the message.
fn failed(name: &str, counters: &SinkCounters, e: SinkError) -> String {
    log::warn!(
        "{name} stopped: {e}; {} records written before it",
        counters.written.load(Ordering::Relaxed)
    );
    counters.failed.store(true, Ordering::Release);
    e.0
}

/// A sink running on its thread.
pub(crate) struct SinkThread {
    handle: JoinHandle<SinkOutcome>,
    counters: Arc<SinkCounters>,
    done: Arc<AtomicBool>,
    name: String,
    grace: Duration,
}

/// Starts `sink` on its own thread with a ring of `capacity` items and a pool of
/// estimate records with `room` (its true points and frames only if the sink wants them).
pub(crate) fn start(
    sink: Box<dyn Sink>,
    capacity: usize,
    room: RecordRoom,
) -> Result<(SinkFeed, SinkThread), super::DaemonError> {
    let name = sink.name().to_owned();
    let grace = sink.finish_within();
    let wants_raw = sink.wants_raw();
    let wants_true_shape = sink.wants_true_shape();
    let wants_frames = sink.wants_frames();
    let period = sink
        .max_rate_hz()
        .filter(|hz| hz.is_finite() && *hz > 0.0)
        .map(|hz| Duration::from_secs_f64(1.0 / hz));
    // A decimated sink needs only a few records in flight.
    let pool = if period.is_some() { 64.min(capacity) } else { capacity };
    let ring: Arc<ArrayQueue<Box<ShapeRecord>>> = Arc::new(ArrayQueue::new(capacity));
    let raw_ring = wants_raw.then(|| Arc::new(ArrayQueue::new((capacity * RAW_RING_FACTOR).min(MAX_RING))));
    let wants_estimates = sink.wants_estimates();
    let sheds = sink.sheds_estimates();
    let room = RecordRoom {
        true_points: room.true_points.filter(|_| wants_true_shape),
        frames: wants_frames,
        ..room
    };
    let free = room.pool(pool);
    let counters = Arc::new(SinkCounters::default());
    let done = Arc::new(AtomicBool::new(false));
    let handle = {
        let name = name.clone();
        let (ring, raw_ring, free, counters, done) = (
            Arc::clone(&ring),
            raw_ring.clone(),
            Arc::clone(&free),
            Arc::clone(&counters),
            Arc::clone(&done),
        );
        thread::Builder::new()
            .name(format!("rodshape-sink-{name}"))
            .spawn(move || {
                SinkLoop {
                    sink,
                    name,
                    ring,
                    raw_ring,
                    sheds,
                    free,
                    counters,
                    done,
                    published: Histogram::<u64>::new_with_bounds(1, 600_000_000_000, 3)
                        .expect("valid histogram bounds"),
                    error: None,
                }
                .run()
            })
            .map_err(|_| super::DaemonError::Thread("sink"))?
    };
    let feed = SinkFeed {
        ring,
        raw_ring,
        free,
        counters: Arc::clone(&counters),
        thread: handle.thread().clone(),
        wants_estimates,
        wants_true_shape,
        wants_frames,
        period,
        last: None,
    };
    Ok((
        feed,
        SinkThread {
            handle,
            counters,
            done,
            name,
            grace,
        },
    ))
}

/// The room an estimate record is made with (the estimating thread's own, and each sink's
/// pooled ones), so that filling it or copying an estimate into it never allocates on the
/// estimating thread.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct RecordRoom {
    /// Points of the longest configuration.
    pub max_points: usize,
    /// True points, when the true shape of a simulated source is wanted.
    pub true_points: Option<usize>,
    /// A frame per point, when they are wanted.
    pub frames: bool,
    /// A position covariance per point.
    pub covariance: bool,
    /// Internal loads.
    pub internal_points: usize,
    /// Each actuator's force at every point of the internal loads (points times actuators).
    pub tendon_forces: usize,
    /// A velocity per point (`--dynamics`).
    pub velocities: bool,
}

impl RecordRoom {
    /// An empty record with this room.
    pub(crate) fn record(&self) -> ShapeRecord {
        let mut e = ShapeRecord::with_capacity(self.max_points.saturating_sub(1));
        if let Some(true_points) = self.true_points {
            e.true_positions.reserve_exact(true_points);
        }
        if self.frames {
            e.rotations.reserve_exact(self.max_points);
        }
        if self.covariance {
            e.position_covariances.reserve_exact(self.max_points);
        }
        e.internal.reserve_exact(self.internal_points);
        e.tendon_forces.reserve_exact(self.tendon_forces);
        if self.velocities {
            e.velocities.reserve_exact(self.max_points);
        }
        e
    }

    /// A pool of `size` records, each with this room.
    fn pool(&self, size: usize) -> Arc<ArrayQueue<Box<ShapeRecord>>> {
        let free: Arc<ArrayQueue<Box<ShapeRecord>>> = Arc::new(ArrayQueue::new(size));
        for _ in 0..size {
            let _ = free.push(Box::new(self.record()));
        }
        free
    }
}

/// A sink's thread: hands the rings' items to the sink, oldest first (raw samples first,
/// and each estimate after its own raw sample), returns each record to the pool, and ticks
/// the sink at least every [`TICK`].
struct SinkLoop {
    sink: Box<dyn Sink>,
    name: String,
    ring: Arc<ArrayQueue<Box<ShapeRecord>>>,
    raw_ring: Option<Arc<ArrayQueue<(WrenchSample, bool)>>>,
    /// [`Sink::sheds_estimates`].
    sheds: bool,
    free: Arc<ArrayQueue<Box<ShapeRecord>>>,
    counters: Arc<SinkCounters>,
    done: Arc<AtomicBool>,
    /// Frame arrival to the sink having written the estimate, ns.
    published: Histogram<u64>,
    /// The sink's first error: it is handed nothing more after it.
    error: Option<String>,
}

impl SinkLoop {
    /// Runs until told to finish with the rings empty, then finishes the sink; returns its
    /// error (the first), its report, the publication latencies and its thread's CPU time.
    fn run(mut self) -> SinkOutcome {
        let mut last_tick = Instant::now();
        loop {
            let finishing = self.done.load(Ordering::Acquire);
            let any = self.drain(last_tick);
            if last_tick.elapsed() >= TICK {
                last_tick = Instant::now();
                if self.error.is_none()
                    && let Err(e) = self.sink.tick(last_tick)
                {
                    self.error = Some(failed(&self.name, &self.counters, e));
                }
            }
            if finishing && self.ring.is_empty() && self.raw_ring.as_ref().is_none_or(|r| r.is_empty()) {
                break;
            }
            if !any {
                thread::park_timeout(TICK);
            }
        }
        self.finish()
    }

    /// Writes the raw samples waiting, until none is left or (with `last_tick`) a tick is
    /// due; true when any.
    fn drain_raw(&mut self, last_tick: Option<Instant>) -> bool {
        let Some(raw) = self.raw_ring.clone() else {
            return false;
        };
        let mut any = false;
        while let Some((s, shed)) = raw.pop() {
            any = true;
            if self.error.is_none() {
                let r = self.sink.raw(&s, shed);
                self.done_one(r);
            }
            if last_tick.is_some_and(|t| t.elapsed() >= TICK) {
                break;
            }
        }
        any
    }

    /// True when estimates are to be shed: the sink sheds them, and it is behind by more
    /// than its estimate ring on the raw samples alone (an eighth of the raw ring), or its
    /// estimate ring is three quarters full. So an estimate follows its raw sample by at
    /// most about two rings of samples (`replay` holds 65536).
    fn under_load(&self) -> bool {
        self.sheds
            && (self
                .raw_ring
                .as_ref()
                .is_some_and(|r| r.len() > r.capacity() / RAW_RING_FACTOR)
                || self.ring.len() > self.ring.capacity() / 4 * 3)
    }

    /// Writes the rings' items until both are empty or a tick is due; true when they held any.
    fn drain(&mut self, last_tick: Instant) -> bool {
        let mut any = self.drain_raw(Some(last_tick));
        // At least one estimate whenever there is one, tick due or not: a thread that woke
        // from a tick's park finds the tick due, and must still write.
        while let Some(e) = self.ring.pop() {
            any = true;
            // Its raw sample was pushed before it: every raw sample waiting is written
            // before it, tick or not.
            self.drain_raw(None);
            if self.under_load() {
                self.counters.shed.fetch_add(1, Ordering::Relaxed);
            } else {
                self.write(&e);
            }
            let _ = self.free.push(e);
            if last_tick.elapsed() >= TICK {
                break;
            }
        }
        any
    }

    /// Counts one item written, or the sink's first error.
    fn done_one(&mut self, result: Result<(), SinkError>) {
        match result {
            Ok(()) => {
                self.counters.written.fetch_add(1, Ordering::Relaxed);
            }
            Err(e) => self.error = Some(failed(&self.name, &self.counters, e)),
        }
    }

    /// Hands one estimate to the sink (unless it failed before) and times its publication.
    fn write(&mut self, e: &ShapeRecord) {
        if self.error.is_some() {
            return;
        }
        let r = self.sink.estimate(e);
        if r.is_ok() {
            let ns = Instant::now().saturating_duration_since(e.sample.read_time).as_nanos();
            self.published.saturating_record((ns as u64).max(1));
        }
        self.done_one(r);
    }

    /// Closes the sink: its report, or its error when it fails to close (a sink that
    /// failed before is still closed, and its first error is the one reported).
    fn finish(mut self) -> SinkOutcome {
        let report = if self.error.is_none() {
            match self.sink.finish() {
                Ok(r) => r,
                Err(e) => {
                    self.error = Some(e.0);
                    SinkReport::default()
                }
            }
        } else {
            self.sink.finish().unwrap_or_default()
        };
        SinkOutcome {
            error: self.error,
            report,
            published: self.published,
            cpu: thread_cpu_time(),
        }
    }
}

/// What a sink's thread hands back when it ends.
struct SinkOutcome {
    error: Option<String>,
    report: SinkReport,
    published: Histogram<u64>,
    cpu: Option<Duration>,
}

/// The CPU time the calling thread has taken (user and system), if the system says.
fn thread_cpu_time() -> Option<Duration> {
    let mut t = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec, which `t` is.
    let ok = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0;
    (ok && t.tv_sec >= 0).then(|| Duration::new(t.tv_sec as u64, t.tv_nsec as u32))
}

impl SinkThread {
    /// The sink's name.
    pub(crate) fn name(&self) -> &str {
        &self.name
    }

    /// True once the sink failed.
    pub(crate) fn failed(&self) -> bool {
        self.counters.failed.load(Ordering::Acquire)
    }

    /// Estimates and raw samples dropped so far (its ring was full).
    pub(crate) fn dropped(&self) -> (u64, u64) {
        (
            self.counters.dropped.load(Ordering::Relaxed),
            self.counters.raw_dropped.load(Ordering::Relaxed),
        )
    }

    /// Tells the thread to finish once its ring is empty.
    pub(crate) fn finish(&self) {
        self.done.store(true, Ordering::Release);
        self.handle.thread().unpark();
    }

    /// Waits (at most the sink's [`Sink::finish_within`]) for the thread and returns
    /// what became of the sink. A sink still blocked then is left behind, and said so.
    pub(crate) fn join(self) -> SinkSummary {
        self.finish();
        let deadline = Instant::now() + self.grace;
        while !self.handle.is_finished() && Instant::now() < deadline {
            thread::sleep(Duration::from_millis(2));
        }
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let (error, report, published, cpu) = if self.handle.is_finished() {
            match self.handle.join() {
                Ok(o) => (o.error, o.report, Some(o.published), o.cpu),
                Err(_) => (
                    Some("the sink's thread panicked".into()),
                    SinkReport::default(),
                    None,
                    None,
                ),
            }
        } else {
            let waiting = self.handle_len_hint();
            (
                Some(format!(
                    "still blocked writing after {:.1} s ({waiting} items not written): left behind",
                    self.grace.as_secs_f64()
                )),
                SinkReport::default(),
                None,
                None,
            )
        };
        SinkSummary {
            name: self.name,
            raw: load(&self.counters.raw),
            raw_dropped: load(&self.counters.raw_dropped),
            estimates: load(&self.counters.estimates),
            dropped: load(&self.counters.dropped),
            decimated: load(&self.counters.decimated),
            shed: load(&self.counters.shed),
            cpu,
            published: published.as_ref().map(Percentiles::of).unwrap_or_default(),
            published_histogram: published,
            error,
            report,
        }
    }

    fn handle_len_hint(&self) -> u64 {
        let c = &self.counters;
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        (load(&c.raw) + load(&c.estimates)).saturating_sub(load(&c.written) + load(&c.shed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BaseWrench;
    use std::sync::Mutex;

    /// A sink that takes a millisecond per estimate and writes raw samples at once,
    /// keeping the order it was handed them.
    struct Slow {
        order: Arc<Mutex<Vec<(bool, u64)>>>,
        sheds: bool,
    }

    impl Sink for Slow {
        fn name(&self) -> &str {
            "slow"
        }
        fn wants_raw(&self) -> bool {
            true
        }
        fn sheds_estimates(&self) -> bool {
            self.sheds
        }
        fn finish_within(&self) -> Duration {
            Duration::from_secs(60)
        }
        fn raw(&mut self, s: &WrenchSample, _shed: bool) -> Result<(), SinkError> {
            self.order.lock().unwrap().push((true, s.sequence));
            Ok(())
        }
        fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
            thread::sleep(Duration::from_millis(1));
            self.order.lock().unwrap().push((false, e.sample.sequence));
            Ok(())
        }
    }

    /// Feeds `n` samples with their estimates as fast as it can to a [`Slow`] sink with a
    /// ring of 4096 (raw ring 32768: every raw sample fits, whatever the scheduling).
    fn feed(n: u64, sheds: bool) -> (SinkSummary, Vec<(bool, u64)>) {
        let order = Arc::new(Mutex::new(Vec::new()));
        let sink = Slow {
            order: Arc::clone(&order),
            sheds,
        };
        let (mut feed, thread) = start(
            Box::new(sink),
            4096,
            RecordRoom {
                max_points: 3,
                ..Default::default()
            },
        )
        .unwrap();
        let mut e = ShapeRecord::with_capacity(2);
        for i in 0..n {
            e.sample = WrenchSample {
                sequence: i,
                ..WrenchSample::at(Instant::now(), BaseWrench::from_array([0.0; 6]))
            };
            feed.raw(&e.sample, false);
            feed.estimate(&e);
            feed.wake();
        }
        let summary = thread.join();
        let order = order.lock().unwrap().clone();
        (summary, order)
    }

    #[test]
    fn under_load_a_shedding_sink_keeps_every_raw_sample_and_sheds_estimates() {
        let n = 20_000;
        let (k, order) = feed(n, true);
        assert_eq!((k.raw, k.raw_dropped), (n, 0));
        assert!(k.shed > 0, "{k:?}");
        assert_eq!(k.estimates + k.dropped, n, "{k:?}");
        let written: Vec<u64> = order.iter().filter(|(raw, _)| !raw).map(|(_, s)| *s).collect();
        assert_eq!(written.len() as u64 + k.shed, k.estimates, "{k:?}");
        // Every raw sample, in order, and each estimate after its own raw sample.
        let raws: Vec<u64> = order.iter().filter(|(raw, _)| *raw).map(|(_, s)| *s).collect();
        assert_eq!(raws, (0..n).collect::<Vec<_>>());
        let mut seen = 0;
        for (raw, s) in &order {
            if *raw {
                seen = s + 1;
            } else {
                assert!(*s < seen, "estimate {s} before its raw sample");
            }
        }
    }

    /// Estimates handed on without a wake (the end of a run) are written by the thread's
    /// next tick: it wakes from its park with the tick due, and still writes.
    #[test]
    fn estimates_waiting_when_the_thread_wakes_on_its_tick_are_written() {
        let order = Arc::new(Mutex::new(Vec::new()));
        let sink = Slow {
            order: Arc::clone(&order),
            sheds: false,
        };
        let (mut feed, thread) = start(
            Box::new(sink),
            1024,
            RecordRoom {
                max_points: 3,
                ..Default::default()
            },
        )
        .unwrap();
        thread::sleep(TICK / 2); // the thread parks on its empty rings
        let mut e = ShapeRecord::with_capacity(2);
        for i in 0..10 {
            e.sample = WrenchSample {
                sequence: i,
                ..WrenchSample::at(Instant::now(), BaseWrench::from_array([0.0; 6]))
            };
            feed.raw(&e.sample, false);
            feed.estimate(&e);
        }
        // No wake: the thread finds them when its park times out, the tick then due (it
        // once parked again without writing, for as long as nothing woke it). A liveness
        // bound, not a speed: 5 s for what takes one tick.
        let until = Instant::now() + Duration::from_secs(5);
        while order.lock().unwrap().len() < 20 && Instant::now() < until {
            thread::sleep(TICK / 5);
        }
        assert_eq!(order.lock().unwrap().len(), 20, "written before the end of the run");
        let k = thread.join();
        assert_eq!((k.raw, k.estimates), (10, 10), "{k:?}");
        assert!(k.error.is_none(), "{k:?}");
    }

    #[test]
    fn a_sink_that_does_not_shed_writes_every_estimate_it_holds() {
        let (k, order) = feed(500, false);
        assert_eq!((k.raw, k.raw_dropped, k.shed, k.dropped), (500, 0, 0, 0), "{k:?}");
        assert_eq!(order.iter().filter(|(raw, _)| !raw).count(), 500);
    }
}
