//! Hard cases, bad-input family: NaN, inf, subnormals and absurd magnitudes in
//! wrenches and rod files; malformed TOML; sensor streams of random bytes,
//! all-0xAA, all-zero, truncated frames and a valid CRC over a NaN payload; and
//! the daemon fed such samples. Each gives a clear error or a flagged sample: no
//! panic, no NaN published. (tests/it/bad_input.rs has the first cases; this file
//! sweeps them.)

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use rodshape::daemon::source::{Log, Source, SourceCounters};
use rodshape::daemon::{Daemon, DaemonConfig, Sink, Summary};
use rodshape::estimator::EstimateError;
use rodshape::output::Clock;
use rodshape::recording::Recorder;
use rodshape::rng::Rng;
use rodshape::sensor::bota::{self, BotaDecoder, BotaFrame};
use rodshape::sensor::robotiq::{self, RobotiqDecoder, RobotiqFrame};
use rodshape::sensor::{FrameDecoder, WrenchSample};
use rodshape::wrench::WrenchError;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

const BAD: [f64; 3] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
const ODD: [f64; 7] = [5e-324, -2.2250738585072014e-308, -0.0, 1e30, -1e30, 1e300, f64::MAX];

/// The estimator's contract for any input: Ok with a finite shape, or an error
/// that says why; the shape buffer is never left half-NaN behind an Ok.
fn check_estimate(est: &mut Estimator, a: [f64; 6]) -> Result<(), EstimateError> {
    let mut s = est.new_shape();
    let r = est.estimate(&BaseWrench::from_array(a), &mut s);
    match &r {
        Ok(()) => {
            assert!(s.is_finite(), "{}: Ok but not finite for {a:?}", est.scheme());
            assert!(s.max_orthonormality_error() < 1e-9, "{}: {a:?}", est.scheme());
            // chain-exact's residual too (regression: |b| overflowed to inf for
            // components above 1.3e154 and the residual was inf / inf = NaN).
            let r = est.diagnostics().max_joint_residual;
            assert!(r.is_finite(), "{}: residual {r} for {a:?}", est.scheme());
        }
        Err(EstimateError::Wrench(WrenchError::NonFinite { .. })) => assert!(a.iter().any(|v| !v.is_finite())),
        Err(EstimateError::NonFiniteShape { .. }) => assert!(a.iter().all(|v| v.is_finite())),
        Err(e) => panic!("unexpected error {e}"),
    }
    r
}

#[test]
fn every_component_nan_inf_subnormal_or_absurd_in_every_scheme() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let heavy = rod
        .clone()
        .with_gravity(1.0, glam::DVec3::new(0.0, 0.0, -9.81))
        .unwrap();
    let mut overflowed = Vec::new();
    for rod in [&rod, &heavy] {
        for scheme in Scheme::ALL {
            let mut est = Estimator::new(rod, scheme, 16).unwrap();
            for c in 0..6 {
                for v in BAD {
                    let mut a = [0.1, 0.2, 0.3, 0.01, 0.02, 0.03];
                    a[c] = v;
                    let e = check_estimate(&mut est, a).unwrap_err();
                    let msg = e.to_string();
                    assert!(msg.contains(rodshape::wrench::COMPONENT_NAMES[c]), "{msg}");
                }
                for v in ODD {
                    let mut a = [0.1, 0.2, 0.3, 0.01, 0.02, 0.03];
                    a[c] = v;
                    if check_estimate(&mut est, a).is_err() {
                        overflowed.push((scheme, c, v));
                    }
                }
            }
            // All six absurd at once.
            for v in ODD {
                let _ = check_estimate(&mut est, [v; 6]);
            }
        }
    }
    // Subnormals and zeros never overflow; 1e30 and up may (and are reported).
    assert!(overflowed.iter().all(|(_, _, v)| v.abs() >= 1e30), "{overflowed:?}");
    eprintln!(
        "{} of the absurd single-component wrenches overflowed (NonFiniteShape)",
        overflowed.len()
    );
}

