//! ATI Net F/T over real loopback sockets: the simulated device (UDP + HTTP) and
//! the reader, at 7 kHz, real-time and buffered. Every record the device numbered is
//! received or counted lost (from the simulator's own counts); the estimator on the
//! reader's mounted wrenches reproduces the simulator's true tip; a reboot is a
//! silence the reader re-requests through; garbled datagrams are counted and skipped.

use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use glam::DVec3;
use rodshape::scene::ati::AtiDevice;
use rodshape::scene::udp::{UdpSimulator, UdpStats};
use rodshape::scene::{Scene, TruthSink};
use rodshape::sensor::ati::{AtiStatus, CountsPerUnit, RdtMode, RdtRecord, Request};
use rodshape::sensor::netft::{NetFtConfig, NetFtCounters, NetFtError, NetFtReader, NetFtSample};
use rodshape::{Estimator, Scheme};

fn scene(extra_sensor: &str, effects: &str) -> Scene {
    let text = format!(
        "rod = \"../example-rod.toml\"\nseed = 5\n[sensor]\nprotocol = \"ati\"\n{extra_sensor}\n\
         [load]\nkind = \"sine\"\nmean_force = [0.0, 0.5, 0.0]\namplitude_force = [0.0, 0.0, 0.4]\n\
         frequency_hz = 2.0\n{effects}"
    );
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    Scene::from_toml_str(&text, &dir).unwrap()
}

type Tips = Arc<Mutex<HashMap<u32, DVec3>>>;

/// Starts the device on loopback, recording the true tip of every record by rdt_sequence.
/// The simulated devices play 7 kHz on loopback in real time: one at a time, so two of
/// these tests side by side do not starve each other's device (as one binary, the tests of
/// this file would otherwise share the machine with each other and whatever runs beside).
pub(crate) fn one_device_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static DEVICE: Mutex<()> = Mutex::new(());
    DEVICE.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn start(scene: Scene) -> (UdpSimulator, Tips) {
    let tips: Tips = Arc::default();
    let mut dev = AtiDevice::new(scene).unwrap();
    let sink = Arc::clone(&tips);
    dev.set_truth_sink(TruthSink(Box::new(move |t| {
        sink.lock().unwrap().insert(t.timestamp_us, t.shape.tip());
    })));
    let loopback: SocketAddr = "127.0.0.1:0".parse().unwrap();
    (UdpSimulator::start(dev, loopback, Some(loopback)).unwrap(), tips)
}

fn config(sim: &UdpSimulator, mode: RdtMode) -> NetFtConfig {
    let mut c = NetFtConfig::new(sim.udp_addr());
    c.http_port = sim.http_addr().unwrap().port();
    c.mode = mode;
    c
}

/// Polls for `seconds`, then stops the stream and drains until 200 ms of silence.
fn read_for(reader: &mut NetFtReader, seconds: f64, errors: &mut Vec<NetFtError>) -> Vec<NetFtSample> {
    let mut all = Vec::with_capacity(80_000);
    let mut buf = Vec::with_capacity(4096);
    let start = Instant::now();
    let mut stopped_at = None;
    loop {
        buf.clear();
        match reader.poll_records(Duration::from_millis(20), &mut buf) {
            Ok(0) => {
                if stopped_at.is_some_and(|t: Instant| t.elapsed() > Duration::from_millis(200)) {
                    break;
                }
            }
            Ok(_) => all.extend_from_slice(&buf),
            Err(e) => errors.push(e),
        }
        if stopped_at.is_none() && start.elapsed().as_secs_f64() >= seconds {
            reader.stop().unwrap();
            stopped_at = Some(Instant::now());
        }
        if stopped_at.is_some_and(|t| !buf.is_empty() && t.elapsed() > Duration::from_secs(2)) {
            panic!("the device did not stop");
        }
    }
    all
}

/// Every record numbered is received, shed, lost in a gap, or before the first / after
/// the last received (head and tail); returns (head, tail).
fn assert_accounted(c: &NetFtCounters, s: &UdpStats) -> (u64, u64) {
    let d = s.device;
    let head = u64::from(
        c.first_rdt_sequence
            .unwrap()
            .wrapping_sub(d.first_rdt_sequence.unwrap()),
    );
    let tail = u64::from(d.last_rdt_sequence.unwrap().wrapping_sub(c.last_rdt_sequence.unwrap()));
    let lost = c.codec.faults.lost_samples;
    assert_eq!(
        c.samples + c.shed + lost + head + tail,
        d.records_generated,
        "received {} + shed {} + lost {lost} + head {head} + tail {tail} vs generated {}: {}",
        c.samples,
        c.shed,
        d.records_generated,
        c.codec
    );
    assert!(
        lost + head + tail >= d.dropped,
        "{lost} + {head} + {tail} < {} dropped",
        d.dropped
    );
    assert!(c.samples <= s.records_delivered());
    (head, tail)
}

