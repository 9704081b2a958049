//! The Foxglove server's front: the public port is the viewer's door
//! (`crate::viewer::server`), which reads each request head, lets in only a Host the
//! server serves and a browser page of the Foxglove app or an origin the user named
//! (`crate::viewer::access`, [`route_foxglove`]), keeps the viewer's limits on
//! connections, and survives failed accepts; a connection let in is spliced, head and
//! all, to the SDK's server on a loopback port of its own.
//!
//! Why a front: the SDK (0.30) accepts every handshake (no hook sees its Origin or
//! Host) and its accept loop ends for good at the first failed accept (out of
//! descriptors). Its own port is on a random address of 127.0.0.0/8 and a random port
//! (a web page cannot guess it; a local process that finds it is a native client, which
//! the front lets in anyway); if it ever stops accepting, it is started again.

use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, Ipv4Addr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::Duration;

use foxglove::{Context, WebSocketServerHandle};

use crate::viewer::access::{Request, Route, Served, route_foxglove};
use crate::viewer::server::{self, Counters, Door, Occupant};
use crate::viewer::{MAX_CLIENTS, MAX_CLIENTS_PER_ADDRESS, ViewerCounts};

/// Time a write to a Foxglove client may block (it does not read) before it is closed.
pub const CLIENT_WRITE_TIMEOUT: Duration = Duration::from_secs(5);

/// Time to connect to the SDK's own port.
const INNER_CONNECT_TIMEOUT: Duration = Duration::from_secs(2);

/// Time the SDK's server has to answer a handshake passed on to it.
const INNER_ANSWER_TIMEOUT: Duration = Duration::from_secs(5);

/// The SDK's server, on its own loopback port.
struct Inner {
    address: SocketAddr,
    server: Option<WebSocketServerHandle>,
}

/// What the front lets in and where it splices it to.
pub(crate) struct Front {
    stop: AtomicBool,
    counters: Counters,
    served: Served,
    bound: SocketAddr,
    allowed: Vec<String>,
    context: Arc<Context>,
    name: String,
    inner: Mutex<Inner>,
    restarts: AtomicU64,
}

/// A random address of 127.0.0.0/8 (not 127.0.0.1, nor the broadcast address), from
/// `/dev/urandom`; 127.0.0.1 when there is none.
fn random_loopback() -> IpAddr {
    let mut b = [0u8; 3];
    let read = std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut b));
    match (read, b) {
        (Err(_), _) | (_, [0, 0, 0 | 1] | [255, 255, 255]) => IpAddr::V4(Ipv4Addr::LOCALHOST),
        (Ok(()), [x, y, z]) => IpAddr::V4(Ipv4Addr::new(127, x, y, z)),
    }
}

/// Starts the SDK's server on a random loopback address (127.0.0.1 where that cannot be
/// bound) and any free port.
fn start_inner(context: &Arc<Context>, name: &str) -> Result<Inner, String> {
    let mut last = String::new();
    for ip in [random_loopback(), IpAddr::V4(Ipv4Addr::LOCALHOST)] {
        match context
            .websocket_server()
            .name(name.to_owned())
            .bind(ip.to_string(), 0)
            .start_blocking()
        {
            Ok(server) => {
                return Ok(Inner {
                    address: SocketAddr::new(ip, server.port()),
                    server: Some(server),
                });
            }
            Err(e) => last = e.to_string(),
        }
    }
    Err(last)
}

impl Front {
    /// The SDK's server started on `context`, behind a front on `listener`.
    pub(crate) fn start(
        listener: &TcpListener,
        context: Arc<Context>,
        name: String,
        allowed: Vec<String>,
    ) -> Result<Arc<Self>, String> {
        let bound = listener.local_addr().map_err(|e| e.to_string())?;
        listener.set_nonblocking(true).map_err(|e| e.to_string())?;
        let inner = start_inner(&context, &name)?;
        Ok(Arc::new(Self {
            stop: AtomicBool::new(false),
            counters: Counters::default(),
            served: Served::new(None, bound),
            bound,
            allowed,
            context,
            name,
            inner: Mutex::new(inner),
            restarts: AtomicU64::new(0),
        }))
    }

