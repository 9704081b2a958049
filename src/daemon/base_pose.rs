//! The base's orientation, live (`rodshape run --base-pose`): a stream of base
//! orientations read on its own thread into one lock-free slot, from which the
//! estimating thread takes the newest for every sample, so that the weight of a rod on a
//! turning robot flange is turned with it.
//!
//! - [`parse_datagram`]: the UDP stream's datagrams, `{"t": seconds, "orientation": [w, x, y, z]}`
//!   (the base's orientation in a world with z up, `v_world = R v_base`), checked: finite
//!   numbers, a unit quaternion within [`UNIT_TOLERANCE`]; anything else is counted and
//!   said, never used.
//! - [`PoseInput`]: the reader thread's end (the UDP reader here, the ROS 2 `/tf` reader
//!   in [`crate::ros2`]): checks an orientation, turns it into gravity in the base frame
//!   (`R^T (0, 0, -9.81)` m/s², as `--base-orientation`), and writes it into the slot.
//! - [`BasePoseStream`]: the estimating thread's end: [`BasePoseStream::newest`] reads the
//!   slot without waiting and without allocating.
//!
//! The slot is a sequence lock over atomic words: the writer (one thread) makes the
//! sequence odd, writes, makes it even; the reader takes the words when the sequence
//! is even and unchanged across its read. A reader that meets a write in progress does
//! not wait: it keeps the pose it read last (one update older, the newer one is read at
//! the next sample). Safe Rust only: every word is an atomic.

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering, fence};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use glam::{DQuat, DVec3};

pub use crate::rod::{STANDARD_GRAVITY, gravity_in_base};

/// A sample whose newest orientation arrived longer ago than this is flagged
/// `stale_gravity` (`--max-pose-age-ms`).
pub const DEFAULT_MAX_AGE: Duration = Duration::from_millis(100);

/// How far from 1 the norm of a streamed quaternion may be (it is then normalised):
/// wide enough for orientations printed with a few digits or computed in f32, narrow
/// enough to refuse what is not a rotation (a vector, a zero, Euler angles).
pub const UNIT_TOLERANCE: f64 = 1e-3;

/// One base orientation as the estimating thread takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePose {
    /// The sender's time of the orientation, s (its clock: recorded, not compared).
    pub t: f64,
    /// The base's orientation in the world (unit, w >= 0 not required).
    pub orientation: DQuat,
    /// Gravity in the base frame, m/s².
    pub gravity: DVec3,
    /// When it arrived on this host.
    pub arrival: Instant,
}

/// Why a streamed orientation was not used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PoseRejection {
    /// Not the datagram's JSON object.
    #[error("not {{\"t\": seconds, \"orientation\": [w, x, y, z]}}: {0}")]
    Syntax(String),
    /// A NaN or infinity (JSON has none; some senders write `NaN` anyway).
    #[error("a value is NaN or infinite (t = {t}, orientation {orientation:?}): refused")]
    NonFinite {
        /// The time given.
        t: f64,
        /// The quaternion given, w, x, y, z.
        orientation: [f64; 4],
    },
    /// The quaternion is not a rotation's.
    #[error("|q| = {norm:.6} for orientation {orientation:?}: a rotation's quaternion has norm 1 (within 1e-3)")]
    NotUnit {
        /// Its norm.
        norm: f64,
        /// The quaternion given, w, x, y, z.
        orientation: [f64; 4],
    },
}

#[derive(serde::Deserialize)]
struct Datagram {
    t: f64,
    orientation: [f64; 4],
}

/// Parses one datagram of the UDP stream: `{"t": seconds, "orientation": [w, x, y, z]}`
/// (other keys are ignored). Returns the time and the unit quaternion (normalised).
pub fn parse_datagram(bytes: &[u8]) -> Result<(f64, DQuat), PoseRejection> {
    let d: Datagram = serde_json::from_slice(bytes).map_err(|e| {
        let text = String::from_utf8_lossy(bytes);
        if text.contains("NaN") || text.contains("Infinity") {
            PoseRejection::NonFinite {
                t: f64::NAN,
                orientation: [f64::NAN; 4],
            }
        } else {
            PoseRejection::Syntax(e.to_string())
        }
    })?;
    check(d.t, d.orientation)
}

/// Checks a time and a quaternion `[w, x, y, z]`: finite, norm 1 within [`UNIT_TOLERANCE`].
pub fn check(t: f64, wxyz: [f64; 4]) -> Result<(f64, DQuat), PoseRejection> {
    if !t.is_finite() || !wxyz.iter().all(|v| v.is_finite()) {
        return Err(PoseRejection::NonFinite { t, orientation: wxyz });
    }
    let q = DQuat::from_xyzw(wxyz[1], wxyz[2], wxyz[3], wxyz[0]);
    let norm = q.length();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(PoseRejection::NotUnit {
            norm,
            orientation: wxyz,
        });
    }
    Ok((t, q.normalize()))
}

