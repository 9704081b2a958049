//! `rodshape bench latency`: the daemon's real per-sample path, end to end, against a
//! sensor firmware on a pseudo-terminal, stage by stage; `rodshape bench wakeup`: the
//! machine's own wake-up floor beside it (`rodshape::daemon::wakeup`).

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, Subcommand, ValueEnum};
use hdrhistogram::Histogram;
use plotters::prelude::*;
use rodshape::Scheme;
use rodshape::daemon::source::{AtiSource, SerialSource, Source};
use rodshape::daemon::wakeup::{self, Probe, Wakeup};
use rodshape::daemon::{self, DEFAULT_MAX_DYNAMIC_ERROR, DaemonConfig, Percentiles, Sink, Summary};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::ati::AtiDevice;
use rodshape::scene::pty::PtySimulator;
use rodshape::scene::udp::UdpSimulator;
use rodshape::scene::{BurstEffect, Firmware, LinkEffect, Protocol, Scene};
use rodshape::sensor::ati::RdtMode;
use rodshape::sensor::bota;
use rodshape::sensor::netft::NetFtConfig;
use rodshape::sensor::serial::ReaderConfig;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    what: BenchWhat,
}

#[derive(Subcommand, Debug)]
enum BenchWhat {
    /// End-to-end latency of every sample: a simulated sensor's firmware on a pty (its own
    /// thread), the serial reader, the estimate and a JSON-lines sink, as `rodshape run`
    /// does it. Prints each stage's latency from the frame's arrival (the read that
    /// delivered its last byte): decoded, estimated, handed to the sinks, written as a
    /// JSON line; p50/p99/p99.9/max from hdrhistogram, in µs.
    #[command(after_long_help = super::CONVENTIONS)]
    Latency(LatencyArgs),
    /// The machine's own wake-up floor, cyclictest-like: a thread sleeping to absolute
    /// deadlines one period apart (how late it wakes), and a UDP ping-pong on loopback
    /// between two threads (a datagram's receive time minus its send time), each without and
    /// with real time (SCHED_FIFO 50 and pinning to the last CPU, as `rodshape run
    /// --realtime`; when not permitted it says so and measures the rest). Nothing of
    /// rodshape's runs meanwhile: the floor that `bench latency`'s stages stand on.
    /// p50/p99/p99.9/max from hdrhistogram, in µs.
    Wakeup(WakeupArgs),
}

#[derive(Args, Debug)]
struct WakeupArgs {
    /// Seconds each of the four rows measures (the run takes four times this).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    duration: f64,
    /// The period between deadlines (and between datagrams), µs [default: 142.857, an ATI
    /// Net F/T's 7 kHz].
    #[arg(long, allow_negative_numbers = true)]
    period_us: Option<f64>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = WakeupFormat::Table)]
    format: WakeupFormat,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum WakeupFormat {
    /// Aligned columns, with the machine.
    Table,
    /// One object: period_us, duration_s, machine and rows (probe, realtime, scheduling,
    /// fifo, cpu, p50_us, p99_us, p999_us, max_us, count, lost).
    Json,
}

