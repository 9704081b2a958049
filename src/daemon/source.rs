//! Where the daemon's samples come from: a sensor on a serial port (reopened
//! with back-off when it goes away), a simulated scene in process, an ATI Net F/T, or a
//! CSV file of recorded wrenches (whose end, or a bad row, ends the run: [`Source::end`]).

use std::time::Duration;
#[cfg(any(feature = "serial", feature = "ati"))]
use std::time::Instant;

use crate::scene::source::{Pace, SimulatedSensor};
use crate::scene::{Scene, SceneError};
#[cfg(feature = "serial")]
use crate::sensor::serial::{ReaderConfig, ReaderCounters, ReaderError, SerialReader};
use crate::sensor::{FaultCounters, WrenchSample};

/// What a source has counted so far (all readers of a port summed over reconnects).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SourceCounters {
    /// The decoders' fault counters.
    pub faults: FaultCounters,
    /// Valid frames decoded but not handed on (still waiting when the sensor closed).
    pub skipped: u64,
    /// Reads that delivered several frames at once (USB adapter latency).
    pub bursts: u64,
    /// Times the sensor was lost (error, silence) and the source reopened it.
    pub reconnects: u64,
    /// Sensor timestamp of the first valid frame, µs (Bota).
    pub first_sensor_time_us: Option<u32>,
    /// Sensor timestamp of the last valid frame, µs (Bota).
    pub last_sensor_time_us: Option<u32>,
}

/// Why a source ended the run by itself (a sensor never does: it is reopened).
#[derive(Clone, Debug, PartialEq)]
pub enum SourceEnd {
    /// Every sample was delivered (a file read to its end).
    Exhausted,
    /// A fault the run cannot go on after (a bad row of a file): the message says where.
    Failed(String),
}

/// Where a source's messages go (faults, reconnects): a bounded queue the daemon
/// prints from another thread, so the reading thread never writes to a terminal.
pub type Log = crossbeam_queue::ArrayQueue<String>;

/// Sends a message to the log; the oldest is dropped when nobody reads it.
pub fn log(log: &Log, message: String) {
    log.force_push(message);
}

/// A stream of wrench samples, read on the daemon's one estimating thread.
pub trait Source: Send {
    /// Waits at most about `timeout` for the sensor and appends every sample it
    /// delivered, in arrival order, to `out` (at most `out`'s spare capacity: a source
    /// reads no more than fits, so nothing decoded is lost). Returns how many.
    /// Faults are logged to `log` and handled inside (reconnect with back-off).
    /// Sample numbers keep counting across reconnects.
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, log: &Log) -> usize;
    /// The counts so far.
    fn counters(&self) -> SourceCounters;
    /// Stops the sensor (a serial sensor: its stream stopped and its port closed,
    /// frames still on the way counted) and returns the final counts.
    fn finish(&mut self) -> SourceCounters {
        self.counters()
    }
    /// The sensor's sample period, s.
    fn sample_period(&self) -> f64;
    /// Set once the source will deliver nothing more (a file's end, or a bad row): the
    /// daemon then ends the run, as at the end of its duration. Never for a sensor.
    fn end(&self) -> Option<&SourceEnd> {
        None
    }
    /// A name for messages.
    fn describe(&self) -> String;
    /// For a simulated source, the true tip of sample `i` of the last poll (base frame).
    fn true_tip(&self, _i: usize) -> Option<glam::DVec3> {
        None
    }
    /// Readies the source for `--busy-poll` ([`super::DaemonConfig::busy_poll`]): the
    /// estimating thread then calls [`Source::poll`] with a zero timeout in a spin, which
    /// must return at once. `Ok`: what was set up, for the log; `Err`: why the source
    /// cannot be spun on (the thread then sleeps in its poll as without the flag).
    fn busy_poll(&mut self) -> Result<String, String> {
        Err("only an ATI sensor's socket is spun on".to_owned())
    }
    /// Where the sensor's data comes from on this machine, for the start-up message: the
    /// CPUs its interrupts go to, the process (and CPU) a simulator runs in. `None`: nothing
    /// known.
    fn placement(&self) -> Option<String> {
        None
    }
    /// For a simulated source, the true shape of the newest sample (base frame).
    fn true_shape(&self) -> Option<&[glam::DVec3]> {
        None
    }
}

#[cfg(feature = "serial")]
/// A sensor on a serial port.
pub struct SerialSource {
    config: ReaderConfig,
    reader: Option<SerialReader>,
    /// The number the next sample gets (counts across reconnects).
    next_sequence: u64,
    /// Counters of readers already closed.
    closed: SourceCounters,
    backoff: Duration,
    retry_at: Instant,
    last_error: Option<String>,
    /// Since when polls returned no frame.
    quiet_since: Option<Instant>,
}