#[test]
fn seven_khz_real_time_and_buffered_every_record_accounted_and_the_tip_reproduced() {
    let _device = one_device_at_a_time();
    for mode in [RdtMode::RealTime, RdtMode::Buffered] {
        let (sim, tips) = start(scene(
            "rate_hz = 7000\nrdt_buffer = 10\ncounts_per_force = 2000000\ncounts_per_torque = 5000000",
            "[effects.dropped_frames]\nprobability = 0.002\n",
        ));
        let mut reader = NetFtReader::open(config(&sim, mode)).unwrap();
        assert_eq!(
            reader.sample_period(),
            1.0 / 7000.0,
            "comrdtrate read from /netftapi2.xml"
        );
        assert_eq!(
            reader.counts_per_unit().counts_per_torque(),
            5e6,
            "cfgcpt read from /netftapi2.xml"
        );
        let mut errors = Vec::new();
        let samples = read_for(&mut reader, 1.5, &mut errors);
        let c = reader.close().unwrap();
        let s = sim.stop().unwrap();
        assert!(errors.is_empty(), "{errors:?}");
        let (head, tail) = assert_accounted(&c, &s);
        let d = s.device;
        println!(
            "{mode:?}: generated {} ({} dropped by the device), received {} in {} datagrams, lost {} \
             (head {head}, tail {tail}), receive buffer {} bytes",
            d.records_generated, d.dropped, c.samples, c.codec.datagrams, c.codec.faults.lost_samples, c.receive_buffer
        );
        assert!(d.records_generated > 9000, "{d:?}");
        assert_eq!(s.http_requests, 1);
        assert_eq!((d.starts, d.stops), (1, 1), "one start request, one stop request");
        // Every record of every datagram decoded and handed on.
        let k = &c.codec;
        assert_eq!(k.faults.bytes_received, k.records_decoded * 36);
        assert_eq!(k.faults.frames, k.records_decoded);
        assert_eq!((k.bad_length, k.out_of_sequence, k.device_skipped), (0, 0, 0));
        match mode {
            RdtMode::RealTime => assert_eq!(k.datagrams, k.records_decoded),
            RdtMode::Buffered => assert!(
                k.records_decoded > 8 * k.datagrams,
                "{} records in {} datagrams",
                k.records_decoded,
                k.datagrams
            ),
        }
        // Received in order, one host time per datagram, sequences strictly rising.
        for w in samples.windows(2) {
            assert!(w[1].record.rdt_sequence > w[0].record.rdt_sequence);
            assert!(w[1].sample.host_time >= w[0].sample.host_time);
            assert_eq!(w[1].sample.sequence, w[0].sample.sequence + 1);
        }
        // The estimator on the mounted wrenches reproduces the true tip (same scheme and
        // segments as the simulator's solve; counts quantise at 0.5 µN and 0.2 µN·m).
        let scene = scene("rate_hz = 7000", "");
        let mut est = Estimator::new(&scene.rod, scene.scheme, scene.segments).unwrap();
        assert_eq!(scene.scheme, Scheme::Rk4);
        let mut shape = est.new_shape();
        let tips = tips.lock().unwrap();
        let mut worst: f64 = 0.0;
        for s in &samples {
            assert!(s.sample.status.is_ok());
            est.estimate(&s.sample.wrench, &mut shape).unwrap();
            let truth = tips[&s.record.rdt_sequence];
            worst = worst.max((shape.tip() - truth).length() / scene.rod.length);
        }
        println!("{mode:?}: worst tip error {worst:.2e} L over {} samples", samples.len());
        assert!(worst < 1e-5, "{worst:e}");
    }
}

