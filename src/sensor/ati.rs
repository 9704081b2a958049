//! ATI Net F/T and Axia over Ethernet: RDT (raw data transfer) over UDP, sans-I/O
//! (docs/PROTOCOLS.md, "ATI Net F/T and Axia"): the 8-byte request, the 36-byte record,
//! datagrams of one record (real-time) or several (buffered), counts-per-unit
//! scaling, and the device's `/netftapi2.xml` configuration.
//!
//! Record, big-endian: u32 rdt_sequence (one per record sent), u32 ft_sequence (the
//! device's internal sample counter), u32 status (non-zero: do not trust), 6 x i32
//! counts Fx Fy Fz Tx Ty Tz. Records carry no checksum and no header: a datagram is
//! rejected when its length is not a whole number of records, and a record when its
//! rdt_sequence does not continue the stream ([`AtiDecoder`]).

use std::fmt;

use thiserror::Error;

use super::counters::FaultCounters;
use super::sample::{SensorReading, SensorStatus, SensorWrench};

/// The device's RDT port.
pub const DEFAULT_PORT: u16 = 49152;
/// Length of one record, bytes.
pub const RECORD_LEN: usize = 36;
/// Length of one request, bytes.
pub const REQUEST_LEN: usize = 8;
/// The first two bytes of every request.
pub const REQUEST_HEADER: u16 = 0x1234;
/// The fastest RDT output rate of the devices, Hz.
pub const MAX_RATE_HZ: f64 = 7000.0;
/// The largest UDP payload over IPv4: no datagram can be longer.
pub const MAX_DATAGRAM: usize = 65_507;
/// The most records one datagram can hold.
pub const RDT_MAX_RECORDS: usize = MAX_DATAGRAM / RECORD_LEN;
/// Forward steps of rdt_sequence up to this many records are counted as lost records;
/// a longer jump (150 s at 7 kHz) is not a gap but a different stream.
pub const MAX_COUNTED_GAP: u32 = 1 << 20;
/// Records in a row that continue each other but not the stream before them: the
/// device restarted its sequence (a reboot), and the decoder follows the new one.
pub const RESTART_AFTER: u32 = 3;

/// An RDT command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum Command {
    /// Stop streaming.
    Stop = 0x0000,
    /// Start real-time streaming: one record a datagram.
    StartRealTime = 0x0002,
    /// Start buffered streaming: several records a datagram.
    StartBuffered = 0x0003,
    /// Set the software bias (the device tares itself on its current reading).
    SetSoftwareBias = 0x0042,
}

impl Command {
    /// The command of a code, if it is one.
    pub const fn from_code(code: u16) -> Option<Self> {
        match code {
            0x0000 => Some(Command::Stop),
            0x0002 => Some(Command::StartRealTime),
            0x0003 => Some(Command::StartBuffered),
            0x0042 => Some(Command::SetSoftwareBias),
            _ => None,
        }
    }
}

/// One request: u16 0x1234, u16 command, u32 sample count (0 = endless), big-endian.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Request {
    /// What to do.
    pub command: Command,
    /// Records to send before stopping; 0 = until stopped.
    pub sample_count: u32,
}

impl Request {
    /// Start streaming in `mode`, endless.
    pub const fn start(mode: RdtMode) -> Self {
        Self {
            command: match mode {
                RdtMode::RealTime => Command::StartRealTime,
                RdtMode::Buffered => Command::StartBuffered,
            },
            sample_count: 0,
        }
    }

    /// Stop streaming.
    pub const STOP: Self = Self {
        command: Command::Stop,
        sample_count: 0,
    };

    /// The 8 bytes on the wire.
    pub fn encode(&self) -> [u8; REQUEST_LEN] {
        let mut b = [0u8; REQUEST_LEN];
        b[..2].copy_from_slice(&REQUEST_HEADER.to_be_bytes());
        b[2..4].copy_from_slice(&(self.command as u16).to_be_bytes());
        b[4..].copy_from_slice(&self.sample_count.to_be_bytes());
        b
    }

