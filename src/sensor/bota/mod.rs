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
use super::sample::{SensorReading, SensorStatus, SensorWrench};

mod ack;
mod command;
mod device;
mod frame;

pub use ack::*;
pub use command::*;
pub use device::*;
pub use frame::*;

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

    fn decode_all(d: &mut BotaDecoder, bytes: &[u8]) -> Vec<SensorReading> {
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
