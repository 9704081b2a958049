//! The actuators' values, live (`rodshape run --actuation udp://127.0.0.1:PORT` or
//! `--actuation ros2:/TOPIC`): a stream of the tendons' tensions and the chambers' values,
//! one per `[[actuator]]` of the rod file, read on its own thread and handed to the
//! estimating thread through a bounded lock-free queue ([`super::setpoints`]); it takes,
//! for every sample, the newest (`--actuation-clock arrival`) or those in effect at the
//! sample's own timestamp (`--actuation-clock sensor`) (docs/MODEL.md,
//! "Tendons and chambers": the sensor sees only the external loads; the actuation says the
//! rest).
//!
//! - [`parse_datagram`]: the UDP stream's datagrams, `{"t": seconds, "values": [v1, ...]}`
//!   (`t` the sender's time), checked against the rod: one value per actuator in file
//!   order, every one finite, a tendon's tension not negative; anything else is counted by
//!   its reason ([`ActuationCounts`]) and said, never used.
//! - [`Actuators::from_joint_state`]: a ROS 2 `sensor_msgs/msg/JointState`'s `effort`, taken
//!   by the actuators' names (in any order; joints not in the rod are ignored, said once),
//!   checked the same way; a message without one of the rod's actuators, or whose `effort`
//!   does not give one value per name, is refused. The reader is `crate::ros2`'s (behind
//!   the `ros2` feature); it feeds the same [`ActuationInput`].
//! - Only one sender is heard: the one named with `udp://IP:PORT?from=IP:PORT`, else the
//!   first that sends good values (said); a datagram from any other is refused.
//! - A time `t` may not go back: values whose `t` is before the last one used are refused;
//!   after [`RESYNC_AFTER`] without values used, the next good ones start anew (a sender
//!   that restarted).
//! - [`ActuationStream::newest`] and [`ActuationStream::in_effect_at`]: the estimating
//!   thread's end, without waiting and without allocating. Before the first values (in
//!   effect) they are `None`: the daemon estimates with zero actuation and flags the sample
//!   `stale_actuation`, as it does a sample whose values are older than
//!   `--max-actuation-age-ms` (since they arrived; on the sensor's clock, since their `t`).

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;

pub use super::base_pose::RESYNC_AFTER;
use super::setpoints::{InEffect, Setpoint, SetpointSender, Setpoints, setpoint_queue};
use crate::rod::{ActuatorKind, MAX_ACTUATORS, Rod};

/// A sample whose newest actuation values arrived longer ago than this is flagged
/// `stale_actuation` (`--max-actuation-age-ms`).
pub const DEFAULT_MAX_AGE: Duration = Duration::from_millis(100);

/// Why a datagram of actuation values was not used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ActuationRejection {
    /// Not the datagram's JSON object.
    #[error("not {{\"t\": seconds, \"values\": [v1, ...]}}: {0}")]
    Syntax(String),
    /// Not one value per actuator.
    #[error(
        "{got} values for {expected} actuators (one per [[actuator]] table of the rod file, in file order): refused"
    )]
    Length {
        /// The rod's actuators.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A NaN or infinity (JSON has none; some senders write `NaN` anyway).
    #[error("{what} is NaN or infinite: refused")]
    NonFinite {
        /// Which value (`t`, an actuator's name, or "a value").
        what: String,
    },
    /// A tendon's tension below zero.
    #[error("tendon {name}: tension {value} N is negative (a tendon only pulls; a slack tendon is 0): refused")]
    Negative {
        /// The tendon's name.
        name: String,
        /// The tension given, N.
        value: f64,
    },
    /// A time before the last one used.
    #[error("t = {t} is before the last values used (t = {last}): their time never goes back")]
    WentBack {
        /// The time given.
        t: f64,
        /// The last one used.
        last: f64,
    },
    /// A datagram from another sender than the stream's.
    #[error("a datagram from {from}, not from the stream's sender ({sender}): refused")]
    ForeignSender {
        /// Who sent it.
        from: SocketAddr,
        /// The sender heard.
        sender: SocketAddr,
    },
    /// A `JointState` without one of the rod's actuators among its `name`s.
    #[error(
        "no joint named {name:?} (an [[actuator]] of the rod file) among the message's names: refused (the names are the rod file's `name = ...`, default a0, a1, ...)"
    )]
    MissingJoint {
        /// The actuator's name.
        name: String,
    },
    /// A `JointState` whose `effort` does not give one value per name.
    #[error(
        "effort has {efforts} values for {names} names (one per name, the actuator's tension or chamber value): refused"
    )]
    Effort {
        /// Names in the message.
        names: usize,
        /// Efforts in it.
        efforts: usize,
    },
}

