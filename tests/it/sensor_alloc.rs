//! The per-sample paths allocate nothing: decoding frames (clean and faulty),
//! the ack scanner, the mounting, ATI datagrams, and the Net F/T reader's poll.
//! Allocations are counted per thread (`watched_alloc`), so a helper thread (the fake
//! device), the test harness and the tests beside it do not count.

use std::net::UdpSocket;
use std::time::Duration;

use rodshape::sensor::ati::{AtiDecoder, AtiStatus, CountsPerUnit, RdtRecord};
use rodshape::sensor::bota::{AckScanner, BotaDecoder, BotaFrame};
use rodshape::sensor::netft::{NetFtConfig, NetFtReader};
use rodshape::sensor::robotiq::{RobotiqDecoder, RobotiqFrame};
use rodshape::sensor::{FrameDecoder, Mounting, SensorWrench};

use crate::watched_alloc::allocations;

#[test]
fn decoding_and_mounting_allocate_nothing() {
    // Build every input first; only the decoding is counted.
    let mut bota_stream = Vec::new();
    let mut robotiq_stream = Vec::new();
    for i in 0..500u32 {
        let mut b = BotaFrame {
            timestamp_us: 1250 * i,
            force: [i as f32, 0.5, -0.5],
            ..BotaFrame::default()
        }
        .encode();
        let mut r = RobotiqFrame {
            counts: [i as i16, 2, 3, 4, 5, 6],
        }
        .encode();
        if i % 7 == 0 {
            b[(i as usize) % 37] ^= 0x10;
            r[(i as usize) % 16] ^= 0x10;
        }
        bota_stream.extend(b);
        robotiq_stream.extend(r);
        bota_stream.extend([0xAA, 0x00, 0xAA]);
    }
    let mounting = Mounting::from_toml_str(include_str!("../../calib/example-calib.toml")).unwrap();
    let mut bota = BotaDecoder::with_sample_period_us(1250.0);
    let mut robotiq = RobotiqDecoder::new();
    let mut acks = AckScanner::new();
    let mut sum = 0.0;

    let before = allocations();
    bota.push_slice(&bota_stream, |f| sum += mounting.apply(&f.wrench).force.x);
    robotiq.push_slice(&robotiq_stream, |f| sum += mounting.apply(&f.wrench).moment.y);
    for b in &bota_stream {
        if acks.push(*b).is_some() {
            sum += 1.0;
        }
    }
    sum += mounting.reading_for(&mounting.apply(&SensorWrench::ZERO)).force.z;
    let after = allocations();

    assert_eq!(after - before, 0, "the per-sample paths allocated");
    assert!(sum.is_finite());
    assert!(bota.counters().frames > 400 && robotiq.counters().frames > 400);
}

fn record(seq: u32) -> [u8; 36] {
    RdtRecord {
        rdt_sequence: seq,
        ft_sequence: seq,
        status: AtiStatus(u32::from(seq % 50 == 0)),
        counts: [seq as i32, -1, 2, 3, -4, 5],
    }
    .encode()
}

#[test]
fn ati_datagrams_allocate_nothing() {
    let mut datagrams: Vec<Vec<u8>> = Vec::new();
    for i in 0..500u32 {
        match i % 9 {
            0 => datagrams.push(vec![0x55; 35]),
            1 => datagrams.push((0..10).flat_map(|k| record(1000 + 10 * i + k)).collect()),
            2 => datagrams.push(record(0xDEAD_0000 + i).to_vec()),
            _ => datagrams.push(record(1000 + 10 * i).to_vec()),
        }
    }
    let mounting = Mounting::from_toml_str(include_str!("../../calib/example-calib.toml")).unwrap();
    let mut d = AtiDecoder::new(CountsPerUnit::new(1e6, 1e6).unwrap());
    let mut sum = 0.0;
    let before = allocations();
    for g in &datagrams {
        d.push_datagram(g, |f| sum += mounting.apply(&f.frame.wrench).force.y);
    }
    let after = allocations();
    assert_eq!(after - before, 0, "decoding datagrams allocated");
    let c = d.counters();
    assert!(
        c.faults.frames > 800 && c.bad_length > 50 && c.out_of_sequence > 50,
        "{c}"
    );
    assert!(sum.is_finite());
}

#[test]
fn the_net_ft_reader_s_poll_allocates_nothing() {
    // A fake device on another thread: answers the start request with a stream of
    // real-time and buffered datagrams, a garbled one among them.
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut config = NetFtConfig::new(device.local_addr().unwrap());
    config.counts = Some(CountsPerUnit::new(1e6, 1e6).unwrap());
    config.rate_hz = Some(7000.0);
    config.mounting = Mounting::from_toml_str(include_str!("../../calib/example-calib.toml")).unwrap();
    let fake = std::thread::spawn(move || {
        let mut b = [0u8; 64];
        let (_, host) = device.recv_from(&mut b).unwrap();
        let mut seq = 0u32;
        for i in 0..2000 {
            let d: Vec<u8> = if i % 10 == 0 {
                (0..5).flat_map(|k| record(seq + k)).collect()
            } else if i % 97 == 0 {
                vec![0; 17]
            } else {
                record(seq).to_vec()
            };
            seq += (d.len() / 36) as u32;
            device.send_to(&d, host).unwrap();
            if i % 50 == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        seq
    });
    let mut reader = NetFtReader::open(config).unwrap();
    let mut out = Vec::with_capacity(256);
    let mut total = 0;
    let mut allocated = 0;
    let t = std::time::Instant::now();
    while reader.counters().codec.datagrams < 2000 && t.elapsed() < Duration::from_secs(10) {
        out.clear();
        let before = allocations();
        let n = reader.poll(Duration::from_millis(5), &mut out).unwrap();
        allocated += allocations() - before;
        total += n;
    }
    let sent = fake.join().unwrap();
    assert_eq!(allocated, 0, "poll allocated");
    let c = reader.counters();
    assert_eq!(total as u64, c.samples);
    // Every record sent is received or a counted gap (or after the last received: tail).
    let tail = u64::from(sent - 1 - c.last_rdt_sequence.unwrap());
    assert_eq!(c.first_rdt_sequence, Some(0));
    assert_eq!(
        c.samples + c.codec.faults.lost_samples + tail,
        u64::from(sent),
        "{}",
        c.codec
    );
    assert!(c.codec.bad_length > 0);
}

#[test]
fn the_in_process_net_ft_allocates_nothing_per_poll() {
    use rodshape::scene::Scene;
    use rodshape::scene::ati::SimulatedNetFt;
    use rodshape::scene::source::Pace;
    use rodshape::sensor::ati::RdtMode;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let scene = Scene::from_file(&dir.join("ati-7khz.toml")).unwrap();
    let mounting = scene.mounting;
    let mut sim = SimulatedNetFt::new(scene, mounting, RdtMode::Buffered, Pace::AsFastAsPossible).unwrap();
    let mut out = Vec::with_capacity(64);
    let mut n = 0;
    for _ in 0..10 {
        out.clear();
        n += sim.poll(Duration::from_millis(1), &mut out);
    }
    let before = allocations();
    for _ in 0..2000 {
        out.clear();
        n += sim.poll(Duration::from_millis(1), &mut out);
    }
    let after = allocations();
    assert_eq!(after - before, 0, "the in-process Net F/T allocated");
    assert_eq!(n as u64, sim.counters().faults.frames, "{}", sim.counters());
    assert!(n > 1900, "{n}");
}
