//! `rodshape run --viewer` refuses what it cannot serve, at once and with a message
//! that names the address.

use std::net::TcpListener;
use std::process::Command;

fn run_viewer(address: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--scheme", "rk4", "--segments", "8", "--duration", "0.2"])
        .args(["--output", "none", "--stats-every", "0", "--viewer", address])
        .output()
        .unwrap()
}

#[test]
fn a_bad_address_is_an_error_naming_it() {
    let out = run_viewer("localhost-ish");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("\"localhost-ish\"") && stderr.contains("HOST:PORT"),
        "{stderr}"
    );
}

#[test]
fn a_taken_port_is_an_error_naming_it() {
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let address = taken.local_addr().unwrap().to_string();
    let out = run_viewer(&address);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("cannot serve the viewer on {address}")),
        "{stderr}"
    );
}

#[test]
fn a_free_loopback_port_serves_and_the_run_ends() {
    let out = run_viewer("127.0.0.1:0");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("viewer on http://127.0.0.1:"), "{stderr}");
}