#[test]
fn a_device_that_reboots_is_asked_again_and_followed() {
    let _device = one_device_at_a_time();
    let (sim, _) = start(scene("rate_hz = 1000", "[effects.reboot]\nat_s = 0.6\ndown_s = 0.6\n"));
    let mut c = config(&sim, RdtMode::RealTime);
    c.silence = Duration::from_millis(100);
    c.answer_timeout = Duration::from_millis(400);
    let port = sim.udp_addr().port().to_string();
    let mut reader = NetFtReader::open(c).unwrap();
    let mut errors = Vec::new();
    let samples = read_for(&mut reader, 2.2, &mut errors);
    let c = reader.close().unwrap();
    let s = sim.stop().unwrap();
    assert_eq!(s.device.reboots, 1);
    assert!(s.device.starts >= 2, "{:?}", s.device);
    assert!(
        c.start_requests >= 2 + 3,
        "re-requested every 100 ms while down: {}",
        c.start_requests
    );
    // The silence was reported, naming where and what to check, and the reader went on.
    assert!(!errors.is_empty() && c.silences as usize == errors.len(), "{errors:?}");
    let text = errors[0].to_string();
    assert!(text.contains(&port) && text.contains("RDT"), "{text}");
    // The new stream (from rdt_sequence 0 again) is followed at once, nothing skipped.
    let restart = samples
        .windows(2)
        .position(|w| w[1].record.rdt_sequence < w[0].record.rdt_sequence);
    let restart = restart.expect("a restarted sequence") + 1;
    assert_eq!(samples[restart].record.rdt_sequence, 0);
    assert_eq!((c.codec.restarts, c.codec.out_of_sequence), (1, 0));
    let gap = samples[restart].sample.host_time - samples[restart - 1].sample.host_time;
    assert!(gap >= Duration::from_millis(550), "{gap:?}");
    // Both streams accounted: on loopback without the drop effect nothing is lost.
    let before = samples[restart - 1].record.rdt_sequence as u64 + 1;
    let after = samples.len() as u64 - before;
    assert_eq!(restart as u64, before, "the first stream from 0, none lost");
    assert_eq!(samples.len() as u64, c.samples);
    assert!(s.device.records_generated >= c.samples);
    println!(
        "reboot: {} records before, {} after, {} start requests, {} silences reported, gap {gap:?}",
        before, after, c.start_requests, c.silences
    );
}

/// A fake device on a plain socket, scripted byte by byte.
#[test]
fn garbled_datagrams_are_counted_and_skipped_and_drop_sends_the_stop() {
    let _device = one_device_at_a_time();
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut config = NetFtConfig::new(device.local_addr().unwrap());
    config.counts = Some(CountsPerUnit::new(1e6, 1e6).unwrap());
    config.rate_hz = Some(1000.0);
    let addr = device.local_addr().unwrap();
    let script = std::thread::spawn(move || {
        let mut b = [0u8; 64];
        let (n, host) = device.recv_from(&mut b).unwrap();
        assert_eq!(&b[..n], [0x12, 0x34, 0x00, 0x02, 0, 0, 0, 0], "the start request");
        let rec = |seq: u32| {
            RdtRecord {
                rdt_sequence: seq,
                ft_sequence: seq,
                status: AtiStatus(0),
                counts: [(seq as i32).wrapping_mul(1000), 0, 0, 0, 0, (seq as i32).wrapping_neg()],
            }
            .encode()
        };
        let mut garbage_record = rec(0xDEAD_BEEF);
        garbage_record[20] = 0x7F;
        let mut buffered = Vec::new();
        for seq in 4..=6 {
            buffered.extend(rec(seq));
        }
        let mut datagrams: Vec<Vec<u8>> = vec![
            rec(1).to_vec(),
            rec(2)[..35].to_vec(),
            [rec(2).as_slice(), &[0]].concat(),
            Request::start(RdtMode::RealTime).encode().to_vec(),
            rec(2).to_vec(),
            garbage_record.to_vec(),
            rec(3).to_vec(),
            buffered,
            vec![0xAA; 73],
            Vec::new(),
        ];
        datagrams.push(rec(7).to_vec());
        for d in &datagrams {
            device.send_to(d, host).unwrap();
        }
        // A stranger's datagram never reaches the connected reader.
        UdpSocket::bind("127.0.0.1:0").unwrap().send_to(&rec(8), host).unwrap();
        let (n, _) = device.recv_from(&mut b).unwrap();
        assert_eq!(&b[..n], [0x12, 0x34, 0x00, 0x00, 0, 0, 0, 0], "the stop request");
    });
    let mut reader = NetFtReader::open(config).unwrap();
    let mut out = Vec::with_capacity(64);
    let t = Instant::now();
    while out.len() < 7 && t.elapsed() < Duration::from_secs(5) {
        reader.poll_records(Duration::from_millis(50), &mut out).unwrap();
    }
    // Nothing more comes (the stranger's record 8 is filtered by the connected socket).
    reader.poll_records(Duration::from_millis(100), &mut out).unwrap();
    let seqs: Vec<u32> = out.iter().map(|s| s.record.rdt_sequence).collect();
    assert_eq!(seqs, [1, 2, 3, 4, 5, 6, 7]);
    assert_eq!(out[6].sample.wrench.force.x, 7e-3);
    assert_eq!(out[6].sample.wrench.moment.z, -7e-6);
    let c = reader.counters().codec;
    assert_eq!(c.bad_length, 5, "35, 37, 8, 73 and 0 bytes: {c}");
    assert_eq!(c.faults.bytes_skipped, 35 + 37 + 8 + 73);
    assert_eq!(c.out_of_sequence, 1, "{c}");
    assert_eq!((c.faults.lost_samples, c.datagrams, c.faults.frames), (0, 11, 7));
    assert!(!addr.ip().is_unspecified());
    drop(reader);
    script.join().unwrap();
}

