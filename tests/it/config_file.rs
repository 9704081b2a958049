//! `rodshape run --config FILE` and `--print-config`, through the real binary: the printed
//! configuration reads back to itself exactly, a file runs as its flags do (paths taken
//! relative to the file, the command line overriding it), every option of `run` is a key,
//! and a wrong key or value is refused with its name and line (exit code 1).

use std::path::Path;
use std::process::Output;

use crate::common::{ScratchDir, rodshape};

/// A value for every option of `run` (the print does not open, plan or check anything).
const EVERY_OPTION: &[&str] = &[
    "--sensor=sim:calib/scenes/bota-sine.toml",
    "--rod=calib/example-rod.toml",
    "--sinc=32",
    "--calib=calib/example-calib.toml",
    "--budget-us=250.5",
    "--tip-error=1e-5",
    "--scheme=rk4",
    "--segments=8",
    "--publish=udp://127.0.0.1:9",
    "--publish-hz=30",
    "--record=recordings/run.mcap",
    "--record-shapes=100Hz",
    "--wait-for-sensor=5",
    "--overwrite",
    "--stop-on-record-error",
    "--format=jsonl",
    "--duration=2.5",
    "--stats-every=0.25",
    "--realtime",
    "--cpu=0",
    "--busy-poll",
    "--base-orientation=0.7071067811865476,0,-0.7071067811865476,0",
    "--base-pose=udp://127.0.0.1:0",
    "--max-pose-age-ms=50",
    "--base-frame=ft_sensor",
    "--world-frame=map",
    "--base-imu=ros2:/imu",
    "--imu-frame=imu_link",
    "--imu-rotation=0,0,0,1",
    "--actuation=udp://127.0.0.1:0",
    "--max-actuation-age-ms=50",
    "--actuation-clock=sensor",
    "--internal",
    "--dynamics",
    "--error-estimate",
    "--max-dynamic-error=0.02",
    "--radius=0.002",
    "--viewer=127.0.0.1:0",
    "--viewer-token=abcdefghijklmnop-0123",
    "--ros2",
    "--ros2-namespace=/arm",
    "--ros2-hz=100",
    "--ros2-interface=lo",
    "--foxglove=127.0.0.1:0",
    "--foxglove-hz=10",
    "--foxglove-allow-origin=http://lab-pc.local:3000",
    "--uncertainty",
    "--uncertainty-method=sigma-point",
    "--wrench-sigma=0.1,0.1,0.1,0.01,0.01,0.001",
    "--actuation-sigma=0.05,0.1",
    "--max-tip-sigma=0.01",
];

fn run(args: &[&str]) -> Output {
    rodshape().args(args).output().unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `rodshape run --print-config ARGS`, which must succeed.
fn print_config(args: &[&str]) -> String {
    let o = run(&[&["run", "--print-config"], args].concat());
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    stdout(&o)
}

/// The long options `run --help` lists, less --config, --print-config and --help, as keys.
fn run_options() -> Vec<String> {
    let help = stdout(&run(&["run", "--help"]));
    let mut options: Vec<String> = help
        .lines()
        .skip_while(|l| !l.starts_with("Options:"))
        .take_while(|l| l.is_empty() || l.starts_with(' ') || l.starts_with("Options:"))
        .filter(|l| l.starts_with(' '))
        .filter_map(|l| {
            let l = l.trim_start();
            let l = l.strip_prefix("-h, ").unwrap_or(l);
            l.strip_prefix("--")
        })
        .map(|l| l.split([' ', '[', '=']).next().unwrap().replace('-', "_"))
        .filter(|o| !["config", "print_config", "help"].contains(&o.as_str()))
        .collect();
    options.dedup();
    options
}

/// The keys set (not in a comment) in a printed configuration.
fn keys_set(text: &str) -> Vec<String> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with('['))
        .filter_map(|l| l.split_once(" = ").map(|(k, _)| k.to_owned()))
        .collect()
}

