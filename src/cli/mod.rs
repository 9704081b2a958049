//! Command-line interface: argument parsing and the subcommands.

mod bench;
mod calib_edit;
mod calibrate;
mod logger;
mod replay;
mod ros;
mod run;
mod shape;
mod svg;
mod sweep;
mod viewer;

use std::path::Path;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use rodshape::Rod;

pub(crate) const CONVENTIONS: &str = "\
Units are SI: length m, force N, moment N·m, stiffness N·m².
Base frame: origin at the clamped base point p0, x along the rod's tangent at the
base, y and z its principal bending axes. Every shape is given in the base frame.
The base wrench (fx,fy,fz,mx,my,mz) is the force and moment the rod applies to its
base, in the base frame, the moment taken about p0. For a rod loaded only at its tip
by (f_t, m_t): f = f_t and m = m_t + (p_tip - p0) x f_t. A sensor's reading must be
mounted (rotated, offset, sign-corrected) to this convention first.";

/// Real-time shape estimation of elastic rods from a base force/torque sensor.
#[derive(Parser, Debug)]
#[command(name = "rodshape", version, about, after_long_help = CONVENTIONS)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the real-time daemon: read a sensor (or a simulated one), estimate every sample, publish.
    #[command(after_long_help = CONVENTIONS)]
    Run(Box<run::RunArgs>),
    /// Recompute the shapes of a recording made by `run --record` (and check the published ones).
    #[command(after_long_help = CONVENTIONS)]
    Replay(replay::ReplayArgs),
    /// Compute the rod shape for one base wrench and print it (JSON or CSV).
    #[command(after_long_help = CONVENTIONS)]
    Shape(shape::ShapeArgs),
    /// Offline calibration from recordings: tare, stiffness identification, checks.
    Calibrate(calibrate::CalibrateArgs),
    /// Measure what accuracy costs in time: error and time per sample of each scheme and segment count.
    #[command(after_long_help = CONVENTIONS)]
    Sweep(sweep::SweepArgs),
    /// Benchmarks of the real per-sample path (`bench latency`).
    Bench(bench::BenchArgs),
}

/// Runs the CLI; errors are printed with their causes, exit code 1.
pub fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let cli = Cli::parse_from(&args);
    logger::init();
    deprecation_notes(&args);
    let result = match cli.command {
        Command::Run(args) => run::run(*args),
        Command::Replay(args) => replay::run(args),
        Command::Shape(args) => shape::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Bench(args) => bench::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`| head`) is the reader's choice, not an error.
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rodshape: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The `--scheme` parser: the names come from [`rodshape::Scheme::ALL`], so `--help` lists
/// every scheme there is and nothing else.
fn scheme_parser() -> impl clap::builder::TypedValueParser<Value = rodshape::Scheme> {
    use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
    PossibleValuesParser::new(rodshape::Scheme::ALL.map(|s| PossibleValue::new(s.name()))).map(|name| {
        name.parse::<rodshape::Scheme>()
            .expect("every possible value is a scheme's name")
    })
}

/// Flags renamed for one convention across subcommands (`--format` for what is printed,
/// `--out` for a file, `--out-dir` for a folder, `--tip-error` for the tip error), with the
/// old spelling kept as an alias for one release: (subcommand, old, new).
const DEPRECATED: [(&str, &str, &str); 4] = [
    ("run", "--output", "--format"),
    ("run", "--accuracy", "--tip-error"),
    ("sweep", "--out", "--out-dir"),
    ("bench", "--out", "--out-dir"),
];

/// A note on stderr for each deprecated spelling used.
fn deprecation_notes(args: &[std::ffi::OsString]) {
    let Some(command) = args
        .iter()
        .skip(1)
        .find_map(|a| a.to_str().filter(|a| !a.starts_with('-')))
    else {
        return;
    };
    for (sub, old, new) in DEPRECATED {
        let used = args
            .iter()
            .filter_map(|a| a.to_str())
            .any(|a| a == old || a.starts_with(&format!("{old}=")));
        if sub == command && used {
            eprintln!("rodshape: note: `{sub} {old}` is now `{sub} {new}`; the old name goes in the next release");
        }
    }
}

/// Largest rod file read, bytes: a rod with a station every 10 µm of a 10 m rod fits in it.
pub const MAX_ROD_FILE: u64 = 16 << 20;

/// Reads and validates a rod file.
fn read_rod(path: &Path) -> anyhow::Result<Rod> {
    let size = std::fs::metadata(path)
        .with_context(|| format!("cannot read rod file {}", path.display()))?
        .len();
    if size > MAX_ROD_FILE {
        anyhow::bail!(
            "rod file {} is {} MiB: more than the limit of {} MiB for a rod file",
            path.display(),
            size >> 20,
            MAX_ROD_FILE >> 20
        );
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read rod file {}", path.display()))?;
    Rod::from_toml_str(&text).with_context(|| format!("in {}", path.display()))
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
}