#[derive(serde::Deserialize)]
struct Datagram {
    t: f64,
    values: Vec<f64>,
}

/// The actuators a stream's values are checked against: their names and which are tendons.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Actuators {
    names: Vec<String>,
    tendon: Vec<bool>,
}

impl Actuators {
    /// The rod's `[[actuator]]` tables, in file order.
    pub fn of(rod: &Rod) -> Self {
        Self {
            names: (0..rod.actuators.len()).map(|i| rod.actuator_name(i)).collect(),
            tendon: rod.actuators.iter().map(|a| a.kind == ActuatorKind::Tendon).collect(),
        }
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// None at all.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Checks one value per actuator, in file order: every one finite, a tendon's tension
    /// not negative.
    fn check(&self, values: &[f64]) -> Result<(), ActuationRejection> {
        if values.len() != self.len() {
            return Err(ActuationRejection::Length {
                expected: self.len(),
                got: values.len(),
            });
        }
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                return Err(ActuationRejection::NonFinite {
                    what: format!("actuator {}'s value", self.names[i]),
                });
            }
            if *v < 0.0 && self.tendon[i] {
                return Err(ActuationRejection::Negative {
                    name: self.names[i].clone(),
                    value: *v,
                });
            }
        }
        Ok(())
    }

    /// The values of a ROS 2 `JointState`'s `effort`, taken by the actuators' names (in
    /// whatever order the message lists them), in file order, checked as a datagram's
    /// (joints not in the rod are ignored: [`Actuators::unknown`]). A name of the rod
    /// listed twice is refused (which one is meant?).
    pub fn from_joint_state(&self, names: &[String], efforts: &[f64]) -> Result<Vec<f64>, ActuationRejection> {
        if efforts.len() != names.len() {
            return Err(ActuationRejection::Effort {
                names: names.len(),
                efforts: efforts.len(),
            });
        }
        let mut values = Vec::with_capacity(self.len());
        for name in &self.names {
            let mut at = names.iter().enumerate().filter(|(_, n)| *n == name).map(|(i, _)| i);
            let Some(i) = at.next() else {
                return Err(ActuationRejection::MissingJoint { name: name.clone() });
            };
            if at.next().is_some() {
                return Err(ActuationRejection::Syntax(format!("the joint {name:?} is named twice")));
            }
            values.push(efforts[i]);
        }
        self.check(&values)?;
        Ok(values)
    }

    /// The names among `names` that are none of the rod's actuators.
    pub fn unknown<'a>(&'a self, names: &'a [String]) -> impl Iterator<Item = &'a String> {
        names.iter().filter(|n| !self.names.contains(n))
    }

    /// `name value unit, ...` for a message.
    fn describe(&self, values: &[f64]) -> String {
        self.names
            .iter()
            .zip(&self.tendon)
            .zip(values)
            .map(|((n, t), v)| format!("{n} {v}{}", if *t { " N" } else { "" }))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// Parses one datagram of the UDP stream, `{"t": seconds, "values": [v1, ...]}` (other
/// keys are ignored), and checks it against `actuators`: one value per actuator, `t` and
/// every value finite, a tendon's tension not negative. Returns the time and the values.
pub fn parse_datagram(bytes: &[u8], actuators: &Actuators) -> Result<(f64, Vec<f64>), ActuationRejection> {
    let d: Datagram = serde_json::from_slice(bytes).map_err(|e| {
        let text = String::from_utf8_lossy(bytes);
        if text.contains("NaN") || text.contains("Infinity") {
            ActuationRejection::NonFinite { what: "a value".into() }
        } else {
            ActuationRejection::Syntax(crate::ratelimit::cut(e.to_string(), 4 * crate::ratelimit::MAX_ECHO))
        }
    })?;
    if !d.t.is_finite() {
        return Err(ActuationRejection::NonFinite { what: "t".into() });
    }
    actuators.check(&d.values)?;
    Ok((d.t, d.values))
}

/// Why an actuation stream could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ActuationError {
    /// The `--actuation` text is not a stream this build reads.
    #[error("--actuation {given:?}: {message}")]
    Spec {
        /// What was given.
        given: String,
        /// What is wrong, and what is expected.
        message: String,
    },
    /// The rod has no actuators (or more than [`MAX_ACTUATORS`]).
    #[error("--actuation: {0}")]
    Rod(String),
    /// The socket could not be bound or set up.
    #[error("--actuation udp://{address}: {message}")]
    Socket {
        /// The address.
        address: SocketAddr,
        /// The system's message.
        message: String,
    },
    /// The reader thread could not be started.
    #[error("cannot start the actuation reader thread: {0}")]
    Thread(String),
}

