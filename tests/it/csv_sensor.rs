//! `rodshape run --sensor csv:FILE[,realtime]`: a recorded wrench stream as a sensor, through
//! the real binary on real files. Every row becomes exactly one estimate, with its time as
//! the sensor time and its wrench mounted through the calibration; the file's end ends the
//! run (exit 0); every kind of bad line stops it, naming the line (exit 1); `realtime` takes
//! at least the file's span; a big file, or a line without an end, is streamed in bounded
//! memory; the reader's poll allocates nothing.

use std::fmt::Write as _;
use std::process::Output;
use std::time::{Duration, Instant};

use glam::DVec3;
use rodshape::sensor::csv::{CsvConfig, CsvReader, MAX_LINE};
use rodshape::sensor::{Mounting, WrenchSample};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

use crate::common::{ScratchFile, output_and_peak_rss, rodshape};
use crate::watched_alloc::allocations;

const ROD: &str = "calib/example-rod.toml";
const CALIB: &str = "calib/example-calib.toml";

fn said(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `rodshape run` on `file` (with `options` after `csv:FILE`), pinned to rk4/32, JSON lines out.
fn run(file: &std::path::Path, options: &str, extra: &[&str]) -> Output {
    rodshape()
        .args([
            "run",
            "--rod",
            ROD,
            "--scheme",
            "rk4",
            "--segments",
            "32",
            "--format",
            "jsonl",
        ])
        .args(["--stats-every", "0", "--sensor"])
        .arg(format!("csv:{}{options}", file.display()))
        .args(extra)
        .output()
        .unwrap()
}

fn estimates(o: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

fn vec3(v: &serde_json::Value) -> DVec3 {
    DVec3::new(v[0].as_f64().unwrap(), v[1].as_f64().unwrap(), v[2].as_f64().unwrap())
}

/// The base wrench of a tip force `f` on `rod` and the tip it holds at, solved to a fixed
/// point (the base moment is the tip's position crossed with the force): the rod's own
/// equilibrium under that tip load, by rk4/64.
fn tip_load(rod: &Rod, f: DVec3) -> (BaseWrench, DVec3) {
    let mut est = Estimator::new(rod, Scheme::Rk4, 64).unwrap();
    let mut shape = est.new_shape();
    let mut tip = DVec3::new(rod.length, 0.0, 0.0);
    for _ in 0..200 {
        let w = BaseWrench::from_tip_load(f, DVec3::ZERO, tip);
        est.estimate(&w, &mut shape).unwrap();
        let next = shape.tip();
        if (next - tip).length() < 1e-13 {
            return (w, next);
        }
        tip = next;
    }
    panic!("no fixed point for the tip force {f}");
}

/// 150 rows of a growing sideways tip load, read through the example calibration: a header
/// in another order with a column to ignore, CRLF ends, a comment and a blank line. Each
/// row is one estimate, in order, its `t` the sensor time, its mounted wrench the tip load's
/// base wrench and its tip the load's; the end of the file ends the run with exit 0.
#[test]
fn every_row_is_one_estimate_of_its_time_through_the_calibration() {
    let rod =
        Rod::from_toml_str(&std::fs::read_to_string(format!("{}/{ROD}", env!("CARGO_MANIFEST_DIR"))).unwrap()).unwrap();
    let mounting = Mounting::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(CALIB)).unwrap();
    let n = 150;
    let mut text = String::from("# a lab's log\r\nmz,note,fx,t,fy,fz,mx,my\r\n");
    let mut truth = Vec::new();
    for i in 0..n {
        let t = 100.0 + i as f64 * 1.25e-3;
        let f = DVec3::new(0.0, 0.4 * i as f64 / n as f64, -0.1 * (i % 7) as f64 / 7.0);
        let (w, tip) = tip_load(&rod, f);
        let r = mounting.reading_for(&w);
        let (force, moment) = (r.force, r.moment);
        let _ = write!(
            text,
            "{:e},row {i},{:e},{t},{:e},{:e},{:e},{:e}\r\n",
            moment.z, force.x, force.y, force.z, moment.x, moment.y
        );
        if i == 70 {
            text.push_str("\r\n   # a note in the middle\r\n");
        }
        truth.push((t, w, tip));
    }
    let file = ScratchFile::new("csv", "calibrated.csv");
    std::fs::write(&file, &text).unwrap();
    let o = run(&file, "", &["--calib", CALIB]);
    assert_eq!(o.status.code(), Some(0), "{}", said(&o));
    let e = estimates(&o);
    assert_eq!(e.len(), n, "{}", said(&o));
    for (i, (e, (t, w, tip))) in e.iter().zip(&truth).enumerate() {
        assert_eq!(e["seq"], i as u64);
        assert_eq!(e["sensor_time"], (t * 1e6).round() as u64 % (1 << 32), "row {i}");
        let got = e["wrench"].as_array().unwrap();
        for (g, x) in got.iter().zip(w.to_array()) {
            assert!(
                (g.as_f64().unwrap() - x).abs() < 1e-9,
                "row {i}: wrench {got:?}, expected {w:?}"
            );
        }
        let p = e["positions"].as_array().unwrap();
        let d = (vec3(&p[p.len() - 1]) - *tip).length();
        assert!(d < 1e-6 * rod.length, "row {i}: tip off by {d:e} m");
    }
    let s = said(&o);
    assert!(s.contains(&format!("{n} decoded = {n} estimated + 0 shed")), "{s}");
    assert!(s.contains("the end of its file"), "{s}");
    assert!(s.contains("columns not read: note"), "{s}");
    // The median interval of the first rows is the sample period: the budget is half of it.
    assert!(s.contains("budget 625.0us"), "{s}");
}

/// Without a header, the seven columns in their order; no calibration: the wrench is the
/// base's as given. A zero wrench is the straight rod.
#[test]
fn without_a_header_the_seven_columns_in_order() {
    let file = ScratchFile::new("csv", "plain.csv");
    let mut text = String::new();
    for i in 0..10 {
        let _ = writeln!(text, "{},0,0,0,0,0,0", i as f64 * 0.01);
    }
    let _ = writeln!(text, "0.1,0,0.25,0,0,0,0.5");
    std::fs::write(&file, &text).unwrap();
    let o = run(&file, "", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", said(&o));
    let e = estimates(&o);
    assert_eq!(e.len(), 11);
    for e in &e[..10] {
        let p = e["positions"].as_array().unwrap();
        assert!((vec3(&p[p.len() - 1]) - DVec3::X).length() < 1e-12, "{e}");
    }
    let w: Vec<f64> = crate::common::json_f64s(&e[10]["wrench"]);
    assert_eq!(w, [0.0, 0.25, 0.0, 0.0, 0.0, 0.5]);
    assert_eq!(e[10]["sensor_time"], 100_000);
    assert!(said(&o).contains("no header"), "{}", said(&o));
}

/// Every kind of bad line, early (among the first rows, read before the run starts) and
/// late (after 100 good rows, which are estimated first): the message names the file and
/// the line and says what is wrong; the exit is 1; nothing is skipped.
#[test]
fn each_bad_line_names_its_line_and_fails_the_run() {
    let long = format!("1,{}", "2".repeat(MAX_LINE));
    let kinds: [(&str, &str); 8] = [
        ("1,0,0,0,0,0", "6 fields, expected 7"),
        ("1,0,0,0,0,0,0,0", "8 fields, expected 7"),
        ("1,0,zero,0,0,0,0", "column fy \"zero\" is not a number"),
        ("1,0,0,0,NaN,0,0", "column mx is NaN"),
        ("1,0,0,0,0,0,-inf", "column mz is -inf"),
        ("BACK,0,0,0,0,0,0", "does not come after"),
        ("LAST,0,0,0,0,0,0", "does not come after"),
        (&long, &format!("longer than {MAX_LINE} bytes")),
    ];
    for (bad, says) in kinds {
        for good in [2usize, 100] {
            let mut text = String::new();
            for i in 0..good {
                let _ = writeln!(text, "{},0,0.1,0,0,0,0", i as f64 * 0.01);
            }
            let last = (good - 1) as f64 * 0.01;
            // A time repeating the last row's, or going back before it.
            let bad = bad
                .replace("LAST", &last.to_string())
                .replace("BACK", &(last - 0.005).to_string());
            let _ = writeln!(text, "{bad}\n{},0,0,0,0,0,0", last + 1.0);
            let file = ScratchFile::new("csv", "bad.csv");
            std::fs::write(&file, &text).unwrap();
            let o = run(&file, "", &[]);
            let s = said(&o);
            assert_eq!(o.status.code(), Some(1), "{bad:.40}: {s}");
            let at = format!("{}:{}: ", file.display(), good + 1);
            assert!(s.contains(&at) && s.contains(says), "{bad:.40} after {good} rows: {s}");
            // Early: refused before the run; late: every good row estimated, the bad one not.
            let expected = if good > 64 { good } else { 0 };
            assert_eq!(estimates(&o).len(), expected, "{bad:.40}: {s}");
        }
    }
    // A header that does not name the seven columns; an empty file; no file.
    let file = ScratchFile::new("csv", "header.csv");
    std::fs::write(&file, "\n# log\nt,fx,fy,fz,mx,my,Mz,Mz\n0,0,0,0,0,0,0,0\n").unwrap();
    let o = run(&file, "", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", said(&o));
    assert!(
        said(&o).contains(":3: the header names column mz twice"),
        "{}",
        said(&o)
    );
    std::fs::write(&file, "t,fx,fy,fz,mx,my\n").unwrap();
    let o = run(&file, "", &[]);
    assert!(
        said(&o).contains(":1: the header \"t,fx,fy,fz,mx,my\" lacks the column mz"),
        "{}",
        said(&o)
    );
    std::fs::write(&file, "t,fx,fy,fz,mx,my,mz\n# nothing\n").unwrap();
    let o = run(&file, "", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", said(&o));
    assert!(said(&o).contains("no row of data"), "{}", said(&o));
    let o = run(std::path::Path::new("/nonexistent/log.csv"), "", &[]);
    assert_eq!(o.status.code(), Some(2), "{}", said(&o));
    assert!(
        said(&o).contains("/nonexistent/log.csv: cannot open it"),
        "{}",
        said(&o)
    );
    // The forms --sensor takes are listed.
    let o = rodshape().args(["run", "--sensor", "log.csv"]).output().unwrap();
    assert!(said(&o).contains("csv:FILE[,realtime]"), "{}", said(&o));
}

/// `realtime`: each row at its time, from the first row's delivery: the run takes at least
/// the file's span, and each estimate's host time is at least its row's time after the
/// first's (lower bounds only).
#[test]
fn realtime_takes_at_least_the_files_span() {
    let file = ScratchFile::new("csv", "realtime.csv");
    let mut text = String::from("t,fx,fy,fz,mx,my,mz\n");
    let (n, step) = (40, 0.015);
    for i in 0..n {
        let _ = writeln!(text, "{},0,0.1,0,0,0,0", 5.0 + i as f64 * step);
    }
    std::fs::write(&file, &text).unwrap();
    let span = (n - 1) as f64 * step;
    let t0 = Instant::now();
    let o = run(&file, ",realtime", &[]);
    let took = t0.elapsed();
    assert_eq!(o.status.code(), Some(0), "{}", said(&o));
    assert!(took >= Duration::from_secs_f64(span), "{took:?} for a span of {span} s");
    let e = estimates(&o);
    assert_eq!(e.len(), n);
    let h0 = e[0]["host_time"].as_f64().unwrap();
    for (i, e) in e.iter().enumerate() {
        let h = e["host_time"].as_f64().unwrap() - h0;
        // The host times are printed to the microsecond.
        assert!(h >= i as f64 * step - 2e-6, "row {i} at {h} s");
    }
    assert!(said(&o).contains("(real time)"), "{}", said(&o));
}

/// A 60 MB file (rows padded by a column that is not read) costs no more memory than a
/// small one: it is streamed. A 1 GiB file whose third line has no end (a sparse file, no
/// disk used) is refused at that line having read only the bound of it.
#[test]
fn a_big_file_and_an_endless_line_stream_in_bounded_memory() {
    let pad = "p".repeat(280);
    let write = |file: &ScratchFile, rows: usize| {
        use std::io::Write;
        let mut out = std::io::BufWriter::new(std::fs::File::create(file).unwrap());
        writeln!(out, "t,fx,fy,fz,mx,my,mz,pad").unwrap();
        for i in 0..rows {
            writeln!(out, "{},0.01,0.2,0,0,0.01,0,{pad}", i as f64 * 1e-3).unwrap();
        }
    };
    let peak = |file: &ScratchFile, rows: usize| {
        let mut cmd = rodshape();
        cmd.args([
            "run",
            "--rod",
            ROD,
            "--scheme",
            "rk4",
            "--segments",
            "8",
            "--format",
            "none",
        ])
        .args(["--stats-every", "0", "--sensor"])
        .arg(format!("csv:{}", file.display()));
        let (o, peak) = output_and_peak_rss(&mut cmd);
        assert_eq!(o.status.code(), Some(0), "{}", said(&o));
        assert!(
            said(&o).contains(&format!("{rows} decoded = {rows} estimated")),
            "{}",
            said(&o)
        );
        peak
    };
    let (small, big) = (ScratchFile::new("csv", "small.csv"), ScratchFile::new("csv", "big.csv"));
    write(&small, 1000);
    let rows = 200_000;
    write(&big, rows);
    let size = std::fs::metadata(&big).unwrap().len();
    assert!(size > 60_000_000, "{size}");
    let (p_small, p_big) = (peak(&small, 1000), peak(&big, rows));
    assert!(
        p_big < p_small + (8 << 20),
        "peak memory {p_big} B for a {size} B file, {p_small} B for a small one"
    );
    // A line without an end.
    let endless = ScratchFile::new("csv", "endless.csv");
    std::fs::write(&endless, "t,fx,fy,fz,mx,my,mz\n0,0,0,0,0,0,0\n1,").unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&endless)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    let mut cmd = rodshape();
    cmd.args([
        "run",
        "--rod",
        ROD,
        "--scheme",
        "rk4",
        "--segments",
        "8",
        "--format",
        "none",
        "--sensor",
    ])
    .arg(format!("csv:{}", endless.display()));
    let (o, peak) = output_and_peak_rss(&mut cmd);
    assert_eq!(o.status.code(), Some(1), "{}", said(&o));
    assert!(said(&o).contains(":3: the line is longer than"), "{}", said(&o));
    assert!(peak < p_small + (8 << 20), "peak memory {peak} B");
}

/// The reader's poll, on the daemon's estimating thread, allocates nothing: the first rows
/// (read at open) and the streamed rest, as fast as polled and in real time.
#[test]
fn polling_a_csv_file_allocates_nothing() {
    let file = ScratchFile::new("csv", "alloc.csv");
    let mut text = String::from("fx,fy,fz,mx,my,mz,t,extra\r\n");
    for i in 0..2000 {
        let _ = write!(text, "0.1,{},0,0,0,0.01,{},x\r\n", i as f64 * 1e-4, i as f64 * 1e-5);
        if i % 100 == 0 {
            text.push_str("# comment\r\n\r\n");
        }
    }
    std::fs::write(&file, &text).unwrap();
    for realtime in [false, true] {
        let mut reader = CsvReader::open(CsvConfig {
            realtime,
            ..CsvConfig::from_spec(file.to_str().unwrap()).unwrap()
        })
        .unwrap();
        let mut out: Vec<WrenchSample> = Vec::with_capacity(64);
        let (mut total, mut allocated) = (0, 0);
        loop {
            out.clear();
            let before = allocations();
            let n = reader.poll(Duration::from_millis(5), &mut out).unwrap();
            allocated += allocations() - before;
            total += n;
            if n == 0 && *reader.state() != rodshape::sensor::csv::CsvState::Reading {
                break;
            }
        }
        assert_eq!(total, 2000);
        assert_eq!(allocated, 0, "realtime {realtime}: poll allocated");
    }
}
