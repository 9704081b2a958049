//! No byte stream makes a codec panic, hand on a non-finite wrench, or lose
//! count of a byte; valid frames in a clean stream all come out unchanged.

use proptest::prelude::*;
use rodshape::sensor::FrameDecoder;
use rodshape::sensor::bota::{self, BotaDecoder, BotaFrame};
use rodshape::sensor::robotiq::{self, RobotiqDecoder, RobotiqFrame};

/// Every byte is in a frame (handed on or rejected as non-finite), skipped, or still buffered.
fn check_accounting<D: FrameDecoder>(d: &D, len: usize) {
    let c = d.counters();
    assert_eq!(c.bytes_received as usize, len);
    let framed = (c.frames + c.non_finite) as usize * D::FRAME_LEN;
    assert_eq!(framed + c.bytes_skipped as usize + d.buffered(), len, "{c}");
}

fn run<D: FrameDecoder>(mut d: D, bytes: &[u8]) -> D {
    d.push_slice(bytes, |f| {
        assert!(f.wrench.is_finite(), "non-finite wrench handed on: {f:?}");
        assert!(f.temperature.is_none_or(f32::is_finite));
    });
    check_accounting(&d, bytes.len());
    d
}

/// A Bota frame from arbitrary bit patterns: NaN, infinities and 0xAA bytes included.
fn any_bota_frame() -> impl Strategy<Value = BotaFrame> {
    (
        any::<u16>(),
        prop::array::uniform6(any::<u32>()),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(|(s, v, ts, t)| BotaFrame {
            status: s,
            force: [f32::from_bits(v[0]), f32::from_bits(v[1]), f32::from_bits(v[2])],
            moment: [f32::from_bits(v[3]), f32::from_bits(v[4]), f32::from_bits(v[5])],
            timestamp_us: ts,
            temperature: f32::from_bits(t),
        })
}

/// Pieces of a stream: a valid frame, a frame with one bit flipped, a truncated frame, or garbage.
#[derive(Clone, Debug)]
enum Piece {
    Frame,
    Flipped(usize),
    Truncated(usize),
    Garbage(Vec<u8>),
}

fn any_piece() -> impl Strategy<Value = Piece> {
    prop_oneof![
        4 => Just(Piece::Frame),
        1 => any::<usize>().prop_map(Piece::Flipped),
        1 => any::<usize>().prop_map(Piece::Truncated),
        1 => prop::collection::vec(any::<u8>(), 0..80).prop_map(Piece::Garbage),
    ]
}

fn assemble(frames: &[Vec<u8>], pieces: &[Piece]) -> Vec<u8> {
    let mut out = Vec::new();
    for (f, p) in frames.iter().zip(pieces) {
        match p {
            Piece::Frame => out.extend(f),
            Piece::Flipped(bit) => {
                let mut f = f.clone();
                let bit = bit % (f.len() * 8);
                f[bit / 8] ^= 1 << (bit % 8);
                out.extend(f);
            }
            Piece::Truncated(n) => out.extend(&f[..n % f.len()]),
            Piece::Garbage(g) => {
                out.extend(g);
                out.extend(f);
            }
        }
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic_nor_emit_non_finite(bytes in prop::collection::vec(any::<u8>(), 0..4000)) {
        run(BotaDecoder::with_sample_period_us(1250.0), &bytes);
        run(RobotiqDecoder::new(), &bytes);
    }

    #[test]
    fn header_dense_bytes_never_panic(bytes in prop::collection::vec(prop_oneof![Just(0xAAu8), Just(0x20), Just(0x4E), any::<u8>()], 0..4000)) {
        run(BotaDecoder::new(), &bytes);
        run(RobotiqDecoder::new(), &bytes);
    }

    #[test]
    fn bota_faulty_streams_keep_count(frames in prop::collection::vec(any_bota_frame(), 1..60), pieces in prop::collection::vec(any_piece(), 60)) {
        let encoded: Vec<Vec<u8>> = frames.iter().map(|f| f.encode().to_vec()).collect();
        run(BotaDecoder::with_sample_period_us(bota::sample_period_us(64)), &assemble(&encoded, &pieces));
    }

    #[test]
    fn robotiq_faulty_streams_keep_count(counts in prop::collection::vec(prop::array::uniform6(any::<i16>()), 1..60), pieces in prop::collection::vec(any_piece(), 60)) {
        let encoded: Vec<Vec<u8>> = counts.iter().map(|c| RobotiqFrame { counts: *c }.encode().to_vec()).collect();
        run(RobotiqDecoder::new(), &assemble(&encoded, &pieces));
    }

    #[test]
    fn clean_bota_streams_decode_exactly(frames in prop::collection::vec(any_bota_frame(), 1..60)) {
        let bytes: Vec<u8> = frames.iter().flat_map(|f| f.encode()).collect();
        let mut got = Vec::new();
        let mut d = BotaDecoder::new();
        d.push_slice(&bytes, |f| got.push(f));
        let finite: Vec<&BotaFrame> = frames.iter().filter(|f| f.wrench().is_finite()).collect();
        prop_assert_eq!(got.len(), finite.len());
        for (g, f) in got.iter().zip(finite) {
            prop_assert_eq!(g.wrench, f.wrench());
            prop_assert_eq!(g.sensor_time_us, Some(f.timestamp_us));
            prop_assert_eq!(g.status.0, f.status);
        }
        prop_assert_eq!(d.counters().bytes_skipped, 0);
        prop_assert_eq!(d.counters().non_finite as usize, frames.len() - got.len());
    }

    #[test]
    fn clean_robotiq_streams_decode_exactly(counts in prop::collection::vec(prop::array::uniform6(any::<i16>()), 1..60)) {
        let bytes: Vec<u8> = counts.iter().flat_map(|c| RobotiqFrame { counts: *c }.encode()).collect();
        let mut got = Vec::new();
        let mut d = RobotiqDecoder::new();
        d.push_slice(&bytes, |f| got.push(RobotiqFrame::quantise(&f.wrench).0.counts));
        prop_assert_eq!(got, counts);
        prop_assert_eq!(d.counters().bytes_skipped, 0);
    }
}

#[test]
fn frame_lengths_match_the_protocol() {
    assert_eq!(bota::FRAME_LEN, 37);
    assert_eq!(robotiq::FRAME_LEN, 16);
}
