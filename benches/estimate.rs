//! Time per sample of `Estimator::estimate`, every scheme, segments 2..1024, on
//! The standard 3-D case (docs/MODEL.md) with anisotropic bending, with and without weight;
//! and the portable build of the fused kernels (`estimate/portable/...`).
//! `cargo bench --bench estimate`; results in docs/accuracy-and-time.md, "What accuracy costs in time".

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use glam::DVec3;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

const SEGMENTS: [usize; 10] = [2, 4, 8, 10, 16, 32, 64, 128, 256, 1024];

fn bench(c: &mut Criterion) {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let heavy = plain.clone().with_gravity(0.05, DVec3::new(0.0, 0.0, -9.81)).unwrap();
    let wrench = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    for (case, rod) in [("plain", &plain), ("gravity", &heavy)] {
        for scheme in Scheme::ALL {
            let mut group = c.benchmark_group(format!("estimate/{case}/{scheme}"));
            for n in SEGMENTS {
                let mut est = Estimator::new(rod, scheme, n).unwrap();
                let mut shape = est.new_shape();
                group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                    b.iter(|| est.estimate(black_box(&wrench), &mut shape).unwrap())
                });
            }
            group.finish();
        }
    }
    // The portable build (what a CPU without FMA and AVX2 runs) of the fused kernels.
    for scheme in [Scheme::Rk4, Scheme::Magnus4, Scheme::Magnus4F32, Scheme::Rk6] {
        let mut group = c.benchmark_group(format!("estimate/portable/{scheme}"));
        for n in [2, 4, 10, 16] {
            let mut est = Estimator::new(&plain, scheme, n).unwrap().portable();
            let mut shape = est.new_shape();
            group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
                b.iter(|| est.estimate(black_box(&wrench), &mut shape).unwrap())
            });
        }
        group.finish();
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(std::time::Duration::from_millis(300))
        .measurement_time(std::time::Duration::from_secs(1));
    targets = bench
}
criterion_main!(benches);
