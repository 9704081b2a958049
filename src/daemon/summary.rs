//! What a run reports: per-sample timings (collected off the estimating thread),
//! the status line, and the summary at the end.

use std::time::Duration;

use hdrhistogram::Histogram;

use super::sink::SinkSummary;
use super::source::SourceCounters;
use crate::scheme::Scheme;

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
    /// Of a histogram (all zero when it is empty).
    pub fn of(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Self::default();
        }
        Self {
            p50: h.value_at_quantile(0.5) as f64,
            p99: h.value_at_quantile(0.99) as f64,
            p999: h.value_at_quantile(0.999) as f64,
            max: h.max() as f64,
            count: h.len(),
        }
    }
}

/// `misses N (floor p99 X us)`: the samples over the budget, with the p99 of the
/// machine's own wake-up on a datagram beside them (`wakeup::floor`, measured at
/// start-up), or `misses N (floor not measured)`.
pub fn misses_with_floor(misses: u64, floor: Option<&Percentiles>) -> String {
    match floor {
        Some(f) => format!("misses {misses} (floor p99 {:.1} us)", f.p99 / 1e3),
        None => format!("misses {misses} (floor not measured)"),
    }
}

/// A latency in µs or ms, for people.
pub fn us(ns: f64) -> String {
    if ns >= 1e6 {
        format!("{:.1}ms", ns / 1e6)
    } else {
        format!("{:.1}us", ns / 1e3)
    }
}

/// The per-sample timings of one estimate, from the estimating thread (Copy: it
/// goes through a lock-free queue to the thread that keeps the histograms).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Timing {
    /// Read returned -> the read's frames decoded and mounted, ns.
    pub decoded_ns: u64,
    /// Read returned -> this sample's shape computed, ns.
    pub estimated_ns: u64,
    /// Read returned -> this sample's estimate handed to the sinks, ns.
    pub handed_ns: u64,
    /// The estimate's compute time alone, ns.
    pub compute_ns: u64,
    /// The estimate's flags.
    pub flags: u32,
    /// The tip, for the status line.
    pub tip: glam::DVec3,
    /// With `--uncertainty`, the tip's standard deviation (m), for the status line; NaN without.
    pub tip_sigma: f64,
}

fn histogram() -> Histogram<u64> {
    Histogram::<u64>::new_with_bounds(1, 600_000_000_000, 3).expect("valid histogram bounds")
}

/// The latency histograms of each stage: the whole run and the current window.
pub(crate) struct Stages {
    pub total: [Histogram<u64>; 4],
    pub window: [Histogram<u64>; 4],
    pub total_estimates: u64,
    pub total_flagged: u64,
    pub window_estimates: u64,
    pub last_tip: glam::DVec3,
    /// The last `tip_sigma`, m (NaN without `--uncertainty`).
    pub last_tip_sigma: f64,
    /// The largest `tip_sigma` of the run, m.
    pub max_tip_sigma: Option<f64>,
}

/// Stage indices.
pub(crate) const DECODED: usize = 0;
pub(crate) const ESTIMATED: usize = 1;
pub(crate) const HANDED: usize = 2;
pub(crate) const COMPUTE: usize = 3;

impl Stages {
    pub fn new() -> Self {
        Self {
            total: std::array::from_fn(|_| histogram()),
            window: std::array::from_fn(|_| histogram()),
            total_estimates: 0,
            total_flagged: 0,
            window_estimates: 0,
            last_tip: glam::DVec3::ZERO,
            last_tip_sigma: f64::NAN,
            max_tip_sigma: None,
        }
    }