#[test]
fn the_printed_configuration_reads_back_to_itself_exactly() {
    let dir = ScratchDir::new("config-roundtrip");
    let first = print_config(EVERY_OPTION);
    // Every option of `run` is reachable from the file: each is a key, and set here.
    let mut options = run_options();
    let mut set = keys_set(&first);
    assert!(options.len() >= 37, "{options:?}");
    options.sort();
    set.sort();
    assert_eq!(set, options, "every option of run set, as a key of the file:\n{first}");
    // Relative paths were taken from the working directory and printed absolute.
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let rod = format!("rod = \"{}\"", root.join("calib/example-rod.toml").display());
    assert!(first.contains(&rod), "{first}");
    let scene = format!(
        "sensor = \"sim:{}\"",
        root.join("calib/scenes/bota-sine.toml").display()
    );
    assert!(first.contains(&scene), "{first}");
    // Read back from elsewhere, it prints the same, byte for byte.
    let file = dir.join("every.toml");
    std::fs::write(&file, &first).unwrap();
    let again = print_config(&["--config", file.to_str().unwrap()]);
    assert_eq!(again, first);
    // And the defaults alone too (every key a comment, the defaults in them).
    let defaults = print_config(&[]);
    assert!(keys_set(&defaults).is_empty(), "{defaults}");
    assert!(
        defaults.contains("# sinc = 64\n") && defaults.contains("# tip_error = "),
        "{defaults}"
    );
    std::fs::write(&file, &defaults).unwrap();
    assert_eq!(print_config(&["--config", file.to_str().unwrap()]), defaults);
}

#[test]
fn the_command_line_overrides_the_file_and_paths_are_the_files() {
    let dir = ScratchDir::new("config-override");
    let file = dir.join("run.toml");
    std::fs::write(
        &file,
        "[rod]\nrod = \"rods/arm.toml\"\n\n[budget]\nscheme = \"rk4\"\nsegments = 8\n\n\
         [outputs]\nduration = 3\nrecord = \"run.jsonl\"\noverwrite = true\n",
    )
    .unwrap();
    let printed = print_config(&["--config", file.to_str().unwrap(), "--segments", "4", "--duration=0.5"]);
    assert!(printed.contains("\nsegments = 4\n"), "{printed}");
    assert!(printed.contains("\nduration = 0.5\n"), "{printed}");
    assert!(printed.contains("\nscheme = \"rk4\"\n"), "{printed}");
    let rod = format!("\nrod = \"{}\"\n", dir.join("rods/arm.toml").display());
    assert!(printed.contains(&rod), "the rod's path is the file's: {printed}");
    let record = format!("\nrecord = \"{}\"\n", dir.join("run.jsonl").display());
    assert!(printed.contains(&record), "{printed}");
    // `--overwrite` on the command line needs --record, which the file gives.
    let o = run(&[
        "run",
        "--print-config",
        "--config",
        file.to_str().unwrap(),
        "--overwrite",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// The daemon's start line ("... -> rk4/8 (budget ...)") and its estimates' configurations.
fn start_and_configs(o: &Output) -> (String, Vec<(String, u64)>) {
    assert!(o.status.success(), "{}", stderr(o));
    let text = stderr(o);
    let start = text
        .lines()
        .find(|l| l.contains(" -> rk4/"))
        .unwrap_or_else(|| panic!("no start line: {text}"))
        .to_owned();
    let configs: Vec<(String, u64)> = stdout(o)
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["scheme"].as_str().unwrap().to_owned(),
                v["segments"].as_u64().unwrap(),
            )
        })
        .collect();
    (start, configs)
}

#[test]
fn a_file_runs_as_its_flags_do() {
    let dir = ScratchDir::new("config-run");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The scene names its rod as ../example-rod.toml.
    std::fs::create_dir_all(dir.join("scenes")).unwrap();
    std::fs::copy(root.join("calib/example-rod.toml"), dir.join("example-rod.toml")).unwrap();
    std::fs::copy(root.join("calib/example-rod.toml"), dir.join("rod.toml")).unwrap();
    std::fs::copy(root.join("calib/scenes/bota-sine.toml"), dir.join("scenes/scene.toml")).unwrap();
    let flags = [
        "--sensor=sim:calib/scenes/bota-sine.toml",
        "--rod=calib/example-rod.toml",
        "--scheme=rk4",
        "--segments=8",
        "--budget-us=400",
        "--duration=0.5",
        "--stats-every=0",
        "--format=jsonl",
    ];
    let by_flags = start_and_configs(&run(&[&["run"], &flags[..]].concat()));
    let file = dir.join("run.toml");
    std::fs::write(
        &file,
        "# paths relative to this file\n[sensor]\nsensor = \"sim:scenes/scene.toml\"\n\n[rod]\nrod = \"rod.toml\"\n\n\
         [budget]\nscheme = \"rk4\"\nsegments = 8\nbudget_us = 400\n\n\
         [outputs]\nduration = 0.5\nstats_every = 0\nformat = \"jsonl\"\n",
    )
    .unwrap();
    // Run from elsewhere: the file's paths are its own.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .current_dir("/")
        .args(["run", "--config", file.to_str().unwrap()])
        .output()
        .unwrap();
    let by_file = start_and_configs(&o);
    let scene = dir.join("scenes/scene.toml");
    assert!(by_file.0.contains(&scene.display().to_string()), "{}", by_file.0);
    // The same start (but for the scene's path) and the same configuration throughout.
    let named = by_flags.0.replace(
        &root.join("calib/scenes/bota-sine.toml").display().to_string(),
        &scene.display().to_string(),
    );
    let named = named.replace("calib/scenes/bota-sine.toml", &scene.display().to_string());
    assert_eq!(named, by_file.0);
    assert!(!by_flags.1.is_empty() && !by_file.1.is_empty());
    assert!(by_flags.1.iter().chain(&by_file.1).all(|c| *c == ("rk4".to_owned(), 8)));
    // The printed configurations agree as well (the same run, said by --print-config).
    let printed = print_config(&["--config", file.to_str().unwrap()]);
    let printed_flags = rodshape()
        .current_dir(&dir)
        .args([
            "run",
            "--print-config",
            "--sensor=sim:scenes/scene.toml",
            "--rod=rod.toml",
        ])
        .args(&flags[2..])
        .output()
        .unwrap();
    assert_eq!(stdout(&printed_flags), printed);
}

