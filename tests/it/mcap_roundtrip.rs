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

    // The file as a Foxglove user's tools see it: the topics, with their schemas and
    // encodings (binary per sample, JSON for the header).
    let bytes = std::fs::read(&file).unwrap();
    let mut schemas = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        *schemas
            .entry((
                m.channel.topic.clone(),
                schema.name.clone(),
                schema.encoding.clone(),
                m.channel.message_encoding.clone(),
            ))
            .or_insert(0) += 1;
    }
    for (topic, schema, schema_encoding, encoding) in [
        (topics::HEADER, "rodshape.RecordingHeader", "jsonschema", "json"),
        (topics::WRENCH, "rodshape/msg/WrenchSample", "ros2msg", "cdr"),
        (topics::SHAPE, "rodshape/msg/Shape", "ros2msg", "cdr"),
        (topics::SCENE, "foxglove.SceneUpdate", "protobuf", "protobuf"),
        (topics::TIP, "foxglove.PoseInFrame", "protobuf", "protobuf"),
    ] {
        let key = (topic.into(), schema.into(), schema_encoding.into(), encoding.into());
        assert!(schemas.contains_key(&key), "{key:?} missing: {schemas:?}");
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
        let pw: Vec<f64> = crate::common::json_f64s(&p["wrench"]);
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

/// A recording an earlier rodshape wrote (2026-12-23: `/wrench` and `/shape` as JSON, the
/// scene as JSON) reads back whole with today's reader: 45 raw samples and their 45 shapes.
#[test]
fn a_recording_of_json_messages_from_before_still_reads() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/it/data/json-encoded-2026-12-23.mcap"
    );
    let bytes = std::fs::read(path).unwrap();
    let encodings: std::collections::BTreeSet<String> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap().channel.message_encoding.clone())
        .collect();
    assert_eq!(encodings.into_iter().collect::<Vec<_>>(), ["json"], "the old encoding");
    let r = read_recording(&bytes, path).unwrap();
    assert!(r.rod.is_some() && r.truncated.is_none() && r.damage.is_none());
    assert_eq!((r.wrenches.len(), r.shapes.len()), (45, 45));
    for (w, s) in r.wrenches.iter().zip(&r.shapes) {
        assert_eq!(w.seq, s.seq);
        assert_eq!((s.scheme.as_str(), s.segments, s.positions.len()), ("rk4", 4, 5));
        assert!(s.positions.iter().flatten().all(|x| x.is_finite()));
        assert_eq!(s.wrench, Some(w.wrench));
    }
    // And `replay` recomputes every sample of it.
    let replay = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["replay", "--quiet", path])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&replay.stderr);
    assert!(said.contains("45 wrench samples, 45 shapes computed"), "{said}");
}

/// `--record-shapes none` and `--record-shapes 20Hz`: every raw sample is recorded, the
/// shapes only as asked (none; at most 20 a second), and `replay` recomputes every sample
/// and reproduces each shape kept. A rate of 0 is refused with a message.
#[test]
fn record_shapes_keeps_every_raw_sample_and_only_the_shapes_asked_for() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("record-shapes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    const RUN_S: f64 = 1.0;
    const HZ: f64 = 20.0;
    // At most HZ a second, and one at the start.
    let at_rate = (RUN_S * HZ) as usize + 1;
    let rate = format!("{HZ}Hz");
    for (keep, name, most) in [("none", "none.jsonl", 0usize), (rate.as_str(), "rate.mcap", at_rate)] {
        let file = dir.join(name);
        let run = Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args([
                "run",
                "--format",
                "jsonl",
                "--stats-every",
                "0",
                "--record-shapes",
                keep,
            ])
            .args(["--duration", &RUN_S.to_string()])
            .arg("--record")
            .arg(&file)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "{stderr}");
        let published = by_seq(&run.stdout);
        let r = rodshape::recording::read(&file).unwrap();
        assert!(published.len() > 100, "{keep}: {} estimates", published.len());
        // Every sample decoded (a machine too busy sheds estimates, never raw samples).
        let decoded = crate::common::summary_number(&stderr, "samples: ").unwrap() as usize;
        assert_eq!(r.wrenches.len(), decoded, "{keep}: every raw sample: {stderr}");
        assert!(r.shapes.len() <= most, "{keep}: {} shapes", r.shapes.len());
        if most > 0 {
            assert!(r.shapes.len() >= most / 2, "{keep}: {} shapes", r.shapes.len());
            let host = |seq: u64| r.wrenches.iter().find(|w| w.seq == seq).unwrap().host_time;
            for pair in r.shapes.windows(2) {
                let gap = host(pair[1].seq) - host(pair[0].seq);
                assert!(gap >= 1.0 / HZ - 1e-6, "{keep}: shapes {gap} s apart");
            }
        }
        let replay = Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["replay", "--quiet"])
            .arg(&file)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&replay.stderr);
        assert!(replay.status.success(), "{keep}: {said}");
        let (n, m) = (decoded, r.shapes.len());
        assert!(
            said.contains(&format!("{n} wrench samples, {n} shapes computed"))
                && said.contains(&format!("{m} of {m} published shapes reproduced")),
            "{keep}: {said}"
        );
    }
    let refused = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--duration", "1", "--record-shapes", "0Hz", "--record"])
        .arg(dir.join("never.jsonl"))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{said}");
    assert!(said.contains("expected all, none, or shapes a second"), "{said}");
    assert!(!dir.join("never.jsonl").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
