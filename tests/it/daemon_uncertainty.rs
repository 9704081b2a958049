//! `rodshape run --uncertainty` through the library, by either method: every JSON line
//! carries the covariance the linear (or sigma-point) estimator gives for its wrench,
//! `tip_sigma` and the `unobservable` flag follow docs/limits.md (a rod under strong
//! tension), and the estimating thread allocates nothing with the covariance on.

use std::io::Write;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, UncertaintyConfig};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::Scene;
use rodshape::uncertainty::{CovarianceEstimator, Method, Sources};
use rodshape::{BaseWrench, Scheme};

use crate::watched_alloc;
use watched_alloc::Watch;

/// This file's watch on the estimating threads of its runs.
static WATCH: Watch = Watch::new();

/// A writer into shared memory (the JSON lines sink's stdout).
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Write for Shared {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Sensor noise, N and N·m (1 sigma, base frame).
const SIGMA: [f64; 6] = [0.01, 0.01, 0.01, 0.01, 0.01, 0.01];

/// Runs the example rod under a constant tip load for 0.4 s with uncertainty on; the lines.
fn run(force: [f64; 3], method: Method) -> (Vec<serde_json::Value>, rodshape::daemon::Summary) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let text = format!(
        "rod = \"../example-rod.toml\"\n[sensor]\nprotocol = \"bota\"\nsinc = 64\n[load]\nkind = \"constant\"\nforce = {force:?}\n"
    );
    let scene = Scene::from_toml_str(&text, &dir).unwrap();
    let rod = scene.rod.clone();
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(400)),
        ..DaemonConfig::pinned(Scheme::Rk4, 64, 1e9)
    };
    let uncertainty = UncertaintyConfig {
        sources: Sources::wrench_sigma(SIGMA),
        method,
        max_tip_sigma: 0.05 * rod.length,
    };
    let out = Shared::default();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(JsonLines::new(out.clone(), Clock::new()))];
    let source = SimSource::new(scene, "constant".into()).unwrap();
    // Every run's estimating thread is watched.
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_uncertainty(Some(uncertainty))
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
    let lines = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    (lines, summary)
}

fn matrix(v: &serde_json::Value) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| v[i][j].as_f64().unwrap()))
}

/// Both methods, each line against the same method's estimator on its wrench.
#[test]
fn json_lines_carry_the_covariance_and_unobservable_follows_tension() {
    for method in Method::ALL {
        lines_of(method);
    }
    // Neither method's runs allocated on their estimating thread.
    assert!(WATCH.saw_threads_end());
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated");
}

