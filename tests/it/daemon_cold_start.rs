//! The daemon's shedding rule at the start of a run: a cold start (the first estimates
//! slow, a backlog waiting) is not overload, and a real overload from the start is shed,
//! counted, right after the warm-up. The slow estimates are made slow by the daemon's
//! `Hooks::after_estimate` (a sleep inside the estimate's timed span), so each sample's cost
//! is at least the sleep whatever the machine's load: nothing here depends on how fast
//! this machine is, only on sleeps lasting at least as long as asked. The recording marks
//! the samples shed, and a moving estimate shed under overload replays bit for bit.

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
/// when the run starts), then `reads` reads of `size` samples, one every `size` periods;
/// the wrench constant, or (`moving`) swinging at 2 Hz as a moving rod's would.
struct Stream {
    first: usize,
    reads: usize,
    size: usize,
    next: u64,
    moving: bool,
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
        let count = count.min(out.capacity() - out.len());
        for _ in 0..count {
            let swing = if self.moving {
                0.2 * (std::f64::consts::TAU * 2.0 * PERIOD * self.next as f64).sin()
            } else {
                0.0
            };
            let w = BaseWrench::from_array([0.0, 0.3 + swing, 0.0, 0.0, 0.0, 0.3 + 0.6 * swing]);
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
    let record = std::env::temp_dir().join(format!("rodshape-cold-start-{}-{slow_below}.jsonl", std::process::id()));
    let (s, recording) = run_recorded(source, slow_below, seconds, &record);
    let _ = std::fs::remove_file(&record);
    (s, recording)
}

/// [`run`], recorded into `record` (kept); a `moving` source's run has the moving estimate
/// (`--dynamics`, and `dynamic_error` at 1% L) of `calib/moving-rod.toml`.
fn run_recorded(source: Stream, slow_below: u64, seconds: f64, record: &std::path::Path) -> (Summary, Recording) {
    let _turn = TURN.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    SLOW_BELOW.store(slow_below, Ordering::Relaxed);
    let moving = source.moving;
    let rod = if moving {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/moving-rod.toml");
        Rod::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    } else {
        Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap()
    };
    let recorder = Recorder::create(record, &rod.to_toml_string(), BUDGET_NS, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        // Rings of 5 s: the recorder keeps the whole run even on a loaded machine.
        ring_seconds: 5.0,
        dynamics: moving,
        dynamic_error: moving.then_some(0.01),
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
    let recording = rodshape::recording::read(record).unwrap();
    assert!(rodshape::daemon::accounting_holds(&s), "{s}");
    assert_eq!(s.sink("recorder").unwrap().raw, s.decoded, "{s}");
    assert_eq!(recording.wrenches.len() as u64, s.decoded, "{s}");
    assert_eq!(recording.shapes.len() as u64, s.estimated, "{s}");
    // Every raw sample says whether the daemon shed it: exactly those without an estimate.
    let estimated: std::collections::BTreeSet<u64> = recording.shapes.iter().map(|r| r.seq).collect();
    for w in &recording.wrenches {
        assert_eq!(w.shed, !estimated.contains(&w.seq), "sample {}: {s}", w.seq);
    }
    let start = recording.start.expect("the start record");
    assert_eq!(start.sample_period, PERIOD);
    assert_eq!(
        (start.dynamics, start.max_dynamic_error),
        (moving, moving.then_some(0.01))
    );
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
            moving: false,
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
            moving: false,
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

/// The moving estimate (`--dynamics`) under the same overload: the samples shed are marked
/// shed in the recording, the filter took only the others, and `rodshape replay` runs the
/// same filter over the same samples: every published shape (moved, with its velocities,
/// correction and `dynamic_error`) reproduced bit for bit. A replay that filtered the shed
/// samples too would move every shape after the first shed one.
#[test]
fn a_moving_estimate_shed_under_overload_replays_bit_for_bit() {
    let record = std::env::temp_dir().join(format!("rodshape-cold-start-moving-{}.jsonl", std::process::id()));
    let (s, recording) = run_recorded(
        Stream {
            first: 200,
            reads: 30,
            size: 10,
            next: 0,
            moving: true,
        },
        u64::MAX,
        3.0,
        &record,
    );
    assert!(s.shed > 100, "{s}");
    let moved = recording
        .shapes
        .iter()
        .filter(|r| r.dynamic_correction.is_some_and(|c| c > 1e-4) && r.velocities.len() == 17)
        .count();
    assert!(moved > 100, "{moved} shapes moved by the filter");
    let replay = || {
        std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["replay", "--quiet"])
            .arg(&record)
            .output()
            .unwrap()
    };
    let out = replay();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let n = recording.shapes.len();
    assert!(
        err.contains(&format!("{n} of {n} published shapes reproduced")),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "{} samples the run shed (overload: not estimated, not filtered) skipped",
            s.shed
        )),
        "{err}"
    );
    // Without the marks the replay filters the shed samples too, and its shapes are not the run's.
    let unmarked = std::fs::read_to_string(&record).unwrap().replace(",\"shed\":true", "");
    std::fs::write(&record, unmarked).unwrap();
    let out = replay();
    let err = String::from_utf8_lossy(&out.stderr);
    let _ = std::fs::remove_file(&record);
    assert!(
        !out.status.success() && err.contains("differ from their replay"),
        "{err}"
    );
}
