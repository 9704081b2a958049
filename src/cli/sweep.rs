//! `rodshape sweep`: what accuracy costs in time, for one rod on this machine.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use rodshape::plan::{
    Measurement, TimingOptions, design_wrenches, pareto_front, pareto_front_by, sweep, time_covariance,
};
use rodshape::uncertainty::{CovarianceEstimator, Method, Sources};
use rodshape::{BaseWrench, Rod, Scheme};
use serde_json::json;

/// The rod used when `--rod` is not given (calib/example-rod.toml, embedded).
pub const EXAMPLE_ROD: &str = include_str!("../../calib/example-rod.toml");

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// Rod file [default: the embedded calib/example-rod.toml].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Base wrench fx,fy,fz,mx,my,mz (N, N·m); repeat for several. Errors are the
    /// worst over them [default: two 3-D loads bending the tip by about half the length].
    #[arg(long, allow_hyphen_values = true)]
    wrench: Vec<BaseWrench>,
    /// Schemes, comma-separated [default: all].
    #[arg(long, value_delimiter = ',', value_parser = super::scheme_parser())]
    schemes: Vec<Scheme>,
    /// Segment counts, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "2,4,8,16,32,64,128,256,1024")]
    segments: Vec<usize>,
    /// Also write accuracy_vs_time.svg and accuracy_vs_time.csv into this directory.
    /// (Formerly --out, still accepted for one release.)
    #[arg(long, value_name = "DIR", alias = "out")]
    out_dir: Option<PathBuf>,
    /// Output format on stdout.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    format: Format,
    /// Time each configuration for 20 ms instead of 250 ms (noisier tails).
    #[arg(long)]
    quick: bool,
    /// Also time the shape with its covariance per sample, by both methods (linear:
    /// the tangent pass; sigma-point: 2 n + 1 passes), from `--wrench-sigma` and the rod
    /// file's `stiffness.covariance`: columns `linear_median`, `linear_p99`,
    /// `sigma_median`, `sigma_p99` (ns).
    #[arg(long)]
    uncertainty: bool,
    /// Standard deviations of the wrench noise for `--uncertainty`, sfx,sfy,sfz,smx,smy,smz
    /// (N, N·m, base frame).
    #[arg(long, value_parser = super::shape::parse_sigma, default_value = "0.01,0.01,0.01,0.001,0.001,0.001")]
    wrench_sigma: [f64; 6],
    /// Also time the shape with its own error estimate per sample (`run --error-estimate`:
    /// the same scheme on a second grid): columns `error_median`, `error_p99` (ns).
    #[arg(long)]
    error_estimate: bool,
    /// Also time the moving estimate per sample (`run --dynamics`: the shape, the modal
    /// filter at a 1 kHz sensor's rate and the correction; the rod file needs [dynamics]):
    /// columns `moving_median`, `moving_p99` (ns).
    #[arg(long)]
    dynamics: bool,
}

