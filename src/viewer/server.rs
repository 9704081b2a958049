//! The viewer's HTTP side: one thread accepts connections and reads their requests
//! (all of them at once, with `poll`), so that a slow client holds no thread; a
//! request complete and let in ([`super::access::route`]) gets a thread of its own
//! for the page or the WebSocket stream.
//!
//! Limits, each to keep one client from denying the others:
//! - a request must be complete within [`REQUEST_TIMEOUT`] of its connection (else
//!   `408 Request Timeout`, closed), and within [`MAX_HEAD`] bytes;
//! - at most [`MAX_PENDING`] incomplete requests are held, [`MAX_PENDING_PER_CLIENT`]
//!   from one client address: a new connection past either closes the oldest one
//!   waiting (of that client, or of all), so a client that sends its request at
//!   once is always read;
//! - at most [`MAX_CLIENTS`] connections served at once (pages being sent and
//!   streams), [`MAX_CLIENTS_PER_ADDRESS`] from one address; past that `503`.

use std::collections::{HashMap, VecDeque};
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use tungstenite::WebSocket;
use tungstenite::protocol::Role;

use super::access::{Request, Route, Served, ViewerToken, route};
use super::{Latest, PAGE, stream_frames};

/// Time a client has to send its whole request head.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(5);

/// Most bytes of a request head.
pub const MAX_HEAD: usize = 16 * 1024;

/// Incomplete requests held at once at most.
pub const MAX_PENDING: usize = 64;

/// Incomplete requests held at once from one client address at most.
pub const MAX_PENDING_PER_CLIENT: usize = 8;

/// Connections served at once at most (pages being sent and streams).
pub const MAX_CLIENTS: usize = 16;

/// Connections served at once from one client address at most.
pub const MAX_CLIENTS_PER_ADDRESS: usize = 8;

/// Time a write to a browser may block before the connection is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// Longest wait of the accepting thread between looks at the stop flag.
const TICK: Duration = Duration::from_millis(100);

/// What the viewer did with the connections it was offered, so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct ViewerCounts {
    /// Pages sent.
    pub pages: u64,
    /// WebSocket streams opened.
    pub streams: u64,
    /// Requests refused (Host, Origin, token, method, path, malformed).
    pub refused: u64,
    /// Connections closed because their request was not complete in time.
    pub timed_out: u64,
    /// Incomplete requests closed for a newer connection (a client, or all, at its limit).
    pub evicted: u64,
    /// Requests turned away because as many clients were being served as allowed.
    pub busy: u64,
}

#[derive(Default)]
pub(crate) struct Counters {
    pages: AtomicU64,
    streams: AtomicU64,
    refused: AtomicU64,
    timed_out: AtomicU64,
    evicted: AtomicU64,
    busy: AtomicU64,
}

impl Counters {
    pub(crate) fn snapshot(&self) -> ViewerCounts {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ViewerCounts {
            pages: g(&self.pages),
            streams: g(&self.streams),
            refused: g(&self.refused),
            timed_out: g(&self.timed_out),
            evicted: g(&self.evicted),
            busy: g(&self.busy),
        }
    }

    fn add(c: &AtomicU64) {
        c.fetch_add(1, Ordering::Relaxed);
    }
}

/// The client a connection counts against: its address (an IPv4-mapped IPv6
/// address as the IPv4 one).
fn client(peer: SocketAddr) -> IpAddr {
    peer.ip().to_canonical()
}

/// Items waiting, oldest first, with at most `per_client` of one client and `total` in all.
pub(crate) struct Waiting<T> {
    entries: VecDeque<(IpAddr, Instant, T)>,
    per_client: usize,
    total: usize,
}

impl<T> Waiting<T> {
    pub(crate) fn new(per_client: usize, total: usize) -> Self {
        Self {
            entries: VecDeque::with_capacity(total),
            per_client: per_client.max(1),
            total: total.max(1),
        }
    }

    /// Adds `item`; returns the one it displaced (the client's oldest when the client is
    /// at its limit, else the oldest of all when all are), if any.
    pub(crate) fn admit(&mut self, client: IpAddr, since: Instant, item: T) -> Option<T> {
        let mine = self.entries.iter().filter(|e| e.0 == client).count();
        let evict = if mine >= self.per_client {
            self.entries.iter().position(|e| e.0 == client)
        } else if self.entries.len() >= self.total {
            Some(0)
        } else {
            None
        };
        let out = evict.and_then(|i| self.entries.remove(i)).map(|e| e.2);
        self.entries.push_back((client, since, item));
        out
    }

