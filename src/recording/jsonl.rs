//! JSON-lines recordings: the writer and the reader.
//!
//! ```text
//! {"type":"header","format":"rodshape-recording","version":1,"rod":"...TOML...","budget_ns":625000.0,"start_unix":1765000000.0}
//! {"type":"wrench","seq":0,"host_time":1765000000.001,"read_time":1765000000.0012,"sensor_time":1250,"wrench":[fx,fy,fz,mx,my,mz],"status":0}
//! {"type":"shape","seq":0,"host_time":...,"sensor_time":1250,"wrench":[...],"scheme":"rk4","segments":16,...}
//! ```
//!
//! Times are Unix seconds (`host_time` the host's estimate of when the sensor took the
//! sample, `read_time` when the read delivering it returned), `sensor_time` the
//! sensor's own clock in µs (wrapping at 2³², `null` when it has none). A shape line
//! is a published JSON line (`output::estimate_json`) with its type first.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::Path;

use serde_json::Value;

use super::{RecordedShape, RecordedWrench, Recording, RecordingError};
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
}

impl JsonlWriter {
    /// Writes the header line to `file`, the file at `path`.
    pub fn new(file: std::fs::File, path: &Path, header: &super::Header<'_>) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let mut w = Self {
            out: BufWriter::with_capacity(256 * 1024, file),
            path: shown,
            line: String::with_capacity(64 * 1024),
        };
        w.line = header.json().to_string();
        w.write_line()?;
        // On disk at once: a recording killed in its first second still has its header.
        w.flush()?;
        Ok(w)
    }

    fn write_line(&mut self) -> Result<(), RecordingError> {
        self.out
            .write_all(self.line.as_bytes())
            .and_then(|()| self.out.write_all(b"\n"))
            .map_err(|e| RecordingError::Io {
                path: self.path.clone(),
                message: format!("cannot write: {e}"),
            })
    }

    /// One raw sample.
    pub fn wrench(&mut self, s: &WrenchSample, clock: &Clock) -> Result<(), RecordingError> {
        wrench_json(&mut self.line, s, clock);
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
    let mut out = Recording::default();
    let mut offset = 0usize;
    for (i, line) in text.split_inclusive('\n').enumerate() {
        let n = i + 1;
        let start = offset;
        offset += line.len();
        let complete = line.ends_with('\n');
        let line = line.trim_end_matches(['\n', '\r']);
        if line.trim().is_empty() {
            continue;
        }
        let bad = |message: String| RecordingError::BadLine {
            path: path.to_owned(),
            line: n,
            message,
        };
        let v: Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(_) if !complete => {
                out.truncated = Some(super::Truncation {
                    bytes: (text.len() - start) as u64,
                    after_host_time: out.wrenches.last().map(|w| w.host_time),
                });
                break;
            }
            Err(e) => return Err(bad(format!("not JSON ({e})"))),
        };
        match v["type"].as_str() {
            Some("header") => {
                let version = v["version"].as_u64();
                if v["format"].as_str() != Some(FORMAT) || version != Some(VERSION) {
                    let mut m = String::new();
                    let _ = write!(
                        m,
                        "a header of format {} version {}: this rodshape reads {FORMAT} version {VERSION}",
                        v["format"], v["version"]
                    );
                    return Err(bad(m));
                }
                out.rod = v["rod"].as_str().map(str::to_owned);
                out.budget_ns = v["budget_ns"].as_f64();
                out.gravity = super::header_gravity(&v);
            }
            Some("wrench") => out.wrenches.push(RecordedWrench {
                seq: v["seq"].as_u64().ok_or_else(|| bad("a wrench without `seq`".into()))?,
                host_time: v["host_time"].as_f64().unwrap_or(f64::NAN),
                sensor_time: v["sensor_time"].as_u64().map(|t| t as u32),
                // A non-finite value was recorded as null: the daemon rejected that sample too.
                wrench: numbers::<6>(&v, "wrench", true).map_err(bad)?,
                status: v["status"].as_u64().unwrap_or(0) as u16,
            }),
            Some("shape") => {
                let positions = v["positions"]
                    .as_array()
                    .ok_or_else(|| bad("a shape without `positions`".into()))?
                    .iter()
                    .map(|p| match p.as_array().map(Vec::as_slice) {
                        Some([x, y, z]) => Ok([
                            x.as_f64().unwrap_or(f64::NAN),
                            y.as_f64().unwrap_or(f64::NAN),
                            z.as_f64().unwrap_or(f64::NAN),
                        ]),
                        _ => Err(bad(format!("a position {p} is not [x, y, z]"))),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                let tip = &v["tip"];
                let tip_position = tip["position"]
                    .as_array()
                    .filter(|a| a.len() == 3)
                    .map(|a| std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN)));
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
                    Some(numbers::<6>(&v, "wrench", true).map_err(bad)?)
                };
                let gravity = v["gravity"]
                    .as_array()
                    .filter(|a| a.len() == 3)
                    .map(|a| std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN)));
                let internal = match v["internal"].as_array() {
                    None => Vec::new(),
                    Some(points) => points
                        .iter()
                        .map(|p| {
                            super::internal_point(p, |x, i| x[i].as_f64())
                                .ok_or_else(|| bad(format!("an internal load {p} is not what the format says")))
                        })
                        .collect::<Result<_, _>>()?,
                };
                out.shapes.push(RecordedShape {
                    internal,
                    gravity,
                    tip_position,
                    tip_orientation,
                    flags,
                    wrench,
                    seq: v["seq"].as_u64().ok_or_else(|| bad("a shape without `seq`".into()))?,
                    scheme: v["scheme"]
                        .as_str()
                        .ok_or_else(|| bad("a shape without `scheme`".into()))?
                        .to_owned(),
                    segments: v["segments"]
                        .as_u64()
                        .ok_or_else(|| bad("a shape without `segments`".into()))?
                        as usize,
                    positions,
                });
            }
            other => return Err(bad(format!("unknown record type {other:?}"))),
        }
    }
    Ok(out)
}
