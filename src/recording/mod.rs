//! Recordings: one writer and one reader per format, used by `rodshape run --record`,
//! `rodshape replay` and `rodshape calibrate`.
//!
//! - [`jsonl`]: JSON lines (`FILE.jsonl` or any other name): a header line with the
//!   rod and the budget, then one line per raw sample (`"type":"wrench"`) and one per
//!   published estimate (`"type":"shape"`), in the order the daemon produced them.
//! - [`mcap`]: MCAP for Foxglove (`FILE.mcap`), the same content on topics.
//! - [`calibration`]: the sample format `rodshape calibrate` reads (tips, shapes,
//!   markers beside the wrenches), which also reads both recordings above.
//!
//! One rule for non-finite values everywhere: JSON has no NaN or infinity, so a
//! non-finite number is written `null` and reads back as NaN (a raw sample the
//! daemon then rejected); nothing non-finite is ever written as a number.
//!
//! Both are read as a stream ([`Reader`]: one record at a time, in memory bounded whatever
//! the file's length): a JSON line, or an MCAP message, is at most [`MAX_LINE_BYTES`]; MCAP's
//! own limits are in [`mcap_reader`].
//!
//! [`Recorder`] is the daemon's recording sink: it records every raw sample and every
//! estimate handed to it, and flushes once a second (a kill loses at most that).

pub mod calibration;
#[cfg(feature = "mcap")]
pub mod cdr;
pub mod jsonl;
#[cfg(feature = "mcap")]
pub mod mcap;
#[cfg(feature = "mcap")]
pub mod mcap_reader;

use std::path::Path;
use std::time::{Duration, Instant};

use crate::daemon::{Sink, SinkError, SinkReport};
use crate::output::{Clock, ShapeRecord};
use crate::sensor::WrenchSample;

/// The format of a recording file, from its name: `.mcap` is MCAP, anything else JSON lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// JSON lines.
    Jsonl,
    /// MCAP.
    Mcap,
}

impl Format {
    /// The format a file name asks for.
    pub fn of(path: &Path) -> Self {
        if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap")) {
            Format::Mcap
        } else {
            Format::Jsonl
        }
    }
}

/// A raw sample read back.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedWrench {
    /// Sequence number.
    pub seq: u64,
    /// Host time, Unix s.
    pub host_time: f64,
    /// Sensor time, µs.
    pub sensor_time: Option<u32>,
    /// `fx, fy, fz, mx, my, mz`; NaN where a non-finite value was recorded (`null`).
    pub wrench: [f64; 6],
    /// Sensor status bits.
    pub status: u16,
    /// The daemon shed it (overload): it was not estimated, and the moving estimate's
    /// filter did not take it.
    pub shed: bool,
}

/// A published shape read back.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedShape {
    /// Sequence number of its sample.
    pub seq: u64,
    /// Scheme name.
    pub scheme: String,
    /// Segments.
    pub segments: usize,
    /// Positions, m, base frame.
    pub positions: Vec<[f64; 3]>,
    /// The tip position as published (m).
    pub tip_position: Option<[f64; 3]>,
    /// The tip frame as published: 9 numbers row-major (JSON lines) or a unit
    /// quaternion `x, y, z, w` (MCAP).
    pub tip_orientation: Vec<f64>,
    /// The flags as published.
    pub flags: Vec<String>,
    /// The wrench the shape line carries (its sample's), if it carries one.
    pub wrench: Option<[f64; 6]>,
    /// The gravity it was estimated under (base frame, m/s²), when the run read a live
    /// base pose (`--base-pose`).
    pub gravity: Option<[f64; 3]>,
    /// The actuators' values it was estimated with (`run --actuation`), one per
    /// `[[actuator]]` in file order; empty when the run read none.
    pub actuation: Vec<f64>,
    /// The internal loads it carried (`--internal`), 10 numbers a point: `s`, force, moment,
    /// axial, bending and surface strain (NaN where null); empty when it carried none.
    pub internal: Vec<[f64; 10]>,
    /// The actuated part of its internal loads (`--internal` with live actuation, in JSON
    /// lines): per point the backbone's force and moment, then each tendon's force as
    /// written ([`internal_actuated_numbers`]); empty when it carried none (an MCAP
    /// recording does not record them).
    pub internal_actuated: Vec<f64>,
    /// Its own tip error as published (`run --error-estimate`), m: `Some(None)` when it was
    /// published as null (no bound: the second grid's pass overflowed), `None` when the run
    /// published none.
    pub error_estimate: Option<Option<f64>>,
    /// Its bound of the quasi-static error from the rod's motion (a rod with `[dynamics]`),
    /// m; `None` when the run published none.
    pub dynamic_error: Option<f64>,
    /// `--dynamics`: the largest correction of the quasi-static shape, m; `None` without.
    pub dynamic_correction: Option<f64>,
    /// `--dynamics`: the points' velocities, m/s, base frame; empty without.
    pub velocities: Vec<[f64; 3]>,
}

