//! Command-line interface: argument parsing and the subcommands.

mod bench;
mod calib_edit;
mod calibrate;
mod config_file;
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
use clap::{ArgMatches, CommandFactory, FromArgMatches, Parser, Subcommand};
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
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the real-time daemon: read a sensor (or a simulated one), estimate every sample, publish.
    /// A later option overrides an earlier one (and the command line a --config file's).
    #[command(after_long_help = CONVENTIONS, args_override_self = true)]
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
    logger::init();
    let (cli, matches, file) = match parse(&args) {
        Ok(parsed) => parsed,
        Err(code) => return code,
    };
    deprecation_notes(&args);
    let run_matches = matches.subcommand_matches("run");
    let result = match cli.command {
        Command::Run(args) if args.print_config => run_matches
            .context("the run command's arguments")
            .and_then(config_file::print)
            .map(|text| print!("{text}")),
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
            if let (Some(file), Some(m)) = (&file, &file_free_matches(&args)) {
                for origin in file.origins(&format!("{e:#}"), &|key| given(m, key)) {
                    eprintln!("rodshape: {origin}");
                }
            }
            ExitCode::FAILURE
        }
    }
}

/// The command line parsed, with `run --config FILE`'s options put before the command
/// line's; else the exit code (clap's for its own errors, 1 for the file's), said.
fn parse(args: &[std::ffi::OsString]) -> Result<(Cli, ArgMatches, Option<config_file::ConfigFile>), ExitCode> {
    let refuse = |e: anyhow::Error| {
        eprintln!("rodshape: error: {e:#}");
        ExitCode::FAILURE
    };
    let alone = file_free_matches(args);
    let config = alone
        .as_ref()
        .and_then(|m| m.get_one::<std::path::PathBuf>("config").cloned());
    let file = match config {
        Some(path) => Some(config_file::ConfigFile::read(&path).map_err(refuse)?),
        None => None,
    };
    let all = match &file {
        Some(file) => config_file::with_file_args(args, file),
        None => args.to_vec(),
    };
    let parsed = Cli::command()
        .try_get_matches_from(&all)
        .and_then(|m| Cli::from_arg_matches(&m).map(|cli| (cli, m)));
    match parsed {
        Ok((cli, matches)) => Ok((cli, matches, file)),
        Err(e) => Err(clap_error(&e, file.as_ref(), alone.as_ref())),
    }
}

/// Says clap's error `e`, naming the key and line of `file` it is about, if one is (exit
/// code 1); else clap says it and exits as it does.
fn clap_error(e: &clap::Error, file: Option<&config_file::ConfigFile>, alone: Option<&ArgMatches>) -> ExitCode {
    let arg = match e.get(clap::error::ContextKind::InvalidArg) {
        Some(clap::error::ContextValue::String(arg)) => Some(arg.as_str()),
        _ => None,
    };
    let origin = file
        .zip(arg)
        .and_then(|(file, arg)| file.origin_of_arg(arg, &|key| alone.is_some_and(|m| given(m, key))));
    match origin {
        Some(origin) => {
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or_default();
            eprintln!("rodshape: error: {origin}: {}", first.trim_start_matches("error: "));
        }
        None => {
            let _ = e.print();
            if let Some(file) = file
                && e.use_stderr()
            {
                eprintln!(
                    "rodshape: (the command line with the options of config {})",
                    file.path.display()
                );
            }
            return ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    }
    ExitCode::FAILURE
}

/// The `run` command's matches from the command line alone (no file), parsed leniently:
/// what it gives `--config`, and which options it sets itself.
fn file_free_matches(args: &[std::ffi::OsString]) -> Option<ArgMatches> {
    let matches = Cli::command().ignore_errors(true).try_get_matches_from(args).ok()?;
    matches.subcommand_matches("run").cloned()
}

/// Whether the command line itself gives `run`'s option `key`.
fn given(matches: &ArgMatches, key: &str) -> bool {
    matches.value_source(key) == Some(clap::parser::ValueSource::CommandLine)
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
