//! Recordings as MCAP (`rodshape run --record FILE.mcap`), for Foxglove and for
//! `rodshape replay` and `rodshape calibrate`. Chunks are zstd-compressed (readers
//! decompress them; `mcap` and Foxglove do). The per-sample messages are binary: ROS 2's
//! CDR for rodshape's own ([`super::cdr`]), protobuf for Foxglove's schemas
//! ([`crate::foxglove_msgs`]); the header, once, is JSON:
//!
//! | topic | schema (encoding) | what |
//! |---|---|---|
//! | `/rodshape/header` | `rodshape.RecordingHeader` (JSON) | once: the rod (TOML), the budget, the start time; then, when the daemon starts, `"type": "start"`: the sample period, `--dynamics`, `max_dynamic_error` |
//! | `/wrench` | `rodshape/msg/WrenchSample` (CDR) | every raw sample: `std_msgs/Header`, seq, host time, sensor time, status, `geometry_msgs/Wrench`, whether the daemon shed it |
//! | `/shape` | `rodshape/msg/Shape` (CDR) | every recorded estimate: positions (base frame), scheme, segments, compute time, flags, and what the run published with it |
//! | `/shape/scene` | `foxglove.SceneUpdate` (protobuf) | at most [`SCENE_HZ`] a second: the centreline as a line strip, base and tip axes, the base wrench as arrows, the true tip as a sphere, for the 3-D panel |
//! | `/shape/tip` | `foxglove.PoseInFrame` (protobuf) | with each scene: the tip pose |
//! | `/tf` | `foxglove.FrameTransforms` (protobuf) | once at the start: the base frame in the sensor's frame (the calibration's mounting), when the recorder was given it |
//!
//! Numbers are written as their bits: a replay of the `/wrench` stream reproduces `/shape`
//! bit for bit. The reader also reads the JSON encoding of `/wrench` and `/shape` that
//! rodshape wrote before 2026-12-24.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use foxglove::Encode;
use foxglove::messages::{FrameTransforms, PoseInFrame, SceneUpdate};
use glam::{DMat3, DQuat, DVec3};
use mcap::records::MessageHeader;
use serde_json::Value;

use super::mcap_reader::{Damage, McapReader, Source, Topic};
use super::{Item, RecordedShape, RecordedWrench, Recording, cdr, chain};
use crate::output::{Clock, ShapeRecord};
use crate::sensor::WrenchSample;

/// The frame every shape is in.
pub const FRAME_ID: &str = crate::foxglove_msgs::BASE_FRAME;

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McapRecordError {
    /// The file could not be created, written or read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The system's or the MCAP library's message.
        message: String,
    },
    /// A message is not what its topic's schema says.
    #[error("{topic} message {index}: {message}")]
    BadMessage {
        /// The topic.
        topic: String,
        /// Its position among the file's header, raw sample and shape messages (0-based).
        index: usize,
        /// What was wrong.
        message: String,
    },
}

/// The scene and tip pose of the 3-D panel are recorded at most this many times a second
/// (a display shows no more; `/shape` has every recorded estimate): at 7 kHz they were
/// most of a recording's cost.
pub const SCENE_HZ: f64 = 100.0;

/// Topic names.
pub mod topics {
    /// The recording's header (one message).
    pub const HEADER: &str = "/rodshape/header";
    /// Raw wrench samples.
    pub const WRENCH: &str = "/wrench";
    /// Published estimates.
    pub const SHAPE: &str = "/shape";
    /// The centreline for Foxglove's 3-D panel.
    pub const SCENE: &str = "/shape/scene";
    /// The tip pose.
    pub const TIP: &str = "/shape/tip";
    /// The base frame in the sensor's frame.
    pub const TF: &str = "/tf";
}

fn schema_header() -> String {
    r#"{"title":"rodshape.RecordingHeader","type":"object","properties":{"format":{"type":"string"},"version":{"type":"integer"},"rod":{"type":"string","description":"rod file (TOML)"},"budget_ns":{"type":"number"},"start_unix":{"type":"number"}}}"#.to_owned()
}