/// What a run's start record says ([`Item::Start`]).
pub use crate::daemon::RunStart;

/// The start record as JSON (`type` first: JSON lines; MCAP takes it off and writes it on
/// the header's topic).
pub(crate) fn start_json(run: &RunStart) -> serde_json::Value {
    let mut v = serde_json::json!({
        "type": "start", "sample_period": run.sample_period, "dynamics": run.dynamics,
    });
    if let Some(t) = run.max_dynamic_error {
        v["max_dynamic_error"] = serde_json::json!(t);
    }
    v
}

/// A start record read back: a sample period above 0 (a finite number), the rest optional.
pub(crate) fn parse_start(v: &serde_json::Value) -> Result<RunStart, String> {
    let sample_period = v["sample_period"]
        .as_f64()
        .filter(|p| p.is_finite() && *p > 0.0)
        .ok_or_else(|| {
            format!(
                "a start record's `sample_period` {} is not a period above 0 s",
                v["sample_period"]
            )
        })?;
    let max_dynamic_error = match &v["max_dynamic_error"] {
        serde_json::Value::Null => None,
        t => Some(
            t.as_f64()
                .filter(|t| t.is_finite() && *t > 0.0)
                .ok_or_else(|| format!("a start record's `max_dynamic_error` {t} is not a fraction above 0"))?,
        ),
    };
    Ok(RunStart {
        sample_period,
        dynamics: v["dynamics"].as_bool().unwrap_or(false),
        max_dynamic_error,
    })
}

/// A shape's `velocities` (`get`: a vector's component by index, as each format writes
/// it); empty when it has none.
pub(crate) fn velocities(
    v: &serde_json::Value,
    get: impl Fn(&serde_json::Value, usize) -> Option<f64>,
) -> Result<Vec<[f64; 3]>, String> {
    match v.as_array() {
        None => Ok(Vec::new()),
        Some(points) => points
            .iter()
            .map(|p| {
                let c = |i| get(p, i).ok_or_else(|| format!("a velocity {p} is not three numbers"));
                Ok([c(0)?, c(1)?, c(2)?])
            })
            .collect(),
    }
}

/// A published `error_estimate` (`value` the shape's key; missing: `None`): a number, or
/// null for no bound.
pub(crate) fn error_estimate(value: Option<&serde_json::Value>) -> Result<Option<Option<f64>>, String> {
    match value {
        None => Ok(None),
        Some(v) if v.is_null() => Ok(Some(None)),
        Some(v) => v
            .as_f64()
            .map(|e| Some(Some(e)))
            .ok_or_else(|| format!("a shape's `error_estimate` {v} is not a number")),
    }
}

/// A published `actuation` (`value` the shape's key; missing: none): at most
/// [`crate::rod::MAX_ACTUATORS`] numbers.
pub(crate) fn actuation(value: &serde_json::Value) -> Result<Vec<f64>, String> {
    match value {
        serde_json::Value::Null => Ok(Vec::new()),
        a => a
            .as_array()
            .filter(|a| a.len() <= crate::rod::MAX_ACTUATORS)
            .and_then(|a| a.iter().map(serde_json::Value::as_f64).collect())
            .ok_or_else(|| format!("a shape's `actuation` {a} is not at most 32 numbers")),
    }
}

