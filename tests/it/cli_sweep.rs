//! `rodshape sweep` end to end: rows, keys, files, and errors that are the real ones.

use std::process::Command;

use rodshape::plan::{design_wrenches, shape_errors};
use rodshape::reference::{DEFAULT_TOLERANCE, reference_shape};
use rodshape::{Estimator, Rod, Scheme};

#[test]
fn sweep_writes_rows_csv_and_svg() {
    let dir = std::env::temp_dir().join(format!("rodshape-sweep-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "sweep",
            "--quick",
            "--schemes",
            "chain,rk4",
            "--segments",
            "4,8,16",
            "--format",
            "json",
            "--out-dir",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows.len(), 6);
    for row in &rows {
        for key in ["scheme", "segments", "tip_error", "max_error", "ns_median", "ns_p99"] {
            assert!(row.get(key).is_some(), "{row} lacks {key}");
        }
        assert!(row["ns_p99"].as_f64().unwrap() >= row["ns_median"].as_f64().unwrap());
        assert!(row["max_error"].as_f64().unwrap() >= row["tip_error"].as_f64().unwrap());
    }
    // The errors are the estimator's against the reference, worst over the design wrenches.
    let rod = Rod::from_toml_str(
        &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml")).unwrap(),
    )
    .unwrap();
    let mut worst: f64 = 0.0;
    for w in design_wrenches(&rod) {
        let mut est = Estimator::new(&rod, Scheme::Rk4, 8).unwrap();
        let mut shape = est.new_shape();
        est.estimate(&w, &mut shape).unwrap();
        let (reference, _) = reference_shape(&rod, &w, 8, DEFAULT_TOLERANCE).unwrap();
        worst = worst.max(shape_errors(&shape, &reference, rod.length).0);
    }
    let rk4_8 = rows
        .iter()
        .find(|r| r["scheme"] == "rk4" && r["segments"] == 8)
        .unwrap();
    assert_eq!(rk4_8["tip_error"].as_f64().unwrap(), worst);
    // rk4's error falls with its segments, the chain's too, and rk4 beats the chain.
    let tip = |s: &str, n: u64| {
        rows.iter().find(|r| r["scheme"] == s && r["segments"] == n).unwrap()["tip_error"]
            .as_f64()
            .unwrap()
    };
    assert!(tip("rk4", 16) < tip("rk4", 8) && tip("chain", 16) < tip("chain", 8) && tip("rk4", 4) < tip("chain", 16));

    let csv = std::fs::read_to_string(dir.join("accuracy_vs_time.csv")).unwrap();
    assert!(csv.starts_with("scheme,segments,tip_error,max_error,ns_median,ns_p99\n"));
    assert_eq!(csv.lines().count(), 7);
    let svg = std::fs::read_to_string(dir.join("accuracy_vs_time.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("rk4") && svg.contains("chain") && svg.contains("Pareto front"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn sweep_rejects_zero_segments() {
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["sweep", "--quick", "--segments", "4,0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--segments contains 0"));
}

/// `sweep --quick` on rk4/8 and rk4/16 with `extra` arguments.
fn quick_sweep(extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["sweep", "--quick", "--schemes", "rk4", "--segments", "8,16"])
        .args(extra)
        .output()
        .unwrap()
}

/// Each row's `{name}_median` and `{name}_p99`: positive, the tail above the median.
fn assert_timed(rows: &[serde_json::Value], name: &str) {
    assert_eq!(rows.len(), 2);
    for row in rows {
        let (median, p99) = (
            row[format!("{name}_median")].as_f64().unwrap(),
            row[format!("{name}_p99")].as_f64().unwrap(),
        );
        assert!(median > 0.0 && p99 >= median, "{row}");
    }
}

/// `sweep --error-estimate`: each row also has the time of a shape with its own error
/// estimate (the columns `run --error-estimate` plans with), in every format.
#[test]
fn sweep_times_the_error_estimate_when_asked() {
    let sweep = |format: &str| {
        let out = quick_sweep(&["--error-estimate", "--format", format]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    assert_timed(
        &serde_json::from_str::<Vec<serde_json::Value>>(&sweep("json")).unwrap(),
        "error",
    );
    assert!(sweep("csv").starts_with("scheme,segments,tip_error,max_error,ns_median,ns_p99,error_median,error_p99\n"));
    assert!(sweep("table").lines().next().unwrap().contains("error_median"));
}

/// `sweep --dynamics`: each row also has the time of the moving estimate (`run --dynamics`)
/// on a rod with `[dynamics]`; a rod without is refused with what to use.
#[test]
fn sweep_times_the_moving_estimate_on_a_rod_that_moves() {
    let sweep = |rod: &str| {
        let rod = format!("{}/calib/{rod}", env!("CARGO_MANIFEST_DIR"));
        quick_sweep(&["--dynamics", "--format", "json", "--rod", &rod])
    };
    let out = sweep("moving-rod.toml");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_timed(
        &serde_json::from_slice::<Vec<serde_json::Value>>(&out.stdout).unwrap(),
        "moving",
    );
    let out = sweep("example-rod.toml");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && stderr.contains("no [dynamics] table"),
        "{stderr}"
    );
}
