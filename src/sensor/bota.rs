//! Bota Systems serial sensors (SensONE, Rokubi): the 37-byte binary frame,
//! its decoder, and the ASCII command/acknowledge protocol (docs/PROTOCOLS.md).
//!
//! Frame, little-endian: `0xAA`, u16 status, 6 x f32 (Fx Fy Fz N, Mx My Mz N·m,
//! sensor frame), u32 timestamp µs (wraps), f32 temperature °C, u16
//! CRC-16/X-25 over bytes 1..=34.

use crc::{CRC_16_IBM_SDLC, Crc};
use thiserror::Error;

use super::FrameDecoder;
use super::counters::FaultCounters;
use super::framer::Framer;
use super::sample::{SensorFrame, SensorStatus, SensorWrench};

/// Length of one binary frame, bytes.
pub const FRAME_LEN: usize = 37;
/// The first byte of every frame (it also occurs inside payloads).
pub const HEADER: u8 = 0xAA;
/// Baud rates by the device's baud code (`c,...,<code>`): index = code.
pub const BAUD_RATES: [u32; 5] = [9600, 57600, 115_200, 230_400, 460_800];
/// The usual factory baud rate.
pub const DEFAULT_BAUD: u32 = 230_400;
/// One step of the sinc filter's sample period, µs: period = this x sinc length.
pub const SINC_PERIOD_STEP_US: f64 = 19.53125;
/// Relative deviation from a whole number of sample periods above which a
/// timestamp step counts as irregular rather than as lost samples.
pub const TIMESTAMP_TOLERANCE: f64 = 0.15;
/// Gaps longer than this many periods are counted irregular (a sensor reset), not lost.
pub const MAX_COUNTED_GAP: f64 = 1.0e6;

const X25: Crc<u16> = Crc::<u16>::new(&CRC_16_IBM_SDLC);

/// The sample period for a sinc filter length (64: 1250 µs = 800 Hz).
pub fn sample_period_us(sinc: u16) -> f64 {
    SINC_PERIOD_STEP_US * f64::from(sinc)
}

/// The baud code for a baud rate, if the device supports it.
pub fn baud_code(baud: u32) -> Option<u8> {
    BAUD_RATES.iter().position(|b| *b == baud).map(|i| i as u8)
}

/// One binary frame's fields, as on the wire (f32).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BotaFrame {
    /// Status bits ([`SensorStatus`] constants).
    pub status: u16,
    /// Fx, Fy, Fz, N.
    pub force: [f32; 3],
    /// Mx, My, Mz, N·m.
    pub moment: [f32; 3],
    /// Sensor timestamp, µs, wraps.
    pub timestamp_us: u32,
    /// Temperature, °C (unconfirmed by the drivers).
    pub temperature: f32,
}