/// Where the actuation values come from (`--actuation udp://IP:PORT[?from=IP:PORT]`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActuationSpec {
    /// The loopback address bound (port 0: a free one).
    pub address: SocketAddr,
    /// The one sender heard, when named.
    pub from: Option<SocketAddr>,
}

impl ActuationSpec {
    /// Parses `udp://127.0.0.1:PORT[?from=IP:PORT]` (loopback IP addresses, no name:
    /// nothing is looked up).
    pub fn parse(text: &str) -> Result<Self, ActuationError> {
        let err = |message: String| ActuationError::Spec {
            given: text.to_owned(),
            message,
        };
        let Some(rest) = text.strip_prefix("udp://") else {
            return Err(err(
                "expected udp://127.0.0.1:PORT[?from=IP:PORT] (JSON datagrams {\"t\": s, \"values\": [...]}) or \
                 ros2:/TOPIC (sensor_msgs/msg/JointState)"
                    .into(),
            ));
        };
        let (address, from) = super::base_pose::parse_udp(rest, "actuation").map_err(err)?;
        Ok(Self { address, from })
    }
}

/// Where the actuation values come from: `--actuation udp://...` or `--actuation ros2:/TOPIC`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ActuationSource {
    /// JSON datagrams on a loopback UDP address.
    Udp(ActuationSpec),
    /// `sensor_msgs/msg/JointState` on a ROS 2 topic (`crate::ros2`, feature `ros2`).
    Ros2(String),
}

impl ActuationSource {
    /// Parses `ros2:/TOPIC` or what [`ActuationSpec::parse`] takes.
    pub fn parse(text: &str) -> Result<Self, ActuationError> {
        match text.strip_prefix("ros2:") {
            Some("") => Err(ActuationError::Spec {
                given: text.to_owned(),
                message: "expected ros2:/TOPIC, e.g. ros2:/joint_states (sensor_msgs/msg/JointState)".into(),
            }),
            Some(topic) => Ok(Self::Ros2(topic.to_owned())),
            None => ActuationSpec::parse(text).map(Self::Udp),
        }
    }
}

/// What an actuation reader has counted (atomics: read while it runs).
#[derive(Debug, Default)]
pub struct ActuationCounters {
    received: AtomicU64,
    accepted: AtomicU64,
    rejected: AtomicU64,
    malformed: AtomicU64,
    length: AtomicU64,
    non_finite: AtomicU64,
    negative: AtomicU64,
    went_back: AtomicU64,
    foreign: AtomicU64,
    missing: AtomicU64,
}

impl ActuationCounters {
    /// The counts so far.
    pub fn snapshot(&self) -> ActuationCounts {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ActuationCounts {
            received: load(&self.received),
            accepted: load(&self.accepted),
            rejected: load(&self.rejected),
            malformed: load(&self.malformed),
            length: load(&self.length),
            non_finite: load(&self.non_finite),
            negative: load(&self.negative),
            went_back: load(&self.went_back),
            foreign: load(&self.foreign),
            missing: load(&self.missing),
        }
    }
}

