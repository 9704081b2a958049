//! What a lab loses data to, tried on the real binary: a daemon killed at random
//! points (every recording reads back), SIGTERM and SIGHUP (a clean end), a record
//! path that exists or is an input (refused), a full disk (said, and survived), and a
//! stdout nobody reads (the recorder still gets everything). Counts and messages are
//! checked, never times; waits are safety nets.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn rodshape() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rodshape-faults-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The daemon on its embedded default, recording to `record`, for at most `seconds`.
fn daemon(record: &Path, seconds: &str, stdout: Stdio) -> Child {
    rodshape()
        .args([
            "run",
            "--output",
            "jsonl",
            "--stats-every",
            "0",
            "--duration",
            seconds,
            "--record",
        ])
        .arg(record)
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Waits for a child with a safety net (not a threshold: a loaded machine is slow).
fn wait(mut child: Child) -> Output {
    let give_up = Instant::now() + Duration::from_secs(120);
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        assert!(Instant::now() < give_up, "the daemon did not end");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(child: &Child, sig: libc::c_int) {
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, sig) }, 0);
}

/// Waits until the daemon has written its header and some samples.
fn wait_for_samples(record: &Path) {
    let give_up = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(record).map_or(0, |m| m.len()) < 4096 {
        assert!(Instant::now() < give_up, "the daemon never recorded");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn replay(record: &Path) -> (bool, String) {
    let out = rodshape().args(["replay", "--quiet"]).arg(record).output().unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// "N of N published shapes reproduced bit for bit" with N > 0.
fn assert_replays(stderr: &str) {
    let line = stderr
        .lines()
        .find(|l| l.contains("published shapes reproduced bit for bit"))
        .unwrap_or_else(|| panic!("{stderr}"));
    let n: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().unwrap())
        .collect();
    let (identical, compared) = (n[n.len() - 2], n[n.len() - 1]);
    assert_eq!(identical, compared, "{stderr}");
}

#[test]
fn a_daemon_killed_anywhere_leaves_a_recording_that_reads_back() {
    let dir = temp_dir("kill");
    // Random points, from a seed that changes with every run (printed, to reproduce).
    let mut seed = std::process::id() as u64 ^ 0x9E37_79B9_7F4A_7C15;
    eprintln!("kill points seed {seed}");
    let mut cut = 0;
    for (i, ext) in ["jsonl", "mcap", "jsonl", "mcap", "jsonl", "mcap"].iter().enumerate() {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let after = Duration::from_millis(100 + (seed >> 33) % 1900);
        let record = dir.join(format!("kill{i}.{ext}"));
        let child = daemon(&record, "60", Stdio::null());
        wait_for_samples(&record);
        std::thread::sleep(after);
        signal(&child, libc::SIGKILL);
        let out = wait(child);
        assert!(!out.status.success());
        let (ok, stderr) = replay(&record);
        assert!(ok, "{} killed after {after:?}: {stderr}", record.display());
        assert_replays(&stderr);
        cut += stderr.contains("the recording was cut") as usize;
    }
    eprintln!("{cut} of 6 files ended in an incomplete record");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_cut_at_every_byte_near_its_end_reads_what_it_holds() {
    let dir = temp_dir("cut");
    for ext in ["jsonl", "mcap"] {
        let record = dir.join(format!("whole.{ext}"));
        let out = wait(daemon(&record, "1", Stdio::null()));
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let bytes = std::fs::read(&record).unwrap();
        let whole = rodshape::recording::read(&record).unwrap();
        assert!(whole.truncated.is_none() && whole.wrenches.len() > 100);
        // Cut at many points through the file: each reads, never more than the whole.
        let cuts: Vec<usize> = (1..40).map(|k| bytes.len() * k / 40).chain([bytes.len() - 1]).collect();
        for at in cuts {
            let path = dir.join(format!("cut.{ext}"));
            std::fs::write(&path, &bytes[..at]).unwrap();
            let part = rodshape::recording::read(&path).unwrap_or_else(|e| panic!("{ext} cut at {at}: {e}"));
            assert!(part.wrenches.len() <= whole.wrenches.len());
            assert_eq!(
                part.wrenches[..],
                whole.wrenches[..part.wrenches.len()],
                "{ext} at {at}"
            );
            assert_eq!(part.shapes[..], whole.shapes[..part.shapes.len()], "{ext} at {at}");
            // A cut inside a record is reported (a JSON line cut exactly after its newline,
            // or just before it, is whole: there is nothing incomplete to report).
            let prefix = &bytes[..at];
            let last_line = prefix.rsplit(|b| *b == b'\n').next().unwrap();
            let incomplete = match ext {
                "jsonl" => !last_line.is_empty() && serde_json::from_slice::<serde_json::Value>(last_line).is_err(),
                _ => at < bytes.len(),
            };
            if incomplete {
                let t = part
                    .truncated
                    .as_ref()
                    .unwrap_or_else(|| panic!("{ext} at {at}: not reported cut"));
                // An MCAP cut exactly between two records is still cut (no end), with no
                // incomplete record to drop: 0 bytes (seen in CI, 2026-12-19).
                let some = ext == "mcap" || t.bytes > 0;
                assert!(some && t.bytes as usize <= at, "{ext} at {at}: {t:?}");
            } else {
                assert!(part.truncated.is_none(), "{ext} at {at}");
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_and_sighup_end_the_run_like_ctrl_c() {
    let dir = temp_dir("term");
    for (sig, ext) in [
        (libc::SIGTERM, "jsonl"),
        (libc::SIGHUP, "mcap"),
        (libc::SIGINT, "jsonl"),
    ] {
        let record = dir.join(format!("sig{sig}.{ext}"));
        let child = daemon(&record, "60", Stdio::null());
        wait_for_samples(&record);
        signal(&child, sig);
        let out = wait(child);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "signal {sig}: {stderr}");
        assert!(stderr.contains("rodshape run summary"), "{stderr}");
        let rec = rodshape::recording::read(&record).unwrap();
        assert!(rec.truncated.is_none(), "signal {sig}: a complete file");
        let (ok, replayed) = replay(&record);
        assert!(ok && !replayed.contains("cut"), "{replayed}");
        assert_replays(&replayed);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_refuses_an_existing_file_and_never_writes_over_an_input() {
    let dir = temp_dir("overwrite");
    let existing = dir.join("old.jsonl");
    std::fs::write(&existing, "precious\n").unwrap();
    let out = rodshape()
        .args(["run", "--duration", "0.5", "--output", "none", "--record"])
        .arg(&existing)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("--overwrite"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "precious\n");
    // With --overwrite it is replaced.
    let out = rodshape()
        .args([
            "run",
            "--duration",
            "0.5",
            "--output",
            "none",
            "--overwrite",
            "--record",
        ])
        .arg(&existing)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(rodshape::recording::read(&existing).is_ok());
    // The rod file this run reads: never, even with --overwrite.
    let rod = dir.join("r.toml");
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml")).unwrap();
    std::fs::write(&rod, &text).unwrap();
    let out = rodshape()
        .args(["run", "--duration", "0.5", "--output", "none", "--overwrite", "--rod"])
        .arg(&rod)
        .arg("--record")
        .arg(&rod)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("--rod file this run reads"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_to_string(&rod).unwrap(), text);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_full_disk_is_said_with_its_file_and_the_run_goes_on_or_stops_by_flag() {
    // At start: /dev/full answers every write with ENOSPC, the header's included.
    let out = rodshape()
        .args([
            "run",
            "--duration",
            "1",
            "--output",
            "none",
            "--overwrite",
            "--record",
            "/dev/full",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("No space left on device") && stderr.contains("/dev/full"),
        "{stderr}"
    );
    // During the run: a 256 KiB file system fills in well under a second of recording.
    // Mounting needs root (CI and this project's machines run as root).
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("*** a_full_disk: SKIPPED the mid-run part: mounting a small tmpfs needs root");
        return;
    }
    let dir = temp_dir("full");
    let ok = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
        .arg(&dir)
        .status()
        .unwrap()
        .success();
    assert!(ok, "cannot mount a tmpfs on {}", dir.display());
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
    let _mounted = Unmount(dir.clone());
    for (ext, stop) in [("jsonl", false), ("mcap", false), ("jsonl", true)] {
        let record = dir.join(format!("full-{stop}.{ext}"));
        let mut cmd = rodshape();
        cmd.args(["run", "--duration", "4", "--output", "none", "--record"])
            .arg(&record);
        if stop {
            cmd.arg("--stop-on-record-error");
        }
        let out = cmd.output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains("No space left on device") && stderr.contains(&record.display().to_string()),
            "{ext}: {stderr}"
        );
        assert!(
            stderr.contains("recorder stopped") && stderr.contains("rodshape run summary"),
            "{stderr}"
        );
        if stop {
            assert!(stderr.contains("stopping: the recorder failed"), "{stderr}");
            // Exit code 3: a recording error ended the run (docs/deploying.md, "Exit codes").
            assert_eq!(out.status.code(), Some(3), "{stderr}");
        } else {
            assert!(out.status.success(), "{stderr}");
        }
        // What was saved reads back and replays.
        let (ok, replayed) = replay(&record);
        assert!(ok, "{ext}: {replayed}");
        assert_replays(&replayed);
        std::fs::remove_file(&record).unwrap();
    }
}

#[test]
fn a_stdout_nobody_reads_stalls_only_itself() {
    let dir = temp_dir("stall");
    let record = dir.join("stall.jsonl");
    // stdout is a pipe this test never reads: it fills at once and blocks its writer.
    let child = daemon(&record, "3", Stdio::piped());
    let mut stderr = String::new();
    let mut child = child;
    let mut err = child.stderr.take().unwrap();
    let _stdout = child.stdout.take(); // held open, never read
    let give_up = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        assert!(
            Instant::now() < give_up,
            "the daemon did not end: a stalled stdout held it"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    err.read_to_string(&mut stderr).unwrap();
    assert!(child.wait().unwrap().success(), "{stderr}");
    let number = |prefix: &str, word: &str| -> u64 {
        let line = stderr
            .lines()
            .find(|l| l.trim_start().starts_with(prefix))
            .unwrap_or_else(|| panic!("{stderr}"));
        let at = line.find(word).unwrap_or_else(|| panic!("{word}: {line}"));
        line[..at].split_whitespace().last().unwrap().parse().unwrap()
    };
    let decoded = number("samples:", " decoded");
    let recorded = number("sink recorder:", " raw samples");
    assert!(decoded > 1000, "{stderr}");
    assert_eq!(recorded, decoded, "the recorder got every sample: {stderr}");
    assert!(!stderr.contains("raw DROPPED"), "{stderr}");
    // The stdout sink was the one that lost: counted, said.
    assert!(
        stderr.contains("sink stdout:") && stderr.contains("DROPPED"),
        "{stderr}"
    );
    let rec = rodshape::recording::read(&record).unwrap();
    assert_eq!(rec.wrenches.len() as u64, decoded);
    let _ = std::fs::remove_dir_all(&dir);
}

/// "Bit for bit" means every published field, and damage never passes as a clean
/// replay: an edited tip in a JSON-lines recording fails the replay, and of random bit
/// flips in an MCAP recording none passes unnoticed (a CRC fails and the damage is said,
/// a field differs, or the file reads as cut and says so).
#[test]
fn damage_never_passes_as_a_clean_replay() {
    let dir = temp_dir("damage");
    let jsonl = dir.join("run.jsonl");
    assert!(wait(daemon(&jsonl, "1", Stdio::null())).status.success());
    let text = std::fs::read_to_string(&jsonl).unwrap();
    // Edit the last digit of the tip's y in one shape line: positions stay as they were.
    let i = text.find("{\"type\":\"shape\"").unwrap();
    let line_end = i + text[i..].find('\n').unwrap();
    let line = &text[i..line_end];
    let tip_at = line.find("\"tip\":{\"position\":[").unwrap() + "\"tip\":{\"position\":[".len();
    let comma = tip_at + line[tip_at..].find(',').unwrap();
    // The last character of y, a digit (or the exponent's).
    let digit = comma + 1 + line[comma + 1..].find([',', ']']).unwrap() - 1;
    assert!(line.as_bytes()[digit].is_ascii_digit(), "{line}");
    let mut edited = line.to_owned();
    let d = edited.as_bytes()[digit];
    let new = if d == b'1' { b'2' } else { b'1' };
    edited.replace_range(digit..digit + 1, std::str::from_utf8(&[new]).unwrap());
    let damaged = dir.join("edited.jsonl");
    std::fs::write(&damaged, format!("{}{edited}{}", &text[..i], &text[line_end..])).unwrap();
    let (ok, stderr) = replay(&damaged);
    assert!(!ok && stderr.contains("tip position"), "{stderr}");

    let mcap = dir.join("run.mcap");
    assert!(wait(daemon(&mcap, "1", Stdio::null())).status.success());
    let bytes = std::fs::read(&mcap).unwrap();
    let (ok, stderr) = replay(&mcap);
    assert!(ok, "{stderr}");
    let mut seed = 0x5EED_u64 ^ std::process::id() as u64;
    let mut unnoticed = Vec::new();
    for k in 0..40 {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        // Past the magic: a flipped magic is "not an MCAP file", trivially noticed.
        let at = 8 + (seed >> 20) as usize % (bytes.len() - 16);
        let mut flipped = bytes.clone();
        flipped[at] ^= 1 << ((seed >> 8) % 8);
        let path = dir.join(format!("flip{k}.mcap"));
        std::fs::write(&path, &flipped).unwrap();
        let (ok, stderr) = replay(&path);
        let said = ["the recording was cut", "the file is damaged", "CRC fails"]
            .iter()
            .any(|m| stderr.contains(m));
        if ok && !said {
            unnoticed.push(at);
        }
    }
    assert!(
        unnoticed.is_empty(),
        "flips at {unnoticed:?} of {} bytes passed as clean",
        bytes.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A scene that drops every frame (issue 28 item 13): before, the estimating thread spun
/// in the simulator's poll for ever and neither `--duration` nor SIGTERM ended the run.
/// Now `--duration` ends it (exit 2: no sample ever came), and so does SIGTERM.
#[test]
fn a_scene_dropping_every_frame_still_ends() {
    let dir = temp_dir("drop-all");
    let scene = dir.join("drop-all.toml");
    std::fs::write(
        &scene,
        format!(
            "rod = \"{}/calib/example-rod.toml\"\n[sensor]\nprotocol = \"bota\"\n[load]\nkind = \"constant\"\n\
             [effects.dropped_frames]\nprobability = 1.0\n",
            env!("CARGO_MANIFEST_DIR")
        ),
    )
    .unwrap();
    let run = |duration: Option<&str>| {
        let mut cmd = rodshape();
        cmd.args(["run", "--output", "none", "--stats-every", "0"])
            .arg(format!("--sensor=sim:{}", scene.display()));
        if let Some(d) = duration {
            cmd.args(["--duration", d]);
        }
        cmd.stdout(Stdio::null()).stderr(Stdio::piped());
        cmd
    };
    let out = wait(run(Some("1")).spawn().unwrap());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("never delivered a sample"), "{stderr}");
    // No --duration: SIGTERM ends it, with the summary.
    let (child, mut rest, _, _) = crate::common::spawn_until(&mut run(None), "->");
    signal(&child, libc::SIGTERM);
    let out = wait(child);
    let mut stderr = String::new();
    rest.read_to_string(&mut stderr).unwrap();
    assert!(stderr.contains("run summary"), "{stderr}");
    assert_ne!(out.status.code(), None, "killed by the signal, not ended: {stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}