/// Longest wait between two attempts to reopen a lost sensor.
pub const MAX_BACKOFF: Duration = Duration::from_secs(2);

#[cfg(feature = "serial")]
impl SerialSource {
    /// Opens the sensor now; fails with the reader's message (port, baud, what was received).
    pub fn open(config: ReaderConfig) -> Result<Self, ReaderError> {
        let reader = SerialReader::open(config.clone())?;
        Ok(Self {
            config,
            reader: Some(reader),
            next_sequence: 0,
            closed: SourceCounters::default(),
            backoff: Duration::from_millis(100),
            retry_at: Instant::now(),
            last_error: None,
            quiet_since: None,
        })
    }

    fn add_closed(&mut self, c: ReaderCounters) {
        add_reader_counters(&mut self.closed, c);
    }
}

#[cfg(feature = "serial")]
/// Adds one reader's counts to a running total.
fn add_reader_counters(total: &mut SourceCounters, c: ReaderCounters) {
    {
        let f = &mut total.faults;
        let g = c.faults;
        f.bytes_received += g.bytes_received;
        f.frames += g.frames;
        f.crc_errors += g.crc_errors;
        f.bytes_skipped += g.bytes_skipped;
        f.sync_losses += g.sync_losses;
        f.lost_samples += g.lost_samples;
        f.timestamp_irregular += g.timestamp_irregular;
        f.non_finite += g.non_finite;
        f.status_flagged += g.status_flagged;
        f.status_bits_seen |= g.status_bits_seen;
    }
    total.skipped += c.skipped;
    total.bursts += c.bursts;
    total.first_sensor_time_us = total.first_sensor_time_us.or(c.first_sensor_time_us);
    total.last_sensor_time_us = c.last_sensor_time_us.or(total.last_sensor_time_us);
}

#[cfg(feature = "serial")]
impl Source for SerialSource {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, log: &Log) -> usize {
        if let Some(reader) = &mut self.reader {
            let before = out.len();
            match reader.poll(timeout, out) {
                Ok(n) => {
                    for s in &mut out[before..] {
                        s.sequence = self.next_sequence;
                        self.next_sequence += 1;
                    }
                    if n > 0 {
                        self.backoff = Duration::from_millis(100);
                        self.quiet_since = None;
                        return n;
                    }
                    // A line that stays quiet is a lost sensor (unplugged, powered off).
                    let since = *self.quiet_since.get_or_insert_with(Instant::now);
                    if since.elapsed() < self.config.watchdog {
                        return 0;
                    }
                    super::source::log(
                        log,
                        format!(
                            "sensor lost: no valid frame on {} for {} ms; reconnecting",
                            self.config.port,
                            since.elapsed().as_millis()
                        ),
                    );
                }
                Err(e) => super::source::log(log, format!("sensor lost: {e}; reconnecting")),
            }
            self.quiet_since = None;
            let reader = self.reader.take().expect("checked above");
            let counters = reader.counters();
            // Closing a vanished port may fail; its counts are kept either way.
            self.add_closed(reader.close().unwrap_or(counters));
            self.closed.reconnects += 1;
            self.retry_at = Instant::now() + self.backoff;
            return 0;
        }
        let now = Instant::now();
        if now < self.retry_at {
            std::thread::sleep((self.retry_at - now).min(timeout));
            return 0;
        }
        match SerialReader::open(self.config.clone()) {
            Ok(reader) => {
                super::source::log(log, format!("sensor on {} is back", self.config.port));
                self.reader = Some(reader);
                self.last_error = None;
                self.backoff = Duration::from_millis(100);
            }
            Err(e) => {
                let message = e.to_string();
                if self.last_error.as_deref() != Some(message.as_str()) {
                    super::source::log(
                        log,
                        format!("{message}; retrying every {} ms at most", MAX_BACKOFF.as_millis()),
                    );
                    self.last_error = Some(message);
                }
                self.backoff = (self.backoff * 2).min(MAX_BACKOFF);
                self.retry_at = Instant::now() + self.backoff;
            }
        }
        0
    }

    fn counters(&self) -> SourceCounters {
        let mut c = self.closed;
        if let Some(r) = &self.reader {
            add_reader_counters(&mut c, r.counters());
        }
        c
    }

    fn finish(&mut self) -> SourceCounters {
        if let Some(reader) = self.reader.take() {
            let counters = reader.counters();
            match reader.close() {
                Ok(last) => self.add_closed(last),
                // The port went away or did not acknowledge the stop: keep what was
                // counted before, and say so (frames after it are not counted).
                Err(e) => {
                    log::warn!("closing the sensor: {e}");
                    self.add_closed(counters);
                }
            }
        }
        self.closed
    }

    fn placement(&self) -> Option<String> {
        // A USB adapter's interrupts are its host controller's; a built-in port's its own.
        let port = self.config.port.rsplit('/').next().unwrap_or_default();
        let found: Vec<String> = [
            super::realtime::interrupts_of(port, &[port]),
            super::realtime::interrupts_of("USB host controller", &["xhci", "ehci", "ohci", "uhci"]),
        ]
        .into_iter()
        .flatten()
        .collect();
        (!found.is_empty()).then(|| found.join("; "))
    }

    fn sample_period(&self) -> f64 {
        // Robotiq streams at 100 Hz.
        self.config.sample_period_us().map_or(0.01, |us| us * 1e-6)
    }

    fn describe(&self) -> String {
        format!(
            "{} sensor on {} at {} baud",
            self.config.protocol.name(),
            self.config.port,
            self.config.baud
        )
    }
}