/// The counts of an actuation stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ActuationCounts {
    /// Datagrams (or messages) received.
    pub received: u64,
    /// Datagrams used (handed to the estimating thread).
    pub accepted: u64,
    /// Datagrams refused, all reasons (the sum of the seven below).
    pub rejected: u64,
    /// Refused: not the datagram's JSON (not a decodable `JointState`, or one naming an
    /// actuator twice).
    pub malformed: u64,
    /// Refused: not one value per actuator (a `JointState`: not one effort per name).
    pub length: u64,
    /// Refused: a NaN or infinity.
    pub non_finite: u64,
    /// Refused: a negative tension.
    pub negative: u64,
    /// Refused: a time before the last one used.
    pub went_back: u64,
    /// Refused: from another sender.
    pub foreign: u64,
    /// Refused: a `JointState` without one of the rod's actuators.
    pub missing: u64,
}

impl ActuationCounts {
    /// The refusals by reason, e.g. "3 from another sender, 1 wrong length" ("" for none).
    pub fn reasons(&self) -> String {
        super::base_pose::reasons(&[
            (self.foreign, "from another sender"),
            (self.went_back, "time went back"),
            (self.missing, "an actuator missing"),
            (self.length, "wrong length"),
            (self.non_finite, "not finite"),
            (self.negative, "negative tension"),
            (self.malformed, "malformed"),
        ])
    }
}

/// The reader thread's end: checks each datagram (or message) and hands the good values to
/// the estimating thread ([`super::setpoints`]).
pub struct ActuationInput {
    sender_end: SetpointSender,
    actuators: Actuators,
    counters: Arc<ActuationCounters>,
    messages: Arc<ArrayQueue<String>>,
    refusals: crate::ratelimit::RateLimited,
    /// The UDP sender heard: named, or the first of good values.
    sender: Option<SocketAddr>,
    /// The time and arrival of the last values used.
    last: Option<(f64, Instant)>,
    /// Whether the joints not in the rod have been said (once).
    unknown_said: bool,
    /// Set when the stream stops.
    stop: Arc<AtomicBool>,
}

impl ActuationInput {
    /// A datagram from `from`, arrived at `arrival`: used if from the stream's sender (with
    /// none named yet, the first of good values becomes it), good and not older than the
    /// last used; else counted by its reason and said (the first, then once a second).
    pub fn datagram_from(&mut self, bytes: &[u8], from: SocketAddr, arrival: Instant) {
        self.count_received();
        if let Some(sender) = self.sender
            && sender != from
        {
            return self.reject(&ActuationRejection::ForeignSender { from, sender });
        }
        let used = match parse_datagram(bytes, &self.actuators) {
            Ok((t, values)) => self.offer(t, &values, arrival, &from),
            Err(e) => return self.reject(&e),
        };
        if used && self.sender.is_none() {
            self.sender = Some(from);
            self.say(format!(
                "actuation values are heard from {from} only from now on (name the sender with ?from=IP:PORT to fix it beforehand)"
            ));
        }
    }

    /// A ROS 2 `JointState` of `topic` stamped `t`, arrived at `arrival`: its `effort` by
    /// the actuators' names ([`Actuators::from_joint_state`]), used if good and not older
    /// than the last used; else counted by its reason and said. The names of joints not in
    /// the rod are said once and ignored.
    pub fn joint_state(&mut self, t: f64, names: &[String], efforts: &[f64], arrival: Instant, topic: &str) {
        self.count_received();
        if !self.unknown_said && self.actuators.unknown(names).next().is_some() {
            self.unknown_said = true;
            let unknown: Vec<&str> = self.actuators.unknown(names).map(String::as_str).collect();
            let listed = crate::ratelimit::cut(unknown.join(", "), 4 * crate::ratelimit::MAX_ECHO);
            self.say(format!(
                "{topic}: joints that are no [[actuator]] of the rod file are ignored: {listed} (said once)"
            ));
        }
        match self.actuators.from_joint_state(names, efforts) {
            Ok(values) => {
                self.offer(t, &values, arrival, &topic);
            }
            Err(e) => self.reject(&e),
        }
    }

