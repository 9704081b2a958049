//! The live viewer end to end in a real browser: the daemon binary on the embedded
//! simulated sensor with `--viewer`, headless Chromium driven over the DevTools
//! protocol, and the page's test hook (`window.rodshapeLastDrawn`, mirrored into
//! `#hook`) compared with what the daemon published on stdout for the same seq.
//! The page must also reconnect by itself when the daemon restarts, fit the view to
//! the shape on start, and switch to top, side and front views by one key each,
//! drawing those as exact orthographic projections of the published shape.
//! A screenshot goes to the test output directory (target/tmp/viewer_browser.png).
//! With `--viewer-token`, the page opened with `?token=` carries the token into its
//! WebSocket and draws; opened without it, the viewer refuses it.
//!
//! Needs Debian's Chromium at /usr/bin/chromium (`RODSHAPE_CHROMIUM` names another
//! binary). Where it is missing the test says so on stderr and skips the browser
//! part, unless `RODSHAPE_REQUIRE_BROWSER=1` (set by `.ci/run`, which installs
//! Chromium): then a missing browser is a failure.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use tungstenite::{Message, WebSocket};

/// Debian's Chromium; `RODSHAPE_CHROMIUM` overrides the path.
const CHROMIUM: &str = "/usr/bin/chromium";

/// The browser to drive, or `None` (after saying so on stderr) when it is missing
/// and `RODSHAPE_REQUIRE_BROWSER` is not `1`; with it, a missing browser panics.
fn chromium() -> Option<PathBuf> {
    let path = PathBuf::from(std::env::var_os("RODSHAPE_CHROMIUM").unwrap_or_else(|| CHROMIUM.into()));
    if path.is_file() {
        return Some(path);
    }
    let how = "install it (as root: apt-get update && apt-get install -y chromium chromium-driver), \
               or point RODSHAPE_CHROMIUM at a Chromium binary, then run \
               `cargo test --test viewer_browser -- --nocapture`";
    if std::env::var("RODSHAPE_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
        panic!(
            "{} is missing and RODSHAPE_REQUIRE_BROWSER=1 requires the browser test: {how}",
            path.display()
        );
    }
    // Written to stderr directly, not through eprintln!, so that the test
    // harness's output capture does not hide it in a passing run.
    let _ = writeln!(
        std::io::stderr(),
        "\n*** viewer_browser: SKIPPED, the browser part did not run: {} is missing.\n\
         *** To run it: {how}.\n\
         *** (RODSHAPE_REQUIRE_BROWSER=1, as .ci/run sets, makes a missing browser a failure.)\n",
        path.display()
    );
    None
}

/// What the daemon published for one seq.
#[derive(Clone)]
struct Line {
    tip: [f64; 3],
    true_tip: Option<[f64; 3]>,
    positions: Vec<[f64; 3]>,
    wrench: [f64; 6],
    /// With `--uncertainty`: the tip's position covariance, rows.
    tip_covariance: Option<[[f64; 3]; 3]>,
    /// With `--actuation`: the actuators' values the shape was estimated with.
    actuation: Vec<f64>,
}

/// What the daemon published, by seq.
type Published = Arc<Mutex<HashMap<u64, Line>>>;

