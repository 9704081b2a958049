//! `rodshape calibrate actuation`: the actuators' gains identified from an actuated
//! recording, the rod's stiffness held, written into the rod file.

use super::*;
use rodshape::identify::{ActuationFit, fit_actuation};
use rodshape::rod::ActuatorKind;
use stiffness::{From, choose_from, prior_rod};

#[derive(Args, Debug)]
pub(super) struct ActuationArgs {
    /// Rod file: length, stiffness (held), weight and the `[[actuator]]` tables whose gains
    /// are the fit's start (and are kept for what the data do not identify).
    #[arg(long)]
    rod: PathBuf,
    /// Recording (JSON lines, calib/IDENTIFICATION.md): wrenches with each sample's
    /// `actuation` values and its shape, tip pose or markers.
    #[arg(long)]
    recording: PathBuf,
    /// What to fit to [default: shape if every sample has one, else tip, else markers].
    #[arg(long, value_enum)]
    from: Option<From>,
    /// The actuators whose gains to fit, by name, comma-separated [default: every one].
    #[arg(long, value_delimiter = ',')]
    actuators: Option<Vec<String>>,
    /// Tare file (`calibrate tare`): its bias is subtracted from every wrench.
    #[arg(long)]
    tare: Option<PathBuf>,
    #[command(flatten)]
    noise: MeasurementNoise,
    /// Write the calibrated rod file here [default: print it on stdout].
    #[arg(long)]
    out: Option<PathBuf>,
}

pub(super) fn run(args: ActuationArgs) -> anyhow::Result<()> {
    if let Some(out) = &args.out {
        let inputs = [
            ("--recording", Some(args.recording.as_path())),
            ("--rod", Some(args.rod.as_path())),
            ("--tare", args.tare.as_deref()),
        ];
        crate::cli::refuse_input_as_output("--out", out, &inputs)?;
    }
    let rec = read_recording(&args.recording)?;
    let bias = read_tare(args.tare.as_deref())?;
    let (prior, _) = prior_rod(Some(&args.rod), &rec)?;
    if prior.actuators.is_empty() {
        bail!(
            "the rod file {} has no [[actuator]] tables: there is no gain to fit (calib/README.md, actuators)",
            args.rod.display()
        );
    }
    let fit_list = chosen_actuators(&prior, args.actuators.as_deref())?;
    let actuation = rec
        .actuation(prior.actuators.len())
        .with_context(|| format!("in recording {}", args.recording.display()))?;
    let settings = args.noise.settings();
    settings.validate()?;
    let from = choose_from(args.from, &rec)?;
    let n = rec.samples.len();
    let source = args.recording.display();
    let fit = fit_with_progress(n, from, &rec, &bias, |obs, progress| {
        fit_actuation(&prior, obs, &actuation, &fit_list, &settings, progress)
    })?;
    let mut report = String::new();
    writeln!(
        report,
        "rodshape: {n} samples from {source}: {}, Levenberg-Marquardt over the rk4 forward map, stiffness held",
        match from {
            From::Shape => "full shapes",
            From::Tip => "tip poses",
            From::Markers => "markers",
        }
    )?;
    report_gains(&mut report, &fit)?;
    eprint!("{report}");
    let (rod, kept) = fit.apply_to(&prior)?;
    if !kept.is_empty() {
        eprintln!(
            "rodshape: warning: kept from {} (not identified): {}",
            args.rod.display(),
            kept.join(", ")
        );
    }
    let mut text = format!(
        "# Calibrated by `rodshape calibrate actuation` from {source} ({n} samples): the gains of {}.\n\
         # Standard errors and residuals: see the command's report.\n",
        fit.actuators
            .iter()
            .map(|a| a.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    for k in &kept {
        writeln!(text, "# {k}: not identified, kept from {}.", args.rod.display())?;
    }
    text.push_str(&rod.to_toml_string());
    write_out(args.out.as_deref(), &text, "rod file")
}

/// The indices of the actuators `--actuators` names (every one without it).
fn chosen_actuators(rod: &Rod, names: Option<&[String]>) -> anyhow::Result<Vec<usize>> {
    let all: Vec<String> = (0..rod.actuators.len()).map(|i| rod.actuator_name(i)).collect();
    let Some(names) = names else {
        return Ok((0..all.len()).collect());
    };
    let mut out = Vec::new();
    for name in names {
        let Some(i) = all.iter().position(|a| a == name.trim()) else {
            bail!(
                "--actuators: the rod has no actuator {name:?} (its actuators: {})",
                all.join(", ")
            );
        };
        if !out.contains(&i) {
            out.push(i);
        }
    }
    out.sort_unstable();
    Ok(out)
}

fn report_gains(out: &mut String, fit: &ActuationFit) -> anyhow::Result<()> {
    writeln!(out, "actuator gains, value ± standard error:")?;
    for a in &fit.actuators {
        let labels: &[&str] = match a.kind {
            ActuatorKind::Tendon => &["offset y (m)", "offset z (m)"],
            ActuatorKind::Chamber => &[
                "curvature twist (rad/m per unit)",
                "curvature bend_y (rad/m per unit)",
                "curvature bend_z (rad/m per unit)",
            ],
        };
        for (label, e) in labels.iter().zip(&a.gains) {
            let cell = match e {
                identify::StiffnessEstimate::Identified { value, std_error } => match std_error {
                    Some(se) => format!("{value:>11.4e}  ± {se:.2e}"),
                    None => format!("{value:>11.4e}  (one sample: no std error)"),
                },
                identify::StiffnessEstimate::NotIdentifiable(reason) => format!("{reason}"),
            };
            writeln!(out, "  {:<12} {label:<34} {cell}", a.name)?;
        }
    }
    let groups = fit.actuators.iter().map(|a| (a.name.as_str(), a.condition_number));
    report_conditions(out, groups, fit.condition_number)?;
    report_residuals(out, &fit.residuals, fit.evaluations, fit.converged)
}
