//! `rodshape replay`: recompute the shapes of a recording made by `rodshape run --record`.
//!
//! A run with the moving estimate (`--dynamics`, or a rod with `[dynamics]` and its
//! `dynamic_error`) is replayed with the same modal filter, stepped at the run's sample
//! period (its start record) over the same samples in the same order: every sample the
//! daemon estimated (those it shed are marked so in the recording, and skipped), each
//! configuration's filter taking the state of the one before, as the daemon's do.

use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rodshape::dynamics::ModalObserver;
use rodshape::estimator::ErrorEstimator;
use rodshape::output::{ShapeRecord, estimate_flags, estimate_json, flags};
use rodshape::recording::{Item, RecordedShape, RecordedWrench, RunStart};
use rodshape::sensor::{SensorStatus, WrenchSample};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording written by `rodshape run --record` (JSON lines, or MCAP for a `.mcap` file).
    recording: PathBuf,
    /// Rod file [default: the rod stored in the recording's header].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Scheme [default: the one each sample was published with, else rk4].
    #[arg(long, requires = "segments", value_parser = super::scheme_parser())]
    scheme: Option<Scheme>,
    /// Segments [default: as the scheme].
    #[arg(long, requires = "scheme")]
    segments: Option<usize>,
    /// Write no shapes, only the summary.
    #[arg(long)]
    quiet: bool,
}

/// Raw samples held while their published shape may still come: a shape follows its raw
/// sample in the file, at most a recorder's ring later (the recorder writes raw samples
/// first). At 64 bytes a sample, 4 MiB whatever the recording's length.
const WINDOW: usize = 1 << 16;

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let mut rod: Option<Rod> = match &args.rod {
        Some(p) => Some(super::read_rod(p)?),
        None => None,
    };
    let mut reader = rodshape::recording::Reader::open(&args.recording)?;
    let mcap = rodshape::recording::Format::of(&args.recording) == rodshape::recording::Format::Mcap;
    // The header comes first; a recording without one replays with --rod.
    let mut first = reader.next_item()?;
    let mut gravity = None;
    if let Some(Item::Header {
        rod: toml, gravity: g, ..
    }) = &first
    {
        if rod.is_none()
            && let Some(toml) = toml
        {
            rod = Some(Rod::from_toml_str(toml).context("the recording header's rod")?);
        }
        gravity = g.map(glam::DVec3::from_array);
        first = reader.next_item()?;
    }
    let rod = rod.context("the recording has no header with a rod; give --rod")?;
    if let Some(g) = gravity {
        eprintln!("rodshape replay: the run fixed gravity at {g} m/s² (base frame); the replay uses it too");
    }
    let stdout = std::io::stdout().lock();
    let mut replay = Replay {
        args: &args,
        rod,
        mcap,
        gravity,
        moving: None,
        estimators: HashMap::new(),
        errors: HashMap::new(),
        out: std::io::BufWriter::new(stdout),
        line: String::new(),
        tally: Tally::default(),
        loads: Vec::new(),
        tendons: Vec::new(),
        pending: VecDeque::new(),
    };
    let mut item = first;
    while let Some(i) = item {
        match i {
            Item::Header { .. } => {}
            Item::Start(run) => replay.start(&run)?,
            Item::Wrench(w) => replay.wrench(w)?,
            Item::Shape(s) => replay.shape(*s)?,
        }
        item = reader.next_item()?;
    }
    while let Some(w) = replay.pending.pop_front() {
        replay.sample(&w, None)?;
    }
    replay.out.flush()?;
    if let Some(m) = replay.moving.as_ref().filter(|m| m.shed > 0) {
        eprintln!(
            "rodshape replay: {} samples the run shed (overload: not estimated, not filtered) skipped",
            m.shed
        );
    }
    let shown = args.recording.display();
    if let Some(t) = reader.truncated() {
        eprintln!("rodshape replay: {shown}: {t}");
    }
    let damaged = reader.damage().cloned();
    if let Some(d) = &damaged {
        eprintln!("rodshape replay: {shown}: {d}");
    }
    replay.tally.conclude(damaged.is_some())
}

