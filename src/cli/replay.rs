//! `rodshape replay`: recompute the shapes of a recording made by `rodshape run --record`.

use std::collections::HashMap;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rodshape::daemon::output::{Estimate, estimate_json, status_flags};
use rodshape::sensor::{SensorStatus, WrenchSample};
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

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

/// Recorded samples: seq, wrench, status, host time (Unix s), sensor time.
type Wrenches = Vec<(u64, BaseWrench, u16, f64, Option<u32>)>;
/// Published shapes by seq: configuration and positions.
type Published = HashMap<u64, (Scheme, usize, Vec<[f64; 3]>)>;

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let mut rod: Option<Rod> = match &args.rod {
        Some(p) => Some(super::read_rod(p)?),
        None => None,
    };
    let recording = rodshape::recording::read(&args.recording)?;
    if let Some(t) = &recording.truncated {
        eprintln!("rodshape replay: {}: {t}", args.recording.display());
    }
    if rod.is_none() {
        let toml = recording
            .rod
            .as_deref()
            .context("the recording has no header with a rod; give --rod")?;
        rod = Some(Rod::from_toml_str(toml).context("the recording header's rod")?);
    }
    let wrenches: Wrenches = recording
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
    replay(&args, rod, &wrenches, &published)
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
                sensor_time_us: *sensor_time,
                status: SensorStatus(*status),
                sequence: *seq,
                ..WrenchSample::at(Instant::now(), *w)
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
