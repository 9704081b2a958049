//! `rodshape calibrate stiffness`: the rod's stiffness identified from a recording, written as a rod file.

use super::*;
use rodshape::identify::{FitResult, IdentifiedRod, StiffnessModel, StiffnessRequest, fit_stiffness};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(super) enum Model {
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
pub(crate) enum From {
    /// Full shapes (`positions` and `rotations`).
    Shape,
    /// Tip poses (`tip`).
    Tip,
    /// Centreline markers (`markers`, header `marker_s`): bending only.
    Markers,
}

#[derive(Args, Debug)]
pub(super) struct StiffnessArgs {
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
    #[arg(long, value_parser = crate::cli::scheme_parser())]
    scheme: Option<Scheme>,
    /// Rod file giving length, weight and intrinsic strain; its stiffness is the starting guess and
    /// is kept for what is not identified (e.g. twist from markers) [default: the recording's length, no weight].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Tare file (`calibrate tare`): its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
    #[command(flatten)]
    noise: MeasurementNoise,
    /// Strain (rad/m) under which a component counts as not excited.
    #[arg(long, default_value_t = IdentifySettings::default().min_strain)]
    min_strain: f64,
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

/// The rod the identification starts from: the rod file, or the recording's length.
pub(super) fn prior_rod(rod: Option<&Path>, rec: &Recording) -> anyhow::Result<(Rod, bool)> {
    match rod {
        Some(p) => {
            let rod = crate::cli::read_rod(p)?;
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

pub(super) fn run(args: StiffnessArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        let inputs = [
            ("--recording", Some(args.recording.as_path())),
            ("--rod", args.rod.as_deref()),
            ("--tare", args.tare.as_deref()),
        ];
        crate::cli::refuse_input_as_output("--out", out, &inputs)?;
    }
    let rec = read_recording(&args.recording)?;
    // The stiffness fit models a passive rod: an actuated sample would be fitted as if
    // its tendons were slack.
    if let Some(i) = rec
        .samples
        .iter()
        .position(|s| s.actuation.as_ref().is_some_and(|a| a.iter().any(|v| *v != 0.0)))
    {
        bail!(
            "{}: line {}: the sample is actuated (its \"actuation\" is not all 0): identify the stiffness \
             from samples with the actuators slack, then their gains with `calibrate actuation`",
            args.recording.display(),
            rec.lines[i]
        );
    }
    let bias = read_tare(args.tare.as_deref())?;
    let (prior, has_prior) = prior_rod(args.rod.as_deref(), &rec)?;
    let settings = identify_settings(&args)?;
    let from = choose_from(args.from, &rec)?;
    let model = stiffness_model(&args);
    let n = rec.samples.len();
    let source = args.recording.display();
    let request = StiffnessRequest {
        prior: &prior,
        has_prior,
        model,
        scheme: args.scheme,
        settings: &settings,
    };
    let fit = fit_with_progress(n, from, &rec, &bias, |obs, progress| {
        fit_stiffness(&request, obs, progress)
    })?;
    let mut report = String::new();
    writeln!(report, "rodshape: {n} samples from {source}: {}", fit.how)?;
    match &fit.result {
        FitResult::Profile(f) => report_fit(&mut report, f)?,
        FitResult::Joints(j) => report_joints(&mut report, j)?,
    }
    // The report first: if no rod can be built, it says why.
    eprint!("{report}");
    let IdentifiedRod { rod, kept } = identified_rod(&fit, args.model)?;
    let kept_note: String = kept.iter().map(|k| format!("# {k}.\n")).collect();
    if !kept_note.is_empty() {
        eprint!("rodshape: warning:\n{}", kept_note.replace("# ", "  "));
    }
    let mut text = rod_file_header(&source.to_string(), n, model, &rod, &kept_note);
    text.push_str(&rod.to_toml_string());
    write_out(args.out.as_deref(), &text, "rod file")
}

/// The identification settings from the command line, checked before any fitting starts.
fn identify_settings(args: &StiffnessArgs) -> anyhow::Result<IdentifySettings> {
    let settings = IdentifySettings {
        min_strain: args.min_strain,
        outlier_threshold: args.reject_outliers,
        fit_stretch: args.stretch,
        ..args.noise.settings()
    };
    settings.validate()?;
    Ok(settings)
}

/// What to fit to: `--from`, else the richest kind of data every sample has.
pub(super) fn choose_from(from: Option<From>, rec: &Recording) -> anyhow::Result<From> {
    Ok(match from {
        Some(f) => f,
        None if rec.all_have_shapes() => From::Shape,
        None if rec.all_have_tips() => From::Tip,
        None if rec.all_have_markers() => From::Markers,
        None => {
            bail!("not every sample has the same kind of data (full shape, tip or markers): choose one with --from")
        }
    })
}

/// The library's stiffness model for `--model` (and `--stations`).
fn stiffness_model(args: &StiffnessArgs) -> StiffnessModel {
    match args.model {
        Model::Uniform => StiffnessModel::Profile(ProfileModel::Uniform),
        Model::Taper => StiffnessModel::Profile(ProfileModel::Taper),
        Model::Stations => StiffnessModel::Profile(ProfileModel::Stations(usize::from(args.stations))),
        Model::PerJoint => StiffnessModel::PerJoint,
    }
}

/// The rod file of the fit; when a quantity is not identified, the error says how to get
/// a rod anyway (a prior rod file, or a coarser model for per-joint fits).
fn identified_rod(fit: &identify::StiffnessFit, model: Model) -> anyhow::Result<IdentifiedRod> {
    fit.rod().map_err(|e| match e {
        identify::IdentifyError::NotIdentified { .. } => anyhow::anyhow!(
            "{e}; give --rod FILE to keep its value for what the data do not identify{}",
            if model == Model::PerJoint {
                ", or use --model uniform/taper"
            } else {
                ""
            }
        ),
        e => e.into(),
    })
}

/// The comment lines at the top of the calibrated rod file: where it came from, what was
/// kept from the prior, and what its covariance means.
fn rod_file_header(source: &str, n: usize, model: StiffnessModel, rod: &Rod, kept_note: &str) -> String {
    format!(
        "# Calibrated by `rodshape calibrate stiffness` from {source} ({n} samples, model {}).\n# Uncertainties and residuals: see the command's report.\n{}{kept_note}",
        match model {
            StiffnessModel::PerJoint => "per-joint".to_string(),
            StiffnessModel::Profile(profile) => profile.to_string(),
        },
        match &rod.stiffness.covariance {
            Some(_) => format!(
                "# stiffness.covariance: the covariance of the stiffness values {:?}, (N·m²)², from the fit's\n\
                 # cluster-robust standard errors (rows of zeros: not identified, held exact).\n",
                rod.stiffness_parameter_names()
            ),
            None => String::new(),
        }
    )
}

fn fmt_estimate(e: &StiffnessEstimate) -> String {
    match e {
        StiffnessEstimate::Identified { value, std_error } => match std_error {
            Some(se) => format!("{value:>12.6}  ± {se:.2e}  ({:.2}%)", 100.0 * se / value),
            None => format!("{value:>12.6}  (one sample: no std error)"),
        },
        StiffnessEstimate::NotIdentifiable(reason) => format!("{reason}"),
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
    let groups = Component::ALL
        .iter()
        .map(|c| (c.name(), fit.component(*c).condition_number));
    report_conditions(out, groups, fit.condition_number)?;
    report_residuals(out, &fit.residuals, fit.evaluations, fit.converged)?;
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
                StiffnessEstimate::Identified { value, std_error } => match std_error {
                    Some(se) => format!("{value:.6} ± {se:.2e}"),
                    None => format!("{value:.6}"),
                },
                StiffnessEstimate::NotIdentifiable(_) => "not identifiable".into(),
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
            if let StiffnessEstimate::NotIdentifiable(reason) = e {
                writeln!(out, "  joint {} {}: {reason}", j.joint, c.name())?;
                return Ok(()); // one example is enough; the table shows the rest
            }
        }
    }
    Ok(())
}
