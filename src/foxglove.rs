//! `rodshape run --foxglove`: the shape live in the Foxglove app, over the Foxglove
//! WebSocket protocol (`foxglove.websocket.v1`), served by the official `foxglove` SDK.
//!
//! | topic | schema (encoding) | what |
//! |---|---|---|
//! | `/rodshape/scene` | `foxglove.SceneUpdate` (protobuf, [`crate::foxglove_msgs::scene`]) | the centreline as a line strip, base and tip axes, the base force and moment as arrows, a simulated source's true tip; with live actuation each tendon's path and each chamber's span, labelled with its value ([`crate::foxglove_msgs::actuators`]) |
//! | `/tf` | `foxglove.FrameTransforms` (protobuf) | the base frame in the sensor's frame (the calibration's `frame`, default `ft_sensor`) |
//! | `/rodshape/tip` | `foxglove.PoseInFrame` (protobuf) | the tip pose in `base` |
//! | `/rodshape/wrench` | `rodshape.WrenchStamped` (JSON) | the base wrench, laid out as geometry_msgs/msg/WrenchStamped |
//! | `/rodshape/status` | `rodshape.Status` (JSON) | seq, scheme, segments, compute time, flags, misses |
//!
//! The server runs on the SDK's own threads (a tokio runtime); the sink's thread
//! encodes and hands each message to it, and a client that is slow or absent costs
//! only this sink (the SDK drops for a client whose queue is full).
//!
//! Who is let in (`front`): a request must name a Host the server serves (the bound
//! address, `localhost` on loopback); a browser page (a request with an Origin) only from
//! the Foxglove app ([`FOXGLOVE_APP_ORIGINS`]) or an origin given in
//! [`FoxgloveOptions::allow_origins`]; a client without an Origin (not a browser) is let in.
//! At most [`MAX_CLIENTS`] clients at once ([`MAX_CLIENTS_PER_ADDRESS`] from one address);
//! a failed accept is logged and retried, never the end of the server.

use std::net::{SocketAddr, TcpListener};
use std::sync::Arc;
use std::thread::JoinHandle;

use foxglove::messages::{FrameTransforms, PoseInFrame, SceneUpdate};
use foxglove::{Channel, Context, RawChannel, Schema};
use glam::{DMat3, DVec3};

use crate::daemon::{Sink, SinkError, SinkReport};
use crate::output::{Clock, ShapeRecord, flags};
pub use crate::viewer::{FOXGLOVE_APP_ORIGINS, MAX_CLIENTS, MAX_CLIENTS_PER_ADDRESS, ViewerCounts};

mod front;
pub use front::CLIENT_WRITE_TIMEOUT;

pub use crate::foxglove_msgs::{BASE_FRAME, scene};
use crate::foxglove_msgs::{frame_transforms, stamp, tip_pose};

/// Topic names.
pub mod topics {
    /// `foxglove.SceneUpdate`.
    pub const SCENE: &str = "/rodshape/scene";
    /// `foxglove.FrameTransforms`.
    pub const TF: &str = "/tf";
    /// `foxglove.PoseInFrame`.
    pub const TIP: &str = "/rodshape/tip";
    /// JSON, as geometry_msgs/msg/WrenchStamped.
    pub const WRENCH: &str = "/rodshape/wrench";
    /// JSON status.
    pub const STATUS: &str = "/rodshape/status";
}

/// The JSON schema of `/rodshape/wrench` (the field names of geometry_msgs/msg/WrenchStamped).
pub const WRENCH_SCHEMA: &str = r#"{"title":"rodshape.WrenchStamped","description":"base wrench: what the rod applies to its base, base frame, moment about p0; N and N·m; laid out as geometry_msgs/msg/WrenchStamped","type":"object","properties":{"header":{"type":"object","properties":{"stamp":{"type":"object","properties":{"sec":{"type":"integer"},"nanosec":{"type":"integer"}}},"frame_id":{"type":"string"}}},"wrench":{"type":"object","properties":{"force":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}},"torque":{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}}},"seq":{"type":"integer"}}}"#;

/// The JSON schema of `/rodshape/status`.
pub const STATUS_SCHEMA: &str = r#"{"title":"rodshape.Status","type":"object","properties":{"seq":{"type":"integer"},"scheme":{"type":"string"},"segments":{"type":"integer"},"compute_ns":{"type":"integer"},"flags":{"type":"array","items":{"type":"string"}},"misses":{"type":"integer"}}}"#;