/// The tip orientation as MCAP writes it (a unit quaternion from the rotation).
pub fn quaternion(m: DMat3) -> [f64; 4] {
    let q = DQuat::from_mat3(&m).normalize();
    [q.x, q.y, q.z, q.w]
}

fn nanos(unix: f64) -> u64 {
    (unix.max(0.0) * 1e9) as u64
}

struct Channels {
    header: u16,
    wrench: u16,
    shape: u16,
    scene: u16,
    tip: u16,
    tf: u16,
}

/// How a recording is compressed: zstd at [`Compression::level`] in chunks of
/// [`Compression::chunk_bytes`] before compression (docs/daemon.md, "Recording", says how
/// they were chosen).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Compression {
    /// zstd's level (1 fastest).
    pub level: u32,
    /// A chunk's size before compression, bytes (the recorder also ends one every second).
    pub chunk_bytes: u64,
}

impl Compression {
    /// What the recorder uses.
    pub const DEFAULT: Self = Self {
        level: 1,
        chunk_bytes: 1 << 20,
    };
}

/// Each topic with its schema and message encoding, in the order of [`Channels`].
fn channel_schemas() -> [(&'static str, foxglove::Schema, &'static str); 6] {
    fn protobuf<T: Encode>() -> foxglove::Schema {
        T::get_schema().expect("the foxglove crate's schemas carry their descriptors")
    }
    let ros2msg = |name: &str, text: String| foxglove::Schema::new(name, "ros2msg", text.into_bytes());
    [
        (
            topics::HEADER,
            foxglove::Schema::new("rodshape.RecordingHeader", "jsonschema", schema_header().into_bytes()),
            "json",
        ),
        (
            topics::WRENCH,
            ros2msg(cdr::WRENCH_SAMPLE, cdr::wrench_sample_msg()),
            "cdr",
        ),
        (topics::SHAPE, ros2msg(cdr::SHAPE, cdr::shape_msg()), "cdr"),
        (topics::SCENE, protobuf::<SceneUpdate>(), "protobuf"),
        (topics::TIP, protobuf::<PoseInFrame>(), "protobuf"),
        (topics::TF, protobuf::<FrameTransforms>(), "protobuf"),
    ]
}

/// Writes a recording as MCAP.
pub struct McapRecorder {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    channels: Channels,
    path: String,
    sequence: u32,
    buf: Vec<u8>,
    too_long: u64,
    rod_length: Option<f64>,
    wrench_msg: cdr::WrenchSampleMsg,
    shape_msg: cdr::ShapeMsg,
    /// The time of the last scene written, Unix s.
    last_scene: Option<f64>,
}

impl McapRecorder {
    /// Creates `path` (replacing a file there) and writes the header: the rod (TOML),
    /// the budget, the start time.
    pub fn create(path: &Path, rod_toml: &str, budget_ns: f64, start_unix: f64) -> Result<Self, McapRecordError> {
        let file = std::fs::File::create(path).map_err(|e| McapRecordError::Io {
            path: path.display().to_string(),
            message: chain(&e),
        })?;
        let header = super::Header {
            rod_toml,
            budget_ns,
            start_unix,
            gravity: None,
        };
        Self::new(file, path, &header, Compression::DEFAULT)
    }

