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

use super::AnyDecoder;
use super::bota::{self, AckScanner, BotaCommand, BotaError};
use super::counters::FaultCounters;
use super::mounting::Mounting;
use super::robotiq;
use super::sample::WrenchSample;
use super::timing::HostTimeMapper;

/// How many of the last bytes received an error message shows.
pub const LAST_BYTES: usize = 48;
/// A single read that completes at least this many frames counts as a burst.
pub const BURST_FRAMES: usize = 4;

/// Which wire protocol the sensor speaks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Protocol {
    /// Bota Systems serial (SensONE, Rokubi): binary frames, ASCII configuration.
    Bota,
    /// Robotiq FT 300: Modbus RTU start, binary stream, 0xFF stop.
    Robotiq,
}

impl Protocol {
    /// The protocol's usual baud rate.
    pub const fn default_baud(self) -> u32 {
        match self {
            Protocol::Bota => bota::DEFAULT_BAUD,
            Protocol::Robotiq => robotiq::BAUD,
        }
    }

    /// The protocol's name in flags and messages.
    pub const fn name(self) -> &'static str {
        match self {
            Protocol::Bota => "bota",
            Protocol::Robotiq => "robotiq",
        }
    }
}

impl std::str::FromStr for Protocol {
    type Err = ReaderError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "bota" => Ok(Protocol::Bota),
            "robotiq" => Ok(Protocol::Robotiq),
            _ => Err(ReaderError::UnknownProtocol { given: s.to_owned() }),
        }
    }
}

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
            baud: protocol.default_baud(),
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
            Protocol::Robotiq => None,
        }
    }
}