    /// Takes out the oldest item if it came at or before `cutoff`.
    pub(crate) fn pop_older(&mut self, cutoff: Instant) -> Option<T> {
        match self.entries.front() {
            Some(e) if e.1 <= cutoff => self.entries.pop_front().map(|e| e.2),
            _ => None,
        }
    }

    /// When the oldest item came.
    pub(crate) fn oldest(&self) -> Option<Instant> {
        self.entries.front().map(|e| e.1)
    }

    pub(crate) fn len(&self) -> usize {
        self.entries.len()
    }

    pub(crate) fn get_mut(&mut self, i: usize) -> Option<&mut T> {
        self.entries.get_mut(i).map(|e| &mut e.2)
    }

    pub(crate) fn remove(&mut self, i: usize) -> Option<T> {
        self.entries.remove(i).map(|e| e.2)
    }

    pub(crate) fn iter(&self) -> impl Iterator<Item = &T> {
        self.entries.iter().map(|e| &e.2)
    }
}

/// Connections being served, by client address, within the limits.
struct Active {
    by_client: Mutex<HashMap<IpAddr, usize>>,
}

/// One connection being served; dropping it frees its place.
struct Place {
    active: Arc<Active>,
    client: IpAddr,
}

impl Active {
    fn enter(self: &Arc<Self>, client: IpAddr) -> Option<Place> {
        let mut m = self.by_client.lock().ok()?;
        let total: usize = m.values().sum();
        let mine = m.get(&client).copied().unwrap_or(0);
        if total >= MAX_CLIENTS || mine >= MAX_CLIENTS_PER_ADDRESS {
            return None;
        }
        *m.entry(client).or_default() += 1;
        Some(Place {
            active: Arc::clone(self),
            client,
        })
    }
}

impl Drop for Place {
    fn drop(&mut self) {
        if let Ok(mut m) = self.active.by_client.lock() {
            if let Some(n) = m.get_mut(&self.client) {
                *n -= 1;
                if *n == 0 {
                    m.remove(&self.client);
                }
            }
        }
    }
}

/// A connection whose request is being read.
struct Incoming {
    stream: TcpStream,
    client: IpAddr,
    head: Vec<u8>,
}

/// What the accepting thread shares with the threads it starts.
pub(crate) struct Shared {
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) latest: Arc<Latest>,
    pub(crate) counters: Arc<Counters>,
    pub(crate) hello: String,
    pub(crate) served: Served,
    pub(crate) bound: SocketAddr,
    pub(crate) token: Option<ViewerToken>,
}

/// Writes a short answer and closes; never blocks (the stream is non-blocking and
/// the answer fits in a fresh socket's buffer; what does not fit is dropped).
fn answer(mut stream: TcpStream, status: &str, message: &str) {
    let _ = stream.set_nonblocking(true);
    let body = format!("{message}\n");
    let text = format!(
        "HTTP/1.1 {status}\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = stream.write_all(text.as_bytes());
    let _ = stream.shutdown(Shutdown::Write);
}

/// The accepting thread: reads requests without blocking on any client, starts a
/// thread for each one served, until `stop`.
pub(crate) fn accept(listener: &TcpListener, shared: &Arc<Shared>) {
    let mut acceptor = Acceptor {
        listener,
        shared,
        active: Arc::new(Active {
            by_client: Mutex::new(HashMap::new()),
        }),
        waiting: Waiting::new(MAX_PENDING_PER_CLIENT, MAX_PENDING),
        handles: Vec::new(),
        fds: Vec::with_capacity(MAX_PENDING + 1),
        buf: [0u8; 4096],
    };
    while !shared.stop.load(Ordering::Acquire) {
        if !acceptor.poll() {
            // EINTR: look again.
            continue;
        }
        acceptor.read_requests();
        if acceptor.fds[0].revents != 0 {
            acceptor.accept_connections();
        }
        acceptor.time_out_requests();
    }
    shared.latest.changed.notify_all();
    for h in acceptor.handles {
        let _ = h.join();
    }
}

/// What the accepting thread keeps from one turn to the next.
struct Acceptor<'a> {
    listener: &'a TcpListener,
    shared: &'a Arc<Shared>,
    active: Arc<Active>,
    /// The connections whose request is being read, oldest first.
    waiting: Waiting<Incoming>,
    /// The threads serving connections let in.
    handles: Vec<JoinHandle<()>>,
    /// The listener's descriptor, then each waiting connection's, in `waiting`'s order.
    fds: Vec<libc::pollfd>,
    buf: [u8; 4096],
}

