//! `rodshape replay` streams a recording: its peak memory (the kernel's `ru_maxrss` of the
//! real subprocess) is the same for a recording eight times longer, JSON lines and MCAP;
//! a line longer than the limit (64 MB holding a 33.5M-element array, which took 2.43 GB)
//! is refused with a message, in bounded memory.

use crate::common::{ScratchDir, output_and_peak_rss, rodshape};

use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use rodshape::BaseWrench;
use rodshape::output::Clock;
use rodshape::sensor::WrenchSample;

const ROD: &str = include_str!("../../calib/example-rod.toml");

fn wrench(i: u64) -> [f64; 6] {
    let a = i as f64 * 1e-3;
    [0.01 * a.sin(), 0.02 * a.cos(), 0.0, 0.0, 0.0, 0.003 * (2.0 * a).sin()]
}

/// A JSON-lines recording of `n` raw samples (a header, then `n` wrench lines).
fn jsonl(path: &Path, n: u64) {
    let mut out = BufWriter::new(std::fs::File::create(path).unwrap());
    let header = serde_json::json!({"type": "header", "format": "rodshape-recording", "version": 1,
        "rod": ROD, "budget_ns": 625000.0, "start_unix": 1.7e9});
    writeln!(out, "{header}").unwrap();
    for i in 0..n {
        let line = serde_json::json!({"type": "wrench", "seq": i, "host_time": 1.7e9 + i as f64 * 1e-3,
            "sensor_time": null, "wrench": wrench(i), "status": 0});
        writeln!(out, "{line}").unwrap();
    }
    out.flush().unwrap();
}

/// An MCAP recording of `n` raw samples, by the library's own recorder.
fn mcap(path: &Path, n: u64) {
    let clock = Clock::new();
    let t0 = Instant::now();
    let mut rec = rodshape::recording::mcap::McapRecorder::create(path, ROD, 625000.0, clock.unix(t0)).unwrap();
    for i in 0..n {
        let s = WrenchSample {
            sequence: i,
            ..WrenchSample::at(t0 + Duration::from_micros(i), BaseWrench::from_array(wrench(i)))
        };
        rec.wrench(&s, false, &clock).unwrap();
        if i % 10_000 == 0 {
            rec.flush().unwrap();
        }
    }
    rec.finish().unwrap();
}

/// Replays `path` on the cheapest configuration: the samples it counted and its peak RSS.
fn replay(path: &Path) -> (u64, u64) {
    let (out, rss) = output_and_peak_rss(
        rodshape()
            .args(["replay", "--quiet", "--scheme", "chain", "--segments", "2"])
            .arg(path),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let samples = stderr
        .split(" wrench samples")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {stderr}"));
    (samples, rss)
}

#[test]
fn a_recording_eight_times_longer_replays_in_the_same_memory() {
    let dir = ScratchDir::new("replay-memory");
    // The window of raw samples a replay holds is 65536: both lengths fill it.
    let (short, long) = (80_000u64, 640_000u64);
    for (ext, write) in [("jsonl", jsonl as fn(&Path, u64)), ("mcap", mcap)] {
        let (a, b) = (dir.join(format!("short.{ext}")), dir.join(format!("long.{ext}")));
        write(&a, short);
        write(&b, long);
        let ((na, ra), (nb, rb)) = (replay(&a), replay(&b));
        assert_eq!((na, nb), (short, long), "{ext}");
        eprintln!(
            "{ext}: {short} samples {} bytes: {} MB; {long} samples {} bytes: {} MB",
            std::fs::metadata(&a).unwrap().len(),
            ra >> 20,
            std::fs::metadata(&b).unwrap().len(),
            rb >> 20
        );
        // Held whole, the 560 000 more samples took more than 100 MB (180 bytes each).
        assert!(
            rb < ra + (8 << 20),
            "{ext}: {} MB, then {} MB for 8 times more",
            ra >> 20,
            rb >> 20
        );
    }
}

#[test]
fn a_64_mb_line_is_refused_with_a_message_in_bounded_memory() {
    let dir = ScratchDir::new("replay-long-line");
    let path = dir.join("long-line.jsonl");
    let mut out = BufWriter::new(std::fs::File::create(&path).unwrap());
    let header = serde_json::json!({"type": "header", "format": "rodshape-recording", "version": 1,
        "rod": ROD, "budget_ns": 625000.0, "start_unix": 1.7e9});
    writeln!(out, "{header}").unwrap();
    write!(out, "{{\"type\":\"wrench\",\"seq\":0,\"wrench\":[0").unwrap();
    for _ in 0..(32 << 20) {
        out.write_all(b",0").unwrap();
    }
    writeln!(out, "]}}").unwrap();
    out.flush().unwrap();
    drop(out);
    assert!(std::fs::metadata(&path).unwrap().len() > 64 << 20);
    let (out, rss) = output_and_peak_rss(rodshape().args(["replay", "--quiet"]).arg(&path));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("line 2: longer than the limit of 8388608 bytes (8 MiB) for one line"),
        "{stderr}"
    );
    assert!(rss < 48 << 20, "the refusal took {} MB", rss >> 20);
}