/// A replay under way: what it needs for each sample, and the raw samples whose shape may
/// still come.
struct Replay<'a> {
    args: &'a ReplayArgs,
    rod: Rod,
    mcap: bool,
    gravity: Option<glam::DVec3>,
    /// The run's moving estimate (its start record said it had one).
    moving: Option<Moving>,
    estimators: Estimators,
    /// The second grids of the configurations whose shapes were published with their own
    /// error (`run --error-estimate`), made the first time one is met.
    errors: HashMap<(Scheme, usize), ErrorEstimator>,
    out: std::io::BufWriter<std::io::StdoutLock<'static>>,
    line: String,
    tally: Tally,
    loads: Vec<rodshape::internal::InternalLoad>,
    /// Each actuator's force at every point of `loads` (an actuated run's).
    tendons: Vec<glam::DVec3>,
    pending: VecDeque<RecordedWrench>,
}

/// The moving estimate of a run (`--dynamics`, or the `dynamic_error` of a rod with
/// `[dynamics]`), replayed as the daemon ran it (src/daemon/estimating.rs, `move_shape`).
struct Moving {
    /// `--dynamics`: the shapes are corrected, with the points' velocities.
    correct: bool,
    /// `dynamic_error` above this (m) flags a sample `dynamic`; `None`: none published.
    threshold: Option<f64>,
    period: f64,
    /// A filter per configuration met, and the one holding the newest state.
    observers: HashMap<(Scheme, usize), ModalObserver>,
    current: Option<(Scheme, usize)>,
    velocities: Vec<glam::DVec3>,
    /// The configuration and gravity of the last published shape: a sample whose shape was
    /// not recorded was estimated with them (the controller's changes are rare).
    last: Option<((Scheme, usize), Option<glam::DVec3>)>,
    /// Samples the run shed (not estimated), skipped.
    shed: u64,
}

/// What the moving estimate made of one sample: its bound and its correction.
#[derive(Clone, Copy, Default)]
struct Moved {
    dynamic_error: Option<f64>,
    dynamic_correction: Option<f64>,
    flags: u32,
}

impl Moving {
    /// The sample (its wrench estimated as `config` under `gravity`, the shape `shape`) into
    /// the filter of `config` (the state taken from the last configuration's); with
    /// `--dynamics` the shape corrected and the velocities into `self.velocities`.
    fn step(
        &mut self,
        rod: &Rod,
        config: (Scheme, usize),
        (w, gravity): (&BaseWrench, glam::DVec3),
        shape: &mut rodshape::RodShape,
    ) -> anyhow::Result<Moved> {
        if !self.observers.contains_key(&config) {
            let o = ModalObserver::new(rod, config.1, self.period)
                .context("the run's moving estimate (its start record) needs the rod's [dynamics]")?;
            self.observers.insert(config, o);
        }
        if let Some(from) = self.current.filter(|c| *c != config) {
            let previous = self.observers[&from].clone();
            self.observers
                .get_mut(&config)
                .expect("made above")
                .take_state(&previous);
        }
        self.current = Some(config);
        let observer = self.observers.get_mut(&config).expect("made above");
        observer.update(w, gravity);
        let mut moved = Moved::default();
        self.velocities.clear();
        if self.correct {
            let points = shape.positions.len();
            self.velocities.resize(points, glam::DVec3::ZERO);
            moved.dynamic_correction = Some(observer.correct(shape, &mut self.velocities));
        }
        if let Some(threshold) = self.threshold {
            let bound = observer.dynamic_error();
            moved.dynamic_error = Some(bound);
            if bound > threshold {
                moved.flags = flags::DYNAMIC;
            }
        }
        Ok(moved)
    }
}

