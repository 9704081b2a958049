//! The reader of an ATI Net F/T or Axia over UDP (`ati:HOST[:PORT]`): the start
//! request, every record of every datagram decoded and mounted on the caller's
//! thread, loss counted from sequence gaps, a re-request after a silence (the device
//! stops streaming when it reboots), the stop request on close.
//!
//! No thread, no slot: [`NetFtReader`] is a plain struct owned by the thread that
//! estimates. [`NetFtReader::poll`] waits at most its timeout for datagrams, pushes a
//! [`WrenchSample`] per record into the caller's vector (never beyond its capacity:
//! the excess is counted shed) and allocates nothing.
//!
//! Counts per unit and the rate come from the `--calib` file's `[ati]` table and
//! [`NetFtConfig::rate_hz`], else from the device's `/netftapi2.xml` (one HTTP GET
//! with a short timeout at open, by `ureq` without TLS, proxies or redirects, to the
//! IP address given: no name is resolved).

use std::io::ErrorKind;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use thiserror::Error;

use super::ati::{self, AtiCounters, AtiDecoder, CountsPerUnit, DeviceConfig, RdtMode, Request, ScaleError};
use super::mounting::Mounting;
use super::sample::WrenchSample;

/// The device's web server port.
pub const DEFAULT_HTTP_PORT: u16 = 80;
/// The path of the device's configuration.
pub const CONFIG_PATH: &str = "/netftapi2.xml";

/// How to reach and read the device. Build with [`NetFtConfig::new`] or
/// [`NetFtConfig::from_spec`], then adjust fields.
#[derive(Clone, Debug, PartialEq)]
pub struct NetFtConfig {
    /// The device's IP address and RDT port (default 49152).
    pub address: SocketAddr,
    /// The device's HTTP port for `/netftapi2.xml`. Default 80.
    pub http_port: u16,
    /// Real-time (one record a datagram) or buffered. Default real-time.
    pub mode: RdtMode,
    /// Counts per N and per N·m; `None` (the default): read from `/netftapi2.xml`.
    pub counts: Option<CountsPerUnit>,
    /// The RDT rate, Hz; `None` (the default): `comrdtrate` from `/netftapi2.xml`.
    pub rate_hz: Option<f64>,
    /// The mounting applied to every sample. Default identity.
    pub mounting: Mounting,
    /// No datagram for this long is reported as [`NetFtError::NoAnswer`]. Default 1 s.
    pub answer_timeout: Duration,
    /// No datagram for this long: the start request is sent again. Default 200 ms.
    pub silence: Duration,
    /// Timeout of the HTTP GET of `/netftapi2.xml`. Default 1 s.
    pub http_timeout: Duration,
    /// Receive buffer asked of the kernel, bytes (it may grant less: `net.core.rmem_max`).
    /// Default 4 MiB: 0.5 s of real-time datagrams at 7 kHz.
    pub receive_buffer: usize,
}

impl NetFtConfig {
    /// Defaults for a device at `address`.
    pub fn new(address: SocketAddr) -> Self {
        Self {
            address,
            http_port: DEFAULT_HTTP_PORT,
            mode: RdtMode::RealTime,
            counts: None,
            rate_hz: None,
            mounting: Mounting::IDENTITY,
            answer_timeout: Duration::from_secs(1),
            silence: Duration::from_millis(200),
            http_timeout: Duration::from_secs(1),
            receive_buffer: 4 << 20,
        }
    }