    /// Writes the header to `file`, the file at `path`, and compresses with `compression`.
    pub fn new(
        file: std::fs::File,
        path: &Path,
        header: &super::Header<'_>,
        compression: Compression,
    ) -> Result<Self, McapRecordError> {
        let start_unix = header.start_unix;
        let shown = path.display().to_string();
        let err = |e: &dyn std::error::Error| McapRecordError::Io {
            path: shown.clone(),
            message: chain(e),
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(compression.level)
            .chunk_size(Some(compression.chunk_bytes))
            .profile("")
            .library(concat!("rodshape ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| err(&e))?;
        let none = BTreeMap::new();
        let mut ids = [0u16; 6];
        for (id, (topic, schema, message_encoding)) in ids.iter_mut().zip(channel_schemas()) {
            let schema = writer
                .add_schema(&schema.name, &schema.encoding, &schema.data)
                .map_err(|e| err(&e))?;
            *id = writer
                .add_channel(schema, topic, message_encoding, &none)
                .map_err(|e| err(&e))?;
        }
        let [header_id, wrench, shape, scene, tip, tf] = ids;
        let channels = Channels {
            header: header_id,
            wrench,
            shape,
            scene,
            tip,
            tf,
        };
        let mut rec = Self {
            writer: Some(writer),
            channels,
            path: shown,
            sequence: 0,
            buf: Vec::with_capacity(16 * 1024),
            too_long: 0,
            rod_length: crate::rod::Rod::from_toml_str(header.rod_toml).ok().map(|r| r.length),
            wrench_msg: cdr::WrenchSampleMsg::default(),
            shape_msg: cdr::ShapeMsg::default(),
            last_scene: None,
        };
        let mut json = header.json();
        if let Some(o) = json.as_object_mut() {
            o.remove("type");
        }
        rec.buf.clear();
        serde_json::to_writer(&mut rec.buf, &json).map_err(|e| rec.encoding_failed("the header", e))?;
        rec.write(rec.channels.header, start_unix)?;
        // On disk at once: a recording killed in its first second still has its header.
        rec.flush()?;
        Ok(rec)
    }

    /// Writes `self.buf` as one message on `channel` at `unix`.
    fn write(&mut self, channel: u16, unix: f64) -> Result<(), McapRecordError> {
        if self.buf.len() as u64 > super::MAX_LINE_BYTES {
            self.too_long += 1;
            return Ok(());
        }
        self.sequence = self.sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: nanos(unix),
            publish_time: nanos(unix),
        };
        let Some(writer) = &mut self.writer else {
            return Ok(());
        };
        writer
            .write_to_known_channel(&header, &self.buf)
            .map_err(|e| McapRecordError::Io {
                path: self.path.clone(),
                message: chain(&e),
            })
    }

    fn encoding_failed(&self, what: &str, message: impl std::fmt::Display) -> McapRecordError {
        McapRecordError::Io {
            path: self.path.clone(),
            message: format!("cannot encode {what}: {message}"),
        }
    }

    /// Writes a Foxglove message (protobuf) on `channel` at `unix`.
    fn write_protobuf<T: Encode>(&mut self, channel: u16, unix: f64, msg: &T) -> Result<(), McapRecordError> {
        self.buf.clear();
        msg.encode(&mut self.buf)
            .map_err(|e| self.encoding_failed("a Foxglove message", e))?;
        self.write(channel, unix)
    }

    /// The run's start record, on the header's topic at `unix`.
    pub fn start(&mut self, run: &super::RunStart, unix: f64) -> Result<(), McapRecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &super::start_json(run))
            .map_err(|e| self.encoding_failed("the start record", e))?;
        self.write(self.channels.header, unix)
    }

    /// One raw sample (`shed`: the daemon shed it).
    pub fn wrench(&mut self, s: &WrenchSample, shed: bool, clock: &Clock) -> Result<(), McapRecordError> {
        let unix = clock.unix(s.host_time);
        self.wrench_msg.fill(s, shed, unix);
        cdr::encode(&self.wrench_msg, &mut self.buf).map_err(|e| self.encoding_failed("a raw sample", e))?;
        self.write(self.channels.wrench, unix)
    }

    /// The frame `child` (the base) in `parent` at `unix`, on `/tf`:
    /// `v_parent = rotation v_child + translation`.
    pub fn frame_transform(
        &mut self,
        parent: &str,
        child: &str,
        base_in_parent: (DMat3, DVec3),
        unix: f64,
    ) -> Result<(), McapRecordError> {
        let msg = crate::foxglove_msgs::frame_transforms(parent, child, base_in_parent, unix);
        self.write_protobuf(self.channels.tf, unix, &msg)
    }

