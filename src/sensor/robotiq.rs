//! Robotiq FT 300 / FT 300-S: the 16-byte stream frame, its decoder, and the
//! Modbus RTU start-stream request and 0xFF stop (docs/PROTOCOLS.md).
//!
//! Frame: `20 4E`, 6 x i16 little-endian (Fx Fy Fz in 1/100 N, Mx My Mz in
//! 1/1000 N·m), CRC-16/Modbus over bytes 0..=13, low byte first. No status, no
//! timestamp: lost frames show only as skipped bytes.

use crc::{CRC_16_MODBUS, Crc};

use super::FrameDecoder;
use super::counters::FaultCounters;
use super::framer::Framer;
use super::sample::{SensorReading, SensorStatus, SensorWrench};

/// Length of one stream frame, bytes.
pub const FRAME_LEN: usize = 16;
/// The two bytes every frame starts with.
pub const HEADER: [u8; 2] = [0x20, 0x4E];
/// Force resolution, N per count.
pub const FORCE_SCALE: f64 = 0.01;
/// Moment resolution, N·m per count.
pub const MOMENT_SCALE: f64 = 0.001;
/// The link's baud rate (8N1).
pub const BAUD: u32 = 19_200;
/// The sensor's Modbus slave id.
pub const SLAVE_ID: u8 = 9;
/// The register that starts the stream when 0x0200 is written to it.
pub const STREAM_REGISTER: u16 = 410;
/// The stream rate of the real sensor, Hz.
pub const STREAM_RATE_HZ: f64 = 100.0;
/// Number of 0xFF bytes that stop the stream.
pub const STOP_LEN: usize = 50;
/// Silence after the stop bytes before the link counts as stopped, ms.
pub const STOP_SILENCE_MS: u64 = 80;

const MODBUS: Crc<u16> = Crc::<u16>::new(&CRC_16_MODBUS);

/// The stop sequence: [`STOP_LEN`] bytes of 0xFF.
pub const STOP: [u8; STOP_LEN] = [0xFF; STOP_LEN];

/// The Modbus request (function 16, one register) that starts the stream:
/// `09 10 01 9A 00 01 02 02 00 CD CA`.
pub fn start_stream_request() -> [u8; 11] {
    let r = STREAM_REGISTER.to_be_bytes();
    let mut b = [SLAVE_ID, 0x10, r[0], r[1], 0x00, 0x01, 0x02, 0x02, 0x00, 0, 0];
    let crc = MODBUS.checksum(&b[..9]);
    b[9..].copy_from_slice(&crc.to_le_bytes());
    b
}

/// The sensor's reply to [`start_stream_request`]: `09 10 01 9A 00 01 21 52`.
pub fn start_stream_reply() -> [u8; 8] {
    let r = STREAM_REGISTER.to_be_bytes();
    let mut b = [SLAVE_ID, 0x10, r[0], r[1], 0x00, 0x01, 0, 0];
    let crc = MODBUS.checksum(&b[..6]);
    b[6..].copy_from_slice(&crc.to_le_bytes());
    b
}

/// One stream frame's fields in counts, as on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RobotiqFrame {
    /// Fx, Fy, Fz in 1/100 N; Mx, My, Mz in 1/1000 N·m.
    pub counts: [i16; 6],
}

impl RobotiqFrame {
    /// The frame nearest to a wrench: rounded to the resolution, saturated at the i16 range
    /// (NaN becomes 0). Returns the frame and whether any channel saturated.
    pub fn quantise(w: &SensorWrench) -> (Self, bool) {
        let a = w.to_array();
        let mut counts = [0i16; 6];
        let mut saturated = false;
        for (i, c) in counts.iter_mut().enumerate() {
            let scale = if i < 3 { FORCE_SCALE } else { MOMENT_SCALE };
            let x = (a[i] / scale).round();
            if !(f64::from(i16::MIN)..=f64::from(i16::MAX)).contains(&x) {
                saturated = true;
            }
            *c = x as i16; // `as` saturates, NaN -> 0
        }
        (Self { counts }, saturated)
    }

    /// The 16 bytes of this frame, CRC included.
    pub fn encode(&self) -> [u8; FRAME_LEN] {
        let mut b = [0u8; FRAME_LEN];
        b[..2].copy_from_slice(&HEADER);
        for (i, c) in self.counts.iter().enumerate() {
            b[2 + 2 * i..4 + 2 * i].copy_from_slice(&c.to_le_bytes());
        }
        let crc = MODBUS.checksum(&b[..14]);
        b[14..].copy_from_slice(&crc.to_le_bytes());
        b
    }

    /// Parses 16 bytes; `None` when the header or the CRC is wrong.
    pub fn decode(b: &[u8; FRAME_LEN]) -> Option<Self> {
        (b[..2] == HEADER && crc_ok(b)).then(|| Self::fields(b))
    }

    fn fields(b: &[u8; FRAME_LEN]) -> Self {
        let mut counts = [0i16; 6];
        for (i, c) in counts.iter_mut().enumerate() {
            *c = i16::from_le_bytes([b[2 + 2 * i], b[3 + 2 * i]]);
        }
        Self { counts }
    }

    /// The wrench in N and N·m, sensor frame.
    pub fn wrench(&self) -> SensorWrench {
        let c = self.counts.map(f64::from);
        SensorWrench::from_array([
            c[0] * FORCE_SCALE,
            c[1] * FORCE_SCALE,
            c[2] * FORCE_SCALE,
            c[3] * MOMENT_SCALE,
            c[4] * MOMENT_SCALE,
            c[5] * MOMENT_SCALE,
        ])
    }
}