#[test]
fn rod_files_with_nan_inf_subnormal_and_absurd_values() {
    let keys = [
        "length",
        "stiffness.twist",
        "stiffness.bend_y",
        "stiffness.bend_z",
        "intrinsic.bend_z",
        "gravity.linear_density",
    ];
    let values = [
        "nan", "inf", "-inf", "5e-324", "1e30", "1e-30", "1e300", "-0.0", "0", "1e400",
    ];
    for key in keys {
        for v in values {
            let val = |k: &str, default: &str| if k == key { v.to_string() } else { default.to_string() };
            let text = format!(
                "length = {}\n[stiffness]\ntwist = {}\nbend_y = {}\nbend_z = {}\n[intrinsic]\nbend_z = {}\n[gravity]\nlinear_density = {}\nacceleration = [0.0, 0.0, -9.81]\n",
                val("length", "1.0"),
                val("stiffness.twist", "0.7"),
                val("stiffness.bend_y", "1.0"),
                val("stiffness.bend_z", "1.5"),
                val("intrinsic.bend_z", "0.5"),
                val("gravity.linear_density", "0.05"),
            );
            match Rod::from_toml_str(&text) {
                Err(e) => {
                    let msg = e.to_string();
                    // 1e400 is a TOML syntax error (out of range); the others name the key.
                    assert!(msg.starts_with("rod file"), "{msg}");
                    if v != "1e400" {
                        assert!(msg.contains(key), "{key} = {v}: {msg}");
                    }
                }
                Ok(rod) => {
                    // Accepted: every scheme gives a finite shape or says it overflowed.
                    for scheme in Scheme::ALL {
                        let mut est = Estimator::new(&rod, scheme, 8).unwrap();
                        let _ = check_estimate(&mut est, [0.1, 0.2, 0.3, 0.01, 0.02, 0.03]);
                        let _ = check_estimate(&mut est, [0.0; 6]);
                    }
                }
            }
        }
    }
    // NaN and inf are rejected everywhere; zero and negative where a positive value is needed.
    for key in ["length", "stiffness.twist", "gravity.linear_density"] {
        let name = key.rsplit('.').next().unwrap();
        let text = "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[gravity]\nlinear_density = 1\nacceleration = [0, 0, -9.81]\n"
            .replace(&format!("{name} = 1\n"), &format!("{name} = nan\n"));
        assert!(text.contains("nan"), "{text}");
        assert!(Rod::from_toml_str(&text).is_err(), "{key} = nan accepted");
    }
}

#[test]
fn malformed_toml_is_a_syntax_error_not_a_panic() {
    let texts = [
        "\u{0}",
        "length = 1.0\n[stiffness",
        "length = = 1",
        "[[stiffness]]\ntwist = 1",
        "length = 1.0\nlength = 2.0",
        "length = 1.0\n[stiffness]\ntwist = [1, \"a\"]\nbend_y = 1\nbend_z = 1",
        "length = 1.0\n[stiffness]\ntwist = { a = 1 }\nbend_y = 1\nbend_z = 1",
        "length = 1.0\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[discretisation]\nsegments = 1e3",
        "length = 1.0\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[discretisation]\nscheme = \"euler\"",
        "length = 1.0\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n[gravity]\nacceleration = [0, 0]",
        "\u{feff}length = 1.0",
        "length = 1_000.0\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n\u{7f}",
        &"[".repeat(10_000),
        &format!("length = {}", "9".repeat(5000)),
    ];
    for t in texts {
        match Rod::from_toml_str(t) {
            Err(e) => assert!(e.to_string().starts_with("rod file"), "{e}"),
            Ok(rod) => panic!("{t:?} parsed as {rod:?}"),
        }
    }
}

fn decode<D: FrameDecoder>(mut d: D, bytes: &[u8]) -> (D, usize) {
    let mut n = 0;
    d.push_slice(bytes, |f| {
        assert!(f.wrench.is_finite(), "{f:?}");
        n += 1;
    });
    (d, n)
}

