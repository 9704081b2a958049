//! The daemon's publishing sinks: JSON lines on a stream (stdout) and JSON
//! datagrams over UDP. Each is a [`Sink`] on its own thread, so a stdout pipe
//! nobody reads stalls only itself (its ring fills and is counted), never the
//! estimates, the recorder or the duration.

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use crate::daemon::output::{Clock, Estimate, estimate_json};
use crate::daemon::{Sink, SinkError, SinkReport};

/// Every estimate as one JSON line (`daemon::output::estimate_json`) on a stream.
pub struct JsonLines<W: Write + Send> {
    name: &'static str,
    out: std::io::BufWriter<W>,
    clock: Clock,
    line: String,
    closed: bool,
    written: u64,
}

impl JsonLines<std::io::Stdout> {
    /// JSON lines on stdout.
    pub fn stdout(clock: Clock) -> Self {
        Self::new(std::io::stdout(), clock)
    }
}

impl<W: Write + Send> JsonLines<W> {
    /// JSON lines on `out`.
    pub fn new(out: W, clock: Clock) -> Self {
        Self {
            name: "stdout",
            out: std::io::BufWriter::with_capacity(256 * 1024, out),
            clock,
            line: String::with_capacity(64 * 1024),
            closed: false,
            written: 0,
        }
    }
}

impl<W: Write + Send> JsonLines<W> {
    /// The same sink under another name (default `stdout`).
    pub fn named(mut self, name: &'static str) -> Self {
        self.name = name;
        self
    }
}

impl<W: Write + Send> Sink for JsonLines<W> {
    fn name(&self) -> &str {
        self.name
    }

    fn estimate(&mut self, e: &Estimate) -> Result<(), SinkError> {
        if self.closed {
            return Ok(());
        }
        estimate_json(&mut self.line, e, self.clock.unix(e.sample.host_time));
        self.line.push('\n');
        // A closed stdout (`| head`) ends this output, not the daemon.
        if self.out.write_all(self.line.as_bytes()).is_err() {
            self.closed = true;
        } else {
            self.written += 1;
        }
        Ok(())
    }

    fn tick(&mut self, _now: Instant) -> Result<(), SinkError> {
        if !self.closed && self.out.flush().is_err() {
            self.closed = true;
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        let _ = self.out.flush();
        Ok(SinkReport {
            lines: if self.closed {
                vec![format!("the reader closed the stream after {} lines", self.written)]
            } else {
                Vec::new()
            },
        })
    }
}

/// Estimates as JSON datagrams to one address, at most `rate_hz` a second.
pub struct Udp {
    socket: UdpSocket,
    target: SocketAddr,
    clock: Clock,
    rate_hz: f64,
    line: String,
    sent: u64,
    errors: u64,
    first_error: Option<String>,
}

impl Udp {
    /// A socket sending to `target` (an address, resolved once by the caller).
    pub fn new(target: SocketAddr, rate_hz: f64, clock: Clock) -> std::io::Result<Self> {
        let bind: SocketAddr = if target.is_ipv4() {
            "0.0.0.0:0".parse().expect("a valid address")
        } else {
            "[::]:0".parse().expect("a valid address")
        };
        let socket = UdpSocket::bind(bind)?;
        Ok(Self {
            socket,
            target,
            clock,
            rate_hz,
            line: String::with_capacity(64 * 1024),
            sent: 0,
            errors: 0,
            first_error: None,
        })
    }
}

impl Sink for Udp {
    fn name(&self) -> &str {
        "udp"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        Some(self.rate_hz)
    }

    fn estimate(&mut self, e: &Estimate) -> Result<(), SinkError> {
        estimate_json(&mut self.line, e, self.clock.unix(e.sample.host_time));
        match self.socket.send_to(self.line.as_bytes(), self.target) {
            Ok(_) => self.sent += 1,
            Err(err) => {
                self.errors += 1;
                self.first_error.get_or_insert_with(|| err.to_string());
            }
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        let mut lines = vec![format!("{} datagrams sent to {}", self.sent, self.target)];
        if let Some(e) = &self.first_error {
            lines.push(format!("{} datagrams could not be sent (first: {e})", self.errors));
        }
        Ok(SinkReport { lines })
    }
}