#[derive(Args, Debug)]
struct LatencyArgs {
    /// Scene file [default: calib/scenes/bota-sine.toml's content: a Bota sensor at 800 Hz].
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Sample rate, Hz (Bota: the nearest sinc filter, 19.53125 us x sinc; Robotiq: exact)
    /// [default: the scene's].
    #[arg(long)]
    rate: Option<f64>,
    /// ATI scenes: stream buffered (several records a datagram, the scene's `rdt_buffer`)
    /// instead of one record a datagram.
    #[arg(long)]
    buffered: bool,
    /// Deliver frames in bursts of this many ms, as a USB serial adapter does (FTDI: 16).
    #[arg(long)]
    burst_ms: Option<f64>,
    /// Pace bytes at the baud rate, as a real serial line does (10 bits a byte); a rate the
    /// line cannot carry is refused. Without it the pty carries any rate (unphysical past
    /// the baud limit: say so when you quote it).
    #[arg(long)]
    link: bool,
    /// Baud rate the reader sets [default: 460800 for Bota, 19200 for Robotiq].
    #[arg(long)]
    baud: Option<u32>,
    /// Seconds to measure.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Scheme (with --segments) [default: rk4/16, what the planner picks for 1e-6 L here].
    #[arg(long, requires = "segments", value_parser = super::scheme_parser())]
    scheme: Option<Scheme>,
    /// Segments (with --scheme).
    #[arg(long, requires = "scheme")]
    segments: Option<usize>,
    /// Per-sample budget from arrival to the sinks, µs [default: half the sample period].
    #[arg(long)]
    budget_us: Option<f64>,
    /// Estimate the moving shape, as `run --dynamics` does (a rod file with `[dynamics]`,
    /// e.g. `--scene calib/scenes/moving-release.toml`). A rod with `[dynamics]` runs its
    /// modal filter on every sample either way, for `dynamic_error`, as the daemon does.
    #[arg(long)]
    dynamics: bool,
    /// Write latency.csv (each stage's histogram) and latency_cdf.svg (its CDF) into DIR.
    /// (Formerly --out, still accepted for one release.)
    #[arg(long, value_name = "DIR", alias = "out")]
    out_dir: Option<PathBuf>,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.what {
        BenchWhat::Latency(a) => latency(a),
        BenchWhat::Wakeup(a) => wakeup(a),
    }
}

fn scene(args: &LatencyArgs) -> anyhow::Result<(Scene, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let (mut scene, mut name) = match &args.scene {
        Some(p) => (
            Scene::from_file(p).with_context(|| format!("scene {}", p.display()))?,
            p.display().to_string(),
        ),
        None => (
            Scene::from_toml_str(include_str!("../../calib/scenes/bota-sine.toml"), &dir)
                .context("the built-in scene")?,
            "bota-sine".to_owned(),
        ),
    };
    if let Some(rate) = args.rate {
        if !(rate.is_finite() && rate > 0.0) {
            bail!("--rate {rate}: must be a positive number of Hz");
        }
        if scene.sensor.protocol == Protocol::Bota {
            let sinc = (1e6 / (rate * bota::SINC_PERIOD_STEP_US)).round();
            let sinc = sinc.clamp(f64::from(bota::SINC_RANGE.0), f64::from(bota::SINC_RANGE.1)) as u16;
            scene.sensor.sinc = sinc;
        } else {
            scene.sensor.rate_hz = rate;
        }
    }
    if let Some(ms) = args.burst_ms {
        scene.effects.burst = Some(BurstEffect { period_ms: ms });
        name.push_str(&format!(", {ms} ms bursts"));
    }
    if args.link {
        let protocol = rodshape::scene::serial_protocol(scene.sensor.protocol)
            .ok()
            .unwrap_or(Protocol::Bota);
        scene.effects.link = Some(LinkEffect {
            baud: Some(baud(args, protocol)),
        });
        name.push_str(", link paced");
    }
    if args.buffered {
        if scene.sensor.protocol != Protocol::Ati {
            bail!("--buffered is for ATI scenes (protocol = \"ati\")");
        }
        name.push_str(&format!(", buffered ({} records a datagram)", scene.sensor.rdt_buffer));
    }
    scene.validate().context("--rate, --burst-ms or --link")?;
    Ok((scene, name))
}

fn baud(args: &LatencyArgs, protocol: Protocol) -> u32 {
    args.baud.unwrap_or(match protocol {
        Protocol::Bota => 460_800,
        Protocol::Robotiq | Protocol::Ati => protocol.default_baud().unwrap_or(0),
    })
}

/// The machine, for the record: CPU model, CPUs, kernel, date.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_owned())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_owned());
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease").unwrap_or_default();
    let date = std::process::Command::new("date")
        .args(["-u", "+%Y-%m-%d %H:%M UTC"])
        .output()
        .ok()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
        .unwrap_or_default();
    format!("{cpu}, {cpus} CPUs, Linux {}, {date}", kernel.trim())
}