    /// Parses a datagram as a request (what the device does); `None` unless it is
    /// exactly 8 bytes with the header and a known command.
    pub fn decode(d: &[u8]) -> Option<Self> {
        let b: &[u8; REQUEST_LEN] = d.try_into().ok()?;
        if u16::from_be_bytes([b[0], b[1]]) != REQUEST_HEADER {
            return None;
        }
        Some(Self {
            command: Command::from_code(u16::from_be_bytes([b[2], b[3]]))?,
            sample_count: u32::from_be_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

/// How the device streams.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RdtMode {
    /// One record a datagram (command 0x0002).
    #[default]
    RealTime,
    /// Several records a datagram (command 0x0003).
    Buffered,
}

/// The record's status word. Only zero / non-zero is confirmed (docs/PROTOCOLS.md):
/// non-zero means the counts are not to be trusted; the meaning of each bit is
/// the device's (its manual's "system status code"), kept here as raw flags.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct AtiStatus(pub u32);

impl AtiStatus {
    /// True when no bit is set.
    pub const fn is_ok(self) -> bool {
        self.0 == 0
    }

    /// True when every bit of `mask` is set.
    pub const fn has(self, mask: u32) -> bool {
        self.0 & mask == mask
    }

    /// The bits set, lowest first.
    pub fn bits(self) -> impl Iterator<Item = u32> {
        (0..32).filter(move |b| self.0 & (1 << b) != 0)
    }

    /// As the common status: any bit set is [`SensorStatus::INVALID_MEASUREMENTS`]
    /// (do not trust the wrench); zero is zero.
    pub const fn to_sensor_status(self) -> SensorStatus {
        SensorStatus(if self.0 == 0 {
            0
        } else {
            SensorStatus::INVALID_MEASUREMENTS
        })
    }
}

impl fmt::Display for AtiStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:#010x}", self.0)
    }
}

/// One RDT record's fields, as on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct RdtRecord {
    /// Increments by one for every record the device sends (wraps at 2³²).
    pub rdt_sequence: u32,
    /// The device's internal sample counter at this record (wraps at 2³²).
    pub ft_sequence: u32,
    /// Status word; non-zero: do not trust the counts.
    pub status: AtiStatus,
    /// Fx, Fy, Fz, Tx, Ty, Tz in counts.
    pub counts: [i32; 6],
}

impl RdtRecord {
    /// The 36 bytes of this record.
    pub fn encode(&self) -> [u8; RECORD_LEN] {
        let mut b = [0u8; RECORD_LEN];
        b[0..4].copy_from_slice(&self.rdt_sequence.to_be_bytes());
        b[4..8].copy_from_slice(&self.ft_sequence.to_be_bytes());
        b[8..12].copy_from_slice(&self.status.0.to_be_bytes());
        for (i, c) in self.counts.iter().enumerate() {
            b[12 + 4 * i..16 + 4 * i].copy_from_slice(&c.to_be_bytes());
        }
        b
    }

    /// Parses 36 bytes (every bit pattern is a record).
    pub fn decode(b: &[u8; RECORD_LEN]) -> Self {
        let u = |o: usize| u32::from_be_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
        let mut counts = [0i32; 6];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = u(12 + 4 * i) as i32;
        }
        Self {
            rdt_sequence: u(0),
            ft_sequence: u(4),
            status: AtiStatus(u(8)),
            counts,
        }
    }
}

/// Why counts per unit or the device configuration cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ScaleError {
    /// A counts-per-unit value that is zero, negative or not finite.
    #[error("{field} = {value}: counts per unit must be a finite number greater than 0 (never guessed)")]
    NotPositive {
        /// The field (`cfgcpf`, `counts_per_force`, ...).
        field: &'static str,
        /// The value found.
        value: String,
    },
    /// A unit name that is not known.
    #[error("{field} = {value:?}: unknown unit (known: {known})")]
    UnknownUnit {
        /// `scfgfu` or `scfgtu`.
        field: &'static str,
        /// The value found.
        value: String,
        /// The names that are known.
        known: &'static str,
    },
    /// The XML is not well-formed.
    #[error("netftapi2.xml does not parse: {0}")]
    Xml(String),
    /// A field the configuration needs is absent.
    #[error("netftapi2.xml: field <{field}> is missing")]
    Missing {
        /// The element name.
        field: &'static str,
    },
    /// A field whose text is not what it must be.
    #[error("netftapi2.xml: field <{field}> = {value:?}: {expected}")]
    Invalid {
        /// The element name.
        field: &'static str,
        /// Its text.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
}

impl ScaleError {
    /// The field or key the error is about, when it names one.
    pub fn field(&self) -> Option<&'static str> {
        match self {
            ScaleError::NotPositive { field, .. }
            | ScaleError::UnknownUnit { field, .. }
            | ScaleError::Missing { field }
            | ScaleError::Invalid { field, .. } => Some(field),
            ScaleError::Xml(_) => None,
        }
    }
}

/// Force units the devices report (`scfgfu`), in newtons per unit.
pub const FORCE_UNITS: [(&str, f64); 6] = [
    ("N", 1.0),
    ("kN", 1e3),
    ("lbf", 4.448_221_615_260_5),
    ("klbf", 4_448.221_615_260_5),
    ("kgf", 9.806_65),
    ("gf", 9.806_65e-3),
];
/// Torque units the devices report (`scfgtu`), in newton-metres per unit.
/// Names are matched ignoring case, `-`, `·`, `.` and spaces (`N-m`, `Nm`, `N·m`).
pub const TORQUE_UNITS: [(&str, f64); 7] = [
    ("Nm", 1.0),
    ("Nmm", 1e-3),
    ("kNm", 1e3),
    ("lbfin", 0.112_984_829_027_616_7),
    ("lbfft", 1.355_817_948_331_400_4),
    ("kgfcm", 0.098_066_5),
    ("kgfm", 9.806_65),
];

