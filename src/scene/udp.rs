//! Runs an [`AtiDevice`] on loopback (or any local address): RDT over UDP on one
//! thread, `/netftapi2.xml` over HTTP on another. What `firmware-sim --protocol ati` runs.
//!
//! The device streams to the address its last request came from, like the real one.
//! Like a real device it never waits for the host: a datagram the socket cannot take
//! at once is not sent ([`UdpStats::send_failures`]; its records are sequence gaps).

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::SceneError;
use super::actuation::ActuationPublisher;
use super::ati::{AtiDevice, AtiStats};
use crate::sensor::ati::{MAX_DATAGRAM, Request};
use crate::sensor::netft::CONFIG_PATH;

/// Longest wait for a request between two device deadlines.
pub const MAX_WAIT: Duration = Duration::from_millis(2);

/// What the UDP runner saw, besides the device's own counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdpStats {
    /// The device's counts.
    pub device: AtiStats,
    /// Datagrams the socket took.
    pub datagrams_written: u64,
    /// Datagrams the socket did not take (full send buffer, no route): never sent.
    pub send_failures: u64,
    /// Records in the datagrams that were not sent.
    pub records_not_sent: u64,
    /// Where the device streams to (the last request's sender).
    pub peer: Option<SocketAddr>,
    /// True while the device streams.
    pub streaming: bool,
    /// HTTP requests answered.
    pub http_requests: u64,
    /// Actuation setpoints sent, and those the system refused (`start_with`).
    pub setpoints: (u64, u64),
}

impl UdpStats {
    /// Records that left the simulator: sent by the device and taken by the socket.
    pub fn records_delivered(&self) -> u64 {
        self.device.records_sent - self.records_not_sent
    }
}

fn sim_error(e: impl std::fmt::Display) -> SceneError {
    SceneError::Socket(e.to_string())
}

/// A simulated Net F/T on local sockets, on its own threads. Stops when dropped.
#[derive(Debug)]
pub struct UdpSimulator {
    udp_addr: SocketAddr,
    http_addr: Option<SocketAddr>,
    stats: Arc<Mutex<UdpStats>>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<Result<(), SceneError>>>,
}

impl UdpSimulator {
    /// Binds the RDT port at `udp` (port 0: any free one) and, if given, the HTTP
    /// server at `http`, and powers the device on.
    pub fn start(device: AtiDevice, udp: SocketAddr, http: Option<SocketAddr>) -> Result<Self, SceneError> {
        Self::start_with(device, udp, http, None)
    }