/// A scene played in process at the sensor's rate (the daemon's embedded default).
pub struct SimSource {
    source: SimulatedSensor,
    period: f64,
    name: String,
}

impl SimSource {
    /// The scene, in real time.
    pub fn new(scene: Scene, name: String) -> Result<Self, SceneError> {
        let period = Self::sample_period_of(&scene);
        let mounting = scene.mounting;
        Ok(Self {
            source: SimulatedSensor::new(scene, mounting, Pace::RealTime)?,
            period,
            name,
        })
    }
}

impl SimSource {
    /// Also publishes the scene's base orientations to `target` (a loopback address), as
    /// `--base-pose udp://` reads them ([`SimulatedSensor::with_base_pose`]).
    pub fn with_base_pose(mut self, target: std::net::SocketAddr) -> Result<Self, SceneError> {
        self.source = self.source.with_base_pose(target)?;
        Ok(self)
    }

    /// The address the base orientations are sent from (`with_base_pose`).
    pub fn base_pose_sender(&self) -> Result<std::net::SocketAddr, SceneError> {
        self.source.base_pose_sender()
    }

    /// Also sends the scene's actuation setpoints (`[actuation]`) to `target` (a loopback
    /// address), as `--actuation udp://` reads them ([`SimulatedSensor::with_actuation`]);
    /// returns the address they are sent from.
    pub fn with_actuation(mut self, target: std::net::SocketAddr) -> Result<(Self, std::net::SocketAddr), SceneError> {
        self.source = self.source.with_actuation(target)?;
        let from = self.source.actuation_sender()?;
        Ok((self, from))
    }

    /// The sample period a scene's sensor streams at, s.
    pub fn sample_period_of(scene: &Scene) -> f64 {
        scene.sensor.sample_period()
    }
}

impl Source for SimSource {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, _log: &Log) -> usize {
        self.source.poll(timeout, out)
    }

    fn counters(&self) -> SourceCounters {
        SourceCounters {
            faults: *self.source.counters(),
            skipped: self.source.skipped(),
            bursts: self.source.bursts(),
            ..SourceCounters::default()
        }
    }

    fn sample_period(&self) -> f64 {
        self.period
    }

    fn describe(&self) -> String {
        format!("simulated sensor ({})", self.name)
    }

    fn placement(&self) -> Option<String> {
        Some("simulated in this process, on the estimating thread itself".to_owned())
    }

    fn true_tip(&self, i: usize) -> Option<glam::DVec3> {
        self.source.true_tip(i)
    }

    fn true_shape(&self) -> Option<&[glam::DVec3]> {
        Some(&self.source.firmware().last_shape().positions)
    }
}

#[cfg(feature = "ati")]
/// An ATI Net F/T or Axia streaming RDT over UDP ([`crate::sensor::netft`]): every
/// record of every datagram a sample, loss counted from the sequence gaps; a silent
/// device is asked again and said once a second, never given up on.
pub struct AtiSource {
    reader: crate::sensor::netft::NetFtReader,
    timing: crate::sensor::timing::HostTimeMapper,
    next_sequence: u64,
    last_error: Option<String>,
}

#[cfg(feature = "ati")]
impl AtiSource {
    /// Opens the device (reading `/netftapi2.xml` for what the configuration leaves out).
    pub fn open(config: crate::sensor::netft::NetFtConfig) -> Result<Self, crate::sensor::netft::NetFtError> {
        let reader = crate::sensor::netft::NetFtReader::open(config)?;
        Ok(Self {
            timing: crate::sensor::timing::HostTimeMapper::new(reader.sample_period()),
            reader,
            next_sequence: 0,
            last_error: None,
        })
    }
}