/// Why the Foxglove server could not start.
#[derive(Debug, thiserror::Error)]
#[error("--foxglove {address}: {message}")]
pub struct FoxgloveError {
    address: String,
    message: String,
}

/// What the Foxglove sink shows, and where.
#[derive(Clone, Debug)]
pub struct FoxgloveOptions {
    /// Where to listen (port 0: any free port).
    pub address: SocketAddr,
    /// The base frame's parent (the calibration's sensor frame).
    pub parent_frame: String,
    /// The base frame in the parent: `v_parent = rotation v_base + translation`.
    pub base_in_parent: (DMat3, DVec3),
    /// The rod's length, m (sizes the axes and arrows).
    pub rod_length: f64,
    /// At most this many messages a second per topic.
    pub max_rate_hz: f64,
    /// Shown to clients as the server's name.
    pub name: String,
    /// Origins of browser pages let in besides the Foxglove app's (`--foxglove-allow-origin`),
    /// each `http://` or `https://` then `HOST[:PORT]`.
    pub allow_origins: Vec<String>,
}

/// The Foxglove WebSocket server as a [`Sink`] (see the module documentation).
pub struct FoxgloveSink {
    front: Arc<front::Front>,
    accepting: Option<JoinHandle<()>>,
    scene: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    tip: Channel<PoseInFrame>,
    wrench: Arc<RawChannel>,
    status: Arc<RawChannel>,
    options: FoxgloveOptions,
    clock: Clock,
    bound: SocketAddr,
    json: Vec<u8>,
    sent: u64,
    /// With live actuation, the rod's actuators drawn in the scene.
    actuators: Option<crate::actuator_view::ActuatorDrawing>,
}

impl FoxgloveSink {
    /// Binds the server now (a taken port fails the run at once) and advertises the channels.
    pub fn start(options: FoxgloveOptions, clock: Clock) -> Result<Self, FoxgloveError> {
        let err = |message: String| FoxgloveError {
            address: options.address.to_string(),
            message,
        };
        if !(options.max_rate_hz.is_finite() && options.max_rate_hz > 0.0) {
            return Err(err(format!(
                "--foxglove-hz {}: must be a positive number of messages a second",
                options.max_rate_hz
            )));
        }
        let context = Context::new();
        let scene = context.channel_builder(topics::SCENE).build::<SceneUpdate>();
        let tf = context.channel_builder(topics::TF).build::<FrameTransforms>();
        let tip = context.channel_builder(topics::TIP).build::<PoseInFrame>();
        let json = |topic: &str, name: &str, schema: &'static str| {
            context
                .channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(name, "jsonschema", schema.as_bytes()))
                .build_raw()
                .map_err(|e| err(e.to_string()))
        };
        let wrench = json(topics::WRENCH, "rodshape.WrenchStamped", WRENCH_SCHEMA)?;
        let status = json(topics::STATUS, "rodshape.Status", STATUS_SCHEMA)?;
        let allowed = options
            .allow_origins
            .iter()
            .map(|o| crate::viewer::allowed_origin(o).map_err(|m| err(format!("--foxglove-allow-origin: {m}"))))
            .collect::<Result<Vec<_>, _>>()?;
        let listener = TcpListener::bind(options.address).map_err(|e| err(e.to_string()))?;
        let front = front::Front::start(&listener, Arc::clone(&context), options.name.clone(), allowed).map_err(err)?;
        let bound = listener.local_addr().map_err(|e| err(e.to_string()))?;
        let accepting = front
            .spawn(listener)
            .map_err(|e| err(format!("cannot start its thread: {e}")))?;
        Ok(Self {
            front,
            accepting: Some(accepting),
            scene,
            tf,
            tip,
            wrench,
            status,
            options,
            clock,
            bound,
            json: Vec::with_capacity(1024),
            sent: 0,
            actuators: None,
        })
    }

    /// Draws the actuators of a rod whose run reads live actuation (`run --actuation`) in
    /// the scene: entity `actuators` ([`crate::foxglove_msgs::actuators`]) in every scene
    /// whose estimate has their values.
    pub fn draw_actuators(&mut self, actuators: crate::actuator_view::ActuatorDrawing) {
        self.actuators = Some(actuators);
    }

    /// Where the server listens.
    pub fn address(&self) -> SocketAddr {
        self.bound
    }

    /// What was done with the connections so far (`pages` is always 0).
    pub fn counts(&self) -> ViewerCounts {
        self.front.counts()
    }

    /// The report's line on the connections.
    fn connections_line(&self) -> String {
        let c = self.counts();
        let mut line = format!(
            "Foxglove connections: {} served, {} refused (Host, Origin, not a WebSocket), {} turned away \
             (at most {MAX_CLIENTS} at once, {MAX_CLIENTS_PER_ADDRESS} from one address), {} timed out, \
             {} closed for newer ones",
            c.streams, c.refused, c.busy, c.timed_out, c.evicted
        );
        if c.accept_errors > 0 {
            line += &format!(", {} failed accepts (retried)", c.accept_errors);
        }
        if self.front.restarts() > 0 {
            line += &format!(", the SDK's server started again {} time(s)", self.front.restarts());
        }
        line
    }
}

