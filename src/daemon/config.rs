//! How the daemon runs, and the checks on it.

use std::time::Duration;

use crate::plan::Measurement;
use crate::scheme::Scheme;

/// How the daemon runs. Sinks are given separately ([`super::Sink`]).
#[derive(Clone, Debug)]
pub struct DaemonConfig {
    /// Per-sample budget, ns: from the frame's arrival (the read that delivered its
    /// last byte) to its shape handed to the sinks.
    pub budget_ns: f64,
    /// What to step along, cheapest first (the planner's front up to its choice,
    /// or one pinned configuration).
    pub front: Vec<Measurement>,
    /// Start at this index of `front`.
    pub start: usize,
    /// True when the configuration is pinned (`--scheme/--segments`).
    pub pinned: bool,
    /// Stop after this long.
    pub duration: Option<Duration>,
    /// Print a status line this often.
    pub stats_every: Option<Duration>,
    /// Ask for real-time priority (SCHED_FIFO), lock the memory (`mlockall`), set a 1 ns
    /// timer slack, and pin the estimating thread ([`cpu`](Self::cpu), else the last CPU).
    /// Each refusal is said in the log, never fatal.
    pub realtime: bool,
    /// Pin the estimating thread to this CPU (`--cpu`; with or without `realtime`); it must
    /// be one of the process's affinity mask.
    pub cpu: Option<usize>,
    /// Spin on the source instead of sleeping in its poll (`--busy-poll`): the estimating
    /// thread takes every datagram the moment it lands, at the price of a core kept busy.
    /// When nothing comes for [`BUSY_SPIN_LIMIT`](super::BUSY_SPIN_LIMIT) (a stopped
    /// sensor) it sleeps in the poll again, said in the log, and spins again at the next
    /// sample.
    pub busy_poll: bool,
    /// Each sink's ring holds this many seconds of samples at the sensor's rate (at least 1).
    pub ring_seconds: f64,
    /// End the run when a sink fails (a full disk under the recorder), instead of going on without it.
    pub stop_on_sink_error: bool,
    /// Gravity in the base frame (m/s²) for every sample, from a fixed base orientation
    /// (`--base-orientation`); `None`: the rod file's `[gravity] acceleration`. Needs the
    /// rod's mass.
    pub gravity: Option<glam::DVec3>,
    /// With a live base pose (`Daemon::with_base_pose`, `--base-pose`): a sample whose newest
    /// orientation arrived longer than this before the sample did is flagged
    /// `stale_gravity` (`--max-pose-age-ms`; default 100 ms).
    pub max_pose_age: Duration,
    /// With live actuation (`Extras::actuation`, `--actuation`): a sample whose newest
    /// values arrived longer than this before the sample did (or that comes before the
    /// first) is flagged `stale_actuation` (`--max-actuation-age-ms`; default 100 ms). On
    /// the sensor's clock (`actuation_clock`), the age is from the values' `t` to the
    /// sample's timestamp.
    pub max_actuation_age: Duration,
    /// Which of the values taken a sample is estimated with: the newest, or those in effect
    /// at its own timestamp (`--actuation-clock`; default the newest).
    pub actuation_clock: super::setpoints::ActuationClock,
    /// Compute the internal force, moment and surface strain at every point of every
    /// estimate and publish them (`--internal`; default off: no cost).
    pub internal: bool,
    /// Estimate the moving shape (`--dynamics`; default off: no cost): each quasi-static
    /// shape corrected by the rod's modal filter ([`crate::dynamics::ModalObserver`]), with
    /// the points' velocities. Needs the rod file's `[dynamics]`.
    pub dynamics: bool,
    /// Estimate each estimate's own tip error (`--error-estimate`; default off: it costs a
    /// second pass of half the segments): published as `error_estimate` (m), and the sample
    /// flagged `inaccurate` when it is above this fraction of the rod's length (the planned
    /// `--tip-error`). The controller then steps up to the front's configurations past
    /// `start` (finer ones the planner found within the budget), and back down when the
    /// samples are accurate again.
    pub error_estimate: Option<f64>,
    /// A rod with `[dynamics]`: bound each estimate's quasi-static error from the rod's
    /// motion (`dynamic_error`, m, from the modal filter, which then runs on every sample
    /// with or without `dynamics`), and flag it `dynamic` above this fraction of the rod's
    /// length (`--max-dynamic-error`, default [`DEFAULT_MAX_DYNAMIC_ERROR`]). `None`: no
    /// bound, no filter.
    pub dynamic_error: Option<f64>,
}

