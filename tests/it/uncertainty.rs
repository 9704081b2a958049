//! The per-sample covariance (src/uncertainty) against independent references:
//! Monte Carlo through the adaptive reference integrator, the closed form of a
//! small-deflection (Euler-Bernoulli) cantilever, and the tension case of
//! docs/limits.md, where a base-moment error is amplified by `(cosh(sqrt(P/EI) L) - 1) / P`.

use glam::{DMat3, DVec3};
use rodshape::covariance::{Matrix6, diagonal};
use rodshape::uncertainty::{ShapeCovariance, SigmaPointEstimator, SigmaPointSettings, Sources, UncertaintyError};
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

use rodshape::rng::Rng;

use crate::uncertainty_support;
use uncertainty_support::*;

/// Euler-Bernoulli, small deflection, in base-wrench terms: the internal moment at s is
/// `tau = m_b - p x f_b ~ (m_x, m_y + s f_z, m_z - s f_y)`, so
/// `y(s) = (m_z s²/2 - f_y s³/6) / EI_z`, `z(s) = -(m_y s²/2 + f_z s³/6) / EI_y`
/// (for a tip load `(f_t, m_t)`: `f L³/3EI + m_t L²/2EI`), and the tip rotation vector
/// `(m_x L / GJ, (m_y L + f_z L²/2) / EI_y, (m_z L - f_y L²/2) / EI_z)`.
#[test]
fn small_deflection_cantilever_matches_euler_bernoulli_exactly() {
    let k = [0.7, 1.0, 1.5];
    let rod = Rod::uniform(1.0, k).unwrap();
    let mut rng = Rng::new(15);
    let sigma_w = correlated([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4], &mut rng);
    let sources = Sources {
        wrench: Some(sigma_w),
        stiffness: None,
        actuation: None,
    };
    let segments = 16;
    for scheme in [Scheme::Rk4, Scheme::Rk4Quat, Scheme::ChainMid] {
        let mut est = SigmaPointEstimator::new(&rod, scheme, segments, &sources, Default::default()).unwrap();
        assert_eq!(est.passes(), 13);
        let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
        est.estimate(&BaseWrench::ZERO, &mut shape, &mut cov).unwrap();
        // RK4 integrates the linearised rod exactly (a cubic in s); the chains to their order.
        let tol = match scheme {
            Scheme::Rk4 | Scheme::Rk4Quat => 1e-6,
            _ => 4.0 / (segments * segments) as f64,
        };
        let mut worst: f64 = 0.0;
        for (i, c) in cov.positions.iter().enumerate().skip(1) {
            let s = i as f64 / segments as f64;
            let j = [
                [0.0; 6],
                [0.0, -s.powi(3) / (6.0 * k[2]), 0.0, 0.0, 0.0, s * s / (2.0 * k[2])],
                [0.0, 0.0, -s.powi(3) / (6.0 * k[1]), 0.0, -s * s / (2.0 * k[1]), 0.0],
            ];
            worst = worst.max(relative(c, &sandwich(&j, &sigma_w)));
        }
        let l = 1.0;
        let jr = [
            [0.0, 0.0, 0.0, l / k[0], 0.0, 0.0],
            [0.0, 0.0, l * l / (2.0 * k[1]), 0.0, l / k[1], 0.0],
            [0.0, -l * l / (2.0 * k[2]), 0.0, 0.0, 0.0, l / k[2]],
        ];
        let rot = relative(&cov.tip_rotation, &sandwich(&jr, &sigma_w));
        eprintln!("{scheme}: positions worst {worst:.2e}, tip rotation {rot:.2e} (relative Frobenius)");
        assert!(worst < tol && rot < tol, "{scheme}: {worst:e} {rot:e}");
    }
}

/// Stiffness alone: `y_tip = m_z L² / (2 EI_z)`, so `var y = (y / EI_z)² var EI_z`, and
/// the tip angle `m_z L / EI_z` likewise.
#[test]
fn stiffness_covariance_of_a_small_deflection_is_exact() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let sigma = [0.7e-3, 1e-3, 1.5e-3]; // 0.1% of each stiffness
    let cov_k: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| if i == j { sigma[i] * sigma[i] } else { 0.0 }).collect())
        .collect();
    let sources = Sources {
        wrench: None,
        stiffness: Some(cov_k),
        actuation: None,
    };
    let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 16, &sources, Default::default()).unwrap();
    assert_eq!((est.passes(), est.directions()), (7, 3));
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    let mz = 1e-4;
    est.estimate(
        &BaseWrench::from_array([0.0, 0.0, 0.0, 0.0, 0.0, mz]),
        &mut shape,
        &mut cov,
    )
    .unwrap();
    let y = mz / (2.0 * 1.5);
    let want_y = (y / 1.5 * sigma[2]).powi(2);
    let got_y = cov.tip_position().y_axis.y;
    let angle = mz / 1.5;
    let want_r = (angle / 1.5 * sigma[2]).powi(2);
    let got_r = cov.tip_rotation.z_axis.z;
    eprintln!("var y {got_y:e} vs {want_y:e}; var angle {got_r:e} vs {want_r:e}");
    // Linear to the second-order terms of 1/EI at 0.1% of EI_z (about 1e-5).
    assert!((got_y / want_y - 1.0).abs() < 1e-4, "{got_y:e} vs {want_y:e}");
    assert!((got_r / want_r - 1.0).abs() < 1e-4, "{got_r:e} vs {want_r:e}");
    // Nothing else moves: bend_y and twist act on nothing under m_z alone.
    assert!(cov.tip_position().z_axis.z < 1e-12 * want_y && cov.tip_rotation.x_axis.x < 1e-12 * want_r);
}