struct Daemon {
    child: Child,
    published: Published,
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn vec3(v: &Value) -> [f64; 3] {
    let a = v.as_array().expect("a 3-vector");
    [a[0].as_f64().unwrap(), a[1].as_f64().unwrap(), a[2].as_f64().unwrap()]
}

/// Starts `rodshape run --viewer` and waits until it serves the page.
fn start_daemon(port: u16) -> Daemon {
    start_daemon_with(port, &[])
}

/// [`start_daemon`] with more arguments.
fn start_daemon_with(port: u16, more: &[&str]) -> Daemon {
    let mut child = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--viewer", &format!("127.0.0.1:{port}")])
        .args(["--scheme", "rk4", "--segments", "16", "--format", "jsonl"])
        .args(["--duration", "120", "--stats-every", "0"])
        .args(more)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start rodshape run");
    let published: Published = Arc::default();
    {
        let published = Arc::clone(&published);
        let stdout = child.stdout.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let v: Value = serde_json::from_str(&line).expect("a JSON line");
                let seq = v["seq"].as_u64().unwrap();
                let line = Line {
                    tip: vec3(&v["tip"]["position"]),
                    true_tip: v.get("true_tip").map(vec3),
                    positions: v["positions"].as_array().unwrap().iter().map(vec3).collect(),
                    wrench: std::array::from_fn(|i| v["wrench"][i].as_f64().unwrap()),
                    tip_covariance: v["tip"]
                        .get("position_covariance")
                        .map(|c| std::array::from_fn(|i| std::array::from_fn(|j| c[i][j].as_f64().unwrap()))),
                    actuation: v["actuation"]
                        .as_array()
                        .map_or_else(Vec::new, |a| f64s(&Value::Array(a.clone()))),
                };
                published.lock().unwrap().insert(seq, line);
            }
        });
    }
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            eprintln!("[daemon] {line}");
            if line.contains("viewer on http://") {
                let _ = tx.send(());
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(30))
        .expect("the daemon said where the viewer is");
    Daemon { child, published }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A plain HTTP GET on loopback, the body (read up to its Content-Length: the
/// DevTools server keeps the connection open).
fn http_get(port: u16, path: &str) -> String {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut data = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        let text = String::from_utf8_lossy(&data).into_owned();
        if let Some((head, body)) = text.split_once("\r\n\r\n") {
            let length = head
                .lines()
                .filter_map(|l| l.split_once(':'))
                .find(|(k, _)| k.trim().eq_ignore_ascii_case("content-length"))
                .and_then(|(_, v)| v.trim().parse::<usize>().ok());
            if length.is_some_and(|n| body.len() >= n) {
                return body.to_owned();
            }
        }
        match s.read(&mut buf) {
            Ok(0) | Err(_) => {
                return text
                    .split_once("\r\n\r\n")
                    .map(|(_, b)| b.to_owned())
                    .unwrap_or_default();
            }
            Ok(n) => data.extend_from_slice(&buf[..n]),
        }
    }
}

