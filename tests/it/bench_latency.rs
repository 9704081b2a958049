//! `rodshape bench latency` runs the real path (a firmware on a pty, the serial reader,
//! the estimating thread, a JSON-lines sink) and reports every stage; with `--out` it
//! writes the histograms and their CDF. Counts are checked, never times.

use std::process::Command;

fn bench(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["bench", "latency", "--seconds", "1.5"])
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// "frames: G sent by the sensor, D decoded, E estimated, S shed, R rejected; ..."
fn counts(stdout: &str) -> [u64; 5] {
    let line = stdout.lines().find(|l| l.starts_with("frames: ")).unwrap();
    let n: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|s| !s.is_empty())
        .take(5)
        .map(|s| s.parse().unwrap())
        .collect();
    [n[0], n[1], n[2], n[3], n[4]]
}

#[test]
fn bursts_through_a_paced_line_every_frame_estimated_and_written() {
    let dir = std::env::temp_dir().join(format!("rodshape-bench-{}", std::process::id()));
    let (ok, stdout, stderr) = bench(&["--burst-ms", "16", "--link", "--out-dir", dir.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    let [made, decoded, estimated, shed, rejected] = counts(&stdout);
    assert_eq!(decoded, estimated + shed + rejected, "{stdout}");
    assert_eq!(shed + rejected, 0, "{stdout}");
    // The sensor made a few more than were decoded: those before the reader's
    // configuration restarted the stream and those on the way at the stop.
    assert!(decoded > 800 && made >= decoded, "{stdout}");
    assert!(
        stdout.contains(&format!("json lines: {estimated} written, 0 dropped")),
        "{stdout}"
    );
    for stage in [
        "decoded",
        "estimated",
        "handed to the sinks",
        "written as a JSON line",
        "machine: ",
    ] {
        assert!(stdout.contains(stage), "{stage}: {stdout}");
    }
    let csv = std::fs::read_to_string(dir.join("latency.csv")).unwrap();
    assert!(csv.starts_with("stage,latency_ns,quantile,count\n"));
    for stage in ["decoded", "estimated", "handed", "written by json-lines"] {
        let total: u64 = csv
            .lines()
            .filter(|l| l.starts_with(&format!("{stage},")))
            .map(|l| l.rsplit(',').next().unwrap().parse::<u64>().unwrap())
            .sum();
        assert_eq!(total, estimated, "{stage}");
    }
    let svg = std::fs::read_to_string(dir.join("latency_cdf.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.contains("latency from the frame"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_rate_the_line_cannot_carry_is_refused() {
    let (ok, _, stderr) = bench(&["--rate", "6400", "--link", "--baud", "460800"]);
    assert!(!ok);
    assert!(
        stderr.contains("46080 bytes/s") && stderr.contains("could not stream"),
        "{stderr}"
    );
}

/// `--dynamics` on the moving rod's scene: the moving estimate of every sample, what it
/// costs in the table beside the quasi-static one (counts checked, never times); refused,
/// naming the table, for a rod without `[dynamics]` (the default scene's).
#[test]
fn the_moving_estimate_is_benched_on_a_moving_rod_and_refused_on_a_still_one() {
    let scene = format!("{}/calib/scenes/moving-release.toml", env!("CARGO_MANIFEST_DIR"));
    let (ok, stdout, stderr) = bench(&["--scene", &scene, "--dynamics"]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("rk4/16, the moving estimate (--dynamics)"), "{stdout}");
    let [made, decoded, estimated, shed, rejected] = counts(&stdout);
    assert!(made > 0 && estimated > 0, "{stdout}");
    assert_eq!(decoded, estimated + shed + rejected, "{stdout}");
    let (ok, _, stderr) = bench(&["--dynamics"]);
    assert!(!ok && stderr.contains("no [dynamics] table"), "{stderr}");
}
