//! The reader over a real serial port: configures the sensor, then reads on the
//! caller's thread and hands on every complete frame as a [`WrenchSample`], in
//! arrival order, each with its own host-time estimate ([`super::timing`]).
//!
//! There is no reading thread and no slot: the daemon reads, decodes, mounts and
//! estimates on one thread, so a burst of k frames gives k samples. A read may
//! ignore its timeout (some USB adapters): the daemon keeps a watchdog on its
//! reading thread's progress and reports [`ReaderError::Stalled`].

use std::io::Read;
use std::time::{Duration, Instant};

use serialport::{ClearBuffer, SerialPort};
use thiserror::Error;

use super::bota::{self, AckScanner, BotaCommand, BotaError};
use super::counters::FaultCounters;
use super::mounting::Mounting;
use super::robotiq;
use super::sample::WrenchSample;
use super::timing::HostTimeMapper;
use super::{AnyDecoder, Protocol};

mod error;
mod handshake;

pub use error::*;
use handshake::{Session, io_error};

/// How many of the last bytes received an error message shows.
pub const LAST_BYTES: usize = 48;
pub use super::BURST_FRAMES;

/// How to open and run a reader. Build with [`ReaderConfig::new`], then adjust fields.
#[derive(Clone, Debug)]
pub struct ReaderConfig {
    /// Serial device path (`/dev/ttyUSB0`, a firmware-sim pty, `COM3`).
    pub port: String,
    /// Protocol.
    pub protocol: Protocol,
    /// Baud rate. Default: the protocol's (Bota 230400, Robotiq 19200).
    pub baud: u32,
    /// Bota only: sinc filter length, which sets the rate (64: 800 Hz). Default 64.
    pub sinc: u16,
    /// The mounting applied to every sample. Default identity.
    pub mounting: Mounting,
    /// Timeout of one read call. Default 20 ms.
    pub read_timeout: Duration,
    /// How long to wait for a command's acknowledgement (Bota) or the start reply (Robotiq). Default 1 s.
    pub ack_timeout: Duration,
    /// Pause between the characters of a command (the device's input is slow). Default 2 ms.
    pub char_gap: Duration,
    /// No progress of the reading thread for this long means a read hung. Default 2 s.
    pub watchdog: Duration,
}

impl ReaderConfig {
    /// Defaults for a protocol on a port.
    pub fn new(port: impl Into<String>, protocol: Protocol) -> Self {
        Self {
            port: port.into(),
            protocol,
            baud: protocol.default_baud().unwrap_or(0),
            sinc: 64,
            mounting: Mounting::IDENTITY,
            read_timeout: Duration::from_millis(20),
            ack_timeout: Duration::from_secs(1),
            char_gap: Duration::from_millis(2),
            watchdog: Duration::from_secs(2),
        }
    }

    /// The sample period the sensor is configured for, µs (Bota; `None` for Robotiq).
    pub fn sample_period_us(&self) -> Option<f64> {
        match self.protocol {
            Protocol::Bota => Some(bota::sample_period_us(self.sinc)),
            Protocol::Robotiq | Protocol::Ati => None,
        }
    }
}

/// What the reader counted: the decoder's faults and its own hand-over.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReaderCounters {
    /// The decoder's counters ([`FaultCounters::frames`] = valid frames decoded).
    pub faults: FaultCounters,
    /// Samples handed on by [`SerialReader::next_sample`].
    pub handed_on: u64,
    /// Valid frames not handed on: still waiting when the reader closed (or, never in
    /// normal use, more than [`PENDING_CAP`] decoded while commanding).
    pub skipped: u64,
    /// Reads that completed [`BURST_FRAMES`] or more frames at once (USB adapter latency).
    pub bursts: u64,
    /// Reads that timed out with no byte.
    pub read_timeouts: u64,
    /// Sensor timestamp of the first valid frame, µs (Bota).
    pub first_sensor_time_us: Option<u32>,
    /// Sensor timestamp of the last valid frame, µs (Bota).
    pub last_sensor_time_us: Option<u32>,
}