/// Why a base-pose stream could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BasePoseError {
    /// The `--base-pose` text is not a stream this build reads.
    #[error("--base-pose {given:?}: {message}")]
    Spec {
        /// What was given.
        given: String,
        /// What is wrong, and what is expected.
        message: String,
    },
    /// The socket could not be bound or set up.
    #[error("--base-pose udp://{address}: {message}")]
    Socket {
        /// The address.
        address: SocketAddr,
        /// The system's message.
        message: String,
    },
    /// The reader thread could not be started.
    #[error("cannot start the base-pose reader thread: {0}")]
    Thread(String),
}

/// Where the base poses come from (`--base-pose`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BasePoseSpec {
    /// `udp://IP:PORT`: JSON datagrams on a loopback address.
    Udp(SocketAddr),
    /// `ros2:/TOPIC`: `tf2_msgs/msg/TFMessage` (`/tf`).
    Ros2(String),
}

impl BasePoseSpec {
    /// Parses `udp://127.0.0.1:PORT` (a loopback IP address, no name: nothing is looked
    /// up; port 0 takes a free one) or `ros2:/tf`.
    pub fn parse(text: &str) -> Result<Self, BasePoseError> {
        let err = |message: String| BasePoseError::Spec {
            given: text.to_owned(),
            message,
        };
        if let Some(topic) = text.strip_prefix("ros2:") {
            if topic.is_empty() {
                return Err(err("expected ros2:/TOPIC, e.g. ros2:/tf".into()));
            }
            return Ok(Self::Ros2(topic.to_owned()));
        }
        let Some(rest) = text.strip_prefix("udp://") else {
            return Err(err("expected udp://127.0.0.1:PORT or ros2:/tf".into()));
        };
        let addr: SocketAddr = match rest.parse() {
            Ok(a) => a,
            Err(_) => {
                let host = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
                return Err(err(if host.parse::<IpAddr>().is_err() && !host.is_empty() {
                    format!(
                        "{host:?} is a name: give a loopback IP address (udp://127.0.0.1:PORT); nothing is looked up"
                    )
                } else {
                    "expected udp://IP:PORT with a loopback IP address and a port number".into()
                }));
            }
        };
        if !addr.ip().is_loopback() {
            return Err(err(format!(
                "{} is not a loopback address: the base-pose stream is read on this machine only (127.0.0.1 or ::1)",
                addr.ip()
            )));
        }
        Ok(Self::Udp(addr))
    }
}

/// Words of the slot: t, w, x, y, z, gx, gy, gz, arrival (ns since the slot's epoch).
const WORDS: usize = 9;

struct Slot {
    sequence: AtomicU64,
    words: [AtomicU64; WORDS],
    epoch: Instant,
}

/// The writing end of the slot (one thread: not `Clone`).
struct PoseWriter {
    slot: Arc<Slot>,
}

impl PoseWriter {
    fn write(&mut self, pose: &BasePose) {
        let arrival = pose.arrival.saturating_duration_since(self.slot.epoch).as_nanos() as u64;
        let q = pose.orientation;
        let values = [
            pose.t.to_bits(),
            q.w.to_bits(),
            q.x.to_bits(),
            q.y.to_bits(),
            q.z.to_bits(),
            pose.gravity.x.to_bits(),
            pose.gravity.y.to_bits(),
            pose.gravity.z.to_bits(),
            arrival,
        ];
        let s = self.slot.sequence.load(Ordering::Relaxed);
        self.slot.sequence.store(s.wrapping_add(1), Ordering::Relaxed);
        fence(Ordering::Release);
        for (w, v) in self.slot.words.iter().zip(values) {
            w.store(v, Ordering::Relaxed);
        }
        self.slot.sequence.store(s.wrapping_add(2), Ordering::Release);
    }
}

/// What a base-pose reader has counted (atomics: read by the daemon while it runs).
#[derive(Debug, Default)]
pub struct PoseCounters {
    /// Orientations received (datagrams, or transforms of the base frame).
    pub received: AtomicU64,
    /// Orientations written into the slot.
    pub accepted: AtomicU64,
    /// Orientations refused (see [`PoseRejection`]).
    pub rejected: AtomicU64,
}

/// The counts at the end of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PoseCounts {
    /// Orientations received.
    pub received: u64,
    /// Orientations used (written into the slot).
    pub accepted: u64,
    /// Orientations refused.
    pub rejected: u64,
}