impl Replay<'_> {
    /// The run's start record: with a moving estimate, the replay runs it too.
    fn start(&mut self, run: &RunStart) -> anyhow::Result<()> {
        let threshold = run.max_dynamic_error.map(|t| t * self.rod.length);
        if !(run.dynamics || threshold.is_some()) {
            return Ok(());
        }
        if self.rod.dynamics().is_none() {
            bail!(
                "the run estimated the moving shape (--dynamics or a rod file's [dynamics]), and this rod has no [dynamics] table: \
                 replay with the recording's own rod (no --rod) or one with the table"
            );
        }
        eprintln!(
            "rodshape replay: the run's moving estimate ({}) replayed at its sample period {} s",
            if run.dynamics { "--dynamics" } else { "dynamic_error" },
            run.sample_period
        );
        self.moving = Some(Moving {
            correct: run.dynamics,
            threshold,
            period: run.sample_period,
            observers: HashMap::new(),
            current: None,
            velocities: Vec::new(),
            last: None,
            shed: 0,
        });
        Ok(())
    }

    /// A raw sample: held until its shape comes, or replayed without one when the window
    /// is full.
    fn wrench(&mut self, w: RecordedWrench) -> anyhow::Result<()> {
        self.pending.push_back(w);
        if self.pending.len() > WINDOW
            && let Some(w) = self.pending.pop_front()
        {
            self.sample(&w, None)?;
        }
        Ok(())
    }

    /// A published shape: the raw samples before its own had none (shapes come in the order
    /// of their samples), its own is replayed against it; a shape whose raw sample is not
    /// held is counted (it cannot be reproduced).
    fn shape(&mut self, s: RecordedShape) -> anyhow::Result<()> {
        let scheme: Scheme = s.scheme.parse()?;
        if s.segments > rodshape::estimator::MAX_SEGMENTS {
            bail!(
                "a published shape (seq {}) claims {} segments: more than the limit of {} (the recording is damaged?)",
                s.seq,
                s.segments,
                rodshape::estimator::MAX_SEGMENTS
            );
        }
        while self.pending.front().is_some_and(|w| w.seq < s.seq) {
            let w = self.pending.pop_front().expect("a front");
            self.sample(&w, None)?;
        }
        match self.pending.front() {
            Some(w) if w.seq == s.seq => {
                let w = self.pending.pop_front().expect("a front");
                self.sample(&w, Some(&(scheme, s)))
            }
            _ => {
                self.tally.orphans += 1;
                Ok(())
            }
        }
    }

    /// Recomputes one sample; compares it with its published shape, if it has one. A run's
    /// shed sample is skipped when the run had a moving estimate (its filter did not take it).
    fn sample(&mut self, sample: &RecordedWrench, recorded: Option<&(Scheme, RecordedShape)>) -> anyhow::Result<()> {
        self.tally.samples += 1;
        if sample.shed
            && let Some(m) = &mut self.moving
        {
            m.shed += 1;
            return Ok(());
        }
        let w = BaseWrench::from_array(sample.wrench);
        // A moving run's sample without its shape: the last shape's configuration and gravity.
        let last = self.moving.as_ref().and_then(|m| m.last).filter(|_| recorded.is_none());
        let config = match (self.args.scheme, self.args.segments, recorded) {
            (Some(s), Some(n), _) => (s, n),
            (_, _, Some((s, r))) => (*s, r.segments),
            _ => last.map_or((Scheme::Rk4, 32), |l| l.0),
        };
        // A run with a live base pose recorded each shape's gravity: that one, else the
        // run's fixed gravity, else the rod file's.
        let gravity = recorded
            .and_then(|(_, r)| r.gravity)
            .map(glam::DVec3::from_array)
            .or(last.and_then(|l| l.1))
            .or(self.gravity);
        if let (Some(m), Some((s, r))) = (&mut self.moving, recorded) {
            m.last = Some(((*s, r.segments), gravity));
        }
        let (est, shape) = estimator_for(&mut self.estimators, &self.rod, config)?;
        // A run with live actuation recorded each shape's values: estimated with them.
        let actuation = recorded.map_or(&[][..], |(_, r)| &r.actuation[..]);
        let result = match gravity {
            _ if !actuation.is_empty() => est.estimate_actuated(&w, gravity, actuation, shape),
            Some(g) => est.estimate_with_gravity(&w, g, shape),
            None => est.estimate(&w, shape),
        };
        if result.is_err() {
            self.tally.rejected += 1;
            return Ok(());
        }
        self.tally.computed += 1;
        let mut bits = estimate_flags(SensorStatus(sample.status), &est.diagnostics());
        let compared = recorded.filter(|(s, r)| (*s, r.segments) == config);
        // The shape's own error, when the run published it: the same second grid on the
        // quasi-static shape, so the same number, bit for bit (docs/daemon.md, "--error-estimate").
        let error = match compared {
            Some((_, r)) if r.error_estimate.is_some() => {
                error_of(&mut self.errors, &self.rod, config, (&w, gravity, actuation), shape)?
            }
            _ => None,
        };
        let moved = match &mut self.moving {
            Some(m) => Some(m.step(
                &self.rod,
                config,
                (&w, gravity.unwrap_or(self.rod.default_gravity())),
                shape,
            )?),
            None => None,
        };
        bits |= moved.map_or(0, |m| m.flags);
        let with_internal = recorded.is_some_and(|(_, r)| !r.internal.is_empty());
        let (loads_ok, strain_flag) = replay_internal_loads(
            &self.rod,
            (&w, gravity, actuation),
            shape,
            (&mut self.loads, &mut self.tendons),
            with_internal,
        );
        bits |= strain_flag;
        let velocities = self.moving.as_ref().map_or(&[][..], |m| &m.velocities[..]);
        if let Some((_, r)) = compared {
            let names = rodshape::internal::tendon_names(&self.rod);
            let tendons = (!actuation.is_empty()).then_some(rodshape::output::TendonForces {
                names: &names,
                row: actuation.len(),
                forces: &self.tendons,
            });
            let loads = loads_ok.then_some((&self.loads[..], tendons));
            let mut diff = differences_with_loads(r, shape, (bits, moved.is_some()), &w, self.mcap, loads);
            if r.error_estimate.is_some() && !same_error(r.error_estimate.flatten(), error) {
                diff.push("error estimate");
            }
            if let Some(m) = moved {
                diff.extend(moving_differences(r, &m, velocities));
            }
            self.tally.count_compared(sample.seq, &diff);
        }
        if !self.args.quiet {
            let mut e = replayed_record(sample, config, shape, (bits, moved.is_some()), recorded);
            e.error_estimate = error;
            if let Some(m) = moved {
                e.dynamic_error = m.dynamic_error;
                e.dynamic_correction = m.dynamic_correction;
                e.velocities.extend_from_slice(velocities);
            }
            estimate_json(&mut self.line, &e, sample.host_time);
            writeln!(self.out, "{}", self.line)?;
        }
        Ok(())
    }
}

