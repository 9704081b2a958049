//! `rodshape run --viewer` refuses what it cannot serve, at once and with a message
//! that names the address.

use std::net::TcpListener;
use std::process::Command;

fn run_viewer(address: &str) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--scheme", "rk4", "--segments", "8", "--duration", "0.2"])
        .args(["--format", "none", "--stats-every", "0", "--viewer", address])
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
    assert!(
        stderr.contains("viewer served 0 pages and 0 streams; refused 0 requests"),
        "the run ends saying what the viewer served: {stderr}"
    );
}

#[test]
fn localhost_resolves_to_loopback_and_is_served_by_that_name() {
    use std::io::{BufRead, BufReader, Read, Write};
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--scheme", "rk4", "--segments", "8", "--duration", "60"])
        .args(["--format", "none", "--stats-every", "0", "--viewer", "localhost:0"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut said = String::new();
    let mut line = String::new();
    while stderr.read_line(&mut line).unwrap_or(0) > 0 {
        said.push_str(&line);
        if line.contains("viewer on http://") {
            break;
        }
        line.clear();
    }
    let url = line
        .split("viewer on ")
        .nth(1)
        .map(str::trim)
        .unwrap_or_default()
        .to_owned();
    let port = url
        .strip_prefix("http://127.0.0.1:")
        .and_then(|t| t.trim_end_matches('/').parse::<u16>().ok());
    let served = port.map(|port| {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        write!(
            s,
            "GET / HTTP/1.1\r\nHost: localhost:{port}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut page = String::new();
        let _ = s.read_to_string(&mut page);
        page
    });
    let _ = child.kill();
    let _ = child.wait();
    let port = port.unwrap_or_else(|| panic!("localhost:0 is not served on 127.0.0.1: {said}"));
    assert!(!said.contains("warning"), "loopback gives no warning: {said}");
    let page = served.unwrap();
    assert!(
        page.starts_with("HTTP/1.1 200") && page.contains("<canvas"),
        "localhost:{port}: {page}"
    );
}