#[test]
fn sensor_streams_of_junk_give_no_frame_and_count_every_byte() {
    let mut rng = Rng::new(42);
    let random: Vec<u8> = (0..200_000).map(|_| rng.next_u64() as u8).collect();
    let streams: [(&str, Vec<u8>); 4] = [
        ("random", random),
        ("all 0xAA", vec![0xAA; 100_000]),
        ("all zero", vec![0; 100_000]),
        ("all 0xFF", vec![0xFF; 100_000]),
    ];
    for (name, bytes) in &streams {
        let (b, nb) = decode(BotaDecoder::new(), bytes);
        let (r, nr) = decode(RobotiqDecoder::new(), bytes);
        eprintln!(
            "{name}: bota {nb} frames {}, robotiq {nr} frames {}",
            b.counters(),
            r.counters()
        );
        for c in [b.counters(), r.counters()] {
            assert_eq!(c.bytes_received as usize, bytes.len());
        }
        // Measured: no frame in any of these streams (a constant run never passes
        // either CRC; Bota counts 99 964 CRC errors on the 0xAA run, one per header
        // candidate, and skips every byte). A chance CRC match in random bytes would
        // still have to be finite to come out.
        if *name == "random" {
            assert!(nb < 10 && nr < 50, "{name}: {nb} {nr}");
        } else {
            assert_eq!((nb, nr), (0, 0), "{name}: frames found in a constant run");
        }
    }
}

#[test]
fn truncated_frames_then_valid_ones_resynchronise() {
    let frame = |i: u32| BotaFrame {
        status: 0,
        force: [0.1 * i as f32, 0.0, 0.0],
        moment: [0.0, 0.0, 0.01],
        timestamp_us: 1000 * i,
        temperature: 25.0,
    };
    for cut in 1..bota::FRAME_LEN {
        let mut bytes = frame(0).encode()[..cut].to_vec();
        for i in 1..=20 {
            bytes.extend(frame(i).encode());
        }
        let (d, n) = decode(BotaDecoder::new(), &bytes);
        // At most the frame after the cut is lost while the decoder re-syncs.
        assert!(n >= 19, "cut at {cut}: {n} frames, {}", d.counters());
    }
    let counts = |i: i16| RobotiqFrame {
        counts: [i, -i, 2 * i, 0, 1, -1],
    };
    for cut in 1..robotiq::FRAME_LEN {
        let mut bytes = counts(0).encode()[..cut].to_vec();
        for i in 1..=20 {
            bytes.extend(counts(i).encode());
        }
        let (d, n) = decode(RobotiqDecoder::new(), &bytes);
        assert!(n >= 19, "cut at {cut}: {n} frames, {}", d.counters());
    }
}

#[test]
fn a_valid_crc_over_a_nan_payload_is_counted_not_handed_on() {
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, f32::from_bits(0x7fc0_0001)] {
        for c in 0..6 {
            let mut f = BotaFrame {
                status: 0,
                force: [0.1, 0.2, 0.3],
                moment: [0.01, 0.02, 0.03],
                timestamp_us: 5,
                temperature: 25.0,
            };
            if c < 3 {
                f.force[c] = bad;
            } else {
                f.moment[c - 3] = bad;
            }
            let mut bytes = f.encode().to_vec();
            let good = BotaFrame {
                force: [0.1, 0.2, 0.3],
                moment: [0.01, 0.02, 0.03],
                ..f
            };
            bytes.extend(good.encode());
            let (d, n) = decode(BotaDecoder::new(), &bytes);
            assert_eq!(n, 1, "component {c} = {bad}: the good frame after it must come out");
            assert_eq!(d.counters().non_finite, 1, "{}", d.counters());
            assert_eq!(d.counters().bytes_skipped, 0, "a NaN frame is a frame, not junk");
        }
    }
    // A NaN temperature is not a wrench: the frame comes out, the temperature is dropped.
    let f = BotaFrame {
        status: 0,
        force: [0.1, 0.2, 0.3],
        moment: [0.01, 0.02, 0.03],
        timestamp_us: 5,
        temperature: f32::NAN,
    };
    let mut got = Vec::new();
    BotaDecoder::new().push_slice(&f.encode(), |s| got.push(s));
    assert_eq!(got.len(), 1);
    assert!(got[0].temperature.is_none_or(f32::is_finite));
}