fn unit_key(s: &str) -> String {
    s.chars()
        .filter(|c| !matches!(c, '-' | '·' | '.' | ' ' | '_'))
        .flat_map(char::to_lowercase)
        .collect()
}

/// SI units per device unit for a force unit name.
pub fn force_unit(name: &str) -> Result<f64, ScaleError> {
    let key = unit_key(name.trim());
    FORCE_UNITS
        .iter()
        .find(|(n, _)| unit_key(n) == key)
        .map(|(_, k)| *k)
        .ok_or_else(|| ScaleError::UnknownUnit {
            field: "scfgfu",
            value: name.to_owned(),
            known: "N, kN, lbf, klbf, kgf, gf",
        })
}

/// SI units per device unit for a torque unit name.
pub fn torque_unit(name: &str) -> Result<f64, ScaleError> {
    let key = unit_key(name.trim());
    TORQUE_UNITS
        .iter()
        .find(|(n, _)| unit_key(n) == key)
        .map(|(_, k)| *k)
        .ok_or_else(|| ScaleError::UnknownUnit {
            field: "scfgtu",
            value: name.to_owned(),
            known: "Nm, Nmm, kNm, lbf-in, lbf-ft, kgf-cm, kgf-m",
        })
}

/// Counts per newton and per newton-metre: `value = counts / counts_per_unit`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CountsPerUnit {
    force: f64,
    torque: f64,
}

impl CountsPerUnit {
    /// From counts per N and per N·m; zero, negative or non-finite is an error.
    pub fn new(counts_per_force: f64, counts_per_torque: f64) -> Result<Self, ScaleError> {
        Self::named(
            counts_per_force,
            "counts_per_force",
            counts_per_torque,
            "counts_per_torque",
        )
    }

    fn named(
        force: f64,
        force_field: &'static str,
        torque: f64,
        torque_field: &'static str,
    ) -> Result<Self, ScaleError> {
        for (field, v) in [(force_field, force), (torque_field, torque)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ScaleError::NotPositive {
                    field,
                    value: v.to_string(),
                });
            }
        }
        Ok(Self { force, torque })
    }

    /// From the device's counts per its own units (`cfgcpf` per `scfgfu`, `cfgcpt` per `scfgtu`).
    pub fn from_device(
        cfgcpf: f64,
        force_unit_name: &str,
        cfgcpt: f64,
        torque_unit_name: &str,
    ) -> Result<Self, ScaleError> {
        let raw = Self::named(cfgcpf, "cfgcpf", cfgcpt, "cfgcpt")?;
        let (fu, tu) = (force_unit(force_unit_name)?, torque_unit(torque_unit_name)?);
        Self::named(raw.force / fu, "cfgcpf", raw.torque / tu, "cfgcpt")
    }

    /// Counts per N.
    pub const fn counts_per_force(&self) -> f64 {
        self.force
    }

    /// Counts per N·m.
    pub const fn counts_per_torque(&self) -> f64 {
        self.torque
    }

    /// The wrench of six counts, N and N·m, sensor frame (always finite).
    pub fn wrench(&self, counts: &[i32; 6]) -> SensorWrench {
        let c = counts.map(f64::from);
        SensorWrench::from_array([
            c[0] / self.force,
            c[1] / self.force,
            c[2] / self.force,
            c[3] / self.torque,
            c[4] / self.torque,
            c[5] / self.torque,
        ])
    }

    /// The counts nearest to a wrench, saturated at the i32 range (NaN becomes 0);
    /// with whether any channel saturated (the simulator's side).
    pub fn quantise(&self, w: &SensorWrench) -> ([i32; 6], bool) {
        let a = w.to_array();
        let mut counts = [0i32; 6];
        let mut saturated = false;
        for (i, c) in counts.iter_mut().enumerate() {
            let x = (a[i] * if i < 3 { self.force } else { self.torque }).round();
            if !(f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&x) {
                saturated = true;
            }
            *c = x as i32; // `as` saturates, NaN -> 0
        }
        (counts, saturated)
    }
}

/// The device configuration read from `/netftapi2.xml`.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceConfig {
    /// `cfgcpf`: counts per force unit.
    pub cfgcpf: f64,
    /// `cfgcpt`: counts per torque unit.
    pub cfgcpt: f64,
    /// `scfgfu`: the force unit's name.
    pub force_unit: String,
    /// `scfgtu`: the torque unit's name.
    pub torque_unit: String,
    /// `comrdtrate`: the RDT output rate, Hz.
    pub rdt_rate_hz: f64,
    /// `runrate`: the internal sample rate, Hz, when the XML has it.
    pub internal_rate_hz: Option<f64>,
}

