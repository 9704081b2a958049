//! The covariance of an actuated rod (docs/MODEL.md, "Uncertainty": how actuation enters):
//! the sensitivity passes run the actuated law, and the actuators' values are a source of
//! noise (`--actuation-sigma`). Against independent references: the closed-form arc of one
//! tendon (d tip / d tau by hand), a central finite difference of the actuated shape in each
//! value, and a Monte Carlo of the estimator with sampled wrench and actuation noise; the
//! command line's errors for bad sigmas; the daemon with `--uncertainty --actuation`
//! giving finite covariances without allocating on its estimating thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use glam::{DMat3, DVec3};
use rodshape::daemon::actuation::{ActuationSpec, ActuationStream};
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, UncertaintyConfig};
use rodshape::output::Clock;
use rodshape::recording::Recorder;
use rodshape::rng::Rng;
use rodshape::rod::Actuator;
use rodshape::scene::Scene;
use rodshape::uncertainty::{CovarianceEstimator, Method, SensitivityEstimator, Sources};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

use crate::common::{ScratchDir, json_vec3, rodshape};
use crate::daemon_actuation::{keep_sending, replays_bit_for_bit, scene_text, shape_lines};
use crate::watched_alloc::{self, Watch};

/// The backbone of tests/it/actuation.rs (0.2 m, EI_y 0.1, EI_z 0.14 N·m²).
fn backbone() -> Rod {
    Rod::uniform(0.2, [0.05, 0.1, 0.14]).unwrap()
}

/// A 3-D case: two tendons off both axes, a chamber over the rod's outer half, a 3-D base
/// wrench, and the values.
fn mixed() -> (Rod, BaseWrench, Vec<f64>) {
    let chamber = Actuator {
        from: Some(0.08),
        ..Actuator::chamber("c1", [0.05, -0.1, 0.3])
    };
    let rod = backbone()
        .with_actuator(Actuator::tendon("t1", [0.006, 0.002]))
        .unwrap()
        .with_actuator(Actuator::tendon("t2", [-0.003, -0.005]))
        .unwrap()
        .with_actuator(chamber)
        .unwrap();
    let w = BaseWrench::from_array([0.3, 0.4, -0.2, 0.02, -0.03, 0.05]);
    (rod, w, vec![12.0, 7.0, 2.0])
}

/// The covariance's tip block and its rotation for `sources` at this sample.
fn covariance(
    rod: &Rod,
    scheme: Scheme,
    segments: usize,
    sources: &Sources,
    method: Method,
    (w, values): (&BaseWrench, &[f64]),
) -> (DMat3, DMat3, f64) {
    let mut est = CovarianceEstimator::new(rod, scheme, segments, sources, method).unwrap();
    let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
    est.estimate_actuated(w, None, values, &mut shape, &mut cov).unwrap();
    assert!(cov.is_finite());
    // The shape is the plain estimator's, bit for bit.
    let mut plain = Estimator::new(rod, scheme, segments).unwrap();
    let mut want = plain.new_shape();
    plain.estimate_actuated(w, None, values, &mut want).unwrap();
    assert_eq!(shape.positions, want.positions, "{scheme}");
    (cov.tip_position(), cov.tip_rotation, cov.tip_sigma())
}

/// `|a - b|_F / |b|_F`.
fn relative(a: &DMat3, b: &DMat3) -> f64 {
    let d: f64 = (*a - *b).to_cols_array().iter().map(|x| x * x).sum();
    let n: f64 = b.to_cols_array().iter().map(|x| x * x).sum();
    (d / n).sqrt()
}

fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

fn outer(t: DVec3) -> DMat3 {
    DMat3::from_cols(t * t.x, t * t.y, t * t.z)
}