    /// Parses `HOST[:PORT][,http=PORT][,buffered|,realtime]` (what follows `ati:`).
    /// HOST is an IP address (`[v6]` with a port): no name is looked up.
    pub fn from_spec(spec: &str) -> Result<Self, NetFtError> {
        let bad = |expected: &str| NetFtError::Spec {
            given: spec.to_owned(),
            expected: expected.to_owned(),
        };
        let mut parts = spec.split(',');
        let host = parts.next().unwrap_or("").trim();
        let address = if let Ok(a) = host.parse::<SocketAddr>() {
            a
        } else if let Ok(ip) = host.trim_start_matches('[').trim_end_matches(']').parse::<IpAddr>() {
            SocketAddr::new(ip, ati::DEFAULT_PORT)
        } else {
            return Err(bad(
                "an IP address with an optional port (192.168.1.1, 192.168.1.1:49152, [fe80::1]:49152); \
                 no host name is looked up",
            ));
        };
        if address.port() == 0 {
            return Err(bad(
                "a port from 1 to 65535 (port 0 is no device's: the device streams from 49152 unless set otherwise)",
            ));
        }
        let mut config = Self::new(address);
        for opt in parts {
            match opt.trim() {
                "buffered" => config.mode = RdtMode::Buffered,
                "realtime" | "real-time" => config.mode = RdtMode::RealTime,
                o => match o.strip_prefix("http=").map(str::parse::<u16>) {
                    Some(Ok(p)) if p > 0 => config.http_port = p,
                    _ => {
                        return Err(bad(
                            "options `http=PORT` (1-65535), `buffered` or `realtime` after commas",
                        ));
                    }
                },
            }
        }
        Ok(config)
    }

    /// The URL of the device's configuration.
    pub fn config_url(&self) -> String {
        let host = match self.address.ip() {
            IpAddr::V4(ip) => ip.to_string(),
            IpAddr::V6(ip) => format!("[{ip}]"),
        };
        format!("http://{host}:{}{CONFIG_PATH}", self.http_port)
    }
}

/// Why the reader could not start or read.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum NetFtError {
    /// The `ati:` argument cannot be used.
    #[error("ati:{given}: expected {expected}")]
    Spec {
        /// What was given.
        given: String,
        /// What it must be.
        expected: String,
    },
    /// No datagram came in time.
    #[error(
        "no RDT data from {ip} port {port} within {waited_ms} ms{refused}: check the Net F/T's IP address \
         (its web page should open at http://{ip}/), that RDT output is enabled on its communication \
         settings page, and that no firewall blocks UDP port {port} (both ways: the data comes back from \
         the device to this host)"
    )]
    NoAnswer {
        /// The device's address.
        ip: IpAddr,
        /// The RDT port.
        port: u16,
        /// How long the reader waited since the last datagram or request.
        waited_ms: u64,
        /// Empty, or why nothing can answer (ICMP port unreachable).
        refused: String,
    },
    /// `/netftapi2.xml` could not be read.
    #[error(
        "cannot read {url}: {message} (is the device's web server enabled? or give the counts per unit \
         in the --calib file's [ati] table (counts_per_force, counts_per_torque) and the rate)"
    )]
    Http {
        /// The URL.
        url: String,
        /// What went wrong.
        message: String,
    },
    /// `/netftapi2.xml` was read but a field cannot be used.
    #[error("{url}: {source}")]
    Config {
        /// The URL.
        url: String,
        /// The field and what is wrong with it.
        source: ScaleError,
    },
    /// A value of the configuration cannot be used.
    #[error("{0}")]
    Invalid(String),
    /// A socket call failed.
    #[error("UDP to {address}: {message}")]
    Io {
        /// The device's address.
        address: SocketAddr,
        /// The system's message.
        message: String,
    },
}

/// What the reader counted: the codec's counts and its own.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct NetFtCounters {
    /// The decoder's counts (`faults.frames` records decoded and handed on,
    /// `faults.lost_samples` records lost by sequence gaps, bad-length datagrams, ...).
    pub codec: AtiCounters,
    /// Samples pushed to the caller's vectors.
    pub samples: u64,
    /// Records decoded that did not fit in the caller's vector: shed, counted.
    pub shed: u64,
    /// Start requests sent (the first one and every re-request after a silence).
    pub start_requests: u64,
    /// Times the silence lasted [`NetFtConfig::answer_timeout`] and was reported.
    pub silences: u64,
    /// Receives refused (ICMP port unreachable: nothing listening at the address).
    pub refused: u64,
    /// The kernel's receive buffer, bytes (as it reports it).
    pub receive_buffer: usize,
    /// rdt_sequence of the first record decoded (pushed or shed).
    pub first_rdt_sequence: Option<u32>,
    /// rdt_sequence of the last record decoded (pushed or shed).
    pub last_rdt_sequence: Option<u32>,
}