impl Acceptor<'_> {
    /// Waits for the listener or a waiting connection to be readable, at most a [`TICK`]
    /// and no later than the oldest request's deadline; false when interrupted.
    fn poll(&mut self) -> bool {
        let fds = &mut self.fds;
        fds.clear();
        fds.push(libc::pollfd {
            fd: self.listener.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        });
        fds.extend(self.waiting.iter().map(|c| libc::pollfd {
            fd: c.stream.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        }));
        let now = Instant::now();
        let wait = self
            .waiting
            .oldest()
            .map_or(TICK, |t| (t + REQUEST_TIMEOUT).saturating_duration_since(now).min(TICK));
        // At least 1 ms: a deadline a fraction of a millisecond away is met on the next turn.
        let wait_ms = wait.as_millis().clamp(1, TICK.as_millis()) as libc::c_int;
        // SAFETY: `fds` is a valid, initialised array of `fds.len()` pollfd structs
        // whose descriptors stay open for the call (owned by `listener` and `waiting`).
        let ready = unsafe { libc::poll(fds.as_mut_ptr(), fds.len() as libc::nfds_t, wait_ms) };
        ready >= 0
    }

    /// Reads the requests with data (or a hang-up), newest first so that indices stay
    /// valid: a complete one is dispatched, a closed or too long one dropped.
    fn read_requests(&mut self) {
        for i in (0..self.waiting.len()).rev() {
            if self.fds[i + 1].revents == 0 {
                continue;
            }
            let Some(c) = self.waiting.get_mut(i) else { continue };
            let before = c.head.len();
            let open = read_available(c, &mut self.buf);
            let end = head_end(&c.head, before);
            match (open, end) {
                (_, Some(end)) => {
                    if let Some(c) = self.waiting.remove(i) {
                        self.handles.retain(|h| !h.is_finished());
                        if let Some(h) = dispatch(c, end, self.shared, &self.active) {
                            self.handles.push(h);
                        }
                    }
                }
                (false, None) => {
                    self.waiting.remove(i);
                }
                (true, None) if c.head.len() > MAX_HEAD => {
                    if let Some(c) = self.waiting.remove(i) {
                        Counters::add(&self.shared.counters.refused);
                        answer(
                            c.stream,
                            "431 Request Header Fields Too Large",
                            &format!("a request head is at most {MAX_HEAD} bytes"),
                        );
                    }
                }
                (true, None) => {}
            }
        }
    }

    /// Takes the new connections off the listener into `waiting`; past its limits the
    /// oldest waiting one is closed for it.
    fn accept_connections(&mut self) {
        loop {
            match self.listener.accept() {
                Ok((stream, peer)) => {
                    if stream.set_nonblocking(true).is_err() {
                        continue;
                    }
                    let c = Incoming {
                        stream,
                        client: client(peer),
                        head: Vec::new(),
                    };
                    if let Some(old) = self.waiting.admit(c.client, Instant::now(), c) {
                        Counters::add(&self.shared.counters.evicted);
                        answer(
                            old.stream,
                            "503 Service Unavailable",
                            "closed for a newer connection: too many incomplete requests",
                        );
                    }
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // Out of descriptors and the like: the listener stays readable, so
                // wait a little rather than spin.
                Err(_) => {
                    thread::sleep(Duration::from_millis(20));
                    break;
                }
            }
        }
    }

    /// Answers and closes the requests not complete within [`REQUEST_TIMEOUT`].
    fn time_out_requests(&mut self) {
        let cutoff = Instant::now().checked_sub(REQUEST_TIMEOUT);
        while let Some(c) = cutoff.and_then(|t| self.waiting.pop_older(t)) {
            Counters::add(&self.shared.counters.timed_out);
            answer(
                c.stream,
                "408 Request Timeout",
                &format!("a request must be complete within {} s", REQUEST_TIMEOUT.as_secs()),
            );
        }
    }
}