fn lines_of(method: Method) {
    let rod = rodshape::Rod::from_toml_str(include_str!("../../calib/example-rod.toml")).unwrap();
    let mut reference = CovarianceEstimator::new(&rod, Scheme::Rk4, 64, &Sources::wrench_sigma(SIGMA), method).unwrap();
    let (mut shape, mut cov) = (reference.new_shape(), reference.new_covariance());

    // A sideways push: observable, every line with its covariance.
    let (lines, summary) = run([0.0, 0.5, 0.0], method);
    assert!(
        lines.len() > 100 && summary.estimated == lines.len() as u64,
        "{summary}"
    );
    assert_eq!(summary.unobservable, 0, "{summary}");
    for l in lines.iter().step_by(37) {
        assert_eq!(l["uncertainty"]["method"], method.name());
        assert_eq!(l["uncertainty"]["sources"], serde_json::json!(["wrench"]));
        let w: [f64; 6] = std::array::from_fn(|i| l["wrench"][i].as_f64().unwrap());
        reference
            .estimate(&BaseWrench::from_array(w), &mut shape, &mut cov)
            .unwrap();
        // The same computation on this wrench: bit for bit through the JSON.
        let covs = l["position_covariances"].as_array().unwrap();
        assert_eq!(covs.len(), 65);
        for (c, want) in covs.iter().zip(&cov.positions) {
            let got: Vec<f64> = c.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert_eq!(got, rodshape::uncertainty::rows(want).to_vec());
        }
        let tip = matrix(&l["tip"]["position_covariance"]);
        assert_eq!(
            tip,
            matrix(&serde_json::json!([
                cov.tip_position().row(0).to_array(),
                cov.tip_position().row(1).to_array(),
                cov.tip_position().row(2).to_array()
            ]))
        );
        let rot = matrix(&l["tip"]["rotation_covariance"]);
        assert_eq!(rot[2][2], cov.tip_rotation.z_axis.z);
        assert_eq!(l["tip"]["sigma"].as_f64().unwrap(), cov.tip_sigma());
        assert!(!l["flags"].as_array().unwrap().iter().any(|f| f == "unobservable"));
    }
    let sigma = lines[0]["tip"]["sigma"].as_f64().unwrap();
    eprintln!("{}: sideways push: tip_sigma {sigma:.3e} m", method.name());

    // Tension, P L²/EI = 40 (EI = 1, L = 1): docs/limits.md: a base-moment error moves
    // the tip by (cosh(sqrt(P/EI) L) - 1)/P per N·m, 6.9 m per N·m here, so 10 mN·m of
    // noise puts tip_sigma past 0.05 L: every sample is flagged. (At P L²/EI = 170 the
    // scene's own tip-load solve no longer finds the straight rod: that is how
    // unobservable it is.)
    let (lines, summary) = run([40.0, 0.01, 0.0], method);
    assert!(lines.len() > 100, "{summary}");
    assert_eq!(summary.unobservable, lines.len() as u64, "{summary}");
    let sigma = lines[0]["tip"]["sigma"].as_f64().unwrap();
    let want = ((40.0f64).sqrt().cosh() - 1.0) / 40.0 * SIGMA[5];
    eprintln!(
        "{}: tension P L²/EI = 40: tip_sigma {sigma:.4e} m (closed form {want:.4e}); {summary}",
        method.name()
    );
    match method {
        // The linearisation is the closed form's derivative. The lateral base force's
        // 10 mN of noise adds `(sinh(k L)/k - L)/P` per N in quadrature (k = sqrt(P/EI)):
        // together the linear tip_sigma, to rk4/64's discretisation.
        Method::Linear => {
            let k = 40.0f64.sqrt();
            let per_force = ((k.sinh() / k - 1.0) / 40.0) * SIGMA[1];
            let full = want.hypot(per_force);
            eprintln!("linear: closed form with the force's noise {full:.4e} m");
            assert!((sigma / full - 1.0).abs() < 1e-3, "{sigma} vs {full}");
        }
        // The sigma points sit at sqrt(6) sigma (0.17 m of tip motion), where the map is
        // no longer linear: 6% below the closed form (tests/it/uncertainty.rs checks it
        // linear at 1 mN·m).
        Method::SigmaPoint => assert!(sigma < want && sigma > 0.9 * want, "{sigma} vs {want}"),
    }
    assert!(
        lines
            .iter()
            .all(|l| l["flags"].as_array().unwrap().iter().any(|f| f == "unobservable"))
    );
    assert!(summary.to_string().contains("unobservable"), "{summary}");
}

#[test]
fn bad_uncertainty_configurations_are_refused() {
    let rod = rodshape::Rod::from_toml_str(include_str!("../../calib/example-rod.toml")).unwrap();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let scene = Scene::from_file(&dir.join("bota-sine.toml")).unwrap();
    for (sources, max, what) in [
        (Sources::default(), 0.05, "uncertainty.sources"),
        (Sources::wrench_sigma(SIGMA), 0.0, "max_tip_sigma"),
        (Sources::wrench_sigma(SIGMA), f64::NAN, "max_tip_sigma"),
    ] {
        let e = Daemon::new(DaemonConfig::pinned(Scheme::Rk4, 16, 1e9))
            .with_uncertainty(Some(UncertaintyConfig {
                sources,
                method: Method::Linear,
                max_tip_sigma: max,
            }))
            .with_sinks(Vec::new())
            .run(
                &rod,
                Box::new(SimSource::new(scene.clone(), "sine".into()).unwrap()),
                Arc::new(AtomicBool::new(false)),
            )
            .unwrap_err();
        assert!(e.to_string().contains(what), "{e}");
    }
}
