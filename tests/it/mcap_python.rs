//! A compressed MCAP recording read back by the independent Python `mcap` reader (the
//! reader Foxglove publishes), its binary messages decoded by Foxglove's own decoders
//! (`mcap_ros2` from the file's `ros2msg` schemas, `mcap_protobuf` from its descriptors), as
//! well as by `rodshape replay`: zstd chunks, the topics with their schemas, every raw
//! sample equal to the daemon's JSON lines, every shape's points, the scene's line strip
//! and the tip pose of each, the base frame's transform; and the replay reproduces every
//! shape bit for bit.
//!
//! Needs the Python venv of tests/it/interop/mod.rs; without it the Python part says so and
//! skips, unless `RODSHAPE_REQUIRE_CYCLONE=1` (set by `.ci/run`).

use crate::interop;

use std::collections::HashMap;
use std::process::Command;

use glam::{DMat3, DQuat, DVec3};
use serde_json::Value;

fn f(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|c| c.as_f64().unwrap()).collect()
}

/// How long the recorded run lasts, s.
const RUN_S: f64 = 2.0;

#[test]
fn a_compressed_recording_reads_back_in_python_and_replays_bit_for_bit() {
    let dir = interop::temp_dir("mcap-python");
    let file = dir.join("run.mcap");
    let calib = dir.join("calib.toml");
    std::fs::write(
        &calib,
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-calib.toml"))
            .unwrap()
            .replace("[mounting]\n", "[mounting]\nframe = \"bota_ft\"\n"),
    )
    .unwrap();
    let run = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--scheme",
            "rk4",
            "--segments",
            "16",
            "--duration",
            &RUN_S.to_string(),
        ])
        .args(["--format", "jsonl", "--stats-every", "0", "--calib"])
        .arg(&calib)
        .arg("--record")
        .arg(&file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(run.status.success(), "{stderr}");
    let decoded = crate::common::summary_number(&stderr, "samples: ").unwrap() as usize;
    let lines: HashMap<u64, Value> = String::from_utf8(run.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .map(|v| (v["seq"].as_u64().unwrap(), v))
        .collect();
    assert!(lines.len() > 1000, "{} estimates", lines.len());

    let replay = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["replay", "--quiet"])
        .arg(&file)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&replay.stderr).into_owned() + &String::from_utf8_lossy(&replay.stdout);
    assert!(replay.status.success(), "{said}");
    // Every shape the recorder was handed and did not shed (a busy machine sheds some,
    // counted in the summary's recorder line: "R raw samples, E estimates, S shed ...").
    let recorder = stderr.lines().find(|l| l.contains("sink recorder:")).unwrap();
    let handed = crate::common::summary_number(recorder, "raw samples, ").unwrap() as usize;
    let shed = if recorder.contains(" shed under load") {
        crate::common::summary_number(recorder, "estimates, ").unwrap() as usize
    } else {
        0
    };
    let n = handed - shed;
    assert!(
        said.contains(&format!("{n} of {n} published shapes reproduced bit for bit")),
        "{said}"
    );

    let Some(python) = interop::python("mcap_python") else {
        return;
    };
    let out = Command::new(python)
        .arg(interop::script("read_mcap.py"))
        .arg(&file)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let m: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["compression"], serde_json::json!(["zstd"]), "every chunk compressed");
    for (topic, schema, encoding) in [
        ("/rodshape/header", "rodshape.RecordingHeader", "json"),
        ("/wrench", "rodshape/msg/WrenchSample", "cdr"),
        ("/shape", "rodshape/msg/Shape", "cdr"),
        ("/shape/scene", "foxglove.SceneUpdate", "protobuf"),
        ("/shape/tip", "foxglove.PoseInFrame", "protobuf"),
        ("/tf", "foxglove.FrameTransforms", "protobuf"),
    ] {
        let t = &m["topics"][topic];
        assert_eq!(
            (t["schema"].as_str(), t["encoding"].as_str()),
            (Some(schema), Some(encoding)),
            "{topic}"
        );
    }
    let wrenches = m["wrenches"].as_array().unwrap();
    let shapes = m["shapes"].as_array().unwrap();
    assert_eq!(wrenches.len(), decoded, "every raw sample");
    assert_eq!(shapes.len(), n, "every shape the recorder kept");
    // What stdout lost on a busy machine (dropped, or left behind at the end), said in its
    // summary line: the samples compared below are those it published.
    let stdout_line = stderr.lines().find(|l| l.contains("sink stdout:")).unwrap();
    let stdout_lost = crate::common::summary_number(stdout_line, "sink stdout: ").unwrap() as usize - lines.len()
        + crate::common::summary_number(stdout_line, "estimates, ").unwrap_or(0) as usize;
    let published = |seq: &Value| lines.get(&seq.as_u64().unwrap());
    let unpublished = shapes.iter().filter(|s| published(&s["seq"]).is_none()).count();
    assert!(
        unpublished <= stdout_lost,
        "{unpublished} shapes not on stdout: {stderr}"
    );
    for w in wrenches {
        let Some(line) = published(&w["seq"]) else { continue };
        let expected = f(&line["wrench"]);
        assert_eq!(f(&w["force"]), expected[..3].to_vec());
        assert_eq!(f(&w["torque"]), expected[3..].to_vec());
        assert_eq!(w["header"]["frame_id"], "base");
        let stamp =
            w["header"]["stamp"]["sec"].as_f64().unwrap() + w["header"]["stamp"]["nanosec"].as_f64().unwrap() * 1e-9;
        let host = line["host_time"].as_f64().unwrap();
        assert_eq!(w["host_time"].as_f64(), Some(host), "host time to the bit");
        assert!((stamp - host).abs() < 1e-6, "stamp {stamp} vs host time {host}");
        assert!((w["log_time"].as_f64().unwrap() * 1e-9 - host).abs() < 1e-6);
    }
    for s in shapes {
        let Some(line) = published(&s["seq"]) else { continue };
        let expected: Vec<Vec<f64>> = line["positions"].as_array().unwrap().iter().map(f).collect();
        let got: Vec<Vec<f64>> = s["positions"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(got, expected);
        assert_eq!((&s["scheme"], &s["segments"]), (&line["scheme"], &line["segments"]));
        // The simulated sensor's true tip.
        assert_eq!(f(&s["true_tip"][0]), f(&line["true_tip"]));
    }
    // The 3-D panel's scene and tip: at most SCENE_HZ a second (and one at the start), each
    // the shape of its sample.
    let (scenes, tips) = (m["scenes"].as_array().unwrap(), m["tips"].as_array().unwrap());
    let most = (RUN_S * rodshape::recording::mcap::SCENE_HZ) as usize + 1;
    assert!(
        scenes.len() > most / 2 && scenes.len() <= most,
        "{} scenes",
        scenes.len()
    );
    assert_eq!(tips.len(), scenes.len(), "a tip pose with each scene");
    for (scene, tip) in scenes.iter().zip(tips) {
        let Some(line) = published(&scene["seq"]) else { continue };
        let expected: Vec<Vec<f64>> = line["positions"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(scene["frame_id"], "base");
        let strip: Vec<Vec<f64>> = scene["points"].as_array().unwrap().iter().map(f).collect();
        assert_eq!(strip, expected, "the scene's line strip is the shape");
        // The simulated sensor's true tip as the scene's sphere.
        assert_eq!(f(&scene["spheres"][0]), f(&line["true_tip"]));
        assert_eq!(tip["frame_id"], "base");
        assert_eq!(f(&tip["position"]), *expected.last().unwrap());
        let q = f(&tip["orientation"]);
        let frame = DMat3::from_quat(DQuat::from_xyzw(q[0], q[1], q[2], q[3]));
        let rows: Vec<Vec<f64>> = line["tip"]["rotation"].as_array().unwrap().iter().map(f).collect();
        for (i, r) in rows.iter().enumerate() {
            for (j, x) in r.iter().enumerate() {
                assert!((frame.col(j)[i] - x).abs() < 1e-12, "tip frame ({i}, {j})");
            }
        }
    }
    let tf = m["tf"].as_array().unwrap();
    assert_eq!(tf.len(), 1);
    assert_eq!(
        (tf[0]["parent_frame_id"].as_str(), tf[0]["child_frame_id"].as_str()),
        (Some("bota_ft"), Some("base"))
    );
    let t = &tf[0]["translation"];
    assert_eq!(
        [t["x"].as_f64(), t["y"].as_f64(), t["z"].as_f64()],
        [Some(0.0), Some(0.0), Some(0.035)]
    );
    let r = &tf[0]["rotation"];
    let q = DQuat::from_xyzw(
        r["x"].as_f64().unwrap(),
        r["y"].as_f64().unwrap(),
        r["z"].as_f64().unwrap(),
        r["w"].as_f64().unwrap(),
    );
    // v_sensor = Rᵀ v_base with the file's rows of R.
    let rt = DMat3::from_cols_array_2d(&[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]);
    for i in 0..3 {
        assert!((q * DVec3::AXES[i] - rt.col(i)).length() < 1e-12, "axis {i}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