/// The time per sample with the covariance, by both methods, ns (median, p99).
#[derive(Clone, Copy, Debug)]
struct CovarianceTimes {
    linear: (f64, f64),
    sigma_point: (f64, f64),
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum Format {
    /// Aligned columns.
    Table,
    /// scheme,segments,tip_error,max_error,ns_median,ns_p99
    Csv,
    /// An array of objects with the CSV's keys.
    Json,
}

pub fn run(args: SweepArgs) -> anyhow::Result<()> {
    let rod = match &args.rod {
        Some(path) => super::read_rod(path)?,
        None => Rod::from_toml_str(EXAMPLE_ROD).context("the embedded example rod")?,
    };
    let wrenches = if args.wrench.is_empty() {
        design_wrenches(&rod)
    } else {
        args.wrench.clone()
    };
    let schemes = if args.schemes.is_empty() {
        Scheme::ALL.to_vec()
    } else {
        args.schemes.clone()
    };
    if let Some(n) = args.segments.iter().find(|n| **n == 0) {
        anyhow::bail!("--segments contains {n}: every segment count must be 1 or more");
    }
    let timing = if args.quick {
        TimingOptions {
            warmup: std::time::Duration::from_millis(5),
            duration: std::time::Duration::from_millis(20),
            ..TimingOptions::THOROUGH
        }
    } else {
        TimingOptions::THOROUGH
    };
    let bar = ProgressBar::new((schemes.len() * args.segments.len()) as u64);
    bar.set_style(
        ProgressStyle::with_template("{spinner} sweep [{bar:30}] {pos}/{len} {msg} ({elapsed})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let rows = sweep(&rod, &wrenches, &schemes, &args.segments, &timing, |m| {
        bar.set_message(m.label());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let covariance = if args.uncertainty {
        let sources = Sources::gather(Some(args.wrench_sigma), None, &rod);
        let bar = ProgressBar::new(rows.len() as u64);
        let mut times = Vec::with_capacity(rows.len());
        for m in &rows {
            bar.set_message(format!("{} with covariance", m.label()));
            let time = |method| -> anyhow::Result<(f64, f64)> {
                let mut est = CovarianceEstimator::new(&rod, m.scheme, m.segments, &sources, method)?;
                Ok(time_covariance(&mut est, &wrenches, &timing)?)
            };
            times.push(CovarianceTimes {
                linear: time(Method::Linear)?,
                sigma_point: time(Method::SigmaPoint)?,
            });
            bar.inc(1);
        }
        bar.finish_and_clear();
        Some(times)
    } else {
        None
    };
    let extra = extra_columns(&args, &rod, &rows, &wrenches, &timing)?;
    let cov = covariance.as_deref();
    let text = match args.format {
        Format::Table => table(&rows, cov, &extra),
        Format::Csv => csv(&rows, cov, &extra),
        Format::Json => {
            let docs: Vec<_> = rows
                .iter()
                .enumerate()
                .map(|(i, m)| row_json(m, cov.map(|c| &c[i]), &extra, i))
                .collect();
            serde_json::to_string_pretty(&docs)? + "\n"
        }
    };
    print!("{text}");
    if let Some(dir) = &args.out_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let csv_path = dir.join("accuracy_vs_time.csv");
        rodshape::files::write_atomic(&csv_path, csv(&rows, cov, &extra).as_bytes())
            .with_context(|| format!("cannot write {}", csv_path.display()))?;
        let svg_path = dir.join("accuracy_vs_time.svg");
        plot(&rows, &svg_path, &rod).with_context(|| format!("cannot write {}", svg_path.display()))?;
        eprintln!("rodshape: wrote {} and {}", svg_path.display(), csv_path.display());
    }
    Ok(())
}

/// The columns of `--error-estimate` and `--dynamics`: each a name (`error`, `moving`) and
/// per row the median and p99 time per sample, ns.
type Extra = Vec<(&'static str, Vec<(f64, f64)>)>;

/// Times every row with its own error estimate and as a moving estimate, when asked.
fn extra_columns(
    args: &SweepArgs,
    rod: &Rod,
    rows: &[Measurement],
    wrenches: &[rodshape::BaseWrench],
    timing: &TimingOptions,
) -> anyhow::Result<Extra> {
    let mut extra = Extra::new();
    if args.error_estimate {
        let time = |m: &Measurement| -> anyhow::Result<(f64, f64)> {
            let mut est = rodshape::Estimator::new(rod, m.scheme, m.segments)?;
            let mut errors = rodshape::estimator::ErrorEstimator::new(rod, m.scheme, m.segments)?;
            Ok(rodshape::plan::time_error_estimate(
                &mut est,
                &mut errors,
                wrenches,
                timing,
            )?)
        };
        extra.push(("error", rows.iter().map(time).collect::<anyhow::Result<_>>()?));
    }
    if args.dynamics {
        if rod.dynamics().is_none() {
            anyhow::bail!("--dynamics: the rod file has no [dynamics] table (try --rod calib/moving-rod.toml)");
        }
        let time = |m: &Measurement| -> anyhow::Result<(f64, f64)> {
            let mut est = rodshape::Estimator::new(rod, m.scheme, m.segments)?;
            let mut observer = rodshape::dynamics::ModalObserver::new(rod, m.segments, 1e-3)?;
            let g = rod.default_gravity();
            Ok(rodshape::plan::time_moving(
                &mut est,
                &mut observer,
                g,
                wrenches,
                timing,
            )?)
        };
        extra.push(("moving", rows.iter().map(time).collect::<anyhow::Result<_>>()?));
    }
    Ok(extra)
}

fn row_json(m: &Measurement, cov: Option<&CovarianceTimes>, extra: &Extra, i: usize) -> serde_json::Value {
    let mut v = json!({
        "scheme": m.scheme.name(), "segments": m.segments, "tip_error": m.tip_error,
        "max_error": m.max_error, "ns_median": m.ns_median, "ns_p99": m.ns_p99,
    });
    if let Some(c) = cov {
        v["linear_median"] = json!(c.linear.0);
        v["linear_p99"] = json!(c.linear.1);
        v["sigma_median"] = json!(c.sigma_point.0);
        v["sigma_p99"] = json!(c.sigma_point.1);
    }
    for (name, times) in extra {
        v[format!("{name}_median")] = json!(times[i].0);
        v[format!("{name}_p99")] = json!(times[i].1);
    }
    v
}

fn csv(rows: &[Measurement], cov: Option<&[CovarianceTimes]>, extra: &Extra) -> String {
    let mut s = String::from("scheme,segments,tip_error,max_error,ns_median,ns_p99");
    if cov.is_some() {
        s.push_str(",linear_median,linear_p99,sigma_median,sigma_p99");
    }
    for (name, _) in extra {
        let _ = write!(s, ",{name}_median,{name}_p99");
    }
    s.push('\n');
    for (i, m) in rows.iter().enumerate() {
        let _ = write!(
            s,
            "{},{},{:e},{:e},{:.1},{:.1}",
            m.scheme, m.segments, m.tip_error, m.max_error, m.ns_median, m.ns_p99
        );
        if let Some(c) = cov {
            let c = &c[i];
            let _ = write!(
                s,
                ",{:.1},{:.1},{:.1},{:.1}",
                c.linear.0, c.linear.1, c.sigma_point.0, c.sigma_point.1
            );
        }
        for (_, times) in extra {
            let _ = write!(s, ",{:.1},{:.1}", times[i].0, times[i].1);
        }
        s.push('\n');
    }
    s
}

fn table(rows: &[Measurement], cov: Option<&[CovarianceTimes]>, extra: &Extra) -> String {
    let front = pareto_front(rows);
    let mut s = format!(
        "{:<12} {:>8} {:>11} {:>11} {:>12} {:>12}",
        "scheme", "segments", "tip_error", "max_error", "ns_median", "ns_p99"
    );
    if cov.is_some() {
        let _ = write!(
            s,
            " {:>13} {:>11} {:>12} {:>10}",
            "linear_median", "linear_p99", "sigma_median", "sigma_p99"
        );
    }
    for (name, _) in extra {
        let _ = write!(s, " {:>13} {:>11}", format!("{name}_median"), format!("{name}_p99"));
    }
    s.push_str("  pareto (p99)\n");
    for (i, m) in rows.iter().enumerate() {
        let on_front = front.iter().any(|f| f.scheme == m.scheme && f.segments == m.segments);
        let _ = write!(
            s,
            "{:<12} {:>8} {:>11.2e} {:>11.2e} {:>12.0} {:>12.0}",
            m.scheme.name(),
            m.segments,
            m.tip_error,
            m.max_error,
            m.ns_median,
            m.ns_p99,
        );
        if let Some(c) = cov {
            let c = &c[i];
            let _ = write!(
                s,
                " {:>13.0} {:>11.0} {:>12.0} {:>10.0}",
                c.linear.0, c.linear.1, c.sigma_point.0, c.sigma_point.1
            );
        }
        for (_, times) in extra {
            let _ = write!(s, " {:>13.0} {:>11.0}", times[i].0, times[i].1);
        }
        let _ = writeln!(s, "  {}", if on_front { "*" } else { "" });
    }
    s
}

/// Tip error (log) against median time per sample (log), a line per scheme,
/// the Pareto front (by median time, as plotted) circled.
fn plot(rows: &[Measurement], path: &Path, rod: &Rod) -> anyhow::Result<()> {
    let positive = |v: f64| v.max(1e-17);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for m in rows {
        x0 = x0.min(m.ns_median);
        x1 = x1.max(m.ns_median);
        y0 = y0.min(positive(m.tip_error));
        y1 = y1.max(positive(m.tip_error));
    }
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let caption = format!("rodshape: tip error vs time per sample (L = {} m)", rod.length);
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d((x0 / 1.5..x1 * 1.5).log_scale(), (y0 / 3.0..y1 * 3.0).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("median time per sample (ns)")
        .y_desc("tip error / L")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()?;
    let palette = [
        RED,
        BLUE,
        GREEN,
        MAGENTA,
        CYAN,
        BLACK,
        RGBColor(255, 140, 0),
        RGBColor(128, 0, 128),
        RGBColor(139, 69, 19),
        RGBColor(128, 128, 128),
    ];
    let mut schemes: Vec<Scheme> = rows.iter().map(|m| m.scheme).collect();
    schemes.dedup();
    for (i, scheme) in schemes.iter().enumerate() {
        let color = palette[i % palette.len()];
        let points: Vec<(f64, f64)> = rows
            .iter()
            .filter(|m| m.scheme == *scheme)
            .map(|m| (m.ns_median, positive(m.tip_error)))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))?
            .label(scheme.name())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))?;
    }
    let front = pareto_front_by(rows, |m| m.ns_median);
    chart
        .draw_series(
            front
                .iter()
                .map(|m| Circle::new((m.ns_median, positive(m.tip_error)), 8, BLACK.stroke_width(1))),
        )?
        .label("Pareto front")
        .legend(|(x, y)| Circle::new((x + 10, y), 6, BLACK.stroke_width(1)));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .position(SeriesLabelPosition::UpperRight)
        .draw()?;
    root.present()?;
    Ok(())
}