impl BotaFrame {
    /// The 37 bytes of this frame, CRC included.
    pub fn encode(&self) -> [u8; FRAME_LEN] {
        let mut b = [0u8; FRAME_LEN];
        b[0] = HEADER;
        b[1..3].copy_from_slice(&self.status.to_le_bytes());
        for (i, v) in self.force.iter().chain(self.moment.iter()).enumerate() {
            b[3 + 4 * i..7 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
        b[27..31].copy_from_slice(&self.timestamp_us.to_le_bytes());
        b[31..35].copy_from_slice(&self.temperature.to_le_bytes());
        let crc = X25.checksum(&b[1..35]);
        b[35..37].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Parses 37 bytes; `None` when the header or the CRC is wrong.
    pub fn decode(b: &[u8; FRAME_LEN]) -> Option<Self> {
        if b[0] != HEADER || !crc_ok(b) {
            return None;
        }
        Some(Self::fields(b))
    }

    fn fields(b: &[u8; FRAME_LEN]) -> Self {
        let f32_at = |o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
        Self {
            status: u16::from_le_bytes([b[1], b[2]]),
            force: [f32_at(3), f32_at(7), f32_at(11)],
            moment: [f32_at(15), f32_at(19), f32_at(23)],
            timestamp_us: u32::from_le_bytes([b[27], b[28], b[29], b[30]]),
            temperature: f32_at(31),
        }
    }

    /// The wrench as f64, sensor frame.
    pub fn wrench(&self) -> SensorWrench {
        let [fx, fy, fz] = self.force.map(f64::from);
        let [mx, my, mz] = self.moment.map(f64::from);
        SensorWrench::from_array([fx, fy, fz, mx, my, mz])
    }
}

fn crc_ok(b: &[u8; FRAME_LEN]) -> bool {
    X25.checksum(&b[1..35]) == u16::from_le_bytes([b[35], b[36]])
}

/// Decodes a Bota byte stream into frames, resynchronising byte by byte.
///
/// With a sample period set ([`BotaDecoder::with_sample_period_us`]) it also
/// counts samples lost by the sensor timestamps. A CRC-valid frame with a
/// non-finite value is counted in [`FaultCounters::non_finite`] and not handed on
/// (its timestamp still counts, so it is not also counted lost).
///
/// The test vector of `docs/PROTOCOLS.md`, behind two bytes of noise:
///
/// ```
/// use rodshape::sensor::{FrameDecoder, bota::BotaDecoder};
/// let frame = [
///     0xaa, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0, 0x00, 0x00, 0x40, 0x40, 0xcd, 0xcc, 0xcc, 0x3d,
///     0xcd, 0xcc, 0x4c, 0x3e, 0x9a, 0x99, 0x99, 0x3e, 0x40, 0xe2, 0x01, 0x00, 0x00, 0x00, 0xc8, 0x41, 0xb0, 0x7f,
/// ];
/// let mut decoder = BotaDecoder::new();
/// let mut frames = Vec::new();
/// decoder.push_slice(&[0x13, 0xaa], |f| frames.push(f));
/// decoder.push_slice(&frame, |f| frames.push(f));
/// assert_eq!(frames.len(), 1);
/// let w = frames[0].wrench.to_array().map(|v| v as f32); // the wire carries f32
/// assert_eq!(w, [1.0, -2.0, 3.0, 0.1, 0.2, 0.3]);
/// assert_eq!(frames[0].sensor_time_us, Some(123_456));
/// assert_eq!(frames[0].temperature, Some(25.0));
/// assert_eq!(decoder.counters().bytes_skipped, 2);
/// ```
#[derive(Clone, Debug)]
pub struct BotaDecoder {
    framer: Framer<FRAME_LEN>,
    counters: FaultCounters,
    period_us: Option<f64>,
    last_timestamp: Option<u32>,
}

impl Default for BotaDecoder {
    fn default() -> Self {
        Self::new()
    }
}

impl BotaDecoder {
    /// A decoder that does not check timestamp steps.
    pub fn new() -> Self {
        Self {
            framer: Framer::new(),
            counters: FaultCounters::default(),
            period_us: None,
            last_timestamp: None,
        }
    }

    /// A decoder that counts lost samples for this sample period (µs; see [`sample_period_us`]).
    pub fn with_sample_period_us(period_us: f64) -> Self {
        let mut d = Self::new();
        d.set_sample_period_us(Some(period_us));
        d
    }

    /// Sets or clears the expected sample period, µs; a non-positive or non-finite one clears it.
    pub fn set_sample_period_us(&mut self, period_us: Option<f64>) {
        self.period_us = period_us.filter(|p| p.is_finite() && *p > 0.0);
        self.last_timestamp = None;
    }

    /// Forgets the last timestamp (after the stream was stopped and restarted),
    /// so the pause is not counted as lost samples.
    pub fn restart_timestamps(&mut self) {
        self.last_timestamp = None;
    }

    /// The last CRC-valid frame's timestamp, µs.
    pub fn last_timestamp(&self) -> Option<u32> {
        self.last_timestamp
    }

    fn track_timestamp(&mut self, ts: u32) {
        if let (Some(prev), Some(p)) = (self.last_timestamp, self.period_us) {
            let dt = f64::from(ts.wrapping_sub(prev));
            let n = (dt / p).round();
            if (1.0..=MAX_COUNTED_GAP).contains(&n) && (dt - n * p).abs() <= TIMESTAMP_TOLERANCE * p {
                self.counters.lost_samples += n as u64 - 1;
            } else {
                self.counters.timestamp_irregular += 1;
            }
        }
        self.last_timestamp = Some(ts);
    }
}

impl FrameDecoder for BotaDecoder {
    const FRAME_LEN: usize = FRAME_LEN;

    fn push(&mut self, byte: u8) -> Option<SensorFrame> {
        let bytes = self.framer.push(byte, &[HEADER], crc_ok, &mut self.counters)?;
        let frame = BotaFrame::fields(&bytes);
        self.track_timestamp(frame.timestamp_us);
        let wrench = frame.wrench();
        if !wrench.is_finite() {
            self.counters.non_finite += 1;
            return None;
        }
        self.counters.frames += 1;
        if frame.status != 0 {
            self.counters.status_flagged += 1;
            self.counters.status_bits_seen |= frame.status;
        }
        Some(SensorFrame {
            wrench,
            status: SensorStatus(frame.status),
            sensor_time_us: Some(frame.timestamp_us),
            temperature: Some(frame.temperature).filter(|t| t.is_finite()),
        })
    }

    fn counters(&self) -> &FaultCounters {
        &self.counters
    }

    fn is_synced(&self) -> bool {
        self.framer.is_synced()
    }

    fn buffered(&self) -> usize {
        self.framer.buffered()
    }
}

/// A Bota command or acknowledgement that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum BotaError {
    /// A command text the device does not know.
    #[error("unknown command {text:?}: expected one of C R I # c f b m s l w")]
    UnknownCommand {
        /// The text received.
        text: String,
    },
    /// A command with the wrong number of fields or a field that is not a number.
    #[error("command {text:?}: {reason}")]
    BadCommand {
        /// The text received.
        text: String,
        /// What was wrong.
        reason: String,
    },
    /// A value cannot be sent: a baud rate without a code, a sinc length out of range.
    #[error("{what} = {value}: {expected}")]
    BadValue {
        /// Which setting.
        what: &'static str,
        /// The value given.
        value: String,
        /// What it must be.
        expected: String,
    },
}

/// Output format of the stream (`c,...,<format>,...`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DataFormat {
    /// The 37-byte binary frame (code 0).
    Binary,
    /// Comma-separated text (code 1); not decoded here.
    Csv,
}

/// The commands of the device's ASCII protocol. Sent without terminator; all but
/// [`BotaCommand::HardReset`] are acknowledged `r,<d>,<letter>,<rc>`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BotaCommand {
    /// `C`: configuration mode (stops streaming).
    ConfigMode,
    /// `R`: run mode (starts streaming).
    RunMode,
    /// `I`: soft reset.
    SoftReset,
    /// `#`: hard reset, not acknowledged (the device reboots and prints its boot text).
    HardReset,
    /// `c,<tempcomp>,<calib>,<format>,<baud code>`: communication setup.
    CommSetup {
        /// Temperature compensation on.
        temperature_compensation: bool,
        /// Apply the calibration matrix (forces, not gauge values).
        calibration: bool,
        /// Stream format.
        format: DataFormat,
        /// Baud code, index into [`BAUD_RATES`].
        baud_code: u8,
    },
    /// `f,<sinc>,<chop>,<fast>,<fir_disable>`: filter setup; the sinc length sets the rate.
    FilterSetup {
        /// Sinc filter length (64: 800 Hz, 256: 200 Hz, 512: 100 Hz).
        sinc: u16,
        /// Chopping on.
        chop: bool,
        /// Fast mode on.
        fast: bool,
        /// FIR filter disabled.
        fir_disable: bool,
    },
    /// `b,fx,fy,fz,mx,my,mz`: offsets, N and N·m.
    Offsets([f64; 6]),
    /// `m<row>,<6 values>`: one row of the calibration matrix.
    CalibrationRow {
        /// Row 0..=5.
        row: u8,
        /// The row.
        values: [f64; 6],
    },
    /// `s`: save the configuration.
    Save,
    /// `l`: load the saved configuration.
    Load,
    /// `w`: print the configuration.
    PrintConfig,
}