/// 10^4 perturbed wrenches (and stiffnesses) through the reference integrator: the
/// sample covariance of the tip matches the reported one within 5% (Frobenius,
/// relative) at small noise.
#[test]
fn covariance_matches_monte_carlo_through_the_reference() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let w0 = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    let mut rng = Rng::new(1515);
    let sigma_w = correlated([0.01, 0.01, 0.01, 0.002, 0.002, 0.002], &mut rng);
    let sigma_k = [0.007, 0.01, 0.015]; // 1% of each stiffness
    let cov_k: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| if i == j { sigma_k[i] * sigma_k[i] } else { 0.0 })
                .collect()
        })
        .collect();
    for (name, sources) in [
        (
            "wrench",
            Sources {
                wrench: Some(sigma_w),
                stiffness: None,
                actuation: None,
            },
        ),
        (
            "wrench + stiffness",
            Sources {
                wrench: Some(sigma_w),
                stiffness: Some(cov_k.clone()),
                actuation: None,
            },
        ),
    ] {
        let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 32, &sources, Default::default()).unwrap();
        let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
        est.estimate(&w0, &mut shape, &mut cov).unwrap();
        let chol = cholesky(&sigma_w);
        let samples = 10_000;
        let (mut tips, mut rots) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
        let k0 = rod.stiffness_parameters();
        for _ in 0..samples {
            let z: [f64; 6] = std::array::from_fn(|_| gaussian(&mut rng));
            let w = w0.to_array();
            let w = BaseWrench::from_array(std::array::from_fn(|i| {
                w[i] + (0..=i).map(|k| chol[i][k] * z[k]).sum::<f64>()
            }));
            let r = if sources.stiffness.is_some() {
                let k: Vec<f64> = k0
                    .iter()
                    .zip(sigma_k)
                    .map(|(k, s)| k + s * gaussian(&mut rng))
                    .collect();
                rod.with_stiffness_parameters(&k).unwrap()
            } else {
                rod.clone()
            };
            let (tip, rot) = reference_tip(&r, &w, &shape.tip_rotation());
            tips.push(tip);
            rots.push(rot);
        }
        let mc_tip = sample_covariance(&tips);
        let mc_rot = sample_covariance(&rots);
        let e_tip = relative(&cov.tip_position(), &mc_tip);
        let e_rot = relative(&cov.tip_rotation, &mc_rot);
        eprintln!(
            "{name}: tip sigma {:.3e} m; tip position covariance within {:.2}% of Monte Carlo, rotation {:.2}%",
            cov.tip_sigma(),
            100.0 * e_tip,
            100.0 * e_rot
        );
        assert!(e_tip < 0.05 && e_rot < 0.05, "{name}: {e_tip} {e_rot}");
    }
}

/// The linearised covariance by central differences of the same scheme (step 1e-6 of
/// each noise direction): what a first-order propagation gives.
fn linearised_tip(rod: &Rod, w0: &BaseWrench, sigma_w: &Matrix6) -> DMat3 {
    let mut est = Estimator::new(rod, Scheme::Rk4, 64).unwrap();
    let mut shape = est.new_shape();
    let mut jac = [[0.0; 6]; 3];
    for c in 0..6 {
        let h = 1e-6 * (1.0 + w0.to_array()[c].abs());
        let mut tip = |sign: f64| {
            let mut w = w0.to_array();
            w[c] += sign * h;
            est.estimate(&BaseWrench::from_array(w), &mut shape).unwrap();
            shape.tip()
        };
        let d = (tip(1.0) - tip(-1.0)) / (2.0 * h);
        for r in 0..3 {
            jac[r][c] = d[r];
        }
    }
    sandwich(&jac, sigma_w)
}

/// Large noise on a large deflection: the linearisation is off by more than the
/// sigma points, measured against Monte Carlo through the reference and printed.
#[test]
fn large_deflection_sigma_points_beat_linearisation() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let w0 = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 1.5]);
    let sigma_w = diagonal([0.4, 0.4, 0.4, 0.3, 0.3, 0.3]);
    let sources = Sources {
        wrench: Some(sigma_w),
        stiffness: None,
        actuation: None,
    };
    let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 64, &sources, Default::default()).unwrap();
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    est.estimate(&w0, &mut shape, &mut cov).unwrap();
    let mut rng = Rng::new(7);
    let sd = [0.4, 0.4, 0.4, 0.3, 0.3, 0.3];
    let tips: Vec<DVec3> = (0..10_000)
        .map(|_| {
            let w = w0.to_array();
            let w = BaseWrench::from_array(std::array::from_fn(|i| w[i] + sd[i] * gaussian(&mut rng)));
            reference_tip(&rod, &w, &shape.tip_rotation()).0
        })
        .collect();
    let mc = sample_covariance(&tips);
    let sigma_point = relative(&cov.tip_position(), &mc);
    let linear = relative(&linearised_tip(&rod, &w0, &sigma_w), &mc);
    eprintln!(
        "large deflection (tip sigma {:.3} m): sigma points {:.1}% from Monte Carlo, linearisation {:.1}%",
        cov.tip_sigma(),
        100.0 * sigma_point,
        100.0 * linear
    );
    assert!(sigma_point < linear, "{sigma_point} vs {linear}");
}

