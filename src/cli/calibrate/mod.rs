//! `rodshape calibrate`: tare, stiffness identification, checks, simulated recordings, one
//! file per subcommand. Formats and a worked example: calib/IDENTIFICATION.md.

mod actuation;
mod check;
mod simulate;
mod stiffness;
mod tare;

use rodshape::recording::calibration as recording;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rodshape::identify::{
    self, Component, IdentifySettings, JointEstimate, Measured, Observations, ProfileFit, ProfileModel,
    StiffnessEstimate,
};

use rodshape::{Estimator, Rod, Scheme};
use serde::{Deserialize, Serialize};

use recording::Recording;

/// Reads a recording; says so when it was cut (its complete records are used).
use actuation::ActuationArgs;
use check::CheckArgs;
use simulate::SimulateArgs;
use stiffness::StiffnessArgs;
use tare::TareArgs;

fn read_recording(path: &std::path::Path) -> anyhow::Result<Recording> {
    let rec = Recording::read(path)?;
    if let Some(t) = &rec.truncated {
        eprintln!("rodshape calibrate: {}: {t}", path.display());
    }
    Ok(rec)
}

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    #[command(subcommand)]
    command: CalibrateCommand,
}

#[derive(Subcommand, Debug)]
enum CalibrateCommand {
    /// Sensor bias from a no-load segment of a recording: mean wrench and its standard deviation.
    #[command(after_long_help = crate::cli::CONVENTIONS)]
    Tare(TareArgs),
    /// Identify the rod's stiffness from a recording; print it with uncertainties and write a rod file.
    #[command(after_long_help = crate::cli::CONVENTIONS)]
    Stiffness(StiffnessArgs),
    /// Identify the actuators' gains (a tendon's offset, a chamber's curvature per unit) from an
    /// actuated recording, the rod's stiffness held; print them with uncertainties and write a rod file.
    #[command(after_long_help = crate::cli::CONVENTIONS)]
    Actuation(ActuationArgs),
    /// How well a rod file explains a recording: tip, shape and marker residuals.
    #[command(after_long_help = crate::cli::CONVENTIONS)]
    Check(CheckArgs),
    /// Write a simulated recording from a rod file (known true stiffness): random wrenches,
    /// the rod's forward map, seeded sensor noise. For trying the calibration end to end.
    #[command(after_long_help = crate::cli::CONVENTIONS)]
    Simulate(SimulateArgs),
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    match args.command {
        CalibrateCommand::Tare(a) => tare::run(a),
        CalibrateCommand::Stiffness(a) => stiffness::run(a),
        CalibrateCommand::Actuation(a) => actuation::run(a),
        CalibrateCommand::Check(a) => check::run(a),
        CalibrateCommand::Simulate(a) => simulate::run(a),
    }
}

// ------------------------------------------------------------------ progress

/// A progress bar on stderr that shows itself only once a task has run for a second.
struct Progress {
    bar: ProgressBar,
    started: Instant,
    shown: bool,
}

impl Progress {
    fn new(len: Option<u64>, template: &str) -> Self {
        let bar = match len {
            Some(n) => ProgressBar::with_draw_target(Some(n), ProgressDrawTarget::hidden()),
            None => ProgressBar::with_draw_target(None, ProgressDrawTarget::hidden()),
        };
        bar.set_style(ProgressStyle::with_template(template).expect("a valid template"));
        Self {
            bar,
            started: Instant::now(),
            shown: false,
        }
    }