/// Runs the daemon on `source` with a recorder on `record`.
fn run_recorded(rod: &Rod, source: ListSource, config: DaemonConfig, record: &std::path::Path) -> Summary {
    let recorder = Recorder::create(record, &rod.to_toml_string(), config.budget_ns, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    Daemon::new(config)
        .with_sinks(sinks)
        .run(rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap()
}

/// A source that plays a fixed list of base wrenches, one every 2 ms, then nothing.
struct ListSource {
    wrenches: Vec<[f64; 6]>,
    next: usize,
}

impl Source for ListSource {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, _log: &Log) -> usize {
        let Some(a) = self.wrenches.get(self.next) else {
            std::thread::sleep(timeout.min(Duration::from_millis(20)));
            return 0;
        };
        std::thread::sleep(Duration::from_millis(2));
        self.next += 1;
        out.push(WrenchSample {
            sensor_time_us: Some(self.next as u32),
            sequence: self.next as u64,
            ..WrenchSample::at(Instant::now(), BaseWrench::from_array(*a))
        });
        1
    }
    fn counters(&self) -> SourceCounters {
        SourceCounters::default()
    }
    fn sample_period(&self) -> f64 {
        0.002
    }
    fn describe(&self) -> String {
        "list".into()
    }
}

#[test]
fn the_daemon_publishes_no_nan_and_counts_what_it_rejected() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let mut wrenches = Vec::new();
    for v in BAD.into_iter().chain(ODD) {
        for c in [1, 5] {
            let mut a = [0.0, 0.5, 0.0, 0.0, 0.0, 0.2];
            a[c] = v;
            wrenches.push(a);
            wrenches.push([0.0, 0.5, 0.0, 0.0, 0.0, 0.2]); // a good one after each
        }
    }
    wrenches.push([1e300; 6]);
    wrenches.push([f64::MAX; 6]);
    let non_finite_inputs = wrenches.iter().filter(|a| a.iter().any(|v| !v.is_finite())).count() as u64;
    let dir = std::env::temp_dir().join(format!("rodshape-hard-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("bad.jsonl");
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(800)),
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 1e9)
    };
    let source = ListSource {
        wrenches: wrenches.clone(),
        next: 0,
    };
    let s = run_recorded(&rod, source, config, &record);
    eprintln!("{s}");
    assert_eq!(s.decoded, wrenches.len() as u64, "{s}");
    // Every non-finite sample is rejected, every other one estimated.
    assert_eq!(s.rejected_wrench, non_finite_inputs, "{s}");
    assert!(rodshape::daemon::accounting_holds(&s), "{s}");
    // Every published shape is finite and parses as JSON.
    let text = std::fs::read_to_string(&record).unwrap();
    let mut shapes = 0;
    for line in text.lines().filter(|l| l.starts_with("{\"type\":\"shape\"")) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line}"));
        for p in v["positions"].as_array().unwrap() {
            for x in p.as_array().unwrap() {
                assert!(x.as_f64().is_some_and(f64::is_finite), "{line}");
            }
        }
        shapes += 1;
    }
    assert_eq!(shapes as u64, s.estimated);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Regression: raw wrench lines printed NaN/inf with `{:?}`, which is not JSON, so
/// `rodshape replay` could not read a recording that saw a rejected sample (fixed on
/// main by 7150587: a non-finite component is written `null`).
#[test]
fn the_recording_of_a_nan_sample_is_valid_json() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let dir = std::env::temp_dir().join(format!("rodshape-hard-rec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("nan.jsonl");
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(300)),
        ..DaemonConfig::pinned(Scheme::Rk4, 8, 1e9)
    };
    let source = ListSource {
        wrenches: vec![[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; 6]],
        next: 0,
    };
    run_recorded(&rod, source, config, &record);
    let text = std::fs::read_to_string(&record).unwrap();
    for line in text.lines() {
        serde_json::from_str::<serde_json::Value>(line).unwrap_or_else(|e| panic!("{e}: {line}"));
    }
    // And `rodshape replay` reads it back, the NaN sample counted as rejected.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["replay", "--quiet"])
        .arg(&record)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let _ = std::fs::remove_dir_all(&dir);
}
