//! The long-fuzz stand-in for `cargo fuzz` (nightly Rust is not available here):
//! proptest targets for each codec (Bota frames, Robotiq frames, Bota
//! acknowledgements and commands), the rod-file parser and the scene parser.
//! `cargo test` runs a few cases; a long run sets the case count:
//!
//!     RODSHAPE_FUZZ_CASES=200000 cargo test --release --test fuzz_long
//!
//! Invariants: no panic; a decoder hands on only finite wrenches and accounts for
//! every byte; a command or acknowledgement that parses prints back to itself; a
//! rod file that parses gives a rod whose every estimate is finite or an error;
//! a scene that parses validates and its firmware runs.

use std::path::Path;

use proptest::prelude::*;
use proptest::test_runner::Config;
use rodshape::estimator::EstimateError;
use rodshape::scene::{Firmware, Scene};
use rodshape::sensor::FrameDecoder;
use rodshape::sensor::bota::{self, AckScanner, BotaAck, BotaCommand, BotaDecoder, BotaFrame, CommandCollector};
use rodshape::sensor::robotiq::{RobotiqDecoder, RobotiqFrame};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

/// Cases per target: `RODSHAPE_FUZZ_CASES`, default 64 (keeps `cargo test` fast).
fn cases() -> u32 {
    std::env::var("RODSHAPE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

fn config() -> Config {
    Config {
        cases: cases(),
        // Long runs must not stop on proptest's global reject limit, and failures
        // are reported with the regression seed in tests/it/fuzz_long.proptest-regressions.
        max_global_rejects: u32::MAX,
        ..Config::default()
    }
}

/// Every byte is in a frame (handed on or rejected as non-finite), skipped, or still buffered.
fn decode_all<D: FrameDecoder>(mut d: D, bytes: &[u8]) -> D {
    d.push_slice(bytes, |f| {
        assert!(f.wrench.is_finite(), "non-finite wrench handed on: {f:?}");
        assert!(f.temperature.is_none_or(f32::is_finite));
    });
    let c = d.counters();
    assert_eq!(c.bytes_received as usize, bytes.len());
    let framed = (c.frames + c.non_finite) as usize * D::FRAME_LEN;
    assert_eq!(framed + c.bytes_skipped as usize + d.buffered(), bytes.len(), "{c}");
    d
}

/// Bytes biased towards what confuses a framer: header bytes, zeros, 0xFF, NaN patterns.
fn nasty_byte() -> impl Strategy<Value = u8> {
    prop_oneof![
        4 => any::<u8>(),
        2 => Just(0xAAu8),
        1 => Just(0x00),
        1 => Just(0xFF),
        1 => Just(0x7F),
        1 => Just(0xC0),
        1 => Just(0x20),
        1 => Just(0x4E),
    ]
}

/// A Bota frame from bit patterns: NaN, infinities, subnormals; CRC always valid.
fn bota_frame() -> impl Strategy<Value = BotaFrame> {
    let value = prop_oneof![
        3 => any::<u32>(),
        1 => Just(f32::NAN.to_bits()),
        1 => Just(f32::INFINITY.to_bits()),
        1 => Just(1u32), // the smallest subnormal
        1 => Just(1e30f32.to_bits()),
        1 => Just(0xAAAA_AAAAu32),
    ];
    (any::<u16>(), prop::array::uniform6(value), any::<u32>(), any::<u32>()).prop_map(|(s, v, ts, t)| BotaFrame {
        status: s,
        force: [f32::from_bits(v[0]), f32::from_bits(v[1]), f32::from_bits(v[2])],
        moment: [f32::from_bits(v[3]), f32::from_bits(v[4]), f32::from_bits(v[5])],
        timestamp_us: ts,
        temperature: f32::from_bits(t),
    })
}

/// Ways to damage a stream of valid frames.
#[derive(Clone, Debug)]
enum Damage {
    None,
    Flip(usize),
    Truncate(usize),
    Insert(Vec<u8>),
    Duplicate,
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        4 => Just(Damage::None),
        1 => any::<usize>().prop_map(Damage::Flip),
        1 => any::<usize>().prop_map(Damage::Truncate),
        1 => prop::collection::vec(nasty_byte(), 0..50).prop_map(Damage::Insert),
        1 => Just(Damage::Duplicate),
    ]
}

fn damaged(frames: &[Vec<u8>], damage: &[Damage]) -> Vec<u8> {
    let mut out = Vec::new();
    for (f, d) in frames.iter().zip(damage.iter().cycle()) {
        match d {
            Damage::None => out.extend(f),
            Damage::Flip(bit) => {
                let mut f = f.clone();
                let bit = bit % (f.len() * 8);
                f[bit / 8] ^= 1 << (bit % 8);
                out.extend(f);
            }
            Damage::Truncate(n) => out.extend(&f[..n % f.len()]),
            Damage::Insert(g) => {
                out.extend(g);
                out.extend(f);
            }
            Damage::Duplicate => {
                out.extend(f);
                out.extend(f);
            }
        }
    }
    out
}

/// A valid rod file with every optional table, as `key = value` lines per table.
const ROD_TEMPLATE: &str = "length = 1.0
[stiffness]
twist = 0.7
bend_y = [1.0, 2.0, 0.5]
bend_z = 1.5
[intrinsic]
twist = 0.1
bend_y = 0.0
bend_z = [0.5, -0.5]
[gravity]
linear_density = 0.05
acceleration = [0.0, 0.0, -9.81]
[discretisation]
scheme = \"rk4\"
segments = 8
";

/// Values that break parsers and validators.
fn nasty_value() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("nan".to_string()),
        Just("-nan".to_string()),
        Just("inf".to_string()),
        Just("-inf".to_string()),
        Just("1e30".to_string()),
        Just("1e-30".to_string()),
        Just("1e308".to_string()),
        Just("1e400".to_string()),
        Just("5e-324".to_string()),
        Just("2.2250738585072014e-308".to_string()),
        Just("0".to_string()),
        Just("-0.0".to_string()),
        Just("-1".to_string()),
        Just("18446744073709551616".to_string()),
        Just("9223372036854775807".to_string()),
        Just("[]".to_string()),
        Just("[1.0]".to_string()),
        Just("[nan, 1.0]".to_string()),
        Just("[1e30, 1e-30, 1e30]".to_string()),
        Just("[[1.0, 2.0]]".to_string()),
        Just("\"rk4\"".to_string()),
        Just("\"chain-exact\"".to_string()),
        Just("\"\"".to_string()),
        Just("{}".to_string()),
        Just("true".to_string()),
        Just("1979-05-27".to_string()),
        (-1e6f64..1e6).prop_map(|v| format!("{v:?}")),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<i64>().prop_map(|v| v.to_string()),
        prop::collection::vec(any::<f64>(), 0..5).prop_map(|v| format!("{v:?}")),
        "[ -~]{0,12}",
    ]
}