impl ReaderCounters {
    /// A hint for the user when the data came in bursts, `None` otherwise.
    pub fn burst_hint(&self) -> Option<String> {
        (self.bursts > 0).then(|| {
            format!(
                "{} reads delivered {BURST_FRAMES} or more frames at once: a USB serial adapter is buffering \
                 (FTDI default latency_timer is 16 ms; set it to 1: \
                 `echo 1 | sudo tee /sys/bus/usb-serial/devices/ttyUSB0/latency_timer`)",
                self.bursts
            )
        })
    }
}

/// Renders bytes as hex and as text, for error messages.
fn describe_bytes(bytes: &[u8]) -> String {
    if bytes.is_empty() {
        return "nothing".to_owned();
    }
    let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let text: String = bytes
        .iter()
        .map(|b| {
            if b.is_ascii_graphic() || *b == b' ' {
                *b as char
            } else {
                '.'
            }
        })
        .collect();
    format!("[{}] {text:?}", hex.join(" "))
}

/// The last bytes received, for error messages.
#[derive(Clone, Debug)]
struct LastBytes {
    buf: [u8; LAST_BYTES],
    len: usize,
}

impl LastBytes {
    const fn new() -> Self {
        Self {
            buf: [0; LAST_BYTES],
            len: 0,
        }
    }

    fn push(&mut self, bytes: &[u8]) {
        let bytes = &bytes[bytes.len().saturating_sub(LAST_BYTES)..];
        let keep = (LAST_BYTES - bytes.len()).min(self.len);
        self.buf.copy_within(self.len - keep..self.len, 0);
        self.buf[keep..keep + bytes.len()].copy_from_slice(bytes);
        self.len = keep + bytes.len();
    }

    fn describe(&self) -> String {
        describe_bytes(&self.buf[..self.len])
    }
}

/// Everything a reader reads with.
struct Connection {
    port: Box<dyn SerialPort>,
    decoder: AnyDecoder,
    sequence: u64,
    /// Skip CR and LF until the next other byte: the end of an acknowledgement line.
    skip_line_end: bool,
}

/// Samples decoded but not yet handed on, and what was counted.
struct State {
    /// Decoded samples waiting for [`SerialReader::poll`] (only while commanding:
    /// frames that arrive around an acknowledgement), in arrival order.
    pending: std::collections::VecDeque<WrenchSample>,
    counters: ReaderCounters,
    last: LastBytes,
    timing: HostTimeMapper,
}

/// Most samples held between two polls (frames decoded while commanding); more are shed, counted.
pub const PENDING_CAP: usize = 1024;

/// A configured sensor streaming on a serial port, read on the caller's thread.
///
/// [`SerialReader::poll`] waits for bytes, decodes every complete frame and hands
/// each on in arrival order: nothing is skipped, and there is no thread or slot
/// between the port and the caller. A read may ignore its timeout (some USB
/// adapters): the caller keeps a watchdog on its own progress.
pub struct SerialReader {
    config: ReaderConfig,
    conn: Connection,
    state: State,
    buf: Box<[u8; READ_LEN]>,
    closed: bool,
}

/// Bytes asked for in one read.
pub const READ_LEN: usize = 4096;