impl DeviceConfig {
    /// Parses the XML (root `<netft>`; the fields are its child elements). Each
    /// error names the field: a missing one, or one whose text is not a number.
    pub fn from_xml(text: &str) -> Result<Self, ScaleError> {
        let doc = roxmltree::Document::parse(text).map_err(|e| ScaleError::Xml(e.to_string()))?;
        let field = |name: &'static str| -> Result<&str, ScaleError> {
            doc.descendants()
                .find(|n| n.has_tag_name(name))
                .map(|n| n.text().unwrap_or("").trim())
                .ok_or(ScaleError::Missing { field: name })
        };
        let number = |name: &'static str, expected: &'static str| -> Result<f64, ScaleError> {
            let t = field(name)?;
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| ScaleError::Invalid {
                    field: name,
                    value: t.to_owned(),
                    expected,
                })
        };
        let counts = "must be counts per unit, a number greater than 0 (never guessed)";
        let config = Self {
            cfgcpf: number("cfgcpf", counts)?,
            cfgcpt: number("cfgcpt", counts)?,
            force_unit: field("scfgfu")?.to_owned(),
            torque_unit: field("scfgtu")?.to_owned(),
            rdt_rate_hz: number("comrdtrate", "must be the RDT output rate in Hz, greater than 0")?,
            internal_rate_hz: match field("runrate") {
                Err(_) => None,
                Ok(_) => Some(number("runrate", "must be the internal rate in Hz, greater than 0")?),
            },
        };
        config.counts_per_unit()?;
        Ok(config)
    }

    /// The scaling to SI this configuration gives.
    pub fn counts_per_unit(&self) -> Result<CountsPerUnit, ScaleError> {
        CountsPerUnit::from_device(self.cfgcpf, &self.force_unit, self.cfgcpt, &self.torque_unit)
    }

    /// The expected ft_sequence step per record when the internal rate is a whole
    /// multiple of the RDT rate.
    pub fn ft_step(&self) -> Option<u32> {
        let r = self.internal_rate_hz? / self.rdt_rate_hz;
        let n = r.round();
        ((r - n).abs() < 1e-9 && (1.0..=1e6).contains(&n)).then_some(n as u32)
    }

    /// An XML document with these fields, as the device (and the simulator) serves it.
    pub fn to_xml(&self) -> String {
        let mut s = String::from("<?xml version=\"1.0\" encoding=\"utf-8\"?>\n<netft>\n");
        let mut el = |name: &str, value: &str| s.push_str(&format!("<{name}>{value}</{name}>\n"));
        el("cfgcpf", &self.cfgcpf.to_string());
        el("cfgcpt", &self.cfgcpt.to_string());
        el("scfgfu", &self.force_unit);
        el("scfgtu", &self.torque_unit);
        el("comrdtrate", &self.rdt_rate_hz.to_string());
        if let Some(r) = self.internal_rate_hz {
            el("runrate", &r.to_string());
        }
        s.push_str("</netft>\n");
        s
    }
}

/// What the ATI decoder counted, besides the common [`FaultCounters`]. All counts only grow.
///
/// Invariants (checked by the property tests): every byte is in a well-sized datagram
/// or skipped (`faults.bytes_received = records_decoded x 36 + faults.bytes_skipped`),
/// and every record decoded is handed on or out of sequence
/// (`records_decoded = faults.frames + out_of_sequence`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AtiCounters {
    /// The common counts: `frames` records handed on, `lost_samples` records missing
    /// by rdt_sequence gaps, `bytes_skipped` bytes of rejected datagrams,
    /// `timestamp_irregular` ft_sequence steps that are not a whole number of
    /// expected steps, `status_flagged` records handed on with a non-zero status.
    pub faults: FaultCounters,
    /// Datagrams pushed.
    pub datagrams: u64,
    /// Records in well-sized datagrams.
    pub records_decoded: u64,
    /// Datagrams whose length is not a positive multiple of 36 (garbled, truncated,
    /// or not RDT at all): skipped whole.
    pub bad_length: u64,
    /// Records whose rdt_sequence does not continue the stream (a duplicate, a
    /// reordered or garbage record, the first of a restarted stream): not handed on.
    pub out_of_sequence: u64,
    /// Times the stream restarted its sequence (device reboot) and the decoder followed.
    pub restarts: u64,
    /// Internal samples the device skipped beyond the expected ft_sequence step
    /// (the device fell behind; not network loss).
    pub device_skipped: u64,
    /// Every status bit seen, OR-ed together.
    pub status_bits_seen: u32,
}

impl AtiCounters {
    /// True when nothing went wrong.
    pub fn is_clean(&self) -> bool {
        self.faults.is_clean() && self.bad_length == 0 && self.out_of_sequence == 0 && self.device_skipped == 0
    }
}