fn latency(args: LatencyArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 3600.0) {
        bail!("--seconds {}: must be in (0, 3600]", args.seconds);
    }
    let (scene, name) = scene(&args)?;
    let rod = scene.rod.clone();
    if args.dynamics && rod.dynamics().is_none() {
        bail!(
            "--dynamics: the scene's rod has no [dynamics] table (try --scene calib/scenes/moving-release.toml; \
             docs/MODEL.md, \"Moving rods\")"
        );
    }
    let SimulatedLink {
        sim,
        source,
        period,
        link,
    } = match rodshape::scene::serial_protocol(scene.sensor.protocol) {
        Ok(protocol) => start_pty(&args, &scene, protocol)?,
        Err(_) => start_udp(&args, &scene)?,
    };
    let budget_ns = match args.budget_us {
        Some(b) if b.is_finite() && b > 0.0 => b * 1e3,
        Some(b) => bail!("--budget-us {b}: must be a positive number of microseconds"),
        None => period * 0.5e9,
    };
    let (scheme, segments) = (args.scheme.unwrap_or(Scheme::Rk4), args.segments.unwrap_or(16));
    // What `run` does on this rod: a rod with [dynamics] bounds every estimate's
    // quasi-static error (its modal filter on every sample), at run's default of 1% L.
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(args.seconds)),
        stats_every: None,
        dynamics: args.dynamics,
        dynamic_error: rod.dynamics().is_some().then_some(DEFAULT_MAX_DYNAMIC_ERROR),
        ..DaemonConfig::pinned(scheme, segments, budget_ns)
    };
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        JsonLines::new(std::io::sink(), Clock::new()).named("json-lines"),
    )];
    let rate = 1.0 / period;
    let estimate = match (args.dynamics, rod.dynamics().is_some()) {
        (true, _) => ", the moving estimate (--dynamics)",
        (false, true) => ", quasi-static with dynamic_error",
        (false, false) => "",
    };
    let header = format!(
        "rodshape bench latency: {name}: {rate:.0} Hz, {link}; {scheme}/{segments}{estimate}, budget {:.0} us; {} s",
        budget_ns * 1e-3,
        args.seconds
    );
    eprintln!("{header}");
    let summary = daemon::Daemon::new(config)
        .with_sinks(sinks)
        .run(&rod, source, Arc::new(AtomicBool::new(false)))?;
    let generated = match sim {
        Simulator::Pty(sim) => sim.stop()?.firmware.total().frames_generated,
        Simulator::Udp(sim) => sim.stop()?.records_delivered(),
    };
    print_latency(&args, &header, generated, &summary)
}

/// A running simulated sensor and the daemon's source reading it.
struct SimulatedLink {
    /// The simulator, kept to stop it and count what it sent.
    sim: Simulator,
    /// The daemon's source, connected to the simulator.
    source: Box<dyn Source>,
    /// The sensor's sample period, s.
    period: f64,
    /// The link, described for the header line.
    link: String,
}

/// Starts the scene's firmware on a pty and opens the serial source on it.
fn start_pty(args: &LatencyArgs, scene: &Scene, protocol: Protocol) -> anyhow::Result<SimulatedLink> {
    let sinc = scene.sensor.sinc;
    let firmware = Firmware::new(scene.clone())?;
    let period = firmware.sample_period();
    let sim = PtySimulator::start(firmware)?;
    let mut reader = ReaderConfig::new(sim.slave_path(), protocol);
    reader.baud = baud(args, protocol);
    reader.sinc = sinc;
    reader.mounting = scene.mounting;
    let source = SerialSource::open(reader).context("the simulated sensor on its pty")?;
    let link = format!(
        "{}{} on a pty at {} baud",
        protocol.name(),
        if protocol == Protocol::Bota {
            format!(" (sinc {sinc})")
        } else {
            String::new()
        },
        baud(args, protocol)
    );
    Ok(SimulatedLink {
        sim: Simulator::Pty(sim),
        source: Box::new(source),
        period,
        link,
    })
}

/// Starts a simulated Net F/T on loopback UDP (and its HTTP page) and opens the ATI source on it.
fn start_udp(args: &LatencyArgs, scene: &Scene) -> anyhow::Result<SimulatedLink> {
    let period = 1.0 / scene.sensor.rate_hz;
    let loopback = |port| std::net::SocketAddr::from(([127, 0, 0, 1], port));
    let sim = UdpSimulator::start(AtiDevice::new(scene.clone())?, loopback(0), Some(loopback(0)))?;
    let mut config = NetFtConfig::new(sim.udp_addr());
    config.http_port = sim.http_addr().map_or(80, |a| a.port());
    config.mounting = scene.mounting;
    if args.buffered {
        config.mode = RdtMode::Buffered;
    }
    let source = AtiSource::open(config).context("the simulated Net F/T on loopback")?;
    let link = format!("ati over loopback UDP ({})", sim.udp_addr());
    Ok(SimulatedLink {
        sim: Simulator::Udp(sim),
        source: Box::new(source),
        period,
        link,
    })
}