    /// Good values (one per actuator, file order) of time `t` from `from`: handed on unless
    /// `t` goes back; says the first. Whether they were used.
    fn offer(&mut self, t: f64, values: &[f64], arrival: Instant, from: &dyn std::fmt::Display) -> bool {
        if let Some((last, at)) = self.last
            && t < last
            && arrival.saturating_duration_since(at) < RESYNC_AFTER
        {
            self.reject(&ActuationRejection::WentBack { t, last });
            return false;
        }
        let number = self.counters.accepted.load(Ordering::Relaxed);
        self.sender_end.send(Setpoint::new(t, arrival, number, values));
        if self.last.is_none() {
            self.say(format!(
                "first actuation values (t = {t}) from {from}: {}",
                self.actuators.describe(values)
            ));
        }
        self.last = Some((t, arrival));
        self.counters.accepted.fetch_add(1, Ordering::Relaxed);
        true
    }

    /// Counts a datagram or message received (before it is checked).
    pub fn count_received(&self) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a refusal by its reason and says it (the first, then once a second).
    pub fn reject(&mut self, why: &ActuationRejection) {
        let c = &self.counters;
        let reason = match why {
            ActuationRejection::Syntax(_) => &c.malformed,
            ActuationRejection::Length { .. } | ActuationRejection::Effort { .. } => &c.length,
            ActuationRejection::NonFinite { .. } => &c.non_finite,
            ActuationRejection::Negative { .. } => &c.negative,
            ActuationRejection::WentBack { .. } => &c.went_back,
            ActuationRejection::ForeignSender { .. } => &c.foreign,
            ActuationRejection::MissingJoint { .. } => &c.missing,
        };
        reason.fetch_add(1, Ordering::Relaxed);
        let n = c.rejected.fetch_add(1, Ordering::Relaxed) + 1;
        if self.refusals.admit().is_some() {
            self.say(format!("actuation rejected ({n} so far): {why}"));
        }
    }

    /// Queues a message for the daemon's reporting thread.
    pub fn say(&self, message: String) {
        self.messages.force_push(message);
    }

    /// Whether the stream was told to stop (its reader thread ends).
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }
}

/// The newest actuation values as the estimating thread takes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Newest<'a> {
    /// The sender's time, s.
    pub t: f64,
    /// When they arrived on this host.
    pub arrival: Instant,
    /// One per actuator, in file order.
    pub values: &'a [f64],
}

/// The values in effect at a sample's timestamp on the sensor's clock
/// ([`ActuationStream::in_effect_at`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Held<'a> {
    /// The values, their time and arrival.
    pub values: Newest<'a>,
    /// Seconds from their `t` to the sample's timestamp (0 or more).
    pub age: f64,
    /// Whether values were lost between these and the next ones taken (the estimating
    /// thread fell [`super::setpoints::QUEUE`] behind): the ones in effect may be lost ones.
    pub unsure: bool,
}

/// The estimating thread's end of an actuation stream (and the reader thread it owns).
pub struct ActuationStream {
    setpoints: Setpoints,
    count: usize,
    counters: Arc<ActuationCounters>,
    messages: Arc<ArrayQueue<String>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    describe: String,
    address: Option<SocketAddr>,
}

impl ActuationStream {
    /// A stream of `rod`'s actuators' values (refused for a rod without any) and the input
    /// its reader feeds (start the reader's thread, then give it [`Self::with_thread`]);
    /// `describe` says what it reads.
    pub fn new(rod: &Rod, describe: String) -> Result<(Self, ActuationInput), ActuationError> {
        let actuators = Actuators::of(rod);
        if actuators.is_empty() || actuators.len() > MAX_ACTUATORS {
            return Err(ActuationError::Rod(format!(
                "the rod has {} [[actuator]] tables: actuation values need 1 to {MAX_ACTUATORS}",
                actuators.len()
            )));
        }
        let (sender_end, setpoints) = setpoint_queue();
        let counters = Arc::new(ActuationCounters::default());
        let messages = Arc::new(ArrayQueue::new(64));
        let stop = Arc::new(AtomicBool::new(false));
        let count = actuators.len();
        let input = ActuationInput {
            sender_end,
            actuators,
            counters: Arc::clone(&counters),
            messages: Arc::clone(&messages),
            refusals: crate::ratelimit::RateLimited::new(Duration::from_secs(1)),
            sender: None,
            last: None,
            unknown_said: false,
            stop: Arc::clone(&stop),
        };
        let stream = Self {
            setpoints,
            count,
            counters,
            messages,
            stop,
            thread: None,
            describe,
            address: None,
        };
        Ok((stream, input))
    }