/// One point of a recorded `internal` array (`get`: a vector's component by index,
/// 0..3, as each format writes it): `None` when it is not one.
pub(crate) fn internal_point(
    v: &serde_json::Value,
    get: impl Fn(&serde_json::Value, usize) -> Option<f64>,
) -> Option<[f64; 10]> {
    let n = |x: &serde_json::Value| if x.is_null() { Some(f64::NAN) } else { x.as_f64() };
    let mut out = [0.0; 10];
    out[0] = n(&v["s"])?;
    for i in 0..3 {
        out[1 + i] = get(&v["force"], i)?;
        out[4 + i] = get(&v["moment"], i)?;
    }
    out[7] = n(&v["axial_strain"])?;
    out[8] = n(&v["bending_strain"])?;
    out[9] = n(&v["surface_strain"])?;
    Some(out)
}

/// The actuated part of a recorded JSON `internal` array, as
/// [`RecordedShape::internal_actuated`] holds it: per point its `backbone` force and
/// moment, then each of its `tendons`' forces in the order written.
pub(crate) fn internal_actuated(points: &[serde_json::Value]) -> Result<Vec<f64>, String> {
    let mut out = Vec::new();
    for p in points {
        let mut vector = |v: &serde_json::Value| {
            let a = v.as_array().filter(|a| a.len() == 3);
            let a = a.ok_or_else(|| format!("an internal load's backbone or tendon {v} is not a 3-vector"))?;
            for x in a {
                out.push(if x.is_null() { Some(f64::NAN) } else { x.as_f64() }.ok_or("not a number")?);
            }
            Ok::<_, String>(())
        };
        if let Some(b) = p.get("backbone") {
            vector(&b["force"])?;
            vector(&b["moment"])?;
        }
        if let Some(t) = p.get("tendons") {
            let t = t
                .as_object()
                .ok_or_else(|| format!("an internal load's tendons {t} is not an object"))?;
            for v in t.values() {
                vector(v)?;
            }
        }
    }
    Ok(out)
}

/// [`RecordedShape::internal_actuated`] of internal loads as the daemon publishes them
/// (`tendons` the forces it publishes with them, in its order).
pub fn internal_actuated_numbers(
    loads: &[crate::internal::InternalLoad],
    tendons: Option<crate::output::TendonForces<'_>>,
) -> Vec<f64> {
    let mut out = Vec::new();
    for (i, l) in loads.iter().enumerate() {
        if let Some(b) = l.backbone {
            out.extend(b.force.to_array().into_iter().chain(b.moment.to_array()));
        }
        if let Some(t) = tendons.filter(|t| t.row > 0 && t.forces.len() >= (i + 1) * t.row) {
            out.extend(t.names.iter().flat_map(|(k, _)| t.forces[i * t.row + k].to_array()));
        }
    }
    out
}

/// The 10 numbers of one internal load, as [`RecordedShape::internal`] holds them.
pub fn internal_numbers(l: &crate::internal::InternalLoad) -> [f64; 10] {
    [
        l.arc_length,
        l.force.x,
        l.force.y,
        l.force.z,
        l.moment.x,
        l.moment.y,
        l.moment.z,
        l.axial_strain,
        l.bending_strain.unwrap_or(f64::NAN),
        l.surface_strain.unwrap_or(f64::NAN),
    ]
}

/// Where a recording was cut (a crash, a kill, a full disk): the incomplete record at
/// its end is dropped and everything before it is used.
#[derive(Clone, Debug, PartialEq)]
pub struct Truncation {
    /// Bytes of the incomplete record at the end (not used).
    pub bytes: u64,
    /// Host time (Unix s) of the last complete raw sample before the cut, if any.
    pub after_host_time: Option<f64>,
}

impl std::fmt::Display for Truncation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "the recording was cut (a crash, a kill or a full disk?): {} bytes of an incomplete record at its end were dropped",
            self.bytes
        )?;
        if let Some(t) = self.after_host_time {
            write!(f, "; everything up to host time {t:.6} (Unix s) is used")?;
        }
        Ok(())
    }
}

