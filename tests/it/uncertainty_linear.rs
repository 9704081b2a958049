//! The linearised covariance (`LinearEstimator`, `Method::Linear`) against independent
//! references: Monte Carlo through the adaptive reference integrator (10^4 perturbed
//! wrenches and stiffnesses), the closed form of a small-deflection Euler-Bernoulli
//! cantilever, and a large-deflection case where linearisation is off and the sigma
//! points closer, measured and printed.

use glam::{DMat3, DVec3};
use rodshape::covariance::diagonal;
use rodshape::rng::Rng;
use rodshape::uncertainty::{CovarianceEstimator, LinearEstimator, Method, Sources, UncertaintyError};
use rodshape::{BaseWrench, Rod, Scheme};

use crate::uncertainty_support;
use uncertainty_support::*;

/// Euler-Bernoulli, small deflection, in base-wrench terms (tests/it/uncertainty.rs has the
/// derivation): `y(s) = (m_z s²/2 - f_y s³/6) / EI_z`, `z(s) = -(m_y s²/2 + f_z s³/6) / EI_y`
/// (for a tip load `(f, m)`: `f L³/3EI + m L²/2EI`); the tip rotation vector
/// `(m_x L / GJ, (m_y L + f_z L²/2) / EI_y, (m_z L - f_y L²/2) / EI_z)`. At zero wrench
/// the linearisation is the linear theory itself, so every scheme meets it to its
/// discretisation error (rk4 and the body-frame schemes integrate the cubic exactly;
/// rk4's covariance to its f32 lane pass's round-off).
#[test]
fn small_deflection_cantilever_matches_euler_bernoulli_for_every_scheme() {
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
    for scheme in Scheme::ALL {
        let mut est = LinearEstimator::new(&rod, scheme, segments, &sources).unwrap();
        assert_eq!((est.passes(), est.directions()), (2, 6));
        let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
        est.estimate(&BaseWrench::ZERO, &mut shape, &mut cov).unwrap();
        let tol = match scheme {
            // rk4's covariance comes from its f32 lane pass (about 2e-7 here; the test
            // below holds it to the f64 jet pass).
            Scheme::Rk4 => 1e-6,
            Scheme::Rk4Quat | Scheme::Rk6 | Scheme::Magnus4 | Scheme::Magnus4F32 => 1e-9,
            Scheme::ChainMid => 4.0 / (segments * segments) as f64,
            _ => 8.0 / segments as f64,
        };
        let first_order = matches!(scheme, Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan);
        let mut worst: f64 = 0.0;
        // The first-order chains are compared at the tip (near the base their O(1/n)
        // error is of the size of the s³ deflection itself).
        let from = if first_order { segments } else { 1 };
        for (i, c) in cov.positions.iter().enumerate().skip(from) {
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
        assert!(
            worst < tol && rot < tol,
            "{scheme}: {worst:e} {rot:e} (tolerance {tol:e})"
        );
        // The base is clamped: exactly zero.
        assert_eq!(cov.positions[0], DMat3::ZERO);
    }
}

/// `rk4`'s covariance comes from its f32 lane pass (eight directions a pass, on a tape
/// the kernel records in f32, the seeds scaled to their largest): against the f64 jet
/// pass of the same map on every rod kind, with 1, 5 and 16 steps, fused and portable,
/// the wrench alone (one pass) and with the stiffness (two to four passes), under the
/// rod file's and a sample's own gravity, and with the noise scaled by 1e-30 and 1e30:
/// every point's position covariance and the tip's rotation covariance within 2e-6
/// (Frobenius, relative to the f64 one's).
#[test]
fn rk4_f32_covariance_matches_the_f64_jet_pass() {
    let w = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    let mut rng = Rng::new(7);
    let sigma_w = correlated([1e-2, 1e-2, 1e-2, 1e-3, 1e-3, 1e-3], &mut rng);
    let scaled = |s: f64| sigma_w.map(|r| r.map(|x| x * s * s));
    let mut worst: f64 = 0.0;
    for (name, rod) in rods() {
        let k = rod.stiffness_parameters();
        let stiffness: Vec<Vec<f64>> = (0..k.len())
            .map(|i| {
                (0..k.len())
                    .map(|j| if i == j { (0.01 * k[i]).powi(2) } else { 0.0 })
                    .collect()
            })
            .collect();
        let cases = [
            ("wrench", Some(sigma_w), None),
            ("wrench+stiffness", Some(sigma_w), Some(stiffness)),
            ("wrench x 1e-30", Some(scaled(1e-30)), None),
            ("wrench x 1e30", Some(scaled(1e30)), None),
        ];
        for (what, wrench, stiffness) in cases {
            let sources = Sources {
                wrench,
                stiffness,
                actuation: None,
            };
            for segments in [1, 5, 16] {
                for fused in [true, false] {
                    let build = |jets: bool| {
                        let e = LinearEstimator::new(&rod, Scheme::Rk4, segments, &sources).unwrap();
                        let e = if jets { e.with_jets() } else { e };
                        if fused { e } else { e.portable() }
                    };
                    let (mut lanes, mut jets) = (build(false), build(true));
                    for gravity in gravities(&rod) {
                        let (mut s1, mut c1) = (lanes.new_shape(), lanes.new_covariance());
                        let (mut s2, mut c2) = (jets.new_shape(), jets.new_covariance());
                        match gravity {
                            Some(g) => {
                                lanes.estimate_with_gravity(&w, g, &mut s1, &mut c1).unwrap();
                                jets.estimate_with_gravity(&w, g, &mut s2, &mut c2).unwrap();
                            }
                            None => {
                                lanes.estimate(&w, &mut s1, &mut c1).unwrap();
                                jets.estimate(&w, &mut s2, &mut c2).unwrap();
                            }
                        }
                        assert_eq!(s1, s2, "{name}: the shape is the plain estimator's either way");
                        assert_eq!(c1.positions[0], DMat3::ZERO, "the clamped base");
                        let mut e = relative(&c1.tip_rotation, &c2.tip_rotation);
                        for (a, b) in c1.positions.iter().zip(&c2.positions).skip(1) {
                            e = e.max(relative(a, b));
                        }
                        worst = worst.max(e);
                        assert!(
                            e < 2e-6,
                            "{name} rk4/{segments} {what} fused {fused} gravity {gravity:?}: {e:.2e} from the f64 pass"
                        );
                    }
                }
            }
        }
    }
    eprintln!("rk4's f32 covariance against the f64 jet pass: worst {worst:.2e} (relative Frobenius)");
}

/// 10^4 perturbed wrenches and stiffnesses through the reference integrator: the sample
/// covariance of the tip matches the linearised one within 5% (Frobenius, relative) at
/// small noise, for rk4/16 and magnus4/10 (the schemes at 1e-6 L).
#[test]
fn linear_covariance_matches_monte_carlo_through_the_reference() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let w0 = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    let mut rng = Rng::new(1516);
    let sigma_w = correlated([0.01, 0.01, 0.01, 0.002, 0.002, 0.002], &mut rng);
    let sigma_k = [0.007, 0.01, 0.015]; // 1% of each stiffness
    let cov_k: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| if i == j { sigma_k[i] * sigma_k[i] } else { 0.0 })
                .collect()
        })
        .collect();
    let sources = Sources {
        wrench: Some(sigma_w),
        stiffness: Some(cov_k),
        actuation: None,
    };
    let mut estimates = Vec::new();
    for (scheme, segments) in [(Scheme::Rk4, 16), (Scheme::Magnus4, 10)] {
        let mut est = LinearEstimator::new(&rod, scheme, segments, &sources).unwrap();
        assert_eq!(est.directions(), 9);
        let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
        est.estimate(&w0, &mut shape, &mut cov).unwrap();
        estimates.push((scheme, shape, cov));
    }
    let chol = cholesky(&sigma_w);
    let samples = 10_000;
    let (mut tips, mut rots) = (Vec::with_capacity(samples), Vec::with_capacity(samples));
    let k0 = rod.stiffness_parameters();
    let nominal_tip = estimates[0].1.tip_rotation();
    for _ in 0..samples {
        let z: [f64; 6] = std::array::from_fn(|_| gaussian(&mut rng));
        let w = w0.to_array();
        let w = BaseWrench::from_array(std::array::from_fn(|i| {
            w[i] + (0..=i).map(|k| chol[i][k] * z[k]).sum::<f64>()
        }));
        let k: Vec<f64> = k0
            .iter()
            .zip(sigma_k)
            .map(|(k, s)| k + s * gaussian(&mut rng))
            .collect();
        let (tip, rot) = reference_tip(&rod.with_stiffness_parameters(&k).unwrap(), &w, &nominal_tip);
        tips.push(tip);
        rots.push(rot);
    }
    let mc_tip = sample_covariance(&tips);
    let mc_rot = sample_covariance(&rots);
    for (scheme, _, cov) in &estimates {
        let e_tip = relative(&cov.tip_position(), &mc_tip);
        let e_rot = relative(&cov.tip_rotation, &mc_rot);
        eprintln!(
            "{scheme}: tip sigma {:.3e} m; linear tip position covariance within {:.2}% of Monte Carlo, rotation {:.2}%",
            cov.tip_sigma(),
            100.0 * e_tip,
            100.0 * e_rot
        );
        assert!(e_tip < 0.05 && e_rot < 0.05, "{scheme}: {e_tip} {e_rot}");
    }
}

