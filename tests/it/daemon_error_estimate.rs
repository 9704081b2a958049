//! `run --error-estimate` (issue 28 item 16): every record's own tip error against the
//! simulator's truth, the `inaccurate` flag above the planned `--tip-error`, and the
//! controller stepping to a finer configuration of the front while samples are inaccurate.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use rodshape::Scheme;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::plan::Measurement;
use rodshape::publish::JsonLines;
use rodshape::scene::Scene;
use serde_json::Value;

use crate::common::{ScratchFile, daemon_json_lines, json_vec3, rodshape, stdout_json_lines};

fn scene() -> Scene {
    Scene::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-sine.toml")).unwrap()
}

fn flagged(line: &Value) -> bool {
    line["flags"].as_array().unwrap().iter().any(|f| f == "inaccurate")
}

/// The records of a daemon run on bota-sine over the front `front` (rk4 segments and the
/// tip errors the planner would have measured), starting at `start`, for `--tip-error` `target`.
fn run(front: &[(usize, f64)], start: usize, target: f64, name: &str) -> (rodshape::daemon::Summary, Vec<Value>) {
    let scene = scene();
    let rod = scene.rod.clone();
    let out = ScratchFile::new("error-estimate", &format!("{name}.jsonl"));
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        JsonLines::new(std::fs::File::create(&out).unwrap(), Clock::new()).named("file"),
    )];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(1.0)),
        front: front
            .iter()
            .map(|&(segments, tip_error)| Measurement {
                scheme: Scheme::Rk4,
                segments,
                tip_error,
                max_error: tip_error,
                ns_median: 1000.0,
                ns_p99: 1000.0,
            })
            .collect(),
        start,
        pinned: false,
        error_estimate: Some(target),
        // No deadline misses: only the error moves the controller.
        ..DaemonConfig::pinned(Scheme::Rk4, 4, 1e9)
    };
    let source = SimSource::new(scene, name.into()).unwrap();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let lines = daemon_json_lines(&out, &summary, "file");
    (summary, lines)
}

#[test]
fn every_record_carries_its_own_error_within_a_factor_of_3_of_the_truth() {
    // Pinned to rk4/4 (about 1e-5 L here): far above the simulator's exact-in-f32 stream.
    let (summary, lines) = run(&[(4, 1e-5)], 0, 1e-9, "pinned");
    assert!(lines.len() > 500, "{summary}");
    let (mut low, mut high) = (f64::INFINITY, 0.0f64);
    for line in &lines {
        let estimated = line["error_estimate"].as_f64().unwrap();
        let truth = (json_vec3(&line["tip"]["position"]) - json_vec3(&line["true_tip"])).length();
        low = low.min(estimated / truth);
        high = high.max(estimated / truth);
        assert!(truth > 1e-7, "the truth's own error is far below: {truth:e}");
        assert!(flagged(line), "{line}");
    }
    eprintln!(
        "error_estimate / true error over {} records: {low:.3} to {high:.3}",
        lines.len()
    );
    assert!(low > 1.0 / 3.0 && high < 3.0, "{low} to {high}");
    let e = summary.errors.unwrap();
    assert_eq!(e.inaccurate, summary.estimated, "{summary}");
    assert!(
        summary.to_string().contains("estimates flagged inaccurate"),
        "{summary}"
    );
}

#[test]
fn inaccurate_samples_step_up_the_front_and_accurate_ones_stay() {
    // The planner chose rk4/4 for 2e-7 L (its design loads); this load needs 16 segments
    // (rk4/8 is about 1e-6 L off here, rk4/16 6e-8).
    let (summary, lines) = run(&[(4, 1e-7), (8, 1e-8), (16, 6e-10)], 0, 2e-7, "steps");
    let segments: Vec<u64> = lines.iter().map(|l| l["segments"].as_u64().unwrap()).collect();
    let first_16 = segments.iter().position(|&n| n == 16).expect("stepped up to 16");
    assert!(segments[..first_16].contains(&4) && segments[..first_16].contains(&8));
    assert!(
        lines[..first_16].iter().all(flagged),
        "each step up was for an inaccurate sample"
    );
    assert!(
        lines[first_16..].iter().all(|l| l["segments"] == 16 && !flagged(l)),
        "at 16 every sample is accurate, and it stays (a step back needs 2000 samples 8 would keep accurate)"
    );
    assert_eq!(summary.changes, 2, "{summary}");
    assert_eq!(summary.final_config.1, 16);
}

#[test]
fn without_the_flag_no_record_carries_an_error() {
    let rod = scene().rod;
    let out = ScratchFile::new("error-estimate", "off.jsonl");
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        JsonLines::new(std::fs::File::create(&out).unwrap(), Clock::new()).named("file"),
    )];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(0.3)),
        ..DaemonConfig::pinned(Scheme::Rk4, 4, 1e9)
    };
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .run(
            &rod,
            Box::new(SimSource::new(scene(), "off".into()).unwrap()),
            Arc::new(AtomicBool::new(false)),
        )
        .unwrap();
    let lines = daemon_json_lines(&out, &summary, "file");
    assert!(!lines.is_empty() && lines.iter().all(|l| l.get("error_estimate").is_none() && !flagged(l)));
    assert!(summary.errors.is_none() && !summary.to_string().contains("error estimate"));
}

