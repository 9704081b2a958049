//! The live viewer: one self-contained page (embedded in the binary) that draws
//! the published shapes in 3-D from a WebSocket stream (`rodshape run --viewer`).
//!
//! It runs off the real-time path. The publisher thread offers the newest
//! estimate, decimated to [`VIEWER_HZ`], through [`ViewerTap`]: a single
//! lock-free slot with a small pool of preallocated frames. When the viewer is
//! behind, the offer replaces the unsent frame (or is dropped when no frame is
//! free); the publisher never waits. The viewer's own threads turn frames into
//! JSON and send them to each browser; a slow browser only misses frames.
//!
//! ```text
//! publisher ──offer──► slot(1) ──► viewer thread (JSON) ──► latest ──► one thread per browser
//! ```
//!
//! Only the viewer's own page is let in: a request must name a Host the viewer
//! serves, a WebSocket from a browser must come from the viewer's own origin, and a
//! viewer off loopback asks for a token (`?token=...`, [`token_required`]). One
//! thread reads every request at once, so a slow client holds no thread: a request
//! must be complete within [`REQUEST_TIMEOUT`], a client holds at most
//! [`MAX_PENDING_PER_CLIENT`] incomplete ones, and at most [`MAX_CLIENTS`] are served
//! at once ([`MAX_CLIENTS_PER_ADDRESS`] from one address).

use std::fmt::Write as _;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use glam::{DMat3, DVec3};
use tungstenite::{Message, Utf8Bytes, WebSocket};

mod access;
mod server;

pub use access::{MAX_TOKEN_LEN, MIN_TOKEN_LEN, ViewerAddress, ViewerToken, token_required};
pub use server::{
    MAX_CLIENTS, MAX_CLIENTS_PER_ADDRESS, MAX_HEAD, MAX_PENDING, MAX_PENDING_PER_CLIENT, REQUEST_TIMEOUT, ViewerCounts,
};

use crate::daemon::output::{Clock, Estimate, flags};

/// The page, embedded in the binary: plain JavaScript on a 2-D canvas, no external fetch.
pub const PAGE: &str = include_str!("../../assets/viewer.html");

/// Frames a second sent to the browsers at most.
pub const VIEWER_HZ: f64 = 60.0;

/// Frames in the pool between the publisher and the viewer thread.
const FRAME_POOL: usize = 3;

/// Points of a true shape sent at most (a fine reference shape is thinned).
const MAX_TRUE_POINTS: usize = 256;

/// Why the viewer could not start.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ViewerError {
    /// The address is not `HOST:PORT`, or HOST does not resolve.
    #[error("viewer address {address:?}: {message} (expected HOST:PORT, e.g. 127.0.0.1:8080 or localhost:8080)")]
    BadAddress {
        /// What was given.
        address: String,
        /// Why it was refused.
        message: String,
    },
    /// The address could not be bound.
    #[error("cannot serve the viewer on {address}: {message}")]
    Bind {
        /// The address.
        address: String,
        /// The system's message.
        message: String,
    },
    /// The token is not one the viewer can take, or none could be generated.
    #[error("viewer token: {0}")]
    BadToken(String),
    /// A thread could not be started.
    #[error("cannot start the viewer's {0} thread")]
    Thread(&'static str),
}

/// What the page shows beside the stream, sent once per connection.
#[derive(Clone, Debug)]
pub struct ViewerInfo {
    /// Rod length, m (sets the page's scale).
    pub rod_length: f64,
    /// The source, for the title.
    pub source: String,
    /// Per-sample compute budget, ns.
    pub budget_ns: f64,
}

/// One frame for the page: an estimate and the counters of the overlay.
#[derive(Clone, Debug)]
pub struct ViewerFrame {
    /// Sample sequence number.
    pub seq: u64,
    /// Host time of the sample, Unix s.
    pub host_time: f64,
    /// Base wrench `fx, fy, fz, mx, my, mz`, N and N·m.
    pub wrench: [f64; 6],
    /// Scheme name.
    pub scheme: &'static str,
    /// Segments.
    pub segments: usize,
    /// Compute time of this estimate, ns.
    pub compute_ns: u64,
    /// Largest compute time since the previous frame, ns.
    pub compute_max_ns: u64,
    /// Estimates published a second, over the time since the previous frame.
    pub rate_hz: f64,
    /// Deadline misses so far.
    pub misses: u64,
    /// This estimate missed its deadline.
    pub deadline_miss: bool,
    /// Estimated positions p_0..p_n, m, base frame.
    pub positions: Vec<DVec3>,
    /// Tip frame.
    pub tip_rotation: DMat3,
    /// For a simulated source, the true shape (empty when not known).
    pub true_positions: Vec<DVec3>,
    /// For a simulated source, the true tip.
    pub true_tip: Option<DVec3>,
}