#[test]
fn one_tendon_s_noise_gives_the_closed_form_arc_s_tip_sigma() {
    // One tendon at y = r pulled with tau, nothing touching the rod: the arc of curvature
    // k = tau r / EI_z, tip (sin kL, 1 - cos kL, 0) / k. Its derivative in tau by hand:
    // d tip / d k times r / EI_z; the tip's covariance sigma² t t^T.
    let (r, ei, length, tau, sigma) = (0.005, 0.14, 0.2, 10.0, 0.5);
    let rod = backbone().with_actuator(Actuator::tendon("t1", [r, 0.0])).unwrap();
    let k = tau * r / ei;
    let (s, c) = (k * length).sin_cos();
    let dtip_dk = DVec3::new(length * c / k - s / (k * k), length * s / k - (1.0 - c) / (k * k), 0.0);
    let t = dtip_dk * (r / ei);
    let want = outer(t) * (sigma * sigma);
    let sources = Sources::default().with_actuation_sigma(Some(vec![sigma]));
    let zero = BaseWrench::from_array([0.0; 6]);
    // Each scheme at its order (the chains first order, chain-mid second: 256 links; the
    // integrators 64 steps; magnus4-f32's sensitivities are its f64 jets').
    for scheme in Scheme::ALL {
        let (segments, tol) = match scheme {
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => (256, 1e-2),
            Scheme::ChainMid => (256, 1e-5),
            _ => (64, 1e-7),
        };
        let (tip, _, tip_sigma) = covariance(&rod, scheme, segments, &sources, Method::Linear, (&zero, &[tau]));
        let e = relative(&tip, &want);
        eprintln!(
            "{scheme}/{segments}: tip sigma {tip_sigma:.6e} m (closed form {:.6e}), {e:.1e}",
            sigma * t.length()
        );
        assert!(e < tol, "{scheme}: {e:e}\n{tip}\n{want}");
    }
    // The sigma points see the same arc to second order in sigma / tau.
    let (tip, _, _) = covariance(&rod, Scheme::Rk4, 64, &sources, Method::SigmaPoint, (&zero, &[tau]));
    assert!(relative(&tip, &want) < 1e-3, "sigma-point: {tip}\n{want}");
}

#[test]
fn each_value_s_sensitivity_is_the_central_difference_of_the_actuated_shape() {
    let (rod, w, values) = mixed();
    let cosserat = rod
        .clone()
        .with_extension(
            Some(rodshape::rod::Profile::Uniform(400.0)),
            Some(rodshape::rod::Profile::Uniform(150.0)),
            Some(rodshape::rod::Profile::Uniform(200.0)),
        )
        .unwrap();
    let sigma = [0.4, 0.3, 0.2];
    for (name, rod) in [("kirchhoff", &rod), ("cosserat", &cosserat)] {
        for scheme in Scheme::ALL {
            if scheme == Scheme::Magnus4F32 {
                continue; // f32: a difference quotient in f32 says little
            }
            let segments = 16;
            // The Jacobian's actuation columns (unit directions: after the wrench's six and
            // the stiffness's three).
            let mut jac = SensitivityEstimator::new(rod, scheme, segments).unwrap();
            let (mut shape, mut sens) = (jac.new_shape(), jac.new_sensitivities());
            jac.estimate_actuated(&w, None, &values, &mut shape, &mut sens).unwrap();
            assert_eq!(sens.directions(), 12);
            let mut plain = Estimator::new(rod, scheme, segments).unwrap();
            let mut moved = plain.new_shape();
            let mut tip_at = |v: &[f64]| {
                plain.estimate_actuated(&w, None, v, &mut moved).unwrap();
                moved.tip()
            };
            let mut want = DMat3::ZERO;
            for (i, s) in sigma.iter().enumerate() {
                let h = 1e-4 * values[i];
                let (mut up, mut down) = (values.clone(), values.clone());
                up[i] += h;
                down[i] -= h;
                let d = (tip_at(&up) - tip_at(&down)) / (2.0 * h);
                let got = sens.position(segments, 9 + i);
                let e = (got - d).length() / d.length();
                assert!(e < 1e-6, "{name} {scheme}: value {i}: {got} vs {d}: {e:e}");
                want += outer(d) * (s * s);
            }
            // The covariance's actuation part alone: sum sigma_i² d_i d_i^T.
            let sources = Sources::default().with_actuation_sigma(Some(sigma.to_vec()));
            let (tip, _, _) = covariance(rod, scheme, segments, &sources, Method::Linear, (&w, &values));
            let e = relative(&tip, &want);
            assert!(e < 1e-6, "{name} {scheme}: {e:e}\n{tip}\n{want}");
        }
    }
}

