//! JSON-lines recordings: the writer and the reader.
//!
//! ```text
//! {"type":"header","format":"rodshape-recording","version":1,"rod":"...TOML...","budget_ns":625000.0,"start_unix":1765000000.0}
//! {"type":"start","sample_period":0.00125,"dynamics":false}
//! {"type":"wrench","seq":0,"host_time":1765000000.001,"read_time":1765000000.0012,"sensor_time":1250,"wrench":[fx,fy,fz,mx,my,mz],"status":0}
//! {"type":"shape","seq":0,"host_time":...,"sensor_time":1250,"wrench":[...],"scheme":"rk4","segments":16,...}
//! ```
//!
//! Times are Unix seconds (`host_time` the host's estimate of when the sensor took the
//! sample, `read_time` when the read delivering it returned), `sensor_time` the
//! sensor's own clock in µs (wrapping at 2³², `null` when it has none); a sample the
//! daemon shed (overload: not estimated) has `"shed":true`. A shape line is a published
//! JSON line (`output::estimate_json`) with its type first. The start line (what the
//! daemon ran with: the sample period, `--dynamics`, the `max_dynamic_error` fraction of a
//! rod with `[dynamics]`) comes right after the header when the daemon wrote the file.

use std::fmt::Write as _;
use std::io::{BufRead, BufWriter, Read, Write};
use std::path::Path;

use serde_json::Value;

use super::{Item, RecordedShape, RecordedWrench, Recording, RecordingError};
use crate::output::{Clock, ShapeRecord, estimate_json, wrench_json};
use crate::sensor::WrenchSample;

/// The format name and version in the header.
pub const FORMAT: &str = "rodshape-recording";
/// The version this build writes and reads.
pub const VERSION: u64 = 1;

/// Writes a JSON-lines recording.
pub struct JsonlWriter {
    out: BufWriter<std::fs::File>,
    path: String,
    line: String,
    too_long: u64,
}

impl JsonlWriter {
    /// Writes the header line to `file`, the file at `path`.
    pub fn new(file: std::fs::File, path: &Path, header: &super::Header<'_>) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let mut w = Self {
            out: BufWriter::with_capacity(256 * 1024, file),
            path: shown,
            line: String::with_capacity(64 * 1024),
            too_long: 0,
        };
        w.line = header.json().to_string();
        w.write_line()?;
        // On disk at once: a recording killed in its first second still has its header.
        w.flush()?;
        Ok(w)
    }

    /// Records longer than a reader takes ([`super::MAX_LINE_BYTES`]), not written.
    pub fn too_long(&self) -> u64 {
        self.too_long
    }

    fn write_line(&mut self) -> Result<(), RecordingError> {
        if self.line.len() as u64 >= super::MAX_LINE_BYTES {
            self.too_long += 1;
            return Ok(());
        }
        self.out
            .write_all(self.line.as_bytes())
            .and_then(|()| self.out.write_all(b"\n"))
            .map_err(|e| RecordingError::Io {
                path: self.path.clone(),
                message: format!("cannot write: {e}"),
            })
    }

    /// The run's start record (after the header).
    pub fn start(&mut self, run: &super::RunStart) -> Result<(), RecordingError> {
        self.line = super::start_json(run).to_string();
        self.write_line()
    }

    /// One raw sample (`shed`: the daemon shed it, `"shed":true` on its line).
    pub fn wrench(&mut self, s: &WrenchSample, shed: bool, clock: &Clock) -> Result<(), RecordingError> {
        wrench_json(&mut self.line, s, clock);
        if shed {
            self.line.pop();
            self.line.push_str(",\"shed\":true}");
        }
        self.write_line()
    }

    /// One published estimate (`unix`: its host time).
    pub fn shape(&mut self, e: &ShapeRecord, unix: f64) -> Result<(), RecordingError> {
        estimate_json(&mut self.line, e, unix);
        // Shape lines carry their type first, like every recorder line.
        self.line.replace_range(..1, "{\"type\":\"shape\",");
        self.write_line()
    }

    /// Writes what is buffered to the file.
    pub fn flush(&mut self) -> Result<(), RecordingError> {
        self.out.flush().map_err(|e| RecordingError::Io {
            path: self.path.clone(),
            message: format!("cannot write: {e}"),
        })
    }
}