    pub fn record(&mut self, t: &Timing) {
        let values = [t.decoded_ns, t.estimated_ns, t.handed_ns, t.compute_ns];
        for (i, v) in values.into_iter().enumerate() {
            self.total[i].saturating_record(v.max(1));
            self.window[i].saturating_record(v.max(1));
        }
        self.total_estimates += 1;
        self.window_estimates += 1;
        self.last_tip = t.tip;
        self.last_tip_sigma = t.tip_sigma;
        if !t.tip_sigma.is_nan() {
            self.max_tip_sigma = Some(self.max_tip_sigma.map_or(t.tip_sigma, |m| m.max(t.tip_sigma)));
        }
        use crate::output::flags;
        // Sensor status only: the estimate's own flags and the live inputs' are counted apart.
        if t.flags & flags::SENSOR_STATUS != 0 {
            self.total_flagged += 1;
        }
    }

    pub fn reset_window(&mut self) {
        for h in &mut self.window {
            h.reset();
        }
        self.window_estimates = 0;
    }
}

/// Latency of each stage of the per-sample path, from the read that delivered a
/// frame's last byte (its arrival), ns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageLatency {
    /// Arrival -> decoded and mounted (every frame of the read).
    pub decoded: Percentiles,
    /// Arrival -> shape computed.
    pub estimated: Percentiles,
    /// Arrival -> estimate handed to the sinks (what `--budget-us` bounds).
    pub handed: Percentiles,
}

/// What happened in a run, for the summary and for tests.
///
/// The accounting: `decoded = estimated + shed + rejected_wrench + non_finite_shape`;
/// a recorder's `raw + raw_dropped = decoded`.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Wall time of the run.
    pub elapsed: Duration,
    /// Samples the source decoded and handed on.
    pub decoded: u64,
    /// Samples estimated (their shape handed to the sinks).
    pub estimated: u64,
    /// Samples shed unestimated under overload (see the module documentation).
    pub shed: u64,
    /// Samples whose wrench was not finite (never published).
    pub rejected_wrench: u64,
    /// Estimates whose shape overflowed (never published).
    pub non_finite_shape: u64,
    /// Estimates over the budget (arrival to handed to the sinks).
    pub misses: u64,
    /// Estimates carrying a sensor status flag.
    pub flagged: u64,
    /// Configuration changes.
    pub changes: u64,
    /// The configuration at the end.
    pub final_config: (Scheme, usize),
    /// Compute time per estimate, ns.
    pub compute: Percentiles,
    /// Each stage's latency from arrival.
    pub stages: StageLatency,
    /// The sinks, in the order given.
    pub sinks: Vec<SinkSummary>,
    /// The source's counters.
    pub source: SourceCounters,
    /// Why the source ended the run, when it did (a file's end or its bad row).
    pub source_end: Option<super::source::SourceEnd>,
    /// Largest distance between the estimated and the true tip (simulated sources), m.
    pub max_tip_deviation: Option<f64>,
    /// Timing records lost on their way to the histograms (the stats thread was behind).
    pub timings_dropped: u64,
    /// True tips of a simulated source that were not finite (its truth overflowed): not
    /// published, not compared.
    pub non_finite_truth: u64,
    /// With `--uncertainty`: estimates flagged `unobservable` (`tip_sigma` above `--max-tip-sigma`).
    pub unobservable: u64,
    /// With `--uncertainty`: the largest `tip_sigma` of the run, m.
    pub max_tip_sigma: Option<f64>,
    /// Estimates flagged `stale_gravity`: the live base pose was older than the limit, or
    /// none had come yet (0 without `--base-pose`).
    pub stale_gravity: u64,
    /// Estimates flagged `rotating_base`: the live base pose's rotation implies an unmodelled
    /// acceleration that may move the shape by over 1% of the rod's length (0 without `--base-pose`).
    pub rotating_base: u64,
    /// With `--error-estimate`: the estimates flagged `inaccurate` and the largest estimated error.
    pub errors: Option<ErrorCounts>,
    /// With the `dynamic_error` bound (a rod with `[dynamics]`): the estimates flagged `dynamic`.
    pub dynamic: Option<u64>,
    /// What the base-pose stream received, used and refused (`--base-pose`; else `None`).
    pub base_pose: Option<super::base_pose::PoseCounts>,
    /// What the actuation stream received, used and refused, and the estimates flagged
    /// `stale_actuation` (`--actuation`; else `None`).
    pub actuation: Option<ActuationSummary>,
    /// The machine's wake-up floor measured before the run (`Extras::floor`), ns.
    pub floor: Option<Percentiles>,
    /// The whole histograms (ns) behind the percentiles, by stage: `decoded`,
    /// `estimated`, `handed`, `compute`, and `written by NAME` for each sink.
    pub histograms: Vec<(String, Histogram<u64>)>,
}

