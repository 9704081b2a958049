//! The daemon's shedding rule at the start of a run: a cold start (the first estimates
//! slow, a backlog waiting) is not overload, and a real overload from the start is shed,
//! counted, right after the warm-up. The slow estimates are made slow by the daemon's
//! `Hooks::after_estimate` (a sleep inside the estimate's timed span), so each sample's cost
//! is at least the sleep whatever the machine's load: nothing here depends on how fast
//! this machine is, only on sleeps lasting at least as long as asked.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rodshape::daemon::source::{Log, Source, SourceCounters};
use rodshape::daemon::{COST_WINDOW, Daemon, DaemonConfig, Hooks, Sink, Summary, WARM_UP_ESTIMATES};
use rodshape::output::Clock;
use rodshape::recording::{Recorder, Recording};
use rodshape::sensor::WrenchSample;
use rodshape::{BaseWrench, Rod, Scheme};

/// Samples numbered below this are slow (set per test; the tests take turns).
static SLOW_BELOW: AtomicU64 = AtomicU64::new(0);
/// How long a slow estimate takes at least.
const SLOW: Duration = Duration::from_millis(2);
/// The sample period the source claims: 1 kHz, half of a slow estimate.
const PERIOD: f64 = 1e-3;
/// The budget, from arrival to the sinks.
const BUDGET_NS: f64 = 5e6;
/// One test at a time: the hook is the process's.
static TURN: Mutex<()> = Mutex::new(());

fn slow_estimate(seq: u64) {
    if seq < SLOW_BELOW.load(Ordering::Relaxed) {
        std::thread::sleep(SLOW);
    }
}

/// A sensor at 1 kHz whose first read delivers `first` samples at once (a backlog waiting
/// when the run starts), then `reads` reads of `size` samples, one every `size` periods.
struct Stream {
    first: usize,
    reads: usize,
    size: usize,
    next: u64,
}

impl Source for Stream {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, _log: &Log) -> usize {
        let count = if self.first > 0 {
            std::mem::take(&mut self.first)
        } else if self.reads > 0 {
            self.reads -= 1;
            std::thread::sleep(Duration::from_secs_f64(PERIOD * self.size as f64));
            self.size
        } else {
            std::thread::sleep(timeout);
            return 0;
        };
        let now = Instant::now();
        let w = BaseWrench::from_array([0.0, 0.3, 0.0, 0.0, 0.0, 0.3]);
        let count = count.min(out.capacity() - out.len());
        for _ in 0..count {
            out.push(WrenchSample {
                sequence: self.next,
                ..WrenchSample::at(now, w)
            });
            self.next += 1;
        }
        count
    }
    fn counters(&self) -> SourceCounters {
        SourceCounters::default()
    }
    fn sample_period(&self) -> f64 {
        PERIOD
    }
    fn describe(&self) -> String {
        "a 1 kHz stream".into()
    }
}

/// Runs `source` with samples below `slow_below` slow, recorded; returns the summary and
/// the recording (every raw sample is in it, whatever was shed).
fn run(source: Stream, slow_below: u64, seconds: f64) -> (Summary, Recording) {
    let _turn = TURN.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    SLOW_BELOW.store(slow_below, Ordering::Relaxed);
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let record = std::env::temp_dir().join(format!("rodshape-cold-start-{}-{slow_below}.jsonl", std::process::id()));
    let recorder = Recorder::create(&record, &rod.to_toml_string(), BUDGET_NS, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        // Rings of 5 s: the recorder keeps the whole run even on a loaded machine.
        ring_seconds: 5.0,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, BUDGET_NS)
    };
    let s = Daemon::new(config)
        .with_sinks(sinks)
        .with_hooks(Hooks {
            after_estimate: Some(slow_estimate),
            ..Hooks::default()
        })
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    SLOW_BELOW.store(0, Ordering::Relaxed);
    eprintln!("{s}");
    let recording = rodshape::recording::read(&record).unwrap();
    let _ = std::fs::remove_file(&record);
    assert!(rodshape::daemon::accounting_holds(&s), "{s}");
    assert_eq!(s.sink("recorder").unwrap().raw, s.decoded, "{s}");
    assert_eq!(recording.wrenches.len() as u64, s.decoded, "{s}");
    assert_eq!(recording.shapes.len() as u64, s.estimated, "{s}");
    (s, recording)
}