fn numbers<const N: usize>(v: &Value, key: &str, nulls_are_nan: bool) -> Result<[f64; N], String> {
    let arr = v[key]
        .as_array()
        .ok_or_else(|| format!("`{key}` is missing or not an array"))?;
    if arr.len() != N {
        return Err(format!("`{key}` has {} values, expected {N}", arr.len()));
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = match x.as_f64() {
            Some(x) => x,
            None if x.is_null() && nulls_are_nan => f64::NAN,
            None => return Err(format!("`{key}` holds {x}, not a number")),
        };
    }
    Ok(out)
}

/// Parses a JSON-lines recording (`path` only names it in messages). A file cut
/// anywhere reads: an incomplete last line (no newline after it, and not a whole
/// record) is dropped and reported in [`Recording::truncated`]; a bad line before
/// the end is an error.
pub fn parse(text: &str, path: &str) -> Result<Recording, RecordingError> {
    super::Reader::jsonl(text.as_bytes(), path).collect()
}

/// A JSON-lines recording read one line at a time (each at most
/// [`super::MAX_LINE_BYTES`]: memory bounded whatever the file's length).
pub(crate) struct JsonlItems<R> {
    input: R,
    path: String,
    line: Vec<u8>,
    number: usize,
    truncated: Option<u64>,
}

impl<R: BufRead> JsonlItems<R> {
    /// Reads `input`, the file at `path`.
    pub(crate) fn new(input: R, path: &str) -> Self {
        Self {
            input,
            path: path.to_owned(),
            line: Vec::new(),
            number: 0,
            truncated: None,
        }
    }

    /// Bytes of the incomplete last line of a cut file (known at its end).
    pub(crate) fn truncated(&self) -> Option<u64> {
        self.truncated
    }

    /// The next record; `None` at the end.
    pub(crate) fn next_item(&mut self) -> Result<Option<Item>, RecordingError> {
        loop {
            self.line.clear();
            self.number += 1;
            let n = self.number;
            let bad = |message: String| RecordingError::BadLine {
                path: self.path.clone(),
                line: n,
                message,
            };
            let limit = super::MAX_LINE_BYTES;
            let read = (&mut self.input)
                .take(limit + 1)
                .read_until(b'\n', &mut self.line)
                .map_err(|e| RecordingError::Io {
                    path: self.path.clone(),
                    message: format!("cannot read: {e}"),
                })?;
            if read == 0 {
                return Ok(None);
            }
            let complete = self.line.ends_with(b"\n");
            if !complete && read as u64 > limit {
                return Err(bad(format!(
                    "longer than the limit of {limit} bytes ({} MiB) for one line: not a recording rodshape writes (damaged, or another file?)",
                    limit >> 20
                )));
            }
            let text = String::from_utf8_lossy(&self.line);
            let text = text.trim_end_matches(['\n', '\r']);
            if text.trim().is_empty() {
                continue;
            }
            let v: Value = match serde_json::from_str(text) {
                Ok(v) => v,
                Err(_) if !complete => {
                    self.truncated = Some(read as u64);
                    return Ok(None);
                }
                Err(e) => return Err(bad(format!("not JSON ({e})"))),
            };
            return read_record(&v).map(Some).map_err(bad);
        }
    }
}

/// One line's record, by its type; the error says what is wrong with the line.
fn read_record(v: &Value) -> Result<Item, String> {
    match v["type"].as_str() {
        Some("header") => read_header(v),
        Some("start") => Ok(Item::Start(super::parse_start(v)?)),
        Some("wrench") => Ok(Item::Wrench(wrench_record(v)?)),
        Some("shape") => Ok(Item::Shape(Box::new(shape_record(v)?))),
        other => Err(format!("unknown record type {other:?}")),
    }
}

/// The header line: its format and version checked, its rod, budget and gravity.
fn read_header(v: &Value) -> Result<Item, String> {
    let version = v["version"].as_u64();
    if v["format"].as_str() != Some(FORMAT) || version != Some(VERSION) {
        let mut m = String::new();
        let _ = write!(
            m,
            "a header of format {} version {}: this rodshape reads {FORMAT} version {VERSION}",
            v["format"], v["version"]
        );
        return Err(m);
    }
    Ok(Item::Header {
        rod: v["rod"].as_str().map(str::to_owned),
        budget_ns: v["budget_ns"].as_f64(),
        gravity: super::header_gravity(v),
    })
}

