//! `rodshape shape --svg FILE`: three orthographic views of the shape in one SVG,
//! beside the usual JSON on stdout; an unwritable path is an error that names it.

use std::process::Command;

fn shape(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .arg("shape")
        .arg("--rod")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml"))
        .args(["--wrench", "0,1,0.5,0.1,0,0.5", "--scheme", "rk4", "--segments", "20"])
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn svg_has_three_views_of_the_centreline() {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("shape_views.svg");
    let _ = std::fs::remove_file(&path);
    let out = shape(&["--svg", path.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["positions"].as_array().unwrap().len(), 21);
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..100.min(svg.len())]);
    for view in ["top (x-y)", "side (x-z)", "front (y-z)"] {
        assert!(svg.contains(view), "no {view} view");
    }
    // The centreline: one blue polyline of 21 points per view.
    let lines: Vec<&str> = svg
        .split("<polyline")
        .skip(1)
        .filter(|l| l.contains("stroke=\"#0000FF\""))
        .collect();
    assert_eq!(lines.len(), 3, "three centrelines");
    for l in lines {
        let points = l.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        assert_eq!(points.split_whitespace().count(), 21, "{points}");
    }
}

#[test]
fn svg_into_a_missing_folder_is_an_error_naming_it() {
    let out = shape(&["--svg", "/nonexistent-folder/x.svg"]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("/nonexistent-folder/x.svg"), "{stderr}");
}