/// A cold start: 300 samples wait when the run starts and the first 100 estimates take
/// 2 ms each, twice the sample period (under the old rule the first slow estimate set the
/// cost and the backlog was shed as overload). The machine then keeps up: every sample is
/// estimated, late (its misses counted), none shed.
#[test]
fn a_cold_start_with_a_backlog_is_cleared_not_shed() {
    let slow = 100;
    // The slow estimates end within the warm-up, and fewer than half the cost window
    // after it are slow.
    assert!(slow < WARM_UP_ESTIMATES && slow < WARM_UP_ESTIMATES - COST_WINDOW as u64 / 2);
    let (s, recording) = run(
        Stream {
            first: 300,
            reads: 30,
            size: 10,
            next: 0,
        },
        slow,
        2.0,
    );
    assert_eq!((s.decoded, s.shed), (600, 0), "{s}");
    assert_eq!(s.estimated, 600, "{s}");
    let seqs: Vec<u64> = recording.shapes.iter().map(|r| r.seq).collect();
    assert_eq!(seqs, (0..600).collect::<Vec<_>>());
    // The cold estimates were slow (at least the sleep), and the backlog behind them
    // late: from the third sample of the first read on, each is handed on 6 ms or more
    // after its arrival, past the 5 ms budget.
    assert!(s.compute.max >= 0.99 * SLOW.as_nanos() as f64, "{s}");
    assert!(s.misses >= 298, "{s}");
}

/// A real overload from the start: every estimate takes 2 ms at 1 kHz, and 200 samples
/// wait when the run starts. The warm-up's estimates are made; from the first warm
/// judgement on, the oldest of each read are shed (counted, recorded raw): a backlog of 3
/// or more would take at least 6 ms, past the 5 ms budget.
#[test]
fn a_sustained_overload_from_the_start_is_shed_right_after_the_warm_up() {
    let (first, size, reads) = (200u64, 10u64, 30u64);
    let (s, recording) = run(
        Stream {
            first: first as usize,
            reads: reads as usize,
            size: size as usize,
            next: 0,
        },
        u64::MAX,
        3.0,
    );
    assert_eq!(s.decoded, first + reads * size, "{s}");
    let warm_up = WARM_UP_ESTIMATES;
    assert!(warm_up + 3 <= first, "the warm-up ends within the first read");
    let estimated: std::collections::BTreeSet<u64> = recording.shapes.iter().map(|r| r.seq).collect();
    // The warm-up: its samples all estimated (the backlog clears well within the rings).
    assert!((0..warm_up).all(|q| estimated.contains(&q)), "{s}");
    // Then, from the very next sample of the first read on, and in every read after it:
    // a backlog of 3 or more shed, the newest of a read never.
    let bounds = std::iter::once((0, first)).chain((0..reads).map(|r| (first + r * size, first + (r + 1) * size)));
    for (start, end) in bounds {
        for q in start.max(warm_up)..end {
            let backlog = end - q;
            if backlog >= 3 {
                assert!(!estimated.contains(&q), "sample {q} (backlog {backlog}) estimated: {s}");
            }
            if backlog == 1 {
                assert!(estimated.contains(&q), "sample {q}, the newest of its read, shed: {s}");
            }
        }
    }
    assert!(s.shed >= (first - 2 - warm_up) + reads * (size - 2), "{s}");
    assert_eq!(s.shed, s.decoded - s.estimated, "{s}");
}