    /// The stream with its reader thread (joined by [`Self::finish`]).
    pub fn with_thread(mut self, thread: JoinHandle<()>) -> Self {
        self.thread = Some(thread);
        self
    }

    /// Binds `spec`'s address and reads its datagrams on a thread of its own, checked
    /// against `rod`'s actuators (refused for a rod without any).
    pub fn udp(spec: ActuationSpec, rod: &Rod) -> Result<Self, ActuationError> {
        let address = spec.address;
        let socket_err = |e: std::io::Error| ActuationError::Socket {
            address,
            message: e.to_string(),
        };
        // The rod first: a rod without actuators is said before any socket is bound.
        let (stream, mut input) = Self::new(rod, String::new())?;
        let socket = UdpSocket::bind(address).map_err(socket_err)?;
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .map_err(socket_err)?;
        let bound = socket.local_addr().map_err(socket_err)?;
        let describe = match spec.from {
            Some(f) => format!("actuation on udp://{bound} from {f}"),
            None => format!("actuation on udp://{bound}"),
        };
        input.sender = spec.from;
        let errors = stream.message_queue();
        let thread = super::base_pose::spawn_udp_reader(
            "rodshape-actuation",
            socket,
            Arc::clone(&stream.stop),
            move |bytes, from, arrival| input.datagram_from(bytes, from, arrival),
            move |e| {
                errors.force_push(format!("actuation socket: {e}"));
            },
        )
        .map_err(|e| ActuationError::Thread(e.to_string()))?;
        let mut stream = stream.with_thread(thread);
        stream.describe = describe;
        stream.address = Some(bound);
        Ok(stream)
    }

    /// The newest values taken, or `None` before the first (`--actuation-clock arrival`).
    /// Never waits, never allocates.
    pub fn newest(&mut self) -> Option<Newest<'_>> {
        let count = self.count;
        self.setpoints.newest().map(|s| Newest {
            t: s.t,
            arrival: s.arrival,
            values: &s.values[..count],
        })
    }

    /// The values in effect at a sample's timestamp `us` on the sensor's clock, or `None`
    /// when none is yet (`--actuation-clock sensor`; [`Setpoints::in_effect_at`]). Never
    /// waits, never allocates.
    pub fn in_effect_at(&mut self, us: u32) -> Option<Held<'_>> {
        let count = self.count;
        self.setpoints.in_effect_at(us).map(
            |InEffect {
                 setpoint: s,
                 age,
                 unsure,
             }| Held {
                values: Newest {
                    t: s.t,
                    arrival: s.arrival,
                    values: &s.values[..count],
                },
                age,
                unsure,
            },
        )
    }

    /// The number of values per sample (the rod's actuators).
    pub fn actuators(&self) -> usize {
        self.count
    }

    /// What it reads, for messages ("actuation on udp://127.0.0.1:PORT").
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The UDP address bound (port 0 given: the one taken); `None` for a ROS 2 stream.
    pub fn udp_address(&self) -> Option<SocketAddr> {
        self.address
    }

    /// The reader's message queue (the daemon's reporting thread prints from it).
    pub fn message_queue(&self) -> Arc<ArrayQueue<String>> {
        Arc::clone(&self.messages)
    }

    /// The counts so far.
    pub fn counts(&self) -> ActuationCounts {
        self.counters.snapshot()
    }

    /// The reader's counters, shared (the status line reads them while it runs).
    pub fn counters(&self) -> Arc<ActuationCounters> {
        Arc::clone(&self.counters)
    }

    /// Stops the reader thread and returns the final counts.
    pub fn finish(&mut self) -> ActuationCounts {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.counts()
    }
}

impl Drop for ActuationStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