/// What a recording holds, in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Recording {
    /// Set when the file ends in an incomplete record.
    pub truncated: Option<Truncation>,
    /// The rod file (TOML) of the header.
    pub rod: Option<String>,
    /// The budget the daemon ran with, ns.
    pub budget_ns: Option<f64>,
    /// The gravity every sample was estimated with (base frame, m/s²), when the run fixed
    /// one (`--base-orientation`); `None`: the rod file's.
    pub gravity: Option<[f64; 3]>,
    /// The run's start record (its sample period and moving estimate), when it has one.
    pub start: Option<RunStart>,
    /// Raw samples, in file order.
    pub wrenches: Vec<RecordedWrench>,
    /// Published shapes, in file order.
    pub shapes: Vec<RecordedShape>,
    /// What a damaged MCAP file lost (its bad chunks skipped, the rest used); `None`: no
    /// damage found.
    #[cfg(feature = "mcap")]
    pub damage: Option<mcap_reader::Damage>,
}

impl Recording {
    /// Takes in one record.
    pub(crate) fn take(&mut self, item: Item) {
        match item {
            Item::Header {
                rod,
                budget_ns,
                gravity,
            } => {
                self.rod = rod;
                self.budget_ns = budget_ns;
                self.gravity = gravity;
            }
            Item::Start(r) => self.start = Some(r),
            Item::Wrench(w) => self.wrenches.push(w),
            Item::Shape(s) => self.shapes.push(*s),
        }
    }
}

/// The longest JSON line of a JSON-lines recording, and the longest JSON message of an
/// MCAP one: 8 MiB (a shape of about 100 000 points; the recorder writes none longer, it
/// counts them). A longer one is refused with a message, before it is parsed.
pub const MAX_LINE_BYTES: u64 = 8 << 20;

/// One record of a recording, as [`Reader`] reads it.
#[derive(Clone, Debug, PartialEq)]
pub enum Item {
    /// The header: the rod file (TOML), the budget (ns), a fixed gravity (m/s²).
    Header {
        /// The rod file.
        rod: Option<String>,
        /// The budget, ns.
        budget_ns: Option<f64>,
        /// A fixed gravity of the run.
        gravity: Option<[f64; 3]>,
    },
    /// The run's start, after the header: what the daemon ran with that no sample says
    /// (the sample period, the moving estimate).
    Start(RunStart),
    /// A raw sample.
    Wrench(RecordedWrench),
    /// A published shape.
    Shape(Box<RecordedShape>),
}

enum Items<'a> {
    Jsonl(jsonl::JsonlItems<Box<dyn std::io::BufRead + 'a>>),
    #[cfg(feature = "mcap")]
    Mcap(Box<mcap::McapItems<std::fs::File>>),
}

/// Reads a recording of either format (by its name) one record at a time, in file order,
/// in memory bounded whatever its length.
pub struct Reader<'a> {
    items: Items<'a>,
    last_host_time: Option<f64>,
    ended: bool,
}

impl Reader<'static> {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|e| RecordingError::Io {
            path: shown.clone(),
            message: format!("cannot read: {e}"),
        })?;
        let items = match Format::of(path) {
            #[cfg(feature = "mcap")]
            Format::Mcap => Items::Mcap(Box::new(mcap::McapItems::new(file, &shown)?)),
            #[cfg(not(feature = "mcap"))]
            Format::Mcap => return Err(RecordingError::NoMcap { path: shown }),
            Format::Jsonl => Items::Jsonl(jsonl::JsonlItems::new(
                Box::new(std::io::BufReader::with_capacity(256 << 10, file)),
                &shown,
            )),
        };
        Ok(Self {
            items,
            last_host_time: None,
            ended: false,
        })
    }
}

impl<'a> Reader<'a> {
    /// Reads JSON lines from `text` (`path` names it in messages).
    pub fn jsonl(text: &'a [u8], path: &str) -> Self {
        Self {
            items: Items::Jsonl(jsonl::JsonlItems::new(Box::new(text), path)),
            last_host_time: None,
            ended: false,
        }
    }

