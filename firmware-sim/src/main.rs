//! firmware-sim: plays a force/torque sensor's firmware on a pseudo-terminal
//! (Bota, Robotiq) or on local UDP and HTTP (ATI Net F/T), so the rodshape reader
//! can be run and tested without hardware.
//!
//! ```text
//! firmware-sim --scene calib/scenes/bota-sine.toml --link /tmp/ttyFT
//! firmware-sim --scene calib/scenes/ati-7khz.toml --listen 127.0.0.1:49152 --http 127.0.0.1:8080
//! ```
//!
//! The first line on stdout is the pty's path, or for ATI the RDT address (a
//! second line: the HTTP address), for scripts; everything else goes to stderr.
//! It runs until Ctrl-C (or `--seconds`), keeping the pty or sockets open so a
//! reader can close and reconnect.

use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, ValueEnum};
use rodshape::scene::actuation::ActuationPublisher;
use rodshape::scene::ati::AtiDevice;
use rodshape::scene::pty::PtySimulator;
use rodshape::scene::udp::UdpSimulator;
use rodshape::scene::{Firmware, Protocol, Scene, TruthSink};

/// Plays a Bota or Robotiq sensor's firmware on a pseudo-terminal, or an ATI Net F/T on UDP.
#[derive(Parser, Debug)]
#[command(name = "firmware-sim", version, about)]
struct Args {
    /// Scene file (TOML): rod file, tip-load program, sensor and its effects (calib/scenes/).
    #[arg(long)]
    scene: PathBuf,
    /// Protocol [default: the scene's `sensor.protocol`].
    #[arg(long, value_enum)]
    protocol: Option<ProtocolArg>,
    /// Also make this path a symlink to the pty (removed on exit). Bota and Robotiq.
    #[arg(long)]
    link: Option<PathBuf>,
    /// ATI: the UDP address the device's RDT port listens on (port 0: any free one).
    #[arg(long, default_value = "127.0.0.1:49152")]
    listen: std::net::SocketAddr,
    /// ATI: the HTTP address serving /netftapi2.xml [default: the --listen IP, any free port].
    #[arg(long)]
    http: Option<std::net::SocketAddr>,
    /// Stop after this many seconds [default: run until Ctrl-C].
    #[arg(long)]
    seconds: Option<f64>,
    /// Write the truth of every sample (time, timestamp, sent, tip load, base wrench,
    /// gravity in the base frame, shape points, and with an `[actuation]` the values held)
    /// to this CSV file.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Stream the scene's `[actuation]` setpoints to this loopback UDP address, as
    /// `rodshape run --actuation udp://ADDR` reads them (`{"t": s, "values": [...]}`, `t` on
    /// the sensor's clock; an ATI device's while it streams).
    #[arg(long, value_name = "IP:PORT")]
    actuation_to: Option<std::net::SocketAddr>,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ProtocolArg {
    Bota,
    Robotiq,
    Ati,
}

fn main() -> std::process::ExitCode {
    match run(Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("firmware-sim: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The truth file's writer and its first write error (a full disk is said at the end
/// and makes the exit code 1; it never stops the sensor).
type TruthFile = Arc<Mutex<(std::io::BufWriter<std::fs::File>, Option<String>)>>;

fn truth_sink(path: &PathBuf, scene: &Scene) -> anyhow::Result<(TruthSink, TruthFile)> {
    let file = std::fs::File::create(path).with_context(|| format!("cannot create truth file {}", path.display()))?;
    let out: TruthFile = Arc::new(Mutex::new((std::io::BufWriter::new(file), None)));
    let mut header =
        String::from("time_s,timestamp_us,sent,tip_fx,tip_fy,tip_fz,tip_mx,tip_my,tip_mz,fx,fy,fz,mx,my,mz,gx,gy,gz");
    for i in 0..=scene.segments {
        header.push_str(&format!(",x{i},y{i},z{i}"));
    }
    // The actuation values held, one column per actuator (by name), after the shape.
    if scene.actuation.is_some() {
        for i in 0..scene.rod.actuators.len() {
            header.push_str(&format!(",{}", scene.rod.actuator_name(i)));
        }
    }
    writeln!(out.lock().expect("fresh lock").0, "{header}")?;
    let file = Arc::clone(&out);
    Ok((
        TruthSink(Box::new(move |t| {
            let mut line = format!("{:.9},{},{}", t.time, t.timestamp_us, u8::from(t.sent));
            for v in [t.tip_load.0, t.tip_load.1, t.wrench.force, t.wrench.moment, t.gravity] {
                line.push_str(&format!(",{:e},{:e},{:e}", v.x, v.y, v.z));
            }
            for p in &t.shape.positions {
                line.push_str(&format!(",{:e},{:e},{:e}", p.x, p.y, p.z));
            }
            for v in t.actuation {
                line.push_str(&format!(",{v:?}"));
            }
            // A failing side file must not stop the sensor; its first error is kept for the end.
            if let Ok(mut w) = out.lock()
                && w.1.is_none()
                && let Err(e) = writeln!(w.0, "{line}")
            {
                w.1 = Some(e.to_string());
            }
        })),
        file,
    ))
}

fn run(args: Args) -> anyhow::Result<()> {
    let mut scene = Scene::from_file(&args.scene)?;
    if let Some(p) = args.protocol {
        scene.sensor.protocol = match p {
            ProtocolArg::Bota => Protocol::Bota,
            ProtocolArg::Robotiq => Protocol::Robotiq,
            ProtocolArg::Ati => Protocol::Ati,
        };
    }
    if let Some(s) = args.seconds
        && !(s.is_finite() && s > 0.0 && s <= 1e9)
    {
        anyhow::bail!("--seconds {s}: must be a positive number of seconds (at most 1e9)");
    }
    if scene.sensor.protocol == Protocol::Ati {
        scene.validate()?;
        return run_ati(&args, scene);
    }
    let setpoints = setpoints(&args, &scene)?;
    let protocol = scene.sensor.protocol;
    let mut truth_file = None;
    let truth = match &args.truth {
        Some(path) => {
            let (sink, file) = truth_sink(path, &scene)?;
            truth_file = Some(file);
            Some(sink)
        }
        None => None,
    };
    let mut firmware = Firmware::new(scene)?;
    if let Some(sink) = truth {
        firmware.set_truth_sink(sink);
    }
    let rate = 1.0 / firmware.sample_period();
    let mut sim = PtySimulator::start_with(firmware, setpoints)?;
    if let Some(link) = &args.link {
        sim = sim.with_symlink(link)?;
    }
    println!("{}", sim.slave_path());
    std::io::stdout().flush()?;
    eprintln!(
        "firmware-sim: {protocol:?} sensor at {rate:.1} Hz on {}{} (Ctrl-C to stop)",
        sim.slave_path(),
        args.link
            .as_ref()
            .map(|l| format!(" = {}", l.display()))
            .unwrap_or_default()
    );
    let stop = stop_flag()?;
    let start = Instant::now();
    let mut last_report = Instant::now();
    while !stop.load(Ordering::Relaxed) && sim.is_running() {
        if args.seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        if last_report.elapsed() >= Duration::from_secs(10) {
            last_report = Instant::now();
            let s = sim.stats();
            eprintln!(
                "firmware-sim: {} frames generated, {} bytes written, {} discarded (no reader), streaming: {}",
                s.firmware.total().frames_generated,
                s.bytes_written,
                s.bytes_discarded,
                s.streaming
            );
        }
    }
    let s = sim.stop()?;
    let t = s.firmware.total();
    if args.actuation_to.is_some() {
        eprintln!(
            "firmware-sim: {} actuation setpoints sent ({} refused by the system)",
            s.setpoints.0, s.setpoints.1
        );
    }
    eprintln!(
        "firmware-sim: stopped: {} streams, {} frames generated ({} dropped, {} corrupted, {} garbage bytes), \
         {} bytes written, {} discarded",
        s.firmware.streams,
        t.frames_generated,
        t.dropped,
        t.corrupted,
        t.garbage_bytes,
        s.bytes_written,
        s.bytes_discarded
    );
    check_truth(truth_file, &args)
}

/// Flushes the truth file; an error while writing it (a full disk) fails the run.
fn check_truth(file: Option<TruthFile>, args: &Args) -> anyhow::Result<()> {
    if let (Some(file), Some(path)) = (file, &args.truth) {
        let mut w = file.lock().unwrap_or_else(|e| e.into_inner());
        let flushed = w.0.flush();
        if let Some(e) = w.1.take().or(flushed.err().map(|e| e.to_string())) {
            anyhow::bail!("the truth file {} is incomplete: {e}", path.display());
        }
    }
    Ok(())
}

fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = Arc::clone(&stop);
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed)).context("cannot set the Ctrl-C handler")?;
    Ok(stop)
}

/// The ATI Net F/T on UDP (RDT) and HTTP (`/netftapi2.xml`).
/// `--actuation-to`: the scene's setpoints sent there (said on stderr), for the pty runner
/// and the ATI one alike.
fn setpoints(args: &Args, scene: &Scene) -> anyhow::Result<Option<ActuationPublisher>> {
    let Some(to) = args.actuation_to else {
        return Ok(None);
    };
    let a = ActuationPublisher::new(scene, to).with_context(|| format!("--actuation-to {to}"))?;
    let from = a.local_addr()?;
    eprintln!(
        "firmware-sim: actuation setpoints from udp {from} to udp {to} (rodshape: --actuation udp://{to}?from={from})"
    );
    Ok(Some(a))
}

fn run_ati(args: &Args, scene: Scene) -> anyhow::Result<()> {
    let mut truth_file = None;
    let truth = match &args.truth {
        Some(path) => Some(truth_sink(path, &scene)?),
        None => None,
    };
    let setpoints = setpoints(args, &scene)?;
    let mut device = AtiDevice::new(scene)?;
    if let Some((sink, file)) = truth {
        device.set_truth_sink(sink);
        truth_file = Some(file);
    }
    let rate = 1.0 / device.sample_period();
    let http = args.http.unwrap_or(std::net::SocketAddr::new(args.listen.ip(), 0));
    let sim = UdpSimulator::start_with(device, args.listen, Some(http), setpoints)?;
    let http = sim.http_addr().expect("asked for");
    println!("{}", sim.udp_addr());
    println!("{http}");
    std::io::stdout().flush()?;
    eprintln!(
        "firmware-sim: ATI Net F/T at {rate:.1} Hz: RDT on udp {}, http://{http}/netftapi2.xml \
         (rodshape: --sensor ati:{},http={}) (Ctrl-C to stop)",
        sim.udp_addr(),
        sim.udp_addr(),
        http.port()
    );
    let stop = stop_flag()?;
    let start = Instant::now();
    let mut last_report = Instant::now();
    while !stop.load(Ordering::Relaxed) && sim.is_running() {
        if args.seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        if last_report.elapsed() >= Duration::from_secs(10) {
            last_report = Instant::now();
            let s = sim.stats();
            eprintln!(
                "firmware-sim: {} records generated, {} datagrams written, streaming: {}",
                s.device.records_generated, s.datagrams_written, s.streaming
            );
        }
    }
    let s = sim.stop()?;
    let d = s.device;
    if args.actuation_to.is_some() {
        eprintln!(
            "firmware-sim: {} actuation setpoints sent ({} refused by the system)",
            s.setpoints.0, s.setpoints.1
        );
    }
    eprintln!(
        "firmware-sim: stopped: {} starts, {} records generated ({} sent in {} datagrams, {} dropped, \
         {} saturated), {} garbage datagrams, {} reboots, {} datagrams not taken by the socket, \
         {} HTTP requests",
        d.starts,
        d.records_generated,
        d.records_sent,
        d.datagrams_sent,
        d.dropped,
        d.saturated,
        d.garbage_datagrams,
        d.reboots,
        s.send_failures,
        s.http_requests
    );
    check_truth(truth_file, args)
}