/// Messages of the reader thread, printed by the daemon's reporting thread.
pub type PoseMessages = ArrayQueue<String>;

/// The reader thread's end: checks each orientation and writes the good ones into the slot.
pub struct PoseInput {
    writer: PoseWriter,
    counters: Arc<PoseCounters>,
    messages: Arc<PoseMessages>,
    last_said: Option<Instant>,
    first: bool,
}

impl PoseInput {
    /// One orientation `[w, x, y, z]` at sender time `t`, arrived at `arrival`: checked, then
    /// written into the slot (the newest holds), else counted and said.
    pub fn offer(&mut self, t: f64, wxyz: [f64; 4], arrival: Instant) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        match check(t, wxyz) {
            Ok((t, q)) => self.accept(t, q, arrival),
            Err(e) => self.reject(&e),
        }
    }

    /// A checked unit quaternion.
    fn accept(&mut self, t: f64, q: DQuat, arrival: Instant) {
        let gravity = gravity_in_base(q);
        self.writer.write(&BasePose {
            t,
            orientation: q,
            gravity,
            arrival,
        });
        if self.first {
            self.first = false;
            self.say(format!(
                "first base pose (t = {t}): orientation [{}, {}, {}, {}], gravity in the base frame {gravity} m/s²",
                q.w, q.x, q.y, q.z
            ));
        }
        self.counters.accepted.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a refused message and says why (the first, then at most once a second).
    pub fn reject(&mut self, why: &dyn std::fmt::Display) {
        let n = self.counters.rejected.fetch_add(1, Ordering::Relaxed) + 1;
        if self.last_said.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            self.last_said = Some(Instant::now());
            self.say(format!("base pose rejected ({n} so far): {why}"));
        }
    }

    /// Counts a message received and parses it as a datagram of the UDP stream.
    pub fn datagram(&mut self, bytes: &[u8], arrival: Instant) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        match parse_datagram(bytes) {
            Ok((t, q)) => self.accept(t, q, arrival),
            Err(e) => self.reject(&e),
        }
    }

    /// A message for the log (the oldest is dropped when nobody reads them).
    pub fn say(&self, message: String) {
        self.messages.force_push(message);
    }
}

/// The estimating thread's end of a base-pose stream (and the reader thread it owns).
pub struct BasePoseStream {
    slot: Arc<Slot>,
    sequence: u64,
    last: Option<BasePose>,
    counters: Arc<PoseCounters>,
    messages: Arc<PoseMessages>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    describe: String,
    udp: Option<SocketAddr>,
}

impl BasePoseStream {
    /// A stream with no reader yet, and the input its reader writes to; start the reader
    /// thread with the input, and hand it (and its stop flag, [`BasePoseStream::stop_flag`])
    /// back with [`BasePoseStream::with_thread`].
    pub fn new(describe: impl Into<String>) -> (Self, PoseInput) {
        let slot = Arc::new(Slot {
            sequence: AtomicU64::new(0),
            words: std::array::from_fn(|_| AtomicU64::new(0)),
            epoch: Instant::now(),
        });
        let counters = Arc::new(PoseCounters::default());
        let messages = Arc::new(ArrayQueue::new(64));
        let input = PoseInput {
            writer: PoseWriter {
                slot: Arc::clone(&slot),
            },
            counters: Arc::clone(&counters),
            messages: Arc::clone(&messages),
            last_said: None,
            first: true,
        };
        (
            Self {
                slot,
                sequence: 0,
                last: None,
                counters,
                messages,
                stop: Arc::new(AtomicBool::new(false)),
                thread: None,
                describe: describe.into(),
                udp: None,
            },
            input,
        )
    }

    /// The flag that tells the reader thread to end (set by [`BasePoseStream::finish`]).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Keeps the reader thread, to join it at the end.
    pub fn with_thread(mut self, thread: JoinHandle<()>) -> Self {
        self.thread = Some(thread);
        self
    }

