//! The daemon with the base's orientation (a fixed mounting, `DaemonConfig::gravity`,
//! `run --base-orientation`) and the `strain_limit` flag (`[section] max_strain`), on
//! simulated sensors in process.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::{DQuat, DVec3};
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, Summary};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::load::LoadProgram;
use rodshape::scene::{Effects, GravityEffect, Scene, SensorTable};
use rodshape::{Rod, Scheme};

fn heavy_rod() -> Rod {
    Rod::uniform(1.0, [0.7, 1.0, 1.0])
        .unwrap()
        .with_gravity(0.2, DVec3::new(0.0, 0.0, -9.81))
        .unwrap()
}

/// A scene whose truth has the weight along `g_base` (the base turned in the world).
fn scene(rod: &Rod, g_base: DVec3) -> Scene {
    let load = LoadProgram::Constant {
        force: [0.0, 0.3, 0.0],
        moment: [0.0; 3],
    };
    let effects = Effects {
        gravity: Some(GravityEffect {
            linear_density: Some(0.2),
            acceleration: Some(g_base.to_array()),
        }),
        ..Effects::default()
    };
    Scene::new(rod.clone(), SensorTable::default(), load, effects).unwrap()
}

fn run_for(rod: &Rod, scene: Scene, gravity: Option<DVec3>) -> Summary {
    let source = SimSource::new(scene, "turned".into()).unwrap();
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(500)),
        gravity,
        ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
    };
    Daemon::new(config)
        .run(rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap()
}

#[test]
fn a_turned_base_is_estimated_with_its_gravity() {
    let rod = heavy_rod();
    // The base turned 50 degrees about y and 20 about x in the world (world z up).
    let r = DQuat::from_rotation_y(50f64.to_radians()) * DQuat::from_rotation_x(20f64.to_radians());
    let g_base = r.inverse() * DVec3::new(0.0, 0.0, -9.81);
    let with = run_for(&rod, scene(&rod, g_base), Some(g_base));
    let without = run_for(&rod, scene(&rod, g_base), None);
    let (a, b) = (with.max_tip_deviation.unwrap(), without.max_tip_deviation.unwrap());
    eprintln!("tip from the truth: with the base's gravity {a:.1e} m, with the rod file's {b:.1e} m");
    assert!(with.estimated > 100 && a < 2e-6, "{a:e}");
    assert!(b > 1e-2, "{b:e}");
    // A massless rod cannot take a gravity vector: an error before the run.
    let light = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let source = SimSource::new(scene(&rod, g_base), "turned".into()).unwrap();
    let config = DaemonConfig {
        gravity: Some(g_base),
        ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
    };
    let e = Daemon::new(config)
        .run(&light, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap_err();
    assert!(e.to_string().contains("linear_density"), "{e}");
}

#[test]
fn surface_strain_past_max_strain_is_flagged() {
    let dir = std::env::temp_dir().join(format!("rodshape-daemon-strain-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 0.3 N at the tip of a 1 m rod of EI = 1: the base moment 0.3 N·m gives a surface
    // strain r M / EI = 3e-3 at r = 1 cm, over a limit of 2e-3 (and under 4e-3).
    for (limit, flagged) in [(2e-3, true), (4e-3, false)] {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0])
            .unwrap()
            .with_section(Some(0.01), Some(limit))
            .unwrap();
        let load = LoadProgram::Constant {
            force: [0.0, 0.3, 0.0],
            moment: [0.0; 3],
        };
        let scene = Scene::new(rod.clone(), SensorTable::default(), load, Effects::default()).unwrap();
        let out = dir.join(format!("strain-{limit}.jsonl"));
        let file = std::fs::File::create(&out).unwrap();
        let sinks: Vec<Box<dyn Sink>> = vec![Box::new(JsonLines::new(file, Clock::new()).named("file"))];
        let source = SimSource::new(scene, "strain".into()).unwrap();
        let config = DaemonConfig {
            duration: Some(Duration::from_millis(300)),
            ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
        };
        let s = Daemon::new(config)
            .with_sinks(sinks)
            .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        let text = std::fs::read_to_string(&out).unwrap();
        let lines: Vec<&str> = text.lines().filter(|l| l.contains("\"positions\"")).collect();
        assert!(lines.len() as u64 >= s.estimated.min(10) && !lines.is_empty(), "{s}");
        let with_flag = lines.iter().filter(|l| l.contains("strain_limit")).count();
        if flagged {
            assert_eq!(with_flag, lines.len(), "every estimate over the limit is flagged");
        } else {
            assert_eq!(with_flag, 0);
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn run_base_orientation_is_checked() {
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["run", "--duration", "0.3", "--format", "none", "--stats-every", "0"])
            .args(args)
            .output()
            .unwrap()
    };
    // The example rod has no mass.
    let o = run(&["--base-orientation", "1,0,0,0"]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no mass"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run(&["--base-orientation", "1,0,0"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("four finite numbers"));
    // A heavy rod, a quarter turn about y: the start line says the gravity it uses and
    // the rod's first bending frequency.
    let dir = std::env::temp_dir().join(format!("rodshape-daemon-orient-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rod = dir.join("heavy.toml");
    std::fs::write(&rod, heavy_rod().to_toml_string()).unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2.to_string();
    let o = run(&[
        "--rod",
        rod.to_str().unwrap(),
        "--base-orientation",
        &format!("{h},0,{h},0"),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("gravity in the base frame [9.81"), "{err}");
    assert!(err.contains("first bending frequency is 1.251 Hz"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A run with a fixed base orientation and a strain limit replays bit for bit: the
/// recording's header keeps the gravity, and the replay recomputes the strain flag.
#[test]
fn a_turned_and_strain_limited_run_replays_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("rodshape-daemon-orient-replay-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let rod = dir.join("heavy.toml");
    let heavy = heavy_rod().with_section(Some(0.01), Some(1e-3)).unwrap();
    std::fs::write(&rod, heavy.to_toml_string()).unwrap();
    let h = std::f64::consts::FRAC_1_SQRT_2.to_string();
    for ext in ["jsonl", "mcap"] {
        let record = dir.join(format!("turned.{ext}"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args([
                "run",
                "--duration",
                "0.6",
                "--format",
                "none",
                "--stats-every",
                "0",
                "--rod",
            ])
            .arg(&rod)
            .args(["--base-orientation", &format!("{h},{h},0,0"), "--record"])
            .arg(&record)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let rec = rodshape::recording::read(&record).unwrap();
        assert!(rec.gravity.is_some(), "the header keeps the gravity");
        assert!(
            rec.shapes.iter().any(|s| s.flags.iter().any(|f| f == "strain_limit")),
            "the example load bends past 1e-3 at r = 1 cm"
        );
        let r = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["replay", "--quiet"])
            .arg(&record)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{ext}: {err}");
        let n = rec.shapes.len();
        assert!(
            err.contains(&format!("{n} of {n} published shapes reproduced")),
            "{err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