impl std::fmt::Debug for SerialReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialReader")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl SerialReader {
    /// Opens the port exclusively and configures the sensor (Bota: config mode,
    /// binary at the baud rate, filter, run mode, each acknowledged; Robotiq: stop,
    /// then the start request and its reply).
    pub fn open(config: ReaderConfig) -> Result<Self, ReaderError> {
        let not_serial = ReaderError::NotSerial {
            protocol: config.protocol,
        };
        let decoder = AnyDecoder::new(config.protocol, config.sample_period_us()).ok_or(not_serial)?;
        let port = serialport::new(config.port.as_str(), config.baud)
            .timeout(config.read_timeout)
            .exclusive(true)
            .open()
            .map_err(|e| ReaderError::Open {
                port: config.port.clone(),
                baud: config.baud,
                message: e.to_string(),
            })?;
        let mut conn = Connection {
            port,
            decoder,
            sequence: 0,
            skip_line_end: false,
        };
        let mut state = State {
            pending: std::collections::VecDeque::with_capacity(PENDING_CAP),
            counters: ReaderCounters::default(),
            last: LastBytes::new(),
            timing: HostTimeMapper::new(config.sample_period_us().map_or(0.01, |us| us * 1e-6)),
        };
        let mut session = Session {
            config: &config,
            conn: &mut conn,
            state: &mut state,
        };
        session.io(|p| p.clear(ClearBuffer::Input).map_err(std::io::Error::from))?;
        let leftover = match config.protocol {
            Protocol::Bota => session.start_bota()?,
            Protocol::Robotiq => session.start_robotiq()?,
            Protocol::Ati => {
                return Err(ReaderError::NotSerial {
                    protocol: Protocol::Ati,
                });
            }
        };
        session.feed(&leftover, Instant::now());
        Ok(Self {
            config,
            conn,
            state,
            buf: Box::new([0u8; READ_LEN]),
            closed: false,
        })
    }

    /// The configuration the reader runs with.
    pub fn config(&self) -> &ReaderConfig {
        &self.config
    }

    /// Waits up to `timeout` for bytes and appends every sample they complete to
    /// `out`, in arrival order; returns how many. Reads no more than `out`'s spare
    /// capacity can hold, so it never allocates and never drops a decoded frame.
    /// `Ok(0)` on a quiet line; an error when the port fails.
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>) -> Result<usize, ReaderError> {
        let before = out.len();
        while out.len() < out.capacity()
            && let Some(s) = self.state.pending.pop_front()
        {
            out.push(s);
            self.state.counters.handed_on += 1;
        }
        let room = out.capacity() - out.len();
        if room == 0 || out.len() > before {
            return Ok(out.len() - before);
        }
        // A frame needs at least this many bytes: `room` frames fit in this many.
        let min_frame = self.config.protocol.frame_len();
        let want = (room * min_frame).min(READ_LEN);
        if self.conn.port.timeout() != timeout {
            self.conn
                .port
                .set_timeout(timeout)
                .map_err(|e| self.io_error(&std::io::Error::from(e)))?;
        }
        let result = self.conn.port.read(&mut self.buf[..want]);
        let now = Instant::now();
        match result {
            Ok(n) => {
                self.state.last.push(&self.buf[..n]);
                let frames = decode(&self.config, &mut self.conn, &mut self.state, &self.buf[..n], now, out);
                if frames >= BURST_FRAMES {
                    self.state.counters.bursts += 1;
                }
                self.state.timing.map_batch(&mut out[before..]);
                self.state.counters.handed_on += frames as u64;
                Ok(frames)
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::WouldBlock => {
                self.state.counters.read_timeouts += 1;
                Ok(0)
            }
            Err(e) => Err(self.io_error(&e)),
        }
    }

    /// The next sample, waiting up to `timeout` for one (for tools and tests; the
    /// daemon uses [`SerialReader::poll`]). Samples come in arrival order, none skipped.
    pub fn next_sample(&mut self, timeout: Duration) -> Result<WrenchSample, ReaderError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.state.pending.pop_front() {
                self.state.counters.handed_on += 1;
                return Ok(s);
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(ReaderError::NoData {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    protocol: self.config.protocol.name(),
                    waited_ms: timeout.as_millis() as u64,
                    counters: Box::new(self.state.counters.faults),
                    last_received: self.state.last.describe(),
                });
            }
            // Frames beyond the first of a read wait in `pending`, in order.
            let mut batch = Vec::with_capacity(READ_LEN / robotiq::FRAME_LEN + 1);
            let handed_on = self.state.counters.handed_on;
            self.poll((deadline - now).min(self.config.read_timeout), &mut batch)?;
            self.state.counters.handed_on = handed_on;
            self.state.pending.extend(batch);
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> ReaderCounters {
        self.state.counters
    }

    fn io_error(&self, e: &std::io::Error) -> ReaderError {
        io_error(&self.config, &self.state, e)
    }

    /// Stops the stream (Bota: config mode, acknowledged; Robotiq: the 0xFF stop
    /// and silence), decodes what was still on the way, and closes the port.
    /// Frames decoded after the last poll are counted skipped.
    pub fn close(mut self) -> Result<ReaderCounters, ReaderError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<ReaderCounters, ReaderError> {
        if self.closed {
            return Ok(self.state.counters);
        }
        self.closed = true;
        let mut session = Session {
            config: &self.config,
            conn: &mut self.conn,
            state: &mut self.state,
        };
        let stopped = match session.config.protocol {
            Protocol::Bota => session.command(&BotaCommand::ConfigMode).map(|_| ()),
            Protocol::Robotiq => session.stop_robotiq(),
            Protocol::Ati => Ok(()),
        };
        let left = self.state.pending.len() as u64;
        self.state.pending.clear();
        self.state.counters.skipped += left;
        stopped.map(|()| self.state.counters)
    }
}

