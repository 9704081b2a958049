//! `rodshape replay`: recompute the shapes of a recording made by `rodshape run --record`.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rodshape::daemon::mcap_record::read_recording;
use rodshape::daemon::output::{Estimate, estimate_json, status_flags};
use rodshape::sensor::{SensorStatus, WrenchSample};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};
use serde_json::Value;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// The recording written by `rodshape run --record` (JSON lines, or MCAP for a `.mcap` file).
    recording: PathBuf,
    /// Rod file [default: the rod stored in the recording's header].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Scheme [default: the one each sample was published with, else rk4].
    #[arg(long, requires = "segments")]
    scheme: Option<Scheme>,
    /// Segments [default: as the scheme].
    #[arg(long, requires = "scheme")]
    segments: Option<usize>,
    /// Write no shapes, only the summary.
    #[arg(long)]
    quiet: bool,
}

fn numbers<const N: usize>(v: &Value, key: &str, line: usize) -> anyhow::Result<[f64; N]> {
    let arr = v[key]
        .as_array()
        .with_context(|| format!("line {line}: `{key}` is missing or not an array"))?;
    if arr.len() != N {
        bail!("line {line}: `{key}` has {} values, expected {N}", arr.len());
    }
    let mut out = [0.0; N];
    for (o, x) in out.iter_mut().zip(arr) {
        *o = x
            .as_f64()
            .with_context(|| format!("line {line}: `{key}` holds {x}, not a number"))?;
    }
    Ok(out)
}

/// Recorded samples: seq, wrench, status, host time (Unix s), sensor time.
type Wrenches = Vec<(u64, BaseWrench, u16, f64, Option<u32>)>;
/// Published shapes by seq: configuration and positions.
type Published = HashMap<u64, (Scheme, usize, Vec<[f64; 3]>)>;

/// Reads an MCAP recording (`run --record FILE.mcap`).
fn read_mcap(path: &std::path::Path, rod: &mut Option<Rod>) -> anyhow::Result<(Wrenches, Published)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read recording {}", path.display()))?;
    let recording = read_recording(&bytes, &path.display().to_string())?;
    if rod.is_none() {
        let toml = recording
            .rod
            .as_deref()
            .context("the recording has no /rodshape/header with a rod; give --rod")?;
        *rod = Some(Rod::from_toml_str(toml).context("the header's rod")?);
    }
    let wrenches = recording
        .wrenches
        .iter()
        .map(|w| {
            (
                w.seq,
                BaseWrench::from_array(w.wrench),
                w.status,
                w.host_time,
                w.sensor_time,
            )
        })
        .collect();
    let mut published = Published::new();
    for s in recording.shapes {
        let scheme: Scheme = s.scheme.parse()?;
        published.insert(s.seq, (scheme, s.segments, s.positions));
    }
    Ok((wrenches, published))
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let mut rod: Option<Rod> = match &args.rod {
        Some(p) => Some(super::read_rod(p)?),
        None => None,
    };
    let is_mcap = args
        .recording
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    let (wrenches, published) = if is_mcap {
        read_mcap(&args.recording, &mut rod)?
    } else {
        read_jsonl(&args.recording, &mut rod)?
    };
    replay(&args, rod, &wrenches, &published)
}