/// Mutations of a line-based TOML text.
#[derive(Clone, Debug)]
enum Edit {
    /// Replace the value of line i (if it has one).
    Value(usize, String),
    /// Delete line i.
    Delete(usize),
    /// Duplicate line i.
    Duplicate(usize),
    /// Insert raw text at a character position.
    Insert(usize, String),
    /// Cut the text at a position (a truncated file).
    Truncate(usize),
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        6 => (any::<usize>(), nasty_value()).prop_map(|(i, v)| Edit::Value(i, v)),
        1 => any::<usize>().prop_map(Edit::Delete),
        1 => any::<usize>().prop_map(Edit::Duplicate),
        1 => (any::<usize>(), "[\\[\\]=\",.#\n a-z0-9\u{0}-\u{1f}\u{80}-\u{10ffff}]{0,8}").prop_map(|(i, s)| Edit::Insert(i, s)),
        1 => any::<usize>().prop_map(Edit::Truncate),
    ]
}

fn apply(text: &str, edits: &[Edit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut tail: Option<(usize, String)> = None;
    for e in edits {
        if lines.is_empty() {
            break;
        }
        let n = lines.len();
        match e {
            Edit::Value(i, v) => {
                let line = &mut lines[i % n];
                if let Some(eq) = line.find('=') {
                    line.truncate(eq + 1);
                    line.push(' ');
                    line.push_str(v);
                }
            }
            Edit::Delete(i) => {
                lines.remove(i % n);
            }
            Edit::Duplicate(i) => {
                let l = lines[i % n].clone();
                lines.insert(i % n, l);
            }
            Edit::Insert(i, s) => tail = Some((*i, s.clone())),
            Edit::Truncate(i) => tail = Some((*i, String::from("\u{0}truncate"))),
        }
    }
    let mut out = lines.join("\n");
    out.push('\n');
    if let Some((i, s)) = tail {
        let mut at = i % (out.len() + 1);
        while !out.is_char_boundary(at) {
            at -= 1;
        }
        if s == "\u{0}truncate" {
            out.truncate(at);
        } else {
            out.insert_str(at, &s);
        }
    }
    out
}

/// A parsed rod must be usable: every scheme builds, every estimate is finite or an error.
fn exercise_rod(rod: &Rod, wrench: [f64; 6]) {
    let w = BaseWrench::from_array(wrench);
    for scheme in Scheme::ALL {
        let mut est = Estimator::new(rod, scheme, 4).unwrap();
        let mut shape = est.new_shape();
        match est.estimate(&w, &mut shape) {
            Ok(()) => {
                assert!(shape.is_finite(), "{scheme}: Ok with a non-finite shape for {rod:?}");
                assert!(est.diagnostics().max_joint_residual.is_finite(), "{scheme}: {rod:?}");
            }
            Err(EstimateError::NonFiniteShape { .. } | EstimateError::Wrench(_)) => {}
            Err(e) => panic!("{scheme}: unexpected error {e}"),
        }
    }
}

fn wrench_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0f64..10.0,
        1 => any::<f64>(),
        1 => Just(1e30),
        1 => Just(f64::from_bits(1)),
        1 => Just(0.0),
    ]
}

