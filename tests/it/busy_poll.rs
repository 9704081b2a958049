//! `rodshape run --busy-poll` and `--cpu` (issue 30), over the real firmware simulator on
//! real UDP loopback: with the estimating thread spinning on the RDT socket every sample
//! decoded is estimated and recorded, the thread allocates nothing, the status line and the
//! summary say the misses with the machine's floor (`misses N (floor p99 X us)`: the format
//! checked, not the values), and a CPU outside the affinity mask or a busy-poll on a sensor
//! without a socket is refused with what to give instead. No timing threshold.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use rodshape::Scheme;
use rodshape::daemon::source::AtiSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, accounting_holds};
use rodshape::output::Clock;
use rodshape::recording::Recorder;
use rodshape::scene::Scene;
use rodshape::scene::ati::AtiDevice;
use rodshape::scene::udp::UdpSimulator;
use rodshape::sensor::netft::NetFtConfig;

use crate::common::rodshape;
use crate::watched_alloc::{self, Watch};

fn ati_scene() -> Scene {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    Scene::from_file(&dir.join("ati-7khz.toml")).unwrap()
}

fn simulator() -> UdpSimulator {
    let loopback: SocketAddr = "127.0.0.1:0".parse().unwrap();
    UdpSimulator::start(AtiDevice::new(ati_scene()).unwrap(), loopback, Some(loopback)).unwrap()
}

fn config(sim: &UdpSimulator) -> NetFtConfig {
    let mut c = NetFtConfig::new(sim.udp_addr());
    c.http_port = sim.http_addr().unwrap().port();
    c
}

/// `misses N (floor p99 X us)` with N a count and X a number, anywhere in `text`.
fn says_misses_with_floor(text: &str) -> bool {
    text.match_indices("misses ").any(|(i, _)| {
        let rest = &text[i + "misses ".len()..];
        let digits = rest.chars().take_while(char::is_ascii_digit).count();
        let Some(after) = rest[digits..].strip_prefix(" (floor p99 ") else {
            return false;
        };
        let Some(end) = after.find(" us)") else {
            return false;
        };
        digits > 0 && after[..end].parse::<f64>().is_ok_and(f64::is_finite)
    })
}

#[test]
fn the_format_check_itself_tells_a_floor_from_none() {
    assert!(says_misses_with_floor("| misses 12 (floor p99 25.3 us) | shed 0"));
    assert!(!says_misses_with_floor("| misses 12 | shed 0"));
    assert!(!says_misses_with_floor("misses 3 (floor not measured)"));
}

/// The daemon spinning on the ATI source: every sample decoded is estimated and recorded,
/// none shed, and the estimating thread allocated nothing from its loop's start to its end.
#[test]
fn busy_poll_estimates_every_sample_of_the_simulator_and_allocates_nothing() {
    let _device = crate::ati_roundtrip::one_device_at_a_time();
    let scene = ati_scene();
    let rod = scene.rod.clone();
    let sim = simulator();
    let record = std::env::temp_dir().join(format!("rodshape-busy-poll-{}.jsonl", std::process::id()));
    let recorder = Recorder::create(&record, &rod.to_toml_string(), 5e6, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    let source = AtiSource::open(config(&sim)).unwrap();
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(2)),
        busy_poll: true,
        // 5 ms: nothing is shed even on a loaded machine (the count is what is checked).
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 5e6)
    };
    static WATCH: Watch = Watch::new();
    let s = Daemon::new(config)
        .with_sinks(sinks)
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let stats = sim.stop().unwrap();
    let _ = std::fs::remove_file(&record);
    assert!(accounting_holds(&s), "{s}");
    assert!(s.decoded > 1000, "{s}");
    assert_eq!(s.shed, 0, "{s}");
    assert_eq!(s.estimated, s.decoded, "{s}");
    assert_eq!(s.sink("recorder").unwrap().raw, s.decoded, "{s}");
    assert!(
        s.decoded + s.source.faults.lost_samples <= stats.records_delivered(),
        "{s}\n{stats:?}"
    );
    assert!(WATCH.saw_threads_end(), "the hooks ran on the estimating thread");
    assert_eq!(
        WATCH.allocated(),
        0,
        "the busy-polling estimating thread allocated; {s}"
    );
}

/// The CLI: `--busy-poll --cpu 0` on the simulator's stream says what it set up, which core
/// the estimator and the sender run on, and the misses with the floor in the status line
/// and the summary; every sample decoded is estimated.
#[test]
fn the_cli_busy_polls_and_says_the_misses_with_the_floor() {
    let _device = crate::ati_roundtrip::one_device_at_a_time();
    let sim = simulator();
    let out = rodshape()
        .args(["run", "--format", "none", "--duration", "1.5", "--stats-every", "0.5"])
        .args(["--budget-us", "5000", "--busy-poll", "--cpu", "0", "--sensor"])
        .arg(format!(
            "ati:{},http={}",
            sim.udp_addr(),
            sim.http_addr().unwrap().port()
        ))
        .output()
        .unwrap();
    sim.stop().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for said in [
        "the machine's floor",
        "busy-poll: spinning on the RDT socket, recvmmsg; SO_BUSY_POLL",
        "pinned to CPU 0",
        "runs on CPU 0",
        "loopback: no interrupt",
        "the sender (pid",
    ] {
        assert!(stderr.contains(said), "{said:?} not said: {stderr}");
    }
    let status = stderr
        .lines()
        .find(|l| l.contains(" Hz | tip ["))
        .expect("a status line");
    assert!(says_misses_with_floor(status), "{status}");
    let summary = &stderr[stderr.find("rodshape run summary").expect("a summary")..];
    let misses = summary
        .lines()
        .find(|l| l.contains("deadline misses"))
        .expect("the misses' line");
    assert!(says_misses_with_floor(misses), "{misses}");
    let samples = summary.lines().find(|l| l.contains("decoded =")).unwrap();
    let decoded: u64 = samples.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!(
        decoded > 0 && samples.contains(&format!("= {decoded} estimated")),
        "{samples}"
    );
}

#[test]
fn a_cpu_outside_the_affinity_mask_is_refused_with_the_allowed_ones() {
    let out = rodshape()
        .args(["run", "--duration", "0.2", "--format", "none", "--cpu", "100000"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    for said in ["--cpu 100000", "affinity mask", "this process may run on"] {
        assert!(stderr.contains(said), "{said:?}: {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn busy_poll_on_a_sensor_without_a_socket_is_refused() {
    let out = rodshape()
        .args(["run", "--duration", "0.2", "--format", "none", "--busy-poll"])
        .args(["--sensor", "sim:calib/scenes/bota-sine.toml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("--busy-poll: only for an ATI sensor"), "{stderr}");
}
