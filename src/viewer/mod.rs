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
//! at once ([`MAX_CLIENTS_PER_ADDRESS`] from one address); past that a new client takes
//! the place of one that has read nothing for [`STALE_AFTER`] (every stream is pinged
//! each [`PING_EVERY`]).

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;

use tungstenite::{Message, Utf8Bytes, WebSocket};

pub(crate) mod access;
pub(crate) mod server;
mod tap;
mod update;

pub use access::{
    FOXGLOVE_APP_ORIGINS, MAX_TOKEN_LEN, MIN_TOKEN_LEN, ViewerAddress, ViewerToken, allowed_origin, token_required,
};
pub use server::{
    MAX_CLIENTS, MAX_CLIENTS_PER_ADDRESS, MAX_HEAD, MAX_PENDING, MAX_PENDING_PER_CLIENT, PING_EVERY, REQUEST_TIMEOUT,
    STALE_AFTER, ViewerCounts,
};
pub use tap::{ViewerSink, ViewerTap};
pub use update::ViewerUpdate;

use crate::output::{Clock, ShapeRecord, flags};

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

/// The newest frame's JSON, for the browsers' threads.
#[derive(Default)]
pub(crate) struct Latest {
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
            let _ = free.push(Box::new(ViewerUpdate::with_capacity(max_points)));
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
            actuators: false,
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
            .spawn(move || server::accept(&listener, &shared, "rodshape-viewer-client"));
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
    slot: &ArrayQueue<Box<ViewerUpdate>>,
    free: &ArrayQueue<Box<ViewerUpdate>>,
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
/// being sent is skipped for the newest. Pings every [`PING_EVERY`] and reads what the
/// client sends (its pongs: the sign that it reads). Ends on a write error, when the
/// client closes, or at stop.
fn stream_frames(
    mut ws: WebSocket<TcpStream>,
    stop: &AtomicBool,
    latest: &Latest,
    hello: &str,
    occupant: &server::Occupant,
) {
    if ws.send(Message::text(hello)).is_err() {
        return;
    }
    let mut sent = 0u64;
    let mut pinged = Instant::now();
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
        if let Some((n, text)) = next {
            sent = n;
            if ws.send(Message::Text(text)).is_err() {
                return;
            }
        }
        // Keeps idle connections alive, finds closed ones, and asks for the pong that
        // shows the client reads.
        if pinged.elapsed() >= PING_EVERY {
            pinged = Instant::now();
            if ws.send(Message::Ping(Default::default())).is_err() {
                return;
            }
        }
        if !read_available(&mut ws, occupant) {
            return;
        }
    }
    let _ = ws.close(None);
    let _ = ws.flush();
}

/// Reads what the client has sent without waiting (each message a sign that it reads);
/// false when the connection is closed or failed.
fn read_available(ws: &mut WebSocket<TcpStream>, occupant: &server::Occupant) -> bool {
    if ws.get_mut().set_nonblocking(true).is_err() {
        return false;
    }
    let open = loop {
        match ws.read() {
            Ok(_) => occupant.saw_read(),
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => break true,
            Err(_) => break false,
        }
    };
    ws.get_mut().set_nonblocking(false).is_ok() && open
}
#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn frame_json_parses_back_exactly() {
        let mut f = ViewerUpdate::with_capacity(3);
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