impl Drop for SerialReader {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// Decodes bytes; appends each completed frame's sample to `out` (the caller
/// guarantees room: at most one frame per frame length of bytes). Host times are
/// the read time until the caller maps them.
fn decode(
    config: &ReaderConfig,
    conn: &mut Connection,
    state: &mut State,
    bytes: &[u8],
    read_time: Instant,
    out: &mut Vec<WrenchSample>,
) -> usize {
    let mut frames = 0;
    for &b in bytes {
        if conn.skip_line_end {
            if b == b'\r' || b == b'\n' {
                continue;
            }
            conn.skip_line_end = false;
        }
        if let Some(frame) = conn.decoder.push(b) {
            frames += 1;
            let c = &mut state.counters;
            if frame.sensor_time_us.is_some() {
                c.first_sensor_time_us = c.first_sensor_time_us.or(frame.sensor_time_us);
                c.last_sensor_time_us = frame.sensor_time_us;
            }
            let sample = WrenchSample {
                host_time: read_time,
                read_time,
                sensor_time_us: frame.sensor_time_us,
                wrench: config.mounting.apply(&frame.wrench),
                status: frame.status,
                sequence: conn.sequence,
            };
            conn.sequence += 1;
            if out.len() < out.capacity() {
                out.push(sample);
            } else {
                // Cannot happen with the read sizes above; counted, never silent.
                c.skipped += 1;
            }
        }
    }
    state.counters.faults = *conn.decoder.counters();
    frames
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn last_bytes_keeps_the_newest() {
        let mut l = LastBytes::new();
        l.push(b"App Init\r\n");
        assert!(l.describe().contains("App Init"));
        l.push(&[0xAA; 100]);
        assert_eq!(l.len, LAST_BYTES);
        assert!(l.describe().starts_with("[aa aa"));
        l.push(b"r,0,C,0");
        assert!(l.describe().ends_with("r,0,C,0\""));
    }

    #[test]
    fn open_error_names_port_and_baud() {
        let e = SerialReader::open(ReaderConfig::new("/dev/does-not-exist", Protocol::Bota)).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("/dev/does-not-exist") && text.contains("230400"),
            "{text}"
        );
        assert!(matches!(e, ReaderError::Open { .. }));
        assert!(
            "modbus"
                .parse::<Protocol>()
                .unwrap_err()
                .to_string()
                .contains("bota, robotiq or ati")
        );
    }
}