/// Smallest and largest sinc lengths accepted (the documented ones are 64, 256, 512).
pub const SINC_RANGE: (u16, u16) = (8, 4096);

impl BotaCommand {
    /// The command's letter; also the letter of its acknowledgement.
    pub const fn letter(&self) -> char {
        match self {
            BotaCommand::ConfigMode => 'C',
            BotaCommand::RunMode => 'R',
            BotaCommand::SoftReset => 'I',
            BotaCommand::HardReset => '#',
            BotaCommand::CommSetup { .. } => 'c',
            BotaCommand::FilterSetup { .. } => 'f',
            BotaCommand::Offsets(_) => 'b',
            BotaCommand::CalibrationRow { .. } => 'm',
            BotaCommand::Save => 's',
            BotaCommand::Load => 'l',
            BotaCommand::PrintConfig => 'w',
        }
    }

    /// False for the hard reset, which the device does not acknowledge.
    pub const fn is_acknowledged(&self) -> bool {
        !matches!(self, BotaCommand::HardReset)
    }

    /// The communication setup for binary frames at `baud` (calibrated, no temperature compensation).
    pub fn binary_at(baud: u32) -> Result<Self, BotaError> {
        let code = baud_code(baud).ok_or_else(|| BotaError::BadValue {
            what: "baud",
            value: baud.to_string(),
            expected: format!("one of {BAUD_RATES:?}"),
        })?;
        Ok(BotaCommand::CommSetup {
            temperature_compensation: false,
            calibration: true,
            format: DataFormat::Binary,
            baud_code: code,
        })
    }