impl NetFtCounters {
    /// Records lost on the way (sequence gaps) and shed here.
    pub fn not_estimated(&self) -> u64 {
        self.codec.faults.lost_samples + self.shed
    }
}

/// A sample with the record it came from (for callers that keep the device's sequence numbers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NetFtSample {
    /// The sample, as [`NetFtReader::poll`] hands it on.
    pub sample: WrenchSample,
    /// The record's fields as on the wire (sequence numbers, status, counts).
    pub record: ati::RdtRecord,
}

/// A Net F/T or Axia streaming RDT to this host; owned by the caller's thread.
pub struct NetFtReader {
    config: NetFtConfig,
    socket: UdpSocket,
    decoder: AtiDecoder,
    /// [`RECV_BATCH`] slots of [`SLOT`] bytes: the datagrams of one `recvmmsg`.
    buf: Box<[u8]>,
    /// The most records a datagram has held so far (at least 1): how many datagrams one
    /// receive may take while the caller's vector has room for all their records.
    max_records: usize,
    counters: NetFtCounters,
    sequence: u64,
    rate_hz: f64,
    /// When the last datagram (or, before any, the first start request) came.
    last_rx: Instant,
    last_request: Instant,
    last_reported: Instant,
    streaming: bool,
}

impl std::fmt::Debug for NetFtReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NetFtReader")
            .field("config", &self.config)
            .field("counters", &self.counters())
            .field("streaming", &self.streaming)
            .finish_non_exhaustive()
    }
}

fn io_err(address: SocketAddr) -> impl Fn(std::io::Error) -> NetFtError {
    move |e| NetFtError::Io {
        address,
        message: e.to_string(),
    }
}

/// Reads the device's `/netftapi2.xml` (one GET, IP address only, no proxy, no redirect).
pub fn fetch_device_config(config: &NetFtConfig) -> Result<DeviceConfig, NetFtError> {
    let url = config.config_url();
    let http = |message: String| NetFtError::Http {
        url: url.clone(),
        message,
    };
    let agent: ureq::Agent = ureq::Agent::config_builder()
        .timeout_global(Some(config.http_timeout))
        .proxy(None)
        .max_redirects(0)
        .build()
        .into();
    let mut response = agent.get(&url).call().map_err(|e| http(e.to_string()))?;
    let text = response
        .body_mut()
        .with_config()
        .limit(1 << 20)
        .read_to_string()
        .map_err(|e| http(e.to_string()))?;
    DeviceConfig::from_xml(&text).map_err(|source| NetFtError::Config { url, source })
}