#[test]
fn the_simulator_s_garbage_is_what_the_reader_rejects() {
    let _device = one_device_at_a_time();
    let (sim, _) = start(scene(
        "rate_hz = 2000",
        "[effects.garbage]\nprobability = 0.05\nmax_len = 80\n",
    ));
    let mut reader = NetFtReader::open(config(&sim, RdtMode::RealTime)).unwrap();
    let mut errors = Vec::new();
    let samples = read_for(&mut reader, 1.0, &mut errors);
    let c = reader.close().unwrap();
    let s = sim.stop().unwrap();
    assert!(errors.is_empty(), "{errors:?}");
    assert_accounted(&c, &s);
    let k = c.codec;
    println!(
        "garbage: {} sent, {} bad length, {} out of sequence",
        s.device.garbage_datagrams, k.bad_length, k.out_of_sequence
    );
    assert!(s.device.garbage_datagrams > 40);
    // Each garbage datagram is a bad length or an out-of-sequence record (72-byte garbage:
    // two records, each out of sequence), unless the kernel dropped it (then records are lost too).
    if k.faults.lost_samples == 0 {
        assert!(k.bad_length + k.out_of_sequence >= s.device.garbage_datagrams);
        assert!(k.bad_length <= s.device.garbage_datagrams);
    }
    assert_eq!(samples.len() as u64, c.samples);
    assert!(samples.iter().all(|s| s.sample.wrench.validate().is_ok()));
}

#[test]
fn every_effect_at_7khz_across_the_sequence_wrap() {
    let _device = one_device_at_a_time();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/ati-faults.toml");
    let (sim, _) = start(Scene::from_file(&path).unwrap());
    let mut reader = NetFtReader::open(config(&sim, RdtMode::Buffered)).unwrap();
    let mut errors = Vec::new();
    // 2 s: the sequences wrap at 2^32 after about 1 s; the reboot (at 3 s) is not reached.
    let samples = read_for(&mut reader, 2.0, &mut errors);
    let c = reader.close().unwrap();
    let s = sim.stop().unwrap();
    assert!(errors.is_empty(), "{errors:?}");
    assert_accounted(&c, &s);
    let d = s.device;
    let wrapped = samples
        .windows(2)
        .any(|w| w[1].record.rdt_sequence < w[0].record.rdt_sequence);
    assert!(wrapped, "the sequence wrapped");
    assert_eq!(c.codec.restarts, 0, "a wrap is not a restart");
    let flagged = samples.iter().filter(|s| !s.sample.status.is_ok()).count() as u64;
    assert_eq!(flagged, c.codec.faults.status_flagged);
    assert!(
        d.saturated > 0 && flagged > 0 && d.saturated < d.records_generated / 2,
        "{d:?}"
    );
    assert!(d.dropped > 50 && d.garbage_datagrams > 0, "{d:?}");
    println!(
        "faults: generated {}, received {}, lost {} ({} dropped by the device), {} saturated, \
         {} garbage datagrams -> {} bad length + {} out of sequence",
        d.records_generated,
        c.samples,
        c.codec.faults.lost_samples,
        d.dropped,
        d.saturated,
        d.garbage_datagrams,
        c.codec.bad_length,
        c.codec.out_of_sequence
    );
}