    /// The filter setup for a sinc length (chop off, fast on, FIR on).
    pub fn filter(sinc: u16) -> Result<Self, BotaError> {
        if !(SINC_RANGE.0..=SINC_RANGE.1).contains(&sinc) {
            return Err(BotaError::BadValue {
                what: "sinc",
                value: sinc.to_string(),
                expected: format!("a filter length in {}..={} (64: 800 Hz)", SINC_RANGE.0, SINC_RANGE.1),
            });
        }
        Ok(BotaCommand::FilterSetup {
            sinc,
            chop: false,
            fast: true,
            fir_disable: false,
        })
    }

    /// The command as sent on the wire (ASCII, no terminator).
    pub fn to_ascii(&self) -> String {
        let b = |x: bool| u8::from(x);
        let six = |v: &[f64; 6]| v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(",");
        match self {
            BotaCommand::CommSetup {
                temperature_compensation,
                calibration,
                format,
                baud_code,
            } => format!(
                "c,{},{},{},{}",
                b(*temperature_compensation),
                b(*calibration),
                u8::from(*format == DataFormat::Csv),
                baud_code
            ),
            BotaCommand::FilterSetup {
                sinc,
                chop,
                fast,
                fir_disable,
            } => format!("f,{sinc},{},{},{}", b(*chop), b(*fast), b(*fir_disable)),
            BotaCommand::Offsets(v) => format!("b,{}", six(v)),
            BotaCommand::CalibrationRow { row, values } => format!("m{row},{}", six(values)),
            other => other.letter().to_string(),
        }
    }

    /// Parses a complete command text (device side: what the simulator receives).
    pub fn parse(text: &str) -> Result<Self, BotaError> {
        let bad = |reason: &str| BotaError::BadCommand {
            text: text.to_owned(),
            reason: reason.to_owned(),
        };
        let mut chars = text.chars();
        let Some(letter) = chars.next() else {
            return Err(BotaError::UnknownCommand { text: String::new() });
        };
        let rest = chars.as_str();
        let simple = match letter {
            'C' => Some(BotaCommand::ConfigMode),
            'R' => Some(BotaCommand::RunMode),
            'I' => Some(BotaCommand::SoftReset),
            '#' => Some(BotaCommand::HardReset),
            's' => Some(BotaCommand::Save),
            'l' => Some(BotaCommand::Load),
            'w' => Some(BotaCommand::PrintConfig),
            _ => None,
        };
        if let Some(cmd) = simple {
            return if rest.is_empty() {
                Ok(cmd)
            } else {
                Err(bad("this command takes no fields"))
            };
        }
        let flag = |s: &str| match s {
            "0" => Ok(false),
            "1" => Ok(true),
            _ => Err(bad("a flag must be 0 or 1")),
        };
        let floats = |fields: &[&str]| -> Result<[f64; 6], BotaError> {
            let mut v = [0.0; 6];
            for (x, s) in v.iter_mut().zip(fields) {
                *x = s
                    .parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite())
                    .ok_or_else(|| bad("not a finite number"))?;
            }
            Ok(v)
        };
        match letter {
            'c' | 'f' | 'b' => {
                let fields: Vec<&str> = rest
                    .strip_prefix(',')
                    .ok_or_else(|| bad("expected ','"))?
                    .split(',')
                    .collect();
                let want = if letter == 'b' { 6 } else { 4 };
                if fields.len() != want {
                    return Err(bad(&format!("expected {want} fields, found {}", fields.len())));
                }
                match letter {
                    'c' => Ok(BotaCommand::CommSetup {
                        temperature_compensation: flag(fields[0])?,
                        calibration: flag(fields[1])?,
                        format: if flag(fields[2])? {
                            DataFormat::Csv
                        } else {
                            DataFormat::Binary
                        },
                        baud_code: fields[3]
                            .parse()
                            .ok()
                            .filter(|c: &u8| usize::from(*c) < BAUD_RATES.len())
                            .ok_or_else(|| bad("baud code must be 0..=4"))?,
                    }),
                    'f' => {
                        let sinc: u16 = fields[0]
                            .parse()
                            .map_err(|_| bad("sinc length must be a whole number"))?;
                        Ok(BotaCommand::FilterSetup {
                            sinc,
                            chop: flag(fields[1])?,
                            fast: flag(fields[2])?,
                            fir_disable: flag(fields[3])?,
                        })
                    }
                    _ => Ok(BotaCommand::Offsets(floats(&fields)?)),
                }
            }
            'm' => {
                let (row, fields) = rest.split_once(',').ok_or_else(|| bad("expected m<row>,<6 values>"))?;
                let row: u8 = row
                    .parse()
                    .ok()
                    .filter(|r| *r < 6)
                    .ok_or_else(|| bad("row must be 0..=5"))?;
                let fields: Vec<&str> = fields.split(',').collect();
                if fields.len() != 6 {
                    return Err(bad(&format!("expected 6 values, found {}", fields.len())));
                }
                Ok(BotaCommand::CalibrationRow {
                    row,
                    values: floats(&fields)?,
                })
            }
            _ => Err(BotaError::UnknownCommand { text: text.to_owned() }),
        }
    }
}