#[test]
fn the_covariance_of_an_actuated_rod_matches_a_monte_carlo_of_the_estimator() {
    let (rod, w, values) = mixed();
    let wrench_sigma = [0.02, 0.02, 0.02, 2e-3, 2e-3, 2e-3];
    let actuation_sigma = vec![0.3, 0.2, 0.1];
    let sources = Sources::wrench_sigma(wrench_sigma).with_actuation_sigma(Some(actuation_sigma.clone()));
    let (scheme, segments) = (Scheme::Rk4, 16);
    let (linear, linear_rot, _) = covariance(&rod, scheme, segments, &sources, Method::Linear, (&w, &values));
    let (sigma_point, _, _) = covariance(&rod, scheme, segments, &sources, Method::SigmaPoint, (&w, &values));
    // The wrench's part alone is smaller than the whole: actuation noise counts.
    let wrench_only = covariance(
        &rod,
        scheme,
        segments,
        &Sources::wrench_sigma(wrench_sigma),
        Method::Linear,
        (&w, &values),
    )
    .0;
    assert!(linear.determinant() > 1.5 * wrench_only.determinant());
    let mut est = Estimator::new(&rod, scheme, segments).unwrap();
    let mut shape = est.new_shape();
    let mut rng = Rng::new(26);
    let n = 20_000;
    let (mut sum, mut sum2) = (DVec3::ZERO, DMat3::ZERO);
    let mut v = values.clone();
    for _ in 0..n {
        let ws = BaseWrench::from_array(std::array::from_fn(|i| {
            w.to_array()[i] + wrench_sigma[i] * rng.normal()
        }));
        for (i, x) in v.iter_mut().enumerate() {
            *x = values[i] + actuation_sigma[i] * rng.normal();
        }
        est.estimate_actuated(&ws, None, &v, &mut shape).unwrap();
        let p = shape.tip();
        sum += p;
        sum2 += outer(p);
    }
    let mean = sum / n as f64;
    let monte_carlo = (sum2 - outer(mean) * n as f64) / (n - 1) as f64;
    // 20 000 draws: about 1 % of sampling error on each variance.
    for (what, cov) in [("linear", &linear), ("sigma-point", &sigma_point)] {
        let e = relative(cov, &monte_carlo);
        eprintln!("{what}: tip covariance {e:.2e} from the Monte Carlo");
        assert!(e < 0.04, "{what}: {e:e}\n{cov}\n{monte_carlo}");
        let (a, b) = (trace(cov).sqrt(), trace(&monte_carlo).sqrt());
        assert!((a / b - 1.0).abs() < 0.02, "{what}: rms tip {a:e} vs {b:e}");
    }
    assert!(linear_rot.is_finite() && trace(&linear_rot) > 0.0);
}