#[test]
fn records_beyond_the_vector_s_capacity_are_shed_and_counted() {
    let _device = one_device_at_a_time();
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut config = NetFtConfig::new(device.local_addr().unwrap());
    config.counts = Some(CountsPerUnit::new(1e6, 1e6).unwrap());
    config.rate_hz = Some(7000.0);
    config.mode = RdtMode::Buffered;
    let script = std::thread::spawn(move || {
        let mut b = [0u8; 16];
        let (n, host) = device.recv_from(&mut b).unwrap();
        assert_eq!(
            &b[..n],
            [0x12, 0x34, 0x00, 0x03, 0, 0, 0, 0],
            "the buffered start request"
        );
        let datagram: Vec<u8> = (0..10)
            .flat_map(|seq| {
                RdtRecord {
                    rdt_sequence: seq,
                    ft_sequence: seq,
                    status: AtiStatus(0),
                    counts: [0; 6],
                }
                .encode()
            })
            .collect();
        device.send_to(&datagram, host).unwrap();
    });
    let mut reader = NetFtReader::open(config).unwrap();
    script.join().unwrap();
    let mut out = Vec::with_capacity(4);
    assert_eq!(reader.poll(Duration::from_secs(1), &mut out).unwrap(), 4);
    assert_eq!(out.len(), 4);
    assert_eq!(out.capacity(), 4, "never grown");
    // Full: returns at once, nothing read.
    assert_eq!(reader.poll(Duration::from_secs(1), &mut out).unwrap(), 0);
    let c = reader.close().unwrap();
    assert_eq!((c.samples, c.shed, c.codec.faults.frames), (4, 6, 10));
    assert_eq!(c.not_estimated(), 6);
}

/// The daemon on the ATI path (`AtiSource` over the real reader, the simulator on
/// loopback UDP): every record decoded is estimated and recorded, in real-time and
/// buffered mode; then the CLI's `--sensor ati:`. (The tip against the truth, on the
/// same reader: `seven_khz_real_time_and_buffered_...` above.)
#[test]
fn the_daemon_estimates_and_records_every_ati_record() {
    let _device = one_device_at_a_time();
    use rodshape::daemon::source::AtiSource;
    use rodshape::daemon::{Daemon, DaemonConfig, Sink, accounting_holds};
    use rodshape::output::Clock;
    use rodshape::recording::Recorder;
    use std::sync::atomic::AtomicBool;

    for mode in [RdtMode::RealTime, RdtMode::Buffered] {
        let scene = scene("rate_hz = 7000.0\nrdt_buffer = 10", "");
        let rod = scene.rod.clone();
        let (sim, _) = start(scene);
        let record = std::env::temp_dir().join(format!("rodshape-ati-daemon-{}-{mode:?}.jsonl", std::process::id()));
        let recorder = Recorder::create(&record, &rod.to_toml_string(), 5e6, Clock::new()).unwrap();
        let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
        let source = AtiSource::open(config(&sim, mode)).unwrap();
        let config = DaemonConfig {
            // 3 s: over 5000 records even when a loaded machine plays the device at half speed.
            duration: Some(Duration::from_secs_f64(3.0)),
            // 5 ms: the machine keeps up at 7 kHz, so nothing is shed, even the backlog of a
            // cold start (its slow first estimates are the daemon's warm-up, not judged as
            // overload: once they shed the first ~80 samples here; tests/it/daemon_cold_start.rs).
            ..DaemonConfig::pinned(Scheme::Rk4, 16, 5e6)
        };
        let s = Daemon::new(config)
            .with_sinks(sinks)
            .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        eprintln!("{mode:?}: {s}");
        assert!(accounting_holds(&s), "{s}");
        assert_eq!(s.shed, 0, "{s}");
        assert!(s.decoded > 5000, "{s}");
        assert_eq!(s.sink("recorder").unwrap().raw, s.decoded, "{s}");
        // Every record the device sent is decoded or counted lost (the device drops none
        // here); the ones still on the way at the stop are the difference.
        let stats = sim.stop().unwrap();
        let lost = s.source.faults.lost_samples;
        assert!(s.decoded + lost <= stats.records_delivered(), "{s}\n{stats:?}");
        let rec = rodshape::recording::read(&record).unwrap();
        assert_eq!(rec.wrenches.len() as u64, s.decoded);
        assert!(rec.wrenches.windows(2).all(|w| w[1].seq == w[0].seq + 1));
        // Host times increase, buffered records spread a period apart within a datagram.
        assert!(rec.wrenches.windows(2).all(|w| w[1].host_time >= w[0].host_time));
        let _ = std::fs::remove_file(&record);
    }
    // The CLI.
    let (sim, _) = start(scene("rate_hz = 7000.0", ""));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--format",
            "jsonl",
            "--duration",
            "1.5",
            "--budget-us",
            "5000",
            "--sensor",
        ])
        .arg(format!(
            "ati:{},http={}",
            sim.udp_addr(),
            sim.http_addr().unwrap().port()
        ))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines = String::from_utf8_lossy(&out.stdout).lines().count();
    assert!(lines > 5000, "{lines} lines: {stderr}");
    assert!(stderr.contains("rodshape run summary"), "{stderr}");
    sim.stop().unwrap();
}