/// [`DaemonConfig::dynamic_error`]'s default: a sample is flagged `dynamic` when its
/// quasi-static error may exceed 1% of the rod's length.
pub const DEFAULT_MAX_DYNAMIC_ERROR: f64 = 0.01;

/// A configuration the daemon cannot run with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} = {value}: {expected}")]
pub struct ConfigError {
    /// The field.
    pub field: &'static str,
    /// Its value.
    pub value: String,
    /// What it must be.
    pub expected: &'static str,
}

/// Longest `duration` or `stats_every` accepted, s (a century: larger values overflow timers).
pub const MAX_SECONDS: f64 = 100.0 * 365.25 * 86400.0;

/// Longest `max_pose_age` (and `max_actuation_age`) accepted: an hour.
const MAX_POSE_AGE: Duration = Duration::from_secs(3600);

/// What `duration` and `stats_every` must be.
const RUN_TIME_EXPECTED: &str = "must be more than 0 and at most a century";

/// What `max_pose_age` must be.
const POSE_AGE_EXPECTED: &str = "must be more than 0 and at most an hour";

/// rk4/16 pinned, a budget of 500 µs (half a 1 kHz sample period), no duration, no status
/// line: what [`DaemonConfig::pinned`] makes of that configuration.
impl Default for DaemonConfig {
    fn default() -> Self {
        Self::pinned(Scheme::Rk4, 16, 500_000.0)
    }
}

impl DaemonConfig {
    /// One pinned configuration and a budget; no duration, no status line.
    /// Set the other fields with struct update syntax.
    pub fn pinned(scheme: Scheme, segments: usize, budget_ns: f64) -> Self {
        Self {
            budget_ns,
            front: vec![Measurement::unmeasured(scheme, segments)],
            start: 0,
            pinned: true,
            duration: None,
            stats_every: None,
            realtime: false,
            cpu: None,
            busy_poll: false,
            ring_seconds: 1.0,
            stop_on_sink_error: false,
            gravity: None,
            max_pose_age: super::base_pose::DEFAULT_MAX_AGE,
            max_actuation_age: super::actuation::DEFAULT_MAX_AGE,
            actuation_clock: super::setpoints::ActuationClock::Arrival,
            internal: false,
            dynamics: false,
            error_estimate: None,
            dynamic_error: None,
        }
    }

    /// `seconds` as the [`Duration`] of `field` (`duration`, `stats_every` or
    /// `max_pose_age`), for [`validate`](Self::validate) to check: a number of seconds as a
    /// person writes it. One that no `Duration` holds (negative, not a number, beyond
    /// `u64::MAX` seconds) is refused here, with the error `validate` gives that field.
    pub fn seconds(field: &'static str, seconds: f64) -> Result<Duration, ConfigError> {
        Duration::try_from_secs_f64(seconds).map_err(|_| ConfigError {
            field,
            value: format!("{seconds} s"),
            expected: match field {
                "max_pose_age" | "max_actuation_age" => POSE_AGE_EXPECTED,
                _ => RUN_TIME_EXPECTED,
            },
        })
    }

