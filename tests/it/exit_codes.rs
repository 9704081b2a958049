//! `rodshape run`'s exit codes, which a supervisor reads to tell a restart from a fix
//! (docs/deploying.md, "Exit codes"): 0 a clean stop, 1 bad configuration or input, 2 the
//! sensor never delivered, 3 a recording error with `--stop-on-record-error`. Through the
//! real binary.

use std::os::unix::process::CommandExt;
use std::process::Output;

use crate::common::{ScratchDir, rodshape};

fn run(args: &[&str]) -> Output {
    rodshape().args(args).output().unwrap()
}

fn said(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_clean_stop_is_0_and_bad_input_is_1() {
    let o = run(&["run", "--duration=0.3", "--scheme=rk4", "--segments=8", "--format=none"]);
    assert_eq!(o.status.code(), Some(0), "{}", said(&o));
    // Help and version are not errors.
    assert_eq!(run(&["run", "--help"]).status.code(), Some(0));
    assert_eq!(run(&["--version"]).status.code(), Some(0));
    // A flag clap refuses (clap's own code would be 2, which means here: no sensor).
    for args in [
        &["run", "--sinc", "x"][..],
        &["run", "--no-such-flag"][..],
        &["run", "--overwrite"][..],
        &["no-such-command"][..],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", said(&o));
    }
    // A value the checks refuse, a file that is not there.
    for args in [
        &["run", "--duration=-1"][..],
        &["run", "--rod=/nonexistent/rod.toml"][..],
        &["run", "--sensor=sim:/nonexistent/scene.toml"][..],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", said(&o));
        assert!(said(&o).contains("rodshape: error:"), "{}", said(&o));
    }
}

#[test]
fn a_sensor_that_never_delivers_is_2() {
    for wait in ["0", "0.3"] {
        let o = run(&[
            "run",
            "--sensor=bota:/dev/rodshape-no-such-port",
            "--scheme=rk4",
            "--segments=8",
            &format!("--wait-for-sensor={wait}"),
        ]);
        assert_eq!(o.status.code(), Some(2), "{}", said(&o));
        assert!(said(&o).contains("/dev/rodshape-no-such-port"), "{}", said(&o));
    }
    // An ATI sensor that does not answer: opened (UDP), but no sample before the run ends.
    let o = run(&[
        "run",
        "--sensor=ati:127.0.0.1:1",
        "--scheme=rk4",
        "--segments=8",
        "--duration=0.5",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", said(&o));
}

#[test]
fn a_recording_error_that_stops_the_run_is_3() {
    // The recording outgrows the file size limit (RLIMIT_FSIZE) a moment into the run: a
    // write fails (EFBIG) as on a full disk, without needing one.
    let dir = ScratchDir::new("exit-record");
    for stop in [true, false] {
        let record = dir.join(format!("run-{stop}.jsonl"));
        let mut cmd = rodshape();
        cmd.args([
            "run",
            "--duration=3",
            "--scheme=rk4",
            "--segments=8",
            "--format=none",
            "--record",
        ])
        .arg(&record);
        if stop {
            cmd.arg("--stop-on-record-error");
        }
        // SAFETY: two async-signal-safe calls in the child before exec; an ignored SIGXFSZ
        // stays ignored across exec, so the write fails instead of killing the process.
        unsafe {
            cmd.pre_exec(|| {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let limit = libc::rlimit {
                    rlim_cur: 256 << 10,
                    rlim_max: 256 << 10,
                };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &limit) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let o = cmd.output().unwrap();
        let text = said(&o);
        assert!(text.contains("recorder"), "{text}");
        if stop {
            assert_eq!(o.status.code(), Some(3), "{text}");
            assert!(text.contains("--stop-on-record-error"), "{text}");
        } else {
            assert_eq!(
                o.status.code(),
                Some(0),
                "the run goes on without its recording: {text}"
            );
        }
    }
}