impl NetFtReader {
    /// Reads `/netftapi2.xml` if the counts or the rate are not given, opens a UDP
    /// socket to the device, sends the start request and waits up to
    /// [`NetFtConfig::answer_timeout`] for the first datagram (left for [`NetFtReader::poll`]).
    pub fn open(config: NetFtConfig) -> Result<Self, NetFtError> {
        let device = match (config.counts, config.rate_hz) {
            (Some(_), Some(_)) => None,
            _ => Some(fetch_device_config(&config)?),
        };
        let counts = match (config.counts, &device) {
            (Some(c), _) => c,
            (None, Some(d)) => d.counts_per_unit().map_err(|source| NetFtError::Config {
                url: config.config_url(),
                source,
            })?,
            (None, None) => unreachable!("fetched when absent"),
        };
        let rate_hz = config.rate_hz.or(device.as_ref().map(|d| d.rdt_rate_hz)).unwrap_or(0.0);
        if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 2.0 * ati::MAX_RATE_HZ) {
            return Err(NetFtError::Invalid(format!(
                "RDT rate {rate_hz} Hz: must be in (0, {}] Hz",
                2.0 * ati::MAX_RATE_HZ
            )));
        }
        let mut decoder = AtiDecoder::new(counts);
        decoder.set_ft_step(device.as_ref().and_then(DeviceConfig::ft_step));
        let address = config.address;
        let err = io_err(address);
        let local: SocketAddr = match address.ip() {
            IpAddr::V4(ip) if ip.is_loopback() => (Ipv4Addr::LOCALHOST, 0).into(),
            IpAddr::V4(_) => (Ipv4Addr::UNSPECIFIED, 0).into(),
            IpAddr::V6(ip) if ip.is_loopback() => (Ipv6Addr::LOCALHOST, 0).into(),
            IpAddr::V6(_) => (Ipv6Addr::UNSPECIFIED, 0).into(),
        };
        let socket = UdpSocket::bind(local).map_err(&err)?;
        // Connected: only the device's datagrams are received, and an ICMP "port
        // unreachable" comes back as a refused receive.
        socket.connect(address).map_err(&err)?;
        socket.set_nonblocking(true).map_err(&err)?;
        let receive_buffer = set_receive_buffer(&socket, config.receive_buffer);
        let now = Instant::now();
        let mut reader = Self {
            decoder,
            socket,
            buf: vec![0u8; SLOT * RECV_BATCH].into_boxed_slice(),
            max_records: 1,
            counters: NetFtCounters {
                receive_buffer,
                ..NetFtCounters::default()
            },
            sequence: 0,
            rate_hz,
            last_rx: now,
            last_request: now,
            last_reported: now,
            streaming: true,
            config,
        };
        reader.request_start(now)?;
        let deadline = now + reader.config.answer_timeout;
        loop {
            match reader.socket.peek(&mut reader.buf[..1]) {
                Ok(_) => break,
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => reader.counters.refused += 1,
                Err(e) if e.kind() == ErrorKind::WouldBlock => {}
                // A datagram longer than the peek buffer is still a datagram.
                Err(e) if e.raw_os_error() == Some(libc::EMSGSIZE) => break,
                Err(e) => return Err(err(e)),
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(reader.no_answer(now));
            }
            if now - reader.last_request >= reader.config.silence {
                reader.request_start(now)?;
            }
            let wake = deadline.min(reader.last_request + reader.config.silence);
            reader.wait(wake.saturating_duration_since(now))?;
        }
        let now = Instant::now();
        reader.last_rx = now;
        reader.last_reported = now;
        Ok(reader)
    }

    fn no_answer(&self, now: Instant) -> NetFtError {
        NetFtError::NoAnswer {
            ip: self.config.address.ip(),
            port: self.config.address.port(),
            waited_ms: now.saturating_duration_since(self.last_rx).as_millis() as u64,
            refused: if self.counters.refused > 0 {
                " (refused: nothing listens at that address and port)".to_owned()
            } else {
                String::new()
            },
        }
    }

    fn send(&self, request: Request) -> Result<(), NetFtError> {
        match self.socket.send(&request.encode()) {
            Ok(_) => Ok(()),
            // A refusal of an earlier datagram may surface here; the request is retried later.
            Err(e) if matches!(e.kind(), ErrorKind::ConnectionRefused | ErrorKind::WouldBlock) => Ok(()),
            Err(e) => Err(io_err(self.config.address)(e)),
        }
    }

    fn request_start(&mut self, now: Instant) -> Result<(), NetFtError> {
        self.send(Request::start(self.config.mode))?;
        self.counters.start_requests += 1;
        self.last_request = now;
        Ok(())
    }

    /// Waits until the socket is readable or `timeout` passed (no allocation).
    fn wait(&self, timeout: Duration) -> Result<(), NetFtError> {
        wait_readable(&self.socket, timeout).map_err(io_err(self.config.address))
    }

    /// Waits at most `timeout` for datagrams; decodes every record of the datagrams
    /// received (up to [`RECV_BATCH`] a call; the rest wait for the next), in order, mounts it, stamps it with the time its datagram was
    /// received, and pushes it to `out`. Returns how many were pushed (0 after the
    /// timeout). Records beyond `out.capacity()` are counted shed, never pushed; a
    /// full `out` returns 0 at once (datagrams wait in the kernel's buffer).
    ///
    /// After [`NetFtConfig::silence`] without a datagram the start request is sent
    /// again (every `silence`), and after [`NetFtConfig::answer_timeout`] the silence
    /// is reported as [`NetFtError::NoAnswer`] (once per `answer_timeout`); the reader
    /// stays usable: the next call goes on waiting and re-requesting. Allocates nothing.
    pub fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>) -> Result<usize, NetFtError> {
        self.poll_into(timeout, out, |sample, _| sample)
    }

    /// [`NetFtReader::poll`], each sample with its record (sequence numbers, status, counts).
    pub fn poll_records(&mut self, timeout: Duration, out: &mut Vec<NetFtSample>) -> Result<usize, NetFtError> {
        self.poll_into(timeout, out, |sample, record| NetFtSample {
            sample,
            record: *record,
        })
    }

    fn poll_into<T>(
        &mut self,
        timeout: Duration,
        out: &mut Vec<T>,
        make: impl Fn(WrenchSample, &ati::RdtRecord) -> T + Copy,
    ) -> Result<usize, NetFtError> {
        let deadline = Instant::now() + timeout;
        let mut pushed = 0;
        loop {
            if out.len() >= out.capacity() {
                return Ok(pushed);
            }
            pushed += self.drain(out, make)?;
            if pushed > 0 {
                return Ok(pushed);
            }
            let now = Instant::now();
            if self.streaming {
                let silent = now.saturating_duration_since(self.last_rx);
                if silent >= self.config.silence
                    && now.saturating_duration_since(self.last_request) >= self.config.silence
                {
                    self.request_start(now)?;
                    // A rebooted device starts a new sequence: follow it at once.
                    self.decoder.expect_restart();
                }
                if silent >= self.config.answer_timeout
                    && now.saturating_duration_since(self.last_reported) >= self.config.answer_timeout
                {
                    self.last_reported = now;
                    self.counters.silences += 1;
                    return Err(self.no_answer(now));
                }
            }
            if now >= deadline {
                return Ok(0);
            }
            let mut wake = deadline;
            if self.streaming {
                let (s, a) = (self.config.silence, self.config.answer_timeout);
                let next_request = (self.last_rx + s).max(self.last_request + s);
                let next_report = (self.last_rx + a).max(self.last_reported + a);
                wake = wake.min(next_request).min(next_report).max(now);
            }
            self.wait(wake - now)?;
        }
    }

    /// Receives the datagrams waiting, up to [`RECV_BATCH`] in one system call (`recvmmsg`
    /// on Linux), as many as surely fit in `out`: one batch a call, so that a backlog's
    /// first records are estimated while the rest wait in the kernel, not behind their
    /// reading (each record's latency runs from the receive that delivered it).
    fn drain<T>(
        &mut self,
        out: &mut Vec<T>,
        make: impl Fn(WrenchSample, &ati::RdtRecord) -> T,
    ) -> Result<usize, NetFtError> {
        let mut pushed = 0;
        while out.len() < out.capacity() && pushed == 0 {
            let room = (out.capacity() - out.len()) / self.max_records;
            let mut lens = [0usize; RECV_BATCH];
            let wanted = room.clamp(1, RECV_BATCH);
            let got = match recv_many(&self.socket, &mut self.buf, &mut lens[..wanted]) {
                Ok(got) => got,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::ConnectionRefused => {
                    self.counters.refused += 1;
                    continue;
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(e) => return Err(io_err(self.config.address)(e)),
            };
            if got == 0 {
                break;
            }
            let host_time = Instant::now();
            self.last_rx = host_time;
            self.last_reported = host_time;
            let Self {
                decoder,
                buf,
                counters,
                sequence,
                config,
                max_records,
                ..
            } = self;
            for (slot, &len) in lens[..got].iter().enumerate() {
                let datagram = &buf[slot * SLOT..slot * SLOT + len];
                *max_records = (*max_records).max(len / ati::RECORD_LEN);
                decoder.push_datagram(datagram, |f| {
                    let rdt = Some(f.record.rdt_sequence);
                    counters.first_rdt_sequence = counters.first_rdt_sequence.or(rdt);
                    counters.last_rdt_sequence = rdt;
                    if out.len() < out.capacity() {
                        let sample = WrenchSample {
                            host_time,
                            read_time: host_time,
                            sensor_time_us: None,
                            wrench: config.mounting.apply(&f.frame.wrench),
                            status: f.frame.status,
                            sequence: *sequence,
                        };
                        out.push(make(sample, &f.record));
                        *sequence += 1;
                        counters.samples += 1;
                        pushed += 1;
                    } else {
                        counters.shed += 1;
                    }
                });
            }
        }
        Ok(pushed)
    }

    /// Asks the kernel to busy-poll the device's receive queue for up to `us` µs on a
    /// receive (`SO_BUSY_POLL`, for `rodshape run --busy-poll`); raising it above
    /// `net.core.busy_read` needs CAP_NET_ADMIN (else EPERM). It helps only on a NIC
    /// whose driver polls (NAPI), not on loopback.
    pub fn set_busy_poll(&self, us: u32) -> std::io::Result<()> {
        #[cfg(target_os = "linux")]
        {
            let us = libc::c_int::try_from(us).unwrap_or(libc::c_int::MAX);
            set_int_option(&self.socket, libc::SOL_SOCKET, libc::SO_BUSY_POLL, us)
        }
        #[cfg(not(target_os = "linux"))]
        {
            let _ = us;
            Err(std::io::ErrorKind::Unsupported.into())
        }
    }

    /// The address this host receives the device's datagrams on.
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    /// Sends the stop request; records still on the way are delivered by
    /// [`NetFtReader::poll`], and no start request is sent again.
    pub fn stop(&mut self) -> Result<(), NetFtError> {
        self.streaming = false;
        self.send(Request::STOP)
    }

    /// Sends the device's software-bias request (command 0x0042: it tares itself).
    pub fn set_software_bias(&mut self) -> Result<(), NetFtError> {
        self.send(Request {
            command: ati::Command::SetSoftwareBias,
            sample_count: 0,
        })
    }

    /// The counts so far.
    pub fn counters(&self) -> NetFtCounters {
        NetFtCounters {
            codec: *self.decoder.counters(),
            ..self.counters
        }
    }

    /// The scaling in use (from the calibration file or the device).
    pub fn counts_per_unit(&self) -> CountsPerUnit {
        self.decoder.scale()
    }

    /// The sensor's sample period (one record), s.
    pub fn sample_period(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The configuration the reader runs with.
    pub fn config(&self) -> &NetFtConfig {
        &self.config
    }

    /// A name for messages.
    pub fn describe(&self) -> String {
        format!(
            "ATI Net F/T at {} ({} RDT, {} Hz, {} counts/N, {} counts/N·m)",
            self.config.address,
            match self.config.mode {
                RdtMode::RealTime => "real-time",
                RdtMode::Buffered => "buffered",
            },
            self.rate_hz,
            self.decoder.scale().counts_per_force(),
            self.decoder.scale().counts_per_torque()
        )
    }

    /// Sends the stop request (unless [`NetFtReader::stop`] did) and closes the socket;
    /// returns the final counts.
    pub fn close(mut self) -> Result<NetFtCounters, NetFtError> {
        let stopped = if self.streaming { self.stop() } else { Ok(()) };
        let counters = self.counters();
        stopped.map(|()| counters)
    }
}

impl Drop for NetFtReader {
    fn drop(&mut self) {
        if self.streaming {
            let _ = self.stop();
        }
    }
}

/// A slot of the receive buffer: the largest datagram and a byte (a longer one is cut
/// to more than [`ati::MAX_DATAGRAM`] and refused by its length).
const SLOT: usize = ati::MAX_DATAGRAM + 1;

/// Most datagrams taken in one receive (buffered RDT, or a backlog after a pause).
pub const RECV_BATCH: usize = 16;

/// Receives up to `lens.len()` (at most [`RECV_BATCH`]) datagrams waiting on the
/// non-blocking `socket` into `buf`'s [`SLOT`]-byte slots, their lengths into `lens`;
/// returns how many (an error, `WouldBlock` included, when none).
#[cfg(target_os = "linux")]
fn recv_many(socket: &UdpSocket, buf: &mut [u8], lens: &mut [usize]) -> std::io::Result<usize> {
    use std::os::fd::AsRawFd;
    let n = lens.len().min(RECV_BATCH).min(buf.len() / SLOT);
    // SAFETY: zeroed iovec and mmsghdr are valid (null pointers, zero lengths). Each of the
    // first `n` iovecs points at its own SLOT bytes of `buf` (n * SLOT <= buf.len()), which
    // stays mutably borrowed, unused elsewhere, for the call; each header names one iovec of
    // the array, which outlives the call; recvmmsg writes at most `n` headers' msg_len and
    // msg_flags and at most iov_len bytes into each slot. No name or control buffer is given.
    let got = unsafe {
        let mut iov: [libc::iovec; RECV_BATCH] = std::mem::zeroed();
        let mut msgs: [libc::mmsghdr; RECV_BATCH] = std::mem::zeroed();
        let base = buf.as_mut_ptr();
        for (i, (v, m)) in iov.iter_mut().zip(msgs.iter_mut()).take(n).enumerate() {
            v.iov_base = base.add(i * SLOT).cast();
            v.iov_len = SLOT;
            m.msg_hdr.msg_iov = v;
            m.msg_hdr.msg_iovlen = 1;
        }
        let rc = libc::recvmmsg(
            socket.as_raw_fd(),
            msgs.as_mut_ptr(),
            n as libc::c_uint,
            libc::MSG_DONTWAIT,
            std::ptr::null_mut(),
        );
        if rc < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let got = rc as usize;
        for (len, m) in lens.iter_mut().zip(&msgs[..got]) {
            *len = (m.msg_len as usize).min(SLOT);
        }
        got
    };
    Ok(got)
}

/// One datagram a call where there is no `recvmmsg`.
#[cfg(not(target_os = "linux"))]
fn recv_many(socket: &UdpSocket, buf: &mut [u8], lens: &mut [usize]) -> std::io::Result<usize> {
    match lens.first_mut() {
        Some(len) => {
            *len = socket.recv(&mut buf[..SLOT])?;
            Ok(1)
        }
        None => Ok(0),
    }
}

/// Sets an integer socket option.
#[cfg(unix)]
fn set_int_option(
    socket: &UdpSocket,
    level: libc::c_int,
    name: libc::c_int,
    value: libc::c_int,
) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let size = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: the fd is an open socket; the option value points at a c_int of `size` bytes.
    let rc = unsafe { libc::setsockopt(socket.as_raw_fd(), level, name, (&raw const value).cast(), size) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Asks for a receive buffer of `bytes` and returns what the kernel granted.
fn set_receive_buffer(socket: &UdpSocket, bytes: usize) -> usize {
    #[cfg(unix)]
    {
        use std::os::fd::AsRawFd;
        let want = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
        // Refused or not, what the kernel holds is read back below.
        let _ = set_int_option(socket, libc::SOL_SOCKET, libc::SO_RCVBUF, want);
        let mut got: libc::c_int = 0;
        let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: the fd is an open socket; `got` and `len` are valid for writes.
        let rc = unsafe {
            libc::getsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&raw mut got).cast(),
                &mut len,
            )
        };
        if rc == 0 { usize::try_from(got).unwrap_or(0) } else { 0 }
    }
    #[cfg(not(unix))]
    {
        let _ = (socket, bytes);
        0
    }
}