struct Browser {
    child: Child,
    ws: WebSocket<TcpStream>,
    next_id: u64,
    _profile: TempDir,
    _tmp: TempDir,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Browser {
    fn launch(chromium: &Path) -> Self {
        // One profile per browser (the tests of this file run at once).
        static BROWSERS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = BROWSERS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let profile = TempDir(
            Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("chromium-profile-{}-{n}", std::process::id())),
        );
        let _ = std::fs::remove_dir_all(&profile.0);
        std::fs::create_dir_all(&profile.0).unwrap();
        // Chromium's own temporary directories (its singleton socket, left behind when it
        // is killed) go here and not into /tmp; a short path, for the socket's name.
        let tmp = TempDir(std::env::temp_dir().join(format!("rodshape-chromium-{}-{n}", std::process::id())));
        std::fs::create_dir_all(&tmp.0).unwrap();
        let child = Command::new(chromium)
            .env("TMPDIR", &tmp.0)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--window-size=1000,700",
                "--remote-debugging-port=0",
                "--remote-allow-origins=*",
            ])
            .arg(format!("--user-data-dir={}", profile.0.display()))
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromium");
        // Chromium writes the port it chose into the profile.
        let port_file = profile.0.join("DevToolsActivePort");
        let t0 = Instant::now();
        let port: u16 = loop {
            if let Some(p) = std::fs::read_to_string(&port_file)
                .ok()
                .and_then(|s| s.lines().next().and_then(|l| l.trim().parse().ok()))
            {
                break p;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "Chromium did not open its DevTools port"
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        let url = loop {
            let list: Value = serde_json::from_str(&http_get(port, "/json/list")).unwrap_or(Value::Null);
            let page = list
                .as_array()
                .and_then(|l| l.iter().find(|t| t["type"] == "page"))
                .and_then(|t| t["webSocketDebuggerUrl"].as_str().map(str::to_owned));
            if let Some(u) = page {
                break u;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "Chromium has no page target");
            std::thread::sleep(Duration::from_millis(100));
        };
        let stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let (ws, _) = tungstenite::client(url.as_str(), stream).expect("DevTools WebSocket");
        Self {
            child,
            ws,
            next_id: 1,
            _profile: profile,
            _tmp: tmp,
        }
    }

    /// One DevTools command, its result (events in between are skipped).
    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({"id": id, "method": method, "params": params}).to_string();
        self.ws.send(Message::text(msg)).unwrap();
        loop {
            let reply = self.ws.read().expect("a DevTools reply");
            let Message::Text(text) = reply else { continue };
            let v: Value = serde_json::from_str(text.as_str()).unwrap();
            if v["id"].as_u64() == Some(id) {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// Evaluates a JavaScript expression in the page, its JSON value.
    fn eval(&mut self, expression: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expression, "returnByValue": true}),
        );
        r["result"]["value"].clone()
    }

    /// One key press as a keyboard sends it (keyDown with its text, keyUp).
    fn press(&mut self, key: &str) {
        let upper = key.to_uppercase();
        let code = format!("Key{upper}");
        let vk = upper.as_bytes()[0];
        self.call(
            "Input.dispatchKeyEvent",
            json!({"type": "keyDown", "key": key, "code": code, "text": key, "windowsVirtualKeyCode": vk}),
        );
        self.call(
            "Input.dispatchKeyEvent",
            json!({"type": "keyUp", "key": key, "code": code, "windowsVirtualKeyCode": vk}),
        );
    }

    /// A screenshot of the page into the test output directory, as `name`.
    fn screenshot(&mut self, name: &str) {
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
        std::fs::write(&path, decode_base64(shot["data"].as_str().unwrap())).unwrap();
        eprintln!("screenshot: {}", path.display());
    }

    /// The page's hook once `pred` holds of it.
    fn wait_hook(&mut self, what: &str, pred: impl Fn(&Value) -> bool) -> Value {
        let t0 = Instant::now();
        loop {
            let hook = self.eval("JSON.stringify(window.rodshapeLastDrawn || null)");
            let hook: Value = hook.as_str().map_or(Value::Null, |s| serde_json::from_str(s).unwrap());
            if !hook.is_null() && pred(&hook) {
                return hook;
            }
            // 90 s: on two cores beside the moving-rod tests (three PyElastica processes)
            // the actuated page once went 40 s without a frame the test could take.
            assert!(
                t0.elapsed() < Duration::from_secs(90),
                "the page never {what}; last hook {hook}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// Whether the daemon's stdout gave the line of the hook's seq (under load the stdout
/// sink sheds lines its reader is too slow for: a frame drawn from a shed sample has
/// nothing to compare with, so the tests wait for one that has).
fn is_published(daemon: &Daemon, hook: &Value) -> bool {
    hook["seq"]
        .as_u64()
        .is_some_and(|seq| daemon.published.lock().unwrap().contains_key(&seq))
}

/// The daemon's published line of this seq (waiting for it a little).
fn published(daemon: &Daemon, seq: u64) -> Line {
    let t0 = Instant::now();
    loop {
        if let Some(p) = daemon.published.lock().unwrap().get(&seq) {
            return p.clone();
        }
        let (read, newest) = {
            let p = daemon.published.lock().unwrap();
            (p.len(), p.keys().max().copied())
        };
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the daemon never published seq {seq} ({read} lines read, the newest {newest:?})"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

/// The hook's tips against the daemon's published line of the same seq.
fn assert_matches_published(hook: &Value, daemon: &Daemon) {
    let seq = hook["seq"].as_u64().unwrap();
    let Line { tip, true_tip, .. } = published(daemon, seq);
    let drawn = vec3(&hook["tip"]);
    // The page gets the same f64s (written to round-trip), so equal, not close.
    assert_eq!(drawn, tip, "seq {seq}: drawn tip vs published tip");
    let drawn_true = vec3(&hook["true_tip"]);
    assert_eq!(Some(drawn_true), true_tip, "seq {seq}: drawn true tip vs published");
    assert_eq!(hook["points"], 17, "rk4/16 has 17 points: {hook}");
    assert!(
        hook["true_points"].as_u64().unwrap() >= 2,
        "the true shape is drawn: {hook}"
    );
    let px = vec3(&json!([hook["tip_px"][0], hook["tip_px"][1], 0.0]));
    assert!(
        (0.0..1000.0).contains(&px[0]) && (0.0..700.0).contains(&px[1]),
        "the tip is drawn inside the canvas: {hook}"
    );
}

/// The part of the canvas a fit uses (not under the overlay and the legend): the
/// whole width, at least 40% of the height.
fn free_area(fit: &Value) -> Vec<f64> {
    let (area, canvas) = (f64s(&fit["area"]), f64s(&fit["canvas"]));
    assert!(
        area[0] == 0.0 && area[2] == canvas[0] && area[1] >= 0.0 && area[3] <= canvas[1],
        "free area {area:?} in canvas {canvas:?}"
    );
    assert!(
        area[3] - area[1] >= 0.4 * canvas[1],
        "free area {area:?} in canvas {canvas:?}"
    );
    area
}

/// On start the page fits its (perspective, orbit) view to the shape: projected
/// here from the published shape of the seq it fitted on, with the camera the page
/// reports, the shape (and the base) lies inside 80% of the free area and touches
/// that bound; and the shape drawn now lies inside the canvas.
fn assert_fitted_on_start(hook: &Value, daemon: &Daemon) {
    assert_eq!(hook["view"], "orbit", "{hook}");
    assert_eq!(hook["ortho"], false, "{hook}");
    let fit = &hook["fit"];
    assert!(
        fit["seq"].is_u64() && fit["grown"] == false,
        "the start view was fitted to a shape: {hook}"
    );
    let area = free_area(fit);
    let [right, up, back, target] = ["right", "up", "back", "target"].map(|k| vec3(&fit[k]));
    let d = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for (x, y, want) in [
        (right, right, 1.0),
        (up, up, 1.0),
        (back, back, 1.0),
        (right, up, 0.0),
        (up, back, 0.0),
    ] {
        assert!((d(x, y) - want).abs() < 1e-12, "the camera basis is orthonormal: {fit}");
    }
    let (focal, dist) = (fit["focal"].as_f64().unwrap(), fit["dist"].as_f64().unwrap());
    let centre = f64s(&fit["centre"]);
    assert_eq!(
        centre,
        [0.5 * (area[0] + area[2]), 0.5 * (area[1] + area[3])],
        "centred in the free area"
    );
    let (hw, hh) = (0.4 * (area[2] - area[0]), 0.4 * (area[3] - area[1]));
    let shape = published(daemon, fit["seq"].as_u64().unwrap()).positions;
    let mut worst: f64 = 0.0;
    for p in std::iter::once([0.0; 3]).chain(shape) {
        let v = [p[0] - target[0], p[1] - target[1], p[2] - target[2]];
        let depth = dist - d(v, back);
        let (x, y) = (focal * d(v, right) / depth, focal * d(v, up) / depth);
        worst = worst.max(x.abs() / hw).max(y.abs() / hh);
    }
    assert!(
        (worst - 1.0).abs() < 1e-9,
        "the fitted shape spans {worst} of 80% of the free area (1 when fitted): {hook}"
    );
    let (b, canvas) = (f64s(&hook["bbox_px"]), f64s(&hook["canvas"]));
    assert!(
        b[0] >= 0.0 && b[1] >= 0.0 && b[2] <= canvas[0] && b[3] <= canvas[1],
        "the shape lies inside the canvas: {hook}"
    );
}

/// The magnitude labels beside the force and moment arrows, against the published wrench.
fn assert_wrench_labels(hook: &Value, daemon: &Daemon) {
    let w = published(daemon, hook["seq"].as_u64().unwrap()).wrench;
    for (key, unit, v) in [("force", " N", &w[0..3]), ("moment", " N·m", &w[3..6])] {
        let text = hook["labels"][key]
            .as_str()
            .unwrap_or_else(|| panic!("no {key} label: {hook}"));
        let number = text
            .strip_prefix(if key == "force" { "|f| " } else { "|m| " })
            .and_then(|t| t.strip_suffix(unit))
            .and_then(|t| t.parse::<f64>().ok())
            .unwrap_or_else(|| panic!("{key} label {text:?} is not '|.| value{unit}'"));
        let magnitude = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        assert!(
            (number - magnitude).abs() <= 5e-3 * magnitude,
            "{key} label {text:?} vs published magnitude {magnitude}"
        );
    }
}

/// The grid: a round spacing (1, 2 or 5 x 10^k m), shown in the overlay.
fn assert_grid(hook: &Value, overlay: &str) {
    let step = hook["grid"]["step"]
        .as_f64()
        .unwrap_or_else(|| panic!("no grid: {hook}"));
    let mantissa = step / 10f64.powf(step.log10().floor());
    assert!(
        [1.0, 2.0, 5.0, 10.0].iter().any(|m| (mantissa - m).abs() < 1e-9),
        "grid step {step}"
    );
    let shown: f64 = overlay
        .split("grid ")
        .nth(1)
        .and_then(|t| t.split(" m").next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("the overlay does not show the grid spacing: {overlay}"));
    assert!((shown - step).abs() < 1e-9 * step, "overlay grid {shown} vs {step}");
}

/// A key for an axis view: the page then draws the published shape as the exact
/// orthographic projection onto the axes (a, b) of the base frame, fitted to the
/// bounding box (with the base) of the shape of the seq it fitted on.
fn check_axis_view(browser: &mut Browser, daemon: &Daemon, key: &str, view: &str, (a, b): (usize, usize)) {
    let before = browser.wait_hook("drew", |_| true)["frames"].as_u64().unwrap();
    browser.press(key);
    let hook = browser.wait_hook(&format!("switched to the {view} view on '{key}'"), |h| {
        is_published(daemon, h)
            && h["view"] == view
            && h["fit"]["view"] == view
            && h["frames"].as_u64().unwrap_or(0) > before + 2
    });
    assert_matches_published(&hook, daemon);
    assert_eq!(hook["ortho"], true, "{view} is orthographic: {hook}");
    let ppm = hook["px_per_m"].as_f64().unwrap();
    let tip = published(daemon, hook["seq"].as_u64().unwrap()).tip;
    let (tip_px, base_px) = (f64s(&hook["tip_px"]), f64s(&hook["base_px"]));
    // Screen y grows downwards.
    let got = [tip_px[0] - base_px[0], tip_px[1] - base_px[1]];
    let want = [ppm * tip[a], -ppm * tip[b]];
    assert!(
        (got[0] - want[0]).abs() < 1e-6 && (got[1] - want[1]).abs() < 1e-6,
        "{view}: the tip is drawn {got:?} px from the base, the published tip projects to {want:?}"
    );

    // The fit: the bounding box of the shape it fitted on (with the base), or, where
    // the shape later moved out of the canvas, that box grown to hold it too.
    let fit = &hook["fit"];
    let shape = published(daemon, fit["seq"].as_u64().unwrap()).positions;
    let (lo, hi) = (f64s(&fit["lo"]), f64s(&fit["hi"]));
    let mut bbox = ([0.0f64; 3], [0.0f64; 3]);
    for p in &shape {
        for (c, &x) in p.iter().enumerate() {
            bbox.0[c] = bbox.0[c].min(x);
            bbox.1[c] = bbox.1[c].max(x);
        }
    }
    for c in 0..3 {
        assert!(
            lo[c] <= bbox.0[c] && bbox.1[c] <= hi[c],
            "{view}: the fitted box {lo:?}..{hi:?} does not hold the shape of seq {}: {bbox:?}",
            fit["seq"]
        );
        if fit["grown"] == false {
            assert!(
                lo[c] == bbox.0[c] && hi[c] == bbox.1[c],
                "{view}: the fitted box {lo:?}..{hi:?} is not the shape's {bbox:?}"
            );
        }
    }
    let area = free_area(fit);
    let floor = 1e-3 * hook["rod_length"].as_f64().unwrap();
    let (ex, ey) = ((0.5 * (hi[a] - lo[a])).max(floor), (0.5 * (hi[b] - lo[b])).max(floor));
    // 80% of the free area in the tighter direction: half-extent x ppm = 0.4 x size.
    let want_ppm = (0.4 * (area[2] - area[0]) / ex).min(0.4 * (area[3] - area[1]) / ey);
    assert!(
        (fit["px_per_m"].as_f64().unwrap() - want_ppm).abs() < 1e-9 * want_ppm
            && ppm == fit["px_per_m"].as_f64().unwrap(),
        "{view}: drawn at {ppm} px/m, the fitted box asks for {want_ppm}: {hook}"
    );
    // The box's centre is the free area's centre.
    let (cx, cy) = (0.5 * (lo[a] + hi[a]), 0.5 * (lo[b] + hi[b]));
    let centre = [base_px[0] + ppm * cx, base_px[1] - ppm * cy];
    let want = [0.5 * (area[0] + area[2]), 0.5 * (area[1] + area[3])];
    assert!(
        (centre[0] - want[0]).abs() < 1e-6 && (centre[1] - want[1]).abs() < 1e-6,
        "{view}: the fitted box is centred at {centre:?} px, the free area {area:?} at {want:?}"
    );
}

fn decode_base64(s: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=' && !c.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= (value(c) as u32) << (18 - 6 * i);
        }
        out.extend_from_slice(&n.to_be_bytes()[1..chunk.len()]);
    }
    out
}

/// With `--uncertainty` the page draws every point's 2-sigma ellipse; in the top view
/// (orthographic, x right, y up) the tip's has the semi-axes `2 ppm sqrt(lambda)` of the
/// x-y block of the published tip covariance.
#[test]
fn page_draws_the_two_sigma_ellipses() {
    let Some(chromium) = chromium() else { return };
    let port = free_port();
    let daemon = start_daemon_with(port, &["--wrench-sigma", "0.02,0.02,0.02,0.005,0.005,0.005"]);
    let mut browser = Browser::launch(&chromium);
    browser.call("Page.enable", json!({}));
    browser.call("Page.navigate", json!({"url": format!("http://127.0.0.1:{port}/")}));
    browser.wait_hook("drew 10 frames", |h| h["frames"].as_u64().unwrap_or(0) >= 10);
    browser.press("t");
    let hook = browser.wait_hook("switched to the top view", |h| {
        is_published(&daemon, h)
            && h["view"] == "top"
            && h["fit"]["view"] == "top"
            && h["ellipses"].as_u64().unwrap_or(0) == 16
    });
    let line = published(&daemon, hook["seq"].as_u64().unwrap());
    let c = line.tip_covariance.expect("the published line has the tip covariance");
    let ppm = hook["px_per_m"].as_f64().unwrap();
    // The x-y block's eigenvalues (screen y is -y: the same eigenvalues).
    let (a, b, d) = (c[0][0], c[0][1], c[1][1]);
    let (tr, det) = (0.5 * (a + d), a * d - b * b);
    let disc = (tr * tr - det).max(0.0).sqrt();
    let want = [2.0 * ppm * (tr + disc).sqrt(), 2.0 * ppm * (tr - disc).max(0.0).sqrt()];
    let got = f64s(&hook["tip_ellipse_px"]);
    assert!(
        (got[0] - want[0]).abs() < 1e-6 * want[0] && (got[1] - want[1]).abs() < 1e-6 * want[0],
        "the tip's ellipse is drawn {got:?} px, the published covariance gives {want:?}: {hook}"
    );
    assert!(hook["tip_sigma"].as_f64().unwrap() > 0.0, "{hook}");
    let overlay = browser.eval("document.getElementById('overlay').textContent");
    assert!(overlay.as_str().unwrap().contains("tip sigma"), "{overlay}");
    browser.screenshot("viewer_browser_ellipses.png");
}

#[test]
fn page_draws_what_the_daemon_publishes_and_reconnects() {
    let Some(chromium) = chromium() else { return };
    let port = free_port();
    let daemon = start_daemon(port);
    let mut browser = Browser::launch(&chromium);
    browser.call("Page.enable", json!({}));
    browser.call("Page.navigate", json!({"url": format!("http://127.0.0.1:{port}/")}));

    let hook = browser.wait_hook("drew 30 frames", |h| {
        is_published(&daemon, h) && h["frames"].as_u64().unwrap_or(0) >= 30
    });
    assert_matches_published(&hook, &daemon);
    assert_eq!(hook["scheme"], "rk4");
    assert!(
        hook["actuators"].is_null(),
        "a passive rod's page draws no actuators: {hook}"
    );
    // The DOM copy of the hook says the same.
    let dom = browser.eval("document.getElementById('hook').textContent");
    let dom: Value = serde_json::from_str(dom.as_str().unwrap()).unwrap();
    assert!(dom["frames"].as_u64().unwrap() >= 30, "{dom}");
    let overlay = browser.eval("document.getElementById('overlay').textContent");
    let overlay = overlay.as_str().unwrap();
    for word in [
        "rk4",
        "segments 16",
        "Hz",
        "compute",
        "deadline misses",
        "view orbit",
        " N·m",
    ] {
        assert!(overlay.contains(word), "overlay lacks {word:?}: {overlay}");
    }
    assert_fitted_on_start(&hook, &daemon);
    assert_wrench_labels(&hook, &daemon);
    assert_grid(&hook, overlay);

    let shot = browser.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = decode_base64(shot["data"].as_str().unwrap());
    assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("viewer_browser.png");
    std::fs::write(&path, &png).unwrap();
    eprintln!("screenshot: {}", path.display());

    // One key per view: top (x-y), side (x-z), front (y-z); then back to the orbit.
    for (key, view, axes) in [("t", "top", (0, 1)), ("s", "side", (0, 2)), ("f", "front", (1, 2))] {
        check_axis_view(&mut browser, &daemon, key, view, axes);
        let shot = browser.call("Page.captureScreenshot", json!({"format": "png"}));
        let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("viewer_browser_{view}.png"));
        std::fs::write(&path, decode_base64(shot["data"].as_str().unwrap())).unwrap();
    }
    browser.press("o");
    let hook = browser.wait_hook("went back to the orbit view on 'o'", |h| {
        is_published(&daemon, h) && h["view"] == "orbit" && h["fit"]["view"] == "orbit"
    });
    assert_eq!(hook["ortho"], false, "{hook}");
    assert_matches_published(&hook, &daemon);

    // The daemon restarts on the same port: the page reconnects by itself.
    drop(daemon);
    let t0 = Instant::now();
    while browser.eval("window.rodshapeConnected") != Value::Bool(false) {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the page never noticed the daemon stopped"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let daemon = start_daemon(port);
    let before = hook["frames"].as_u64().unwrap();
    let hook = browser.wait_hook("reconnected", |h| {
        is_published(&daemon, h)
            && h["connections"].as_u64().unwrap_or(0) >= 2
            && h["frames"].as_u64().unwrap_or(0) >= before + 30
    });
    assert_matches_published(&hook, &daemon);
}

#[test]
fn page_presents_its_token() {
    let Some(chromium) = chromium() else { return };
    let port = free_port();
    let token = "browser-test_token.0123456789~";
    let daemon = start_daemon_with(port, &["--viewer-token", token]);
    let mut browser = Browser::launch(&chromium);
    browser.call("Page.enable", json!({}));

    // Without the token: the refusal, not the page.
    browser.call("Page.navigate", json!({"url": format!("http://127.0.0.1:{port}/")}));
    let t0 = Instant::now();
    loop {
        let body = browser.eval("document.body ? document.body.innerText : ''");
        if body.as_str().is_some_and(|b| b.contains("needs its token")) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(40),
            "the page without its token was not refused: {body}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(browser.eval("typeof window.rodshapeLastDrawn"), "undefined");

    // With it: the page opens its WebSocket with the token and draws what the daemon publishes.
    browser.call(
        "Page.navigate",
        json!({"url": format!("http://127.0.0.1:{port}/?token={token}")}),
    );
    let hook = browser.wait_hook("drew 10 frames with its token", |h| {
        is_published(&daemon, h) && h["frames"].as_u64().unwrap_or(0) >= 10
    });
    let seq = hook["seq"].as_u64().unwrap();
    assert_eq!(
        vec3(&hook["tip"]),
        published(&daemon, seq).tip,
        "seq {seq}: drawn tip vs published tip"
    );
    assert_eq!(browser.eval("window.rodshapeConnected"), Value::Bool(true));
}

/// The tendon robot's scene (calib/scenes/tendon-sine.toml): two tendons and a chamber
/// over the distal half, driven by the scene's program through the run's `--actuation`.
const TENDON_SCENE: &str = "calib/scenes/tendon-sine.toml";

/// A run reading live actuation: the page draws each tendon at its offset along the shape
/// (`p + R r` at every point to the tip, checked against the published shape's own frames:
/// the library's estimate of the published wrench under the published values, whose points
/// are the published ones bit for bit), the chamber over its span, and labels each with
/// the published value.
#[test]
fn page_draws_the_tendons_of_a_live_actuated_run() {
    use rodshape::actuator_view::ActuatorDrawing;
    let Some(chromium) = chromium() else { return };
    let port = free_port();
    let sensor = format!("sim:{TENDON_SCENE}");
    let daemon = start_daemon_with(port, &["--sensor", &sensor, "--actuation", "udp://127.0.0.1:0"]);
    let mut browser = Browser::launch(&chromium);
    browser.call("Page.enable", json!({}));
    browser.call("Page.navigate", json!({"url": format!("http://127.0.0.1:{port}/")}));
    // Past the first setpoints: t_y pulled (2 to 10 N all along). Not t_z too: it pulls only
    // from 0 to 3 s of the scene, and a browser that starts later on a loaded machine (a CI
    // run beside a build, 2026-12-24) never saw it pulled; each value is checked below.
    let hook = browser.wait_hook("drew the tendons with t_y pulled", |h| {
        is_published(&daemon, h)
            && h["actuators"]
                .as_array()
                .is_some_and(|a| a.len() == 3 && a[0]["value"].as_f64().unwrap_or(0.0) > 0.0 && a[1]["value"].is_f64())
    });
    let seq = hook["seq"].as_u64().unwrap();
    let line = published(&daemon, seq);
    let rod = rodshape::scene::Scene::from_file(Path::new(TENDON_SCENE)).unwrap().rod;
    let mut est = rodshape::Estimator::new(&rod, rodshape::Scheme::Rk4, 16).unwrap();
    let mut shape = est.new_shape();
    let wrench = rodshape::BaseWrench::from_array(line.wrench);
    est.estimate_actuated(&wrench, None, &line.actuation, &mut shape)
        .unwrap();
    let points: Vec<[f64; 3]> = shape.positions.iter().map(|p| p.to_array()).collect();
    assert_eq!(
        points, line.positions,
        "seq {seq}: the library's shape is the published one"
    );
    let drawn = hook["actuators"].as_array().unwrap();
    let drawing = ActuatorDrawing::of(&rod).unwrap();
    for (k, a) in drawn.iter().enumerate() {
        let name = rod.actuator_name(k);
        assert_eq!(a["name"], name.as_str(), "{a}");
        let value = a["value"].as_f64().unwrap();
        assert_eq!(
            value, line.actuation[k],
            "seq {seq}: {name}'s value is the published one"
        );
        // The label says the name and the published value (to its three decimals).
        let label = a["label"].as_str().unwrap();
        let shown: f64 = label
            .strip_prefix(&format!("{name} "))
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("label {label:?}"));
        assert!(
            (shown - line.actuation[k]).abs() <= 5e-4,
            "{label:?} vs {}",
            line.actuation[k]
        );
        let px = f64s(&a["label_px"]);
        assert!(
            (0.0..1000.0).contains(&px[0]) && (0.0..700.0).contains(&px[1]),
            "label on the canvas: {a}"
        );
        let got: Vec<[f64; 3]> = a["points"].as_array().unwrap().iter().map(vec3).collect();
        let want: Vec<[f64; 3]> = match &drawing.actuators[k].kind {
            rodshape::rod::ActuatorKind::Tendon => {
                assert!(label.ends_with(" N"), "{label:?}");
                let [y, z] = rod.actuators[k].offset.unwrap();
                let r = glam::DVec3::new(0.0, y, z);
                shape
                    .positions
                    .iter()
                    .zip(&shape.rotations)
                    .map(|(p, f)| (*p + *f * r).to_array())
                    .collect()
            }
            // The chamber from 0.1 m: points 8 to 16 of 16 segments on 0.2 m.
            rodshape::rod::ActuatorKind::Chamber => points[8..].to_vec(),
        };
        assert_eq!(got.len(), want.len(), "{name}: {a}");
        for (g, w) in got.iter().zip(&want) {
            let d = (0..3).map(|i| (g[i] - w[i]).powi(2)).sum::<f64>().sqrt();
            assert!(d < 1e-12, "seq {seq}: {name} drawn at {g:?}, p + R r is {w:?}");
        }
    }
    let overlay = browser.eval("document.getElementById('overlay').textContent");
    assert!(overlay.as_str().unwrap().contains("actuation t_y "), "{overlay}");
    browser.screenshot("viewer_browser_tendons.png");
}
