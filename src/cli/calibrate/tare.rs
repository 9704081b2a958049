//! `rodshape calibrate tare`: the sensor bias (and its spread) from an unloaded segment of a recording.

use super::*;
use rodshape::uncertainty::noise::{NoiseEstimate, estimate_noise};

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
    /// Also fold the bias into this sensor calibration file's `[tare]` and write the noise
    /// covariance as its `[noise] covariance` (sensor axes), edited in place (comments and
    /// layout kept, the old file kept as a new FILE.bak, FILE.bak.1, ..., the new one
    /// written atomically, every change printed): the recording's wrenches must have been
    /// mounted with this file. The file's `[tare_source]` records the recording and the
    /// tare it was mounted with, so a second run on it gives the same file.
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Write even when the recording does not look like an unloaded rod (its wrench varies
    /// far beyond the sensor's noise, or its mean is far from the model's weight wrench).
    #[arg(long)]
    force: bool,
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
    let inputs = [
        ("--recording", Some(args.recording.as_path())),
        ("--rod", args.rod.as_deref()),
    ];
    if let Some(calib) = &args.calib {
        crate::cli::refuse_input_as_output("--calib", calib, &inputs)?;
    }
    if let Some(out) = &args.out {
        crate::cli::refuse_input_as_output(
            "--out",
            out,
            &[inputs[0], inputs[1], ("--calib", args.calib.as_deref())],
        )?;
    }
    let rec = read_recording(&args.recording)?;
    let (start, end) = match &args.samples {
        Some(r) => parse_range(r, rec.samples.len())?,
        None => (0, rec.samples.len()),
    };
    let n = end - start;
    let segment = &rec.samples[start..end];
    // The mean, a linear drift, and the noise about it (rodshape::uncertainty::noise).
    let times: Vec<Option<f64>> = segment.iter().map(|s| s.t).collect();
    let wrenches: Vec<[f64; 6]> = segment.iter().map(|s| s.wrench).collect();
    let noise = estimate_noise(&times, &wrenches);
    let mean = noise.mean;
    let std = noise.sigma();
    eprintln!(
        "rodshape: tare from samples {start}..{end} ({n}) of {}",
        args.recording.display()
    );
    // The unloaded rod's own weight is a real load, not a sensor bias.
    let mut mean = mean;
    let weight_note = subtract_weight(&args, &mut mean)?;
    say_bias(&mean, &std, n, &noise, times.iter().all(Option::is_some));
    refuse_loaded(&args, unloaded_doubts(&args, &noise, &std, &mean)?)?;
    let file = TareFile {
        tare: Tare {
            bias: mean,
            std: Some(std),
            samples: Some(n),
        },
        noise: (n >= 3).then_some(TareNoise {
            covariance: noise.covariance,
        }),
    };
    let text = format!(
        "# rodshape calibrate tare: sensor bias (mean wrench over a no-load segment), N and N·m,\n# in the recording's wrench frame; subtract it from every reading.\n# From {} samples {start}..{end}.\n{weight_note}{}",
        args.recording.display(),
        toml::to_string(&file).expect("a tare serialises")
    );
    write_out(args.out.as_deref(), &text, "tare file")?;
    if let Some(path) = &args.calib {
        fold_into_calibration(path, &rec, &mean, (n >= 3).then_some(&noise.covariance))?;
    }
    Ok(())
}