impl std::fmt::Debug for ActuationStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ActuationStream")
            .field("describe", &self.describe)
            .field("counts", &self.counts())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tendon_rod() -> Rod {
        use crate::rod::Actuator;
        Rod::uniform(0.2, [0.05, 0.1, 0.1])
            .unwrap()
            .with_actuator(Actuator::tendon("t1", [0.005, 0.0]))
            .unwrap()
            .with_actuator(Actuator::tendon("t2", [0.0, 0.005]))
            .unwrap()
    }

    #[test]
    fn datagrams_are_checked_against_the_rod() {
        let a = Actuators::of(&tendon_rod());
        let (t, v) = parse_datagram(br#"{"t": 1.5, "values": [10, 0], "from": "robot"}"#, &a).unwrap();
        assert_eq!((t, v), (1.5, vec![10.0, 0.0]));
        for (bad, says) in [
            (&br#"{"t":0,"values":[1]}"#[..], "1 values for 2 actuators"),
            (br#"{"t":0,"values":[1,2,3]}"#, "3 values for 2 actuators"),
            (br#"{"values":[1,2]}"#, "missing field `t`"),
            (br#"{"t":0,"values":[NaN,0]}"#, "NaN or infinite"),
            (br#"{"t":0,"values":[0,-1]}"#, "tendon t2: tension -1 N is negative"),
            (b"\xff\x00", "not {"),
        ] {
            let e = parse_datagram(bad, &a).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
    }

    /// A `JointState`'s efforts by the actuators' names, in any order, extra joints
    /// ignored; a missing actuator, efforts not one per name, a name twice, a NaN and a
    /// negative tension refused.
    #[test]
    fn joint_states_are_taken_by_name() {
        let a = Actuators::of(&tendon_rod());
        let names = |n: &[&str]| n.iter().map(|s| (*s).to_owned()).collect::<Vec<_>>();
        let all = names(&["elbow", "t2", "t1"]);
        assert_eq!(a.from_joint_state(&all, &[7.0, 3.0, 10.0]).unwrap(), [10.0, 3.0]);
        assert_eq!(a.unknown(&all).collect::<Vec<_>>(), ["elbow"]);
        // An extra joint's NaN or negative effort is not the rod's business.
        assert_eq!(a.from_joint_state(&all, &[f64::NAN, 0.0, 1.0]).unwrap(), [1.0, 0.0]);
        for (n, e, says) in [
            (names(&["elbow", "t1"]), &[0.0, 1.0][..], "no joint named \"t2\""),
            (all.clone(), &[1.0, 2.0][..], "effort has 2 values for 3 names"),
            (all.clone(), &[][..], "effort has 0 values for 3 names"),
            (
                all.clone(),
                &[1.0, 2.0, 3.0, 4.0][..],
                "effort has 4 values for 3 names",
            ),
            (
                names(&["t1", "t2", "t1"]),
                &[1.0, 2.0, 3.0][..],
                "the joint \"t1\" is named twice",
            ),
            (all.clone(), &[0.0, f64::NAN, 1.0][..], "actuator t2's value is NaN"),
            (
                all.clone(),
                &[0.0, 0.0, -2.0][..],
                "tendon t1: tension -2 N is negative",
            ),
        ] {
            let err = a.from_joint_state(&n, e).unwrap_err().to_string();
            assert!(err.contains(says), "{n:?} {e:?}: {err}");
        }
    }

    /// Through the input: counted by reason, the extra joints said once, time never back.
    #[test]
    fn joint_states_feed_the_stream_and_refusals_are_counted() {
        let (mut stream, mut input) = ActuationStream::new(&tendon_rod(), "test".into()).unwrap();
        let names: Vec<String> = ["t2", "wrist", "t1"].map(String::from).into();
        let now = Instant::now();
        input.joint_state(1.0, &names, &[0.5, 9.0, 4.0], now, "/joints");
        input.joint_state(2.0, &names[..2], &[0.5, 9.0], now, "/joints");
        input.joint_state(2.0, &names, &[0.5], now, "/joints");
        input.joint_state(0.5, &names, &[1.0, 1.0, 1.0], now, "/joints");
        input.joint_state(3.0, &names, &[0.5, 9.0, 8.0], now, "/joints");
        let n = stream.newest().unwrap();
        assert_eq!((n.t, n.values), (3.0, &[8.0, 0.5][..]));
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.rejected), (5, 2, 3), "{c:?}");
        assert_eq!(c.reasons(), "1 time went back, 1 an actuator missing, 1 wrong length");
        let said: Vec<String> = std::iter::from_fn(|| stream.messages.pop()).collect();
        let unknown = said.iter().filter(|m| m.contains("wrist")).count();
        assert_eq!(unknown, 1, "{said:?}");
        assert!(
            said.iter()
                .any(|m| m.contains("first actuation values (t = 1) from /joints: t1 4 N, t2 0.5 N"))
        );
        // The first refusal is said (the next ones at most once a second).
        assert!(
            said.iter()
                .any(|m| m.contains("actuation rejected (1 so far): no joint named \"t1\"")),
            "{said:?}"
        );
    }

    #[test]
    fn sources_are_udp_or_ros2_topics() {
        assert_eq!(
            ActuationSource::parse("ros2:/joint_states").unwrap(),
            ActuationSource::Ros2("/joint_states".into())
        );
        assert!(matches!(
            ActuationSource::parse("udp://127.0.0.1:0").unwrap(),
            ActuationSource::Udp(_)
        ));
        let e = ActuationSource::parse("ros2:").unwrap_err().to_string();
        assert!(e.contains("expected ros2:/TOPIC"), "{e}");
        let e = ActuationSource::parse("tcp://127.0.0.1:1").unwrap_err().to_string();
        assert!(e.contains("expected udp://") && e.contains("or ros2:/TOPIC"), "{e}");
    }

    #[test]
    fn specs_are_loopback_udp_addresses() {
        let s = ActuationSpec::parse("udp://127.0.0.1:9000?from=127.0.0.1:9001").unwrap();
        assert_eq!(s.address, "127.0.0.1:9000".parse().unwrap());
        assert_eq!(s.from, Some("127.0.0.1:9001".parse().unwrap()));
        for (bad, says) in [
            ("ros2:/joint_states", "expected udp://"),
            ("udp://localhost:9000", "is a name"),
            ("udp://10.0.0.1:9000", "not a loopback address: the actuation stream"),
            ("udp://127.0.0.1:9000?from=127.0.0.1:0", "has a port"),
        ] {
            let e = ActuationSpec::parse(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn a_rod_without_actuators_is_refused() {
        let rod = Rod::uniform(0.2, [0.05, 0.1, 0.1]).unwrap();
        let spec = ActuationSpec::parse("udp://127.0.0.1:0").unwrap();
        let e = ActuationStream::udp(spec, &rod).unwrap_err().to_string();
        assert!(e.contains("0 [[actuator]] tables"), "{e}");
    }

    #[test]
    fn the_first_sender_is_the_only_one_heard_and_time_never_goes_back() {
        let (mut stream, mut input) = ActuationStream::new(&tendon_rod(), "test".into()).unwrap();
        let (a, b): (SocketAddr, SocketAddr) = ("127.0.0.1:7001".parse().unwrap(), "127.0.0.1:7002".parse().unwrap());
        let now = Instant::now();
        assert!(stream.newest().is_none());
        input.datagram_from(br#"{"t":1,"values":[-1,0]}"#, b, now);
        input.datagram_from(br#"{"t":1,"values":[2,3]}"#, a, now);
        input.datagram_from(br#"{"t":2,"values":[4,5]}"#, b, now);
        input.datagram_from(br#"{"t":0.5,"values":[6,7]}"#, a, now);
        let n = stream.newest().unwrap();
        assert_eq!((n.t, n.values), (1.0, &[2.0, 3.0][..]));
        // After a long silence the sender may start its clock anew.
        input.datagram_from(br#"{"t":0.5,"values":[6,7]}"#, a, now + RESYNC_AFTER);
        assert_eq!(stream.newest().unwrap().values, &[6.0, 7.0][..]);
        let c = stream.counts();
        assert_eq!(
            (c.received, c.accepted, c.rejected, c.negative, c.foreign, c.went_back),
            (5, 2, 3, 1, 1, 1),
            "{c:?}"
        );
        assert_eq!(
            c.reasons(),
            "1 from another sender, 1 time went back, 1 negative tension"
        );
        stream.finish();
    }
}