/// A raw sample's line.
fn wrench_record(v: &Value) -> Result<RecordedWrench, String> {
    Ok(RecordedWrench {
        seq: v["seq"].as_u64().ok_or_else(|| "a wrench without `seq`".to_owned())?,
        host_time: v["host_time"].as_f64().unwrap_or(f64::NAN),
        sensor_time: v["sensor_time"].as_u64().map(|t| t as u32),
        // A non-finite value was recorded as null: the daemon rejected that sample too.
        wrench: numbers::<6>(v, "wrench", true)?,
        status: v["status"].as_u64().unwrap_or(0) as u16,
        shed: v["shed"].as_bool().unwrap_or(false),
    })
}

/// A published shape's line (its keys checked in the order the errors are said: the
/// positions, the wrench, the internal loads, then seq, scheme and segments).
fn shape_record(v: &Value) -> Result<RecordedShape, String> {
    let positions = shape_positions(v)?;
    let tip = &v["tip"];
    let tip_position = three_numbers(&tip["position"]);
    let tip_orientation = tip["rotation"]
        .as_array()
        .map(|rows| {
            rows.iter()
                .flat_map(|r| r.as_array().cloned().unwrap_or_default())
                .map(|x| x.as_f64().unwrap_or(f64::NAN))
                .collect()
        })
        .unwrap_or_default();
    let flags = v["flags"]
        .as_array()
        .map(|a| a.iter().filter_map(|f| f.as_str().map(str::to_owned)).collect())
        .unwrap_or_default();
    let wrench = if v["wrench"].is_null() {
        None
    } else {
        Some(numbers::<6>(v, "wrench", true)?)
    };
    let gravity = three_numbers(&v["gravity"]);
    let internal = match v["internal"].as_array() {
        None => Vec::new(),
        Some(points) => points
            .iter()
            .map(|p| {
                super::internal_point(p, |x, i| x[i].as_f64())
                    .ok_or_else(|| format!("an internal load {p} is not what the format says"))
            })
            .collect::<Result<_, _>>()?,
    };
    let internal_actuated = super::internal_actuated(v["internal"].as_array().map_or(&[], |a| &a[..]))?;
    Ok(RecordedShape {
        internal_actuated,
        dynamic_error: v["dynamic_error"].as_f64(),
        dynamic_correction: v["dynamic_correction"].as_f64(),
        velocities: super::velocities(&v["velocities"], |x, i| x[i].as_f64())?,
        actuation: super::actuation(&v["actuation"])?,
        error_estimate: super::error_estimate(v.get("error_estimate"))?,
        internal,
        gravity,
        tip_position,
        tip_orientation,
        flags,
        wrench,
        seq: v["seq"].as_u64().ok_or_else(|| "a shape without `seq`".to_owned())?,
        scheme: v["scheme"]
            .as_str()
            .ok_or_else(|| "a shape without `scheme`".to_owned())?
            .to_owned(),
        segments: v["segments"]
            .as_u64()
            .ok_or_else(|| "a shape without `segments`".to_owned())? as usize,
        positions,
    })
}

/// A shape's `positions`, each `[x, y, z]` (a coordinate not a number, null as recorded: NaN).
fn shape_positions(v: &Value) -> Result<Vec<[f64; 3]>, String> {
    v["positions"]
        .as_array()
        .ok_or_else(|| "a shape without `positions`".to_owned())?
        .iter()
        .map(|p| match p.as_array().map(Vec::as_slice) {
            Some([x, y, z]) => Ok([
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
                z.as_f64().unwrap_or(f64::NAN),
            ]),
            _ => Err(format!("a position {p} is not [x, y, z]")),
        })
        .collect()
}

/// An array of three numbers (one not a number: NaN); `None` when `v` is not an array of three.
fn three_numbers(v: &Value) -> Option<[f64; 3]> {
    v.as_array()
        .filter(|a| a.len() == 3)
        .map(|a| std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN)))
}