/// What of the moving estimate differs between a recorded shape and its replay, bit for
/// bit: its bound, its correction, the points' velocities.
fn moving_differences(recorded: &RecordedShape, moved: &Moved, velocities: &[glam::DVec3]) -> Vec<&'static str> {
    let same = |a: Option<f64>, b: Option<f64>| a.map(f64::to_bits) == b.map(f64::to_bits);
    let mut out = Vec::new();
    if !same(recorded.dynamic_error, moved.dynamic_error) {
        out.push("dynamic error");
    }
    if !same(recorded.dynamic_correction, moved.dynamic_correction) {
        out.push("dynamic correction");
    }
    let velocities_same = recorded.velocities.len() == velocities.len()
        && recorded
            .velocities
            .iter()
            .zip(velocities)
            .all(|(a, b)| a.iter().zip(b.to_array()).all(|(x, y)| x.to_bits() == y.to_bits()));
    if !velocities_same {
        out.push("velocities");
    }
    out
}

/// What differs between a recorded shape and its replay (empty: every published field is
/// the same, bit for bit): positions, tip position and frame, the flags that do not
/// depend on timing, the wrench the shape line carries.
fn differences(
    recorded: &RecordedShape,
    shape: &rodshape::RodShape,
    (flags, moving): (u32, bool),
    wrench: &BaseWrench,
    mcap: bool,
) -> Vec<&'static str> {
    let bits = |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let mut out = Vec::new();
    let positions_same = recorded.positions.len() == shape.positions.len()
        && recorded
            .positions
            .iter()
            .zip(&shape.positions)
            .all(|(a, b)| bits(a, &b.to_array()));
    if !positions_same {
        out.push("positions");
    }
    if recorded.tip_position.is_none_or(|t| !bits(&t, &shape.tip().to_array())) {
        out.push("tip position");
    }
    let m = shape.tip_rotation();
    let orientation: Vec<f64> = if mcap {
        rodshape::recording::mcap::quaternion(m).to_vec()
    } else {
        m.transpose().to_cols_array().to_vec()
    };
    if !bits(&recorded.tip_orientation, &orientation) {
        out.push("tip rotation");
    }
    // deadline_miss, stale_gravity and stale_actuation depend on the machine's timing (when
    // a sample and a base pose or the actuators' values arrived), rotating_base on the base poses (not in the recording),
    // unobservable on the run's --uncertainty sources, inaccurate on its --tip-error: not
    // published results to reproduce. dynamic is the moving estimate's (replayed with it,
    // `moving`, when the recording has the run's start record).
    let replayable = |name: &str| {
        !matches!(
            name,
            "deadline_miss" | "stale_gravity" | "rotating_base" | "unobservable" | "inaccurate" | "stale_actuation"
        ) && (moving || name != "dynamic")
    };
    let expected: Vec<&str> = flags::NAMES
        .iter()
        .filter(|(bit, name)| flags & bit != 0 && replayable(name))
        .map(|(_, n)| *n)
        .collect();
    let got: Vec<&str> = recorded
        .flags
        .iter()
        .map(String::as_str)
        .filter(|f| replayable(f))
        .collect();
    if got != expected {
        out.push("flags");
    }
    if recorded.wrench.is_none_or(|w| !bits(&w, &wrench.to_array())) {
        out.push("wrench");
    }
    out
}