/// docs/limits.md: under tension `f_b = P e_x` a base-moment error moves the tip by
/// `(cosh(sqrt(P/EI) L) - 1) / P` per N·m; `tip_sigma` follows it, and passes 0.05 L
/// (the daemon's default `--max-tip-sigma`) where docs/limits.md says the shape is not observable.
#[test]
fn tension_amplifies_moment_noise_like_cosh() {
    let ei = 1.0;
    let rod = Rod::uniform(1.0, [0.7, ei, ei]).unwrap();
    let sigma_m = 1e-3;
    let sources = Sources::wrench_sigma([0.0, 0.0, 0.0, 0.0, 0.0, sigma_m]);
    let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 128, &sources, Default::default()).unwrap();
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    let limit = 0.05 * rod.length;
    for load in [0.5, 2.0, 8.0, 20.0, 40.0, 80.0, 170.0] {
        let p = load * ei; // P L²/EI with L = 1
        est.estimate(
            &BaseWrench::from_array([p, 0.0, 0.0, 0.0, 0.0, 0.0]),
            &mut shape,
            &mut cov,
        )
        .unwrap();
        let want = ((p / ei).sqrt().cosh() - 1.0) / p * sigma_m;
        let got = cov.tip_sigma();
        eprintln!(
            "P L²/EI = {load:>5}: tip_sigma {got:.4e} m, closed form {want:.4e} m{}",
            if got > limit { "  unobservable" } else { "" }
        );
        if want < 0.01 {
            // Small enough to be linear: the closed form.
            assert!((got / want - 1.0).abs() < 2e-3, "{load}: {got:e} vs {want:e}");
        }
        assert_eq!(got > limit, want > limit, "{load}: {got} vs {want}");
    }
}

/// Bad covariances are clear errors, never a NaN covariance.
#[test]
fn bad_covariances_are_refused() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let mut w = diagonal([1.0; 6]);
    w[0][1] = 2.0;
    w[1][0] = 2.0; // |corr| > 1: indefinite
    let e = SigmaPointEstimator::new(
        &rod,
        Scheme::Rk4,
        8,
        &Sources {
            wrench: Some(w),
            stiffness: None,
            actuation: None,
        },
        Default::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            UncertaintyError::Covariance {
                what: "wrench covariance",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("not positive semi-definite"), "{e}");
    // A stiffness covariance of the wrong size, and one too wide for the sigma points.
    let e = SigmaPointEstimator::new(
        &rod,
        Scheme::Rk4,
        8,
        &Sources {
            wrench: None,
            stiffness: Some(vec![vec![1.0]]),
            actuation: None,
        },
        Default::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("expected 3 rows"), "{e}");
    let wide: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| if i == j { 0.25 } else { 0.0 }).collect())
        .collect();
    let e = SigmaPointEstimator::new(
        &rod,
        Scheme::Rk4,
        8,
        &Sources {
            wrench: None,
            stiffness: Some(wide),
            actuation: None,
        },
        Default::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("too wide"), "{e}");
    // A rod file whose stiffness covariance is not symmetric is an error naming the key.
    let text = "length = 1\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = [1, 2]\ncovariance = [[1e-4, 0, 0, 0], [0, 1e-4, 0, 0], [0, 0, 1e-4, 1e-5], [0, 0, 0, 1e-4]]\n";
    let e = Rod::from_toml_str(text).unwrap_err().to_string();
    assert!(e.contains("stiffness.covariance") && e.contains("not symmetric"), "{e}");
    let ok = text.replace("[0, 0, 0, 1e-4]", "[0, 0, 1e-5, 1e-4]");
    let rod = Rod::from_toml_str(&ok).unwrap();
    assert_eq!(
        rod.stiffness_parameter_names(),
        ["twist", "bend_y", "bend_z[0]", "bend_z[1]"]
    );
    // Round trip through the file.
    assert_eq!(Rod::from_toml_str(&rod.to_toml_string()).unwrap(), rod);
    // A NaN wrench is rejected and the buffers are left alone.
    let sources = Sources::wrench_sigma([1e-3; 6]);
    let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 8, &sources, SigmaPointSettings::default()).unwrap();
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    assert!(
        est.estimate(
            &BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]),
            &mut shape,
            &mut cov
        )
        .is_err()
    );
    assert_eq!(cov, ShapeCovariance::new(8));
    let _ = Profile::Uniform(1.0);
}
