//! Who the viewer lets in: the address it binds (resolved once, at start), the Host
//! names and the origin of its own page, and the token a non-loopback viewer asks for.
//!
//! The rules, in the order a request meets them ([`route`]):
//! - a request must name a Host the viewer serves: the host given in `--viewer`, the
//!   bound address, and on loopback `localhost`, each with the bound port (a page of
//!   another site that re-resolves its own name to this machine sends its own name);
//!   any Host when bound to every interface (`0.0.0.0`), where the token decides;
//! - a request that carries an Origin (a browser always does for a WebSocket) must come
//!   from the viewer's own page, `http://` + the Host it asked for;
//! - with a token, the request must present it as `?token=...` (the page carries it
//!   from its own URL into the WebSocket's);
//! - a client that sends no Origin is not a browser page and gets the stream when the
//!   rest holds (the token is what keeps other machines out).

use std::io::Read;
use std::net::{SocketAddr, ToSocketAddrs};

use super::ViewerError;

/// Fewest characters of a token.
pub const MIN_TOKEN_LEN: usize = 16;

/// Most characters of a token.
pub const MAX_TOKEN_LEN: usize = 256;

/// Random bytes of a generated token (written as twice as many hex digits).
const TOKEN_BYTES: usize = 16;

/// Whether a viewer bound to `address` must ask for a token: every address but loopback
/// (an IPv4-mapped loopback address is loopback).
pub fn token_required(address: &SocketAddr) -> bool {
    !address.ip().to_canonical().is_loopback()
}

/// `HOST:PORT` split into the host (brackets of an IPv6 literal removed) and the port
/// (`None` when absent); `None` when it is not of that form.
pub(crate) fn split_authority(s: &str) -> Option<(&str, Option<&str>)> {
    if let Some(rest) = s.strip_prefix('[') {
        let (host, after) = rest.split_once(']')?;
        return match after {
            "" => Some((host, None)),
            _ => Some((host, Some(after.strip_prefix(':')?))),
        };
    }
    match s.rsplit_once(':') {
        // An IPv6 literal needs its brackets (else its last group would be the port).
        Some((host, _)) if host.contains(':') => None,
        Some((host, port)) => Some((host, Some(port))),
        None => Some((s, None)),
    }
}

/// A `--viewer` address, resolved once: the candidates to bind, IPv4 first (what
/// `http://localhost:PORT/` reaches in every browser).
#[derive(Clone, Debug)]
pub struct ViewerAddress {
    given: String,
    host: String,
    candidates: Vec<SocketAddr>,
}

impl ViewerAddress {
    /// Parses `HOST:PORT` (`[IPv6]:PORT` for an IPv6 literal) and resolves HOST.
    pub fn resolve(address: &str) -> Result<Self, ViewerError> {
        let bad = |message: String| ViewerError::BadAddress {
            address: address.to_owned(),
            message,
        };
        let (host, port) = split_authority(address).ok_or_else(|| bad("an IPv6 address needs brackets".into()))?;
        let port = port.ok_or_else(|| bad("no port".into()))?;
        let port: u16 = port
            .parse()
            .map_err(|_| bad(format!("port {port:?} is not a number from 0 to 65535")))?;
        if host.is_empty() {
            return Err(bad("no host".into()));
        }
        let mut candidates: Vec<SocketAddr> = (host, port)
            .to_socket_addrs()
            .map_err(|e| bad(format!("cannot resolve {host:?}: {e}")))?
            .collect();
        if candidates.is_empty() {
            return Err(bad(format!("{host:?} resolves to no address")));
        }
        candidates.sort_by_key(|a| !a.is_ipv4());
        candidates.dedup();
        Ok(Self {
            given: address.to_owned(),
            host: host.to_ascii_lowercase(),
            candidates,
        })
    }

    /// The address as given.
    pub fn given(&self) -> &str {
        &self.given
    }

    /// The resolved addresses, in the order they are tried.
    pub fn candidates(&self) -> &[SocketAddr] {
        &self.candidates
    }