/// The tip error of `shape` (configuration `config`'s estimate of `w` under `gravity` with
/// `actuation`, the `sample`) by
/// its second grid, as the daemon computes it; `None` where the daemon publishes none (the
/// second grid refused the sample).
fn error_of(
    errors: &mut HashMap<(Scheme, usize), ErrorEstimator>,
    rod: &Rod,
    config: (Scheme, usize),
    (w, gravity, actuation): (&BaseWrench, Option<glam::DVec3>, &[f64]),
    shape: &rodshape::RodShape,
) -> anyhow::Result<Option<f64>> {
    let e = match errors.entry(config) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => e.insert(ErrorEstimator::new(rod, config.0, config.1)?),
    };
    Ok(e.tip_error(w, gravity, actuation, shape).ok())
}

/// Whether a published error (`None`: null, no bound) is the replay's (`None`: none;
/// infinite: no bound), bit for bit.
fn same_error(published: Option<f64>, replayed: Option<f64>) -> bool {
    match (published, replayed) {
        (Some(p), Some(r)) => p.to_bits() == r.to_bits(),
        (None, Some(r)) => !r.is_finite(),
        _ => false,
    }
}

/// An estimator and its shape per configuration met in the recording.
type Estimators = HashMap<(Scheme, usize), (Estimator, rodshape::RodShape)>;

/// The estimator and shape of `config`, made the first time it is met.
fn estimator_for<'e>(
    estimators: &'e mut Estimators,
    rod: &Rod,
    config: (Scheme, usize),
) -> anyhow::Result<&'e mut (Estimator, rodshape::RodShape)> {
    Ok(match estimators.entry(config) {
        std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
        std::collections::hash_map::Entry::Vacant(e) => {
            let est = Estimator::new(rod, config.0, config.1)?;
            let shape = est.new_shape();
            e.insert((est, shape))
        }
    })
}

/// The internal loads along `shape` into `loads`, when the rod has a strain limit or the
/// run published them (`published`): whether they were computed, and the strain-limit
/// flag when they exceed the limit.
fn replay_internal_loads(
    rod: &Rod,
    (w, gravity, actuation): (&BaseWrench, Option<glam::DVec3>, &[f64]),
    shape: &rodshape::RodShape,
    (loads, tendons): (&mut Vec<rodshape::internal::InternalLoad>, &mut Vec<glam::DVec3>),
    published: bool,
) -> (bool, u32) {
    let mut loads_ok = false;
    let mut bits = 0;
    if rod.section.and_then(|s| s.max_strain).is_some() || published {
        let points = shape.positions.len();
        loads.resize(points, Default::default());
        let g = gravity.unwrap_or(rod.default_gravity());
        loads_ok = if actuation.is_empty() {
            rodshape::internal::internal_loads(rod, w, g, shape, loads).is_ok()
        } else {
            // As the daemon: the backbone's share and the tendons' forces under the recorded values.
            tendons.resize(points * actuation.len(), glam::DVec3::ZERO);
            rodshape::internal::actuated_internal_loads(rod, w, g, actuation, shape, loads, tendons).is_ok()
        };
        if loads_ok
            && rod.section.and_then(|s| s.max_strain).is_some()
            && rodshape::internal::strain_excess(rod, loads).is_some()
        {
            bits |= flags::STRAIN_LIMIT;
        }
    }
    (loads_ok, bits)
}

/// [`differences`], and the internal loads when the run published them (`run --internal`):
/// `loads` the replay's (with the tendons' forces of an actuated run), `None` when they
/// could not be computed.
fn differences_with_loads(
    recorded: &RecordedShape,
    shape: &rodshape::RodShape,
    flags: (u32, bool),
    wrench: &BaseWrench,
    mcap: bool,
    loads: Option<(
        &[rodshape::internal::InternalLoad],
        Option<rodshape::output::TendonForces<'_>>,
    )>,
) -> Vec<&'static str> {
    let mut diff = differences(recorded, shape, flags, wrench, mcap);
    let same = |a: &[f64; 10], b: &[f64; 10]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
    let reproduced = loads.is_some_and(|(loads, tendons)| {
        let actuated = rodshape::recording::internal_actuated_numbers(loads, tendons);
        let bits =
            |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
        recorded.internal.len() == loads.len()
            && recorded
                .internal
                .iter()
                .zip(loads)
                .all(|(a, l)| same(a, &rodshape::recording::internal_numbers(l)))
            // An MCAP recording carries no backbone or tendons' forces to compare.
            && (mcap || bits(&recorded.internal_actuated, &actuated))
    });
    if !recorded.internal.is_empty() && !reproduced {
        diff.push("internal loads");
    }
    diff
}

