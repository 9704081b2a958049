//! Every estimate's own error (`ErrorEstimator`, issue 28 item 16) against the true error,
//! the distance of the tip from the high-accuracy reference's: within a factor of 3 wherever
//! the true error is between 1e-9 L and 1e-3 L, for every scheme on every kind of rod, and
//! above it (never under it by more than that factor) up to errors of 10% of L.

use crate::common;

use rodshape::estimator::ErrorEstimator;
use rodshape::reference::reference_shape;
use rodshape::{BaseWrench, Profile, Rod, Scheme};

/// Segment counts tried (each scheme up to where its error leaves the range).
const SEGMENTS: [usize; 19] = [
    1, 2, 3, 4, 5, 6, 8, 11, 16, 23, 32, 45, 64, 91, 128, 256, 512, 1024, 2048,
];

struct Worst {
    /// Smallest and largest estimate / true error inside [1e-9, 1e-3] L.
    low: f64,
    high: f64,
    /// Smallest estimate / true error above 1e-3 L (up to 0.1 L).
    low_large: f64,
    cases: usize,
}

fn check(case: &str, rod: &Rod, w: &BaseWrench, worst: &mut Worst) {
    let l = rod.length;
    let exact = reference_shape(rod, w, 1, 1e-14).unwrap().0.tip();
    for scheme in Scheme::ALL {
        for n in SEGMENTS {
            let mut est = rodshape::Estimator::new(rod, scheme, n).unwrap();
            let mut shape = est.new_shape();
            est.estimate(w, &mut shape).unwrap();
            let truth = (shape.tip() - exact).length() / l;
            // Single precision: only where its round-off (1e-7 L per step) is far below.
            if scheme == Scheme::Magnus4F32 && truth < 1e-5 {
                continue;
            }
            if truth < 1e-9 {
                break;
            }
            if truth > 0.1 {
                continue;
            }
            let estimated = ErrorEstimator::new(rod, scheme, n)
                .unwrap()
                .tip_error(w, None, &[], &shape)
                .unwrap()
                / l;
            let ratio = estimated / truth;
            if truth <= 1e-3 {
                worst.low = worst.low.min(ratio);
                worst.high = worst.high.max(ratio);
                worst.cases += 1;
                assert!(
                    (1.0 / 3.0..=3.0).contains(&ratio),
                    "{case}, {scheme} n = {n}: estimated {estimated:.3e} L, true {truth:.3e} L"
                );
            } else {
                worst.low_large = worst.low_large.min(ratio);
                assert!(
                    ratio >= 1.0 / 3.0,
                    "{case}, {scheme} n = {n}: estimated {estimated:.3e} L under the true {truth:.3e} L"
                );
            }
        }
    }
}

/// The standard 3-D wrench times `k`.
fn scaled(k: f64) -> BaseWrench {
    BaseWrench::from_array(common::wrench_3d().to_array().map(|x| x * k))
}

#[test]
fn the_estimated_error_is_within_a_factor_of_3_of_the_true_one() {
    let stretchy = common::anisotropic_rod()
        .with_extension(
            Some(Profile::Uniform(20.0)),
            Some(Profile::Uniform(10.0)),
            Some(Profile::Uniform(15.0)),
        )
        .unwrap();
    let cases: [(&str, Rod, BaseWrench); 7] = [
        ("anisotropic", common::anisotropic_rod(), common::wrench_3d()),
        ("light load", common::anisotropic_rod(), scaled(0.05)),
        ("heavy load", common::anisotropic_rod(), scaled(2.5)),
        (
            "gravity",
            common::heavy_rod(),
            BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]),
        ),
        ("intrinsic", common::curved_rod(), common::wrench_3d()),
        ("tapered", common::tapered_rod(), common::wrench_3d()),
        ("cosserat", stretchy, common::wrench_3d()),
    ];
    let mut worst = Worst {
        low: f64::INFINITY,
        high: 0.0,
        low_large: f64::INFINITY,
        cases: 0,
    };
    for (case, rod, w) in &cases {
        check(case, rod, w, &mut worst);
    }
    eprintln!(
        "error estimate / true error over {} cases in [1e-9, 1e-3] L: {:.3} to {:.3}; above 1e-3 L at least {:.3}",
        worst.cases, worst.low, worst.high, worst.low_large
    );
    assert!(worst.cases > 100, "only {} cases in range", worst.cases);
}
