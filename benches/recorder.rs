//! Cost of an MCAP recording per sample: one raw sample and its estimate (rk4/32 of the
//! example rod, a wrench that moves as a sensor's does) written by `McapRecorder`, for
//! zstd levels 1, 3 and 9 and chunks of 256 KiB, 1 MiB and 4 MiB; each line also says the
//! bytes a sample takes on disk. `cargo bench --bench recorder`; results in docs/daemon.md,
//! "Recording".

use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rodshape::output::{Clock, ShapeRecord};
use rodshape::recording::Header;
use rodshape::recording::mcap::{Compression, McapRecorder};
use rodshape::sensor::WrenchSample;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

/// Samples in one recording: a second at the ATI's 7 kHz.
const SAMPLES: usize = 7000;

/// A second of a sensor's samples at 7 kHz and their estimates.
fn samples(rod: &Rod) -> Vec<ShapeRecord> {
    let mut est = Estimator::new(rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    let t0 = Instant::now();
    (0..SAMPLES)
        .map(|i| {
            let t = i as f64 / 7000.0;
            let w = BaseWrench::from_array([0.1, 1.5 * (6.0 * t).sin(), 0.4 * (2.0 * t).cos(), 0.02, 0.3, 0.01 * t]);
            est.estimate(&w, &mut shape).unwrap();
            let mut e = ShapeRecord::with_capacity(32);
            e.sample = WrenchSample {
                sequence: i as u64,
                sensor_time_us: Some((i * 143) as u32),
                ..WrenchSample::at(t0 + Duration::from_secs_f64(t), w)
            };
            e.scheme = Scheme::Rk4;
            e.segments = 32;
            e.compute_ns = 1500 + (i % 97) as u64;
            e.positions.extend_from_slice(&shape.positions);
            e.tip_rotation = shape.tip_rotation();
            e
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let rod_toml = include_str!("../calib/example-rod.toml");
    let rod = Rod::from_toml_str(rod_toml).unwrap();
    let records = samples(&rod);
    let clock = Clock::new();
    let dir = std::env::temp_dir().join(format!("rodshape-bench-recorder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bench.mcap");
    let header = Header {
        rod_toml,
        budget_ns: 1e5,
        start_unix: 0.0,
        gravity: None,
    };
    let mut group = c.benchmark_group("recorder/mcap");
    group.throughput(Throughput::Elements(SAMPLES as u64));
    group.sample_size(10);
    for level in [1, 3, 9] {
        for chunk_kib in [256u64, 1024, 4096] {
            let compression = Compression {
                level,
                chunk_bytes: chunk_kib << 10,
            };
            let write = || {
                let file = std::fs::File::create(&path).unwrap();
                let mut rec = McapRecorder::new(file, &path, &header, compression).unwrap();
                for e in &records {
                    rec.wrench(&e.sample, false, &clock).unwrap();
                    rec.shape(e, clock.unix(e.sample.host_time)).unwrap();
                }
                rec.finish().unwrap();
            };
            write();
            let bytes = std::fs::metadata(&path).unwrap().len();
            eprintln!(
                "recorder/mcap zstd {level}, {chunk_kib} KiB chunks: {:.1} bytes a sample",
                bytes as f64 / SAMPLES as f64
            );
            group.bench_function(format!("zstd {level}, {chunk_kib} KiB chunks"), |b| {
                b.iter_custom(|iters| {
                    let start = Instant::now();
                    for _ in 0..iters {
                        write();
                    }
                    start.elapsed()
                })
            });
        }
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench);
criterion_main!(benches);