    /// Binds `address` (a loopback address; port 0: a free one) and reads its datagrams
    /// on a thread of its own.
    pub fn udp(address: SocketAddr) -> Result<Self, BasePoseError> {
        if !address.ip().is_loopback() {
            return Err(BasePoseError::Spec {
                given: format!("udp://{address}"),
                message: "not a loopback address: the base-pose stream is read on this machine only".into(),
            });
        }
        let socket_err = |e: std::io::Error| BasePoseError::Socket {
            address,
            message: e.to_string(),
        };
        let socket = UdpSocket::bind(address).map_err(socket_err)?;
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .map_err(socket_err)?;
        let bound = socket.local_addr().map_err(socket_err)?;
        let (mut stream, mut input) = Self::new(format!("base poses on udp://{bound}"));
        stream.udp = Some(bound);
        let stop = stream.stop_flag();
        let thread = thread::Builder::new()
            .name("rodshape-base-pose".into())
            .spawn(move || {
                // A datagram is at most a few hundred bytes; a longer one is cut and refused.
                let mut buf = [0u8; 2048];
                while !stop.load(Ordering::Acquire) {
                    match socket.recv(&mut buf) {
                        Ok(n) => input.datagram(&buf[..n], Instant::now()),
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock
                                    | std::io::ErrorKind::TimedOut
                                    | std::io::ErrorKind::Interrupted
                            ) => {}
                        Err(e) => {
                            input.say(format!("base pose socket: {e}"));
                            thread::sleep(Duration::from_millis(50));
                        }
                    }
                }
            })
            .map_err(|e| BasePoseError::Thread(e.to_string()))?;
        Ok(stream.with_thread(thread))
    }

    /// What it reads, for messages ("base poses on udp://127.0.0.1:PORT").
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The UDP address bound, when the stream is UDP (port 0 given: the one taken).
    pub fn udp_address(&self) -> Option<SocketAddr> {
        self.udp
    }

    /// The newest orientation, or `None` before the first. Never waits, never allocates:
    /// a write in progress leaves the one read before.
    pub fn newest(&mut self) -> Option<BasePose> {
        let s1 = self.slot.sequence.load(Ordering::Acquire);
        if s1 == self.sequence || s1 & 1 == 1 {
            return self.last;
        }
        let mut v = [0u64; WORDS];
        for (o, w) in v.iter_mut().zip(&self.slot.words) {
            *o = w.load(Ordering::Relaxed);
        }
        fence(Ordering::Acquire);
        if self.slot.sequence.load(Ordering::Relaxed) != s1 {
            return self.last;
        }
        let f = |i: usize| f64::from_bits(v[i]);
        self.sequence = s1;
        self.last = Some(BasePose {
            t: f(0),
            orientation: DQuat::from_xyzw(f(2), f(3), f(4), f(1)),
            gravity: DVec3::new(f(5), f(6), f(7)),
            arrival: self.slot.epoch + Duration::from_nanos(v[8]),
        });
        self.last
    }

    /// The reader's messages not yet taken (for the log).
    pub fn messages(&self) -> &PoseMessages {
        &self.messages
    }

    /// The reader's message queue, shared (the daemon's reporting thread prints from it).
    pub fn message_queue(&self) -> Arc<PoseMessages> {
        Arc::clone(&self.messages)
    }

    /// The reader's counters, shared (the status line reads them while it runs).
    pub fn counters(&self) -> Arc<PoseCounters> {
        Arc::clone(&self.counters)
    }

    /// The counts so far.
    pub fn counts(&self) -> PoseCounts {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        PoseCounts {
            received: load(&self.counters.received),
            accepted: load(&self.counters.accepted),
            rejected: load(&self.counters.rejected),
        }
    }

    /// Stops the reader thread and returns the final counts.
    pub fn finish(&mut self) -> PoseCounts {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.counts()
    }
}

impl Drop for BasePoseStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