    /// The next record; `None` at the end.
    pub fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        if self.ended {
            return Ok(None);
        }
        let item = match &mut self.items {
            Items::Jsonl(j) => j.next_item()?,
            #[cfg(feature = "mcap")]
            Items::Mcap(m) => m.next_item()?,
        };
        match &item {
            Some(Item::Wrench(w)) => self.last_host_time = Some(w.host_time),
            None => self.ended = true,
            _ => {}
        }
        Ok(item)
    }

    /// Where the file was cut, once read to its end (`None` before, or when it is whole).
    pub fn truncated(&self) -> Option<Truncation> {
        let bytes = match &self.items {
            Items::Jsonl(j) => j.truncated(),
            #[cfg(feature = "mcap")]
            Items::Mcap(m) => m.truncated(),
        };
        bytes.map(|bytes| Truncation {
            bytes,
            after_host_time: self.last_host_time,
        })
    }

    /// What a damaged MCAP file lost, so far (`None`: nothing found damaged).
    #[cfg(feature = "mcap")]
    pub fn damage(&self) -> Option<&mcap_reader::Damage> {
        match &self.items {
            Items::Mcap(m) => Some(m.damage()).filter(|d| d.any()),
            Items::Jsonl(_) => None,
        }
    }

    /// Reads everything that is left into a [`Recording`].
    pub fn collect(mut self) -> Result<Recording, RecordingError> {
        let mut out = Recording::default();
        while let Some(item) = self.next_item()? {
            out.take(item);
        }
        out.truncated = self.truncated();
        #[cfg(feature = "mcap")]
        {
            out.damage = self.damage().cloned();
        }
        Ok(out)
    }
}

/// An error with its causes ("I/O error from writing: No space left on device (os error 28)").
#[cfg(any(feature = "mcap", test))]
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut source = e.source();
    while let Some(s) = source {
        text.push_str(": ");
        text.push_str(&s.to_string());
        source = s.source();
    }
    text
}

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// The file could not be created, written or read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The system's message.
        message: String,
    },
    /// A line of a JSON-lines recording is not what the format says.
    #[error("{path} line {line}: {message}")]
    BadLine {
        /// The file.
        path: String,
        /// The line number, 1-based.
        line: usize,
        /// What was wrong.
        message: String,
    },
    /// An MCAP recording is not what the format says.
    #[cfg(feature = "mcap")]
    #[error(transparent)]
    Mcap(#[from] mcap::McapRecordError),
    /// An MCAP file, in a build without MCAP (the `mcap` feature).
    #[error("{path}: MCAP recordings need rodshape built with the `mcap` feature; use a .jsonl file")]
    NoMcap {
        /// The file.
        path: String,
    },
}

/// Creates a recording file: a new one, or (with `overwrite`) over an existing one.
/// Without `overwrite` an existing file is an error naming it and the flag.
pub fn create_file(path: &Path, overwrite: bool) -> Result<std::fs::File, RecordingError> {
    let mut options = std::fs::OpenOptions::new();
    options.write(true);
    if overwrite {
        options.create(true).truncate(true);
    } else {
        options.create_new(true);
    }
    options.open(path).map_err(|e| RecordingError::Io {
        path: path.display().to_string(),
        message: if e.kind() == std::io::ErrorKind::AlreadyExists {
            "the file exists; give --overwrite to replace it, or another name".to_owned()
        } else {
            format!("cannot create: {e}")
        },
    })
}

/// Reads a recording of either format (by its name) whole; [`Reader`] reads it one record
/// at a time.
pub fn read(path: &Path) -> Result<Recording, RecordingError> {
    Reader::open(path)?.collect()
}

/// What a recording's header holds.
#[derive(Clone, Copy, Debug)]
pub struct Header<'a> {
    /// The rod file (TOML).
    pub rod_toml: &'a str,
    /// The budget, ns.
    pub budget_ns: f64,
    /// When the run started, Unix s.
    pub start_unix: f64,
    /// A fixed gravity the run estimates with (base frame, m/s²).
    pub gravity: Option<[f64; 3]>,
}