impl Drop for FoxgloveSink {
    fn drop(&mut self) {
        if let Some(t) = self.accepting.take() {
            self.front.stop(t);
        }
    }
}

fn push_xyz(out: &mut Vec<u8>, v: DVec3) {
    use std::io::Write;
    let f = |x: f64| if x.is_finite() { format!("{x:?}") } else { "null".into() };
    let _ = write!(out, "{{\"x\":{},\"y\":{},\"z\":{}}}", f(v.x), f(v.y), f(v.z));
}

impl Sink for FoxgloveSink {
    fn name(&self) -> &str {
        "foxglove"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        Some(self.options.max_rate_hz)
    }

    fn wants_frames(&self) -> bool {
        // Each point's frame places the tendons' paths.
        self.actuators.is_some()
    }

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
        use std::io::Write;
        let unix = self.clock.unix(e.sample.host_time);
        let nanos = (unix.max(0.0) * 1e9) as u64;
        let mut update = scene(e, unix, self.options.rod_length);
        if let Some(drawing) = &self.actuators {
            update
                .entities
                .extend(crate::foxglove_msgs::actuators(e, drawing, unix));
        }
        self.scene.log_with_time(&update, nanos);
        self.tf.log_with_time(
            &frame_transforms(
                &self.options.parent_frame,
                BASE_FRAME,
                self.options.base_in_parent,
                unix,
            ),
            nanos,
        );
        self.tip.log_with_time(&tip_pose(e, unix), nanos);
        let ts = stamp(unix);
        self.json.clear();
        let _ = write!(
            self.json,
            "{{\"header\":{{\"stamp\":{{\"sec\":{},\"nanosec\":{}}},\"frame_id\":\"{BASE_FRAME}\"}},\"wrench\":{{\"force\":",
            ts.sec(),
            ts.nsec()
        );
        push_xyz(&mut self.json, e.sample.wrench.force);
        self.json.extend_from_slice(b",\"torque\":");
        push_xyz(&mut self.json, e.sample.wrench.moment);
        let _ = write!(self.json, "}},\"seq\":{}}}", e.sample.sequence);
        self.wrench
            .log_with_meta(&self.json, foxglove::PartialMetadata::with_log_time(nanos));
        self.json.clear();
        let _ = write!(
            self.json,
            "{{\"seq\":{},\"scheme\":\"{}\",\"segments\":{},\"compute_ns\":{},\"flags\":[",
            e.sample.sequence, e.scheme, e.segments, e.compute_ns
        );
        let mut first = true;
        for (bit, name) in flags::NAMES {
            if e.flags & bit != 0 {
                if !first {
                    self.json.push(b',');
                }
                first = false;
                let _ = write!(self.json, "\"{name}\"");
            }
        }
        let _ = write!(self.json, "],\"misses\":{}}}", e.misses);
        self.status
            .log_with_meta(&self.json, foxglove::PartialMetadata::with_log_time(nanos));
        self.sent += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        if let Some(t) = self.accepting.take() {
            self.front.stop(t);
        }
        Ok(SinkReport {
            lines: vec![
                format!(
                    "Foxglove WebSocket on ws://{}: {} estimates offered",
                    self.bound, self.sent
                ),
                self.connections_line(),
            ],
        })
    }
}
