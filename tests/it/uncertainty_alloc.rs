//! The per-sample covariance allocates nothing, by either method: a counting global
//! allocator sees zero allocations across many estimates with uncertainty on (sigma
//! points; sensitivities and the linearised covariance), for every scheme, with wrench and
//! stiffness sources, weight per sample, a tapered rod (two sensitivity passes) and
//! rejected input.

use glam::DVec3;
use rodshape::covariance::diagonal;
use rodshape::uncertainty::{
    CovarianceEstimator, LinearEstimator, Method, SensitivityEstimator, SigmaPointEstimator, Sources,
};
use rodshape::{BaseWrench, Profile, Rod, Scheme};

#[allow(dead_code)] // this binary counts its own thread only
use crate::watched_alloc;
use watched_alloc::allocations;

/// The rods (uniform; tapered and heavy), the wrenches (one rejected) and each rod's
/// wrench and stiffness sources the two tests below run through.
fn cases() -> (Rod, Vec<(Rod, Sources)>, [BaseWrench; 3]) {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let tapered = plain
        .clone()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 1.0, 0.5]),
            Profile::Uniform(1.0),
        )
        .unwrap()
        .with_gravity(0.1, DVec3::new(0.0, 0.0, -9.81))
        .unwrap();
    let wrenches = [
        BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]),
        BaseWrench::ZERO,
        BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]), // rejected, also without allocating
    ];
    let with_sources = [plain.clone(), tapered]
        .into_iter()
        .map(|rod| {
            let n = rod.stiffness_parameters().len();
            let stiffness: Vec<Vec<f64>> = (0..n)
                .map(|i| (0..n).map(|j| if i == j { 1e-4 } else { 0.0 }).collect())
                .collect();
            let sources = Sources {
                wrench: Some(diagonal([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4])),
                stiffness: Some(stiffness),
                actuation: None,
            };
            (rod, sources)
        })
        .collect();
    (plain, with_sources, wrenches)
}

#[test]
fn sigma_point_estimate_allocates_nothing() {
    let (plain, rods, wrenches) = cases();
    for (rod, sources) in &rods {
        let n = rod.stiffness_parameters().len();
        for scheme in Scheme::ALL {
            let mut est = SigmaPointEstimator::new(rod, scheme, 32, sources, Default::default()).unwrap();
            assert_eq!(est.passes(), 1 + 2 * (6 + n));
            let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
            let before = allocations();
            let mut ok = 0;
            for i in 0..300 {
                ok += est.estimate(&wrenches[i % 3], &mut shape, &mut cov).is_ok() as usize;
                if est.estimator().has_mass() {
                    let g = DVec3::new(-9.81, 0.0, 0.0);
                    est.estimate_with_gravity(&wrenches[0], g, &mut shape, &mut cov)
                        .unwrap();
                }
                let _ = cov.tip_sigma();
            }
            let after = allocations();
            assert_eq!(ok, 200);
            assert!(cov.is_finite());
            assert_eq!(
                after - before,
                0,
                "{scheme}: {} allocations in 300 estimates",
                after - before
            );
        }
    }
    // The counter does count: building one allocates.
    let before = allocations();
    let _ = SigmaPointEstimator::new(
        &plain,
        Scheme::Rk4,
        8,
        &Sources::wrench_sigma([1e-3; 6]),
        Default::default(),
    )
    .unwrap();
    assert!(allocations() > before);
}

#[test]
fn tangent_and_linear_estimates_allocate_nothing() {
    let (plain, rods, wrenches) = cases();
    for (rod, sources) in &rods {
        let n = rod.stiffness_parameters().len();
        for scheme in Scheme::ALL {
            let mut sensitivities = SensitivityEstimator::new(rod, scheme, 32).unwrap();
            let mut linear = LinearEstimator::new(rod, scheme, 32, sources).unwrap();
            let mut either = CovarianceEstimator::new(rod, scheme, 32, sources, Method::Linear).unwrap();
            assert_eq!(linear.directions(), 6 + n);
            // rk4's lane pass takes 8 directions a pass up to 8, 12 beyond; the jets 9.
            let lanes = match scheme {
                Scheme::Rk4 if 6 + n <= 8 => 8,
                Scheme::Rk4 => 12,
                _ => rodshape::uncertainty::LANES,
            };
            assert_eq!(sensitivities.passes(), (6 + n).div_ceil(lanes), "{scheme:?}");
            let (mut shape, mut tan) = (sensitivities.new_shape(), sensitivities.new_sensitivities());
            let mut cov = linear.new_covariance();
            let before = allocations();
            let mut ok = 0;
            for i in 0..300 {
                let w = &wrenches[i % 3];
                ok += sensitivities.estimate(w, &mut shape, &mut tan).is_ok() as usize;
                ok += linear.estimate(w, &mut shape, &mut cov).is_ok() as usize;
                ok += either.estimate(w, &mut shape, &mut cov).is_ok() as usize;
                if linear.estimator().has_mass() {
                    let g = DVec3::new(-9.81, 0.0, 0.0);
                    linear
                        .estimate_with_gravity(&wrenches[0], g, &mut shape, &mut cov)
                        .unwrap();
                    sensitivities
                        .estimate_with_gravity(&wrenches[0], g, &mut shape, &mut tan)
                        .unwrap();
                }
                let _ = cov.tip_sigma();
            }
            let after = allocations();
            assert_eq!(ok, 600);
            assert!(cov.is_finite() && tan.is_finite());
            assert_eq!(
                after - before,
                0,
                "{scheme}: {} allocations in 300 estimates",
                after - before
            );
        }
    }
    // The counter does count: building one allocates.
    let before = allocations();
    let _ = LinearEstimator::new(&plain, Scheme::Rk4, 8, &Sources::wrench_sigma([1e-3; 6])).unwrap();
    assert!(allocations() > before);
}