    /// The Host names and port a viewer bound from this address to `bound` serves.
    pub(crate) fn served(&self, bound: SocketAddr) -> Served {
        Served::new(Some(&self.host), bound)
    }
}

/// A secret the page presents (`?token=...`): the characters a URL carries as they
/// are (`A-Z a-z 0-9 - . _ ~`), [`MIN_TOKEN_LEN`] to [`MAX_TOKEN_LEN`] of them.
#[derive(Clone, PartialEq, Eq)]
pub struct ViewerToken(String);

impl std::fmt::Debug for ViewerToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("ViewerToken(..)")
    }
}

impl ViewerToken {
    /// A token chosen by the user, checked.
    pub fn new(token: &str) -> Result<Self, ViewerError> {
        let n = token.chars().count();
        let rule = format!(
            "a token is {MIN_TOKEN_LEN} to {MAX_TOKEN_LEN} characters of A-Z a-z 0-9 - . _ ~ \
             (at least {MIN_TOKEN_LEN}; leave the flag out to have one generated)"
        );
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | '_' | '~')))
        {
            return Err(ViewerError::BadToken(format!(
                "{c:?} cannot be in a URL as it is: {rule}"
            )));
        }
        if !(MIN_TOKEN_LEN..=MAX_TOKEN_LEN).contains(&n) {
            return Err(ViewerError::BadToken(format!("{n} characters: {rule}")));
        }
        Ok(Self(token.to_owned()))
    }

    /// A fresh token: 16 bytes from `/dev/urandom`, in hex (32 characters).
    pub fn generate() -> Result<Self, ViewerError> {
        let mut bytes = [0u8; TOKEN_BYTES];
        std::fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut bytes))
            .map_err(|e| ViewerError::BadToken(format!("cannot generate one from /dev/urandom: {e}")))?;
        Ok(Self(bytes.iter().map(|b| format!("{b:02x}")).collect()))
    }

    /// The token.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether `presented` is this token; its time does not depend on where they differ.
    pub(crate) fn matches(&self, presented: &str) -> bool {
        let (a, b) = (self.0.as_bytes(), presented.as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
    }
}

/// The Host names and port a viewer serves.
#[derive(Clone, Debug)]
pub(crate) struct Served {
    port: u16,
    /// Lower case, IPv6 literals without brackets.
    names: Vec<String>,
    /// Bound to every interface: any name (the token decides).
    any_host: bool,
}

impl Served {
    /// What a server bound to `bound` serves: `host` (the name it was given, if any), the
    /// bound address, and on loopback `localhost`, each with the bound port; any name when
    /// bound to every interface.
    pub(crate) fn new(host: Option<&str>, bound: SocketAddr) -> Self {
        let ip = bound.ip().to_canonical();
        let mut names = vec![bound.ip().to_string(), ip.to_string()];
        names.extend(host.map(str::to_ascii_lowercase));
        if ip.is_loopback() {
            names.push("localhost".into());
        }
        names.sort();
        names.dedup();
        Served {
            port: bound.port(),
            names,
            any_host: ip.is_unspecified(),
        }
    }

    /// `HOST:PORT` of the first name (what a refusal names).
    fn example(&self, bound: SocketAddr) -> String {
        if self.any_host {
            return format!("THIS-MACHINE:{}", self.port);
        }
        bound.to_string()
    }

    /// Whether `host` (a Host header) names this viewer.
    pub(crate) fn serves(&self, host: &str) -> bool {
        let Some((name, port)) = split_authority(host.trim()) else {
            return false;
        };
        let port = match port {
            None => 80,
            Some(p) => match p.parse::<u16>() {
                Ok(p) => p,
                Err(_) => return false,
            },
        };
        let name = name.to_ascii_lowercase();
        let name = name.strip_suffix('.').unwrap_or(&name);
        port == self.port && !name.is_empty() && (self.any_host || self.names.iter().any(|n| n == name))
    }
}