/// With `--rod` for a rod with mass, subtracts its weight wrench at the tare's gravity
/// from `mean` (said on stderr); returns the tare file's line saying so (empty without).
fn subtract_weight(args: &TareArgs, mean: &mut [f64; 6]) -> anyhow::Result<String> {
    let mut weight_note = String::new();
    let Some(path) = &args.rod else {
        return Ok(weight_note);
    };
    let rod = crate::cli::read_rod(path)?;
    let gravity = match &args.gravity {
        Some(text) => parse_gravity(text)?,
        None => rod.default_gravity(),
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
    Ok(weight_note)
}

/// Says on stderr each component's bias and spread, the drift removed (per second when
/// every sample is `timed`, else per sample) and when there are too few samples for noise.
fn say_bias(mean: &[f64; 6], std: &[f64; 6], n: usize, noise: &NoiseEstimate, timed: bool) {
    let names = rodshape::wrench::COMPONENT_NAMES;
    for k in 0..6 {
        eprintln!(
            "  {:>2}  bias {:>+12.6e}  std {:>10.3e}  (std of the mean {:.1e})",
            names[k],
            mean[k],
            std[k],
            std[k] / (n as f64).sqrt()
        );
    }
    let per = if timed { "s" } else { "sample" };
    eprintln!(
        "  drift removed (per {per}): {:?}",
        noise.drift.map(|v| (v * 1e12).round() / 1e12)
    );
    if n < 3 {
        eprintln!("rodshape: warning: fewer than three samples give no noise about a drift");
    }
}

/// Why the recording may not be of the unloaded rod: its wrench must vary like noise, and,
/// with a rod file, its variation and its mean (less the weight) must not be loads that
/// bend the rod.
fn unloaded_doubts(
    args: &TareArgs,
    noise: &NoiseEstimate,
    std: &[f64; 6],
    mean: &[f64; 6],
) -> anyhow::Result<Vec<String>> {
    let names = rodshape::wrench::COMPONENT_NAMES;
    let mut doubts = Vec::new();
    let ratio = noise.spread_ratio();
    for k in 0..6 {
        if ratio[k] > MAX_SPREAD_RATIO {
            doubts.push(format!(
                "{} varies {:.1} times more about its drift than sample-to-sample noise does (std {:.3e} against {:.3e}): the load changed during the recording",
                names[k], ratio[k], std[k], noise.difference_sigma[k]
            ));
        }
    }
    if let Some(path) = &args.rod {
        let rod = crate::cli::read_rod(path)?;
        doubts.extend(load_doubts(&rod, mean, &noise.covariance)?);
    }
    Ok(doubts)
}

/// Says the `doubts` on stderr, and refuses to write the tare for them unless `--force`.
fn refuse_loaded(args: &TareArgs, doubts: Vec<String>) -> anyhow::Result<()> {
    if doubts.is_empty() {
        return Ok(());
    }
    eprintln!("rodshape: warning: this does not look like a recording of the unloaded rod:");
    for d in &doubts {
        eprintln!("  - {d}");
    }
    if !args.force {
        bail!(
            "refusing to write a tare from a loaded recording (nothing written); record the rod unloaded and still, \
             choose a quiet segment with --samples START..END, or give --force to write it anyway"
        );
    }
    eprintln!("rodshape: --force: writing it anyway");
    Ok(())
}

/// A component whose spread about its drift is more than this many times its
/// sample-to-sample noise is not noise (white noise gives 1).
const MAX_SPREAD_RATIO: f64 = 4.0;

/// Largest tip deflection, as a fraction of L, that the remaining bias (the mean less the
/// weight wrench) may cause if it were a load: above it the mean is "far from the model's
/// weight wrench".
const MAX_BIAS_DEFLECTION: f64 = 0.1;

/// Largest tip standard deviation, as a fraction of L, that the recording's spread may
/// cause through the rod: the daemon's default `--max-tip-sigma`, above which a shape is
/// not observable; a sensor's noise on an unloaded rod is far below it.
const MAX_SPREAD_DEFLECTION: f64 = 0.05;

/// What the rod model says against an unloaded recording: the bias (mean less weight,
/// `bias`) would bend the rod like a load, or the spread (`covariance`) would move the tip.
fn load_doubts(rod: &Rod, bias: &[f64; 6], covariance: &[[f64; 6]; 6]) -> anyhow::Result<Vec<String>> {
    use rodshape::uncertainty::{SigmaPointEstimator, Sources};
    let mut doubts = Vec::new();
    let mut est = Estimator::new(rod, Scheme::Rk4, 32)?;
    let mut shape = est.new_shape();
    let mut straight = est.new_shape();
    est.estimate(&rodshape::BaseWrench::ZERO, &mut straight)?;
    if est
        .estimate(&rodshape::BaseWrench::from_array(*bias), &mut shape)
        .is_ok()
    {
        let moved = (shape.tip() - straight.tip()).length() / rod.length;
        if moved > MAX_BIAS_DEFLECTION {
            doubts.push(format!(
                "its mean is far from the model's weight wrench: the difference {:?} (N, N·m) would move the tip by {moved:.2} L as a load",
                bias.map(|v| (v * 1e6).round() / 1e6)
            ));
        }
    }
    let sources = Sources {
        wrench: Some(*covariance),
        stiffness: None,
        actuation: None,
    };
    if let Ok(mut est) = SigmaPointEstimator::new(rod, Scheme::Rk4, 32, &sources, Default::default()) {
        let mut cov = est.new_covariance();
        if est
            .estimate(&rodshape::BaseWrench::from_array(*bias), &mut shape, &mut cov)
            .is_ok()
        {
            let sigma = cov.tip_sigma() / rod.length;
            if sigma > MAX_SPREAD_DEFLECTION {
                doubts.push(format!(
                    "its wrench varies far beyond a sensor's noise: that spread alone moves the tip by {sigma:.3} L (one standard deviation)"
                ));
            }
        }
    }
    Ok(doubts)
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

/// A fingerprint of a recording: FNV-1a (64 bits) over every sample's time and wrench,
/// bit for bit. It tells "the recording this tare was computed from" again; it is no
/// protection against a forged file.
fn fingerprint(rec: &Recording) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for s in &rec.samples {
        let t = s.t.map_or(u64::MAX, f64::to_bits);
        for v in std::iter::once(t).chain(s.wrench.iter().map(|w| w.to_bits())) {
            for b in v.to_le_bytes() {
                h ^= u64::from(b);
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        }
    }
    format!("fnv1a64:{h:016x}")
}

/// The recorded wrenches were mounted with a tare t0: `w = M(r - t0)`. A remaining
/// base-frame bias `b` means the sensor's bias is `t0 + M^-1 b`, which is exactly the
/// reading the mounting maps to `b`: the tare comes from the raw readings `r`, not from
/// the file's tare. t0 is `path`'s `[tare]`, unless its `[tare_source]` names this very
/// recording: then it is the tare recorded there (the file was already tared from it,
/// and a second run gives the same file). The noise covariance of the mounted wrenches
/// `C_b` is that of the readings `M^-1 C_b M^-T`. The file is edited in place (comments
/// kept), the old one kept as a new backup.
fn fold_into_calibration(
    path: &Path,
    rec: &Recording,
    bias: &[f64; 6],
    covariance: Option<&[[f64; 6]; 6]>,
) -> anyhow::Result<()> {
    use rodshape::sensor::SensorWrench;
    use rodshape::sensor::mounting::{Calibration, Mounting, TareSource};
    let calibration = Calibration::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
    let recording = fingerprint(rec);
    let mut mounting = Mounting::from_calibration(&calibration)?;
    if let Some(source) = calibration.tare_source.as_ref().filter(|s| s.recording == recording) {
        eprintln!(
            "rodshape: {} was tared from this recording before ([tare_source] {recording}): \
             its wrenches were mounted with the tare recorded there, not the file's [tare]",
            path.display()
        );
        mounting = mounting.with_tare(SensorWrench {
            force: glam::DVec3::from_array(source.force),
            moment: glam::DVec3::from_array(source.moment),
        });
    }
    let mounted_with = mounting.tare();
    let sensor_bias = mounting.reading_for(&rodshape::BaseWrench::from_array(*bias));
    let sensor_noise = covariance.map(|c| mounting.sensor_covariance(c));
    let edits = crate::cli::calib_edit::Edits {
        tare_force: Some(sensor_bias.force.to_array()),
        tare_moment: Some(sensor_bias.moment.to_array()),
        noise_covariance: sensor_noise,
        tare_source: Some(TareSource {
            recording,
            force: mounted_with.force.to_array(),
            moment: mounted_with.moment.to_array(),
        }),
    };
    let edited = crate::cli::calib_edit::edit_file(path, &edits)?;
    let Some(backup) = edited.backup else {
        eprintln!(
            "rodshape: {} unchanged: it already holds this tare (nothing written)",
            path.display()
        );
        return Ok(());
    };
    let changes = edited.changes;
    eprintln!(
        "rodshape: {} edited in place (sensor axes; the old file kept as {}):",
        path.display(),
        backup.display()
    );
    for c in changes {
        let new = match (c.key.as_str(), &sensor_noise) {
            ("noise.covariance", Some(m)) => format!(
                "6 x 6, standard deviations {:?} (N, N·m)",
                std::array::from_fn::<f64, 6, _>(|i| m[i][i].max(0.0).sqrt()).map(|v| (v * 1e9).round() / 1e9)
            ),
            _ => c.new.replace('\n', " "),
        };
        let old = c.old.map(|o| {
            if o.len() > 120 {
                format!("{}...", &o[..o.char_indices().nth(100).map_or(o.len(), |(i, _)| i)])
            } else {
                o
            }
        });
        match old {
            Some(old) => eprintln!("  {}: {} -> {new}", c.key, old.replace('\n', " ")),
            None => eprintln!("  {}: (absent) -> {new}", c.key),
        }
    }
    Ok(())
}