fn assert_prints_stably(cmd: BotaCommand, text: &str) {
    let printed = cmd.to_ascii();
    let again = BotaCommand::parse(&printed).unwrap_or_else(|e| panic!("{text:?} -> {printed:?}: {e}"));
    assert_eq!(again.to_ascii(), printed, "{text:?}");
    assert_eq!(again.letter(), cmd.letter());
}

const SCENES: [&str; 3] = ["bota-sine.toml", "bota-faults.toml", "robotiq-ramp.toml"];

proptest! {
    #![proptest_config(config())]

    #[test]
    fn bota_decoder_random_bytes(bytes in prop::collection::vec(nasty_byte(), 0..4000), period in prop_oneof![Just(None), (1.0f64..5000.0).prop_map(Some)]) {
        let mut d = BotaDecoder::new();
        d.set_sample_period_us(period);
        decode_all(d, &bytes);
    }

    #[test]
    fn bota_decoder_damaged_frames(frames in prop::collection::vec(bota_frame(), 1..80), dmg in prop::collection::vec(damage(), 1..80)) {
        let encoded: Vec<Vec<u8>> = frames.iter().map(|f| f.encode().to_vec()).collect();
        let d = decode_all(BotaDecoder::with_sample_period_us(bota::sample_period_us(64)), &damaged(&encoded, &dmg));
        // A valid CRC over a non-finite payload is counted, never handed on (checked in decode_all).
        if dmg.iter().all(|d| matches!(d, Damage::None)) {
            let bad = frames.iter().filter(|f| !f.wrench().is_finite()).count();
            prop_assert_eq!(d.counters().non_finite as usize, bad);
        }
    }

    #[test]
    fn robotiq_decoder_random_and_damaged(bytes in prop::collection::vec(nasty_byte(), 0..3000), counts in prop::collection::vec(prop::array::uniform6(any::<i16>()), 1..80), dmg in prop::collection::vec(damage(), 1..80)) {
        decode_all(RobotiqDecoder::new(), &bytes);
        let encoded: Vec<Vec<u8>> = counts.iter().map(|c| RobotiqFrame { counts: *c }.encode().to_vec()).collect();
        decode_all(RobotiqDecoder::new(), &damaged(&encoded, &dmg));
    }

    #[test]
    fn bota_ack_scanner(bytes in prop::collection::vec(prop_oneof![Just(b'r'), Just(b','), Just(b'-'), 0x30u8..0x3a, any::<u8>()], 0..2000), acks in prop::collection::vec((0u32..1000, prop::char::range('!', '~'), -9i32..10), 0..20)) {
        let mut s = AckScanner::new();
        for b in &bytes {
            let _ = s.push(*b);
            prop_assert!(s.pending_len() <= bota::MAX_ACK_LEN);
        }
        // Well-formed acknowledgements after any prefix come out unchanged.
        for (device, letter, code) in acks {
            if letter == ',' || letter == 'r' {
                continue;
            }
            let ack = BotaAck { device, letter, code };
            let mut got = None;
            for b in format!("\r\n{}", ack.to_ascii()).bytes() {
                if let Some(a) = s.push(b) {
                    got = Some(a);
                }
            }
            prop_assert_eq!(got, Some(ack));
        }
    }

    #[test]
    fn bota_command_parsing(text in prop_oneof!["[cfbmCRI#slw][-,0-9.e+a-z]{0,40}", "\\PC{0,64}"], bytes in prop::collection::vec(prop_oneof![Just(b','), 0x30u8..0x3a, any::<u8>()], 0..600)) {
        // A command that parses prints to text that parses back; printing is stable
        // from there (offsets and calibration rows are printed with 6 decimals, as
        // the device takes them, so the first print may round).
        if let Ok(cmd) = BotaCommand::parse(&text) {
            assert_prints_stably(cmd, &text);
        }
        // The firmware's collector never panics and never holds more than its buffer.
        let mut c = CommandCollector::new();
        for b in &bytes {
            if let Some(Ok(cmd)) = c.push(*b) {
                assert_prints_stably(cmd, "collected");
            }
        }
        let _ = c.flush();
        prop_assert!(!c.is_pending());
    }

    #[test]
    fn rod_file_parser(edits in prop::collection::vec(edit(), 0..6), raw in "\\PC{0,200}", wrench in prop::array::uniform6(wrench_value())) {
        // Arbitrary text: an error or a rod, never a panic.
        if let Ok(rod) = Rod::from_toml_str(&raw) {
            exercise_rod(&rod, wrench);
        }
        let text = apply(ROD_TEMPLATE, &edits);
        match Rod::from_toml_str(&text) {
            Ok(rod) => {
                // What parses also round-trips through its own text.
                let again = Rod::from_toml_str(&rod.to_toml_string()).unwrap();
                prop_assert_eq!(&again, &rod);
                exercise_rod(&rod, wrench);
            }
            Err(e) => prop_assert!(e.to_string().starts_with("rod file"), "{}", e),
        }
    }

    #[test]
    fn scene_parser(which in 0..SCENES.len(), edits in prop::collection::vec(edit(), 0..5)) {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
        let text = std::fs::read_to_string(dir.join(SCENES[which])).unwrap();
        let text = apply(&text, &edits);
        if let Ok(scene) = Scene::from_toml_str(&text, &dir) {
            prop_assert!(scene.validate().is_ok());
            // Its firmware boots and streams a few frames without panicking.
            if let Ok(mut fw) = Firmware::new(scene) {
                let mut out = Vec::new();
                fw.boot(0.0, &mut out);
                fw.receive(b"R", 0.001, &mut out);
                let mut t = 0.0;
                for _ in 0..20 {
                    t += fw.sample_period().max(1e-4);
                    fw.poll(t, &mut out);
                }
                let _ = fw.last_shape();
            }
        }
    }
}