/// An acknowledgement `r,<d>,<letter>,<rc>`; `rc` 0 means success.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BotaAck {
    /// The `<d>` field (seen as 0; its meaning is unconfirmed).
    pub device: u32,
    /// The letter of the command acknowledged.
    pub letter: char,
    /// Return code, 0 = ok.
    pub code: i32,
}

impl BotaAck {
    /// A success acknowledgement for a command letter.
    pub const fn ok(letter: char) -> Self {
        Self {
            device: 0,
            letter,
            code: 0,
        }
    }

    /// True when the return code is 0.
    pub const fn is_ok(&self) -> bool {
        self.code == 0
    }

    /// The acknowledgement as the device sends it (followed here by CR LF).
    pub fn to_ascii(&self) -> String {
        format!("r,{},{},{}\r\n", self.device, self.letter, self.code)
    }
}

/// Finds acknowledgements in a byte stream that may also hold boot text and binary
/// frames. Allocation-free; push bytes, get an ack when one completes.
///
/// The return code is taken as one digit, optionally signed (the drivers only
/// show single-digit codes; longer ones are unconfirmed).
#[derive(Clone, Debug, Default)]
pub struct AckScanner {
    state: u8,
    device: u32,
    letter: char,
    negative: bool,
    len: usize,
}

/// Longest acknowledgement the scanner follows, bytes (`r,` + up to 6 digits + `,L,-9`).
pub const MAX_ACK_LEN: usize = 14;

impl AckScanner {
    /// A scanner at the start of a stream.
    pub const fn new() -> Self {
        Self {
            state: 0,
            device: 0,
            letter: '\0',
            negative: false,
            len: 0,
        }
    }

    /// How many of the bytes pushed last are a partly matched acknowledgement
    /// (0 when none): a caller that also decodes frames holds these back.
    pub fn pending_len(&self) -> usize {
        self.len
    }

    /// Pushes one byte; returns the acknowledgement it completed, if any.
    pub fn push(&mut self, byte: u8) -> Option<BotaAck> {
        let ack = self.step(byte);
        self.len = match self.state {
            0 => 0,
            1 => 1,
            _ => self.len + 1,
        };
        if self.len > MAX_ACK_LEN {
            self.state = 0;
            self.len = 0;
        }
        ack
    }

    fn step(&mut self, byte: u8) -> Option<BotaAck> {
        let c = byte as char;
        let next = match (self.state, c) {
            (0, 'r') => 1,
            (1, ',') => {
                self.device = 0;
                2
            }
            (2 | 3, '0'..='9') => {
                self.device = self.device.saturating_mul(10).saturating_add(u32::from(byte - b'0'));
                3
            }
            (3, ',') => 4,
            (4, c) if c.is_ascii_graphic() && c != ',' => {
                self.letter = c;
                5
            }
            (5, ',') => {
                self.negative = false;
                6
            }
            (6, '-') => {
                self.negative = true;
                7
            }
            (6 | 7, '0'..='9') => {
                let code = i32::from(byte - b'0');
                self.state = 0;
                return Some(BotaAck {
                    device: self.device,
                    letter: self.letter,
                    code: if self.negative { -code } else { code },
                });
            }
            (_, 'r') => 1,
            _ => 0,
        };
        self.state = next;
        None
    }
}

/// Device side: collects received characters into commands (the simulator's input).
///
/// A command ends when its last field is complete: at once for single-letter
/// commands and for `c`/`f` (whose last field is one digit); for `b` and `m`,
/// whose last value has no terminator, when the caller sees the line idle and
/// calls [`CommandCollector::flush`]. Holds at most 64 bytes, like the device.
#[derive(Clone, Debug, Default)]
pub struct CommandCollector {
    buf: Vec<u8>,
}