    /// One published estimate: the shape, and at most [`SCENE_HZ`] a second the scene and
    /// the tip pose.
    pub fn shape(&mut self, e: &ShapeRecord, unix: f64) -> Result<(), McapRecordError> {
        self.shape_msg.fill(e, unix);
        cdr::encode(&self.shape_msg, &mut self.buf).map_err(|e| self.encoding_failed("a shape", e))?;
        self.write(self.channels.shape, unix)?;
        if self.last_scene.is_some_and(|t| (unix - t).abs() < 1.0 / SCENE_HZ) {
            return Ok(());
        }
        self.last_scene = Some(unix);
        // The scene sized for the rod (its header's), or for the estimate's own length.
        let length = self.rod_length.unwrap_or_else(|| {
            e.positions
                .windows(2)
                .map(|w| w[0].distance(w[1]))
                .sum::<f64>()
                .max(1e-3)
        });
        self.write_protobuf(self.channels.scene, unix, &crate::foxglove_msgs::scene(e, unix, length))?;
        self.write_protobuf(self.channels.tip, unix, &crate::foxglove_msgs::tip_pose(e, unix))
    }

    /// Messages longer than a reader takes ([`super::MAX_LINE_BYTES`]), not written.
    pub fn too_long(&self) -> u64 {
        self.too_long
    }

    /// Ends the current chunk and flushes it to the file.
    pub fn flush(&mut self) -> Result<(), McapRecordError> {
        if let Some(w) = &mut self.writer {
            w.flush().map_err(|e| McapRecordError::Io {
                path: self.path.clone(),
                message: chain(&e),
            })?;
        }
        Ok(())
    }

    /// Writes the summary and closes the file.
    pub fn finish(&mut self) -> Result<(), McapRecordError> {
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| McapRecordError::Io {
                path: self.path.clone(),
                message: chain(&e),
            })?;
        }
        Ok(())
    }
}

fn number(v: &Value, what: &str) -> Result<f64, String> {
    v.as_f64().ok_or_else(|| format!("`{what}` is {v}, not a number"))
}

fn point(v: &Value) -> Result<[f64; 3], String> {
    Ok([number(&v["x"], "x")?, number(&v["y"], "y")?, number(&v["z"], "z")?])
}

/// A wrench component: a non-finite value was written as null (JSON has no NaN) and reads back NaN.
fn component(v: &Value, what: &str) -> Result<f64, String> {
    if v.is_null() { Ok(f64::NAN) } else { number(v, what) }
}

fn parse_wrench(v: &Value) -> Result<RecordedWrench, String> {
    let xyz = |p: &Value| -> Result<[f64; 3], String> {
        Ok([
            component(&p["x"], "x")?,
            component(&p["y"], "y")?,
            component(&p["z"], "z")?,
        ])
    };
    let (f, t) = (xyz(&v["wrench"]["force"])?, xyz(&v["wrench"]["torque"])?);
    Ok(RecordedWrench {
        seq: v["seq"].as_u64().ok_or("no `seq`")?,
        host_time: v["host_time"].as_f64().unwrap_or(f64::NAN),
        sensor_time: v["sensor_time"].as_u64().map(|t| t as u32),
        wrench: [f[0], f[1], f[2], t[0], t[1], t[2]],
        status: v["status"].as_u64().unwrap_or(0) as u16,
        shed: v["shed"].as_bool().unwrap_or(false),
    })
}

