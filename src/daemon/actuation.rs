//! The actuators' values, live (`rodshape run --actuation udp://127.0.0.1:PORT`): a stream
//! of the tendons' tensions and the chambers' values, one per `[[actuator]]` of the rod
//! file in file order, read on its own thread into one lock-free slot from which the
//! estimating thread takes the newest for every sample (docs/MODEL.md, "Tendons and
//! chambers": the sensor sees only the external loads; the actuation says the rest).
//!
//! - [`parse_datagram`]: the UDP stream's datagrams, `{"t": seconds, "values": [v1, ...]}`
//!   (`t` the sender's time), checked against the rod: one value per actuator, every one
//!   finite, a tendon's tension not negative; anything else is counted by its reason
//!   ([`ActuationCounts`]) and said, never used.
//! - Only one sender is heard: the one named with `udp://IP:PORT?from=IP:PORT`, else the
//!   first that sends good values (said); a datagram from any other is refused.
//! - A time `t` may not go back: values whose `t` is before the last one used are refused;
//!   after [`RESYNC_AFTER`] without values used, the next good ones start anew (a sender
//!   that restarted).
//! - [`ActuationStream::newest`]: the estimating thread's end, without waiting and without
//!   allocating. Before the first values it is `None`: the daemon estimates with zero
//!   actuation and flags the sample `stale_actuation`, as it does a sample whose newest
//!   values arrived longer than `--max-actuation-age-ms` before it.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;

pub use super::base_pose::RESYNC_AFTER;
use super::slot::{SlotReader, SlotWriter};
use crate::rod::{ActuatorKind, MAX_ACTUATORS, Rod};

/// A sample whose newest actuation values arrived longer ago than this is flagged
/// `stale_actuation` (`--max-actuation-age-ms`).
pub const DEFAULT_MAX_AGE: Duration = Duration::from_millis(100);

/// Words of the slot: t, arrival (ns since the slot's epoch), the values.
const WORDS: usize = 2 + MAX_ACTUATORS;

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
    if d.values.len() != actuators.len() {
        return Err(ActuationRejection::Length {
            expected: actuators.len(),
            got: d.values.len(),
        });
    }
    for (i, v) in d.values.iter().enumerate() {
        if !v.is_finite() {
            return Err(ActuationRejection::NonFinite {
                what: format!("actuator {}'s value", actuators.names[i]),
            });
        }
        if *v < 0.0 && actuators.tendon[i] {
            return Err(ActuationRejection::Negative {
                name: actuators.names[i].clone(),
                value: *v,
            });
        }
    }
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
    /// The rod has no actuators (or more than a slot holds).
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
                "expected udp://127.0.0.1:PORT[?from=IP:PORT] (JSON datagrams {\"t\": s, \"values\": [...]})".into(),
            ));
        };
        let (address, from) = super::base_pose::parse_udp(rest, "actuation").map_err(err)?;
        Ok(Self { address, from })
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
        }
    }
}

/// The counts of an actuation stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ActuationCounts {
    /// Datagrams received.
    pub received: u64,
    /// Datagrams used (written into the slot).
    pub accepted: u64,
    /// Datagrams refused, all reasons (the sum of the six below).
    pub rejected: u64,
    /// Refused: not the datagram's JSON.
    pub malformed: u64,
    /// Refused: not one value per actuator.
    pub length: u64,
    /// Refused: a NaN or infinity.
    pub non_finite: u64,
    /// Refused: a negative tension.
    pub negative: u64,
    /// Refused: a time before the last one used.
    pub went_back: u64,
    /// Refused: from another sender.
    pub foreign: u64,
}

impl ActuationCounts {
    /// The refusals by reason, e.g. "3 from another sender, 1 wrong length" ("" for none).
    pub fn reasons(&self) -> String {
        super::base_pose::reasons(&[
            (self.foreign, "from another sender"),
            (self.went_back, "time went back"),
            (self.length, "wrong length"),
            (self.non_finite, "not finite"),
            (self.negative, "negative tension"),
            (self.malformed, "malformed"),
        ])
    }
}

/// The reader thread's end: checks each datagram and writes the good values into the slot.
pub struct ActuationInput {
    writer: SlotWriter<WORDS>,
    actuators: Actuators,
    counters: Arc<ActuationCounters>,
    messages: Arc<ArrayQueue<String>>,
    refusals: crate::ratelimit::RateLimited,
    /// The sender heard: named, or the first of good values.
    sender: Option<SocketAddr>,
    /// The time and arrival of the last values used.
    last: Option<(f64, Instant)>,
}

