//! Recordings as MCAP (`rodshape run --record FILE.mcap`), for Foxglove and for
//! `rodshape replay` and `rodshape calibrate`. Chunks are zstd-compressed (readers
//! decompress them; `mcap` and Foxglove do). Every message is JSON with a JSON-schema:
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/rodshape/header` | `rodshape.RecordingHeader` | once: the rod (TOML), the budget, the start time |
//! | `/wrench` | `rodshape.WrenchStamped` | every raw sample, laid out as geometry_msgs/msg/WrenchStamped (`header.stamp.sec`/`nanosec`, `header.frame_id`, `wrench.force`, `wrench.torque`), with seq, host time, sensor time, status |
//! | `/shape` | `rodshape.Shape` | every published estimate: positions (base frame), scheme, segments, compute time, flags |
//! | `/shape/scene` | `foxglove.SceneUpdate` | the centreline as a line strip, the base wrench as arrows, the true tip as a sphere, for the 3-D panel |
//! | `/shape/tip` | `foxglove.PoseInFrame` | the tip pose |
//! | `/tf` | `foxglove.FrameTransforms` | once at the start: the base frame in the sensor's frame (the calibration's mounting), when the recorder was given it |
//!
//! Numbers are written so that they parse back to the same f64: a replay of the
//! `/wrench` stream reproduces `/shape` bit for bit.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use glam::{DMat3, DQuat, DVec3};
use mcap::records::MessageHeader;
use serde_json::{Value, json};

use super::mcap_reader::{Damage, McapReader, Source, Topic};
use super::{Item, RecordedShape, RecordedWrench, Recording, chain};
use crate::output::{Clock, ShapeRecord, flags};
use crate::sensor::WrenchSample;

/// The frame every shape is in.
pub const FRAME_ID: &str = "base";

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

const VEC3_SCHEMA: &str =
    r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
const TIME_SCHEMA: &str = r#"{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}}"#;
const ROS_TIME_SCHEMA: &str =
    r#"{"type":"object","properties":{"sec":{"type":"integer"},"nanosec":{"type":"integer"}}}"#;
const QUAT_SCHEMA: &str = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}}}"#;

fn schema_header() -> String {
    r#"{"title":"rodshape.RecordingHeader","type":"object","properties":{"format":{"type":"string"},"version":{"type":"integer"},"rod":{"type":"string","description":"rod file (TOML)"},"budget_ns":{"type":"number"},"start_unix":{"type":"number"}}}"#.to_owned()
}

fn schema_wrench() -> String {
    format!(
        r#"{{"title":"rodshape.WrenchStamped","description":"base wrench (what the rod applies to its base, base frame, moment about p0), N and N·m; laid out as geometry_msgs/msg/WrenchStamped","type":"object","properties":{{"header":{{"type":"object","properties":{{"stamp":{ROS_TIME_SCHEMA},"frame_id":{{"type":"string"}}}}}},"seq":{{"type":"integer"}},"host_time":{{"type":"number","description":"Unix s"}},"sensor_time":{{"type":["integer","null"]}},"status":{{"type":"integer"}},"wrench":{{"type":"object","properties":{{"force":{VEC3_SCHEMA},"torque":{VEC3_SCHEMA}}}}}}}}}"#
    )
}

fn schema_shape() -> String {
    format!(
        r#"{{"title":"rodshape.Shape","description":"estimated centreline p_0..p_n, m, base frame","type":"object","properties":{{"timestamp":{TIME_SCHEMA},"frame_id":{{"type":"string"}},"seq":{{"type":"integer"}},"scheme":{{"type":"string"}},"segments":{{"type":"integer"}},"compute_ns":{{"type":"integer"}},"flags":{{"type":"array","items":{{"type":"string"}}}},"positions":{{"type":"array","items":{VEC3_SCHEMA}}},"wrench":{{"type":"array","items":{{"type":"number"}},"description":"fx, fy, fz, mx, my, mz of its sample"}},"tip":{{"type":"object","properties":{{"position":{VEC3_SCHEMA},"orientation":{QUAT_SCHEMA}}}}},"true_tip":{VEC3_SCHEMA},"gravity":{VEC3_SCHEMA},"base_pose_t":{{"type":["number","null"],"description":"the sender's time of the base orientation it was estimated under, s"}},"error_estimate":{{"type":["number","null"],"description":"its own tip error (run --error-estimate), m; null: no bound"}},"internal":{{"type":"array","description":"per point: arc length s (m), internal force (N) and moment (N·m) in the base frame, axial, bending and surface strain","items":{{"type":"object"}}}}}}}}"#
    )
}

fn schema_pose_in_frame() -> String {
    format!(
        r#"{{"title":"foxglove.PoseInFrame","type":"object","properties":{{"timestamp":{TIME_SCHEMA},"frame_id":{{"type":"string"}},"pose":{{"type":"object","properties":{{"position":{VEC3_SCHEMA},"orientation":{QUAT_SCHEMA}}}}}}}}}"#
    )
}

fn schema_frame_transforms() -> String {
    format!(
        r#"{{"title":"foxglove.FrameTransforms","type":"object","properties":{{"transforms":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME_SCHEMA},"parent_frame_id":{{"type":"string"}},"child_frame_id":{{"type":"string"}},"translation":{VEC3_SCHEMA},"rotation":{QUAT_SCHEMA}}}}}}}}}}}"#
    )
}

fn schema_scene_update() -> String {
    let color = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#;
    let pose = format!(r#"{{"type":"object","properties":{{"position":{VEC3_SCHEMA},"orientation":{QUAT_SCHEMA}}}}}"#);
    format!(
        r#"{{"title":"foxglove.SceneUpdate","type":"object","properties":{{"deletions":{{"type":"array"}},"entities":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME_SCHEMA},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME_SCHEMA},"frame_locked":{{"type":"boolean"}},"metadata":{{"type":"array"}},"arrows":{{"type":"array"}},"cubes":{{"type":"array"}},"spheres":{{"type":"array","items":{{"type":"object","properties":{{"pose":{pose},"size":{VEC3_SCHEMA},"color":{color}}}}}}},"cylinders":{{"type":"array"}},"lines":{{"type":"array","items":{{"type":"object","properties":{{"type":{{"type":"integer","description":"0 line strip"}},"pose":{pose},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{{"type":"array","items":{VEC3_SCHEMA}}},"color":{color},"colors":{{"type":"array"}},"indices":{{"type":"array"}}}}}}}},"triangles":{{"type":"array"}},"texts":{{"type":"array"}},"models":{{"type":"array"}}}}}}}}}}}}"#
    )
}

/// The names of an estimate's uncertainty sources (`output::Uncertainty::sources`).
fn source_names(bits: u8) -> Vec<&'static str> {
    use crate::output::Uncertainty;
    [(Uncertainty::WRENCH, "wrench"), (Uncertainty::STIFFNESS, "stiffness")]
        .into_iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| n)
        .collect()
}

fn stamp(unix: f64) -> Value {
    let sec = unix.floor();
    let nsec = ((unix - sec) * 1e9).round().min(999_999_999.0);
    json!({"sec": sec as i64, "nsec": nsec as u32})
}

fn xyz(v: DVec3) -> Value {
    json!({"x": v.x, "y": v.y, "z": v.z})
}

/// The tip orientation as MCAP writes it (a unit quaternion from the rotation).
pub fn quaternion(m: DMat3) -> [f64; 4] {
    let q = DQuat::from_mat3(&m).normalize();
    [q.x, q.y, q.z, q.w]
}

fn quat(m: DMat3) -> Value {
    let q = DQuat::from_mat3(&m).normalize();
    json!({"x": q.x, "y": q.y, "z": q.z, "w": q.w})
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

/// Writes a recording as MCAP.
pub struct McapRecorder {
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    channels: Channels,
    path: String,
    sequence: u32,
    buf: Vec<u8>,
    too_long: u64,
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
        Self::new(file, path, &header)
    }

    /// Writes the header to `file`, the file at `path`.
    pub fn new(file: std::fs::File, path: &Path, header: &super::Header<'_>) -> Result<Self, McapRecordError> {
        let start_unix = header.start_unix;
        let shown = path.display().to_string();
        let err = |e: &dyn std::error::Error| McapRecordError::Io {
            path: shown.clone(),
            message: chain(e),
        };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(concat!("rodshape ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| err(&e))?;
        let none = BTreeMap::new();
        let mut channel = |topic: &str, name: &str, schema: String| -> Result<u16, McapRecordError> {
            let id = writer
                .add_schema(name, "jsonschema", schema.as_bytes())
                .map_err(|e| err(&e))?;
            writer.add_channel(id, topic, "json", &none).map_err(|e| err(&e))
        };
        let channels = Channels {
            header: channel(topics::HEADER, "rodshape.RecordingHeader", schema_header())?,
            wrench: channel(topics::WRENCH, "rodshape.WrenchStamped", schema_wrench())?,
            shape: channel(topics::SHAPE, "rodshape.Shape", schema_shape())?,
            scene: channel(topics::SCENE, "foxglove.SceneUpdate", schema_scene_update())?,
            tip: channel(topics::TIP, "foxglove.PoseInFrame", schema_pose_in_frame())?,
            tf: channel(topics::TF, "foxglove.FrameTransforms", schema_frame_transforms())?,
        };
        let mut rec = Self {
            writer: Some(writer),
            channels,
            path: shown,
            sequence: 0,
            buf: Vec::with_capacity(16 * 1024),
            too_long: 0,
        };
        let mut json = header.json();
        if let Some(o) = json.as_object_mut() {
            o.remove("type");
        }
        rec.write(rec.channels.header, start_unix, &json)?;
        // On disk at once: a recording killed in its first second still has its header.
        rec.flush()?;
        Ok(rec)
    }

    fn write(&mut self, channel: u16, unix: f64, value: &Value) -> Result<(), McapRecordError> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, value).map_err(|e| McapRecordError::Io {
            path: self.path.clone(),
            message: chain(&e),
        })?;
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

    /// One raw sample.
    pub fn wrench(&mut self, s: &WrenchSample, clock: &Clock) -> Result<(), McapRecordError> {
        let unix = clock.unix(s.host_time);
        let w = s.wrench.to_array();
        let t = stamp(unix);
        let msg = json!({
            "header": {"stamp": {"sec": t["sec"], "nanosec": t["nsec"]}, "frame_id": FRAME_ID},
            "seq": s.sequence, "host_time": unix, "sensor_time": s.sensor_time_us, "status": s.status.0,
            "wrench": {"force": {"x": w[0], "y": w[1], "z": w[2]}, "torque": {"x": w[3], "y": w[4], "z": w[5]}},
        });
        self.write(self.channels.wrench, unix, &msg)
    }

    /// The frame `child` (the base) in `parent` at `unix`, on `/tf`:
    /// `v_parent = rotation v_child + translation`.
    pub fn frame_transform(
        &mut self,
        parent: &str,
        child: &str,
        (rotation, translation): (DMat3, DVec3),
        unix: f64,
    ) -> Result<(), McapRecordError> {
        let msg = json!({"transforms": [{
            "timestamp": stamp(unix), "parent_frame_id": parent, "child_frame_id": child,
            "translation": xyz(translation), "rotation": quat(rotation),
        }]});
        self.write(self.channels.tf, unix, &msg)
    }

    /// One published estimate: the shape, the scene line strip and the tip pose.
    pub fn shape(&mut self, e: &ShapeRecord, unix: f64) -> Result<(), McapRecordError> {
        let tip = e.positions.last().copied().unwrap_or(DVec3::ZERO);
        let shape = shape_message(e, unix, tip);
        self.write(self.channels.shape, unix, &shape)?;
        let scene = scene_message(e, unix, &shape["positions"]);
        self.write(self.channels.scene, unix, &scene)?;
        let pose = json!({
            "timestamp": stamp(unix), "frame_id": FRAME_ID,
            "pose": {"position": xyz(tip), "orientation": shape["tip"]["orientation"]},
        });
        self.write(self.channels.tip, unix, &pose)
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

/// The shape channel's message of an estimate (`tip` its last point): what the JSON line
/// of the estimate holds, in Foxglove's field names.
fn shape_message(e: &ShapeRecord, unix: f64, tip: DVec3) -> Value {
    let points: Vec<Value> = e.positions.iter().map(|p| xyz(*p)).collect();
    let names: Vec<&str> = flags::NAMES
        .iter()
        .filter(|(bit, _)| e.flags & bit != 0)
        .map(|(_, n)| *n)
        .collect();
    let mut shape = json!({
        "timestamp": stamp(unix), "frame_id": FRAME_ID, "seq": e.sample.sequence,
        "scheme": e.scheme.name(), "segments": e.segments, "compute_ns": e.compute_ns,
        "flags": names, "positions": points, "wrench": e.sample.wrench.to_array(),
        "tip": {"position": xyz(tip), "orientation": quat(e.tip_rotation)},
    });
    if let Some(t) = e.true_tip {
        shape["true_tip"] = xyz(t);
    }
    if let Some(u) = &e.uncertainty {
        let rows = |m: &DMat3| crate::uncertainty::rows(m).to_vec();
        shape["position_covariances"] = e.position_covariances.iter().map(|c| json!(rows(c))).collect();
        shape["tip"]["position_covariance"] = json!(rows(e.position_covariances.last().unwrap_or(&DMat3::ZERO)));
        shape["tip"]["rotation_covariance"] = json!(rows(&u.tip_rotation_covariance));
        shape["tip"]["sigma"] = json!(u.tip_sigma.is_finite().then_some(u.tip_sigma));
        shape["uncertainty"] = json!({"method": u.method, "sources": source_names(u.sources)});
    }
    if let Some(g) = e.gravity {
        shape["gravity"] = xyz(g);
        shape["base_pose_t"] = json!(e.base_pose_t);
    }
    if let Some(x) = e.error_estimate {
        // Infinite (no bound) is null, as on the JSON lines.
        shape["error_estimate"] = json!(x.is_finite().then_some(x));
    }
    if !e.internal.is_empty() {
        shape["internal"] = e
            .internal
            .iter()
            .map(|l| {
                json!({"s": l.arc_length, "force": xyz(l.force), "moment": xyz(l.moment),
                    "axial_strain": l.axial_strain, "bending_strain": l.bending_strain,
                    "surface_strain": l.surface_strain})
            })
            .collect();
    }
    shape
}

/// The scene channel's message of an estimate: the rod as a line strip through `points`,
/// the true tip and the uncertainty ellipsoids as spheres, the base wrench as arrows.
fn scene_message(e: &ShapeRecord, unix: f64, points: &Value) -> Value {
    let identity =
        json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let spheres = scene_spheres(e);
    let arrows = wrench_arrows(e);
    json!({
        "deletions": [],
        "entities": [{
            "timestamp": stamp(unix), "frame_id": FRAME_ID, "id": "rod",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
            "arrows": arrows, "cubes": [], "spheres": spheres, "cylinders": [],
            "lines": [{
                "type": 0, "pose": identity, "thickness": 0.01, "scale_invariant": false,
                "points": points, "color": {"r": 0.3, "g": 0.76, "b": 0.97, "a": 1.0},
                "colors": [], "indices": [],
            }],
            "triangles": [], "texts": [], "models": [],
        }],
    })
}

/// The scene's spheres: the true tip (a simulated source's), and with --uncertainty the
/// 2-sigma ellipsoid of every point (a sphere primitive's size is its diameters along the
/// axes of its pose), translucent.
fn scene_spheres(e: &ShapeRecord) -> Vec<Value> {
    let mut spheres = match e.true_tip {
        Some(t) => vec![json!({
            "pose": {"position": xyz(t), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "size": {"x": 0.02, "y": 0.02, "z": 0.02}, "color": {"r": 1.0, "g": 0.7, "b": 0.3, "a": 1.0},
        })],
        None => vec![],
    };
    if e.uncertainty.is_some() {
        for (p, c) in e.positions.iter().zip(&e.position_covariances).skip(1) {
            if let Some((axes, semi)) = crate::uncertainty::ellipsoid(c, 2.0) {
                let d = semi * 2.0;
                spheres.push(json!({
                    "pose": {"position": xyz(*p), "orientation": quat(axes)},
                    "size": {"x": d.x, "y": d.y, "z": d.z}, "color": {"r": 0.3, "g": 0.76, "b": 0.97, "a": 0.25},
                }));
            }
        }
    }
    spheres
}

/// The base wrench as arrows from the base (force red, moment purple), 0.3 m per unit; none
/// for a zero force or moment.
fn wrench_arrows(e: &ShapeRecord) -> Vec<Value> {
    let w = e.sample.wrench.to_array();
    [
        (DVec3::new(w[0], w[1], w[2]), [0.94, 0.33, 0.31]),
        (DVec3::new(w[3], w[4], w[5]), [0.73, 0.41, 0.78]),
    ]
    .into_iter()
    .filter(|(v, _)| v.length() > 1e-12)
    .map(|(v, [r, g, b])| {
        let length = 0.3 * v.length();
        let q = DQuat::from_rotation_arc(DVec3::X, v.normalize());
        json!({
            "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": q.x, "y": q.y, "z": q.z, "w": q.w}},
            "shaft_length": 0.8 * length, "shaft_diameter": 0.01,
            "head_length": 0.2 * length, "head_diameter": 0.03,
            "color": {"r": r, "g": g, "b": b, "a": 1.0},
        })
    })
    .collect()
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
        if m.encoding != "json" {
            return Err(bad(format!(
                "message encoding {:?}: this rodshape reads json",
                m.encoding
            )));
        }
        let v: Value = serde_json::from_slice(m.data).map_err(|e| bad(format!("not JSON: {e}")))?;
        Ok(Some(match m.topic {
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
        let mut expected = Recording {
            rod: Some("length = 1.0\n".into()),
            budget_ns: Some(5e5),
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
            rec.wrench(&s, &clock).unwrap();
            expected.wrenches.push(RecordedWrench {
                seq: i,
                host_time: clock.unix(s.host_time),
                sensor_time: s.sensor_time_us,
                wrench: s.wrench.to_array(),
                status: s.status.0,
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
                    internal: Vec::new(),
                    error_estimate: None,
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
    fn a_non_finite_wrench_reads_back_as_nan() {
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
        rec.wrench(&s, &clock).unwrap();
        rec.finish().unwrap();
        let back = read_recording(&std::fs::read(&path).unwrap(), "nan.mcap").unwrap();
        let w = back.wrenches[0].wrench;
        assert!(w[0].is_nan() && w[2].is_nan(), "{w:?}");
        assert_eq!(w[1], 1.0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