fn crc_ok(b: &[u8; FRAME_LEN]) -> bool {
    MODBUS.checksum(&b[..14]) == u16::from_le_bytes([b[14], b[15]])
}

/// Decodes a Robotiq stream into frames, resynchronising byte by byte.
/// The values are integers, so every CRC-valid frame is finite.
///
/// The test vector of `docs/PROTOCOLS.md`:
///
/// ```
/// use rodshape::sensor::{FrameDecoder, robotiq::RobotiqDecoder};
/// let bytes = [0x20, 0x4e, 0x64, 0x00, 0x06, 0xff, 0xe8, 0x03, 0x64, 0x00, 0xce, 0xff, 0x01, 0x00, 0x8d, 0x89];
/// let mut decoder = RobotiqDecoder::new();
/// let frame = bytes.iter().find_map(|b| decoder.push(*b)).expect("one frame");
/// let w = frame.wrench.to_array();
/// let want = [1.0, -2.5, 10.0, 0.1, -0.05, 0.001];
/// assert!(w.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{w:?}");
/// assert_eq!(frame.sensor_time_us, None); // no timestamp on this wire
/// ```
#[derive(Clone, Debug, Default)]
pub struct RobotiqDecoder {
    framer: Framer<FRAME_LEN>,
    counters: FaultCounters,
}

impl RobotiqDecoder {
    /// A decoder at the start of a stream.
    pub fn new() -> Self {
        Self::default()
    }
}

impl FrameDecoder for RobotiqDecoder {
    const FRAME_LEN: usize = FRAME_LEN;

    fn push(&mut self, byte: u8) -> Option<SensorReading> {
        let bytes = self.framer.push(byte, &HEADER, crc_ok, &mut self.counters)?;
        self.counters.frames += 1;
        Some(SensorReading {
            wrench: RobotiqFrame::fields(&bytes).wrench(),
            status: SensorStatus(0),
            sensor_time_us: None,
            temperature: None,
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

#[cfg(test)]
mod tests {
    use super::*;

    const VECTOR: [u8; FRAME_LEN] = [
        0x20, 0x4e, 0x64, 0x00, 0x06, 0xff, 0xe8, 0x03, 0x64, 0x00, 0xce, 0xff, 0x01, 0x00, 0x8d, 0x89,
    ];

    fn frame(i: i16) -> RobotiqFrame {
        RobotiqFrame {
            counts: [i, -i, 100, 0x4E20, 0x204E, 7],
        }
    }

    fn decode_all(d: &mut RobotiqDecoder, bytes: &[u8]) -> Vec<RobotiqFrame> {
        let mut out = Vec::new();
        d.push_slice(bytes, |f| out.push(RobotiqFrame::quantise(&f.wrench).0));
        out
    }

    #[test]
    fn crc_is_modbus() {
        assert_eq!(MODBUS.checksum(b"123456789"), 0x4B37);
    }

    #[test]
    fn the_protocol_vectors() {
        let w = SensorWrench::from_array([1.00, -2.50, 10.00, 0.100, -0.050, 0.001]);
        let (f, saturated) = RobotiqFrame::quantise(&w);
        assert!(!saturated);
        assert_eq!(f.encode(), VECTOR);
        let back = RobotiqFrame::decode(&VECTOR).unwrap().wrench();
        for (a, b) in back.to_array().iter().zip(w.to_array()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        assert_eq!(
            start_stream_request(),
            [0x09, 0x10, 0x01, 0x9A, 0x00, 0x01, 0x02, 0x02, 0x00, 0xCD, 0xCA]
        );
        assert_eq!(start_stream_reply(), [0x09, 0x10, 0x01, 0x9A, 0x00, 0x01, 0x21, 0x52]);
    }

    #[test]
    fn quantise_saturates_and_flags() {
        let (f, saturated) = RobotiqFrame::quantise(&SensorWrench::from_array([1e6, -1e6, f64::NAN, 0.0, 0.0, 0.0]));
        assert!(saturated);
        assert_eq!(f.counts[..3], [i16::MAX, i16::MIN, 0]);
    }

    #[test]
    fn resyncs_after_flips_truncation_and_garbage_with_headers_inside() {
        let mut stream = Vec::new();
        let mut expect = Vec::new();
        let mut skipped = 0;
        for i in 0..40i16 {
            let mut b = frame(i).encode();
            match i % 5 {
                1 => {
                    b[(i as usize * 3) % FRAME_LEN] ^= 1 << (i % 8); // flipped bit
                    skipped += FRAME_LEN;
                }
                2 => {
                    stream.extend(&b[..9]); // truncated frame
                    skipped += 9;
                    stream.extend(b);
                    expect.push(frame(i));
                    continue;
                }
                3 => {
                    let garbage = [0x20, 0x4E, 0x20, 0x20, 0x4E, 0xFF, 0x00, 0x4E];
                    stream.extend(garbage);
                    skipped += garbage.len();
                    expect.push(frame(i));
                }
                _ => expect.push(frame(i)),
            }
            stream.extend(b);
        }
        let mut d = RobotiqDecoder::new();
        assert_eq!(decode_all(&mut d, &stream), expect);
        let c = d.counters();
        assert_eq!(c.bytes_skipped as usize, skipped);
        assert_eq!(c.frames as usize, expect.len());
        assert!(c.sync_losses >= 8);
    }
}