/// What a run's actuation stream did (`--actuation`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ActuationSummary {
    /// The stream's counts.
    pub counts: super::actuation::ActuationCounts,
    /// Estimates flagged `stale_actuation`: the newest values were older than the limit, or
    /// none had come yet.
    pub stale: u64,
}

impl Summary {
    /// The sink of this name, if the run had one.
    pub fn sink(&self, name: &str) -> Option<&SinkSummary> {
        self.sinks.iter().find(|s| s.name == name)
    }

    /// Arrival to handed to the sinks, ns (the latency the budget bounds).
    pub fn end_to_end(&self) -> Percentiles {
        self.stages.handed
    }
}

fn line(f: &mut std::fmt::Formatter<'_>, name: &str, p: &Percentiles) -> std::fmt::Result {
    writeln!(
        f,
        "  {name}: p50 {} p99 {} p99.9 {} max {} (n = {})",
        us(p.p50),
        us(p.p99),
        us(p.p999),
        us(p.max),
        p.count
    )
}

/// A live input stream's line (base poses, actuation): what it received, used and refused
/// (`reasons`: the refusals by reason, empty when none), then what it `flagged`.
fn stream_line(
    f: &mut std::fmt::Formatter<'_>,
    name: &str,
    [received, used, rejected]: [u64; 3],
    reasons: &str,
    flagged: &str,
) -> std::fmt::Result {
    let reasons = if reasons.is_empty() {
        String::new()
    } else {
        format!(" ({reasons})")
    };
    writeln!(
        f,
        "  {name}: {received} received, {used} used, {rejected} rejected{reasons}; {flagged}"
    )
}

/// One sink's lines: what it took, what it lost, when it wrote, its own report and error.
fn sink_lines(f: &mut std::fmt::Formatter<'_>, k: &SinkSummary) -> std::fmt::Result {
    let mut parts = Vec::new();
    if k.raw + k.raw_dropped > 0 {
        parts.push(format!("{} raw samples", k.raw));
        if k.raw_dropped > 0 {
            parts.push(format!("{} raw DROPPED (ring full)", k.raw_dropped));
        }
    }
    parts.push(format!("{} estimates", k.estimates));
    if k.decimated > 0 {
        parts.push(format!("{} decimated", k.decimated));
    }
    if k.shed > 0 {
        parts.push(format!("{} shed under load (the raw samples kept)", k.shed));
    }
    if k.dropped > 0 {
        parts.push(format!("{} DROPPED (ring full)", k.dropped));
    }
    if let Some(cpu) = k.cpu {
        let n = k.raw.max(k.estimates);
        parts.push(format!(
            "CPU {:.3} s{}",
            cpu.as_secs_f64(),
            if n > 0 {
                format!(" ({} a sample)", us(cpu.as_nanos() as f64 / n as f64))
            } else {
                String::new()
            }
        ));
    }
    writeln!(f, "  sink {}: {}", k.name, parts.join(", "))?;
    if k.published.count > 0 {
        line(f, &format!("  arrival -> written by {}", k.name), &k.published)?;
    }
    for l in &k.report.lines {
        writeln!(f, "    {l}")?;
    }
    if let Some(e) = &k.error {
        writeln!(f, "    error: {e}")?;
    }
    Ok(())
}

/// What `--error-estimate` found over a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ErrorCounts {
    /// Estimates whose estimated tip error was above the planned `--tip-error`.
    pub inaccurate: u64,
    /// The largest estimated tip error, m (0 before any estimate; infinite when a second
    /// grid's pass overflowed).
    pub max: f64,
}