    /// Starts the accepting thread on `listener`.
    pub(crate) fn spawn(self: &Arc<Self>, listener: TcpListener) -> std::io::Result<JoinHandle<()>> {
        let front = Arc::clone(self);
        thread::Builder::new()
            .name("rodshape-foxglove-front".into())
            .spawn(move || server::accept(&listener, &front, "rodshape-foxglove-client"))
    }

    /// Stops the SDK's server (its clients' connections close, and so their splices),
    /// then the accepting thread (`thread`).
    pub(crate) fn stop(&self, thread: JoinHandle<()>) {
        if let Some(server) = self.inner.lock().ok().and_then(|mut i| i.server.take()) {
            server.stop().detach_all();
        }
        self.stop.store(true, Ordering::Release);
        let _ = thread.join();
    }

    /// What was done with the connections so far.
    pub(crate) fn counts(&self) -> ViewerCounts {
        self.counters.snapshot()
    }

    /// Times the SDK's server was started again after it stopped accepting.
    pub(crate) fn restarts(&self) -> u64 {
        self.restarts.load(Ordering::Relaxed)
    }

    /// A connection to the SDK's server; when its port refuses (its accept loop ended),
    /// the server is started again on a new port, once per call.
    fn connect_inner(&self) -> Result<TcpStream, String> {
        let address = self.inner.lock().map_err(|_| "poisoned".to_owned())?.address;
        match TcpStream::connect_timeout(&address, INNER_CONNECT_TIMEOUT) {
            Ok(s) => return Ok(s),
            Err(e) if e.kind() != ErrorKind::ConnectionRefused => return Err(e.to_string()),
            Err(_) => {}
        }
        let address = {
            let mut inner = self.inner.lock().map_err(|_| "poisoned".to_owned())?;
            if inner.address == address && !self.stop.load(Ordering::Acquire) {
                log::warn!("the Foxglove SDK's server on {address} stopped accepting connections: starting it again");
                if let Some(old) = inner.server.take() {
                    old.stop().detach_all();
                }
                *inner = start_inner(&self.context, &self.name)?;
                self.restarts.fetch_add(1, Ordering::Relaxed);
            }
            inner.address
        };
        TcpStream::connect_timeout(&address, INNER_CONNECT_TIMEOUT).map_err(|e| e.to_string())
    }
}

/// Copies `from` into `to` until either ends, then shuts both down (which ends the copy
/// the other way).
fn pump(mut from: TcpStream, mut to: TcpStream) {
    let mut buf = [0u8; 16 * 1024];
    loop {
        match from.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                if to.write_all(&buf[..n]).is_err() {
                    break;
                }
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(_) => break,
        }
    }
    let _ = from.shutdown(Shutdown::Both);
    let _ = to.shutdown(Shutdown::Both);
}

impl Door for Front {
    fn stop(&self) -> &AtomicBool {
        &self.stop
    }

    fn counters(&self) -> &Counters {
        &self.counters
    }

    fn route(&self, r: &Request) -> Route {
        route_foxglove(r, &self.served, self.bound, &self.allowed)
    }

    fn evictable(&self) -> bool {
        // A splice does not know whether its client reads; one that does not is closed
        // by CLIENT_WRITE_TIMEOUT once the SDK has something for it.
        false
    }

    fn shut_down_at_stop(&self) -> bool {
        true
    }

    fn busy_message(&self) -> String {
        format!("too many Foxglove clients: at most {MAX_CLIENTS} at once, {MAX_CLIENTS_PER_ADDRESS} from one address")
    }