/// Whether `origin` (an Origin header) is the page served as `host` (the request's Host).
fn same_origin(origin: &str, host: &str) -> bool {
    let Some(authority) = origin.trim().strip_prefix("http://") else {
        return false;
    };
    let parts = |s: &str| {
        let (name, port) = split_authority(s)?;
        let port: u16 = port.map_or(Some(80), |p| p.parse().ok())?;
        Some((name.to_ascii_lowercase(), port))
    };
    matches!((parts(authority), parts(host.trim())), (Some(a), Some(b)) if a == b)
}

/// The parts of a request head the viewer looks at.
#[derive(Debug, Default)]
pub(crate) struct Request {
    pub(crate) method: String,
    pub(crate) target: String,
    pub(crate) host: Option<String>,
    pub(crate) hosts: usize,
    pub(crate) origin: Option<String>,
    pub(crate) websocket_key: Option<String>,
    pub(crate) upgrade: bool,
}

impl Request {
    /// Parses a head (request line and header lines, up to the blank line).
    pub(crate) fn parse(head: &[u8]) -> Option<Self> {
        let text = std::str::from_utf8(head).ok()?;
        let mut lines = text.split("\r\n");
        let mut first = lines.next()?.split(' ');
        let method = first.next()?.to_owned();
        let target = first.next()?.to_owned();
        if !first.next()?.starts_with("HTTP/1.") {
            return None;
        }
        let mut r = Self {
            method,
            target,
            ..Self::default()
        };
        for line in lines.take_while(|l| !l.is_empty()) {
            let (name, value) = line.split_once(':')?;
            let value = value.trim();
            match name.to_ascii_lowercase().as_str() {
                "host" => {
                    r.hosts += 1;
                    r.host = Some(value.to_owned());
                }
                "origin" => r.origin = Some(value.to_owned()),
                "sec-websocket-key" => r.websocket_key = Some(value.to_owned()),
                "upgrade" => r.upgrade = value.eq_ignore_ascii_case("websocket"),
                _ => {}
            }
        }
        Some(r)
    }
}

/// What to do with a request.
#[derive(Debug, PartialEq)]
pub(crate) enum Route {
    /// Send the page.
    Page,
    /// Upgrade to the WebSocket with this key.
    Stream(String),
    /// Answer with this status and message, and close.
    Refuse(&'static str, String),
}

/// The value of `token=` in the query of `target`, if any.
fn presented_token(target: &str) -> Option<&str> {
    let (_, query) = target.split_once('?')?;
    query
        .split('&')
        .filter_map(|p| p.split_once('='))
        .find(|(k, _)| *k == "token")
        .map(|(_, v)| v)
}

const BAD: &str = "400 Bad Request";
const FORBIDDEN: &str = "403 Forbidden";

/// The request's Host when the method is GET and the Host is one `served` serves; else the
/// refusal (`what` begins it: "this viewer serves http://").
fn served_host<'a>(r: &'a Request, served: &Served, bound: SocketAddr, what: &str) -> Result<&'a str, Route> {
    if r.method != "GET" {
        return Err(Route::Refuse(
            "405 Method Not Allowed",
            format!("only GET is served, not {}", r.method),
        ));
    }
    let host = match (&r.host, r.hosts) {
        (Some(h), 1) => h,
        (None, _) => return Err(Route::Refuse(BAD, "a request needs a Host header".into())),
        _ => return Err(Route::Refuse(BAD, "a request has one Host header".into())),
    };
    if !served.serves(host) {
        return Err(Route::Refuse(
            FORBIDDEN,
            format!("{what}{}/ and not Host {host:?}", served.example(bound)),
        ));
    }
    Ok(host)
}