/// The device's input buffer size, bytes.
pub const INPUT_BUFFER: usize = 64;

impl CommandCollector {
    /// An empty collector.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(INPUT_BUFFER),
        }
    }

    /// Pushes one received byte; returns a command (or the error for a bad one) when it completed one.
    pub fn push(&mut self, byte: u8) -> Option<Result<BotaCommand, BotaError>> {
        if byte.is_ascii_whitespace() || byte == 0 {
            return None;
        }
        if self.buf.is_empty() {
            return match byte {
                b'C' | b'R' | b'I' | b'#' | b's' | b'l' | b'w' => {
                    Some(BotaCommand::parse(std::str::from_utf8(&[byte]).unwrap_or("?")))
                }
                b'c' | b'f' | b'b' | b'm' => {
                    self.buf.push(byte);
                    None
                }
                _ => Some(Err(BotaError::UnknownCommand {
                    text: (byte as char).escape_default().to_string(),
                })),
            };
        }
        if self.buf.len() >= INPUT_BUFFER {
            return self.flush();
        }
        self.buf.push(byte);
        let commas = self.buf.iter().filter(|b| **b == b',').count();
        let last_field_started = self.buf.last().is_some_and(|b| *b != b',');
        if matches!(self.buf[0], b'c' | b'f') && commas == 4 && last_field_started {
            return self.flush();
        }
        None
    }

    /// Ends the command being collected (the line went idle); `None` when empty.
    pub fn flush(&mut self) -> Option<Result<BotaCommand, BotaError>> {
        if self.buf.is_empty() {
            return None;
        }
        let result = match std::str::from_utf8(&self.buf) {
            Ok(text) => BotaCommand::parse(text),
            Err(_) => Err(BotaError::UnknownCommand {
                text: String::from_utf8_lossy(&self.buf).into_owned(),
            }),
        };
        self.buf.clear();
        Some(result)
    }

    /// True while a command is partly received.
    pub fn is_pending(&self) -> bool {
        !self.buf.is_empty()
    }

    /// True while a command is partly received that only an idle line can end
    /// (`b`, `m`); `c` and `f` end by their field count, however slowly they come.
    pub fn awaits_idle(&self) -> bool {
        matches!(self.buf.first(), Some(b'b' | b'm'))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VECTOR: [u8; FRAME_LEN] = [
        0xaa, 0x00, 0x00, 0x00, 0x00, 0x80, 0x3f, 0x00, 0x00, 0x00, 0xc0, 0x00, 0x00, 0x40, 0x40, 0xcd, 0xcc, 0xcc,
        0x3d, 0xcd, 0xcc, 0x4c, 0x3e, 0x9a, 0x99, 0x99, 0x3e, 0x40, 0xe2, 0x01, 0x00, 0x00, 0x00, 0xc8, 0x41, 0xb0,
        0x7f,
    ];

    fn vector_frame() -> BotaFrame {
        BotaFrame {
            status: 0,
            force: [1.0, -2.0, 3.0],
            moment: [0.1, 0.2, 0.3],
            timestamp_us: 123_456,
            temperature: 25.0,
        }
    }

    fn frame_at(ts: u32) -> BotaFrame {
        BotaFrame {
            timestamp_us: ts,
            force: [ts as f32 * 1e-3, 0.5, -0.5],
            ..vector_frame()
        }
    }

    fn decode_all(d: &mut BotaDecoder, bytes: &[u8]) -> Vec<SensorFrame> {
        let mut out = Vec::new();
        d.push_slice(bytes, |f| out.push(f));
        out
    }

    #[test]
    fn crc_is_x25() {
        assert_eq!(X25.checksum(b"123456789"), 0x906E);
    }

    #[test]
    fn encodes_the_protocol_vector() {
        assert_eq!(vector_frame().encode(), VECTOR);
    }

    #[test]
    fn decodes_the_protocol_vector() {
        let f = BotaFrame::decode(&VECTOR).unwrap();
        assert_eq!(f, vector_frame());
        let mut d = BotaDecoder::new();
        let frames = decode_all(&mut d, &VECTOR);
        assert_eq!(frames.len(), 1);
        let w = frames[0].wrench;
        assert_eq!(w.force.to_array(), [1.0, -2.0, 3.0]);
        assert!((w.moment.x - 0.1).abs() < 1e-7 && (w.moment.z - 0.3).abs() < 1e-7);
        assert_eq!(frames[0].sensor_time_us, Some(123_456));
        assert_eq!(frames[0].temperature, Some(25.0));
        assert!(d.counters().is_clean() && d.is_synced());
    }

    #[test]
    fn header_bytes_inside_payload_do_not_fool_the_resync() {
        // 0xAA in the force, in the timestamp and in the CRC region, joined in midstream.
        let mut frames = Vec::new();
        for i in 0..6u32 {
            let mut f = frame_at(1250 * i + 0xAA00_AA00);
            f.force[0] = f32::from_le_bytes([0xAA, 0xAA, 0x2A, 0x3F]);
            frames.push(f.encode());
        }
        let stream: Vec<u8> = frames.concat();
        for start in 0..FRAME_LEN {
            let mut d = BotaDecoder::with_sample_period_us(1250.0);
            let got = decode_all(&mut d, &stream[start..]);
            let whole = if start == 0 { 6 } else { 5 };
            assert_eq!(got.len(), whole, "joined at byte {start}");
            let c = d.counters();
            assert_eq!(c.bytes_skipped as usize, if start == 0 { 0 } else { FRAME_LEN - start });
            assert_eq!(c.lost_samples, 0);
            assert_eq!(c.timestamp_irregular, 0);
        }
    }

    #[test]
    fn truncated_frame_costs_only_itself() {
        let mut stream = Vec::new();
        stream.extend(frame_at(0).encode());
        stream.extend(&frame_at(1250).encode()[..20]); // cut off mid-frame
        stream.extend(frame_at(2500).encode());
        stream.extend(frame_at(3750).encode());
        let mut d = BotaDecoder::with_sample_period_us(1250.0);
        let got = decode_all(&mut d, &stream);
        let ts: Vec<_> = got.iter().map(|f| f.sensor_time_us.unwrap()).collect();
        assert_eq!(ts, [0, 2500, 3750]);
        let c = d.counters();
        assert_eq!(c.bytes_skipped, 20);
        assert_eq!(c.sync_losses, 1);
        assert_eq!(c.lost_samples, 1);
        assert!(c.crc_errors >= 1);
    }

    #[test]
    fn flipped_bits_are_caught_and_counted() {
        for bit in 8..FRAME_LEN * 8 {
            let mut stream = Vec::new();
            stream.extend(frame_at(0).encode());
            let mut bad = frame_at(1250).encode();
            bad[bit / 8] ^= 1 << (bit % 8);
            stream.extend(bad);
            stream.extend(frame_at(2500).encode());
            stream.extend(frame_at(3750).encode());
            let mut d = BotaDecoder::with_sample_period_us(1250.0);
            let got = decode_all(&mut d, &stream);
            let ts: Vec<_> = got.iter().map(|f| f.sensor_time_us.unwrap()).collect();
            assert_eq!(ts, [0, 2500, 3750], "bit {bit}");
            let c = d.counters();
            assert_eq!(c.bytes_skipped as usize, FRAME_LEN, "bit {bit}");
            assert_eq!((c.sync_losses, c.lost_samples), (1, 1), "bit {bit}");
            assert!(c.crc_errors >= 1);
        }
    }

    #[test]
    fn garbage_runs_are_skipped_and_the_next_frame_kept() {
        // A fixed pseudo-random garbage run, dense in 0xAA, between every pair of frames.
        let mut x = 0x1234_5678u32;
        let mut garbage = || {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            if x % 3 == 0 { 0xAA } else { x as u8 }
        };
        let mut stream = Vec::new();
        let mut garbage_len = 0;
        for i in 0..50u32 {
            stream.extend(frame_at(1250 * i).encode());
            let n = (i as usize * 7) % 90;
            for _ in 0..n {
                stream.push(garbage());
            }
            garbage_len += n;
        }
        let mut d = BotaDecoder::with_sample_period_us(1250.0);
        let got = decode_all(&mut d, &stream);
        assert_eq!(got.len(), 50, "every real frame recovered, none invented");
        for (i, f) in got.iter().enumerate() {
            assert_eq!(f.sensor_time_us, Some(1250 * i as u32));
        }
        let c = d.counters();
        assert_eq!(c.bytes_skipped as usize + d.buffered(), garbage_len);
        assert_eq!(c.lost_samples, 0);
        assert_eq!(c.bytes_received as usize, stream.len());
    }

    #[test]
    fn non_finite_payload_with_valid_crc_is_rejected_and_counted() {
        let mut stream = Vec::new();
        stream.extend(frame_at(0).encode());
        let mut nan = frame_at(1250);
        nan.moment[1] = f32::NAN;
        stream.extend(nan.encode());
        let mut inf = frame_at(2500);
        inf.force[2] = f32::INFINITY;
        stream.extend(inf.encode());
        stream.extend(frame_at(3750).encode());
        let mut d = BotaDecoder::with_sample_period_us(1250.0);
        let got = decode_all(&mut d, &stream);
        assert_eq!(got.len(), 2);
        assert!(got.iter().all(|f| f.wrench.is_finite()));
        let c = d.counters();
        assert_eq!((c.non_finite, c.lost_samples, c.crc_errors), (2, 0, 0));
    }

    #[test]
    fn status_flags_are_handed_on_and_counted() {
        let mut f = frame_at(0);
        f.status = SensorStatus::OVERRANGE | SensorStatus::INVALID_MEASUREMENTS;
        let mut d = BotaDecoder::new();
        let got = decode_all(&mut d, &f.encode());
        assert!(got[0].status.has(SensorStatus::OVERRANGE) && !got[0].status.is_ok());
        assert_eq!(d.counters().status_flagged, 1);
        assert_eq!(d.counters().status_bits_seen, 0b110);
    }

    #[test]
    fn timestamp_gaps_count_lost_samples_across_the_wrap() {
        let start = u32::MAX - 2000;
        let ts = [0u32, 1250, 5000, 6250].map(|t| start.wrapping_add(t));
        let stream: Vec<u8> = ts.iter().flat_map(|t| frame_at(*t).encode()).collect();
        let mut d = BotaDecoder::with_sample_period_us(sample_period_us(64));
        assert_eq!(decode_all(&mut d, &stream).len(), 4);
        assert_eq!(d.counters().lost_samples, 2);
        assert_eq!(d.counters().timestamp_irregular, 0);
    }

    #[test]
    fn commands_round_trip_through_their_text() {
        let cmds = [
            BotaCommand::ConfigMode,
            BotaCommand::RunMode,
            BotaCommand::SoftReset,
            BotaCommand::binary_at(460_800).unwrap(),
            BotaCommand::filter(64).unwrap(),
            BotaCommand::Offsets([0.5, -1.0, 2.25, 0.0, 0.125, -3.0]),
            BotaCommand::CalibrationRow {
                row: 3,
                values: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            },
            BotaCommand::Save,
        ];
        for cmd in cmds {
            let text = cmd.to_ascii();
            assert_eq!(BotaCommand::parse(&text).unwrap(), cmd, "{text}");
            let mut c = CommandCollector::new();
            let mut got = None;
            for b in text.bytes() {
                if let Some(r) = c.push(b) {
                    got = Some(r);
                }
            }
            let got = got.or_else(|| c.flush()).unwrap().unwrap();
            assert_eq!(got, cmd);
        }
        assert_eq!(BotaCommand::binary_at(460_800).unwrap().to_ascii(), "c,0,1,0,4");
        assert_eq!(BotaCommand::filter(64).unwrap().to_ascii(), "f,64,0,1,0");
        assert!(BotaCommand::binary_at(1234).unwrap_err().to_string().contains("1234"));
        assert!(BotaCommand::parse("c,0,1,0").is_err());
        assert!(BotaCommand::parse("x").is_err());
    }

    #[test]
    fn acks_are_found_among_text_and_binary() {
        let mut stream = Vec::new();
        stream.extend(b"App Init\r\nname: x\r\nrr,");
        stream.extend(frame_at(0).encode());
        stream.extend(b"r,0,C,0");
        stream.extend(b"r,0,f,-3\r\n");
        let mut s = AckScanner::new();
        let acks: Vec<_> = stream.iter().filter_map(|b| s.push(*b)).collect();
        assert_eq!(
            acks,
            [
                BotaAck::ok('C'),
                BotaAck {
                    device: 0,
                    letter: 'f',
                    code: -3
                }
            ]
        );
        let mut s = AckScanner::new();
        let got: Vec<_> = BotaAck::ok('R').to_ascii().bytes().filter_map(|b| s.push(b)).collect();
        assert_eq!(got, [BotaAck::ok('R')]);
        // The partly matched length tells a caller which bytes to hold back.
        let mut s = AckScanner::new();
        let lens: Vec<usize> = b"xr,0r,0,C,"
            .iter()
            .map(|b| {
                s.push(*b);
                s.pending_len()
            })
            .collect();
        assert_eq!(lens, [0, 1, 2, 3, 1, 2, 3, 4, 5, 6]);
        let long = b"r,1234567890123";
        let mut s = AckScanner::new();
        long.iter().for_each(|b| {
            s.push(*b);
        });
        assert!(s.pending_len() <= MAX_ACK_LEN);
    }
}
