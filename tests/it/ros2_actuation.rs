//! `run --actuation ros2:/joint_states` against an independent DDS peer: Cyclone DDS (from
//! the test virtual environment) publishes `sensor_msgs/msg/JointState` on `lo` with the
//! tendon robot's joints of calib/tendon-rod.toml in another order than the file's and a
//! joint the rod does not have, 10 N on the first tendon; the real `rodshape run`, a
//! simulated sensor with nothing touching the rod (it reads zero), estimates every sample
//! after the first message as the closed-form arc of curvature tau r / EI, not flagged,
//! and the recording replays bit for bit. Between the good messages, bad ones (the last
//! joint missing, one effort short, a NaN, a negative tension, a stamp 1 s back, one cut
//! after its header) are refused, counted by reason and said once (then at most once a
//! second), never used. The estimating thread reads the slot the UDP path fills
//! (`daemon_actuation::live_actuation_allocates_nothing_on_the_estimating_thread` watches it).

use std::process::Stdio;
use std::time::Instant;

use crate::common::{ScratchDir, rodshape};
use crate::daemon_actuation::{TENSION, actuation_summary, check_shapes, replays_bit_for_bit, scene_text, shape_lines};
use crate::interop::{self, Publisher};

/// This test's DDS slot (`common::dds_domain`).
const SLOT: u16 = 8;

/// The number in `summary` said before `reason` ("12 wrong length" gives 12; 0 if absent).
fn count_of(summary: &str, reason: &str) -> u64 {
    summary
        .split([',', '(', ')', ';'])
        .find_map(|part| {
            part.trim()
                .strip_suffix(reason)?
                .split_whitespace()
                .last()?
                .parse()
                .ok()
        })
        .unwrap_or(0)
}

#[test]
fn joint_state_efforts_by_name_curl_the_rod_into_its_arc_and_bad_ones_are_counted() {
    let test = "ros2_actuation";
    let Some(python) = interop::python(test) else {
        return;
    };
    let dir = ScratchDir::new("ros2-actuation");
    let scene = dir.join("tendon-scene.toml");
    std::fs::write(&scene, scene_text()).unwrap();
    let record = dir.join("run.jsonl");
    let daemon = rodshape()
        .arg("run")
        .arg(format!("--sensor=sim:{}", scene.display()))
        .args(["--scheme", "rk4", "--segments", "32", "--format", "none"])
        .args(["--ros2-interface", "lo", "--actuation", "ros2:/joint_states"])
        // Staleness by age is not what this run checks (a loaded machine can hold the
        // publisher past any bound): only "none yet" flags a sample here.
        .args(["--max-actuation-age-ms", "600000", "--duration", "3"])
        .arg("--record")
        .arg(&record)
        .env("ROS_DOMAIN_ID", interop::domain(SLOT))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The file's order is t_y, t_z, tip_chamber; "elbow" is no actuator of the rod.
    let args = [
        "publish_joint_state",
        "/joint_states",
        "200",
        "elbow,tip_chamber,t_z,t_y",
        &format!("7,0,0,{TENSION}"),
        "1",
        "60",
    ]
    .map(String::from);
    let publisher = Publisher::start(&python, test, SLOT, &args);
    let started = Instant::now();
    let out = daemon.wait_with_output().unwrap();
    let heard_for = started.elapsed().as_secs();
    let sent = publisher.stop();
    let said = String::from_utf8_lossy(&out.stderr);
    eprintln!("{said}\nsent {sent}");
    assert!(out.status.success(), "{said}");
    let lines = shape_lines(&record);
    let (before, after) = check_shapes(&lines);
    assert!(after > 300, "{before} before, {after} after: {said}");
    assert!(
        said.contains("the efforts of the joints named t_y, t_z, tip_chamber in ROS 2 /joint_states"),
        "{said}"
    );
    assert!(
        said.contains("first actuation values")
            && said.contains("from /joint_states: t_y 10 N, t_z 0 N, tip_chamber 0"),
        "{said}"
    );
    // The joint the rod does not have: said once, ignored.
    let unknown: Vec<&str> = said
        .lines()
        .filter(|l| l.contains("no [[actuator]] of the rod"))
        .collect();
    assert_eq!(unknown.len(), 1, "{said}");
    assert!(unknown[0].contains("ignored: elbow"), "{said}");
    // Each bad kind refused under its reason (best effort: a message may be lost, never
    // taken for another kind); nothing else refused.
    let summary = actuation_summary(&said);
    let used = count_of(summary, "used");
    assert!(used > 100, "{summary}");
    let reasons = [
        "malformed",
        "an actuator missing",
        "wrong length",
        "not finite",
        "negative tension",
        "time went back",
    ];
    for reason in reasons {
        assert!(count_of(summary, reason) >= used / 2, "{reason:?}: {summary}");
    }
    let rejected = count_of(summary, "rejected");
    assert_eq!(
        rejected,
        reasons.iter().map(|r| count_of(summary, r)).sum::<u64>(),
        "{summary}"
    );
    assert_eq!(count_of(summary, "received"), used + rejected, "{summary}");
    assert!(used <= sent["good"].as_u64().unwrap(), "{summary}: {sent}");
    assert!(
        summary.contains(&format!("{before} estimates flagged stale_actuation")),
        "{summary}"
    );
    // Said: the first refusal, then at most once a second while the publisher was heard.
    let refusals = said.lines().filter(|l| l.contains("actuation rejected (")).count() as u64;
    assert!(said.contains("actuation rejected (1 so far)"), "{said}");
    assert!(
        refusals <= 2 + heard_for,
        "{refusals} refusals said in {heard_for} s: {said}"
    );
    replays_bit_for_bit(&record, lines.len());
}

/// The parts of the summary line this test reads.
#[test]
fn counts_are_read_from_the_summary_line() {
    let line = "  actuation: 9 received, 3 used, 6 rejected (2 time went back, 4 wrong length); 1 estimates";
    let count = |r| count_of(line, r);
    assert_eq!(
        [
            count("received"),
            count("used"),
            count("rejected"),
            count("time went back"),
            count("wrong length")
        ],
        [9, 3, 6, 2, 4]
    );
    assert_eq!(count("malformed"), 0);
}
