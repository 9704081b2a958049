//! Hard cases, determinism: the same input gives bit-identical output across
//! estimator instances, repeated calls, processes, and between the daemon's
//! published shapes (recorded JSON, numbers written with `{:?}`, which round-trips
//! f64 exactly) and `rodshape shape` given the same wrench.

use crate::common;

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use common::{anisotropic_rod, curved_rod, heavy_rod, tapered_rod};
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::recording::Recorder;
use rodshape::scene::Scene;
use rodshape::{BaseWrench, Estimator, RodShape, Scheme};

fn bits(s: &RodShape) -> Vec<u64> {
    s.positions
        .iter()
        .flat_map(|p| p.to_array())
        .chain(s.rotations.iter().flat_map(|r| r.to_cols_array()))
        .map(f64::to_bits)
        .collect()
}

#[test]
fn same_wrench_same_bits_across_instances_and_calls() {
    let wrenches = [
        [0.0, 2.0, 0.5, 0.1, 0.3, 0.0],
        [-3.0, 0.1, -0.2, 0.7, -0.4, 2.0],
        [1e-12, 0.0, 0.0, 0.0, 0.0, 1e-12],
    ];
    for rod in [anisotropic_rod(), heavy_rod(), curved_rod(), tapered_rod()] {
        for scheme in Scheme::ALL {
            let mut a = Estimator::new(&rod, scheme, 24).unwrap();
            let mut first = Vec::new();
            for w in wrenches {
                let mut s = a.new_shape();
                a.estimate(&BaseWrench::from_array(w), &mut s).unwrap();
                first.push(bits(&s));
            }
            // Again on the same instance, interleaved in another order, and on a fresh one.
            let mut b = Estimator::new(&rod, scheme, 24).unwrap();
            for (i, w) in wrenches.iter().enumerate().rev() {
                for est in [&mut a, &mut b] {
                    let mut s = est.new_shape();
                    est.estimate(&BaseWrench::from_array(*w), &mut s).unwrap();
                    assert_eq!(bits(&s), first[i], "{scheme}: wrench {w:?} not reproduced");
                }
            }
        }
    }
}

fn rodshape_shape(wrench: &[f64; 6], scheme: Scheme, segments: usize) -> (Vec<u8>, serde_json::Value) {
    let rod = format!("{}/calib/example-rod.toml", env!("CARGO_MANIFEST_DIR"));
    let text = wrench.iter().map(|v| format!("{v:?}")).collect::<Vec<_>>().join(",");
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["shape", "--rod", &rod, "--wrench", &text, "--scheme", scheme.name()])
        .args(["--segments", &segments.to_string()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc = serde_json::from_slice(&out.stdout).unwrap();
    (out.stdout, doc)
}

#[test]
fn rodshape_shape_is_bit_identical_across_processes() {
    for scheme in Scheme::ALL {
        let w = [0.1, 1.0, -0.3, 0.05, 0.2, 0.5];
        let (a, _) = rodshape_shape(&w, scheme, 20);
        let (b, _) = rodshape_shape(&w, scheme, 20);
        assert_eq!(a, b, "{scheme}: two runs printed different bytes");
    }
}

#[test]
fn the_daemons_published_shapes_are_rodshape_shapes_bit_for_bit() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-sine.toml");
    let scene = Scene::from_file(&path).unwrap();
    let rod = scene.rod.clone();
    let source = SimSource::new(scene, "bota-sine".into()).unwrap();
    let dir = std::env::temp_dir().join(format!("rodshape-hard-det-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("run.jsonl");
    let (scheme, segments) = (Scheme::ChainMid, 24);
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(400)),
        ..DaemonConfig::pinned(scheme, segments, 625_000.0)
    };
    let recorder = Recorder::create(&record, &rod.to_toml_string(), 625_000.0, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    assert!(summary.estimated > 10, "{summary}");
    let text = std::fs::read_to_string(&record).unwrap();
    let shapes: Vec<serde_json::Value> = text
        .lines()
        .filter(|l| l.starts_with("{\"type\":\"shape\""))
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // A spread of samples along the run (each is one process start of `rodshape shape`).
    let picks: Vec<usize> = (0..6).map(|i| i * (shapes.len() - 1) / 5).collect();
    for i in picks {
        let v = &shapes[i];
        let w: [f64; 6] = std::array::from_fn(|j| v["wrench"][j].as_f64().unwrap());
        let (_, doc) = rodshape_shape(&w, scheme, segments);
        let published = v["positions"].as_array().unwrap();
        let printed = doc["positions"].as_array().unwrap();
        assert_eq!(published.len(), segments + 1);
        assert_eq!(published.len(), printed.len());
        for (k, (p, q)) in published.iter().zip(printed).enumerate() {
            for c in 0..3 {
                let (a, b) = (p[c].as_f64().unwrap(), q[c].as_f64().unwrap());
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "sample {i}, point {k}[{c}]: daemon {a:?}, shape {b:?}"
                );
            }
        }
        // The tip frame too.
        for r in 0..3 {
            for c in 0..3 {
                let a = v["tip"]["rotation"][r][c].as_f64().unwrap();
                let b = doc["tip"]["rotation"][r][c].as_f64().unwrap();
                assert_eq!(a.to_bits(), b.to_bits(), "sample {i}, tip rotation [{r}][{c}]");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