impl fmt::Display for AtiCounters {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.faults;
        write!(
            f,
            "{} datagrams, {} records handed on, {} lost (sequence gaps), {} bad-length datagrams \
             ({} bytes), {} out of sequence, {} restarts, {} skipped by the device, {} irregular \
             ft steps, {} flagged (status bits {:#010x})",
            self.datagrams,
            c.frames,
            c.lost_samples,
            self.bad_length,
            c.bytes_skipped,
            self.out_of_sequence,
            self.restarts,
            self.device_skipped,
            c.timestamp_irregular,
            c.status_flagged,
            self.status_bits_seen
        )
    }
}

/// One record handed on: its fields and its reading.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtiFrame {
    /// The record as on the wire.
    pub record: RdtRecord,
    /// Its reading, sensor frame (the status as [`AtiStatus::to_sensor_status`]; no
    /// timestamp: the device's clock is [`RdtRecord::ft_sequence`]).
    pub frame: SensorReading,
}

/// Decodes RDT datagrams into records, counting loss by sequence gaps.
///
/// Sequence logic per record (all steps wrap at 2³²): the first sets the stream;
/// a step of 1..=[`MAX_COUNTED_GAP`] continues it (step - 1 records lost); any other
/// step (0, backwards, a huge jump) is out of sequence and not handed on, unless
/// [`RESTART_AFTER`] such records in a row continue each other (the device restarted:
/// followed from there), or a restart was announced ([`AtiDecoder::expect_restart`]).
#[derive(Clone, Debug)]
pub struct AtiDecoder {
    scale: CountsPerUnit,
    counters: AtiCounters,
    ft_step: Option<u32>,
    learn_ft_step: bool,
    last: Option<(u32, u32)>,
    candidate: Option<(u32, u32, u32)>,
    restart_announced: bool,
}

impl AtiDecoder {
    /// A decoder at the start of a stream; the ft_sequence step is learnt from the
    /// first two consecutive records unless set with [`AtiDecoder::set_ft_step`].
    pub fn new(scale: CountsPerUnit) -> Self {
        Self {
            scale,
            counters: AtiCounters::default(),
            ft_step: None,
            learn_ft_step: true,
            last: None,
            candidate: None,
            restart_announced: false,
        }
    }

    /// Sets the expected ft_sequence step per record (internal rate / RDT rate);
    /// `None` learns it again from the stream.
    pub fn set_ft_step(&mut self, step: Option<u32>) {
        self.ft_step = step.filter(|s| *s > 0);
        self.learn_ft_step = self.ft_step.is_none();
    }

    /// The scaling in use.
    pub fn scale(&self) -> CountsPerUnit {
        self.scale
    }

    /// The next record may start a new stream (after a start request was re-sent):
    /// if it does not continue the old one, it is followed at once, not skipped.
    pub fn expect_restart(&mut self) {
        self.restart_announced = true;
    }

    /// Everything counted so far.
    pub fn counters(&self) -> &AtiCounters {
        &self.counters
    }

    /// The last record's sequence numbers handed on (rdt, ft).
    pub fn last_sequence(&self) -> Option<(u32, u32)> {
        self.last
    }

    /// Decodes one datagram; calls `on_record` for each record handed on, in order.
    /// Returns how many were handed on. Never panics, allocates nothing.
    pub fn push_datagram(&mut self, datagram: &[u8], mut on_record: impl FnMut(AtiFrame)) -> usize {
        let c = &mut self.counters;
        c.datagrams += 1;
        c.faults.bytes_received += datagram.len() as u64;
        if datagram.is_empty() || datagram.len() % RECORD_LEN != 0 {
            c.bad_length += 1;
            c.faults.bytes_skipped += datagram.len() as u64;
            return 0;
        }
        let mut n = 0;
        for chunk in datagram.chunks_exact(RECORD_LEN) {
            let bytes: &[u8; RECORD_LEN] = chunk.try_into().expect("chunks_exact gives RECORD_LEN bytes");
            let record = RdtRecord::decode(bytes);
            self.counters.records_decoded += 1;
            if self.track(&record) {
                n += 1;
                on_record(self.hand_on(record));
            }
        }
        n
    }

    fn hand_on(&mut self, record: RdtRecord) -> AtiFrame {
        let c = &mut self.counters;
        c.faults.frames += 1;
        let status = record.status.to_sensor_status();
        if !record.status.is_ok() {
            c.faults.status_flagged += 1;
            c.faults.status_bits_seen |= status.0;
            c.status_bits_seen |= record.status.0;
        }
        AtiFrame {
            record,
            frame: SensorReading {
                wrench: self.scale.wrench(&record.counts),
                status,
                sensor_time_us: None,
                temperature: None,
            },
        }
    }

