//! `rodshape replay`: recompute the shapes of a recording made by `rodshape run --record`.

use std::collections::{HashMap, VecDeque};
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rodshape::estimator::ErrorEstimator;
use rodshape::output::{ShapeRecord, estimate_flags, estimate_json, flags};
use rodshape::recording::{Item, RecordedShape, RecordedWrench};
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
            Item::Wrench(w) => replay.wrench(w)?,
            Item::Shape(s) => replay.shape(*s)?,
        }
        item = reader.next_item()?;
    }
    while let Some(w) = replay.pending.pop_front() {
        replay.sample(&w, None)?;
    }
    replay.out.flush()?;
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

impl Replay<'_> {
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

    /// Recomputes one sample; compares it with its published shape, if it has one.
    fn sample(&mut self, sample: &RecordedWrench, recorded: Option<&(Scheme, RecordedShape)>) -> anyhow::Result<()> {
        self.tally.samples += 1;
        let w = BaseWrench::from_array(sample.wrench);
        let config = match (self.args.scheme, self.args.segments, recorded) {
            (Some(s), Some(n), _) => (s, n),
            (_, _, Some((s, r))) => (*s, r.segments),
            _ => (Scheme::Rk4, 32),
        };
        let (est, shape) = estimator_for(&mut self.estimators, &self.rod, config)?;
        // A run with a live base pose recorded each shape's gravity: that one, else the
        // run's fixed gravity, else the rod file's.
        let gravity = recorded
            .and_then(|(_, r)| r.gravity)
            .map(glam::DVec3::from_array)
            .or(self.gravity);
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
        let with_internal = recorded.is_some_and(|(_, r)| !r.internal.is_empty());
        let (loads_ok, strain_flag) = replay_internal_loads(
            &self.rod,
            (&w, gravity, actuation),
            shape,
            (&mut self.loads, &mut self.tendons),
            with_internal,
        );
        bits |= strain_flag;
        // The shape's own error, when the run published it: the same second grid, so the
        // same number, bit for bit (docs/daemon.md, "--error-estimate").
        let mut error = None;
        if let Some((s, r)) = recorded
            && (*s, r.segments) == config
        {
            if r.error_estimate.is_some() {
                error = error_of(&mut self.errors, &self.rod, config, (&w, gravity, actuation), shape)?;
            }
            let names = rodshape::internal::tendon_names(&self.rod);
            let tendons = (!actuation.is_empty()).then_some(rodshape::output::TendonForces {
                names: &names,
                row: actuation.len(),
                forces: &self.tendons,
            });
            let loads = loads_ok.then_some((&self.loads[..], tendons));
            let mut diff = differences_with_loads(r, shape, bits, &w, self.mcap, loads);
            if r.error_estimate.is_some() && !same_error(r.error_estimate.flatten(), error) {
                diff.push("error estimate");
            }
            self.tally.count_compared(sample.seq, &diff);
        }
        if !self.args.quiet {
            let mut e = replayed_record(sample, config, shape, bits, recorded);
            e.error_estimate = error;
            estimate_json(&mut self.line, &e, sample.host_time);
            writeln!(self.out, "{}", self.line)?;
        }
        Ok(())
    }
}

/// What differs between a recorded shape and its replay (empty: every published field is
/// the same, bit for bit): positions, tip position and frame, the flags that do not
/// depend on timing, the wrench the shape line carries.
fn differences(
    recorded: &RecordedShape,
    shape: &rodshape::RodShape,
    flags: u32,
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
    // unobservable on the run's --uncertainty sources, inaccurate on its --tip-error and
    // dynamic on its --max-dynamic-error and the filter's state over the whole stream (not
    // in the recording): not published results to reproduce.
    let replayable = |name: &str| {
        !matches!(
            name,
            "deadline_miss"
                | "stale_gravity"
                | "rotating_base"
                | "unobservable"
                | "inaccurate"
                | "dynamic"
                | "stale_actuation"
        )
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
    flags: u32,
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
/// (stale_actuation), the run's `--error-estimate`
/// and `dynamic_error` verdicts (inaccurate, dynamic) and the gravity are the run's, as recorded.
fn replayed_record(
    sample: &RecordedWrench,
    config: (Scheme, usize),
    shape: &rodshape::RodShape,
    bits: u32,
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
        if recorded.is_some_and(|(_, r)| r.flags.iter().any(|f| f == name)) {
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
