//! `rodshape calibrate tare`: the sensor bias (and its spread) from an unloaded segment of a recording.

use super::*;

#[derive(Args, Debug)]
pub(super) struct TareArgs {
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
pub(super) fn run(args: TareArgs) -> anyhow::Result<()> {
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
        let rod = crate::cli::read_rod(path)?;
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