/// The replayed estimate of a recorded sample as the daemon would publish it; what
/// depended on the base poses (stale_gravity, rotating_base) or the actuation's timing
/// (stale_actuation), the run's `--error-estimate` verdict (inaccurate), the `dynamic_error`
/// verdict (dynamic) unless the moving estimate was replayed (`moving`) and the gravity are
/// the run's, as recorded.
fn replayed_record(
    sample: &RecordedWrench,
    config: (Scheme, usize),
    shape: &rodshape::RodShape,
    (bits, moving): (u32, bool),
    recorded: Option<&(Scheme, RecordedShape)>,
) -> ShapeRecord {
    let mut e = ShapeRecord::with_capacity(shape.segments());
    e.sample = WrenchSample {
        sensor_time_us: sample.sensor_time,
        status: SensorStatus(sample.status),
        sequence: sample.seq,
        ..WrenchSample::at(Instant::now(), BaseWrench::from_array(sample.wrench))
    };
    e.scheme = config.0;
    e.segments = config.1;
    e.positions.extend_from_slice(&shape.positions);
    e.tip_rotation = shape.tip_rotation();
    e.flags = bits;
    for (bit, name) in [
        (flags::STALE_GRAVITY, "stale_gravity"),
        (flags::ROTATING_BASE, "rotating_base"),
        (flags::INACCURATE, "inaccurate"),
        (flags::DYNAMIC, "dynamic"),
        (flags::STALE_ACTUATION, "stale_actuation"),
    ] {
        if !(moving && bit == flags::DYNAMIC) && recorded.is_some_and(|(_, r)| r.flags.iter().any(|f| f == name)) {
            e.flags |= bit;
        }
    }
    e.gravity = recorded.and_then(|(_, r)| r.gravity).map(glam::DVec3::from_array);
    if let Some((_, r)) = recorded {
        e.actuation.extend_from_slice(&r.actuation);
    }
    e
}

/// What the replay counted: shapes computed and rejected, published ones compared and
/// reproduced, and the first that was not.
#[derive(Default)]
struct Tally {
    samples: u64,
    orphans: u64,
    computed: u64,
    rejected: u64,
    compared: u64,
    identical: u64,
    first_difference: Option<String>,
}

impl Tally {
    /// Counts a published shape compared with its replay, `diff` what differs (empty: none).
    fn count_compared(&mut self, seq: u64, diff: &[&str]) {
        self.compared += 1;
        if diff.is_empty() {
            self.identical += 1;
        } else if self.first_difference.is_none() {
            self.first_difference = Some(format!("seq {seq}: {} differ", diff.join(", ")));
        }
    }

    /// Says the summary on stderr; an error when a published shape (`orphans` of them
    /// without their raw sample) was not reproduced. In a `damaged` recording a shape whose
    /// raw sample was in a skipped chunk is said, not an error.
    fn conclude(&self, damaged: bool) -> anyhow::Result<()> {
        let Self {
            samples,
            orphans,
            computed,
            rejected,
            compared,
            identical,
            ..
        } = *self;
        eprintln!(
            "rodshape replay: {samples} wrench samples, {computed} shapes computed, {rejected} rejected; \
             {identical} of {} published shapes reproduced bit for bit (every published field)",
            compared + orphans
        );
        if orphans > 0 {
            let why = if damaged {
                " (their raw samples were in what was skipped)"
            } else {
                ""
            };
            eprintln!("rodshape replay: {orphans} published shapes have no raw sample in the recording{why}");
        }
        // A damaged file's orphans lost their raw sample to the damage: not a difference.
        let orphans = if damaged { 0 } else { orphans };
        if let Some(d) = &self.first_difference {
            eprintln!("rodshape replay: first difference: {d}");
        }
        if identical != compared + orphans {
            bail!(
                "{} published shapes differ from their replay",
                compared + orphans - identical
            );
        }
        Ok(())
    }
}