    /// True when the record continues the stream (or starts or restarts it).
    fn track(&mut self, r: &RdtRecord) -> bool {
        let (rdt, ft) = (r.rdt_sequence, r.ft_sequence);
        let Some((last_rdt, last_ft)) = self.last else {
            self.follow(rdt, ft);
            return true;
        };
        let step = rdt.wrapping_sub(last_rdt);
        if (1..=MAX_COUNTED_GAP).contains(&step) {
            self.counters.faults.lost_samples += u64::from(step - 1);
            self.track_ft(step, ft.wrapping_sub(last_ft));
            self.follow(rdt, ft);
            return true;
        }
        if self.restart_announced {
            self.counters.restarts += 1;
            self.follow(rdt, ft);
            return true;
        }
        // Out of sequence: does it continue a run of other out-of-sequence records?
        let run = match self.candidate {
            Some((c_rdt, _, run)) if (1..=MAX_COUNTED_GAP).contains(&rdt.wrapping_sub(c_rdt)) => run + 1,
            _ => 1,
        };
        if run >= RESTART_AFTER {
            // The run's earlier records were counted out of sequence when skipped.
            self.counters.restarts += 1;
            self.follow(rdt, ft);
            return true;
        }
        self.counters.out_of_sequence += 1;
        self.candidate = Some((rdt, ft, run));
        false
    }

    fn follow(&mut self, rdt: u32, ft: u32) {
        self.last = Some((rdt, ft));
        self.candidate = None;
        self.restart_announced = false;
    }