impl ViewerFrame {
    fn with_capacity(points: usize) -> Self {
        Self {
            seq: 0,
            host_time: 0.0,
            wrench: [0.0; 6],
            scheme: "",
            segments: 0,
            compute_ns: 0,
            compute_max_ns: 0,
            rate_hz: 0.0,
            misses: 0,
            deadline_miss: false,
            positions: Vec::with_capacity(points),
            tip_rotation: DMat3::IDENTITY,
            true_positions: Vec::with_capacity(MAX_TRUE_POINTS + 1),
            true_tip: None,
        }
    }

    /// The frame as the page's JSON message (numbers parse back to the same f64).
    pub fn write_json(&self, out: &mut String) {
        out.clear();
        let _ = write!(
            out,
            "{{\"type\":\"frame\",\"seq\":{},\"host_time\":{:?},\"wrench\":[",
            self.seq, self.host_time
        );
        for (i, v) in self.wrench.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            let _ = write!(out, "{v:?}");
        }
        let _ = write!(
            out,
            "],\"scheme\":\"{}\",\"segments\":{},\"compute_ns\":{},\"compute_max_ns\":{},\"rate_hz\":{:?},\"misses\":{},\"deadline_miss\":{},\"positions\":",
            self.scheme,
            self.segments,
            self.compute_ns,
            self.compute_max_ns,
            self.rate_hz,
            self.misses,
            self.deadline_miss
        );
        push_points(out, &self.positions);
        out.push_str(",\"tip\":{\"position\":");
        push_vec(out, self.positions.last().copied().unwrap_or(DVec3::ZERO));
        // Columns: the tip frame's x, y, z axes in base coordinates.
        out.push_str(",\"axes\":[");
        for (i, c) in [
            self.tip_rotation.x_axis,
            self.tip_rotation.y_axis,
            self.tip_rotation.z_axis,
        ]
        .into_iter()
        .enumerate()
        {
            if i > 0 {
                out.push(',');
            }
            push_vec(out, c);
        }
        out.push_str("]}");
        if !self.true_positions.is_empty() {
            out.push_str(",\"true_positions\":");
            push_points(out, &self.true_positions);
        }
        if let Some(t) = self.true_tip {
            out.push_str(",\"true_tip\":");
            push_vec(out, t);
        }
        out.push('}');
    }
}

use crate::daemon::output::push_vec;

fn push_points(out: &mut String, points: &[DVec3]) {
    out.push('[');
    for (i, p) in points.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_vec(out, *p);
    }
    out.push(']');
}

/// The publisher's end: offers the newest estimate, never waits.
pub struct ViewerTap {
    slot: Arc<ArrayQueue<Box<ViewerFrame>>>,
    free: Arc<ArrayQueue<Box<ViewerFrame>>>,
    viewer: thread::Thread,
    clock: Clock,
    last: Option<Instant>,
    /// Sequence number of the last frame offered.
    last_seq: Option<u64>,
}

