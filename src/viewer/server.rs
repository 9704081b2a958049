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
//!   streams), [`MAX_CLIENTS_PER_ADDRESS`] from one address; past that, a new client
//!   takes the place of the one (of its address, or of all) that has read nothing for
//!   longest, if that is [`STALE_AFTER`] or more (a stream pings its client every
//!   [`PING_EVERY`]; a client that reads answers); else `503`;
//! - an accept that fails (out of descriptors) is logged, counted, and retried after a
//!   pause: the listener lives as long as the server.
//!
//! The same door serves the viewer and the Foxglove WebSocket server's front
//! (`crate::foxglove`): what is let in and how it is served is a [`Door`].

use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use tungstenite::WebSocket;
use tungstenite::protocol::{Role, WebSocketConfig};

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

/// Time a stream may go without reading anything from its client before a newer
/// client may take its place (when the limits are reached).
pub const STALE_AFTER: Duration = Duration::from_secs(5);

/// A stream pings its client this often (a client that reads answers with a pong).
pub const PING_EVERY: Duration = Duration::from_secs(1);

/// Time a write to a browser may block before the connection is dropped.
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// Pause after an accept that failed (out of descriptors: the listener stays readable).
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

/// At most one warning of failed accepts in this time (the rest are counted).
const ACCEPT_WARN_EVERY: Duration = Duration::from_secs(10);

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
    /// Streams closed for a newer client because they had read nothing for [`STALE_AFTER`].
    pub stale_closed: u64,
    /// Accepts that failed (out of descriptors and the like), each followed by a pause.
    pub accept_errors: u64,
}

#[derive(Default)]
pub(crate) struct Counters {
    pub(crate) pages: AtomicU64,
    pub(crate) streams: AtomicU64,
    refused: AtomicU64,
    timed_out: AtomicU64,
    evicted: AtomicU64,
    busy: AtomicU64,
    stale_closed: AtomicU64,
    accept_errors: AtomicU64,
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
            stale_closed: g(&self.stale_closed),
            accept_errors: g(&self.accept_errors),
        }
    }

    pub(crate) fn add(c: &AtomicU64) {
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

/// One connection being served: its client, and when it last showed that it reads.
pub(crate) struct Occupant {
    client: IpAddr,
    epoch: Instant,
    /// Milliseconds from `epoch` to the last sign that the client reads.
    last_read_ms: AtomicU64,
    /// Whether a newer client may take its place once it is stale.
    evictable: bool,
    /// The connection, to close it when its place is taken.
    connection: Mutex<Option<TcpStream>>,
}

impl Occupant {
    /// Records that the client read (it answered, or sent, something).
    pub(crate) fn saw_read(&self) {
        let ms = self.epoch.elapsed().as_millis() as u64;
        self.last_read_ms.fetch_max(ms, Ordering::Relaxed);
    }

    /// Time since the last sign that the client reads.
    fn quiet_for(&self, now: Instant) -> Duration {
        let last = self.epoch + Duration::from_millis(self.last_read_ms.load(Ordering::Relaxed));
        now.saturating_duration_since(last)
    }
}

/// Connections being served, within the limits.
struct Active {
    occupants: Mutex<Vec<Arc<Occupant>>>,
}

/// One connection's place; dropping it frees the place.
struct Place {
    active: Arc<Active>,
    occupant: Arc<Occupant>,
}

impl Active {
    /// A place for a connection of `client`: within the limits, or taken from the stale
    /// one (of `client` when it is at its limit, else of all) that has read nothing for
    /// longest (closed, counted in `stale_closed`); `None` when there is none.
    fn enter(
        self: &Arc<Self>,
        client: IpAddr,
        stream: &TcpStream,
        evictable: bool,
        counters: &Counters,
    ) -> Option<Place> {
        let mut m = self.occupants.lock().ok()?;
        let mine = m.iter().filter(|o| o.client == client).count();
        if m.len() >= MAX_CLIENTS || mine >= MAX_CLIENTS_PER_ADDRESS {
            let now = Instant::now();
            let victim = m
                .iter()
                .enumerate()
                .filter(|(_, o)| mine < MAX_CLIENTS_PER_ADDRESS || o.client == client)
                .filter(|(_, o)| o.evictable && o.quiet_for(now) >= STALE_AFTER)
                .max_by_key(|(_, o)| o.quiet_for(now))
                .map(|(i, _)| i)?;
            let old = m.swap_remove(victim);
            if let Some(s) = old.connection.lock().ok().and_then(|mut c| c.take()) {
                let _ = s.shutdown(Shutdown::Both);
            }
            Counters::add(&counters.stale_closed);
        }
        let epoch = Instant::now();
        let occupant = Arc::new(Occupant {
            client,
            epoch,
            last_read_ms: AtomicU64::new(0),
            evictable,
            connection: Mutex::new(stream.try_clone().ok()),
        });
        m.push(Arc::clone(&occupant));
        Some(Place {
            active: Arc::clone(self),
            occupant,
        })
    }
}

impl Active {
    /// Shuts down every connection served.
    fn shut_down_all(&self) {
        if let Ok(m) = self.occupants.lock() {
            for o in m.iter() {
                if let Some(s) = o.connection.lock().ok().and_then(|mut c| c.take()) {
                    let _ = s.shutdown(Shutdown::Both);
                }
            }
        }
    }
}

impl Drop for Place {
    fn drop(&mut self) {
        if let Ok(mut m) = self.active.occupants.lock() {
            m.retain(|o| !Arc::ptr_eq(o, &self.occupant));
        }
    }
}

/// A connection whose request is being read.
struct Incoming {
    stream: TcpStream,
    client: IpAddr,
    head: Vec<u8>,
}

/// What a server behind the accepting thread lets in, and how it serves it.
pub(crate) trait Door: Send + Sync + 'static {
    /// Set when the server stops.
    fn stop(&self) -> &AtomicBool;
    /// What was done with the connections.
    fn counters(&self) -> &Counters;
    /// The decision on a complete request head.
    fn route(&self, r: &Request) -> Route;
    /// Whether a newer client may take the place of one of these that is stale.
    fn evictable(&self) -> bool;
    /// What a client turned away for the limits is told.
    fn busy_message(&self) -> String;
    /// Serves a connection let in, on its own thread: `head` is its request head, `rest`
    /// the bytes read after it.
    fn serve(&self, stream: TcpStream, route: Route, head: &[u8], rest: Vec<u8>, occupant: &Occupant);
    /// Called when the accepting thread stops, before it joins the serving threads.
    fn stopping(&self) {}
    /// Whether the connections still served are shut down at stop (serving threads that
    /// do not look at the stop flag end so).
    fn shut_down_at_stop(&self) -> bool {
        false
    }
}