impl Summary {
    /// What `--error-estimate` and the `dynamic_error` bound found, when they ran.
    fn error_lines(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(e) = &self.errors {
            writeln!(
                f,
                "  error estimate: {} estimates flagged inaccurate; largest estimated tip error {:.2e} m",
                e.inaccurate, e.max
            )?;
        }
        if let Some(n) = self.dynamic {
            writeln!(
                f,
                "  dynamic: {n} estimates flagged (dynamic_error above --max-dynamic-error)"
            )?;
        }
        Ok(())
    }
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.source.faults;
        writeln!(f, "rodshape run summary ({:.1} s)", self.elapsed.as_secs_f64())?;
        writeln!(
            f,
            "  samples: {} decoded = {} estimated + {} shed (overload) + {} rejected (non-finite wrench) + {} rejected (non-finite shape)",
            self.decoded, self.estimated, self.shed, self.rejected_wrench, self.non_finite_shape
        )?;
        writeln!(
            f,
            "  deadline {}; flagged by sensor status: {}; configuration changes: {}; final {}/{}",
            misses_with_floor(self.misses, self.floor.as_ref()),
            self.flagged,
            self.changes,
            self.final_config.0,
            self.final_config.1
        )?;
        if let Some(p) = &self.base_pose {
            let flagged = format!(
                "{} estimates flagged stale_gravity, {} rotating_base",
                self.stale_gravity, self.rotating_base
            );
            stream_line(
                f,
                "base poses",
                [p.received, p.accepted, p.rejected],
                &p.reasons(),
                &flagged,
            )?;
        }
        if let Some(a) = &self.actuation {
            let c = &a.counts;
            let flagged = format!("{} estimates flagged stale_actuation", a.stale);
            stream_line(
                f,
                "actuation",
                [c.received, c.accepted, c.rejected],
                &c.reasons(),
                &flagged,
            )?;
        }
        self.error_lines(f)?;
        line(f, "compute", &self.compute)?;
        line(f, "arrival -> decoded", &self.stages.decoded)?;
        line(f, "arrival -> estimated", &self.stages.estimated)?;
        line(f, "arrival -> handed to sinks", &self.stages.handed)?;
        for k in &self.sinks {
            sink_lines(f, k)?;
        }
        write!(
            f,
            "  sensor: {} frames, {} CRC errors, {} bytes skipped, {} sync losses, {} lost (timestamps), \
             {} non-finite, {} bursts, {} reconnects",
            s.frames,
            s.crc_errors,
            s.bytes_skipped,
            s.sync_losses,
            s.lost_samples,
            s.non_finite,
            self.source.bursts,
            self.source.reconnects
        )?;
        match &self.source_end {
            Some(super::source::SourceEnd::Exhausted) => {
                write!(f, "\n  the sensor's stream ended (the end of its file)")?
            }
            Some(super::source::SourceEnd::Failed(e)) => write!(f, "\n  the sensor's stream stopped: {e}")?,
            None => {}
        }
        if self.source.skipped > 0 {
            write!(f, "\n  {} frames decoded after the run stopped", self.source.skipped)?;
        }
        if self.timings_dropped > 0 {
            write!(
                f,
                "\n  {} timing records lost (the statistics are of the rest)",
                self.timings_dropped
            )?;
        }
        if self.non_finite_truth > 0 {
            write!(
                f,
                "\n  {} true tips of the simulation were not finite (its solve overflowed): left out",
                self.non_finite_truth
            )?;
        }
        if let Some(d) = self.max_tip_deviation {
            write!(f, "\n  largest distance from the true tip: {d:.3e} m")?;
        }
        if let Some(s) = self.max_tip_sigma {
            write!(
                f,
                "\n  uncertainty: largest tip_sigma {s:.3e} m; {} estimates unobservable (tip_sigma above --max-tip-sigma)",
                self.unobservable
            )?;
        }
        Ok(())
    }
}
