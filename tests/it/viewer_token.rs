//! A viewer with a token serves only who presents it: the daemon prints the URL with
//! `?token=...`, the page and the WebSocket are refused without it (or with another),
//! and served with it. On loopback with `--viewer-token` here (the tests bind only
//! 127.0.0.1); that a non-loopback address requires one is checked in the viewer's
//! unit tests (`token_required`), on the decision itself.

use crate::viewer_support;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use viewer_support::{frames, get, websocket};

const TOKEN: &str = "rodshape-test_token.0123~abcdef";

/// `rodshape run --viewer 127.0.0.1:0` with these arguments; the URL it prints.
fn daemon(args: &[&str]) -> (Kill, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--viewer", "127.0.0.1:0", "--scheme", "rk4", "--segments", "8"])
        .args(["--format", "none", "--stats-every", "0", "--duration", "120"])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = BufReader::new(child.stderr.take().unwrap());
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in stderr.lines() {
            let Ok(line) = line else { break };
            eprintln!("[daemon] {line}");
            if let Some(url) = line.split("viewer on ").nth(1) {
                let _ = tx.send(url.split_whitespace().next().unwrap_or("").to_owned());
            }
        }
    });
    let url = rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the daemon says where the viewer is");
    (Kill(child), url)
}

struct Kill(Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn address(url: &str) -> SocketAddr {
    let rest = url.strip_prefix("http://").expect("an http URL");
    rest.split('/').next().unwrap().parse().expect("HOST:PORT in the URL")
}

#[test]
fn with_a_token_only_who_presents_it_is_served() {
    let (_daemon, url) = daemon(&["--viewer-token", TOKEN]);
    assert!(
        url.ends_with(&format!("/?token={TOKEN}")),
        "the printed URL carries the token: {url}"
    );
    let a = address(&url);
    let host = format!("Host: {a}");
    for path in ["/", "/?token=", "/?token=rodshape-test_token.0123~abcdeg", "/?tokens=x"] {
        let r = get(a, path, &[&host]);
        assert_eq!(r.status, 403, "GET {path}: {r:?}");
        assert!(r.text.contains("?token="), "the refusal says what to open: {r:?}");
    }
    for path in [format!("/?token={TOKEN}"), format!("/index.html?x=1&token={TOKEN}")] {
        let r = get(a, &path, &[&host]);
        assert_eq!(r.status, 200, "GET {path}: {r:?}");
        assert!(r.text.contains("<canvas"));
    }
    let origin = format!("http://{a}");
    for path in ["/ws", "/ws?token=nope", "/ws?token="] {
        assert_eq!(websocket(a, path, Some(&origin)).err(), Some(403), "WebSocket {path}");
    }
    let mut ws = websocket(a, &format!("/ws?token={TOKEN}"), Some(&origin)).expect("the WebSocket with the token");
    frames(&mut ws, 5);
}

#[test]
fn without_a_token_on_loopback_none_is_asked() {
    let (_daemon, url) = daemon(&[]);
    assert!(!url.contains("token"), "{url}");
    let a = address(&url);
    assert_eq!(get(a, "/", &[&format!("Host: {a}")]).status, 200);
    let mut ws = websocket(a, "/ws", Some(&format!("http://{a}"))).expect("the WebSocket");
    frames(&mut ws, 2);
}

#[test]
fn a_weak_or_unsafe_token_is_refused_with_the_rule() {
    for bad in [
        "short",
        "with space in it, long enough",
        "percent%20encoded-long-enough",
        "",
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["run", "--duration", "0.2", "--format", "none", "--stats-every", "0"])
            .args(["--viewer", "127.0.0.1:0", "--viewer-token", bad])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--viewer-token {bad:?} accepted");
        assert!(
            stderr.contains("--viewer-token") && stderr.contains("at least 16"),
            "--viewer-token {bad:?}: {stderr}"
        );
    }
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--duration", "0.2", "--format", "none", "--viewer-token", TOKEN])
        .output()
        .unwrap();
    assert!(!out.status.success(), "--viewer-token without --viewer is refused");
}