/// Large noise on a large deflection: measured against Monte Carlo through the
/// reference, the linearisation is off by more than the sigma points (printed); at
/// small noise on the same wrench the two agree (the sigma points' second-order part vanishes).
#[test]
fn large_deflection_linear_is_off_and_sigma_points_closer() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let w0 = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 1.5]);
    let sd = [0.4, 0.4, 0.4, 0.3, 0.3, 0.3];
    let run = |method: Method, sd: [f64; 6]| {
        let sources = Sources::wrench_sigma(sd);
        let mut est = CovarianceEstimator::new(&rod, Scheme::Rk4, 64, &sources, method).unwrap();
        let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
        est.estimate(&w0, &mut shape, &mut cov).unwrap();
        (shape, cov)
    };
    let (shape, linear) = run(Method::Linear, sd);
    let (_, sigma_point) = run(Method::SigmaPoint, sd);
    let mut rng = Rng::new(7);
    let tips: Vec<DVec3> = (0..10_000)
        .map(|_| {
            let w = w0.to_array();
            let w = BaseWrench::from_array(std::array::from_fn(|i| w[i] + sd[i] * gaussian(&mut rng)));
            reference_tip(&rod, &w, &shape.tip_rotation()).0
        })
        .collect();
    let mc = sample_covariance(&tips);
    let e_sigma = relative(&sigma_point.tip_position(), &mc);
    let e_linear = relative(&linear.tip_position(), &mc);
    let between = relative(&linear.tip_position(), &sigma_point.tip_position());
    eprintln!(
        "large deflection (Monte Carlo tip sigma {:.3} m): sigma points {:.1}% from Monte Carlo, linear {:.1}%; \
         linear vs sigma points {:.1}%",
        largest_sd(&mc),
        100.0 * e_sigma,
        100.0 * e_linear,
        100.0 * between
    );
    assert!(e_sigma < e_linear, "{e_sigma} vs {e_linear}");
    // At 1/1000 of the noise the two methods agree to the sigma points' second-order part.
    let small = sd.map(|s| s * 1e-3);
    let (_, a) = run(Method::Linear, small);
    let (_, b) = run(Method::SigmaPoint, small);
    let close = relative(&a.tip_position(), &b.tip_position());
    eprintln!("same wrench, 1e-3 of the noise: linear vs sigma points {close:.2e}");
    assert!(close < 1e-4, "{close:e}");
}

fn largest_sd(c: &DMat3) -> f64 {
    rodshape::uncertainty::largest_eigenvalue(c).sqrt()
}

/// Bad covariances are refused naming their source, as for the sigma points.
#[test]
fn bad_covariances_are_refused_naming_the_source() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let mut w = diagonal([1e-3; 6]);
    w[0][1] = 5e-4; // not symmetric
    let e = LinearEstimator::new(
        &rod,
        Scheme::Rk4,
        8,
        &Sources {
            wrench: Some(w),
            stiffness: None,
            actuation: None,
        },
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
    let neg = vec![vec![1.0, 0.0, 0.0], vec![0.0, -1.0, 0.0], vec![0.0, 0.0, 1.0]];
    let e = LinearEstimator::new(
        &rod,
        Scheme::Rk4,
        8,
        &Sources {
            wrench: None,
            stiffness: Some(neg),
            actuation: None,
        },
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("stiffness covariance") && e.to_string().contains("semi-definite"),
        "{e}"
    );
}