impl std::fmt::Debug for BasePoseStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BasePoseStream")
            .field("describe", &self.describe)
            .field("counts", &self.counts())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_are_checked() {
        let (t, q) = parse_datagram(br#"{"t": 1.5, "orientation": [1, 0, 0, 0], "frame": "flange"}"#).unwrap();
        assert_eq!((t, q), (1.5, DQuat::IDENTITY));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let text = format!(r#"{{"t":0,"orientation":[{h},0,{h},0]}}"#);
        let (_, q) = parse_datagram(text.as_bytes()).unwrap();
        // A quarter turn about y: the world's -z is the base's +x.
        assert!((gravity_in_base(q) - DVec3::new(9.81, 0.0, 0.0)).length() < 1e-14);
        for (bad, says) in [
            (&br#"{"t":0,"orientation":[1,0,0]}"#[..], "not {"),
            (br#"{"orientation":[1,0,0,0]}"#, "missing field `t`"),
            (br#"{"t":0,"orientation":[NaN,0,0,0]}"#, "NaN"),
            (br#"{"t":0,"orientation":[1,0,0,0.1]}"#, "|q| = 1.004988"),
            (br#"{"t":0,"orientation":[0,0,0,0]}"#, "|q| = 0.000000"),
            (b"\xff\x00", "not {"),
        ] {
            let e = parse_datagram(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        assert!(check(f64::INFINITY, [1.0, 0.0, 0.0, 0.0]).is_err());
        // Within the tolerance: normalised.
        let (_, q) = check(0.0, [1.0005, 0.0, 0.0, 0.0]).unwrap();
        assert!((q.length() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn specs_are_loopback_addresses_or_ros2_topics() {
        assert_eq!(
            BasePoseSpec::parse("udp://127.0.0.1:9870").unwrap(),
            BasePoseSpec::Udp("127.0.0.1:9870".parse().unwrap())
        );
        assert_eq!(
            BasePoseSpec::parse("udp://[::1]:9870").unwrap(),
            BasePoseSpec::Udp("[::1]:9870".parse().unwrap())
        );
        assert_eq!(
            BasePoseSpec::parse("ros2:/tf").unwrap(),
            BasePoseSpec::Ros2("/tf".into())
        );
        for (bad, says) in [
            ("udp://localhost:9870", "is a name"),
            ("udp://robot.local:9870", "is a name"),
            ("udp://192.168.1.4:9870", "not a loopback address"),
            ("udp://0.0.0.0:9870", "not a loopback address"),
            ("udp://127.0.0.1", "a port number"),
            ("tcp://127.0.0.1:1", "expected udp://"),
            ("ros2:", "ros2:/TOPIC"),
        ] {
            let e = BasePoseSpec::parse(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    /// The slot never hands out a torn pose: a writer thread writes poses whose every
    /// word follows from one counter, the reader checks each one it takes.
    #[test]
    fn the_slot_is_never_torn() {
        let (mut stream, mut input) = BasePoseStream::new("test");
        let stop = stream.stop_flag();
        let writer = thread::spawn(move || {
            let mut k = 0u64;
            while !stop.load(Ordering::Acquire) {
                k += 1;
                let c = k as f64;
                input.writer.write(&BasePose {
                    t: c,
                    orientation: DQuat::from_xyzw(c + 1.0, c + 2.0, c + 3.0, c),
                    gravity: DVec3::new(c + 4.0, c + 5.0, c + 6.0),
                    arrival: Instant::now(),
                });
            }
            k
        });
        let (mut seen, mut last) = (0u64, 0.0);
        let t0 = Instant::now();
        // At least 200 ms and more than 10 poses taken: on a loaded machine the reader may
        // find the writer mid-write for a long while (it then keeps the pose before), and
        // how soon it takes ten is the scheduler's, not the slot's (up to 30 s).
        while t0.elapsed() < Duration::from_millis(200) || (seen <= 10 && t0.elapsed() < Duration::from_secs(30)) {
            if let Some(p) = stream.newest() {
                let c = p.t;
                assert_eq!(
                    [p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z],
                    [c, c + 1.0, c + 2.0, c + 3.0]
                );
                assert_eq!(p.gravity, DVec3::new(c + 4.0, c + 5.0, c + 6.0));
                assert!(c >= last, "the newest never goes back");
                if c > last {
                    seen += 1;
                }
                last = c;
            }
        }
        stream.stop.store(true, Ordering::Release);
        let written = writer.join().unwrap();
        assert!(seen > 10 && written > seen, "{seen} of {written}");
    }

    #[test]
    fn the_udp_reader_takes_good_datagrams_and_counts_the_rest() {
        let mut stream = BasePoseStream::udp("127.0.0.1:0".parse().unwrap()).unwrap();
        let to = stream.udp_address().unwrap();
        assert!(stream.newest().is_none());
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(br#"{"t":1,"orientation":[1,0,0,0.5]}"#, to).unwrap();
        tx.send_to(b"hello", to).unwrap();
        let before = Instant::now();
        tx.send_to(br#"{"t":2,"orientation":[0,1,0,0]}"#, to).unwrap();
        let t0 = Instant::now();
        while stream.counts().received < 3 && t0.elapsed() < Duration::from_secs(5) {
            thread::sleep(Duration::from_millis(1));
        }
        let p = stream.newest().unwrap();
        assert_eq!(p.t, 2.0);
        // Half a turn about x: gravity points up in the base frame.
        assert!((p.gravity - DVec3::new(0.0, 0.0, 9.81)).length() < 1e-14);
        assert!(p.arrival >= before);
        assert_eq!(
            stream.finish(),
            PoseCounts {
                received: 3,
                accepted: 1,
                rejected: 2
            }
        );
        let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
        assert!(said.iter().any(|m| m.contains("rejected (1 so far)")), "{said:?}");
        assert!(
            BasePoseStream::udp("10.0.0.1:9".parse().unwrap())
                .unwrap_err()
                .to_string()
                .contains("loopback")
        );
    }
}
