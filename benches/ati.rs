//! Cost of the ATI path per datagram: decoding and mounting one real-time record and
//! one buffered datagram of 10, and a loopback round of one datagram through the
//! reader (a send from a fake device socket, `NetFtReader::poll`: receive, decode,
//! mount). `cargo bench --bench ati`.

use std::hint::black_box;
use std::net::UdpSocket;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rodshape::sensor::Mounting;
use rodshape::sensor::ati::{AtiDecoder, AtiStatus, CountsPerUnit, RdtRecord};
use rodshape::sensor::netft::{NetFtConfig, NetFtReader};

fn record(seq: u32) -> [u8; 36] {
    RdtRecord {
        rdt_sequence: seq,
        ft_sequence: seq,
        status: AtiStatus(0),
        counts: [1_500_000, -2_000_000, 300_000, 40_000, -50_000, 60_000],
    }
    .encode()
}

fn bench(c: &mut Criterion) {
    let mounting = Mounting::from_toml_str(include_str!("../calib/example-calib.toml")).unwrap();
    let scale = CountsPerUnit::new(1e6, 1e6).unwrap();
    let mut group = c.benchmark_group("ati/decode");
    for n in [1u32, 10] {
        group.throughput(Throughput::Elements(u64::from(n)));
        group.bench_function(format!("{n} records a datagram"), |b| {
            let mut d = AtiDecoder::new(scale);
            let mut seq = 0u32;
            let mut datagram = Vec::with_capacity(36 * n as usize);
            b.iter(|| {
                datagram.clear();
                for k in 0..n {
                    datagram.extend_from_slice(&record(seq.wrapping_add(k)));
                }
                seq = seq.wrapping_add(n);
                let mut sum = 0.0;
                d.push_datagram(black_box(&datagram), |f| sum += mounting.apply(&f.frame.wrench).force.y);
                black_box(sum)
            })
        });
    }
    group.finish();

    // The reader against a fake device on loopback: one datagram sent, one poll.
    let device = UdpSocket::bind("127.0.0.1:0").unwrap();
    device.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let mut config = NetFtConfig::new(device.local_addr().unwrap());
    config.counts = Some(scale);
    config.rate_hz = Some(7000.0);
    config.mounting = mounting;
    let answer = std::thread::spawn(move || {
        let mut b = [0u8; 16];
        let (_, host) = device.recv_from(&mut b).unwrap();
        device.send_to(&record(0), host).unwrap();
        (device, host)
    });
    let mut reader = NetFtReader::open(config).unwrap();
    let (device, host) = answer.join().unwrap();
    let mut out = Vec::with_capacity(64);
    let mut seq = 1u32;
    let mut group = c.benchmark_group("ati/loopback");
    group.throughput(Throughput::Elements(1));
    group.bench_function("send + poll, 1 record", |b| {
        b.iter(|| {
            device.send_to(&record(seq), host).unwrap();
            seq = seq.wrapping_add(1);
            out.clear();
            while out.is_empty() {
                reader.poll(Duration::from_millis(100), &mut out).unwrap();
            }
            black_box(out[0].wrench.force.x)
        })
    });
    group.finish();
    let c = reader.close().unwrap();
    assert_eq!(c.codec.faults.lost_samples, 0, "{}", c.codec);
}

criterion_group!(benches, bench);
criterion_main!(benches);
