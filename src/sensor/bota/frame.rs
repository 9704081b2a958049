//! The binary frame: its fields, encoding and CRC, and the decoder that finds frames in a byte stream.

#[allow(unused_imports)]
use super::*;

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

    fn push(&mut self, byte: u8) -> Option<SensorReading> {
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
        Some(SensorReading {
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
