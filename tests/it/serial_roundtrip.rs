//! firmware-sim's firmware on a real pseudo-terminal -> the serial reader, for
//! both protocols at 800 Hz: every sample the sensor produced is accounted for
//! (handed on + skipped + counted lost = generated), across faults, bursts, the
//! timestamp wrap, and a reader that closes and reconnects. No timing thresholds:
//! the counts must add up however slow the machine is.

use std::path::Path;
use std::time::{Duration, Instant};

use rodshape::scene::pty::PtySimulator;
use rodshape::scene::{Firmware, Scene};
use std::io::Read;

use rodshape::sensor::robotiq::RobotiqDecoder;
use rodshape::sensor::serial::ReaderCounters;
use rodshape::sensor::{FrameDecoder, Protocol, ReaderConfig, ReaderError, SerialReader};

const PERIOD_US: u32 = 1250; // sinc 64: 800 Hz

fn scene(text: &str) -> Scene {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    Scene::from_toml_str(&format!("rod = \"../example-rod.toml\"\nseed = 3\n{text}"), &dir).unwrap()
}

fn start(text: &str) -> PtySimulator {
    PtySimulator::start(Firmware::new(scene(text)).unwrap()).unwrap()
}

/// Opens a port this test closed a moment ago. A process another test forks in that
/// moment holds a copy of every descriptor until its exec closes them (O_CLOEXEC), and with
/// it the port's exclusive lock: the open is retried while the error says so (a liveness
/// bound of 10 s, not a speed).
fn retrying_exclusive_lock<T, E: std::fmt::Display>(open: impl Fn() -> Result<T, E>) -> T {
    let give_up = Instant::now() + Duration::from_secs(10);
    loop {
        match open() {
            Ok(port) => return port,
            Err(e) if e.to_string().contains("exclusive lock") && Instant::now() < give_up => {
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("{e}"),
        }
    }
}

/// Reads for `seconds` of wall time; checks every sample; returns the reader's final counts.
fn read_for(sim: &PtySimulator, protocol: Protocol, seconds: f64) -> (u64, ReaderCounters) {
    let mut config = ReaderConfig::new(sim.slave_path(), protocol);
    // A safety net, not a threshold: a loaded machine may starve the reading thread for seconds.
    config.watchdog = Duration::from_secs(60);
    let mut reader = retrying_exclusive_lock(|| SerialReader::open(config.clone()));
    let start = Instant::now();
    let mut received = 0u64;
    let mut last_sequence = None;
    let mut batch = Vec::with_capacity(256);
    while start.elapsed().as_secs_f64() < seconds {
        batch.clear();
        reader.poll(Duration::from_millis(20), &mut batch).unwrap();
        for s in &batch {
            s.wrench.validate().unwrap();
            // Every frame, in order: none skipped to hand on a newer one.
            assert!(
                last_sequence.is_none_or(|l| s.sequence == l + 1),
                "sequence must count up by one"
            );
            assert!(s.host_time <= s.read_time);
            last_sequence = Some(s.sequence);
            received += 1;
        }
    }
    let counters = reader.close().unwrap();
    assert_eq!(counters.handed_on, received);
    assert_eq!(
        counters.faults.frames,
        counters.handed_on + counters.skipped,
        "{counters:?}"
    );
    (received, counters)
}

/// Bota: generated = handed on + skipped + rejected + lost by timestamps + the
/// samples before the first and after the last valid frame (known only to the sensor).
fn assert_bota_accounted(sim: &PtySimulator, c: &ReaderCounters) {
    let s = sim.stats().firmware.last_stream;
    assert!(!sim.stats().streaming, "the reader's close stopped the stream");
    let gap = |a: u32, b: u32| u64::from(b.wrapping_sub(a)) / u64::from(PERIOD_US);
    let head = gap(s.first_timestamp_us.unwrap(), c.first_sensor_time_us.unwrap());
    let tail = gap(c.last_sensor_time_us.unwrap(), s.last_timestamp_us.unwrap());
    let f = &c.faults;
    assert_eq!(
        c.handed_on + c.skipped + f.non_finite + f.lost_samples + head + tail,
        s.frames_generated,
        "reader {c:?}\nsensor {s:?}"
    );
    assert_eq!(f.timestamp_irregular, 0, "{f}");
}

/// Robotiq stops by silence: a simulator starved of CPU can still send frames
/// after the reader left. They wait in the pty; once the simulator has stopped and
/// written everything, read them out and count them (no timing involved: the bytes
/// are already there when the read starts).
fn robotiq_leftover_frames(sim: &PtySimulator) -> u64 {
    let give_up = Instant::now() + Duration::from_secs(60); // a safety net, not a threshold
    while sim.stats().streaming || sim.stats().pending_bytes > 0 {
        assert!(
            Instant::now() < give_up,
            "the simulator never stopped: {:?}",
            sim.stats()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut port = retrying_exclusive_lock(|| {
        serialport::new(sim.slave_path(), 19_200)
            .timeout(Duration::from_millis(200))
            .open()
    });
    let mut decoder = RobotiqDecoder::new();
    let mut frames = 0;
    let mut buf = [0u8; 4096];
    while let Ok(n) = port.read(&mut buf) {
        if n == 0 {
            break;
        }
        decoder.push_slice(&buf[..n], |_| frames += 1);
    }
    frames
}

#[test]
fn bota_at_800_hz_with_faults_every_sample_accounted_for() {
    let sim = start(
        "[sensor]\nprotocol = \"bota\"\nsinc = 64\n\
         [load]\nkind = \"sine\"\nmean_force = [0, 0.5, 0]\namplitude_force = [0, 0, 0.3]\nfrequency_hz = 1\n\
         [effects.dropped_frames]\nprobability = 0.01\n\
         [effects.bit_flips]\nprobability = 0.01\n\
         [effects.garbage]\nprobability = 0.01\nmax_len = 60\n\
         [effects.burst]\nperiod_ms = 16\n\
         [effects.timestamp_wrap]\nstart_us = 4294000000\n\
         [effects.noise]\nforce = [0.01, 0.01, 0.01]\n",
    );
    let (received, c) = read_for(&sim, Protocol::Bota, 3.0);
    assert_bota_accounted(&sim, &c);
    let s = sim.stats().firmware.last_stream;
    assert!(
        received > 0 && s.dropped > 0 && s.corrupted > 0 && s.garbage_bytes > 0,
        "{s:?}"
    );
    assert!(c.faults.crc_errors > 0 && c.faults.lost_samples >= s.dropped, "{c:?}");
    // Bursts of 16 ms hold about 13 frames: the reader counts the bursts and hands on every frame.
    assert!(c.bursts > 0, "{c:?}");
    assert!(c.burst_hint().unwrap().contains("latency_timer"));
}

#[test]
fn clean_bota_stream_has_clean_counters() {
    // The acknowledgements around the stream must not count as skipped bytes or sync losses.
    let sim = start("[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\nforce = [0, 0.2, 0]\n");
    for _ in 0..2 {
        let (_, c) = read_for(&sim, Protocol::Bota, 0.5);
        assert_bota_accounted(&sim, &c);
        // The only loss a clean line can have: frames a starved reader left unread,
        // which the sensor dropped whole (counted by both sides); acknowledgements
        // are never counted as faults.
        let s = sim.stats().firmware.last_stream;
        let f = &c.faults;
        // (Dropped before the first or after the last frame read, they are not gaps.)
        assert!(f.lost_samples <= s.undelivered, "{f} {s:?}");
        assert_eq!(
            (f.crc_errors, f.bytes_skipped, f.sync_losses, f.timestamp_irregular),
            (0, 0, 0, 0),
            "{f}"
        );
    }
}

#[test]
fn robotiq_at_800_hz_every_frame_accounted_for() {
    let sim = start(
        "[sensor]\nprotocol = \"robotiq\"\nrate_hz = 800\n\
         [load]\nkind = \"ramp\"\nto_force = [0, 0.8, 0]\nduration_s = 2\n",
    );
    let (received, c) = read_for(&sim, Protocol::Robotiq, 3.0);
    assert!(received > 0);
    // No timestamps: without faults on the line, every frame must arrive.
    let leftover = robotiq_leftover_frames(&sim);
    let s = sim.stats().firmware.last_stream;
    assert_eq!(
        c.handed_on + c.skipped + leftover,
        s.frames_generated,
        "reader {c:?}\nsensor {s:?}"
    );
    assert!(c.faults.is_clean(), "{}", c.faults);
    assert_eq!(sim.stats().bytes_discarded, 0);
}

#[test]
fn reader_reconnects_and_each_session_adds_up() {
    for protocol in ["bota", "robotiq"] {
        let sim = start(&format!(
            "[sensor]\nprotocol = \"{protocol}\"\nrate_hz = 800\n\
             [load]\nkind = \"constant\"\nforce = [0, 0.3, 0]\n"
        ));
        let protocol: Protocol = protocol.parse().unwrap();
        for session in 0..3 {
            let (received, c) = read_for(&sim, protocol, 0.7);
            assert!(received > 0, "session {session}");
            match protocol {
                Protocol::Bota => assert_bota_accounted(&sim, &c),
                Protocol::Robotiq => {
                    let leftover = robotiq_leftover_frames(&sim);
                    let s = sim.stats().firmware.last_stream;
                    assert_eq!(
                        c.handed_on + c.skipped + leftover + s.undelivered,
                        s.frames_generated,
                        "{c:?} {s:?}"
                    );
                }
                Protocol::Ati => unreachable!("only serial protocols are looped"),
            }
            assert_eq!(
                sim.stats().firmware.streams,
                session + if protocol == Protocol::Bota { 2 } else { 1 }
            );
        }
    }
}

#[test]
fn a_second_reader_is_refused_while_the_first_has_the_port() {
    let sim = start("[load]\nkind = \"constant\"\n");
    let first = SerialReader::open(ReaderConfig::new(sim.slave_path(), Protocol::Bota)).unwrap();
    let e = SerialReader::open(ReaderConfig::new(sim.slave_path(), Protocol::Bota)).unwrap_err();
    assert!(matches!(e, ReaderError::Open { .. }), "{e}");
    assert!(e.to_string().contains(sim.slave_path()), "{e}");
    first.close().unwrap();
}

#[test]
fn wrong_protocol_errors_name_the_port_and_what_was_received() {
    // A Robotiq reader on a Bota sensor that streams: the 0xFF stop never brings silence.
    let sim = start("[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\n");
    let e = SerialReader::open(ReaderConfig::new(sim.slave_path(), Protocol::Robotiq)).unwrap_err();
    let text = e.to_string();
    // (Or, if the simulator was starved long enough to look silent, no reply to the start request.)
    assert!(
        matches!(e, ReaderError::NoStop { .. } | ReaderError::NoAck { .. }),
        "{text}"
    );
    assert!(
        text.contains(sim.slave_path()) && text.contains("19200") && text.contains("aa"),
        "{text}"
    );
    // A Bota reader on a silent Robotiq sensor: no acknowledgement, nothing received.
    let sim = start("[sensor]\nprotocol = \"robotiq\"\n[load]\nkind = \"constant\"\n");
    let mut config = ReaderConfig::new(sim.slave_path(), Protocol::Bota);
    config.ack_timeout = Duration::from_millis(300);
    let e = SerialReader::open(config).unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, ReaderError::NoAck { .. }), "{text}");
    assert!(
        text.contains("\"C\"") && text.contains("230400") && text.contains("nothing"),
        "{text}"
    );
}

#[test]
fn the_serial_reader_refuses_ati_before_opening_a_port() {
    use rodshape::sensor::{ReaderConfig, SerialReader};
    let e = SerialReader::open(ReaderConfig::new("/dev/null", Protocol::Ati))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not a serial protocol") && e.contains("ati:IP"), "{e}");
}
