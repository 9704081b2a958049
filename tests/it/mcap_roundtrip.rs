//! `rodshape run --record FILE.mcap` then `rodshape replay FILE.mcap`: the MCAP
//! recording holds every sample and every published shape, and the replay
//! reproduces the published shapes bit for bit. (The writer's own round trip of
//! exact samples is a unit test in src/recording/mcap.rs.)

use std::collections::HashMap;
use std::process::Command;

use rodshape::recording::mcap::{read_recording, topics};
use serde_json::Value;

fn positions(v: &Value) -> Vec<[f64; 3]> {
    v["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()])
        .collect()
}

fn by_seq(stdout: &[u8]) -> HashMap<u64, Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .map(|v| (v["seq"].as_u64().unwrap(), v))
        .collect()
}

#[test]
fn mcap_recording_replays_bit_for_bit() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("mcap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("run.mcap");
    let run = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--scheme", "rk4", "--segments", "16", "--duration", "1.5"])
        .args(["--format", "jsonl", "--stats-every", "0", "--record"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let published = by_seq(&run.stdout);
    assert!(published.len() > 100, "{} estimates published", published.len());

    // The file as a Foxglove user's tools see it: the topics, with their schemas.
    let bytes = std::fs::read(&file).unwrap();
    let mut schemas = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        assert_eq!(schema.encoding, "jsonschema");
        *schemas
            .entry((m.channel.topic.clone(), schema.name.clone()))
            .or_insert(0) += 1;
    }
    for (topic, schema) in [
        (topics::HEADER, "rodshape.RecordingHeader"),
        (topics::WRENCH, "rodshape.WrenchStamped"),
        (topics::SHAPE, "rodshape.Shape"),
        (topics::SCENE, "foxglove.SceneUpdate"),
        (topics::TIP, "foxglove.PoseInFrame"),
    ] {
        assert!(
            schemas.contains_key(&(topic.to_owned(), schema.to_owned())),
            "{topic} ({schema}) missing: {schemas:?}"
        );
    }

    // Same samples: every published estimate is in the file with the same positions.
    let recording = read_recording(&bytes, "run.mcap").unwrap();
    assert!(recording.rod.is_some());
    assert_eq!(recording.shapes.len(), published.len());
    for s in &recording.shapes {
        let p = &published[&s.seq];
        assert_eq!(s.positions, positions(p), "seq {}", s.seq);
        assert_eq!(s.scheme, "rk4");
        let w = recording
            .wrenches
            .iter()
            .find(|w| w.seq == s.seq)
            .expect("its raw sample");
        let pw: Vec<f64> = p["wrench"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(w.wrench.to_vec(), pw, "seq {}", s.seq);
    }

    // The replay recomputes every sample and reproduces the published shapes.
    let replay = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .arg("replay")
        .arg(&file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&replay.stderr);
    assert!(replay.status.success(), "{stderr}");
    let n = published.len();
    assert!(
        stderr.contains(&format!("{n} of {n} published shapes reproduced bit for bit")),
        "{stderr}"
    );
    let replayed = by_seq(&replay.stdout);
    assert_eq!(replayed.len(), recording.wrenches.len());
    for (seq, p) in &published {
        assert_eq!(positions(&replayed[seq]), positions(p), "seq {seq}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
