//! The daemon's publishing sinks: JSON lines on a stream (stdout) and JSON
//! datagrams over UDP. Each is a [`Sink`] on its own thread, so a stdout pipe
//! nobody reads stalls only itself (its ring fills and is counted), never the
//! estimates, the recorder or the duration.

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::time::Instant;

use crate::daemon::{Sink, SinkError, SinkReport};
use crate::output::{Clock, ShapeRecord, estimate_json};

/// Every estimate as one JSON line (`output::estimate_json`) on a stream.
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

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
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

/// The largest UDP payload over IPv4.
pub const MAX_DATAGRAM: usize = 65_507;

impl Udp {
    /// The longest datagram an estimate of `max_points` points can make, bytes (every
    /// number at its longest).
    pub fn largest_datagram(max_points: usize) -> usize {
        let long = -1.000_000_000_000_000_2e-300;
        let mut e = ShapeRecord::with_capacity(max_points);
        e.positions.resize(max_points.max(1), glam::DVec3::splat(long));
        e.sample.wrench = crate::BaseWrench::from_array([long; 6]);
        e.sample.sensor_time_us = Some(u32::MAX);
        e.sample.sequence = u64::MAX;
        e.compute_ns = u64::MAX;
        e.flags = u32::MAX;
        e.true_tip = Some(glam::DVec3::splat(long));
        e.segments = max_points;
        let mut line = String::new();
        estimate_json(&mut line, &e, long);
        line.len()
    }

    /// Refuses a configuration whose datagrams could exceed what UDP carries.
    pub fn check_size(max_points: usize) -> Result<(), String> {
        let size = Self::largest_datagram(max_points);
        if size > MAX_DATAGRAM {
            return Err(format!(
                "a shape of {} segments makes datagrams of up to {size} bytes, more than the {MAX_DATAGRAM} UDP \
                 carries: use fewer segments (--scheme S --segments N; about {} at most) or no --publish",
                max_points - 1,
                (MAX_DATAGRAM - Self::largest_datagram(1)) / (Self::largest_datagram(2) - Self::largest_datagram(1))
            ));
        }
        Ok(())
    }
}

impl Sink for Udp {
    fn name(&self) -> &str {
        "udp"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        Some(self.rate_hz)
    }

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
        estimate_json(&mut self.line, e, self.clock.unix(e.sample.host_time));
        match self.socket.send_to(self.line.as_bytes(), self.target) {
            Ok(_) => self.sent += 1,
            Err(err) => {
                self.errors += 1;
                if self.first_error.is_none() {
                    // Said at once; the rest are counted.
                    log::warn!("UDP to {}: {err} (further send errors are counted)", self.target);
                    self.first_error = Some(err.to_string());
                }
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