    /// Checks every field; the daemon runs only a valid configuration.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let err = |field, value: String, expected| Err(ConfigError { field, value, expected });
        if !(self.budget_ns.is_finite() && self.budget_ns > 0.0) {
            return err(
                "budget_ns",
                self.budget_ns.to_string(),
                "must be a positive number of ns",
            );
        }
        if self.front.is_empty() {
            return err("front", "[]".into(), "must hold at least one configuration");
        }
        if self.start >= self.front.len() {
            return err("start", self.start.to_string(), "must index the front");
        }
        if let Some(m) = self.front.iter().find(|m| m.segments == 0) {
            return err(
                "front",
                format!("{}/{}", m.scheme, m.segments),
                "segments must be 1 or more",
            );
        }
        for (field, d) in [("duration", self.duration), ("stats_every", self.stats_every)] {
            if let Some(d) = d
                && (d.is_zero() || d.as_secs_f64() > MAX_SECONDS)
            {
                return err(field, format!("{d:?}"), RUN_TIME_EXPECTED);
            }
        }
        if let Some(g) = self.gravity
            && !g.is_finite()
        {
            return err("gravity", format!("{g}"), "must be three finite numbers in m/s²");
        }
        if self.max_pose_age.is_zero() || self.max_pose_age > MAX_POSE_AGE {
            return err("max_pose_age", format!("{:?}", self.max_pose_age), POSE_AGE_EXPECTED);
        }
        if self.max_actuation_age.is_zero() || self.max_actuation_age > MAX_POSE_AGE {
            return err(
                "max_actuation_age",
                format!("{:?}", self.max_actuation_age),
                POSE_AGE_EXPECTED,
            );
        }
        if let Some(cpu) = self.cpu
            && super::realtime::check_cpu(cpu).is_err()
        {
            let allowed = super::realtime::cpu_list(&super::realtime::allowed_cpus());
            return err(
                "cpu",
                format!("{cpu} (this process may run on {allowed})"),
                "must be a CPU of the process's affinity mask",
            );
        }
        if let Some(t) = self.error_estimate
            && !(t.is_finite() && t > 0.0 && t < 1.0)
        {
            return err(
                "error_estimate",
                t.to_string(),
                "must be a tip error in (0, 1) of the length",
            );
        }
        if let Some(t) = self.dynamic_error
            && !(t.is_finite() && t > 0.0)
        {
            return err(
                "dynamic_error",
                t.to_string(),
                "must be a positive fraction of the length",
            );
        }
        if !(self.ring_seconds.is_finite() && (1.0..=60.0).contains(&self.ring_seconds)) {
            return err("ring_seconds", self.ring_seconds.to_string(), "must be in [1, 60] s");
        }
        Ok(())
    }
}

/// The per-sample covariance (`rodshape run --uncertainty`), given to
/// [`super::Daemon::with_uncertainty`]: every configuration of the front gets a
/// [`crate::uncertainty::CovarianceEstimator`] of `method` with these sources.
#[derive(Clone, Debug, PartialEq)]
pub struct UncertaintyConfig {
    /// What is uncertain: the wrench's covariance (base frame), the stiffness's and the
    /// actuation values'.
    pub sources: crate::uncertainty::Sources,
    /// How the covariance is propagated (`--uncertainty-method`; default linear).
    pub method: crate::uncertainty::Method,
    /// An estimate whose `tip_sigma` (m) is above this is flagged `unobservable`
    /// (`--max-tip-sigma`, default 0.05 L).
    pub max_tip_sigma: f64,
}

impl UncertaintyConfig {
    /// Checks the threshold and that something is uncertain.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.max_tip_sigma.is_finite() && self.max_tip_sigma > 0.0) {
            return Err(ConfigError {
                field: "max_tip_sigma",
                value: self.max_tip_sigma.to_string(),
                expected: "must be a positive length in m",
            });
        }
        if self.sources.is_empty() {
            return Err(ConfigError {
                field: "uncertainty.sources",
                value: "none".into(),
                expected: "needs a wrench covariance, a stiffness covariance or the actuation's standard deviations",
            });
        }
        Ok(())
    }
}