/// Why the reader could not open, configure or read.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReaderError {
    /// A protocol name that is not known.
    #[error("unknown protocol {given:?}: expected bota or robotiq")]
    UnknownProtocol {
        /// The name given.
        given: String,
    },
    /// The port could not be opened.
    #[error(
        "cannot open {port} at {baud} baud: {message} (does it exist? is it in use by another program? \
         on Linux the user must be in the group that owns it, usually dialout)"
    )]
    Open {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The system's message.
        message: String,
    },
    /// Reading or writing failed.
    #[error("{port} at {baud} baud: {message}; last received: {last_received}")]
    Io {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The system's message.
        message: String,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// A value in the configuration cannot be sent to the sensor.
    #[error(transparent)]
    Config(#[from] BotaError),
    /// The sensor did not acknowledge a command in time.
    #[error(
        "{port} at {baud} baud: no acknowledgement of {command:?} within {waited_ms} ms \
         (wrong baud rate or protocol? sensor powered?); last received: {last_received}"
    )]
    NoAck {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The command sent.
        command: String,
        /// How long the reader waited.
        waited_ms: u64,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// The sensor answered a command with a non-zero return code.
    #[error("{port}: the sensor rejected {command:?} with return code {code}")]
    Rejected {
        /// The port.
        port: String,
        /// The command sent.
        command: String,
        /// The return code.
        code: i32,
    },
    /// The stream did not stop (Robotiq: no silence after the stop bytes).
    #[error("{port} at {baud} baud: the stream did not stop within {waited_ms} ms; last received: {last_received}")]
    NoStop {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// How long the reader waited.
        waited_ms: u64,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// No valid frame arrived in time.
    #[error(
        "{port} at {baud} baud: no valid {protocol} frame within {waited_ms} ms ({counters}); last received: {last_received}"
    )]
    NoData {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// The protocol name.
        protocol: &'static str,
        /// How long the consumer waited.
        waited_ms: u64,
        /// The decoder's counters so far (boxed: keeps the error small).
        counters: Box<FaultCounters>,
        /// The last bytes received, hex and text.
        last_received: String,
    },
    /// The reading thread made no progress: a read ignored its timeout.
    #[error("{port} at {baud} baud: a read has not returned for {stalled_ms} ms (the driver ignores read timeouts?)")]
    Stalled {
        /// The port.
        port: String,
        /// The baud rate.
        baud: u32,
        /// Time since the thread last made progress.
        stalled_ms: u64,
    },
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
struct Link {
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
    link: Link,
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
        let port = serialport::new(config.port.as_str(), config.baud)
            .timeout(config.read_timeout)
            .exclusive(true)
            .open()
            .map_err(|e| ReaderError::Open {
                port: config.port.clone(),
                baud: config.baud,
                message: e.to_string(),
            })?;
        let mut link = Link {
            port,
            decoder: AnyDecoder::new(config.protocol, config.sample_period_us()),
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
            link: &mut link,
            state: &mut state,
        };
        session.io(|p| p.clear(ClearBuffer::Input).map_err(std::io::Error::from))?;
        let leftover = match config.protocol {
            Protocol::Bota => session.start_bota()?,
            Protocol::Robotiq => session.start_robotiq()?,
        };
        session.feed(&leftover, Instant::now());
        Ok(Self {
            config,
            link,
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
        let min_frame = match self.config.protocol {
            Protocol::Bota => bota::FRAME_LEN,
            Protocol::Robotiq => robotiq::FRAME_LEN,
        };
        let want = (room * min_frame).min(READ_LEN);
        if self.link.port.timeout() != timeout {
            self.link
                .port
                .set_timeout(timeout)
                .map_err(|e| self.io_error(&std::io::Error::from(e)))?;
        }
        let result = self.link.port.read(&mut self.buf[..want]);
        let now = Instant::now();
        match result {
            Ok(n) => {
                self.state.last.push(&self.buf[..n]);
                let frames = decode(&self.config, &mut self.link, &mut self.state, &self.buf[..n], now, out);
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
            link: &mut self.link,
            state: &mut self.state,
        };
        let stopped = match session.config.protocol {
            Protocol::Bota => session.command(&BotaCommand::ConfigMode).map(|_| ()),
            Protocol::Robotiq => session.stop_robotiq(),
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

/// The synchronous part: commands, acknowledgements and stops, before the
/// thread starts and after it ended.
struct Session<'a> {
    config: &'a ReaderConfig,
    link: &'a mut Link,
    state: &'a mut State,
}

/// A failed read or write, with the port, the baud rate and the last bytes received.
fn io_error(config: &ReaderConfig, state: &State, e: &std::io::Error) -> ReaderError {
    ReaderError::Io {
        port: config.port.clone(),
        baud: config.baud,
        message: e.to_string(),
        last_received: state.last.describe(),
    }
}

impl Session<'_> {
    fn io_error(&self, e: &std::io::Error) -> ReaderError {
        io_error(self.config, self.state, e)
    }

    fn io<T>(&mut self, f: impl FnOnce(&mut dyn SerialPort) -> std::io::Result<T>) -> Result<T, ReaderError> {
        f(self.link.port.as_mut()).map_err(|e| self.io_error(&e))
    }

    /// Decodes bytes into the pending queue (frames that arrive while commanding).
    fn feed(&mut self, bytes: &[u8], read_time: Instant) -> usize {
        let mut batch = Vec::with_capacity(bytes.len() / robotiq::FRAME_LEN.min(bota::FRAME_LEN) + 1);
        let n = decode(self.config, self.link, self.state, bytes, read_time, &mut batch);
        self.state.timing.map_batch(&mut batch);
        for s in batch {
            if self.state.pending.len() == PENDING_CAP {
                self.state.pending.pop_front();
                self.state.counters.skipped += 1;
            }
            self.state.pending.push_back(s);
        }
        n
    }

    /// Reads once; `Ok(0)` on a timeout.
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, ReaderError> {
        match self.link.port.read(buf) {
            Ok(n) => {
                self.state.last.push(&buf[..n]);
                Ok(n)
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut || e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(self.io_error(&e)),
        }
    }

    fn write_slow(&mut self, bytes: &[u8]) -> Result<(), ReaderError> {
        let gap = self.config.char_gap;
        for b in bytes {
            self.io(|p| {
                p.write_all(std::slice::from_ref(b))?;
                p.flush()
            })?;
            std::thread::sleep(gap);
        }
        Ok(())
    }

    /// Sends a Bota command and waits for its acknowledgement; returns the bytes
    /// received after the acknowledgement (the start of the stream after `R`).
    /// While streaming, frames before the acknowledgement are decoded as usual.
    fn command(&mut self, cmd: &BotaCommand) -> Result<Vec<u8>, ReaderError> {
        let text = cmd.to_ascii();
        self.write_slow(text.as_bytes())?;
        if !cmd.is_acknowledged() {
            return Ok(Vec::new());
        }
        let start = Instant::now();
        let mut scanner = AckScanner::new();
        // Bytes that may be the start of an acknowledgement are held back from
        // the frame decoder: an ack must not count as skipped bytes or a sync loss.
        let mut held = [0u8; bota::MAX_ACK_LEN + 1];
        let mut held_len = 0;
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            let now = Instant::now();
            for i in 0..n {
                let b = buf[i];
                let ack = scanner.push(b);
                held[held_len] = b;
                held_len += 1;
                if let Some(ack) = ack {
                    held_len = 0;
                    if ack.letter != cmd.letter() {
                        continue;
                    }
                    if !ack.is_ok() {
                        return Err(ReaderError::Rejected {
                            port: self.config.port.clone(),
                            command: text,
                            code: ack.code,
                        });
                    }
                    self.link.skip_line_end = true;
                    return Ok(buf[i + 1..n].to_vec());
                }
                let keep = scanner.pending_len().min(held_len);
                if keep < held_len {
                    let done = held_len - keep;
                    let chunk = held;
                    self.feed(&chunk[..done], now);
                    held.copy_within(done..held_len, 0);
                    held_len = keep;
                }
            }
            if start.elapsed() > self.config.ack_timeout {
                return Err(ReaderError::NoAck {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    command: text,
                    waited_ms: start.elapsed().as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }

    fn start_bota(&mut self) -> Result<Vec<u8>, ReaderError> {
        // The first `C` may land while the device is booting or streaming: try it a few times.
        let mut tries = 0;
        loop {
            match self.command(&BotaCommand::ConfigMode) {
                Ok(_) => break,
                Err(ReaderError::NoAck { .. }) if tries < 2 => tries += 1,
                Err(e) => return Err(e),
            }
        }
        self.command(&BotaCommand::binary_at(self.config.baud)?)?;
        self.command(&BotaCommand::filter(self.config.sinc)?)?;
        // Frames decoded while in config mode are from an earlier stream: not this one.
        self.reset_stream();
        self.command(&BotaCommand::RunMode)
    }

    fn reset_stream(&mut self) {
        self.link.decoder = AnyDecoder::new(self.config.protocol, self.config.sample_period_us());
        self.link.sequence = 0;
        self.state.pending.clear();
        self.state.counters = ReaderCounters::default();
    }

    /// Sends the 0xFF stop and waits for the line to fall silent.
    fn stop_robotiq(&mut self) -> Result<(), ReaderError> {
        self.io(|p| {
            p.write_all(&robotiq::STOP)?;
            p.flush()
        })?;
        let silence = Duration::from_millis(robotiq::STOP_SILENCE_MS);
        let start = Instant::now();
        let mut last_byte = Instant::now();
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            let now = Instant::now();
            if n > 0 {
                self.feed(&buf[..n], now);
                last_byte = now;
            } else if now - last_byte >= silence {
                return Ok(());
            }
            if now - start > self.config.ack_timeout + silence {
                return Err(ReaderError::NoStop {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    waited_ms: (now - start).as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }

    fn start_robotiq(&mut self) -> Result<Vec<u8>, ReaderError> {
        self.stop_robotiq()?;
        self.reset_stream();
        let request = robotiq::start_stream_request();
        let reply = robotiq::start_stream_reply();
        self.io(|p| {
            p.write_all(&request)?;
            p.flush()
        })?;
        let start = Instant::now();
        let mut matched = 0;
        let mut buf = [0u8; 4096];
        loop {
            let n = self.read(&mut buf)?;
            for (i, b) in buf[..n].iter().enumerate() {
                // The reply has no repeated prefix, so a mismatch restarts at this byte.
                matched = if *b == reply[matched] {
                    matched + 1
                } else {
                    usize::from(*b == reply[0])
                };
                if matched == reply.len() {
                    return Ok(buf[i + 1..n].to_vec());
                }
            }
            if start.elapsed() > self.config.ack_timeout {
                return Err(ReaderError::NoAck {
                    port: self.config.port.clone(),
                    baud: self.config.baud,
                    command: describe_bytes(&request),
                    waited_ms: start.elapsed().as_millis() as u64,
                    last_received: self.state.last.describe(),
                });
            }
        }
    }
}

/// Decodes bytes; appends each completed frame's sample to `out` (the caller
/// guarantees room: at most one frame per frame length of bytes). Host times are
/// the read time until the caller maps them.
fn decode(
    config: &ReaderConfig,
    link: &mut Link,
    state: &mut State,
    bytes: &[u8],
    read_time: Instant,
    out: &mut Vec<WrenchSample>,
) -> usize {
    let mut frames = 0;
    for &b in bytes {
        if link.skip_line_end {
            if b == b'\r' || b == b'\n' {
                continue;
            }
            link.skip_line_end = false;
        }
        if let Some(frame) = link.decoder.push(b) {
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
                sequence: link.sequence,
            };
            link.sequence += 1;
            if out.len() < out.capacity() {
                out.push(sample);
            } else {
                // Cannot happen with the read sizes above; counted, never silent.
                c.skipped += 1;
            }
        }
    }
    state.counters.faults = *link.decoder.counters();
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
            "ati"
                .parse::<Protocol>()
                .unwrap_err()
                .to_string()
                .contains("bota or robotiq")
        );
    }
}