impl Header<'_> {
    /// As JSON (`type` and `format` included).
    pub fn json(&self) -> serde_json::Value {
        let mut v = serde_json::json!({
            "type": "header", "format": jsonl::FORMAT, "version": jsonl::VERSION,
            "rod": self.rod_toml, "budget_ns": self.budget_ns, "start_unix": self.start_unix,
        });
        if let Some(g) = self.gravity {
            v["gravity"] = serde_json::json!(g);
        }
        v
    }
}

/// The gravity of a header, if it has three finite numbers.
pub(crate) fn header_gravity(v: &serde_json::Value) -> Option<[f64; 3]> {
    let a = v["gravity"].as_array().filter(|a| a.len() == 3)?;
    let g: [f64; 3] = std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN));
    g.iter().all(|x| x.is_finite()).then_some(g)
}

/// Which estimates a recording keeps (`run --record-shapes`); every raw sample is always
/// recorded, and `replay` recomputes every estimate from them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RecordShapes {
    /// Every estimate (shed only under load, before a raw sample would be lost).
    All,
    /// At most this many a second (the rest decimated).
    Rate(f64),
    /// None: raw samples only.
    None,
}

impl std::str::FromStr for RecordShapes {
    type Err = String;

    /// `all`, `none`, or a rate: `N`, `NHz` or `N Hz` (N > 0).
    fn from_str(text: &str) -> Result<Self, String> {
        let t = text.trim();
        match t.to_ascii_lowercase().as_str() {
            "all" => return Ok(Self::All),
            "none" => return Ok(Self::None),
            _ => {}
        }
        let number = t
            .strip_suffix("Hz")
            .or_else(|| t.strip_suffix("hz"))
            .unwrap_or(t)
            .trim();
        match number.parse::<f64>() {
            Ok(hz) if hz.is_finite() && hz > 0.0 => Ok(Self::Rate(hz)),
            _ => Err(format!(
                "{text:?}: expected all, none, or shapes a second (e.g. 100 or 100Hz, more than 0)"
            )),
        }
    }
}

enum Writer {
    Jsonl(jsonl::JsonlWriter),
    #[cfg(feature = "mcap")]
    Mcap(Box<mcap::McapRecorder>),
}

/// The daemon's recording sink (JSON lines or MCAP by the file's name).
pub struct Recorder {
    writer: Writer,
    clock: Clock,
    path: String,
    raw: u64,
    shapes: u64,
    last_flush: Instant,
    keep: RecordShapes,
}

/// How often the recorder flushes to the file.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

impl Recorder {
    /// Creates `path` (replacing a file there) and writes the header (the rod, the
    /// budget, the start time).
    pub fn create(path: &Path, rod_toml: &str, budget_ns: f64, clock: Clock) -> Result<Self, RecordingError> {
        Self::create_with(path, rod_toml, budget_ns, clock, true, None)
    }

    /// [`Recorder::create`]; without `overwrite` an existing file is refused; `gravity`:
    /// the fixed gravity the run estimates with (`DaemonConfig::gravity`), kept in the header
    /// so that the replay uses it too.
    pub fn create_with(
        path: &Path,
        rod_toml: &str,
        budget_ns: f64,
        clock: Clock,
        overwrite: bool,
        gravity: Option<glam::DVec3>,
    ) -> Result<Self, RecordingError> {
        let start_unix = clock.unix(Instant::now());
        let file = create_file(path, overwrite)?;
        let header = Header {
            rod_toml,
            budget_ns,
            start_unix,
            gravity: gravity.map(|g| g.to_array()),
        };
        let writer = match Format::of(path) {
            Format::Jsonl => Writer::Jsonl(jsonl::JsonlWriter::new(file, path, &header)?),
            #[cfg(feature = "mcap")]
            Format::Mcap => Writer::Mcap(Box::new(mcap::McapRecorder::new(
                file,
                path,
                &header,
                mcap::Compression::DEFAULT,
            )?)),
            #[cfg(not(feature = "mcap"))]
            Format::Mcap => {
                return Err(RecordingError::NoMcap {
                    path: path.display().to_string(),
                });
            }
        };
        Ok(Self {
            writer,
            clock,
            path: path.display().to_string(),
            raw: 0,
            shapes: 0,
            last_flush: Instant::now(),
            keep: RecordShapes::All,
        })
    }