/// The decision on one request (see the module's rules).
pub(crate) fn route(r: &Request, served: &Served, bound: SocketAddr, token: Option<&ViewerToken>) -> Route {
    let host = match served_host(r, served, bound, "this viewer serves http://") {
        Ok(h) => h,
        Err(refusal) => return refusal,
    };
    if let Some(origin) = &r.origin {
        if !same_origin(origin, host) {
            return Route::Refuse(
                FORBIDDEN,
                format!("only the viewer's own page (http://{host}) is served, not a page of {origin}"),
            );
        }
    }
    if let Some(token) = token {
        if !presented_token(&r.target).is_some_and(|t| token.matches(t)) {
            return Route::Refuse(
                FORBIDDEN,
                format!(
                    "this viewer needs its token: open the URL rodshape printed, http://{}/?token=...",
                    served.example(bound)
                ),
            );
        }
    }
    let path = r.target.split('?').next().unwrap_or("");
    match path {
        "/" | "/index.html" => Route::Page,
        "/ws" => match (&r.websocket_key, r.upgrade) {
            (Some(key), true) => Route::Stream(key.clone()),
            _ => Route::Refuse(
                BAD,
                "/ws is a WebSocket (Upgrade: websocket and a Sec-WebSocket-Key)".into(),
            ),
        },
        _ => Route::Refuse("404 Not Found", "not found".into()),
    }
}

/// The origins of the Foxglove app's web pages, let in by `--foxglove` without being named.
pub const FOXGLOVE_APP_ORIGINS: [&str; 2] = ["https://app.foxglove.dev", "https://studio.foxglove.dev"];

/// An origin as compared: trimmed, lower case, without a trailing `/`.
fn normal_origin(origin: &str) -> String {
    origin.trim().trim_end_matches('/').to_ascii_lowercase()
}

/// An origin a user lets in (`--foxglove-allow-origin`), checked: `http://` or `https://`
/// then `HOST[:PORT]`, nothing after; as compared (lower case, no trailing `/`).
pub fn allowed_origin(origin: &str) -> Result<String, String> {
    let o = normal_origin(origin);
    let authority = o
        .strip_prefix("https://")
        .or_else(|| o.strip_prefix("http://"))
        .ok_or_else(|| {
            format!("origin {origin:?}: expected http:// or https:// then HOST[:PORT], as a browser sends it")
        })?;
    let ok = !authority.is_empty()
        && !authority.contains(['/', '?', '#', '@', '*', ' '])
        && split_authority(authority).is_some_and(|(h, p)| !h.is_empty() && p.is_none_or(|p| p.parse::<u16>().is_ok()));
    if !ok {
        return Err(format!(
            "origin {origin:?}: expected http:// or https:// then HOST[:PORT] and nothing after \
             (several: comma-separated; no wildcard)"
        ));
    }
    Ok(o)
}

/// The decision on a request to the Foxglove WebSocket server: a GET naming a Host it serves
/// (as the viewer's); a browser page (a request with an Origin) only from the Foxglove app
/// ([`FOXGLOVE_APP_ORIGINS`]) or an origin in `allowed` (each as [`allowed_origin`] gives it);
/// a client without an Origin (not a browser) let in; any path, as a WebSocket upgrade.
pub(crate) fn route_foxglove(r: &Request, served: &Served, bound: SocketAddr, allowed: &[String]) -> Route {
    let host = match served_host(r, served, bound, "this Foxglove WebSocket server serves ws://") {
        Ok(h) => h,
        Err(refusal) => return refusal,
    };
    if let Some(origin) = &r.origin {
        let o = normal_origin(origin);
        if !(FOXGLOVE_APP_ORIGINS.contains(&o.as_str()) || allowed.contains(&o)) {
            return Route::Refuse(
                FORBIDDEN,
                format!(
                    "a browser page of {origin} is not let in: only the Foxglove app ({}) and the \
                     origins given with --foxglove-allow-origin",
                    FOXGLOVE_APP_ORIGINS.join(", ")
                ),
            );
        }
    }
    match (&r.websocket_key, r.upgrade) {
        (Some(key), true) => Route::Stream(key.clone()),
        _ => Route::Refuse(
            BAD,
            format!("ws://{host}/ is a Foxglove WebSocket server: open it in the Foxglove app"),
        ),
    }
}

