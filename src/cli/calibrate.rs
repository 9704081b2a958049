//! `rodshape calibrate`: tare, stiffness identification, checks. Formats and a worked
//! example: calib/IDENTIFICATION.md.

use rodshape::recording::calibration as recording;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rodshape::identify::{
    self, Component, Estimate, IdentifySettings, JointEstimate, Measured, Observations, ProfileFit, ProfileModel,
};
use rodshape::rod::Discretisation;
use rodshape::{Estimator, Profile, Rod, Scheme};
use serde::{Deserialize, Serialize};

use recording::Recording;

/// Reads a recording; says so when it was cut (its complete records are used).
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
    Tare(TareArgs),
    /// Identify the rod's stiffness from a recording; print it with uncertainties and write a rod file.
    Stiffness(StiffnessArgs),
    /// How well a rod file explains a recording: tip, shape and marker residuals.
    Check(CheckArgs),
    /// Write a simulated recording from a rod file (known true stiffness): random wrenches,
    /// the rod's forward map, seeded sensor noise. For trying the calibration end to end.
    Simulate(SimulateArgs),
}

#[derive(Args, Debug)]
struct SimulateArgs {
    /// Rod file with the true stiffness.
    #[arg(long)]
    rod: PathBuf,
    /// Number of samples.
    #[arg(long, default_value_t = 40)]
    samples: usize,
    /// Scheme of the forward map.
    #[arg(long, default_value_t = Scheme::Rk4)]
    scheme: Scheme,
    /// Segments of the recorded shapes.
    #[arg(long, default_value_t = 32)]
    segments: usize,
    /// Number of markers, evenly spaced, the last at the tip.
    #[arg(long, default_value_t = 4)]
    markers: usize,
    /// Wrench noise, relative to the full scale of each component (0.005 = 0.5%).
    #[arg(long, default_value_t = 0.0)]
    noise: f64,
    /// Constant sensor bias added to every recorded wrench, fx,fy,fz,mx,my,mz.
    #[arg(long, allow_hyphen_values = true)]
    bias: Option<rodshape::BaseWrench>,
    /// Record the unloaded rod (no tip load: the true wrench is zero, or the weight's for a
    /// rod with `[gravity]`): a no-load segment for `calibrate tare`.
    #[arg(long)]
    unloaded: bool,
    /// Seed of the noise and of the wrenches.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write the recording here [default: stdout].
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct TareArgs {
    /// Recording (JSON lines, calib/IDENTIFICATION.md) with the rod unloaded.
    #[arg(long)]
    recording: PathBuf,
    /// Samples to average, as a half-open range of 0-based indices `START..END` [default: all].
    #[arg(long)]
    samples: Option<String>,
    /// Write the tare file here [default: print it on stdout].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also fold the bias into this sensor calibration file's `[tare]` (sensor axes),
    /// rewriting it: the recording's wrenches must have been mounted with this file.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Rod file: for a rod with `[gravity]`, the model's weight wrench at the tare
    /// orientation is subtracted from the mean (the tare must not remove the rod's own weight).
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Gravity gx,gy,gz in the base frame during the no-load segment, m/s² (the base's
    /// orientation at the tare) [default: the rod file's `[gravity] acceleration`].
    #[arg(long, allow_hyphen_values = true, requires = "rod")]
    gravity: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Model {
    /// One value per component.
    Uniform,
    /// Linear from base to tip (two values per component).
    Taper,
    /// Piecewise linear on `--stations` evenly spaced stations.
    Stations,
    /// One value per joint of the recorded shapes (the chain's own springs; full shapes only).
    PerJoint,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum From {
    /// Full shapes (`positions` and `rotations`).
    Shape,
    /// Tip poses (`tip`).
    Tip,
    /// Centreline markers (`markers`, header `marker_s`): bending only.
    Markers,
}

#[derive(Args, Debug)]
struct StiffnessArgs {
    /// Recording (JSON lines, calib/IDENTIFICATION.md): wrenches with shapes, tip poses or markers.
    #[arg(long)]
    recording: PathBuf,
    /// Stiffness profile to fit.
    #[arg(long, value_enum)]
    model: Model,
    /// Stations of `--model stations` (2 to 1000: three stiffnesses each, fitted together).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u16).range(2..=1000))]
    stations: u16,
    /// What to fit to [default: shape if every sample has one, else tip, else markers].
    #[arg(long, value_enum)]
    from: Option<From>,
    /// Model the shapes follow: `chain` (the paper's chain; linear, exact for a chain) or `rk4`
    /// (the continuous rod; Levenberg-Marquardt over the forward map) [default: rk4; chain for per-joint].
    #[arg(long)]
    scheme: Option<Scheme>,
    /// Rod file giving length, weight and intrinsic strain; its stiffness is the starting guess and
    /// is kept for what is not identified (e.g. twist from markers) [default: the recording's length, no weight].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Tare file (`calibrate tare`): its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
    /// Standard deviation of measured positions, m.
    #[arg(long, default_value_t = IdentifySettings::default().position_sigma)]
    position_sigma: f64,
    /// Standard deviation of measured orientations, rad.
    #[arg(long, default_value_t = IdentifySettings::default().rotation_sigma)]
    rotation_sigma: f64,
    /// Strain (rad/m) under which a component counts as not excited.
    #[arg(long, default_value_t = IdentifySettings::default().min_strain)]
    min_strain: f64,
    /// Steps of the rk4 forward map (at least).
    #[arg(long, default_value_t = IdentifySettings::default().segments)]
    segments: usize,
    /// Drop samples whose residual is more than this many scaled MADs above the median, and refit once.
    #[arg(long)]
    reject_outliers: Option<f64>,
    /// Also identify a uniform axial stiffness `stretch` = EA (N) (forward fits: needs samples
    /// under axial force; says so when the data do not identify it).
    #[arg(long)]
    stretch: bool,
    /// Write the calibrated rod file here [default: print it on stdout].
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(Args, Debug)]
struct CheckArgs {
    /// Rod file to check.
    #[arg(long)]
    rod: PathBuf,
    /// Recording (JSON lines) with shapes, tip poses or markers.
    #[arg(long)]
    recording: PathBuf,
    /// Scheme [default: the rod file's, else rk4].
    #[arg(long)]
    scheme: Option<Scheme>,
    /// Segments [default: the rod file's, else the recorded shapes', else 32].
    #[arg(long)]
    segments: Option<usize>,
    /// Tare file: its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    match args.command {
        CalibrateCommand::Tare(a) => tare(a),
        CalibrateCommand::Stiffness(a) => stiffness(a),
        CalibrateCommand::Check(a) => check(a),
        CalibrateCommand::Simulate(a) => simulate(a),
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

// ------------------------------------------------------------------ tare

/// The tare file: `[tare] bias = [6 numbers]` plus its spread and sample count.
#[derive(Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
struct TareFile {
    tare: Tare,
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
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read tare file {}", path.display()))?;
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

fn tare(args: TareArgs) -> anyhow::Result<()> {
    let rec = read_recording(&args.recording)?;
    let (start, end) = match &args.samples {
        Some(r) => parse_range(r, rec.samples.len())?,
        None => (0, rec.samples.len()),
    };
    let n = end - start;
    let segment = &rec.samples[start..end];
    let mean: [f64; 6] = std::array::from_fn(|k| segment.iter().map(|s| s.wrench[k]).sum::<f64>() / n as f64);
    let std: [f64; 6] = std::array::from_fn(|k| {
        if n < 2 {
            0.0
        } else {
            (segment.iter().map(|s| (s.wrench[k] - mean[k]).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        }
    });
    let names = rodshape::wrench::COMPONENT_NAMES;
    eprintln!(
        "rodshape: tare from samples {start}..{end} ({n}) of {}",
        args.recording.display()
    );
    // The unloaded rod's own weight is a real load, not a sensor bias.
    let mut mean = mean;
    let mut weight_note = String::new();
    if let Some(path) = &args.rod {
        let rod = super::read_rod(path)?;
        let gravity = match &args.gravity {
            Some(text) => parse_gravity(text)?,
            None => rod.default_acceleration(),
        };
        match rod.linear_density() {
            Some(rho) if rho > 0.0 => {
                let w = weight_wrench(&rod, gravity)?.to_array();
                eprintln!(
                    "rodshape: subtracting the rod's weight wrench at gravity {gravity} m/s² (base frame): {:?}",
                    w.map(|v| (v * 1e9).round() / 1e9)
                );
                for k in 0..6 {
                    mean[k] -= w[k];
                }
                weight_note = format!(
                    "# The rod's own weight wrench {w:?} (at gravity {:?} m/s², from {}) is not part of the bias.\n",
                    gravity.to_array(),
                    path.display()
                );
            }
            _ if args.gravity.is_some() => {
                bail!(
                    "--gravity: the rod file {} has no mass ([gravity] linear_density)",
                    path.display()
                )
            }
            _ => eprintln!(
                "rodshape: the rod file {} has no mass: no weight to subtract",
                path.display()
            ),
        }
    }
    for k in 0..6 {
        eprintln!(
            "  {:>2}  bias {:>+12.6e}  std {:>10.3e}  (std of the mean {:.1e})",
            names[k],
            mean[k],
            std[k],
            std[k] / (n as f64).sqrt()
        );
    }
    if n < 2 {
        eprintln!("rodshape: warning: one sample gives no standard deviation");
    }
    let file = TareFile {
        tare: Tare {
            bias: mean,
            std: Some(std),
            samples: Some(n),
        },
    };
    let text = format!(
        "# rodshape calibrate tare: sensor bias (mean wrench over a no-load segment), N and N·m,\n# in the recording's wrench frame; subtract it from every reading.\n# From {} samples {start}..{end}.\n{weight_note}{}",
        args.recording.display(),
        toml::to_string(&file).expect("a tare serialises")
    );
    write_out(args.out.as_deref(), &text, "tare file")?;
    if let Some(path) = &args.calib {
        fold_into_calibration(path, &mean)?;
    }
    Ok(())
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

fn parse_gravity(text: &str) -> anyhow::Result<glam::DVec3> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 3 && v.iter().all(|x| x.is_finite()))
        .with_context(|| format!("--gravity {text:?}: expected three finite numbers gx,gy,gz (m/s²)"))?;
    Ok(glam::DVec3::new(v[0], v[1], v[2]))
}

/// The recorded wrenches were mounted with `path`'s tare t0 subtracted:
/// `w = M(r - t0)`. A remaining base-frame bias `b` means the sensor's bias is
/// `t0 + M^-1 b`, which is exactly the reading the mounting maps to `b`.
fn fold_into_calibration(path: &Path, bias: &[f64; 6]) -> anyhow::Result<()> {
    use rodshape::sensor::mounting::{Calibration, Mounting};
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut calibration = Calibration::from_toml_str(&text).with_context(|| format!("in {}", path.display()))?;
    let mounting = Mounting::from_calibration(&calibration)?;
    let sensor_bias = mounting.reading_for(&rodshape::BaseWrench::from_array(*bias));
    calibration.tare.force = sensor_bias.force.to_array();
    calibration.tare.moment = sensor_bias.moment.to_array();
    let out = format!(
        "# Sensor calibration (calib/README.md); [tare] rewritten by `rodshape calibrate tare`.\n{}",
        toml::to_string(&calibration).expect("a calibration serialises")
    );
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))?;
    eprintln!(
        "rodshape: the tare in {} is now force {:?} N, moment {:?} N·m (sensor axes)",
        path.display(),
        calibration.tare.force,
        calibration.tare.moment
    );
    Ok(())
}

fn write_out(path: Option<&Path>, text: &str, what: &str) -> anyhow::Result<()> {
    match path {
        Some(p) => {
            std::fs::write(p, text).with_context(|| format!("cannot write {what} {}", p.display()))?;
            eprintln!("rodshape: {what} written to {}", p.display());
        }
        None => print!("{text}"),
    }
    Ok(())
}

// ------------------------------------------------------------------ stiffness

/// The rod the identification starts from: the rod file, or the recording's length.
fn prior_rod(rod: Option<&Path>, rec: &Recording) -> anyhow::Result<(Rod, bool)> {
    match rod {
        Some(p) => {
            let rod = super::read_rod(p)?;
            if let Some(l) = rec.header.length
                && (l - rod.length).abs() > 1e-9 * rod.length
            {
                bail!(
                    "the rod file says length = {} m, the recording's header {l} m",
                    rod.length
                );
            }
            Ok((rod, true))
        }
        None => {
            let length = rec
                .header
                .length
                .context("the rod length is unknown: give --rod FILE or a \"length\" in the recording's header line")?;
            Ok((Rod::uniform(length, [1.0; 3]).context("the recording's header")?, false))
        }
    }
}

fn with_uniform_guess(rod: &Rod, k: f64) -> anyhow::Result<Rod> {
    Ok(rod
        .clone()
        .with_stiffness(Profile::Uniform(k), Profile::Uniform(k), Profile::Uniform(k))?)
}

fn stiffness(args: StiffnessArgs) -> anyhow::Result<()> {
    let rec = read_recording(&args.recording)?;
    let bias = read_tare(args.tare.as_deref())?;
    let (mut prior, has_prior) = prior_rod(args.rod.as_deref(), &rec)?;
    let settings = IdentifySettings {
        position_sigma: args.position_sigma,
        rotation_sigma: args.rotation_sigma,
        min_strain: args.min_strain,
        segments: args.segments,
        outlier_threshold: args.reject_outliers,
        fit_stretch: args.stretch,
        ..IdentifySettings::default()
    };
    settings.validate()?;
    let from = match args.from {
        Some(f) => f,
        None if rec.all_have_shapes() => From::Shape,
        None if rec.all_have_tips() => From::Tip,
        None if rec.all_have_markers() => From::Markers,
        None => {
            bail!("not every sample has the same kind of data (full shape, tip or markers): choose one with --from")
        }
    };
    let model = match args.model {
        Model::Uniform => ProfileModel::Uniform,
        Model::Taper => ProfileModel::Taper,
        Model::Stations => ProfileModel::Stations(usize::from(args.stations)),
        Model::PerJoint => ProfileModel::Uniform, // not used
    };
    model.validate()?;
    let scheme = match (args.model, args.scheme) {
        (Model::PerJoint, None | Some(Scheme::Chain)) => Scheme::Chain,
        (Model::PerJoint, Some(s)) => bail!(
            "--model per-joint identifies the springs of the paper's chain (--scheme chain); for the continuous rod ({s}) use --model stations --stations N"
        ),
        (_, None) => Scheme::Rk4,
        (_, Some(s @ (Scheme::Chain | Scheme::Rk4))) => s,
        (_, Some(s)) => bail!("--scheme {s}: identification supports chain (linear) and rk4 (forward-map fit)"),
    };
    if args.stretch && scheme == Scheme::Chain {
        bail!("--stretch is identified by the forward-map fit (--scheme rk4), not by the linear chain formulas");
    }
    if scheme == Scheme::Chain && from != From::Shape {
        bail!("--scheme chain (the linear per-joint formula) needs full shapes; tip poses and markers use rk4");
    }
    let n = rec.samples.len();
    let source = args.recording.display();
    let mut report = String::new();
    let mut kept_note = String::new();
    let (rod, discretisation) = if args.model == Model::PerJoint {
        let samples = rec.shape_samples(&bias)?;
        let segments = samples[0].shape.segments();
        writeln!(
            report,
            "rodshape: {n} samples from {source}: full shapes, {segments} segments; model per-joint (chain, linear, exact for a chain of {segments} links)"
        )?;
        let joints = identify::joints(&prior, &samples, &settings)?;
        report_joints(&mut report, &joints)?;
        eprint!("{report}");
        report.clear();
        let rod = joints_rod(&prior, has_prior, &joints, &mut kept_note)?;
        (rod, (Scheme::Chain, segments))
    } else {
        let mut bar = Progress::new(None, "{spinner} fitting: {msg} [{elapsed}]");
        let mut on_progress = |p: identify::Progress| {
            bar.tick(
                p.evaluations as u64,
                format!("{} evaluations of {} samples, cost {:.3e}", p.evaluations, n, p.cost),
            );
        };
        let (fit, discretisation) = match from {
            From::Shape => {
                let samples = rec.shape_samples(&bias)?;
                let segments = samples[0].shape.segments();
                let linear = identify::profile_from_shapes(&prior, &samples, model, &settings)?;
                if scheme == Scheme::Chain {
                    writeln!(
                        report,
                        "rodshape: {n} samples from {source}: full shapes, {segments} segments; model {model}; linear fit, chain convention (exact for a chain of {segments} links)"
                    )?;
                    (linear, (Scheme::Chain, segments))
                } else {
                    writeln!(
                        report,
                        "rodshape: {n} samples from {source}: full shapes, {segments} segments; model {model}; Levenberg-Marquardt over the rk4 map, started from the linear chain fit"
                    )?;
                    if let Ok((start, _)) = linear.apply_to(&prior, true) {
                        prior = start;
                    }
                    let fit = identify::profile_by_forward_fit(
                        &prior,
                        Observations::Shapes(&samples),
                        model,
                        &settings,
                        &mut on_progress,
                    )?;
                    (fit, (Scheme::Rk4, settings.segments.div_ceil(segments) * segments))
                }
            }
            From::Tip => {
                let samples = rec.tip_samples(&bias)?;
                let obs = Observations::Tips(&samples);
                if !has_prior {
                    let guess = identify::rough_stiffness(&prior, &obs)
                        .context("the tips show no deflection: nothing to identify from")?;
                    prior = with_uniform_guess(&prior, guess)?;
                }
                let orientation = if samples.iter().all(|s| s.rotation.is_some()) {
                    "with orientation"
                } else {
                    "positions only"
                };
                writeln!(
                    report,
                    "rodshape: {n} samples from {source}: tip poses ({orientation}); model {model}; Levenberg-Marquardt over the rk4 map ({} steps)",
                    settings.segments
                )?;
                let fit = identify::profile_by_forward_fit(&prior, obs, model, &settings, &mut on_progress)?;
                (fit, (Scheme::Rk4, settings.segments))
            }
            From::Markers => {
                let (arc_lengths, samples) = rec.marker_samples(&bias)?;
                let obs = Observations::Markers {
                    arc_lengths: &arc_lengths,
                    samples: &samples,
                };
                if !has_prior {
                    let guess = identify::rough_stiffness(&prior, &obs)
                        .context("the markers show no deflection: nothing to identify from")?;
                    prior = with_uniform_guess(&prior, guess)?;
                }
                writeln!(
                    report,
                    "rodshape: {n} samples from {source}: {} markers; model {model}; Levenberg-Marquardt over the rk4 map ({} steps)",
                    arc_lengths.len(),
                    settings.segments
                )?;
                let fit = identify::profile_by_forward_fit(&prior, obs, model, &settings, &mut on_progress)?;
                (fit, (Scheme::Rk4, settings.segments))
            }
        };
        bar.finish();
        report_fit(&mut report, &fit)?;
        // The report first: if no rod can be built, it says why.
        eprint!("{report}");
        report.clear();
        // Without a rod file only twist from positions (never identifiable there) falls back
        // to the starting guess; anything else not identified is an error.
        let twist_by_design = Component::ALL.iter().all(|c| {
            fit.component(*c).profile(fit.model).is_some()
                || (*c == Component::Twist
                    && fit
                        .component(*c)
                        .parameters
                        .iter()
                        .all(|e| matches!(e, Estimate::NotIdentifiable(identify::NotIdentifiable::NoOrientation))))
        });
        let (rod, kept) = fit
            .apply_to(&prior, has_prior || twist_by_design)
            .map_err(|e| anyhow::anyhow!("{e}; give --rod FILE to keep its value for what the data do not identify"))?;
        for c in kept {
            let source = if has_prior {
                "the --rod file"
            } else {
                "the starting guess"
            };
            writeln!(
                kept_note,
                "# {} is NOT identified from this recording: kept from {source}.",
                c.name()
            )?;
        }
        if let Some(Estimate::NotIdentifiable(reason)) = &fit.stretch {
            let kept = if prior.stiffness.stretch.is_some() {
                "kept from the --rod file"
            } else {
                "the rod stays inextensible"
            };
            writeln!(
                kept_note,
                "# stretch is NOT identified from this recording ({reason}; load the rod along its axis): {kept}."
            )?;
        }
        (rod, discretisation)
    };
    eprint!("{report}");
    if !kept_note.is_empty() {
        eprint!("rodshape: warning:\n{}", kept_note.replace("# ", "  "));
    }
    let mut rod = rod;
    rod.discretisation = Some(Discretisation {
        scheme: Some(discretisation.0),
        segments: Some(discretisation.1),
    });
    let mut text = format!(
        "# Calibrated by `rodshape calibrate stiffness` from {source} ({n} samples, model {}).\n# Uncertainties and residuals: see the command's report.\n{kept_note}",
        match args.model {
            Model::PerJoint => "per-joint".to_string(),
            _ => model.to_string(),
        }
    );
    text.push_str(&rod.to_toml_string());
    write_out(args.out.as_deref(), &text, "rod file")
}

fn fmt_estimate(e: &Estimate) -> String {
    match e {
        Estimate::Identified { value, std_error } => match std_error {
            Some(se) => format!("{value:>12.6}  ± {se:.2e}  ({:.2}%)", 100.0 * se / value),
            None => format!("{value:>12.6}  (one sample: no std error)"),
        },
        Estimate::NotIdentifiable(reason) => format!("{reason}"),
    }
}

fn report_fit(out: &mut String, fit: &ProfileFit) -> anyhow::Result<()> {
    writeln!(out, "stiffness (N·m²), value ± standard error:")?;
    for c in Component::ALL {
        let cf = fit.component(c);
        for (j, e) in cf.parameters.iter().enumerate() {
            let at = match fit.model {
                ProfileModel::Uniform => String::new(),
                _ => format!(" at s/L = {:.3}", fit.model.station(j)),
            };
            writeln!(out, "  {:<7}{at:<14} {}", c.name(), fmt_estimate(e))?;
        }
    }
    if let Some(e) = &fit.stretch {
        writeln!(out, "stretch (N), value ± standard error:")?;
        writeln!(out, "  {:<21} {}", "stretch", fmt_estimate(e))?;
    }
    let cond: Vec<String> = Component::ALL
        .iter()
        .map(|c| match fit.component(*c).condition_number {
            Some(k) => format!("{} {k:.3}", c.name()),
            None => format!("{} -", c.name()),
        })
        .collect();
    writeln!(
        out,
        "condition number (column-scaled): {}; all together {}",
        cond.join(", "),
        fit.condition_number.map_or("-".into(), |k| format!("{k:.3}"))
    )?;
    let r = &fit.residuals;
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
    if fit.evaluations > 0 {
        writeln!(
            out,
            "fit: {} forward evaluations of the sample set, {}",
            fit.evaluations,
            if fit.converged {
                "converged"
            } else {
                "NOT converged (evaluation budget spent)"
            }
        )?;
    }
    if !fit.rejected.is_empty() {
        writeln!(out, "outliers rejected (sample indices): {:?}", fit.rejected)?;
    }
    Ok(())
}

fn report_joints(out: &mut String, joints: &[JointEstimate]) -> anyhow::Result<()> {
    writeln!(out, "per-joint stiffness k = k_d l (N·m²), value ± standard error:")?;
    writeln!(
        out,
        "  {:>5} {:>8}  {:<36} {:<36} {:<36}",
        "joint", "s (m)", "twist", "bend_y", "bend_z"
    )?;
    for j in joints {
        let cells: Vec<String> = j
            .stiffness
            .iter()
            .map(|e| match e {
                Estimate::Identified { value, std_error } => match std_error {
                    Some(se) => format!("{value:.6} ± {se:.2e}"),
                    None => format!("{value:.6}"),
                },
                Estimate::NotIdentifiable(_) => "not identifiable".into(),
            })
            .collect();
        writeln!(
            out,
            "  {:>5} {:>8.4}  {:<36} {:<36} {:<36}",
            j.joint, j.arc_length, cells[0], cells[1], cells[2]
        )?;
    }
    for j in joints {
        for (c, e) in Component::ALL.iter().zip(&j.stiffness) {
            if let Estimate::NotIdentifiable(reason) = e {
                writeln!(out, "  joint {} {}: {reason}", j.joint, c.name())?;
                return Ok(()); // one example is enough; the table shows the rest
            }
        }
    }
    Ok(())
}

/// The rod of a per-joint fit: stations at the joints `s_i = i L/n` and the tip (the tip
/// station repeats the last joint; the chain never samples it), so that the chain with
/// `n` links has exactly the identified springs.
fn joints_rod(prior: &Rod, has_prior: bool, joints: &[JointEstimate], note: &mut String) -> anyhow::Result<Rod> {
    let mut profiles = Vec::new();
    for c in Component::ALL {
        let values: Option<Vec<f64>> = joints.iter().map(|j| j.stiffness[c.index()].value()).collect();
        match values {
            Some(mut v) => {
                v.push(*v.last().expect("at least one joint"));
                profiles.push(Profile::Stations(v));
            }
            None if has_prior => {
                writeln!(
                    note,
                    "# {} is NOT identified at every joint: kept from the --rod file.",
                    c.name()
                )?;
                let k = &prior.stiffness;
                profiles.push(match c {
                    Component::Twist => k.twist.clone(),
                    Component::BendY => k.bend_y.clone(),
                    Component::BendZ => k.bend_z.clone(),
                });
            }
            None => bail!(
                "{} is not identifiable at every joint from this recording (see the table); give --rod FILE to keep its value, or use --model uniform/taper",
                c.name()
            ),
        }
    }
    let [t, y, z]: [Profile; 3] = profiles.try_into().expect("three components");
    Ok(prior.clone().with_stiffness(t, y, z)?)
}

// ------------------------------------------------------------------ check

fn check(args: CheckArgs) -> anyhow::Result<()> {
    let rod = super::read_rod(&args.rod)?;
    let rec = read_recording(&args.recording)?;
    let bias = read_tare(args.tare.as_deref())?;
    let file = rod.discretisation.unwrap_or_default();
    let recorded_segments = rec.shape(0)?.map(|s| s.segments());
    let scheme = args.scheme.or(file.scheme).unwrap_or(Scheme::Rk4);
    let segments = args.segments.or(file.segments).or(recorded_segments).unwrap_or(32);
    let marker_s = rec.header.marker_s.clone();
    let mut est = Estimator::new(&rod, scheme, segments)?;
    let mut predicted = est.new_shape();
    let n = rec.samples.len();
    let mut bar = Progress::new(Some(n as u64), "{bar:40} {pos}/{len} samples [{elapsed}]");
    let mut residuals = Vec::with_capacity(n);
    for i in 0..n {
        est.estimate(&rec.wrench(i, &bias), &mut predicted)
            .with_context(|| format!("line {}", rec.lines[i]))?;
        let shape = rec.shape(i)?;
        let sample = &rec.samples[i];
        let markers: Option<Vec<glam::DVec3>> = sample
            .markers
            .as_ref()
            .map(|m| m.iter().map(|p| glam::DVec3::from_array(*p)).collect());
        if let (Some(m), s) = (&markers, &marker_s) {
            let s = s.as_ref().context("markers need the header's \"marker_s\"")?;
            if s.len() != m.len() {
                bail!(
                    "line {}: {} markers, the header's marker_s has {}",
                    rec.lines[i],
                    m.len(),
                    s.len()
                );
            }
        }
        let measured = Measured {
            shape: shape.as_ref(),
            tip_position: sample.tip.as_ref().map(|t| glam::DVec3::from_array(t.position)),
            tip_rotation: sample
                .tip
                .as_ref()
                .and_then(|t| t.rotation.as_ref().map(|r| r.matrix())),
            markers: markers.as_deref().zip(marker_s.as_deref()).map(|(m, s)| (s, m)),
        };
        residuals.push(identify::sample_residual(&predicted, rod.length, &measured));
        bar.tick(i as u64 + 1, String::new());
    }
    bar.finish();
    println!(
        "rodshape: {} explains {} ({n} samples) with {scheme}, {segments} segments:",
        args.rod.display(),
        args.recording.display()
    );
    let l = rod.length;
    let rows: [(&str, &str, Vec<Option<f64>>, f64); 7] = [
        (
            "tip position",
            "m",
            residuals.iter().map(|r| r.tip_position).collect(),
            l,
        ),
        (
            "tip orientation",
            "rad",
            residuals.iter().map(|r| r.tip_rotation).collect(),
            0.0,
        ),
        (
            "shape position RMS",
            "m",
            residuals.iter().map(|r| r.shape_rms).collect(),
            l,
        ),
        (
            "shape position max",
            "m",
            residuals.iter().map(|r| r.shape_max).collect(),
            l,
        ),
        (
            "shape frame max",
            "rad",
            residuals.iter().map(|r| r.shape_rotation_max).collect(),
            0.0,
        ),
        (
            "marker position RMS",
            "m",
            residuals.iter().map(|r| r.markers_rms).collect(),
            l,
        ),
        (
            "marker position max",
            "m",
            residuals.iter().map(|r| r.markers_max).collect(),
            l,
        ),
    ];
    println!(
        "  {:<20} {:>11} {:>11} {:>12}",
        "residual", "RMS", "max", "worst sample"
    );
    for (name, unit, values, length) in rows {
        if let Some(s) = identify::summarise(values) {
            let rel = if length > 0.0 {
                format!("  (RMS {:.2e} L)", s.rms / length)
            } else {
                String::new()
            };
            println!(
                "  {:<20} {:>9.3e} {unit:<3} {:>9.3e} {unit:<3} {:>6}{rel}",
                name, s.rms, s.max, s.worst_sample
            );
        }
    }
    Ok(())
}

// ------------------------------------------------------------------ simulate

fn simulate(args: SimulateArgs) -> anyhow::Result<()> {
    use rand::{RngExt, SeedableRng};
    let rod = super::read_rod(&args.rod)?;
    if args.samples == 0 || args.markers == 0 {
        bail!("--samples and --markers must be 1 or more");
    }
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        bail!(
            "--noise {}: must be a finite fraction of full scale, 0 or more",
            args.noise
        );
    }
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(args.seed);
    let gaussian = |rng: &mut rand::rngs::Xoshiro256PlusPlus| {
        let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    // Full scale: forces up to 1.5 k/L^2, moments up to 0.5 k/L (bending of order L/2).
    let k = rod.stiffness_at(0.0);
    let kb = 0.5 * (k.y + k.z);
    let l = rod.length;
    let full = [1.5 * kb / (l * l), 0.5 * kb / l];
    // The unloaded rod still carries its weight: its base wrench is the weight's.
    let unloaded = if args.unloaded {
        weight_wrench(&rod, rod.default_acceleration())?
    } else {
        rodshape::BaseWrench::ZERO
    };
    let true_wrenches: Vec<rodshape::BaseWrench> = (0..args.samples)
        .map(|_| {
            let a: [f64; 6] = std::array::from_fn(|i| full[i / 3] * (2.0 * rng.random::<f64>() - 1.0));
            if args.unloaded {
                unloaded
            } else {
                rodshape::BaseWrench::from_array(a)
            }
        })
        .collect();
    let bias = args.bias.map(|b| b.to_array()).unwrap_or([0.0; 6]);
    let mut est = Estimator::new(&rod, args.scheme, args.segments)?;
    let mut shape = est.new_shape();
    let marker_s: Vec<f64> = (1..=args.markers).map(|i| l * i as f64 / args.markers as f64).collect();
    let mut rec = Recording {
        header: recording::Header {
            rodshape_recording: recording::VERSION,
            length: Some(l),
            marker_s: Some(marker_s.clone()),
            source: Some(format!(
                "rodshape calibrate simulate: {} ({}, {} segments), noise {} of full scale, seed {}",
                args.rod.display(),
                args.scheme,
                args.segments,
                args.noise,
                args.seed
            )),
        },
        ..Recording::default()
    };
    let mut markers = Vec::new();
    for (i, w) in true_wrenches.iter().enumerate() {
        est.estimate(w, &mut shape)?;
        identify::interpolate_positions(&shape, l, &marker_s, &mut markers);
        let recorded: [f64; 6] =
            std::array::from_fn(|c| w.to_array()[c] + bias[c] + args.noise * full[c / 3] * gaussian(&mut rng));
        rec.samples.push(recording::Sample {
            t: Some(i as f64 * 0.01),
            wrench: recorded,
            positions: Some(shape.positions.iter().map(|p| p.to_array()).collect()),
            rotations: Some(shape.rotations.iter().map(|r| r.transpose().to_cols_array()).collect()),
            tip: Some(recording::Tip {
                position: shape.tip().to_array(),
                rotation: Some(recording::Rotation::from_matrix(&shape.tip_rotation())),
            }),
            markers: Some(markers.iter().map(|p| p.to_array()).collect()),
            weight: None,
        });
    }
    eprintln!(
        "rodshape: {} samples of {} ({}, {} segments, {} markers), wrench noise {} of full scale ({:.3} N, {:.3} N·m)",
        args.samples,
        args.rod.display(),
        args.scheme,
        args.segments,
        args.markers,
        args.noise,
        full[0],
        full[1]
    );
    write_out(args.out.as_deref(), &rec.to_jsonl(), "recording")
}