/// How long `cli_run` runs, s.
const CLI_RUN_S: f64 = 0.3;

/// `rodshape run` on bota-sine for [`CLI_RUN_S`], rk4/4 with `--error-estimate` and a `--tip-error`
/// of 1e-9 (every sample inaccurate), without a status line.
fn cli_run() -> std::process::Command {
    let sensor = format!("sim:{}/calib/scenes/bota-sine.toml", env!("CARGO_MANIFEST_DIR"));
    let mut run = rodshape();
    run.args([
        "run",
        "--sensor",
        &sensor,
        "--scheme",
        "rk4",
        "--segments",
        "4",
        "--error-estimate",
    ])
    .args(["--tip-error", "1e-9", "--stats-every", "0"])
    .args(["--duration", &CLI_RUN_S.to_string()]);
    run
}

#[test]
fn the_cli_publishes_the_error_and_refuses_a_bad_target() {
    let out = cli_run().args(["--format", "jsonl"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines = stdout_json_lines(&out);
    assert!(
        !lines.is_empty()
            && lines
                .iter()
                .all(|l| l["error_estimate"].as_f64().is_some() && flagged(l))
    );
    assert!(stderr.contains("estimates flagged inaccurate"), "{stderr}");
    let bad = DaemonConfig {
        error_estimate: Some(f64::NAN),
        ..DaemonConfig::pinned(Scheme::Rk4, 4, 1e6)
    };
    let e = bad.validate().unwrap_err();
    assert_eq!(e.field, "error_estimate", "{e}");
}

/// `run --error-estimate --record`, then `replay`: every published `error_estimate` is
/// recomputed by the same second grid, bit for bit, in JSON lines and in MCAP; one changed
/// in the file is a difference, said by name.
#[test]
fn replay_recomputes_each_error_estimate_bit_for_bit() {
    for format in ["jsonl", "mcap"] {
        let record = ScratchFile::new("error-estimate-replay", &format!("run.{format}"));
        let run = cli_run()
            .args(["--format", "none"])
            .arg("--record")
            .arg(&*record)
            .output()
            .unwrap();
        assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
        let replay = rodshape().arg("replay").arg(&*record).output().unwrap();
        let stderr = String::from_utf8_lossy(&replay.stderr);
        let replayed = stdout_json_lines(&replay);
        let published = replayed.iter().filter(|l| l.get("error_estimate").is_some()).count();
        // At least half the samples of the run at the scene's rate.
        let samples = CLI_RUN_S / scene().sensor.sample_period();
        assert!(
            published as f64 > samples / 2.0,
            "{format}: {published} replayed errors of {samples} samples; {stderr}"
        );
        assert!(
            stderr.contains(&format!(
                "{published} of {published} published shapes reproduced bit for bit"
            )),
            "{format}: {stderr}"
        );
        assert!(
            replayed
                .iter()
                .all(|l| l["error_estimate"].as_f64().is_some_and(|e| e > 0.0))
        );
        if format == "jsonl" {
            // The same numbers as the run published.
            let text = std::fs::read_to_string(&*record).unwrap();
            let recorded: Vec<Value> = text
                .lines()
                .map(|l| serde_json::from_str::<Value>(l).unwrap())
                .filter(|v| v.get("error_estimate").is_some())
                .collect();
            assert_eq!(recorded.len(), published);
            for r in &recorded {
                let again = replayed.iter().find(|l| l["seq"] == r["seq"]).unwrap();
                assert_eq!(again["error_estimate"], r["error_estimate"], "seq {}", r["seq"]);
            }
            // One error changed in the file: that shape is not reproduced, and replay says why.
            let mut changed = false;
            let lines: Vec<String> = text
                .lines()
                .map(|l| {
                    let mut v: Value = serde_json::from_str(l).unwrap();
                    if !changed && let Some(e) = v.get("error_estimate").and_then(Value::as_f64) {
                        changed = true;
                        v["error_estimate"] = serde_json::json!(e * 2.0);
                        return v.to_string();
                    }
                    l.to_owned()
                })
                .collect();
            std::fs::write(&*record, lines.join("\n") + "\n").unwrap();
            let replay = rodshape().args(["replay", "--quiet"]).arg(&*record).output().unwrap();
            let stderr = String::from_utf8_lossy(&replay.stderr);
            assert!(!replay.status.success(), "{stderr}");
            assert!(
                stderr.contains("error estimate differ") && stderr.contains("1 published shapes differ"),
                "{stderr}"
            );
        }
    }
}