    fn tick(&mut self, position: u64, message: String) {
        if !self.shown && self.started.elapsed() > Duration::from_secs(1) {
            self.bar.set_draw_target(ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_position(position);
        self.bar.set_message(message);
    }

    fn finish(self) {
        self.bar.finish_and_clear();
    }
}

// ------------------------------------------------------------------ shared

/// The tare file: `[tare] bias = [6 numbers]` plus its spread and sample count.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct TareFile {
    tare: Tare,
    /// The noise of one reading about the drift, in the recording's wrench frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    noise: Option<TareNoise>,
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct TareNoise {
    /// The 6 x 6 covariance of one reading about the drift line, N², N²·m, N²·m².
    covariance: [[f64; 6]; 6],
}

#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct Tare {
    /// Mean wrench over the no-load segment, `[fx, fy, fz, mx, my, mz]`, N and N·m.
    bias: [f64; 6],
    /// Standard deviation of each component over the segment (noise of one reading).
    #[serde(default)]
    std: Option<[f64; 6]>,
    /// Samples averaged.
    #[serde(default)]
    samples: Option<usize>,
}

fn read_tare(path: Option<&Path>) -> anyhow::Result<[f64; 6]> {
    let Some(path) = path else { return Ok([0.0; 6]) };
    let text = rodshape::files::read_to_string_bounded(path, rodshape::files::MAX_SMALL_FILE)
        .with_context(|| format!("cannot read tare file {}", path.display()))?;
    let file: TareFile = toml::from_str(&text).with_context(|| format!("in tare file {}", path.display()))?;
    if !file.tare.bias.iter().all(|v| v.is_finite()) {
        bail!("tare file {}: bias {:?} is not finite", path.display(), file.tare.bias);
    }
    Ok(file.tare.bias)
}

fn parse_range(text: &str, len: usize) -> anyhow::Result<(usize, usize)> {
    let err = || format!("--samples {text:?}: expected START..END (0-based, END excluded), e.g. 0..200");
    let (a, b) = text.split_once("..").with_context(err)?;
    let start: usize = if a.is_empty() {
        0
    } else {
        a.trim().parse().with_context(err)?
    };
    let end: usize = if b.is_empty() {
        len
    } else {
        b.trim().parse().with_context(err)?
    };
    if start >= end || end > len {
        bail!("--samples {text:?}: the recording has samples 0..{len}; the range must be non-empty and inside it");
    }
    Ok((start, end))
}

/// The base wrench of the rod carrying nothing but its weight under `gravity` (m/s²,
/// base frame): the boundary problem of the deflected rod (rk4, 64 steps, converged
/// Newton), zero for a rod without mass.
fn weight_wrench(rod: &Rod, gravity: glam::DVec3) -> anyhow::Result<rodshape::BaseWrench> {
    if rod.linear_density().is_none_or(|r| r == 0.0) {
        return Ok(rodshape::BaseWrench::ZERO);
    }
    let mut solver = rodshape::scene::TipLoadSolver::new(rod, Scheme::Rk4, 64)?;
    let mut w = rodshape::BaseWrench::ZERO;
    // A cold solve, then warm ones until the residual is at round-off.
    for _ in 0..4 {
        w = solver.solve_with_gravity(glam::DVec3::ZERO, glam::DVec3::ZERO, gravity)?;
    }
    let scale = gravity.length() * rod.linear_density().unwrap_or(0.0) * rod.length * rod.length;
    let converged = solver.residual() <= 1e-9 * (1.0 + scale);
    if !converged {
        bail!(
            "the rod's weight wrench did not converge (residual {:.1e} N·m): is the rod too soft to carry its own weight?",
            solver.residual()
        );
    }
    Ok(w)
}

/// The measurement noise and the forward map's steps, shared by the forward fits.
#[derive(Args, Debug)]
struct MeasurementNoise {
    /// Standard deviation of measured positions, m.
    #[arg(long, default_value_t = IdentifySettings::default().position_sigma)]
    position_sigma: f64,
    /// Standard deviation of measured orientations, rad.
    #[arg(long, default_value_t = IdentifySettings::default().rotation_sigma)]
    rotation_sigma: f64,
    /// Steps of the rk4 forward map (at least).
    #[arg(long, default_value_t = IdentifySettings::default().segments)]
    segments: usize,
}

impl MeasurementNoise {
    /// The default settings with these.
    fn settings(&self) -> IdentifySettings {
        IdentifySettings {
            position_sigma: self.position_sigma,
            rotation_sigma: self.rotation_sigma,
            segments: self.segments,
            ..IdentifySettings::default()
        }
    }
}

/// Reads the chosen observations (tare subtracted) and runs `fit` on them behind a
/// progress spinner, so a long Levenberg-Marquardt run shows it is alive.
fn fit_with_progress<T>(
    n: usize,
    from: stiffness::From,
    rec: &Recording,
    bias: &[f64; 6],
    fit: impl FnOnce(Observations, &mut dyn FnMut(identify::Progress)) -> Result<T, identify::IdentifyError>,
) -> anyhow::Result<T> {
    use stiffness::From;
    let mut bar = Progress::new(None, "{spinner} fitting: {msg} [{elapsed}]");
    let mut on_progress = |p: identify::Progress| {
        bar.tick(
            p.evaluations as u64,
            format!("{} evaluations of {} samples, cost {:.3e}", p.evaluations, n, p.cost),
        );
    };
    let result = match from {
        From::Shape => {
            let samples = rec.shape_samples(bias)?;
            fit(Observations::Shapes(&samples), &mut on_progress)
        }
        From::Tip => {
            let samples = rec.tip_samples(bias)?;
            fit(Observations::Tips(&samples), &mut on_progress)
        }
        From::Markers => {
            let (arc_lengths, samples) = rec.marker_samples(bias)?;
            let obs = Observations::Markers {
                arc_lengths: &arc_lengths,
                samples: &samples,
            };
            fit(obs, &mut on_progress)
        }
    };
    bar.finish();
    Ok(result?)
}

/// The condition-number line: each group's (a stiffness component, an actuator), then all together.
fn report_conditions<'a>(
    out: &mut String,
    groups: impl Iterator<Item = (&'a str, Option<f64>)>,
    overall: Option<f64>,
) -> anyhow::Result<()> {
    let cond: Vec<String> = groups
        .map(|(name, k)| match k {
            Some(k) => format!("{name} {k:.3}"),
            None => format!("{name} -"),
        })
        .collect();
    writeln!(
        out,
        "condition number (column-scaled): {}; all together {}",
        cond.join(", "),
        overall.map_or("-".into(), |k| format!("{k:.3}"))
    )?;
    Ok(())
}

/// The residual line of a forward or linear fit, and the fit's evaluations.
fn report_residuals(
    out: &mut String,
    r: &identify::FitResiduals,
    evaluations: usize,
    converged: bool,
) -> anyhow::Result<()> {
    let mut parts = Vec::new();
    if let Some(m) = r.rms_moment {
        parts.push(format!("joint moment RMS {m:.3e} N·m"));
    }
    if let (Some(a), Some(b)) = (r.rms_position, r.max_position) {
        parts.push(format!("position RMS {a:.3e} m, max {b:.3e} m"));
    }
    if let (Some(a), Some(b)) = (r.rms_rotation, r.max_rotation) {
        parts.push(format!("orientation RMS {a:.3e} rad, max {b:.3e} rad"));
    }
    writeln!(out, "residuals: {}", parts.join("; "))?;
    if evaluations > 0 {
        writeln!(
            out,
            "fit: {evaluations} forward evaluations of the sample set, {}",
            if converged {
                "converged"
            } else {
                "NOT converged (evaluation budget spent)"
            }
        )?;
    }
    Ok(())
}

fn write_out(path: Option<&Path>, text: &str, what: &str) -> anyhow::Result<()> {
    match path {
        Some(p) => {
            rodshape::files::write_atomic(p, text.as_bytes())
                .with_context(|| format!("cannot write {what} {}", p.display()))?;
            eprintln!("rodshape: {what} written to {}", p.display());
        }
        None => print!("{text}"),
    }
    Ok(())
}