/// The address a refusal or the URL names for `bound`.
pub(crate) fn url(bound: SocketAddr, token: Option<&ViewerToken>) -> String {
    match token {
        Some(t) => format!("http://{bound}/?token={}", t.as_str()),
        None => format!("http://{bound}/"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn addr(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn a_token_is_required_off_loopback_only() {
        for open in ["127.0.0.1:8080", "127.3.4.5:1", "[::1]:8080", "[::ffff:127.0.0.1]:80"] {
            assert!(!token_required(&addr(open)), "{open}");
        }
        for guarded in [
            "0.0.0.0:8080",
            "[::]:8080",
            "192.168.1.20:8080",
            "10.0.0.1:80",
            "[fe80::1]:80",
            "[::ffff:10.0.0.1]:80",
        ] {
            assert!(token_required(&addr(guarded)), "{guarded}");
        }
    }

    #[test]
    fn authorities_split() {
        assert_eq!(split_authority("localhost:80"), Some(("localhost", Some("80"))));
        assert_eq!(split_authority("[::1]:80"), Some(("::1", Some("80"))));
        assert_eq!(split_authority("[::1]"), Some(("::1", None)));
        assert_eq!(split_authority("host"), Some(("host", None)));
        assert_eq!(split_authority("::1:80"), None);
        assert_eq!(split_authority("[::1]80"), None);
    }

    #[test]
    fn addresses_resolve_once_ipv4_first() {
        let a = ViewerAddress::resolve("localhost:0").unwrap();
        assert!(a.candidates().iter().all(|c| c.ip().is_loopback()), "{a:?}");
        assert!(a.candidates()[0].is_ipv4(), "{a:?}");
        let a = ViewerAddress::resolve("[::1]:9").unwrap();
        assert_eq!(a.candidates(), [addr("[::1]:9")]);
        for (bad, why) in [
            ("localhost", "no port"),
            ("127.0.0.1:", "port \"\""),
            ("127.0.0.1:70000", "port \"70000\""),
            (":80", "no host"),
            ("::1:80", "brackets"),
        ] {
            let e = ViewerAddress::resolve(bad).unwrap_err().to_string();
            assert!(e.contains(why) && e.contains("HOST:PORT"), "{bad}: {e}");
        }
    }

    #[test]
    fn tokens_are_url_safe_and_long_enough() {
        assert!(ViewerToken::new("abcdefghijklmnop").is_ok());
        assert!(ViewerToken::new("A-._~0123456789zZ").is_ok());
        for bad in [
            "abcdefghijklmno",
            "abcdefghijklmnop q",
            "abcdefghijklmnop%",
            "abcdefghijklmnopé",
            "",
        ] {
            let e = ViewerToken::new(bad).unwrap_err().to_string();
            assert!(e.contains("at least 16"), "{bad:?}: {e}");
        }
        assert!(ViewerToken::new(&"a".repeat(MAX_TOKEN_LEN + 1)).is_err());
        let (a, b) = (ViewerToken::generate().unwrap(), ViewerToken::generate().unwrap());
        assert_ne!(a, b);
        assert_eq!(a.as_str().len(), 2 * TOKEN_BYTES);
        assert!(ViewerToken::new(a.as_str()).is_ok(), "a generated token is a valid one");
        assert!(a.matches(a.as_str()) && !a.matches(b.as_str()) && !a.matches(""));
        assert_eq!(format!("{a:?}"), "ViewerToken(..)", "debug output hides it");
    }

    fn request(target: &str, host: Option<&str>, origin: Option<&str>) -> Request {
        let mut head = format!("GET {target} HTTP/1.1\r\n");
        if let Some(h) = host {
            head += &format!("Host: {h}\r\n");
        }
        if let Some(o) = origin {
            head += &format!("Origin: {o}\r\n");
        }
        head += "Upgrade: websocket\r\nSec-WebSocket-Key: k\r\n\r\n";
        Request::parse(head.as_bytes()).unwrap()
    }

    #[test]
    fn foxglove_lets_in_native_clients_and_its_app() {
        let bound = addr("127.0.0.1:8765");
        let served = Served::new(None, bound);
        let mine = allowed_origin("HTTP://Lab-PC.local:3000/").unwrap();
        assert_eq!(mine, "http://lab-pc.local:3000");
        let go = |h: &str, o: Option<&str>| match route_foxglove(
            &request("/", Some(h), o),
            &served,
            bound,
            std::slice::from_ref(&mine),
        ) {
            Route::Stream(_) => "stream".to_owned(),
            Route::Refuse(s, _) => s[..3].to_owned(),
            Route::Page => "page".to_owned(),
        };
        for host in ["127.0.0.1:8765", "localhost:8765"] {
            assert_eq!(go(host, None), "stream", "{host}");
            assert_eq!(go(host, Some("https://app.foxglove.dev")), "stream");
            assert_eq!(go(host, Some("https://app.foxglove.dev/")), "stream");
            assert_eq!(go(host, Some("http://lab-pc.local:3000")), "stream");
            for foreign in [
                "http://evil.example",
                "https://app.foxglove.dev.evil.example",
                "null",
                "http://app.foxglove.dev",
            ] {
                assert_eq!(go(host, Some(foreign)), "403", "{foreign}");
            }
        }
        assert_eq!(go("evil.example:8765", None), "403");
        assert_eq!(go("127.0.0.1:8766", None), "403");
        for bad in [
            "*",
            "https://",
            "ftp://x",
            "https://a/b",
            "https://a:99999",
            "app.foxglove.dev",
        ] {
            assert!(allowed_origin(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn routes() {
        let bound = addr("127.0.0.1:8080");
        let served = ViewerAddress::resolve("localhost:8080").unwrap().served(bound);
        let status = |r: Route| match r {
            Route::Page => "page".to_owned(),
            Route::Stream(_) => "stream".to_owned(),
            Route::Refuse(s, _) => s[..3].to_owned(),
        };
        let go = |t: &str, h: Option<&str>, o: Option<&str>, token: Option<&ViewerToken>| {
            status(route(&request(t, h, o), &served, bound, token))
        };
        let own = Some("http://localhost:8080");
        assert_eq!(go("/", Some("localhost:8080"), None, None), "page");
        assert_eq!(go("/ws", Some("localhost:8080"), own, None), "stream");
        assert_eq!(
            go("/ws", Some("127.0.0.1:8080"), Some("http://127.0.0.1:8080"), None),
            "stream"
        );
        assert_eq!(
            go("/ws", Some("localhost:8080"), Some("http://127.0.0.1:8080"), None),
            "403"
        );
        assert_eq!(
            go("/ws", Some("localhost:8080"), Some("http://localhost:8080/"), None),
            "403"
        );
        assert_eq!(
            go("/ws", Some("evil.example:8080"), Some("http://evil.example:8080"), None),
            "403"
        );
        assert_eq!(go("/ws", None, own, None), "400");
        assert_eq!(go("/nothing", Some("localhost:8080"), None, None), "404");
        let t = ViewerToken::new("0123456789abcdef").unwrap();
        assert_eq!(go("/ws", Some("localhost:8080"), own, Some(&t)), "403");
        assert_eq!(
            go("/ws?token=0123456789abcdeF", Some("localhost:8080"), own, Some(&t)),
            "403"
        );
        assert_eq!(
            go("/ws?token=0123456789abcdef", Some("localhost:8080"), own, Some(&t)),
            "stream"
        );
        assert_eq!(
            go("/?a=b&token=0123456789abcdef", Some("localhost:8080"), None, Some(&t)),
            "page"
        );
        // Bound to every interface: any Host, the token decides; the origin still the page's own.
        let bound = addr("0.0.0.0:8080");
        let served = ViewerAddress::resolve("0.0.0.0:8080").unwrap().served(bound);
        let go = |target: &str, h: &str, o: &str| {
            status(route(&request(target, Some(h), Some(o)), &served, bound, Some(&t)))
        };
        let (host, origin) = ("lab-pc.local:8080", "http://lab-pc.local:8080");
        assert_eq!(go("/ws?token=0123456789abcdef", host, origin), "stream");
        assert_eq!(go("/ws", host, origin), "403");
        assert_eq!(go("/ws?token=0123456789abcdef", host, "http://evil.example"), "403");
        assert_eq!(
            go(
                "/ws?token=0123456789abcdef",
                "lab-pc.local:9090",
                "http://lab-pc.local:9090"
            ),
            "403"
        );
    }
}