#[test]
fn bad_actuation_sigmas_are_errors_naming_the_flag() {
    let shape = |rod: &str, extra: &[&str]| {
        let out = rodshape()
            .args(["shape", "--rod", rod, "--wrench", "0,0.1,0,0,0,0"])
            .args(extra)
            .output()
            .unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    for (sigma, says) in [
        ("-0.1", "t_y: -0.1 is not a standard deviation"),
        ("0.1,NaN,0.1", "t_z: NaN is not a standard deviation"),
        ("0.1,0.1", "2 values for 3 actuators"),
    ] {
        let (ok, text) = shape(
            "calib/tendon-rod.toml",
            &["--actuation", "1,2,0", "--actuation-sigma", sigma],
        );
        assert!(!ok, "{sigma}: {text}");
        assert!(text.contains(&format!("--actuation-sigma {sigma}")), "{text}");
        assert!(text.contains(says), "{sigma}: {text}");
    }
    let (ok, text) = shape("calib/example-rod.toml", &["--actuation-sigma", "0.1"]);
    assert!(
        !ok && text.contains("--actuation-sigma 0.1") && text.contains("no [[actuator]] tables"),
        "{text}"
    );
    // Good ones: one number for all, the covariance's sources say actuation.
    let out = rodshape()
        .args(["shape", "--rod", "calib/tendon-rod.toml", "--wrench", "0,0,0,0,0,0"])
        .args(["--actuation", "10,0,1", "--actuation-sigma", "0.2"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let u = &json["uncertainty"];
    assert_eq!(u["sources"], serde_json::json!(["actuation"]), "{json}");
    let sigma = json["tip"]["sigma"].as_f64().or_else(|| u["tip_sigma"].as_f64());
    assert!(sigma.is_some_and(|s| s > 0.0 && s.is_finite()), "{json}");
}

/// A recorded line of a run with wrench and actuation noise: a finite, non-zero tip sigma
/// from both sources.
fn check_covariance(l: &serde_json::Value) {
    let sigma = l["tip"]["sigma"].as_f64().unwrap();
    assert!(sigma.is_finite() && sigma > 0.0, "{l}");
    assert_eq!(
        l["uncertainty"]["sources"],
        serde_json::json!(["wrench", "actuation"]),
        "{l}"
    );
}

/// This file's watch on the estimating thread of its run.
static WATCH: Watch = Watch::new();

#[test]
fn the_daemon_gives_an_actuated_rod_s_covariance_without_allocating() {
    let dir = ScratchDir::new("rodshape-actuated-covariance");
    let scene = Scene::from_toml_str(&scene_text(), &dir).unwrap();
    let rod = scene.rod.clone();
    let stream = ActuationStream::udp(ActuationSpec::parse("udp://127.0.0.1:0").unwrap(), &rod).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let sender = keep_sending(stream.udp_address().unwrap(), Arc::clone(&stop), |i| (5 + i % 7) as f64);
    let clock = Clock::new();
    let record = dir.join("covariance.jsonl");
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        Recorder::create(&record, &rod.to_toml_string(), 625_000.0, clock).unwrap(),
    )];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(1)),
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let uncertainty = UncertaintyConfig {
        sources: Sources::wrench_sigma([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4])
            .with_actuation_sigma(Some(vec![0.2, 0.2, 0.1])),
        method: Method::Linear,
        max_tip_sigma: 0.05 * rod.length,
    };
    let source = SimSource::new(scene, "tendon".into()).unwrap();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_uncertainty(Some(uncertainty))
        .with_actuation(Some(stream))
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    stop.store(true, Ordering::Release);
    sender.join().unwrap();
    assert!(WATCH.saw_threads_end());
    let counts = summary.actuation.unwrap().counts;
    assert!(summary.estimated > 500 && counts.accepted > 100, "{summary}");
    let lines = shape_lines(&record);
    let actuated: Vec<_> = lines.iter().filter(|l| l["actuation"][1] == 1.5).collect();
    assert!(actuated.len() > 100, "{} of {}", actuated.len(), lines.len());
    for l in &actuated {
        check_covariance(l);
        let covs = l["position_covariances"].as_array().unwrap();
        assert_eq!(covs.len(), 17);
        assert!(json_vec3(&l["tip"]["position"]).is_finite());
    }
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated; {summary}");
}

#[test]
fn run_with_uncertainty_and_live_actuation_records_finite_covariances() {
    let dir = ScratchDir::new("rodshape-actuated-covariance-cli");
    let scene = dir.join("tendon-scene.toml");
    std::fs::write(&scene, scene_text()).unwrap();
    let record = dir.join("run.jsonl");
    let run = || {
        let mut c = rodshape();
        c.arg("run").arg("--sensor").arg(format!("sim:{}", scene.display()));
        c
    };
    let out = run()
        .args(["--scheme", "rk4", "--segments", "16", "--format", "none"])
        .args(["--actuation", "udp://127.0.0.1:0"])
        .args([
            "--wrench-sigma",
            "1e-3,1e-3,1e-3,1e-4,1e-4,1e-4",
            "--actuation-sigma",
            "0.2",
        ])
        .arg("--record")
        .arg(&record)
        .args(["--duration", "0.5"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    let lines = shape_lines(&record);
    assert!(lines.len() > 100, "{text}");
    // No values came: every tendon at 0 N, whose tension's noise still bends the rod.
    lines.iter().for_each(check_covariance);
    // The shapes are the actuated estimator's: replayed bit for bit with the recorded values.
    replays_bit_for_bit(&record, lines.len());
    // Without --actuation the values' noise has nothing to be the noise of.
    let out = run()
        .args(["--actuation-sigma", "0.2", "--duration", "0.2"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && text.contains("--actuation-sigma needs --actuation"),
        "{text}"
    );
}