#[test]
fn the_example_configuration_runs() {
    let o = run(&[
        "run",
        "--config",
        "calib/example-run.toml",
        "--duration=0.3",
        "--budget-us=1000",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("bota-sine.toml"), "{}", stderr(&o));
    let printed = print_config(&["--config", "calib/example-run.toml"]);
    assert!(
        printed.contains("\nduration = 5.0\n") && printed.contains("\nformat = \"none\"\n"),
        "{printed}"
    );
}

/// `rodshape run --config` on a file of `text`: fails with exit code 1, its message naming
/// each of `needles`.
fn refused(text: &str, extra: &[&str], needles: &[&str]) {
    let dir = ScratchDir::new("config-refused");
    let file = dir.join("run.toml");
    std::fs::write(&file, text).unwrap();
    let o = run(&[&["run", "--config", file.to_str().unwrap()], extra].concat());
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{text}: {err}");
    for needle in needles {
        assert!(err.contains(needle), "{text}: {needle:?} not in: {err}");
    }
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_wrong_key_or_value_is_refused_with_its_name_and_line() {
    // A typo in a key, in a group, a key outside its group.
    refused(
        "[sensor]\nsinc = 64\nsnic = 32\n",
        &[],
        &["line 3", "unknown key `snic` in [sensor]", "sinc"],
    );
    refused("\n[sensors]\nsinc = 64\n", &[], &["line 2", "unknown group [sensors]"]);
    refused(
        "duration = 2\n",
        &[],
        &["line 1", "`duration` goes in its group: [outputs]"],
    );
    refused(
        "[sensor]\nduration = 2\n",
        &[],
        &["line 2", "`duration` is a key of [outputs]"],
    );
    // A value of the wrong type.
    refused(
        "[sensor]\n\nsinc = \"64\"\n",
        &[],
        &["line 3", "[sensor] sinc", "a whole number"],
    );
    refused(
        "[budget]\nrealtime = 1\n",
        &[],
        &["line 2", "[budget] realtime", "true or false"],
    );
    refused(
        "[outputs]\nrecord = 3\n",
        &[],
        &["line 2", "[outputs] record", "a string"],
    );
    // Not TOML.
    refused("[outputs\n", &[], &["line 1"]);
    // Out of the flag's range: clap's own parser, said with the key and line.
    refused("[sensor]\nsinc = 2\n", &[], &["line 2", "[sensor] sinc", "8..=4096"]);
    refused(
        "[budget]\nscheme = \"rk5\"\n",
        &[],
        &["line 2", "[budget] scheme", "rk5"],
    );
    // Refused by the daemon configuration's own validate, said with the flag and the key.
    refused(
        "[outputs]\nformat = \"none\"\n\nduration = -1\n",
        &[],
        &["--duration -1", "[outputs] duration is set in", "line 4"],
    );
    refused(
        "[budget]\nscheme = \"rk4\"\nsegments = 8\nbudget_us = -1\n",
        &["--duration=1"],
        &["--budget-us -1", "budget_ns", "[budget] budget_us is set in", "line 4"],
    );
    // The command line's value is the one refused: the file's line is not blamed.
    let dir = ScratchDir::new("config-blame");
    let file = dir.join("run.toml");
    std::fs::write(&file, "[outputs]\nduration = 1\n").unwrap();
    let o = run(&["run", "--config", file.to_str().unwrap(), "--duration=-2"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("--duration -2") && !stderr(&o).contains("line 2"),
        "{}",
        stderr(&o)
    );
    // A missing file.
    let o = run(&["run", "--config", dir.join("none.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("none.toml"), "{}", stderr(&o));
}
