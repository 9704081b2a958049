//! Command-line interface: argument parsing and the subcommands.

mod bench;
mod calib_edit;
mod calibrate;
mod config_file;
mod generate;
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

/// The conventions, a literal (for `concat!`): see [`CONVENTIONS`].
macro_rules! conventions {
    () => {
        "\
Units are SI: length m, force N, moment N·m, stiffness N·m².
Base frame: origin at the clamped base point p0, x along the rod's tangent at the
base, y and z its principal bending axes. Every shape is given in the base frame.
The base wrench (fx,fy,fz,mx,my,mz) is the force and moment the rod applies to its
base, in the base frame, the moment taken about p0. For a rod loaded only at its tip
by (f_t, m_t): f = f_t and m = m_t + (p_tip - p0) x f_t. A sensor's reading must be
mounted (rotated, offset, sign-corrected) to this convention first."
    };
}

pub(crate) const CONVENTIONS: &str = conventions!();

/// What `rodshape` exits with (docs/deploying.md, "Exit codes"), so that a supervisor can
/// tell a restart from a fix: `run`'s long help, after the conventions.
const RUN_HELP: &str = concat!(
    conventions!(),
    "

Exit codes: 0 a clean stop (Ctrl-C, SIGTERM, SIGHUP, the end of --duration); 1 bad
configuration or input (a flag, a file, a key of --config; samples none of which could be
estimated); 2 the sensor never delivered
(not found, or no sample before the run ended); 3 a recording error with
--stop-on-record-error."
);

/// Exit code: bad configuration or input (and every error without a code of its own).
pub(crate) const EXIT_BAD_INPUT: u8 = 1;
/// Exit code: the sensor never delivered.
pub(crate) const EXIT_NO_SENSOR: u8 = 2;
/// Exit code: a recording error ended the run (`--stop-on-record-error`).
pub(crate) const EXIT_RECORD_ERROR: u8 = 3;

/// An error that ends `rodshape` with an exit code of its own; any
/// other error exits with [`EXIT_BAD_INPUT`]. The codes are in `run --help` ([`RUN_HELP`]).
#[derive(Debug, thiserror::Error)]
#[error("{error:#}")]
pub(crate) struct Exit {
    pub code: u8,
    pub error: anyhow::Error,
}

impl Exit {
    pub fn new(code: u8, error: impl Into<anyhow::Error>) -> Self {
        Self {
            code,
            error: error.into(),
        }
    }
}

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
    ///
    /// A later option overrides an earlier one, and the command line a --config file's.
    #[command(after_long_help = RUN_HELP, args_override_self = true)]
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
    /// Print the shell completions of rodshape (bash, zsh or fish) on stdout.
    Completions(generate::CompletionsArgs),
    /// Write the man pages of rodshape and of each subcommand (roff) into a folder.
    Man(generate::ManArgs),
}

/// Runs the CLI; errors are printed with their causes, and the exit code says what kind
/// of error ([`RUN_HELP`]).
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
        Command::Completions(args) => generate::completions(&args),
        Command::Man(args) => generate::man(&args),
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
            ExitCode::from(e.downcast_ref::<Exit>().map_or(EXIT_BAD_INPUT, |x| x.code))
        }
    }
}

/// The command line parsed, with `run --config FILE`'s options put before the command
/// line's; else the exit code (0 for `--help` and `--version`, 1 for an error, said).
fn parse(args: &[std::ffi::OsString]) -> Result<(Cli, ArgMatches, Option<config_file::ConfigFile>), ExitCode> {
    let refuse = |e: anyhow::Error| {
        eprintln!("rodshape: error: {e:#}");
        ExitCode::from(EXIT_BAD_INPUT)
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

/// Says clap's error `e` (naming the key and line of `file` it is about, if one is) and
/// gives the exit code: 0 after `--help` or `--version`, else 1 (not clap's own 2, which
/// means here that the sensor never delivered).
fn clap_error(e: &clap::Error, file: Option<&config_file::ConfigFile>, alone: Option<&ArgMatches>) -> ExitCode {
    if e.exit_code() == 0 {
        let _ = e.print();
        return ExitCode::SUCCESS;
    }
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
            if let Some(file) = file {
                eprintln!(
                    "rodshape: (the command line with the options of config {})",
                    file.path.display()
                );
            }
        }
    }
    ExitCode::from(EXIT_BAD_INPUT)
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

/// Reads and validates a rod file (at most `rodshape::files::MAX_ROD_FILE` bytes read).
fn read_rod(path: &Path) -> anyhow::Result<Rod> {
    let text = rodshape::files::read_to_string_bounded(path, rodshape::files::MAX_ROD_FILE)
        .with_context(|| format!("cannot read rod file {}", path.display()))?;
    Rod::from_toml_str(&text).with_context(|| format!("in {}", path.display()))
}

/// Refuses to write `output` (given as `flag`) when it is one of `inputs` (`(flag, path)`,
/// a path not given `None`), by device and inode: a hard link, a symbolic link or another
/// spelling of an input's path is that input, refused whatever `--overwrite` says.
fn refuse_input_as_output(flag: &str, output: &Path, inputs: &[(&str, Option<&Path>)]) -> anyhow::Result<()> {
    let given: Vec<(&str, &Path)> = inputs.iter().filter_map(|&(f, p)| Some((f, p?))).collect();
    if let Some((input_flag, input)) = rodshape::files::same_as_input(output, &given) {
        anyhow::bail!(
            "{flag} {}: that is the {input_flag} file this run reads ({}, the same file by device and inode); \
             write to another file (nothing written)",
            output.display(),
            input.display()
        );
    }
    Ok(())
}

/// Runs `work`, saying on stderr that `what` is still running once it has taken more
/// than a second, and again every second after (with the time so far), so a long step
/// (planning a rod of many stations) is never silent.
fn while_slow<T: Send>(what: &str, work: impl FnOnce() -> T + Send) -> T {
    let started = std::time::Instant::now();
    let (done, wait) = std::sync::mpsc::channel::<()>();
    std::thread::scope(|scope| {
        scope.spawn(move || {
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                wait.recv_timeout(std::time::Duration::from_secs(1))
            {
                eprintln!("rodshape: {what}: {:.0} s so far", started.elapsed().as_secs_f64());
            }
        });
        let out = work();
        drop(done);
        out
    })
}

fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
}
