//! Time per sample of the shape with its covariance, linear (`LinearEstimator::estimate`:
//! the shape and one sensitivity pass) and sigma-point (`SigmaPointEstimator::estimate`),
//! and of the sensitivities alone (`SensitivityEstimator::estimate`, the Jacobian along the six
//! wrench components and three stiffnesses; for rk4 its lane pass and the generic jet
//! pass, `shape+tangents/jets`), beside the shape alone
//! (`Estimator::estimate`), on the standard 3-D case (docs/MODEL.md): rk4 at 4 (1e-3 L)
//! and 16 (1e-6 L) steps, magnus4 at 10 (1e-6 L), chain-mid at 64, with the wrench's
//! covariance (13 sigma passes) and with the stiffness's too (19).
//! An actuated rod's covariance beside its shape and a passive rod's (`actuated`).
//! `cargo bench --bench uncertainty`; results in docs/uncertainty.md.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rodshape::covariance::diagonal;
use rodshape::uncertainty::{LinearEstimator, SensitivityEstimator, SigmaPointEstimator, Sources};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

fn bench(c: &mut Criterion) {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let wrench = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    let noise = diagonal([0.01, 0.01, 0.01, 0.002, 0.002, 0.002]);
    let stiffness: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| if i == j { 1e-4 } else { 0.0 }).collect())
        .collect();
    let cases = [
        (
            "wrench",
            Sources {
                wrench: Some(noise),
                stiffness: None,
                actuation: None,
            },
        ),
        (
            "wrench+stiffness",
            Sources {
                wrench: Some(noise),
                stiffness: Some(stiffness),
                actuation: None,
            },
        ),
    ];
    for (scheme, n) in [
        (Scheme::Rk4, 4),
        (Scheme::Rk4, 16),
        (Scheme::Magnus4, 10),
        (Scheme::ChainMid, 64),
    ] {
        let mut group = c.benchmark_group(format!("uncertainty/{scheme}"));
        let mut est = Estimator::new(&rod, scheme, n).unwrap();
        let mut shape = est.new_shape();
        group.bench_with_input(BenchmarkId::new("shape", n), &n, |b, _| {
            b.iter(|| est.estimate(black_box(&wrench), &mut shape).unwrap())
        });
        let mut sensitivities = SensitivityEstimator::new(&rod, scheme, n).unwrap();
        let (mut shape, mut tan) = (sensitivities.new_shape(), sensitivities.new_sensitivities());
        group.bench_with_input(BenchmarkId::new("shape+tangents", n), &n, |b, _| {
            b.iter(|| {
                sensitivities
                    .estimate(black_box(&wrench), &mut shape, &mut tan)
                    .unwrap()
            })
        });
        if scheme == Scheme::Rk4 {
            // rk4's lane pass against the generic jet pass of the same map.
            let mut jets = SensitivityEstimator::new(&rod, scheme, n).unwrap().with_jets();
            group.bench_with_input(BenchmarkId::new("shape+tangents/jets", n), &n, |b, _| {
                b.iter(|| jets.estimate(black_box(&wrench), &mut shape, &mut tan).unwrap())
            });
        }
        for (name, sources) in &cases {
            let mut est = LinearEstimator::new(&rod, scheme, n, sources).unwrap();
            let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
            group.bench_with_input(
                BenchmarkId::new(format!("shape+covariance/linear/{name}"), n),
                &n,
                |b, _| b.iter(|| est.estimate(black_box(&wrench), &mut shape, &mut cov).unwrap()),
            );
            let mut est = SigmaPointEstimator::new(&rod, scheme, n, sources, Default::default()).unwrap();
            let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
            group.bench_with_input(BenchmarkId::new(format!("shape+covariance/{name}"), n), &n, |b, _| {
                b.iter(|| est.estimate(black_box(&wrench), &mut shape, &mut cov).unwrap())
            });
        }
        group.finish();
    }
}

/// An actuated rod (calib/tendon-rod.toml's: two tendons and a chamber over the outer
/// half, values 10 N, 5 N, 1) under a 3-D wrench: the shape alone, its linear covariance
/// with the wrench's noise, and with the values' noise too (`--actuation-sigma`), beside
/// the same backbone without actuators (`passive/...`; rk4's f32 lane pass there, the
/// jet pass on the actuated rod).
fn actuated(c: &mut Criterion) {
    use rodshape::rod::Actuator;
    let backbone = Rod::uniform(0.2, [0.05, 0.1, 0.14]).unwrap();
    let rod = backbone
        .clone()
        .with_actuator(Actuator::tendon("t_y", [0.005, 0.0]))
        .unwrap()
        .with_actuator(Actuator::tendon("t_z", [0.0, 0.005]))
        .unwrap()
        .with_actuator(Actuator {
            from: Some(0.1),
            ..Actuator::chamber("tip_chamber", [0.0, -0.5, 0.0])
        })
        .unwrap();
    let wrench = BaseWrench::from_array([0.1, 0.2, -0.1, 0.01, -0.02, 0.01]);
    let values = [10.0, 5.0, 1.0];
    let wrench_noise = Sources::wrench_sigma([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4]);
    let both = wrench_noise.clone().with_actuation_sigma(Some(vec![0.2, 0.2, 0.1]));
    for (scheme, n) in [(Scheme::Rk4, 16), (Scheme::Magnus4, 10)] {
        let mut group = c.benchmark_group(format!("uncertainty-actuated/{scheme}"));
        let mut est = Estimator::new(&rod, scheme, n).unwrap();
        let mut shape = est.new_shape();
        group.bench_with_input(BenchmarkId::new("shape", n), &n, |b, _| {
            b.iter(|| {
                est.estimate_actuated(black_box(&wrench), None, &values, &mut shape)
                    .unwrap()
            })
        });
        let mut passive = LinearEstimator::new(&backbone, scheme, n, &wrench_noise).unwrap();
        let (mut shape, mut cov) = (passive.new_shape(), passive.new_covariance());
        group.bench_with_input(BenchmarkId::new("passive/shape+covariance/wrench", n), &n, |b, _| {
            b.iter(|| passive.estimate(black_box(&wrench), &mut shape, &mut cov).unwrap())
        });
        for (name, sources) in [("wrench", &wrench_noise), ("wrench+actuation", &both)] {
            let mut est = LinearEstimator::new(&rod, scheme, n, sources).unwrap();
            let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
            group.bench_with_input(BenchmarkId::new(format!("shape+covariance/{name}"), n), &n, |b, _| {
                b.iter(|| {
                    est.estimate_actuated(black_box(&wrench), None, &values, &mut shape, &mut cov)
                        .unwrap()
                })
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
    targets = bench, actuated
}
criterion_main!(benches);
