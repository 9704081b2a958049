//! `rodshape bench wakeup` runs both probes (a thread sleeping to absolute deadlines, a UDP
//! ping-pong on loopback), each without and with real time, and reports every row with its
//! quantiles, as a table and as JSON. Counts and the quantiles' order are checked, never
//! times.

use crate::common::rodshape;

fn wakeup(args: &[&str]) -> (bool, String, String) {
    let out = rodshape().args(["bench", "wakeup"]).args(args).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The quantiles are finite and ordered, and something was counted.
fn check(what: &str, [p50, p99, p999, max]: [f64; 4], count: u64) {
    assert!(
        [p50, p99, p999, max].iter().all(|q| q.is_finite() && *q >= 0.0),
        "{what}: {p50} {p99} {p999} {max}"
    );
    assert!(
        p50 <= p99 && p99 <= p999 && p999 <= max,
        "{what}: {p50} {p99} {p999} {max}"
    );
    assert!(count > 0, "{what}: nothing counted");
}

#[test]
fn a_short_run_reports_every_probe_with_and_without_real_time() {
    let (ok, stdout, stderr) = wakeup(&["--duration", "0.3"]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("machine: ") && stdout.contains("period 142.857 us (7000 Hz)"),
        "{stdout}"
    );
    for probe in ["sleep", "udp"] {
        let rows: Vec<&str> = stdout
            .lines()
            .filter(|l| l.starts_with(&format!("{probe}, ")))
            .collect();
        assert_eq!(rows.len(), 2, "{probe}: {stdout}");
        assert!(rows[0].starts_with(&format!("{probe}, normal ")), "{stdout}");
        // Real time granted or not, the row is measured and says what it got.
        assert!(rows[1].contains("fifo"), "{stdout}");
        for row in rows {
            let n: Vec<&str> = row.split_whitespace().rev().take(5).collect();
            let q = |i: usize| n[4 - i].parse::<f64>().unwrap();
            check(row, [q(0), q(1), q(2), q(3)], n[0].parse().unwrap());
        }
    }
}

#[test]
fn json_has_the_four_rows() {
    let (ok, stdout, stderr) = wakeup(&["--duration", "0.3", "--period-us", "500", "--format", "json"]);
    assert!(ok, "{stderr}");
    let doc: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(doc["period_us"], 500.0);
    assert!(doc["machine"].as_str().is_some_and(|m| !m.is_empty()));
    let rows = doc["rows"].as_array().unwrap();
    let seen: Vec<(&str, bool)> = rows
        .iter()
        .map(|r| (r["probe"].as_str().unwrap(), r["realtime"].as_bool().unwrap()))
        .collect();
    assert_eq!(seen, [("sleep", false), ("sleep", true), ("udp", false), ("udp", true)]);
    for r in rows {
        let q = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
        check(
            &r.to_string(),
            [q("p50_us"), q("p99_us"), q("p999_us"), q("max_us")],
            r["count"].as_u64().unwrap(),
        );
        // 0.3 s at 500 us: at most 600 deadlines.
        assert!(r["count"].as_u64().unwrap() <= 600, "{r}");
        assert_eq!(r["lost"], 0, "{r}");
    }
}

#[test]
fn bad_durations_and_periods_are_refused() {
    for (args, said) in [
        (&["--duration", "-1"][..], "--duration -1: must be"),
        (&["--duration", "0"], "--duration 0: must be"),
        (&["--duration", "nan"], "--duration NaN: must be"),
        (&["--period-us", "0"], "--period-us 0: must be"),
        (&["--period-us", "-5"], "--period-us -5: must be"),
        (&["--format", "xml"], "invalid value 'xml'"),
    ] {
        let (ok, stdout, stderr) = wakeup(args);
        assert!(!ok, "{args:?} was accepted: {stdout}");
        assert!(stderr.contains(said), "{args:?}: {stderr}");
    }
}