    /// Counts ft_sequence steps beyond `records` x the expected step.
    fn track_ft(&mut self, records: u32, ft_step: u32) {
        let expected = match self.ft_step {
            Some(s) => s,
            None if self.learn_ft_step && records == 1 && ft_step > 0 => {
                self.ft_step = Some(ft_step);
                return;
            }
            None => return,
        };
        let due = u64::from(records) * u64::from(expected);
        let got = u64::from(ft_step);
        if got >= due && (got - due) % u64::from(expected) == 0 && got - due <= u64::from(MAX_COUNTED_GAP) {
            self.counters.device_skipped += got - due;
        } else {
            self.counters.faults.timestamp_irregular += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scale() -> CountsPerUnit {
        CountsPerUnit::new(1_000_000.0, 1_000_000.0).unwrap()
    }

    fn rec(rdt: u32, ft: u32) -> RdtRecord {
        RdtRecord {
            rdt_sequence: rdt,
            ft_sequence: ft,
            status: AtiStatus(0),
            counts: [1, -2, 3, -4, 5, -6],
        }
    }

    fn push(d: &mut AtiDecoder, records: &[RdtRecord]) -> Vec<u32> {
        let mut out = Vec::new();
        for r in records {
            d.push_datagram(&r.encode(), |f| out.push(f.record.rdt_sequence));
        }
        out
    }

    #[test]
    fn request_vectors_by_hand() {
        // u16 0x1234, u16 command, u32 count: big-endian.
        assert_eq!(
            Request::start(RdtMode::RealTime).encode(),
            [0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0]
        );
        assert_eq!(
            Request::start(RdtMode::Buffered).encode(),
            [0x12, 0x34, 0x00, 0x03, 0, 0, 0, 0]
        );
        assert_eq!(Request::STOP.encode(), [0x12, 0x34, 0x00, 0x00, 0, 0, 0, 0]);
        let bias = Request {
            command: Command::SetSoftwareBias,
            sample_count: 0x0102_0304,
        };
        assert_eq!(bias.encode(), [0x12, 0x34, 0x00, 0x42, 0x01, 0x02, 0x03, 0x04]);
        assert_eq!(Request::decode(&bias.encode()), Some(bias));
        assert_eq!(Request::decode(&[0x12, 0x34, 0x00, 0x07, 0, 0, 0, 0]), None);
        assert_eq!(Request::decode(&[0x43, 0x21, 0x00, 0x02, 0, 0, 0, 0]), None);
        assert_eq!(Request::decode(&[0x12, 0x34, 0x00, 0x02, 0, 0, 0]), None);
    }

    #[test]
    fn record_vector_by_hand() {
        // rdt 1, ft 0x01020304, status 0, Fx = 1.5 N (1500000 = 0x0016E360),
        // Fy = -2 N (-2000000 = 0xFFE17B80), Fz = 0, Tx = 0.25 N·m (250000 = 0x0003D090),
        // Ty = -1 count (0xFFFFFFFF), Tz = i32::MIN.
        let bytes: [u8; RECORD_LEN] = [
            0x00, 0x00, 0x00, 0x01, 0x01, 0x02, 0x03, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00, 0x16, 0xE3, 0x60, 0xFF, 0xE1,
            0x7B, 0x80, 0x00, 0x00, 0x00, 0x00, 0x00, 0x03, 0xD0, 0x90, 0xFF, 0xFF, 0xFF, 0xFF, 0x80, 0x00, 0x00, 0x00,
        ];
        let r = RdtRecord::decode(&bytes);
        assert_eq!(
            r,
            RdtRecord {
                rdt_sequence: 1,
                ft_sequence: 0x0102_0304,
                status: AtiStatus(0),
                counts: [1_500_000, -2_000_000, 0, 250_000, -1, i32::MIN],
            }
        );
        assert_eq!(r.encode(), bytes);
        let w = scale().wrench(&r.counts).to_array();
        assert_eq!(w, [1.5, -2.0, 0.0, 0.25, -1e-6, -2147.483648]);
        let mut d = AtiDecoder::new(scale());
        let mut frames = Vec::new();
        assert_eq!(d.push_datagram(&bytes, |f| frames.push(f)), 1);
        assert_eq!(frames[0].frame.wrench.to_array(), w);
        assert!(frames[0].frame.status.is_ok());
    }

    #[test]
    fn status_is_flags_and_flags_the_frame() {
        let s = AtiStatus(0x8000_0011);
        assert_eq!(s.bits().collect::<Vec<_>>(), [0, 4, 31]);
        assert!(s.has(0x8000_0000) && !s.has(0x2));
        assert_eq!(s.to_sensor_status(), SensorStatus(SensorStatus::INVALID_MEASUREMENTS));
        assert_eq!(s.to_string(), "0x80000011");
        let mut d = AtiDecoder::new(scale());
        let mut r = rec(5, 5);
        r.status = s;
        let mut got = None;
        d.push_datagram(&r.encode(), |f| got = Some(f));
        assert!(!got.unwrap().frame.status.is_ok());
        assert_eq!(d.counters().faults.status_flagged, 1);
        assert_eq!(d.counters().status_bits_seen, 0x8000_0011);
    }

    #[test]
    fn buffered_datagrams_give_every_record_in_order() {
        let mut d = AtiDecoder::new(scale());
        let mut datagram = Vec::new();
        for i in 0..10 {
            datagram.extend(rec(100 + i, 7 * i).encode());
        }
        let mut seqs = Vec::new();
        assert_eq!(d.push_datagram(&datagram, |f| seqs.push(f.record.rdt_sequence)), 10);
        assert_eq!(seqs, (100..110).collect::<Vec<_>>());
        assert!(d.counters().is_clean(), "{}", d.counters());
    }

    #[test]
    fn gaps_count_lost_records_across_the_wrap() {
        let mut d = AtiDecoder::new(scale());
        let m = u32::MAX;
        let got = push(
            &mut d,
            &[rec(m - 2, m - 2), rec(m - 1, m - 1), rec(2, 2), rec(3, 3), rec(10, 10)],
        );
        assert_eq!(got, [m - 2, m - 1, 2, 3, 10]);
        // m-1 -> 2 skips m, 0, 1; 3 -> 10 skips 4..=9.
        assert_eq!(d.counters().faults.lost_samples, 3 + 6);
        assert_eq!(d.counters().device_skipped, 0);
        assert_eq!(d.counters().faults.timestamp_irregular, 0);
    }

    #[test]
    fn ft_sequence_gaps_are_device_skips() {
        let mut d = AtiDecoder::new(scale());
        d.set_ft_step(Some(7));
        // rdt steps of one; ft steps 7, 14 (7 skipped), 7, 5 (irregular).
        push(&mut d, &[rec(1, 0), rec(2, 7), rec(3, 21), rec(4, 28), rec(5, 33)]);
        let c = d.counters();
        assert_eq!(
            (c.faults.lost_samples, c.device_skipped, c.faults.timestamp_irregular),
            (0, 7, 1)
        );
        // Learnt: the first consecutive step sets it.
        let mut d = AtiDecoder::new(scale());
        push(&mut d, &[rec(1, 10), rec(2, 12), rec(4, 16), rec(5, 20)]);
        let c = d.counters();
        assert_eq!((c.faults.lost_samples, c.device_skipped), (1, 2));
    }

    #[test]
    fn duplicates_garbage_and_restarts() {
        let mut d = AtiDecoder::new(scale());
        // 5 duplicated, then a garbage record (seq 0xDEADBEEF), then the stream goes on.
        let got = push(
            &mut d,
            &[rec(4, 4), rec(5, 5), rec(5, 5), rec(0xDEAD_BEEF, 1), rec(6, 6)],
        );
        assert_eq!(got, [4, 5, 6]);
        assert_eq!(d.counters().out_of_sequence, 2);
        assert_eq!(d.counters().faults.lost_samples, 0);
        // The device reboots and counts from 1 again: followed after RESTART_AFTER records.
        let got = push(&mut d, &[rec(1, 1), rec(2, 2), rec(3, 3), rec(4, 4)]);
        assert_eq!(got, [3, 4]);
        assert_eq!(d.counters().restarts, 1);
        assert_eq!(d.counters().out_of_sequence, 4);
        // Announced: followed at once.
        d.expect_restart();
        assert_eq!(push(&mut d, &[rec(1, 1), rec(2, 2)]), [1, 2]);
        assert_eq!(d.counters().restarts, 2);
        // Announced, but the old stream goes on: its gap is counted lost.
        d.expect_restart();
        assert_eq!(push(&mut d, &[rec(10, 10)]), [10]);
        assert_eq!(d.counters().faults.lost_samples, 7);
    }

    #[test]
    fn bad_lengths_are_skipped_whole() {
        let mut d = AtiDecoder::new(scale());
        for len in [0, 1, 8, 35, 37, 71] {
            assert_eq!(d.push_datagram(&vec![0x12; len], |_| panic!("handed on")), 0);
        }
        let c = d.counters();
        assert_eq!(c.bad_length, 6);
        assert_eq!(c.faults.bytes_skipped, 1 + 8 + 35 + 37 + 71);
        assert_eq!(c.faults.frames, 0);
    }

    #[test]
    fn scaling_refuses_zero_and_converts_units() {
        for (f, t) in [(0.0, 1.0), (1.0, -1.0), (f64::NAN, 1.0), (1.0, f64::INFINITY)] {
            assert!(matches!(CountsPerUnit::new(f, t), Err(ScaleError::NotPositive { .. })));
        }
        let e = CountsPerUnit::new(1e6, 0.0).unwrap_err().to_string();
        assert!(e.contains("counts_per_torque") && e.contains('0'), "{e}");
        // 1e6 counts per lbf: 1 N = 1e6 / 4.4482216152605 counts.
        let s = CountsPerUnit::from_device(1e6, "lbf", 1e6, "lbf-in").unwrap();
        assert!((s.counts_per_force() - 224_808.943_1).abs() < 1e-3, "{s:?}");
        let w = s.wrench(&[1_000_000, 0, 0, 1_000_000, 0, 0]).to_array();
        assert!((w[0] - 4.448_221_615_260_5).abs() < 1e-12 && (w[3] - 0.112_984_829_027_616_7).abs() < 1e-15);
        for name in ["N-m", "Nm", "N·m", "nm", "N m"] {
            assert_eq!(torque_unit(name).unwrap(), 1.0, "{name}");
        }
        let e = force_unit("furlong").unwrap_err().to_string();
        assert!(e.contains("scfgfu") && e.contains("furlong"), "{e}");
        let (counts, sat) = s.quantise(&SensorWrench::from_array([1e6, 0.0, f64::NAN, 0.0, 0.0, -1e9]));
        assert!(sat);
        assert_eq!(counts, [i32::MAX, 0, 0, 0, 0, i32::MIN]);
    }

    #[test]
    fn xml_fields_and_errors_name_the_field() {
        let xml = "<?xml version=\"1.0\"?><netft><prodname>Net F/T</prodname><cfgcpf>1000000</cfgcpf>\
                   <cfgcpt>1000000</cfgcpt><scfgfu>N</scfgfu><scfgtu>Nm</scfgtu><comrdtrate>7000</comrdtrate>\
                   <runrate>7000</runrate></netft>";
        let c = DeviceConfig::from_xml(xml).unwrap();
        assert_eq!(
            (c.cfgcpf, c.cfgcpt, c.rdt_rate_hz, c.internal_rate_hz),
            (1e6, 1e6, 7000.0, Some(7000.0))
        );
        assert_eq!(c.ft_step(), Some(1));
        assert_eq!(DeviceConfig::from_xml(&c.to_xml()).unwrap(), c);
        let err = |x: &str| DeviceConfig::from_xml(x).unwrap_err().to_string();
        let e = err(&xml.replace("<cfgcpt>1000000</cfgcpt>", ""));
        assert!(e.contains("<cfgcpt>") && e.contains("missing"), "{e}");
        let e = err(&xml.replace("<cfgcpf>1000000</cfgcpf>", "<cfgcpf>0</cfgcpf>"));
        assert!(e.contains("<cfgcpf>") && e.contains("\"0\""), "{e}");
        let e = err(&xml.replace("<comrdtrate>7000</comrdtrate>", "<comrdtrate>fast</comrdtrate>"));
        assert!(e.contains("comrdtrate") && e.contains("fast"), "{e}");
        let e = err(&xml.replace("<scfgtu>Nm</scfgtu>", "<scfgtu>ft-pdl</scfgtu>"));
        assert!(e.contains("scfgtu") && e.contains("ft-pdl"), "{e}");
        let e = err("<netft><cfgcpf>1</cfgcpf>");
        assert!(e.contains("does not parse"), "{e}");
    }
}
