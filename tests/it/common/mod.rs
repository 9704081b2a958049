//! Cases and measures shared by the integration tests.
#![allow(dead_code)]

use glam::DVec3;
use rodshape::reference::{DEFAULT_TOLERANCE, reference_shape};
use rodshape::{BaseWrench, Estimator, Profile, Rod, RodShape, Scheme};

/// The standard 3-D case (docs/MODEL.md), with anisotropic bending.
pub fn anisotropic_rod() -> Rod {
    Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap()
}

/// A 3-D wrench that bends the tip by about half the length.
pub fn wrench_3d() -> BaseWrench {
    BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0])
}

/// The anisotropic rod with a heavy self-weight.
pub fn heavy_rod() -> Rod {
    anisotropic_rod()
        .with_gravity(0.5, DVec3::new(0.0, -3.0, -9.81))
        .unwrap()
}

/// The anisotropic rod with intrinsic twist and curvature.
pub fn curved_rod() -> Rod {
    anisotropic_rod()
        .with_intrinsic(Profile::Uniform(0.5), Profile::Uniform(1.0), Profile::Uniform(-0.8))
        .unwrap()
}

/// A linearly tapered rod (two stations: smooth along the rod) with a tapered intrinsic curvature.
pub fn tapered_rod() -> Rod {
    anisotropic_rod()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 0.5]),
            Profile::Stations(vec![3.0, 1.0]),
        )
        .unwrap()
        .with_intrinsic(
            Profile::Uniform(0.0),
            Profile::Stations(vec![0.0, 1.5]),
            Profile::Uniform(0.0),
        )
        .unwrap()
}

/// Shape by a scheme.
pub fn shape(rod: &Rod, scheme: Scheme, segments: usize, w: &BaseWrench) -> RodShape {
    let mut est = Estimator::new(rod, scheme, segments).unwrap();
    let mut out = est.new_shape();
    est.estimate(w, &mut out).unwrap();
    out
}

/// The high-accuracy reference at the same points.
pub fn reference(rod: &Rod, segments: usize, w: &BaseWrench) -> RodShape {
    reference_shape(rod, w, segments, DEFAULT_TOLERANCE).unwrap().0
}

/// Tip error and worst position error along the rod, both divided by L.
#[allow(unused_imports)]
pub use rodshape::plan::shape_errors as errors;

/// Largest entrywise difference of two shapes' frames.
pub fn frame_error(a: &RodShape, b: &RodShape) -> f64 {
    a.rotations
        .iter()
        .zip(&b.rotations)
        .map(|(r, s)| (*r - *s).abs().to_cols_array().into_iter().fold(0.0, f64::max))
        .fold(0.0, f64::max)
}

/// A scratch file in the temporary directory, `rodshape-{prefix}-{pid}-{name}`, removed
/// when dropped; kept and named on stderr when the test is failing, to look at.
pub struct ScratchFile(std::path::PathBuf);

impl ScratchFile {
    /// The file (not created).
    pub fn new(prefix: &str, name: &str) -> Self {
        Self(std::env::temp_dir().join(format!("rodshape-{prefix}-{}-{name}", std::process::id())))
    }
}

