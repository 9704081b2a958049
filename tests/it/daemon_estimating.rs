//! The daemon's estimating thread, sample by sample, through the library's own daemon
//! (`rodshape::daemon::Daemon`) on a scripted source (a few chosen samples, then its end)
//! and a sink that keeps every record: each record is the estimator's own shape, bit for
//! bit; a wrench that is not finite is counted and never handed on; a budget no estimate
//! meets flags every sample and counts it; `internal` fills every record's internal loads.
//!
//! (These were unit tests of `daemon::estimating`, driving its struct directly: there they
//! made the library's unit-test harness build the whole estimating path, covariances,
//! modal filters and error estimators included, a second time: 100 s of CPU of a fresh
//! clone's test build. Here they use the library the tests build once.)

use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use glam::DVec3;
use rodshape::daemon::source::{Log, Source, SourceCounters, SourceEnd};
use rodshape::daemon::summary::Summary;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, SinkError};
use rodshape::output::{ShapeRecord, flags};
use rodshape::sensor::WrenchSample;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

/// Delivers its samples in one poll, then ends the run.
struct Scripted {
    samples: Vec<WrenchSample>,
    end: Option<SourceEnd>,
}

impl Scripted {
    /// Samples numbered from 1, one per wrench.
    fn new(wrenches: &[[f64; 6]]) -> Self {
        let samples = wrenches
            .iter()
            .zip(1..)
            .map(|(w, sequence)| {
                let mut s = WrenchSample::at(Instant::now(), BaseWrench::from_array(*w));
                s.sequence = sequence;
                s
            })
            .collect();
        Self { samples, end: None }
    }
}

impl Source for Scripted {
    fn poll(&mut self, _: Duration, out: &mut Vec<WrenchSample>, _: &Log) -> usize {
        let n = self.samples.len().min(out.capacity() - out.len());
        out.extend(self.samples.drain(..n));
        if self.samples.is_empty() {
            self.end = Some(SourceEnd::Exhausted);
        }
        n
    }
    fn counters(&self) -> SourceCounters {
        SourceCounters::default()
    }
    fn sample_period(&self) -> f64 {
        1e-3
    }
    fn end(&self) -> Option<&SourceEnd> {
        self.end.as_ref()
    }
    fn describe(&self) -> String {
        "scripted samples".into()
    }
}

/// Keeps every record it is handed.
struct Keep(Arc<Mutex<Vec<ShapeRecord>>>);

impl Sink for Keep {
    fn name(&self) -> &str {
        "keep"
    }
    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
        self.0.lock().unwrap().push(e.clone());
        Ok(())
    }
}

fn rod() -> Rod {
    Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap()
}

/// Runs the daemon on `wrenches` to the source's end: its summary and every record.
fn run(config: DaemonConfig, wrenches: &[[f64; 6]]) -> (Summary, Vec<ShapeRecord>) {
    let kept = Arc::new(Mutex::new(Vec::new()));
    let summary = Daemon::new(config)
        .with_sinks(vec![Box::new(Keep(kept.clone()))])
        .run(
            &rod(),
            Box::new(Scripted::new(wrenches)),
            Arc::new(AtomicBool::new(false)),
        )
        .unwrap();
    let records = std::mem::take(&mut *kept.lock().unwrap());
    (summary, records)
}

const A: [f64; 6] = [0.0, 0.3, 0.0, 0.0, 0.0, 0.2];
const B: [f64; 6] = [0.1, 0.2, -0.1, 0.0, 0.05, 0.1];
const NAN: [f64; 6] = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];

/// Each record holds the estimator's own shape of its sample, bit for bit, with its scheme,
/// segments and sample number; the non-finite wrench between them is counted, not handed on.
#[test]
fn each_record_is_the_estimators_shape_and_a_non_finite_wrench_is_only_counted() {
    let (summary, records) = run(DaemonConfig::pinned(Scheme::Rk4, 16, 1e9), &[A, NAN, B]);
    assert_eq!(
        (summary.decoded, summary.estimated, summary.rejected_wrench),
        (3, 2, 1),
        "{summary}"
    );
    assert_eq!(records.len(), 2);
    let mut reference = Estimator::new(&rod(), Scheme::Rk4, 16).unwrap();
    let mut shape = reference.new_shape();
    for (rec, (w, sequence)) in records.iter().zip([(A, 1), (B, 3)]) {
        reference.estimate(&BaseWrench::from_array(w), &mut shape).unwrap();
        assert_eq!(rec.positions, shape.positions);
        assert_eq!(rec.tip_rotation, shape.tip_rotation());
        assert_eq!(
            (rec.scheme, rec.segments, rec.sample.sequence),
            (Scheme::Rk4, 16, sequence)
        );
        assert_eq!(rec.flags & flags::DEADLINE_MISS, 0);
        assert!(rec.internal.is_empty() && rec.uncertainty.is_none() && rec.true_tip.is_none());
    }
}

/// A budget of a nanosecond: every sample is flagged a miss, and each record carries the
/// running count.
#[test]
fn a_budget_no_estimate_meets_flags_every_sample_and_counts_it() {
    let (summary, records) = run(DaemonConfig::pinned(Scheme::Rk4, 16, 1.0), &[[0.0; 6]; 3]);
    assert_eq!(summary.misses, 3, "{summary}");
    for (rec, k) in records.iter().zip(1..) {
        assert_ne!(rec.flags & flags::DEADLINE_MISS, 0);
        assert_eq!(rec.misses, k);
    }
    assert_eq!(records.len(), 3);
}

/// `internal`: the internal loads of every point are in the record, the base's equal to the
/// measured wrench (the rod carries it there).
#[test]
fn internal_loads_fill_every_record_when_asked_for() {
    let config = DaemonConfig {
        internal: true,
        ..DaemonConfig::pinned(Scheme::Rk4, 8, 1e9)
    };
    let (_, records) = run(config, &[B]);
    assert_eq!(records.len(), 1);
    assert_eq!(records[0].internal.len(), 9);
    assert!((records[0].internal[0].force - DVec3::new(0.1, 0.2, -0.1)).length() < 1e-12);
}