impl ActuationInput {
    /// A datagram from `from`, arrived at `arrival`: used if from the stream's sender (with
    /// none named yet, the first of good values becomes it), good and not older than the
    /// last used; else counted by its reason and said (the first, then once a second).
    pub fn datagram_from(&mut self, bytes: &[u8], from: SocketAddr, arrival: Instant) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        if let Some(sender) = self.sender
            && sender != from
        {
            return self.reject(&ActuationRejection::ForeignSender { from, sender });
        }
        let checked = parse_datagram(bytes, &self.actuators).and_then(|(t, values)| match self.last {
            Some((last, at)) if t < last && arrival.saturating_duration_since(at) < RESYNC_AFTER => {
                Err(ActuationRejection::WentBack { t, last })
            }
            _ => Ok((t, values)),
        });
        let (t, values) = match checked {
            Ok(v) => v,
            Err(e) => return self.reject(&e),
        };
        let mut words = [0u64; WORDS];
        words[0] = t.to_bits();
        words[1] = self.writer.instant_word(arrival);
        for (w, v) in words[2..].iter_mut().zip(&values) {
            *w = v.to_bits();
        }
        self.writer.write(&words);
        if self.last.is_none() {
            self.say(format!(
                "first actuation values (t = {t}) from {from}: {}",
                self.actuators.describe(&values)
            ));
        }
        if self.sender.is_none() {
            self.sender = Some(from);
            self.say(format!(
                "actuation values are heard from {from} only from now on (name the sender with ?from=IP:PORT to fix it beforehand)"
            ));
        }
        self.last = Some((t, arrival));
        self.counters.accepted.fetch_add(1, Ordering::Relaxed);
    }

    fn reject(&mut self, why: &ActuationRejection) {
        let c = &self.counters;
        let reason = match why {
            ActuationRejection::Syntax(_) => &c.malformed,
            ActuationRejection::Length { .. } => &c.length,
            ActuationRejection::NonFinite { .. } => &c.non_finite,
            ActuationRejection::Negative { .. } => &c.negative,
            ActuationRejection::WentBack { .. } => &c.went_back,
            ActuationRejection::ForeignSender { .. } => &c.foreign,
        };
        reason.fetch_add(1, Ordering::Relaxed);
        let n = c.rejected.fetch_add(1, Ordering::Relaxed) + 1;
        if self.refusals.admit().is_some() {
            self.say(format!("actuation rejected ({n} so far): {why}"));
        }
    }

    fn say(&self, message: String) {
        self.messages.force_push(message);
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

/// The estimating thread's end of an actuation stream (and the reader thread it owns).
pub struct ActuationStream {
    reader: SlotReader<WORDS>,
    count: usize,
    values: [f64; MAX_ACTUATORS],
    last: Option<(f64, Instant)>,
    counters: Arc<ActuationCounters>,
    messages: Arc<ArrayQueue<String>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    describe: String,
    address: SocketAddr,
}

impl ActuationStream {
    /// Binds `spec`'s address and reads its datagrams on a thread of its own, checked
    /// against `rod`'s actuators (refused for a rod without any).
    pub fn udp(spec: ActuationSpec, rod: &Rod) -> Result<Self, ActuationError> {
        let actuators = Actuators::of(rod);
        if actuators.is_empty() || actuators.len() > MAX_ACTUATORS {
            return Err(ActuationError::Rod(format!(
                "the rod has {} [[actuator]] tables: actuation values need 1 to {MAX_ACTUATORS}",
                actuators.len()
            )));
        }
        let address = spec.address;
        let socket_err = |e: std::io::Error| ActuationError::Socket {
            address,
            message: e.to_string(),
        };
        let socket = UdpSocket::bind(address).map_err(socket_err)?;
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .map_err(socket_err)?;
        let bound = socket.local_addr().map_err(socket_err)?;
        let (writer, reader) = super::slot::slot();
        let counters = Arc::new(ActuationCounters::default());
        let messages = Arc::new(ArrayQueue::new(64));
        let stop = Arc::new(AtomicBool::new(false));
        let describe = match spec.from {
            Some(f) => format!("actuation on udp://{bound} from {f}"),
            None => format!("actuation on udp://{bound}"),
        };
        let count = actuators.len();
        let mut input = ActuationInput {
            writer,
            actuators,
            counters: Arc::clone(&counters),
            messages: Arc::clone(&messages),
            refusals: crate::ratelimit::RateLimited::new(Duration::from_secs(1)),
            sender: spec.from,
            last: None,
        };
        let errors = Arc::clone(&messages);
        let thread = super::base_pose::spawn_udp_reader(
            "rodshape-actuation",
            socket,
            Arc::clone(&stop),
            move |bytes, from, arrival| input.datagram_from(bytes, from, arrival),
            move |e| {
                errors.force_push(format!("actuation socket: {e}"));
            },
        )
        .map_err(|e| ActuationError::Thread(e.to_string()))?;
        Ok(Self {
            reader,
            count,
            values: [0.0; MAX_ACTUATORS],
            last: None,
            counters,
            messages,
            stop,
            thread: Some(thread),
            describe,
            address: bound,
        })
    }

    /// The newest values written, or `None` before the first. Never waits, never
    /// allocates: a write in progress leaves the ones read before.
    pub fn newest(&mut self) -> Option<Newest<'_>> {
        if let Some(words) = self.reader.take() {
            for (v, w) in self.values.iter_mut().zip(&words[2..]) {
                *v = f64::from_bits(*w);
            }
            self.last = Some((f64::from_bits(words[0]), self.reader.instant(words[1])));
        }
        let (t, arrival) = self.last?;
        Some(Newest {
            t,
            arrival,
            values: &self.values[..self.count],
        })
    }

    /// The number of values per sample (the rod's actuators).
    pub fn actuators(&self) -> usize {
        self.count
    }

    /// What it reads, for messages ("actuation on udp://127.0.0.1:PORT").
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The UDP address bound (port 0 given: the one taken).
    pub fn udp_address(&self) -> SocketAddr {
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
        let rod = tendon_rod();
        let (writer, reader) = super::super::slot::slot();
        let mut stream = ActuationStream::udp(ActuationSpec::parse("udp://127.0.0.1:0").unwrap(), &rod).unwrap();
        stream.reader = reader;
        let mut input = ActuationInput {
            writer,
            actuators: Actuators::of(&rod),
            counters: Arc::clone(&stream.counters),
            messages: stream.message_queue(),
            refusals: crate::ratelimit::RateLimited::new(Duration::from_secs(1)),
            sender: None,
            last: None,
        };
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