impl ViewerTap {
    /// Hands the estimate (and the true shape of its sample, if known) to the viewer
    /// thread; replaces an unsent frame, or drops this one when the viewer holds every frame.
    pub fn offer(&mut self, e: &Estimate, true_shape: Option<&[DVec3]>, misses: u64) {
        let now = e.sample.host_time;
        let window = self.last.map(|t| now.saturating_duration_since(t).as_secs_f64());
        let samples = self.last_seq.map_or(0, |s| e.sample.sequence.saturating_sub(s));
        self.last = Some(now);
        self.last_seq = Some(e.sample.sequence);
        let Some(mut f) = self.free.pop() else {
            return;
        };
        f.seq = e.sample.sequence;
        f.host_time = self.clock.unix(now);
        f.wrench = e.sample.wrench.to_array();
        f.scheme = e.scheme.name();
        f.segments = e.segments;
        f.compute_ns = e.compute_ns;
        f.compute_max_ns = e.compute_ns;
        f.rate_hz = match window {
            Some(w) if w > 0.0 => samples as f64 / w,
            _ => 0.0,
        };
        f.misses = misses;
        f.deadline_miss = e.flags & flags::DEADLINE_MISS != 0;
        f.positions.clear();
        f.positions.extend_from_slice(&e.positions);
        f.tip_rotation = e.tip_rotation;
        f.true_positions.clear();
        if let Some(shape) = true_shape.filter(|s| !s.is_empty()) {
            let stride = shape.len().div_ceil(MAX_TRUE_POINTS).max(1);
            f.true_positions.extend(shape.iter().step_by(stride));
            if (shape.len() - 1) % stride != 0 {
                f.true_positions.extend(shape.last());
            }
        }
        f.true_tip = e.true_tip;
        if let Some(old) = self.slot.force_push(f) {
            let _ = self.free.push(old);
        }
        self.viewer.unpark();
    }
}

/// The newest frame's JSON, for the browsers' threads.
#[derive(Default)]
struct Latest {
    frame: Mutex<(u64, Option<Utf8Bytes>)>,
    changed: Condvar,
}

/// The running viewer: its address and threads. Dropping it stops them.
pub struct Viewer {
    address: SocketAddr,
    token: Option<ViewerToken>,
    generated: bool,
    stop: Arc<AtomicBool>,
    tap: Option<ViewerTap>,
    threads: Vec<JoinHandle<()>>,
    latest: Arc<Latest>,
    counters: Arc<server::Counters>,
}

impl Viewer {
    /// Resolves `address` (`HOST:PORT`), binds it and starts serving the page; frames
    /// come through [`Viewer::take_tap`]. `max_points` is the most points of an
    /// estimate. Off loopback a token is generated ([`Viewer::start_with_token`]).
    pub fn start(address: &str, info: ViewerInfo, max_points: usize) -> Result<Self, ViewerError> {
        Self::start_with_token(&ViewerAddress::resolve(address)?, None, info, max_points)
    }

    /// [`Viewer::start`] on an address resolved once, serving only requests that
    /// present `token`; with `None`, a viewer bound to an address that is not loopback
    /// ([`token_required`]) generates one (see [`Viewer::token`], [`Viewer::url`]).
    pub fn start_with_token(
        address: &ViewerAddress,
        token: Option<ViewerToken>,
        info: ViewerInfo,
        max_points: usize,
    ) -> Result<Self, ViewerError> {
        let bind_error = |message: String| ViewerError::Bind {
            address: address.given().to_owned(),
            message,
        };
        let mut last = None;
        let mut listener = None;
        for candidate in address.candidates() {
            match TcpListener::bind(candidate) {
                Ok(l) => {
                    listener = Some(l);
                    break;
                }
                Err(e) => last = Some(e),
            }
        }
        let listener =
            listener.ok_or_else(|| bind_error(last.map_or_else(|| "no address".into(), |e| e.to_string())))?;
        let bound = listener.local_addr().map_err(|e| bind_error(e.to_string()))?;
        listener.set_nonblocking(true).map_err(|e| bind_error(e.to_string()))?;
        let (token, generated) = choose_token(&bound, token)?;
        let stop = Arc::new(AtomicBool::new(false));
        let latest = Arc::new(Latest::default());
        let counters = Arc::new(server::Counters::default());
        let slot = Arc::new(ArrayQueue::new(1));
        let free = Arc::new(ArrayQueue::new(FRAME_POOL));
        for _ in 0..FRAME_POOL {
            let _ = free.push(Box::new(ViewerFrame::with_capacity(max_points)));
        }

        let distributor = {
            let (stop, latest, slot, free) = (
                Arc::clone(&stop),
                Arc::clone(&latest),
                Arc::clone(&slot),
                Arc::clone(&free),
            );
            thread::Builder::new()
                .name("rodshape-viewer".into())
                .spawn(move || distribute(&stop, &latest, &slot, &free))
                .map_err(|_| ViewerError::Thread("viewer"))?
        };
        let tap = ViewerTap {
            slot,
            free,
            viewer: distributor.thread().clone(),
            clock: Clock::new(),
            last: None,
            last_seq: None,
        };
        let shared = Arc::new(server::Shared {
            stop: Arc::clone(&stop),
            latest: Arc::clone(&latest),
            counters: Arc::clone(&counters),
            hello: hello_json(&info),
            served: address.served(bound),
            bound,
            token: token.clone(),
        });
        let acceptor = thread::Builder::new()
            .name("rodshape-viewer-accept".into())
            .spawn(move || server::accept(&listener, &shared));
        let acceptor = match acceptor {
            Ok(a) => a,
            Err(_) => {
                stop.store(true, Ordering::Release);
                distributor.thread().unpark();
                let _ = distributor.join();
                return Err(ViewerError::Thread("viewer accept"));
            }
        };
        Ok(Self {
            address: bound,
            token,
            generated,
            stop,
            tap: Some(tap),
            threads: vec![distributor, acceptor],
            latest,
            counters,
        })
    }