    /// [`UdpSimulator::start`], the scene's actuation setpoints sent by `setpoints` on the
    /// device's clock while it streams (each after the records of earlier instants, as the
    /// pty runner does: [`super::pty::PtySimulator::start_with`]).
    pub fn start_with(
        device: AtiDevice,
        udp: SocketAddr,
        http: Option<SocketAddr>,
        setpoints: Option<ActuationPublisher>,
    ) -> Result<Self, SceneError> {
        let socket = UdpSocket::bind(udp).map_err(|e| sim_error(format!("cannot bind UDP {udp}: {e}")))?;
        let udp_addr = socket.local_addr().map_err(sim_error)?;
        let stats = Arc::new(Mutex::new(UdpStats::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        let mut http_addr = None;
        if let Some(addr) = http {
            let listener = TcpListener::bind(addr).map_err(|e| sim_error(format!("cannot bind HTTP {addr}: {e}")))?;
            listener.set_nonblocking(true).map_err(sim_error)?;
            http_addr = Some(listener.local_addr().map_err(sim_error)?);
            let xml = device.xml();
            let (stats, stop) = (Arc::clone(&stats), Arc::clone(&stop));
            threads.push(
                std::thread::Builder::new()
                    .name("firmware-sim http".into())
                    .spawn(move || serve_http(&listener, &xml, &stats, &stop))
                    .map_err(sim_error)?,
            );
        }
        {
            let (stats, stop) = (Arc::clone(&stats), Arc::clone(&stop));
            threads.push(
                std::thread::Builder::new()
                    .name("firmware-sim udp".into())
                    .spawn(move || run(device, setpoints, &socket, &stats, &stop))
                    .map_err(sim_error)?,
            );
        }
        Ok(Self {
            udp_addr,
            http_addr,
            stats,
            stop,
            threads,
        })
    }

    /// The RDT address (what `ati:` takes).
    pub fn udp_addr(&self) -> SocketAddr {
        self.udp_addr
    }

    /// The HTTP address serving `/netftapi2.xml`, if it was asked for.
    pub fn http_addr(&self) -> Option<SocketAddr> {
        self.http_addr
    }

    /// The counts so far.
    pub fn stats(&self) -> UdpStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// True while the device thread runs.
    pub fn is_running(&self) -> bool {
        self.threads.last().is_some_and(|t| !t.is_finished())
    }

    /// Stops the device and closes the sockets; returns the final counts.
    pub fn stop(mut self) -> Result<UdpStats, SceneError> {
        self.shutdown()?;
        Ok(self.stats())
    }

    fn shutdown(&mut self) -> Result<(), SceneError> {
        self.stop.store(true, Ordering::Relaxed);
        let mut result = Ok(());
        for t in self.threads.drain(..) {
            let r = t.join().map_err(|_| sim_error("a simulator thread panicked"))?;
            result = result.and(r);
        }
        result
    }
}

impl Drop for UdpSimulator {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// The device loop: requests in, the device advanced, datagrams out.
fn run(
    mut dev: AtiDevice,
    mut setpoints: Option<ActuationPublisher>,
    socket: &UdpSocket,
    stats: &Mutex<UdpStats>,
    stop: &AtomicBool,
) -> Result<(), SceneError> {
    let start = Instant::now();
    let secs = || start.elapsed().as_secs_f64();
    let mut buf = vec![0u8; MAX_DATAGRAM + 1];
    let mut peer: Option<SocketAddr> = None;
    let (mut written, mut failures, mut records_lost) = (0u64, 0u64, 0u64);
    while !stop.load(Ordering::Relaxed) {
        // While the device streams it wakes for the next setpoint too; stopped, setpoints go
        // out at its MAX_WAIT wake-ups (a setpoint waiting for records that are not coming
        // would be due at once, every turn: a spin).
        let due = match &setpoints {
            Some(a) if dev.streaming().is_some() => a.next_send(dev.next_sample_time()),
            _ => f64::INFINITY,
        };
        let wait = (dev.next_deadline().min(due) - secs()).clamp(0.0, MAX_WAIT.as_secs_f64());
        socket
            .set_read_timeout(Some(Duration::from_secs_f64(wait).max(Duration::from_micros(20))))
            .map_err(sim_error)?;
        let received = match socket.recv_from(&mut buf) {
            Ok((n, from)) => Some((n, from)),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) =>
            {
                None
            }
            // An ICMP error from an earlier send (the host went away): not ours to stop on.
            Err(e) if e.kind() == ErrorKind::ConnectionRefused || e.kind() == ErrorKind::ConnectionReset => None,
            Err(e) => return Err(sim_error(format!("receiving: {e}"))),
        };
        if let Some((n, from)) = received
            && Request::decode(&buf[..n]).is_some()
        {
            peer = Some(from);
        }
        let now = secs();
        let mut send = |d: &[u8], records: usize| {
            let Some(to) = peer else { return };
            match socket.send_to(d, to) {
                Ok(_) => written += 1,
                Err(_) => {
                    failures += 1;
                    records_lost += records as u64;
                }
            }
        };
        match received {
            Some((n, _)) => dev.receive(&buf[..n], now, &mut send),
            None => {
                // A setpoint goes out after the records of earlier instants: those first.
                let records_until = match &mut setpoints {
                    Some(a) => a.publish_due(now, dev.next_sample_time()),
                    None => now,
                };
                dev.poll(records_until, &mut send);
            }
        }
        let mut st = stats.lock().unwrap_or_else(|e| e.into_inner());
        *st = UdpStats {
            device: dev.stats(),
            datagrams_written: written,
            send_failures: failures,
            records_not_sent: records_lost,
            peer,
            streaming: dev.streaming().is_some(),
            http_requests: st.http_requests,
            setpoints: setpoints.as_ref().map_or((0, 0), ActuationPublisher::counts),
        };
    }
    Ok(())
}

/// Serves `/netftapi2.xml` (and a 404 for anything else), one connection at a time.
fn serve_http(listener: &TcpListener, xml: &str, stats: &Mutex<UdpStats>, stop: &AtomicBool) -> Result<(), SceneError> {
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, _)) => {
                // A client that goes away mid-request is its own problem, not the device's.
                if answer(stream, xml).is_ok() {
                    stats.lock().unwrap_or_else(|e| e.into_inner()).http_requests += 1;
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => return Err(sim_error(format!("accepting HTTP: {e}"))),
        }
    }
    Ok(())
}

fn answer(mut stream: TcpStream, xml: &str) -> std::io::Result<()> {
    stream.set_nonblocking(false)?;
    stream.set_read_timeout(Some(Duration::from_secs(1)))?;
    let mut head = Vec::new();
    let mut buf = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") && head.len() < 8192 {
        let n = stream.read(&mut buf)?;
        if n == 0 {
            break;
        }
        head.extend_from_slice(&buf[..n]);
    }
    let line = String::from_utf8_lossy(&head);
    let mut words = line.split_whitespace();
    let (method, path) = (words.next().unwrap_or(""), words.next().unwrap_or(""));
    let (status, body) = if method == "GET" && path == CONFIG_PATH {
        ("200 OK", xml)
    } else {
        ("404 Not Found", "not found\n")
    };
    write!(
        stream,
        "HTTP/1.1 {status}\r\nContent-Type: text/xml\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )?;
    stream.flush()
}
