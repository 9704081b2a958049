//! The viewer serves only its own page: a WebSocket whose Origin is another page
//! (any site open in the user's browser) is refused with 403, and so is any request
//! naming a Host the viewer does not serve (what a DNS-rebinding page sends); a
//! request without a Host is refused with 400. The viewer's own origin, and a
//! client that sends no Origin (not a browser), get the stream.

use crate::viewer_support;

use viewer_support::{Fed, frames, get, upgrade, websocket};

#[test]
fn a_foreign_origin_is_refused_and_the_own_origin_served() {
    let fed = Fed::start();
    let a = fed.address();
    let port = a.port();
    for foreign in [
        "http://evil.example".to_owned(),
        format!("http://evil.example:{port}"),
        // The same host on another port is another origin.
        format!("http://127.0.0.1:{}", port.wrapping_add(1)),
        format!("https://127.0.0.1:{port}"),
        // Sandboxed frames and local files.
        "null".to_owned(),
    ] {
        assert_eq!(
            websocket(a, "/ws", Some(&foreign)).err(),
            Some(403),
            "Origin {foreign} is refused"
        );
        let r = upgrade(a, "/ws", Some(&a.to_string()), Some(&foreign));
        assert_eq!(r.status, 403, "Origin {foreign}: {r:?}");
    }
    // The page's own origin (as the browser sends it), and no Origin at all.
    for own in [Some(format!("http://{a}")), None] {
        let mut ws = websocket(a, "/ws", own.as_deref()).unwrap_or_else(|s| panic!("Origin {own:?} refused with {s}"));
        let seqs = frames(&mut ws, 3);
        assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    }
    // A page opened as http://localhost:PORT/ sends that Host and Origin.
    let localhost = format!("localhost:{port}");
    let r = upgrade(a, "/ws", Some(&localhost), Some(&format!("http://{localhost}")));
    assert_eq!(r.status, 101, "{r:?}");
}

#[test]
fn a_foreign_or_missing_host_is_refused() {
    let fed = Fed::start();
    let a = fed.address();
    let port = a.port();
    for foreign in [
        format!("evil.example:{port}"),
        "evil.example".to_owned(),
        format!("127.0.0.1:{}", port.wrapping_add(1)),
        "127.0.0.1".to_owned(),
        format!("10.1.2.3:{port}"),
    ] {
        let r = upgrade(a, "/ws", Some(&foreign), Some(&format!("http://{foreign}")));
        assert_eq!(r.status, 403, "WebSocket with Host {foreign}: {r:?}");
        let r = get(a, "/", &[&format!("Host: {foreign}")]);
        assert_eq!(r.status, 403, "page with Host {foreign}: {r:?}");
        assert!(
            r.text.contains(&format!("127.0.0.1:{port}")),
            "the refusal names the host served: {r:?}"
        );
    }
    let r = upgrade(a, "/ws", None, None);
    assert_eq!(r.status, 400, "WebSocket without Host: {r:?}");
    let r = get(a, "/", &[]);
    assert_eq!(r.status, 400, "page without Host: {r:?}");
    // The Host it serves, by address and, on loopback, as localhost.
    for own in [a.to_string(), format!("localhost:{port}"), format!("LocalHost:{port}")] {
        let r = get(a, "/", &[&format!("Host: {own}")]);
        assert_eq!(r.status, 200, "page with Host {own}: {r:?}");
        assert!(r.text.contains("<canvas"));
        let r = upgrade(a, "/ws", Some(&own), Some(&format!("http://{own}")));
        assert_eq!(r.status, 101, "WebSocket with Host {own}: {r:?}");
    }
}