/// Reads a JSON-lines recording (`run --record FILE`).
fn read_jsonl(path: &std::path::Path, rod: &mut Option<Rod>) -> anyhow::Result<(Wrenches, Published)> {
    let file = std::fs::File::open(path).with_context(|| format!("cannot open recording {}", path.display()))?;
    // The configuration each sample was published with, and its positions.
    let lines: Vec<String> = BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .with_context(|| format!("cannot read {}", path.display()))?;
    let mut published = Published::new();
    let mut wrenches = Wrenches::new();
    for (i, text) in lines.iter().enumerate() {
        let n = i + 1;
        if text.trim().is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(text).with_context(|| format!("line {n} is not JSON"))?;
        match v["type"].as_str() {
            Some("header") => {
                if rod.is_none() {
                    let toml = v["rod"]
                        .as_str()
                        .with_context(|| format!("line {n}: header without a rod"))?;
                    *rod = Some(Rod::from_toml_str(toml).with_context(|| format!("line {n}: the header's rod"))?);
                }
            }
            Some("wrench") => {
                let seq = v["seq"]
                    .as_u64()
                    .with_context(|| format!("line {n}: wrench without seq"))?;
                // A non-finite value was recorded as null: the daemon rejected that sample too.
                let recorded_null = v["wrench"]
                    .as_array()
                    .is_some_and(|a| a.len() == 6 && a.iter().any(Value::is_null));
                let w = if recorded_null {
                    BaseWrench::from_array([f64::NAN; 6])
                } else {
                    BaseWrench::from_array(numbers::<6>(&v, "wrench", n)?)
                };
                let status = v["status"].as_u64().unwrap_or(0) as u16;
                let host_time = v["host_time"].as_f64().unwrap_or(f64::NAN);
                let sensor_time = v["sensor_time"].as_u64().map(|t| t as u32);
                wrenches.push((seq, w, status, host_time, sensor_time));
            }
            Some("shape") => {
                let seq = v["seq"]
                    .as_u64()
                    .with_context(|| format!("line {n}: shape without seq"))?;
                let scheme: Scheme = v["scheme"]
                    .as_str()
                    .with_context(|| format!("line {n}: shape without scheme"))?
                    .parse()?;
                let segments = v["segments"]
                    .as_u64()
                    .with_context(|| format!("line {n}: shape without segments"))?
                    as usize;
                let positions = v["positions"]
                    .as_array()
                    .with_context(|| format!("line {n}: shape without positions"))?
                    .iter()
                    .map(|p| {
                        let a = p
                            .as_array()
                            .filter(|a| a.len() == 3)
                            .context("a position is not [x, y, z]")?;
                        Ok([
                            a[0].as_f64().unwrap_or(f64::NAN),
                            a[1].as_f64().unwrap_or(f64::NAN),
                            a[2].as_f64().unwrap_or(f64::NAN),
                        ])
                    })
                    .collect::<anyhow::Result<Vec<_>>>()
                    .with_context(|| format!("line {n}"))?;
                published.insert(seq, (scheme, segments, positions));
            }
            other => bail!("line {n}: unknown record type {other:?}"),
        }
    }
    Ok((wrenches, published))
}

/// Recomputes every sample; checks the published shapes reproduce bit for bit.
fn replay(args: &ReplayArgs, rod: Option<Rod>, wrenches: &Wrenches, published: &Published) -> anyhow::Result<()> {
    let rod = rod.context("the recording has no header with a rod; give --rod")?;
    let mut estimators: HashMap<(Scheme, usize), (Estimator, rodshape::RodShape)> = HashMap::new();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut line = String::new();
    let (mut computed, mut rejected, mut compared, mut identical) = (0u64, 0u64, 0u64, 0u64);
    for (seq, w, status, host_time, sensor_time) in wrenches {
        let recorded = published.get(seq);
        let config = match (args.scheme, args.segments, recorded) {
            (Some(s), Some(n), _) => (s, n),
            (_, _, Some((s, n, _))) => (*s, *n),
            _ => (Scheme::Rk4, 32),
        };
        let (est, shape) = match estimators.entry(config) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => {
                let est = Estimator::new(&rod, config.0, config.1)?;
                let shape = est.new_shape();
                e.insert((est, shape))
            }
        };
        if est.estimate(w, shape).is_err() {
            rejected += 1;
            continue;
        }
        computed += 1;
        if let Some((s, n, positions)) = recorded {
            if (*s, *n) == config {
                compared += 1;
                let same = positions.len() == shape.positions.len()
                    && positions.iter().zip(&shape.positions).all(|(a, b)| *a == b.to_array());
                identical += same as u64;
            }
        }
        if !args.quiet {
            let mut e = Estimate::with_capacity(shape.segments());
            e.sample = WrenchSample {
                host_time: Instant::now(),
                sensor_time_us: *sensor_time,
                wrench: *w,
                status: SensorStatus(*status),
                sequence: *seq,
            };
            e.scheme = config.0;
            e.segments = config.1;
            e.positions.extend_from_slice(&shape.positions);
            e.tip_rotation = shape.tip_rotation();
            e.flags = status_flags(e.sample.status);
            estimate_json(&mut line, &e, *host_time);
            writeln!(out, "{line}")?;
        }
    }
    out.flush()?;
    eprintln!(
        "rodshape replay: {} wrench samples, {computed} shapes computed, {rejected} rejected; \
         {identical} of {compared} published shapes reproduced bit for bit",
        wrenches.len()
    );
    if identical != compared {
        bail!("{} published shapes differ from their replay", compared - identical);
    }
    Ok(())
}