/// Prints the run's report on stdout: the header, the machine, the frame counts and the
/// latency table; with `--out-dir`, writes the CSV and the CDF plot there too.
fn print_latency(args: &LatencyArgs, header: &str, generated: u64, summary: &Summary) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{header}")?;
    writeln!(out, "machine: {}", machine())?;
    writeln!(
        out,
        "frames: {generated} sent by the sensor, {} decoded, {} estimated, {} shed, {} rejected; {} deadline misses; {} bursts read",
        summary.decoded,
        summary.estimated,
        summary.shed,
        summary.rejected_wrench + summary.non_finite_shape,
        summary.misses,
        summary.source.bursts
    )?;
    let sink = summary.sink("json-lines");
    writeln!(
        out,
        "json lines: {} written, {} dropped",
        sink.map_or(0, |s| s.estimates),
        sink.map_or(0, |s| s.dropped)
    )?;
    writeln!(out, "{}", table_head("stage (from arrival)"))?;
    let rows = [
        ("compute (estimate alone)", summary.compute),
        ("decoded", summary.stages.decoded),
        ("estimated", summary.stages.estimated),
        ("handed to the sinks", summary.stages.handed),
        ("written as a JSON line", sink.map(|s| s.published).unwrap_or_default()),
    ];
    for (stage, p) in rows {
        writeln!(out, "{}", row(stage, &p))?;
    }
    if let Some(dir) = &args.out_dir {
        write_out(dir, summary, header)?;
        writeln!(
            out,
            "wrote {} and {}",
            dir.join("latency.csv").display(),
            dir.join("latency_cdf.svg").display()
        )?;
    }
    Ok(())
}

/// The simulated sensor beside the daemon: a firmware on a pty, or a Net F/T on loopback UDP.
enum Simulator {
    Pty(PtySimulator),
    Udp(UdpSimulator),
}

/// The head of a latency table ([`row`]'s columns), `first` over the first.
fn table_head(first: &str) -> String {
    format!(
        "{first:<28} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "p50 us", "p99 us", "p99.9 us", "max us", "n"
    )
}

fn row(stage: &str, p: &Percentiles) -> String {
    format!(
        "{stage:<28} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9}",
        p.p50 * 1e-3,
        p.p99 * 1e-3,
        p.p999 * 1e-3,
        p.max * 1e-3,
        p.count
    )
}

fn write_out(dir: &Path, summary: &Summary, title: &str) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut csv = String::from("stage,latency_ns,quantile,count\n");
    for (stage, h) in &summary.histograms {
        for v in h.iter_recorded() {
            csv.push_str(&format!(
                "{stage},{},{:.6},{}\n",
                v.value_iterated_to(),
                v.quantile_iterated_to(),
                v.count_at_value()
            ));
        }
    }
    let path = dir.join("latency.csv");
    rodshape::files::write_atomic(&path, csv.as_bytes()).with_context(|| format!("cannot write {}", path.display()))?;
    plot_cdf(&dir.join("latency_cdf.svg"), &summary.histograms, title)
}

fn plot_cdf(path: &Path, histograms: &[(String, Histogram<u64>)], title: &str) -> anyhow::Result<()> {
    let shown: Vec<&(String, Histogram<u64>)> = histograms
        .iter()
        .filter(|(n, h)| n != "compute" && !h.is_empty())
        .collect();
    let lo = shown.iter().map(|(_, h)| h.min()).min().unwrap_or(1).max(1) as f64;
    let hi = shown.iter().map(|(_, h)| h.max()).max().unwrap_or(10).max(10) as f64;
    let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 14))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d((lo / 1.5 * 1e-3..hi * 1.5 * 1e-3).log_scale(), 0.0..1.0)?;
    chart
        .configure_mesh()
        .x_desc("latency from the frame's arrival (us)")
        .y_desc("fraction of samples at or below")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;
    let palette = [RED, BLUE, GREEN, MAGENTA, CYAN, BLACK];
    for (i, (name, h)) in shown.iter().enumerate() {
        let color = palette[i % palette.len()];
        let points: Vec<(f64, f64)> = h
            .iter_recorded()
            .map(|v| (v.value_iterated_to() as f64 * 1e-3, v.quantile_iterated_to()))
            .collect();
        chart
            .draw_series(LineSeries::new(points, color.stroke_width(2)))?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .position(SeriesLabelPosition::LowerRight)
        .draw()?;
    root.present()?;
    Ok(())
}