    fn serve(&self, client: TcpStream, _route: Route, head: &[u8], rest: Vec<u8>, _occupant: &Occupant) {
        let inner = match self.connect_inner() {
            Ok(s) => s,
            Err(e) => {
                log::warn!("Foxglove: cannot reach the SDK's server for a client: {e}");
                server::answer(
                    client,
                    "503 Service Unavailable",
                    &format!("the Foxglove server is not reachable: {e}"),
                );
                return;
            }
        };
        let ready = client
            .set_nonblocking(false)
            .and_then(|_| client.set_write_timeout(Some(CLIENT_WRITE_TIMEOUT)))
            .and_then(|_| client.set_nodelay(true))
            .and_then(|_| inner.set_nodelay(true))
            .and_then(|_| inner.set_write_timeout(Some(CLIENT_WRITE_TIMEOUT)))
            .and_then(|_| inner.set_read_timeout(Some(INNER_ANSWER_TIMEOUT)));
        let (mut inner, mut client) = (inner, client);
        if ready.is_err() || inner.write_all(head).and_then(|_| inner.write_all(&rest)).is_err() {
            return;
        }
        // The SDK's answer, or none: its accept loop ends at the first failed accept (out of
        // descriptors), with this connection left in its backlog. Then the client is told to
        // try again, and a new connection finds the port closed and starts the server again.
        let mut first = [0u8; 4096];
        let n = match inner.read(&mut first) {
            Ok(n) if n > 0 => n,
            _ => {
                log::warn!(
                    "the Foxglove SDK's server did not answer a handshake within {} s",
                    INNER_ANSWER_TIMEOUT.as_secs()
                );
                drop(inner);
                let _ = self.connect_inner();
                server::answer(
                    client,
                    "503 Service Unavailable",
                    "the Foxglove server did not answer: try again",
                );
                return;
            }
        };
        Counters::add(&self.counters.streams);
        if inner.set_read_timeout(None).is_err() || client.write_all(&first[..n]).is_err() {
            return;
        }
        let (Ok(client2), Ok(inner2)) = (client.try_clone(), inner.try_clone()) else {
            return;
        };
        let back = thread::Builder::new()
            .name("rodshape-foxglove-splice".into())
            .spawn(move || pump(inner2, client2));
        pump(client, inner);
        if let Ok(back) = back {
            let _ = back.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn handshake(address: SocketAddr) -> Result<(), String> {
        use tungstenite::client::IntoClientRequest;
        let mut request = format!("ws://{address}/").into_client_request().unwrap();
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        let stream = TcpStream::connect(address).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let (mut ws, _) = tungstenite::client::client(request, stream).map_err(|e| e.to_string())?;
        match ws.read().map_err(|e| e.to_string())? {
            tungstenite::Message::Text(t) if t.contains("serverInfo") => Ok(()),
            m => Err(format!("{m:?}")),
        }
    }

    #[test]
    fn an_sdk_server_that_stopped_accepting_is_started_again() {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let front = Front::start(&listener, Context::new(), "test".into(), Vec::new()).unwrap();
        let address = listener.local_addr().unwrap();
        let inner = front.inner.lock().unwrap().address;
        assert!(inner.ip().is_loopback() && inner != address, "{inner}");
        let thread = front.spawn(listener).unwrap();
        handshake(address).unwrap();
        // The SDK's server stops (as its accept loop does at the first failed accept).
        let server = front.inner.lock().unwrap().server.take().unwrap();
        server.stop().wait_blocking();
        // A client that reached the stopping server's backlog is told to try again (503)
        // while the server starts again; the next try is served (a fresh clone's CI met the
        // 503 once, 2026-12-25).
        if let Err(e) = handshake(address) {
            assert!(e.contains("503"), "{e}");
            handshake(address).unwrap();
        }
        assert_eq!(front.restarts(), 1);
        assert_ne!(front.inner.lock().unwrap().address, inner);
        assert_eq!(front.counts().streams, 2);
        front.stop(thread);
    }
}
