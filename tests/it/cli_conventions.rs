//! One convention across subcommands: the flag names, the old spellings kept as aliases
//! with a note, the scheme lists taken from `Scheme::ALL`, the units and signs in every
//! subcommand's `--help`.

use std::process::Command;

use rodshape::Scheme;

fn rodshape(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn old_flag_names_still_work_and_say_what_they_became() {
    let (ok, stdout, stderr) = rodshape(&[
        "run",
        "--duration",
        "0.3",
        "--stats-every",
        "0",
        "--accuracy",
        "1e-3",
        "--output",
        "jsonl",
    ]);
    assert!(ok, "{stderr}");
    assert!(stderr.contains("`run --accuracy` is now `run --tip-error`"), "{stderr}");
    assert!(stderr.contains("`run --output` is now `run --format`"), "{stderr}");
    assert!(
        stdout.lines().count() > 10,
        "the alias --output jsonl printed no estimates"
    );
    // The new names print no note.
    let (ok, _, stderr) = rodshape(&[
        "run",
        "--duration",
        "0.2",
        "--stats-every",
        "0",
        "--tip-error",
        "1e-3",
        "--format",
        "none",
    ]);
    assert!(ok, "{stderr}");
    assert!(!stderr.contains("note: `run"), "{stderr}");
}

#[test]
fn every_scheme_flag_lists_every_scheme() {
    for sub in [
        &["run"][..],
        &["shape"],
        &["sweep"],
        &["replay"],
        &["bench", "latency"],
        &["calibrate", "simulate"],
        &["calibrate", "stiffness"],
        &["calibrate", "check"],
    ] {
        let mut args = sub.to_vec();
        args.push("--help");
        let (ok, help, stderr) = rodshape(&args);
        assert!(ok, "{sub:?}: {stderr}");
        for s in Scheme::ALL {
            assert!(help.contains(s.name()), "{sub:?} --help does not list {s}:\n{help}");
        }
    }
    let (ok, _, stderr) = rodshape(&["shape", "--scheme", "rk5", "--wrench", "0,0,0,0,0,0"]);
    assert!(!ok);
    assert!(stderr.contains("rk4-quat"), "the refusal lists the schemes: {stderr}");
}

#[test]
fn every_subcommand_help_gives_units_and_signs() {
    for sub in [
        &["run"][..],
        &["shape"],
        &["sweep"],
        &["replay"],
        &["bench", "latency"],
        &["calibrate", "simulate"],
        &["calibrate", "tare"],
        &["calibrate", "stiffness"],
        &["calibrate", "check"],
    ] {
        let mut args = sub.to_vec();
        args.push("--help");
        let (ok, help, stderr) = rodshape(&args);
        assert!(ok, "{sub:?}: {stderr}");
        assert!(
            help.contains("Units are SI") && help.contains("moment taken about p0"),
            "{sub:?} --help has no units and sign conventions:\n{help}"
        );
    }
}

#[test]
fn bad_addresses_are_refused_before_the_sensor_and_the_planner() {
    for (flag, value, said) in [
        ("--publish", "udp://127.0.0.1", "the port is missing"),
        ("--publish", "tcp://127.0.0.1:9", "--publish"),
        ("--viewer", "127.0.0.1:notaport", "--viewer"),
        ("--foxglove", "nowhere", "expected IP:PORT"),
    ] {
        let (ok, _, stderr) = rodshape(&["run", "--duration", "5", "--stats-every", "0", flag, value]);
        assert!(!ok, "{flag} {value} was accepted");
        assert!(stderr.contains(said), "{flag} {value}: {stderr}");
        assert!(
            !stderr.contains("planned in"),
            "{flag} {value} was refused only after planning: {stderr}"
        );
    }
}