/// `rodshape bench wakeup`: each probe without and with real time, one after the other.
fn wakeup(args: WakeupArgs) -> anyhow::Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 3600.0) {
        bail!("--duration {}: must be a number of seconds in (0, 3600]", args.duration);
    }
    let period_us = args.period_us.unwrap_or(1e6 / 7000.0);
    if !(period_us.is_finite() && (1.0..=1e6).contains(&period_us)) {
        bail!("--period-us {period_us}: must be a number of microseconds in [1, 1000000]");
    }
    let (period, duration) = (
        Duration::from_secs_f64(period_us * 1e-6),
        Duration::from_secs_f64(args.duration),
    );
    let header = format!(
        "rodshape bench wakeup: period {period_us:.3} us ({:.0} Hz); {} s a row",
        1e6 / period_us,
        args.duration
    );
    eprintln!("{header}");
    let mut rows = Vec::new();
    for probe in Probe::ALL {
        for realtime in [false, true] {
            rows.push(
                wakeup::measure(probe, period, duration, realtime)
                    .with_context(|| format!("the {} probe", probe.name()))?,
            );
        }
    }
    let machine = machine();
    let mut out = std::io::stdout().lock();
    match args.format {
        WakeupFormat::Json => {
            let rows: Vec<_> = rows
                .iter()
                .map(|w| {
                    let p = &w.latency;
                    serde_json::json!({
                        "probe": w.probe.name(),
                        "realtime": w.realtime.is_some(),
                        "scheduling": scheduling(w),
                        "fifo": w.realtime.as_ref().is_some_and(|r| r.fifo.is_ok()),
                        "cpu": w.realtime.as_ref().and_then(|r| r.cpu),
                        "p50_us": p.p50 / 1e3,
                        "p99_us": p.p99 / 1e3,
                        "p999_us": p.p999 / 1e3,
                        "max_us": p.max / 1e3,
                        "count": p.count,
                        "lost": w.lost,
                    })
                })
                .collect();
            let doc = serde_json::json!({
                "period_us": period_us,
                "duration_s": args.duration,
                "machine": machine,
                "rows": rows,
            });
            writeln!(out, "{doc}")?;
        }
        WakeupFormat::Table => {
            writeln!(out, "{header}")?;
            writeln!(out, "machine: {machine}")?;
            writeln!(out, "{}", table_head("probe, scheduling"))?;
            for w in &rows {
                writeln!(
                    out,
                    "{}",
                    row(&format!("{}, {}", w.probe.name(), scheduling(w)), &w.latency)
                )?;
            }
            writeln!(
                out,
                "sleep: how late past the deadline; udp: receive minus send, one way (the receiver real-time, the sender not)"
            )?;
            for w in &rows {
                if let Some(rt) = w.realtime.as_ref().filter(|r| r.fifo.is_err() || r.cpu.is_none()) {
                    writeln!(out, "note: {}: {rt}", w.probe.name())?;
                }
                if w.lost > 0 {
                    writeln!(out, "note: {}: {} datagrams lost", w.probe.name(), w.lost)?;
                }
            }
        }
    }
    Ok(())
}

/// The scheduling a probe's measured thread ran with, short: `normal`, `fifo 50 cpu 1`, ...
fn scheduling(w: &Wakeup) -> String {
    let Some(rt) = &w.realtime else {
        return "normal".to_owned();
    };
    let fifo = match rt.fifo {
        Ok(()) => format!("fifo {}", rodshape::daemon::realtime::FIFO_PRIORITY),
        Err(_) => "no fifo".to_owned(),
    };
    match rt.cpu {
        Some(cpu) => format!("{fifo} cpu {cpu}"),
        None => format!("{fifo} unpinned"),
    }
}