fn parse_shape(v: &Value) -> Result<RecordedShape, String> {
    let o = &v["tip"]["orientation"];
    Ok(RecordedShape {
        tip_position: point(&v["tip"]["position"]).ok(),
        tip_orientation: if o.is_object() {
            vec![
                number(&o["x"], "x")?,
                number(&o["y"], "y")?,
                number(&o["z"], "z")?,
                number(&o["w"], "w")?,
            ]
        } else {
            Vec::new()
        },
        flags: v["flags"]
            .as_array()
            .map(|a| a.iter().filter_map(|f| f.as_str().map(str::to_owned)).collect())
            .unwrap_or_default(),
        wrench: v["wrench"]
            .as_array()
            .filter(|a| a.len() == 6)
            .map(|a| std::array::from_fn(|i| a[i].as_f64().unwrap_or(f64::NAN))),
        gravity: point(&v["gravity"]).ok(),
        error_estimate: super::error_estimate(v.get("error_estimate"))?,
        dynamic_error: v["dynamic_error"].as_f64(),
        dynamic_correction: v["dynamic_correction"].as_f64(),
        velocities: super::velocities(&v["velocities"], |x, i| x[["x", "y", "z"][i]].as_f64())?,
        actuation: super::actuation(&v["actuation"])?,
        internal: match v["internal"].as_array() {
            None => Vec::new(),
            Some(points) => points
                .iter()
                .map(|p| {
                    super::internal_point(p, |x, i| x[["x", "y", "z"][i]].as_f64())
                        .ok_or_else(|| format!("an internal load {p} is not what the format says"))
                })
                .collect::<Result<_, _>>()?,
        },
        // An older JSON-encoded shape (as the CDR message): no backbone or tendons' forces.
        internal_actuated: Vec::new(),
        seq: v["seq"].as_u64().ok_or("no `seq`")?,
        scheme: v["scheme"].as_str().ok_or("no `scheme`")?.to_owned(),
        segments: v["segments"].as_u64().ok_or("no `segments`")? as usize,
        positions: v["positions"]
            .as_array()
            .ok_or("no `positions`")?
            .iter()
            .map(point)
            .collect::<Result<_, _>>()?,
    })
}

fn recorded_wrench(m: cdr::WrenchSampleMsg) -> RecordedWrench {
    let (f, t) = (m.wrench.force, m.wrench.torque);
    RecordedWrench {
        seq: m.seq,
        host_time: m.host_time,
        sensor_time: m.sensor_time.first().copied(),
        wrench: [f.x, f.y, f.z, t.x, t.y, t.z],
        status: m.status,
        shed: m.shed,
    }
}

fn recorded_shape(m: cdr::ShapeMsg) -> RecordedShape {
    let xyz = |p: &crate::msg::Point| [p.x, p.y, p.z];
    let o = m.tip.orientation;
    RecordedShape {
        seq: m.seq,
        scheme: m.scheme,
        segments: m.segments as usize,
        tip_position: Some(xyz(&m.tip.position)),
        tip_orientation: vec![o.x, o.y, o.z, o.w],
        positions: m.positions.iter().map(xyz).collect(),
        flags: m.flags.into_iter().map(|f| f.into_owned()).collect(),
        wrench: Some(m.wrench),
        gravity: m.gravity.first().map(|g| [g.x, g.y, g.z]),
        actuation: m.actuation,
        // Infinite: no bound (JSON's null).
        error_estimate: m.error_estimate.first().map(|e| Some(*e).filter(|e| e.is_finite())),
        internal: m.internal.iter().map(|l| super::internal_numbers(&l.load())).collect(),
        // The message does not carry the backbone's share or the tendons' forces.
        internal_actuated: Vec::new(),
        dynamic_error: m.dynamic_error.first().copied(),
        dynamic_correction: m.dynamic_correction.first().copied(),
        velocities: m.velocities.iter().map(|v| [v.x, v.y, v.z]).collect(),
    }
}

/// A recording's messages as [`Item`]s, in file order (other topics are skipped), read
/// by [`McapReader`]: bounded, salvaging what a damaged file holds.
pub(crate) struct McapItems<S> {
    reader: McapReader<S>,
    index: usize,
}

impl<S: Source> McapItems<S> {
    /// Starts reading `src`, the file at `path`.
    pub(crate) fn new(src: S, path: &str) -> Result<Self, McapRecordError> {
        Ok(Self {
            reader: McapReader::new(src, path)?,
            index: 0,
        })
    }