/// The viewer's door: its page and its stream of frames.
pub(crate) struct Shared {
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) latest: Arc<Latest>,
    pub(crate) counters: Arc<Counters>,
    pub(crate) hello: String,
    pub(crate) served: Served,
    pub(crate) bound: SocketAddr,
    pub(crate) token: Option<ViewerToken>,
}

impl Door for Shared {
    fn stop(&self) -> &AtomicBool {
        &self.stop
    }

    fn counters(&self) -> &Counters {
        &self.counters
    }

    fn route(&self, r: &Request) -> Route {
        route(r, &self.served, self.bound, self.token.as_ref())
    }

    fn evictable(&self) -> bool {
        true
    }

    fn busy_message(&self) -> String {
        format!(
            "too many viewers: at most {MAX_CLIENTS} at once, {MAX_CLIENTS_PER_ADDRESS} from one address, \
             each reading (a client that reads nothing for {} s gives its place to a new one)",
            STALE_AFTER.as_secs()
        )
    }

    fn serve(&self, stream: TcpStream, route: Route, _head: &[u8], rest: Vec<u8>, occupant: &Occupant) {
        serve(stream, route, rest, self, occupant);
    }

    fn stopping(&self) {
        self.latest.changed.notify_all();
    }
}

/// Writes a short answer and closes; never blocks (the stream is non-blocking and
/// the answer fits in a fresh socket's buffer; what does not fit is dropped).
pub(crate) fn answer(mut stream: TcpStream, status: &str, message: &str) {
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
/// thread for each one served, until the door's `stop`.
pub(crate) fn accept<D: Door>(listener: &TcpListener, door: &Arc<D>, thread_name: &str) {
    let mut acceptor = Acceptor {
        listener,
        door,
        thread_name,
        active: Arc::new(Active {
            occupants: Mutex::new(Vec::with_capacity(MAX_CLIENTS)),
        }),
        waiting: Waiting::new(MAX_PENDING_PER_CLIENT, MAX_PENDING),
        handles: Vec::new(),
        fds: Vec::with_capacity(MAX_PENDING + 1),
        buf: [0u8; 4096],
        accept_errors: AcceptErrors::default(),
    };
    while !door.stop().load(Ordering::Acquire) {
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
    door.stopping();
    if door.shut_down_at_stop() {
        acceptor.active.shut_down_all();
    }
    for h in acceptor.handles {
        let _ = h.join();
    }
}

/// Failed accepts since the last warning.
#[derive(Default)]
struct AcceptErrors {
    since_warning: u64,
    warned: Option<Instant>,
}

impl AcceptErrors {
    /// Counts a failed accept; warns on the first and then at most every [`ACCEPT_WARN_EVERY`].
    fn note(&mut self, e: &std::io::Error, local: Option<SocketAddr>, counters: &Counters) {
        Counters::add(&counters.accept_errors);
        self.since_warning += 1;
        if self.warned.is_none_or(|t| t.elapsed() >= ACCEPT_WARN_EVERY) {
            let at = local.map_or_else(String::new, |a| format!(" on {a}"));
            log::warn!(
                "cannot accept a connection{at}: {e} ({} time(s) since the last warning); retrying every {} ms",
                self.since_warning,
                ACCEPT_BACKOFF.as_millis()
            );
            self.since_warning = 0;
            self.warned = Some(Instant::now());
        }
    }
}

/// What the accepting thread keeps from one turn to the next.
struct Acceptor<'a, D: Door> {
    listener: &'a TcpListener,
    door: &'a Arc<D>,
    thread_name: &'a str,
    active: Arc<Active>,
    /// The connections whose request is being read, oldest first.
    waiting: Waiting<Incoming>,
    /// The threads serving connections let in.
    handles: Vec<JoinHandle<()>>,
    /// The listener's descriptor, then each waiting connection's, in `waiting`'s order.
    fds: Vec<libc::pollfd>,
    buf: [u8; 4096],
    accept_errors: AcceptErrors,
}

impl<D: Door> Acceptor<'_, D> {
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
                        if let Some(h) = dispatch(c, end, self.door, &self.active, self.thread_name) {
                            self.handles.push(h);
                        }
                    }
                }
                (false, None) => {
                    self.waiting.remove(i);
                }
                (true, None) if c.head.len() > MAX_HEAD => {
                    if let Some(c) = self.waiting.remove(i) {
                        Counters::add(&self.door.counters().refused);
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
                        Counters::add(&self.door.counters().evicted);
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
                // wait a little rather than spin, and go on.
                Err(e) => {
                    self.accept_errors
                        .note(&e, self.listener.local_addr().ok(), self.door.counters());
                    thread::sleep(ACCEPT_BACKOFF);
                    break;
                }
            }
        }
    }

    /// Answers and closes the requests not complete within [`REQUEST_TIMEOUT`].
    fn time_out_requests(&mut self) {
        let cutoff = Instant::now().checked_sub(REQUEST_TIMEOUT);
        while let Some(c) = cutoff.and_then(|t| self.waiting.pop_older(t)) {
            Counters::add(&self.door.counters().timed_out);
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
fn dispatch<D: Door>(
    c: Incoming,
    end: usize,
    door: &Arc<D>,
    active: &Arc<Active>,
    thread_name: &str,
) -> Option<JoinHandle<()>> {
    let Incoming {
        stream,
        client,
        mut head,
    } = c;
    let route = match Request::parse(&head[..end]) {
        Some(r) => door.route(&r),
        None => Route::Refuse("400 Bad Request", "not an HTTP/1.1 request".into()),
    };
    if let Route::Refuse(status, message) = &route {
        Counters::add(&door.counters().refused);
        answer(stream, status, message);
        return None;
    }
    let Some(place) = active.enter(client, &stream, door.evictable(), door.counters()) else {
        Counters::add(&door.counters().busy);
        answer(stream, "503 Service Unavailable", &door.busy_message());
        return None;
    };
    // Bytes after the head (a WebSocket client may send right after its request).
    let rest = head.split_off(end);
    let door = Arc::clone(door);
    thread::Builder::new()
        .name(thread_name.into())
        .spawn(move || {
            door.serve(stream, route, &head, rest, &place.occupant);
            drop(place);
        })
        .ok()
}

/// The most bytes of a message a viewer's client may send (it has nothing to send but
/// pongs and a close).
const MAX_CLIENT_MESSAGE: usize = 4096;

/// One connection let in: the page, or the WebSocket stream of frames.
fn serve(mut stream: TcpStream, route: Route, rest: Vec<u8>, shared: &Shared, occupant: &Occupant) {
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
                let config = WebSocketConfig::default()
                    .max_message_size(Some(MAX_CLIENT_MESSAGE))
                    .max_frame_size(Some(MAX_CLIENT_MESSAGE));
                stream_frames(
                    WebSocket::from_partially_read(stream, rest, Role::Server, Some(config)),
                    &shared.stop,
                    &shared.latest,
                    &shared.hello,
                    occupant,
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