impl std::ops::Deref for ScratchFile {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for ScratchFile {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for ScratchFile {
    fn drop(&mut self) {
        if std::thread::panicking() {
            if self.0.exists() {
                eprintln!("kept {} for the failing test", self.0.display());
            }
        } else {
            let _ = std::fs::remove_file(&self.0);
        }
    }
}

/// The DDS domain of the test holding `slot`: every test that talks DDS holds its own slot
/// (ros2_interop 0 and 1, sinks_alloc 2, ros2_base_pose 3, ros2_source_alloc 4,
/// ros2_log_flood 5, ros2_base_imu 6 and 7, ros2_actuation 8), so the
/// tests of this one process never share a domain; the process id keeps concurrent runs of
/// the suite apart (one of [`DDS_RUNS`]) and the default domain 0 free. At most 232, ROS 2's
/// largest.
pub fn dds_domain(slot: u16) -> u16 {
    assert!(slot < DDS_SLOTS, "DDS slot {slot}: only {DDS_SLOTS} are shared out");
    100 + (std::process::id() % DDS_RUNS) as u16 * DDS_SLOTS + slot
}

/// How many DDS slots `dds_domain` shares out.
const DDS_SLOTS: u16 = 9;

/// How many concurrent runs of the suite `dds_domain` keeps apart (the largest domain,
/// 100 + (DDS_RUNS - 1) * DDS_SLOTS + DDS_SLOTS - 1, within ROS 2's 232).
const DDS_RUNS: u32 = 14;
const _: () = assert!(100 + DDS_RUNS as u16 * DDS_SLOTS <= 233);

/// A scratch folder in the temporary directory, `rodshape-{prefix}-{pid}`, created empty and
/// removed when dropped; kept and named on stderr when the test is failing, to look at.
pub struct ScratchDir(std::path::PathBuf);

impl ScratchDir {
    /// The folder, created empty.
    pub fn new(prefix: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("rodshape-{prefix}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }
}

impl std::ops::Deref for ScratchDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for ScratchDir {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for the failing test", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// The `rodshape` binary, run from the repository's root.
pub fn rodshape() -> std::process::Command {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"));
    cmd.current_dir(env!("CARGO_MANIFEST_DIR"));
    cmd
}

/// A daemon started by `command` (stdin and stdout null, stderr piped), its stderr read
/// until a line holds `marker`: the child, its stderr for the rest, what follows the
/// marker on that line, and all it said so far. When the daemon ends first, it is reaped
/// and the test fails with what it said.
pub fn spawn_until(
    command: &mut std::process::Command,
    marker: &str,
) -> (
    std::process::Child,
    std::io::BufReader<std::process::ChildStderr>,
    String,
    String,
) {
    use std::io::BufRead;
    use std::process::Stdio;
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let (mut said, mut line) = (String::new(), String::new());
    while stderr.read_line(&mut line).unwrap_or(0) > 0 {
        said.push_str(&line);
        if let Some(rest) = line.split(marker).nth(1) {
            let rest = rest.to_string();
            return (child, stderr, rest, said);
        }
        line.clear();
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("no {marker:?} said: {said}");
}

/// Runs `command` to its end (stdout and stderr piped and read): its output and its peak
/// resident memory in bytes, the kernel's own high-water mark of that process (`VmHWM`),
/// read when it stops at its exit under `ptrace` (its memory still there). Not `wait4`'s
/// `ru_maxrss`: that counts the parent's memory the child had before its `exec`.
pub fn output_and_peak_rss(command: &mut std::process::Command) -> (std::process::Output, u64) {
    use std::io::Read;
    use std::os::unix::process::{CommandExt, ExitStatusExt};
    use std::process::Stdio;
    // SAFETY: PTRACE_TRACEME is async-signal-safe, in the child before its exec.
    unsafe {
        command.pre_exec(|| {
            if libc::ptrace(libc::PTRACE_TRACEME, 0, 0, 0) == -1 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    // Reaped by the waitpid loop below (a traced child: std's wait would not see its stops).
    #[allow(clippy::zombie_processes)]
    let mut child = command
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let (mut out, mut err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let stdout = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = out.read_to_end(&mut v);
        v
    });
    let stderr = std::thread::spawn(move || {
        let mut v = Vec::new();
        let _ = err.read_to_end(&mut v);
        v
    });
    let mut peak = 0u64;
    let mut status = 0;
    loop {
        // SAFETY: waiting for our own traced child, which nothing else waits for.
        let r = unsafe { libc::waitpid(pid, &mut status, 0) };
        assert_eq!(r, pid, "waitpid: {}", std::io::Error::last_os_error());
        if libc::WIFEXITED(status) || libc::WIFSIGNALED(status) {
            break;
        }
        let sig = libc::WSTOPSIG(status);
        let mut pass = 0;
        if status >> 16 == libc::PTRACE_EVENT_EXIT {
            let text = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
            let kb = text
                .lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
                .expect("VmHWM in /proc/PID/status");
            peak = kb * 1024;
        } else if sig == libc::SIGTRAP && status >> 16 == 0 && peak == 0 {
            // The stop at its exec: stop it again at its exit.
            // SAFETY: our stopped tracee.
            unsafe { libc::ptrace(libc::PTRACE_SETOPTIONS, pid, 0, libc::PTRACE_O_TRACEEXIT) };
        } else {
            pass = sig;
        }
        // SAFETY: our stopped tracee, resumed with the signal it stopped for (if any).
        unsafe { libc::ptrace(libc::PTRACE_CONT, pid, 0, pass) };
    }
    let output = std::process::Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout: stdout.join().unwrap(),
        stderr: stderr.join().unwrap(),
    };
    assert!(peak > 0, "no exit stop seen");
    (output, peak)
}

/// A ROS 2 node `/test/NAME` of the tests' own, on loopback only in DDS domain `domain`
/// (without `/rosout`), and its context (keep both).
pub fn ros2_node(domain: u16, name: &str) -> (ros2_client::Context, ros2_client::Node) {
    let dp = ros2_client::dds::rustdds::DomainParticipantBuilder::new(domain)
        .with_only_networks(["127.0.0.1".parse::<std::net::IpAddr>().unwrap()])
        .build()
        .unwrap();
    let context = ros2_client::Context::from_domain_participant(dp).unwrap();
    let node = context
        .new_node(
            ros2_client::NodeName::new("/test", name).unwrap(),
            ros2_client::NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    (context, node)
}

/// The JSON lines a daemon run wrote into `path` through its sink `sink`: every estimate
/// of the summary, none dropped.
pub fn daemon_json_lines(
    path: &std::path::Path,
    summary: &rodshape::daemon::Summary,
    sink: &str,
) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(path).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(summary.sink(sink).unwrap().dropped, 0, "{summary}");
    assert_eq!(lines.len() as u64, summary.estimated, "{summary}");
    lines
}

/// The JSON lines a command wrote on stdout (`run --format jsonl`), after checking it succeeded.
pub fn stdout_json_lines(out: &std::process::Output) -> Vec<serde_json::Value> {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// A JSON array of numbers.
pub fn json_f64s(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

/// A JSON array of three numbers.
pub fn json_vec3(v: &serde_json::Value) -> DVec3 {
    DVec3::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap())
}

/// The number a `rodshape run` summary (its stderr) gives right after `label` on the line
/// that holds it ("samples: " gives the decoded count of "  samples: 1604 decoded = ...").
pub fn summary_number(stderr: &str, label: &str) -> Option<u64> {
    stderr.lines().find_map(|l| {
        let rest = &l[l.find(label)? + label.len()..];
        rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
    })
}