    /// The next header, raw sample or shape; `None` at the end.
    pub(crate) fn next_item(&mut self) -> Result<Option<Item>, McapRecordError> {
        let Some(m) = self.reader.next_message()? else {
            return Ok(None);
        };
        let index = self.index;
        self.index += 1;
        let topic = match m.topic {
            Topic::Header => topics::HEADER,
            Topic::Wrench => topics::WRENCH,
            _ => topics::SHAPE,
        };
        let bad = |message: String| McapRecordError::BadMessage {
            topic: topic.to_owned(),
            index,
            message,
        };
        if m.data.len() as u64 > super::MAX_LINE_BYTES {
            return Err(bad(format!(
                "{} bytes, more than the limit of {} bytes for one record: not read",
                m.data.len(),
                super::MAX_LINE_BYTES
            )));
        }
        if m.encoding == "cdr" && matches!(m.topic, Topic::Wrench | Topic::Shape) {
            return Ok(Some(if m.topic == Topic::Wrench {
                Item::Wrench(recorded_wrench(cdr::decode_grown(m.data).map_err(bad)?))
            } else {
                Item::Shape(Box::new(recorded_shape(cdr::decode_shape(m.data).map_err(bad)?)))
            }));
        }
        if m.encoding != "json" {
            return Err(bad(format!(
                "message encoding {:?}: this rodshape reads cdr and json",
                m.encoding
            )));
        }
        let v: Value = serde_json::from_slice(m.data).map_err(|e| bad(format!("not JSON: {e}")))?;
        Ok(Some(match m.topic {
            Topic::Header if v["type"] == "start" => Item::Start(super::parse_start(&v).map_err(bad)?),
            Topic::Header => {
                let version = v["version"].as_u64();
                if v["format"].as_str() != Some("rodshape-recording") || version != Some(1) {
                    return Err(bad(format!(
                        "a header of format {} version {}: this rodshape reads rodshape-recording version 1",
                        v["format"], v["version"]
                    )));
                }
                Item::Header {
                    rod: v["rod"].as_str().map(str::to_owned),
                    budget_ns: v["budget_ns"].as_f64(),
                    gravity: super::header_gravity(&v),
                }
            }
            Topic::Wrench => Item::Wrench(parse_wrench(&v).map_err(bad)?),
            _ => Item::Shape(Box::new(parse_shape(&v).map_err(bad)?)),
        }))
    }

    /// Bytes of the incomplete record a cut file ends in (known at its end).
    pub(crate) fn truncated(&self) -> Option<u64> {
        self.reader.truncated()
    }

    /// What was found damaged and skipped.
    pub(crate) fn damage(&self) -> &Damage {
        self.reader.damage()
    }
}

