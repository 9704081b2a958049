//! Cost of building an estimator (precomputing the law at the sample points),
//! uniform and tapered rods. `cargo bench --bench build`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rodshape::{Estimator, Profile, Rod, Scheme};

fn bench(c: &mut Criterion) {
    let uniform = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let tapered = uniform
        .clone()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 1.0, 0.5]),
            Profile::Uniform(1.5),
        )
        .unwrap();
    for (case, rod) in [("uniform", &uniform), ("tapered", &tapered)] {
        let mut group = c.benchmark_group(format!("build/{case}"));
        for n in [16, 1024] {
            for scheme in [Scheme::Chain, Scheme::Rk4, Scheme::Magnus4] {
                group.bench_with_input(BenchmarkId::new(scheme.name(), n), &n, |b, &n| {
                    b.iter(|| Estimator::new(black_box(rod), scheme, n).unwrap())
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