/// Appends what the connection has to read to its head, until it would block or the head
/// is past [`MAX_HEAD`]; false when the connection is closed or failed.
fn read_available(c: &mut Incoming, buf: &mut [u8]) -> bool {
    loop {
        match c.stream.read(buf) {
            Ok(0) => return false,
            Ok(n) => {
                c.head.extend_from_slice(&buf[..n]);
                if c.head.len() > MAX_HEAD {
                    return true;
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => return true,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => return false,
        }
    }
}

/// The end of the head (past its blank line), looked for only where the bytes read after
/// the first `before` can make one.
fn head_end(head: &[u8], before: usize) -> Option<usize> {
    let from = before.saturating_sub(3);
    head[from..]
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .map(|p| from + p + 4)
}

/// A complete request (its head is `c.head[..end]`): refused here, or served by a new thread.
fn dispatch(c: Incoming, end: usize, shared: &Arc<Shared>, active: &Arc<Active>) -> Option<JoinHandle<()>> {
    let Incoming {
        stream,
        client,
        mut head,
    } = c;
    let route = match Request::parse(&head[..end]) {
        Some(r) => route(&r, &shared.served, shared.bound, shared.token.as_ref()),
        None => Route::Refuse("400 Bad Request", "not an HTTP/1.1 request".into()),
    };
    if let Route::Refuse(status, message) = &route {
        Counters::add(&shared.counters.refused);
        answer(stream, status, message);
        return None;
    }
    let Some(place) = active.enter(client) else {
        Counters::add(&shared.counters.busy);
        answer(
            stream,
            "503 Service Unavailable",
            &format!("too many viewers: at most {MAX_CLIENTS} at once, {MAX_CLIENTS_PER_ADDRESS} from one address"),
        );
        return None;
    };
    // Bytes after the head (a WebSocket client may send right after its request).
    let rest = head.split_off(end);
    let shared = Arc::clone(shared);
    thread::Builder::new()
        .name("rodshape-viewer-client".into())
        .spawn(move || {
            let _place = place;
            serve(stream, route, rest, &shared);
        })
        .ok()
}

/// One connection let in: the page, or the WebSocket stream of frames.
fn serve(mut stream: TcpStream, route: Route, rest: Vec<u8>, shared: &Shared) {
    let configured = stream
        .set_nonblocking(false)
        .and_then(|_| stream.set_write_timeout(Some(WRITE_TIMEOUT)))
        .and_then(|_| stream.set_nodelay(true));
    if configured.is_err() {
        return;
    }
    match route {
        Route::Page => {
            Counters::add(&shared.counters.pages);
            let sent = write!(
                stream,
                "HTTP/1.1 200 OK\r\nContent-Type: text/html; charset=utf-8\r\nContent-Length: {}\r\n\
                 Cache-Control: no-store\r\nReferrer-Policy: no-referrer\r\nX-Frame-Options: DENY\r\n\
                 Connection: close\r\n\r\n",
                PAGE.len()
            )
            .and_then(|_| stream.write_all(PAGE.as_bytes()))
            .and_then(|_| stream.flush());
            if sent.is_ok() {
                let _ = stream.shutdown(Shutdown::Write);
            }
        }
        Route::Stream(key) => {
            let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
            let upgraded = write!(
                stream,
                "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Accept: {accept}\r\n\r\n"
            )
            .and_then(|_| stream.flush());
            if upgraded.is_ok() {
                Counters::add(&shared.counters.streams);
                stream_frames(
                    WebSocket::from_partially_read(stream, rest, Role::Server, None),
                    &shared.stop,
                    &shared.latest,
                    &shared.hello,
                );
            }
        }
        Route::Refuse(..) => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_client_at_its_limit_displaces_its_own_oldest() {
        let t = Instant::now();
        let (a, b): (IpAddr, IpAddr) = ("10.0.0.1".parse().unwrap(), "10.0.0.2".parse().unwrap());
        let mut w = Waiting::new(2, 3);
        assert_eq!(w.admit(a, t, 1), None);
        assert_eq!(w.admit(b, t, 2), None);
        assert_eq!(w.admit(a, t, 3), None);
        // a holds 2: its oldest (1) goes, b's stays.
        assert_eq!(w.admit(a, t, 4), Some(1));
        assert_eq!(w.iter().copied().collect::<Vec<_>>(), [2, 3, 4]);
        // All 3 held: a new client displaces the oldest of all.
        let c: IpAddr = "10.0.0.3".parse().unwrap();
        assert_eq!(w.admit(c, t, 5), Some(2));
        assert_eq!(w.iter().copied().collect::<Vec<_>>(), [3, 4, 5]);
    }

    #[test]
    fn the_oldest_times_out_first() {
        let t = Instant::now();
        let a: IpAddr = "10.0.0.1".parse().unwrap();
        let mut w = Waiting::new(8, 8);
        for i in 0..4u64 {
            w.admit(a, t + Duration::from_secs(i), i);
        }
        assert_eq!(w.oldest(), Some(t));
        let cutoff = t + Duration::from_millis(1500);
        let mut out = Vec::new();
        while let Some(i) = w.pop_older(cutoff) {
            out.push(i);
        }
        assert_eq!(out, [0, 1]);
        assert_eq!(w.len(), 2);
        assert_eq!(w.remove(1), Some(3));
        assert_eq!(w.get_mut(0).copied(), Some(2));
    }
}