/// Reads a recording written by [`McapRecorder`] (other topics are ignored), within the
/// limits of [`super::mcap_reader`]. Chunk CRCs are verified: a damaged chunk is skipped
/// and reported in [`Recording::damage`], every other one used. A file cut anywhere (a
/// crash, a kill, a full disk) reads: whatever its whole chunks hold is used and the cut
/// is reported in [`Recording::truncated`].
pub fn read_recording(bytes: &[u8], path: &str) -> Result<Recording, McapRecordError> {
    let mut items = McapItems::new(bytes, path)?;
    let mut out = Recording::default();
    while let Some(item) = items.next_item()? {
        out.take(item);
    }
    out.truncated = items.truncated().map(|bytes| super::Truncation {
        bytes,
        after_host_time: out.wrenches.last().map(|w| w.host_time),
    });
    out.damage = Some(items.damage().clone()).filter(Damage::any);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BaseWrench;
    use crate::scheme::Scheme;
    use crate::sensor::SensorStatus;
    use std::time::{Duration, Instant};

    #[test]
    fn samples_and_shapes_read_back_the_same() {
        let dir = std::env::temp_dir().join(format!("rodshape-mcap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("roundtrip.mcap");
        let clock = Clock::new();
        let t0 = Instant::now();
        let mut rec = McapRecorder::create(&path, "length = 1.0\n", 5e5, clock.unix(t0)).unwrap();
        let start = super::super::RunStart {
            sample_period: 1.25e-3,
            dynamics: true,
            max_dynamic_error: Some(0.01),
        };
        rec.start(&start, clock.unix(t0)).unwrap();
        let mut expected = Recording {
            rod: Some("length = 1.0\n".into()),
            budget_ns: Some(5e5),
            start: Some(start),
            ..Default::default()
        };
        for i in 0..50u64 {
            let s = WrenchSample {
                sensor_time_us: (i % 2 == 0).then_some(i as u32 * 1250),
                status: SensorStatus((i % 3) as u16),
                sequence: i,
                ..WrenchSample::at(
                    t0 + Duration::from_micros(1250 * i),
                    BaseWrench::from_array([0.1 * i as f64, 1.0 / 3.0, -2.5e-7, 1e-300, 0.0, -0.0]),
                )
            };
            rec.wrench(&s, i % 7 == 3, &clock).unwrap();
            expected.wrenches.push(RecordedWrench {
                seq: i,
                host_time: clock.unix(s.host_time),
                sensor_time: s.sensor_time_us,
                wrench: s.wrench.to_array(),
                status: s.status.0,
                shed: i % 7 == 3,
            });
            if i % 5 == 0 {
                let mut e = ShapeRecord::with_capacity(2);
                e.sample = s;
                e.scheme = Scheme::ChainMid;
                e.segments = 2;
                e.positions.extend([
                    DVec3::ZERO,
                    DVec3::new(0.5, 0.1 / 3.0, 1e-17),
                    DVec3::new(0.9, 0.3, -0.2),
                ]);
                e.tip_rotation = DMat3::from_rotation_z(0.4);
                e.true_tip = Some(DVec3::new(0.9, 0.3, -0.2));
                if i % 10 == 0 {
                    e.dynamic_error = Some(0.25 / 3.0);
                    e.dynamic_correction = Some(1e-3 * i as f64);
                    e.velocities.clear();
                    e.velocities
                        .extend([DVec3::ZERO, DVec3::new(0.0, 0.1, -1.0 / 3.0), DVec3::Z]);
                } else {
                    (e.dynamic_error, e.dynamic_correction) = (None, None);
                    e.velocities.clear();
                }
                rec.shape(&e, clock.unix(s.host_time)).unwrap();
                expected.shapes.push(RecordedShape {
                    seq: i,
                    scheme: "chain-mid".into(),
                    segments: 2,
                    positions: e.positions.iter().map(|p| p.to_array()).collect(),
                    tip_position: Some([0.9, 0.3, -0.2]),
                    tip_orientation: quaternion(e.tip_rotation).to_vec(),
                    flags: Vec::new(),
                    wrench: Some(s.wrench.to_array()),
                    gravity: None,
                    actuation: Vec::new(),
                    internal: Vec::new(),
                    internal_actuated: Vec::new(),
                    error_estimate: None,
                    dynamic_error: e.dynamic_error,
                    dynamic_correction: e.dynamic_correction,
                    velocities: e.velocities.iter().map(|v| v.to_array()).collect(),
                });
            }
        }
        rec.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let back = read_recording(&bytes, "roundtrip.mcap").unwrap();
        assert_eq!(back, expected);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_non_finite_wrench_reads_back_to_the_bit() {
        let dir = std::env::temp_dir().join(format!("rodshape-mcap-nan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("nan.mcap");
        let clock = Clock::new();
        let mut rec = McapRecorder::create(&path, "", 5e5, clock.unix(Instant::now())).unwrap();
        let s = WrenchSample {
            sequence: 3,
            ..WrenchSample::at(
                Instant::now(),
                BaseWrench::from_array([f64::NAN, 1.0, f64::INFINITY, 0.0, 0.0, 0.0]),
            )
        };
        rec.wrench(&s, false, &clock).unwrap();
        rec.finish().unwrap();
        let back = read_recording(&std::fs::read(&path).unwrap(), "nan.mcap").unwrap();
        let w = back.wrenches[0].wrench;
        assert!(w[0].is_nan(), "{w:?}");
        assert_eq!((w[1], w[2]), (1.0, f64::INFINITY));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