    /// The address served (with the port the system chose for port 0).
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The token a request must present, if any.
    pub fn token(&self) -> Option<&ViewerToken> {
        self.token.as_ref()
    }

    /// Whether the token was generated here (none was given and the address is not loopback).
    pub fn token_generated(&self) -> bool {
        self.generated
    }

    /// The URL to open: `http://ADDRESS/`, with `?token=...` when a token is asked for.
    pub fn url(&self) -> String {
        access::url(self.address, self.token.as_ref())
    }

    /// What the viewer did with the connections so far.
    pub fn counts(&self) -> ViewerCounts {
        self.counters.snapshot()
    }

    /// The publisher's end (once).
    pub fn take_tap(&mut self) -> Option<ViewerTap> {
        self.tap.take()
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        self.latest.changed.notify_all();
        for t in self.threads.drain(..) {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// The token a viewer bound to `bound` asks for: the one given; else, off loopback
/// ([`token_required`]), a generated one (then `true`); else none.
fn choose_token(bound: &SocketAddr, given: Option<ViewerToken>) -> Result<(Option<ViewerToken>, bool), ViewerError> {
    Ok(match given {
        Some(t) => (Some(t), false),
        None if token_required(bound) => (Some(ViewerToken::generate()?), true),
        None => (None, false),
    })
}

fn hello_json(info: &ViewerInfo) -> String {
    serde_json::json!({
        "type": "hello",
        "rod_length": info.rod_length,
        "source": info.source,
        "budget_ns": info.budget_ns,
        "viewer_hz": VIEWER_HZ,
    })
    .to_string()
}

/// The viewer thread: frames out of the slot, JSON into `latest`.
fn distribute(
    stop: &AtomicBool,
    latest: &Latest,
    slot: &ArrayQueue<Box<ViewerFrame>>,
    free: &ArrayQueue<Box<ViewerFrame>>,
) {
    let mut json = String::with_capacity(16 * 1024);
    let mut n = 0u64;
    while !stop.load(Ordering::Acquire) {
        let Some(frame) = slot.pop() else {
            thread::park_timeout(Duration::from_millis(100));
            continue;
        };
        frame.write_json(&mut json);
        let _ = free.push(frame);
        n += 1;
        let text = Utf8Bytes::from(json.clone());
        if let Ok(mut l) = latest.frame.lock() {
            *l = (n, Some(text));
        }
        latest.changed.notify_all();
    }
}

/// Sends the hello, then each newer frame; a frame published while this one was
/// being sent is skipped for the newest. Ends on a write error or at stop.
fn stream_frames(mut ws: WebSocket<TcpStream>, stop: &AtomicBool, latest: &Latest, hello: &str) {
    if ws.send(Message::text(hello)).is_err() {
        return;
    }
    let mut sent = 0u64;
    while !stop.load(Ordering::Acquire) {
        let next = {
            let Ok(guard) = latest.frame.lock() else {
                return;
            };
            let Ok((guard, _)) = latest
                .changed
                .wait_timeout_while(guard, Duration::from_millis(500), |(n, _)| {
                    *n == sent && !stop.load(Ordering::Acquire)
                })
            else {
                return;
            };
            match &*guard {
                (n, Some(text)) if *n != sent => Some((*n, text.clone())),
                _ => None,
            }
        };
        let result = match next {
            Some((n, text)) => {
                sent = n;
                ws.send(Message::Text(text))
            }
            // Keeps idle connections alive and finds closed ones.
            None => ws.send(Message::Ping(Default::default())),
        };
        if result.is_err() {
            return;
        }
    }
    let _ = ws.close(None);
    let _ = ws.flush();
}

/// The daemon's viewer sink: offers estimates (decimated to [`VIEWER_HZ`] by the
/// daemon) to the viewer's thread, never waiting.
pub struct ViewerSink {
    tap: ViewerTap,
}

impl ViewerSink {
    /// The sink over a viewer's tap.
    pub fn new(tap: ViewerTap) -> Self {
        Self { tap }
    }
}

impl crate::daemon::Sink for ViewerSink {
    fn name(&self) -> &str {
        "viewer"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        Some(VIEWER_HZ)
    }

    fn wants_true_shape(&self) -> bool {
        true
    }

    fn estimate(&mut self, e: &Estimate) -> Result<(), crate::daemon::SinkError> {
        let truth = (!e.true_positions.is_empty()).then_some(e.true_positions.as_slice());
        self.tap.offer(e, truth, e.misses);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_json_parses_back_exactly() {
        let mut f = ViewerFrame::with_capacity(3);
        f.seq = 7;
        f.scheme = "rk4";
        f.positions.extend([DVec3::ZERO, DVec3::new(0.1, 1.0 / 3.0, -2e-9)]);
        f.true_positions.extend([DVec3::ZERO, DVec3::new(0.1, 0.3, 0.0)]);
        f.true_tip = Some(DVec3::new(0.1, 0.3, 0.0));
        let mut s = String::new();
        f.write_json(&mut s);
        let v: serde_json::Value = serde_json::from_str(&s).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["tip"]["position"][1].as_f64().unwrap(), 1.0 / 3.0);
        assert_eq!(v["tip"]["axes"][0][0].as_f64().unwrap(), 1.0);
        assert_eq!(v["true_positions"].as_array().unwrap().len(), 2);
    }

    #[test]
    fn off_loopback_a_token_is_generated_unless_given() {
        let addr = |s: &str| s.parse::<SocketAddr>().unwrap();
        for open in ["127.0.0.1:8080", "[::1]:8080"] {
            assert!(matches!(choose_token(&addr(open), None), Ok((None, false))), "{open}");
        }
        for guarded in ["0.0.0.0:8080", "192.168.1.20:8080", "[::]:8080"] {
            let (token, generated) = choose_token(&addr(guarded), None).unwrap();
            assert!(token.is_some() && generated, "{guarded}");
            assert_eq!(
                access::url(addr(guarded), token.as_ref()),
                format!("http://{guarded}/?token={}", token.unwrap().as_str())
            );
        }
        let given = ViewerToken::new("my-own-token-0123").unwrap();
        for any in ["127.0.0.1:8080", "0.0.0.0:8080"] {
            let (token, generated) = choose_token(&addr(any), Some(given.clone())).unwrap();
            assert_eq!((token.as_ref(), generated), (Some(&given), false), "{any}");
        }
    }

    #[test]
    fn serves_the_page_and_a_404() {
        let info = ViewerInfo {
            rod_length: 1.0,
            source: "test".into(),
            budget_ns: 1e5,
        };
        let viewer = Viewer::start("127.0.0.1:0", info, 33).unwrap();
        assert!(viewer.token().is_none(), "loopback asks for no token");
        assert_eq!(viewer.url(), format!("http://{}/", viewer.address()));
        let get = |path: &str| {
            use std::io::{Read, Write};
            let mut s = TcpStream::connect(viewer.address()).unwrap();
            write!(s, "GET {path} HTTP/1.1\r\nHost: {}\r\n\r\n", viewer.address()).unwrap();
            let mut out = String::new();
            s.read_to_string(&mut out).unwrap();
            out
        };
        let page = get("/");
        assert!(page.starts_with("HTTP/1.1 200"), "{page}");
        assert!(page.contains("<canvas"));
        assert!(get("/nothing").starts_with("HTTP/1.1 404"));
        let counts = viewer.counts();
        assert_eq!((counts.pages, counts.refused), (1, 1), "{counts:?}");
    }
}