    /// Keeps `keep` of the estimates (every one by default).
    pub fn with_shapes(mut self, keep: RecordShapes) -> Self {
        self.keep = keep;
        self
    }

    /// Records where the base frame sits: `base` in `parent` (MCAP: on `/tf`, for
    /// Foxglove; JSON lines have no place for it and are unchanged).
    #[cfg_attr(not(feature = "mcap"), allow(unused_mut, unused_variables))]
    pub fn with_frames(
        mut self,
        parent: &str,
        base_in_parent: (glam::DMat3, glam::DVec3),
    ) -> Result<Self, RecordingError> {
        #[cfg(feature = "mcap")]
        if let Writer::Mcap(w) = &mut self.writer {
            w.frame_transform(parent, mcap::FRAME_ID, base_in_parent, self.clock.unix(Instant::now()))?;
        }
        Ok(self)
    }

    fn flush(&mut self) -> Result<(), SinkError> {
        self.last_flush = Instant::now();
        match &mut self.writer {
            Writer::Jsonl(w) => w.flush().map_err(SinkError::new),
            #[cfg(feature = "mcap")]
            Writer::Mcap(w) => w.flush().map_err(SinkError::new),
        }
    }
}

impl Sink for Recorder {
    fn name(&self) -> &str {
        "recorder"
    }

    fn wants_raw(&self) -> bool {
        true
    }

    fn wants_estimates(&self) -> bool {
        self.keep != RecordShapes::None
    }

    fn max_rate_hz(&self) -> Option<f64> {
        match self.keep {
            RecordShapes::Rate(hz) => Some(hz),
            _ => None,
        }
    }

    fn sheds_estimates(&self) -> bool {
        true
    }

    fn begin(&mut self, run: &RunStart) -> Result<(), SinkError> {
        match &mut self.writer {
            Writer::Jsonl(w) => w.start(run).map_err(SinkError::new),
            #[cfg(feature = "mcap")]
            Writer::Mcap(w) => w.start(run, self.clock.unix(Instant::now())).map_err(SinkError::new),
        }
    }

    fn raw(&mut self, s: &WrenchSample, shed: bool) -> Result<(), SinkError> {
        self.raw += 1;
        match &mut self.writer {
            Writer::Jsonl(w) => w.wrench(s, shed, &self.clock).map_err(SinkError::new),
            #[cfg(feature = "mcap")]
            Writer::Mcap(w) => w.wrench(s, shed, &self.clock).map_err(SinkError::new),
        }
    }

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
        self.shapes += 1;
        let unix = self.clock.unix(e.sample.host_time);
        match &mut self.writer {
            Writer::Jsonl(w) => w.shape(e, unix).map_err(SinkError::new),
            #[cfg(feature = "mcap")]
            Writer::Mcap(w) => w.shape(e, unix).map_err(SinkError::new),
        }
    }

    fn tick(&mut self, _now: Instant) -> Result<(), SinkError> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        self.flush()?;
        #[cfg(feature = "mcap")]
        if let Writer::Mcap(w) = &mut self.writer {
            w.finish().map_err(SinkError::new)?;
        }
        let too_long = match &self.writer {
            Writer::Jsonl(w) => w.too_long(),
            #[cfg(feature = "mcap")]
            Writer::Mcap(w) => w.too_long(),
        };
        let mut lines = vec![format!(
            "recorded {} raw samples and {} shapes to {}",
            self.raw, self.shapes, self.path
        )];
        if too_long > 0 {
            lines.push(format!(
                "{too_long} records not written: longer than the {} MiB a reader takes (shapes of too many points?)",
                MAX_LINE_BYTES >> 20
            ));
        }
        Ok(SinkReport { lines })
    }

    fn finish_within(&self) -> Duration {
        Duration::from_secs(30)
    }
}