/// Waits until `socket` is readable (or has an error to report) or `timeout` passed.
pub(crate) fn wait_readable(socket: &UdpSocket, timeout: Duration) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let mut fd = libc::pollfd {
            fd: socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = libc::timespec {
            tv_sec: timeout.as_secs().min(i32::MAX as u64) as libc::time_t,
            tv_nsec: libc::c_long::from(timeout.subsec_nanos() as i32),
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let rc = unsafe { libc::ppoll(&mut fd, 1, &ts, std::ptr::null()) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != ErrorKind::Interrupted {
                return Err(e);
            }
        }
        Ok(())
    }
    #[cfg(not(target_os = "linux"))]
    {
        socket.set_nonblocking(false)?;
        socket.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        let mut b = [0u8; 1];
        let _ = socket.peek(&mut b);
        socket.set_nonblocking(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_take_ip_addresses_only() {
        let c = NetFtConfig::from_spec("192.168.1.1").unwrap();
        assert_eq!(c.address, "192.168.1.1:49152".parse().unwrap());
        assert_eq!(c.config_url(), "http://192.168.1.1:80/netftapi2.xml");
        let c = NetFtConfig::from_spec("127.0.0.1:5000,http=8080,buffered").unwrap();
        assert_eq!((c.address.port(), c.http_port, c.mode), (5000, 8080, RdtMode::Buffered));
        let c = NetFtConfig::from_spec("[::1]:49153").unwrap();
        assert_eq!(c.config_url(), "http://[::1]:80/netftapi2.xml");
        assert_eq!(NetFtConfig::from_spec("::1").unwrap().address.port(), 49152);
        for bad in ["netft.local", "", "192.168.1.1:99999", "1.2.3.4,http=0", "1.2.3.4,fast"] {
            let e = NetFtConfig::from_spec(bad).unwrap_err().to_string();
            assert!(e.contains("expected"), "{bad}: {e}");
        }
        let e = NetFtConfig::from_spec("netft.local").unwrap_err().to_string();
        assert!(e.contains("no host name is looked up"), "{e}");
    }

    #[test]
    fn nothing_listening_is_an_error_naming_address_port_and_what_to_check() {
        // A loopback port nobody listens on: bind one, learn its number, close it.
        let port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let mut c = NetFtConfig::new((Ipv4Addr::LOCALHOST, port).into());
        c.counts = Some(CountsPerUnit::new(1e6, 1e6).unwrap());
        c.rate_hz = Some(1000.0);
        let t = Instant::now();
        let e = NetFtReader::open(c).unwrap_err();
        let waited = t.elapsed();
        let text = e.to_string();
        assert!(matches!(e, NetFtError::NoAnswer { .. }), "{text}");
        for part in ["127.0.0.1", &port.to_string(), "RDT", "firewall", "IP address"] {
            assert!(text.contains(part), "{part}: {text}");
        }
        assert!(waited >= Duration::from_millis(900), "{waited:?}");
    }

    #[test]
    fn no_web_server_is_an_error_naming_the_url_and_the_alternative() {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut c = NetFtConfig::new((Ipv4Addr::LOCALHOST, 49152).into());
        c.http_port = port;
        let e = NetFtReader::open(c).unwrap_err().to_string();
        assert!(e.contains(&format!("http://127.0.0.1:{port}/netftapi2.xml")), "{e}");
        assert!(e.contains("counts_per_force"), "{e}");
    }
}
