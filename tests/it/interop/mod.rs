//! The independent Python side of the interop tests: Cyclone DDS (`cyclonedds`), the
//! `mcap` reader and PyElastica (`elastica`), in a virtual environment `.ci/run` creates
//! (target/interop-venv).
#![allow(dead_code)]

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// The venv `.ci/run` creates when it is missing.
pub const VENV: &str = "target/interop-venv";

/// How to make the venv.
pub const HOW: &str = "create it with `python3 -m venv target/interop-venv && \
     target/interop-venv/bin/pip install cyclonedds mcap zstandard pyelastica mcap-ros2-support mcap-protobuf-support` (what .ci/run does), \
     or point RODSHAPE_INTEROP_PYTHON at a Python that has them";

/// The Python with `cyclonedds` and `mcap`, or `None` (after saying so on stderr) when it
/// is missing and `RODSHAPE_REQUIRE_CYCLONE` is not `1`; with it, a missing one panics.
pub fn python(test: &str) -> Option<PathBuf> {
    python_with(
        test,
        "cyclonedds.domain, mcap.reader, zstandard, mcap_ros2.decoder, mcap_protobuf.decoder",
    )
}

/// The venv's Python with PyElastica (`elastica`), the dynamic Cosserat rod simulator the
/// moving-rod tests compare with; as [`python`] when it is missing.
pub fn pyelastica(test: &str) -> Option<PathBuf> {
    python_with(test, "elastica")
}

/// `pyelastica_rod.py PROGRAM ELEMENTS DT DURATION EVERY` (the moving-rod tests' rod, its
/// damping 1.1 /s) run by `python`, with `WRENCH=1` when `wrench`: its lines, as numbers.
pub fn pyelastica_rod(
    python: &Path,
    program: &str,
    [elements, every]: [usize; 2],
    [dt, duration]: [f64; 2],
    wrench: bool,
) -> Vec<Vec<f64>> {
    let out = Command::new(python)
        .arg(script("pyelastica_rod.py"))
        .args([
            program,
            &elements.to_string(),
            &dt.to_string(),
            &duration.to_string(),
            &every.to_string(),
        ])
        .env("DAMPING", "1.1")
        .env("WRENCH", if wrench { "1" } else { "0" })
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pyelastica_rod.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().map(|x| x.parse().unwrap()).collect())
        .collect()
}

/// The venv's Python when it imports `modules` (comma-separated, as `import` takes them).
fn python_with(test: &str, modules: &str) -> Option<PathBuf> {
    let path = std::env::var_os("RODSHAPE_INTEROP_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(VENV).join("bin/python"));
    let works = path.is_file()
        && Command::new(&path)
            .args(["-c", &format!("import {modules}")])
            .status()
            .is_ok_and(|s| s.success());
    if works {
        return Some(path);
    }
    if std::env::var("RODSHAPE_REQUIRE_CYCLONE").is_ok_and(|v| v == "1") {
        panic!(
            "{} cannot import {modules}, and RODSHAPE_REQUIRE_CYCLONE=1 requires the interop tests: {HOW}",
            path.display()
        );
    }
    let _ = writeln!(
        std::io::stderr(),
        "\n*** {test}: SKIPPED, the independent Python side did not run: {} cannot import {modules}.\n\
         *** To run it: {HOW}.\n\
         *** (RODSHAPE_REQUIRE_CYCLONE=1, as .ci/run sets, makes this a failure.)\n",
        path.display()
    );
    None
}

/// The script beside this file.
pub fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/it/interop")
        .join(name)
}

/// A Cyclone DDS configuration keeping everything on loopback: the `lo` interface only,
/// multicast off, the one unicast peer 127.0.0.1. Returns the `CYCLONEDDS_URI` value.
pub fn cyclone_config(dir: &Path) -> String {
    let path = dir.join("cyclonedds.xml");
    std::fs::write(
        &path,
        "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>\
         <AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>\
         <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>\
         <Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery></Domain></CycloneDDS>",
    )
    .unwrap();
    format!("file://{}", path.display())
}

/// A ROS 2 domain for one test (its `common::dds_domain` slot), as `ROS_DOMAIN_ID` takes it.
pub fn domain(slot: u16) -> String {
    crate::common::dds_domain(slot).to_string()
}

/// A fresh temporary directory.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rodshape-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A publisher of cyclone_ros2.py (`publish_imu`, `publish_joint_state`) on the ROS 2
/// domain of a test's slot, started once the reader exists: it has matched it.
pub struct Publisher {
    child: Child,
    lines: std::io::Lines<BufReader<std::process::ChildStdout>>,
}

impl Publisher {
    /// Runs cyclone_ros2.py with `args` (its mode first) on loopback, in the domain of
    /// `slot`, and waits until it matched a subscriber.
    pub fn start(python: &Path, test: &str, slot: u16, args: &[String]) -> Self {
        let dir = temp_dir(test);
        let mut child = Command::new(python)
            .arg(script("cyclone_ros2.py"))
            .args(args)
            .env("CYCLONEDDS_URI", cyclone_config(&dir))
            .env("ROS_DOMAIN_ID", domain(slot))
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        assert_eq!(lines.next().unwrap().unwrap(), "\"matched\"");
        Self { child, lines }
    }

    /// Stops publishing (its stdin closed); what it sent, by kind.
    pub fn stop(mut self) -> serde_json::Value {
        drop(self.child.stdin.take());
        let last = self.lines.by_ref().map(|l| l.unwrap()).last().unwrap();
        assert!(self.child.wait().unwrap().success());
        serde_json::from_str::<serde_json::Value>(&last).unwrap()["done"].clone()
    }
}