#[cfg(feature = "ati")]
impl Source for AtiSource {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, log: &Log) -> usize {
        let before = out.len();
        match self.reader.poll(timeout, out) {
            Ok(n) => {
                if n > 0 && self.last_error.take().is_some() {
                    self::log(log, format!("{} is streaming again", self.reader.describe()));
                }
                // Records have no timestamp: a buffered datagram's are spread back at the period.
                self.timing.map_batch(&mut out[before..]);
                for s in &mut out[before..] {
                    s.sequence = self.next_sequence;
                    self.next_sequence += 1;
                }
                n
            }
            Err(e) => {
                let message = e.to_string();
                self::log(log, message.clone());
                self.last_error = Some(message);
                0
            }
        }
    }

    fn counters(&self) -> SourceCounters {
        let c = self.reader.counters();
        SourceCounters {
            faults: c.codec.faults,
            skipped: c.shed,
            reconnects: c.silences,
            ..SourceCounters::default()
        }
    }

    fn finish(&mut self) -> SourceCounters {
        if let Err(e) = self.reader.stop() {
            log::warn!("stopping the ATI stream: {e}");
        }
        self.counters()
    }

    fn sample_period(&self) -> f64 {
        self.reader.sample_period()
    }

    fn describe(&self) -> String {
        self.reader.describe()
    }

    fn busy_poll(&mut self) -> Result<String, String> {
        let kernel = match self.reader.set_busy_poll(BUSY_POLL_US) {
            Ok(()) => format!("SO_BUSY_POLL {BUSY_POLL_US} us"),
            Err(e) if e.raw_os_error() == Some(libc::EPERM) => "SO_BUSY_POLL refused (EPERM: raising it above \
                 net.core.busy_read needs CAP_NET_ADMIN; the thread spins on the socket all the same)"
                .to_owned(),
            Err(e) => format!("SO_BUSY_POLL not set ({e}; the thread spins on the socket all the same)"),
        };
        Ok(format!("busy-poll: spinning on the RDT socket, recvmmsg; {kernel}"))
    }

    fn placement(&self) -> Option<String> {
        let device = self.reader.config().address;
        if device.ip().is_loopback() {
            // Loopback has no interrupt: the sender's own system call runs the receive
            // (softirq) on the sender's CPU, then wakes the reader.
            let sender = super::realtime::udp_port_owner(device.port())
                .unwrap_or_else(|| format!("the sender of port {} not found in /proc", device.port()));
            Some(format!(
                "loopback: no interrupt (each datagram is delivered in the sender's softirq, on the sender's CPU); {sender}"
            ))
        } else {
            let nics = super::realtime::nic_interrupts();
            (!nics.is_empty()).then(|| nics.join("; "))
        }
    }
}

/// A CSV file of recorded wrenches ([`crate::sensor::csv`]): every row a sample, its `t`
/// the sensor time; the end of the file, or its first bad row, ends the run.
pub struct CsvSource {
    reader: crate::sensor::csv::CsvReader,
    end: Option<SourceEnd>,
}

impl CsvSource {
    /// Opens the file (its header and first rows read now: [`crate::sensor::csv::CsvReader::open`]).
    pub fn open(config: crate::sensor::csv::CsvConfig) -> Result<Self, crate::sensor::csv::CsvError> {
        Ok(Self {
            reader: crate::sensor::csv::CsvReader::open(config)?,
            end: None,
        })
    }

    /// The reader, for what it found at open (its header).
    pub fn reader(&self) -> &crate::sensor::csv::CsvReader {
        &self.reader
    }
}

impl Source for CsvSource {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, _log: &Log) -> usize {
        use crate::sensor::csv::CsvState;
        let n = match self.reader.poll(timeout, out) {
            Ok(n) => n,
            Err(e) => {
                self.end = Some(SourceEnd::Failed(e.to_string()));
                0
            }
        };
        if self.end.is_none() && *self.reader.state() == CsvState::Ended {
            self.end = Some(SourceEnd::Exhausted);
        }
        n
    }

    fn counters(&self) -> SourceCounters {
        let c = self.reader.counters();
        let us = |t: Option<f64>| t.map(crate::sensor::csv::sensor_time_us);
        SourceCounters {
            faults: FaultCounters {
                bytes_received: c.bytes,
                frames: c.rows,
                ..FaultCounters::default()
            },
            first_sensor_time_us: us(c.first_t),
            last_sensor_time_us: us(c.last_t),
            ..SourceCounters::default()
        }
    }

    fn sample_period(&self) -> f64 {
        self.reader.sample_period()
    }

    fn describe(&self) -> String {
        self.reader.describe()
    }

    fn end(&self) -> Option<&SourceEnd> {
        self.end.as_ref()
    }
}

#[cfg(feature = "ati")]
/// What `--busy-poll` asks of the kernel for the RDT socket, µs (`SO_BUSY_POLL`).
pub const BUSY_POLL_US: u32 = 50;
