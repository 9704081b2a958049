//! `rodshape run`: the real-time daemon.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use rodshape::daemon::actuation::{ActuationSource, ActuationStream};
use rodshape::daemon::base_pose::{BasePoseSpec, BasePoseStream};
use rodshape::daemon::config::MAX_SECONDS;
use rodshape::daemon::notify::Notifier;
use rodshape::daemon::setpoints::ActuationClock;
use rodshape::daemon::source::{AtiSource, CsvSource, SerialSource, SimSource, Source, SourceEnd};
use rodshape::daemon::{self, ConfigError, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::plan::{Measurement, Plan, SAFETY, StartPlan, TimingOptions, design_wrenches};
use rodshape::publish::{JsonLines, Udp};
use rodshape::recording::{RecordShapes, Recorder};
use rodshape::scene::load::LoadProgram;
use rodshape::scene::{Effects, Scene, SensorTable};
use rodshape::sensor::Protocol;
use rodshape::sensor::csv::{CsvConfig, CsvError};
use rodshape::sensor::mounting::Calibration;
use rodshape::sensor::mounting::Mounting;
use rodshape::sensor::netft::NetFtConfig;
use rodshape::sensor::serial::ReaderConfig;
use rodshape::viewer::ViewerSink;
use rodshape::{Rod, Scheme};

use super::sweep::EXAMPLE_ROD;
use super::{EXIT_NO_SENSOR, EXIT_RECORD_ERROR, Exit};

#[derive(Args, Debug)]
#[command(group(clap::ArgGroup::new("live_base").args(["base_pose", "base_imu"]).multiple(true)))]
pub struct RunArgs {
    /// Read the options from this TOML file (calib/example-run.toml, docs/deploying.md):
    /// every option below is a key of its group, named as its flag (`--budget-us`:
    /// `[budget] budget_us`), paths relative to the file. An option on the command line
    /// overrides the file's.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Print the effective configuration (the --config file's options and the command
    /// line's) as a file that --config reads back to the same run, and exit: nothing is
    /// opened, planned or checked beyond the options' types.
    #[arg(long)]
    pub print_config: bool,
    /// The sensor: bota:PORT[@BAUD], robotiq:PORT, ati:IP[:PORT][,buffered][,http=PORT]
    /// (an ATI Net F/T or Axia over Ethernet), sim:SCENE.toml, ros2:/TOPIC[@HZ]
    /// (a geometry_msgs/msg/WrenchStamped topic in the calibration's sensor frame; HZ, the
    /// rate to plan for, default 1000), or csv:FILE[,realtime] (recorded rows t,fx,fy,fz,mx,my,mz:
    /// s, N, N·m in the sensor frame, an optional header naming them; every row a sample, as
    /// fast as estimated or, with realtime, at its t; the file's end ends the run)
    /// [default: a simulated Bota sensor at 800 Hz under calib/example-rod.toml, the tip swung sideways].
    #[arg(long)]
    sensor: Option<String>,
    /// Rod file [default: the scene's rod for sim:, else calib/example-rod.toml].
    #[arg(long)]
    rod: Option<PathBuf>,
    /// Bota: the sinc filter length, which sets the rate: 19.53125 us x sinc (64: 800 Hz,
    /// 8: 6.4 kHz, the fastest the filter allows; a 460800-baud line carries at most about
    /// 1245 frames/s, so sinc 42 or more there).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u16).range(8..=4096))]
    sinc: u16,
    /// Calibration file: the sensor's mounting under the rod base and its tare (see calib/README.md).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Per-sample compute budget, µs [default: half the sensor's sample period].
    #[arg(long)]
    budget_us: Option<f64>,
    /// Tip error to aim for, as a fraction of the length: the planner takes the cheapest
    /// configuration reaching it, or the most accurate that fits the budget.
    /// (Formerly --accuracy, still accepted for one release.)
    #[arg(long, default_value_t = 1e-6, alias = "accuracy", value_name = "FRACTION")]
    tip_error: f64,
    /// Pin the scheme (with --segments): no planning, no stepping (misses still counted).
    #[arg(long, requires = "segments", value_parser = super::scheme_parser())]
    scheme: Option<Scheme>,
    /// Pin the segments (with --scheme).
    #[arg(long, requires = "scheme")]
    segments: Option<usize>,
    /// Send every estimate as a JSON datagram: udp://HOST:PORT (decimated to --publish-hz).
    #[arg(long)]
    publish: Option<String>,
    /// Datagrams per second at most.
    #[arg(long, default_value_t = 60.0)]
    publish_hz: f64,
    /// Record every raw sample and every published shape (JSON lines, or MCAP for
    /// Foxglove when FILE ends in .mcap; `rodshape replay` reads both). An existing
    /// file is refused unless --overwrite; an input file (rod, calibration, scene) always.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Wait this many seconds for a serial sensor that is not there yet (plugged in or
    /// powered later), retrying with back-off; 0: fail at once.
    #[arg(long, default_value_t = 30.0, value_name = "SECONDS")]
    wait_for_sensor: f64,
    /// Which estimates --record keeps beside every raw sample: all (shed only under load,
    /// before a raw sample would be lost), N Hz (at most N a second), or none; `rodshape
    /// replay` recomputes every estimate from the raw samples either way.
    #[arg(long, requires = "record", default_value = "all", value_name = "all|N Hz|none")]
    record_shapes: RecordShapes,
    /// Let --record replace an existing file.
    #[arg(long, requires = "record")]
    overwrite: bool,
    /// End the run when recording fails (a full disk), instead of going on without it.
    #[arg(long, requires = "record")]
    stop_on_record_error: bool,
    /// What goes to stdout [default: jsonl when stdout is not a terminal, else none].
    /// (Formerly --output, still accepted for one release.)
    #[arg(long, value_enum, alias = "output")]
    format: Option<Output>,
    /// Stop after this many seconds [default: run until Ctrl-C].
    #[arg(long)]
    duration: Option<f64>,
    /// Print a status line on stderr every this many seconds (0: never).
    #[arg(long, default_value_t = 1.0)]
    stats_every: f64,
    /// Ask for real-time priority (SCHED_FIFO 50) for the estimating thread, pin it (to
    /// --cpu, else the last CPU), lock the memory (mlockall) and set a 1 ns timer slack;
    /// each refusal is said, not fatal. On a 2-core machine shared with the sensor's
    /// simulator it can be worse than without (docs/daemon.md says when not to use it).
    #[arg(long)]
    realtime: bool,
    /// Pin the estimating thread to this CPU (with or without --realtime); it must be one
    /// this process may run on (its affinity mask).
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// ATI sensors: the estimating thread spins on the non-blocking RDT socket (recvmmsg,
    /// SO_BUSY_POLL where permitted) instead of sleeping in poll, keeping a core busy; after
    /// 100 ms without a datagram it sleeps in poll until the stream resumes.
    #[arg(long)]
    busy_poll: bool,
    /// The base's fixed orientation in the world, a unit quaternion w,x,y,z
    /// (`v_world = R v_base`, world z up): every sample's gravity in the base frame is
    /// `R^T (0, 0, -9.81)` m/s² instead of the rod file's acceleration. Needs the rod's
    /// mass ([gravity] linear_density).
    #[arg(long, value_name = "W,X,Y,Z", allow_hyphen_values = true)]
    base_orientation: Option<String>,
    /// A live stream of the base's orientation in the world (world z up): udp://127.0.0.1:PORT
    /// (JSON datagrams {"t": seconds, "orientation": [w, x, y, z]}, optionally with
    /// "acceleration": [ax, ay, az], the base's in the world frame, m/s², gravity not
    /// included; loopback only, an IP address, port 0: a free one) or ros2:/tf (the
    /// transforms from --world-frame down to --base-frame). Each sample takes the newest
    /// pose's apparent gravity, R^T ((0, 0, -9.81) - a) m/s²; one older than
    /// --max-pose-age-ms (or none yet: then --base-orientation's or the rod file's gravity)
    /// flags it stale_gravity; a base turning fast enough to move the shape by 1% of L
    /// flags it rotating_base. Needs the rod's mass. With --sensor sim: and a scene with
    /// [base_pose], the simulator publishes its base orientation there.
    #[arg(long, value_name = "udp://127.0.0.1:PORT|ros2:/tf")]
    base_pose: Option<String>,
    /// An IMU fixed to the base: ros2:/TOPIC (sensor_msgs/msg/Imu). Its linear_acceleration
    /// is the specific force f (IMU frame, +9.81 m/s² up at rest): each sample takes the
    /// newest reading's apparent gravity -R f in the base frame (R: --imu-rotation), gravity
    /// and the base's acceleration together, no orientation needed; its angular_velocity
    /// flags rotating_base. With --base-pose too, the IMU's reading wins (the two are never
    /// added; the pose's is used until the IMU's first reading). Stale as --base-pose's.
    /// Needs the rod's mass.
    #[arg(long, value_name = "ros2:/imu")]
    base_imu: Option<String>,
    /// The IMU's frame_id (with --base-imu); readings in another are refused and counted
    /// [default: the frame of the first reading used].
    #[arg(long, value_name = "FRAME", requires = "base_imu")]
    imu_frame: Option<String>,
    /// The IMU's orientation on the base (with --base-imu), a unit quaternion w,x,y,z
    /// (v_base = R v_imu) [default: 1,0,0,0, the IMU's axes the base's].
    #[arg(long, value_name = "W,X,Y,Z", allow_hyphen_values = true, requires = "base_imu")]
    imu_rotation: Option<String>,
    /// A sample whose newest base pose (or IMU reading) arrived longer ago than this is
    /// flagged stale_gravity, ms.
    #[arg(long, default_value_t = 100.0, value_name = "MS", requires = "live_base")]
    max_pose_age_ms: f64,
    /// The actuators' values, live: udp://127.0.0.1:PORT[?from=IP:PORT] (JSON datagrams
    /// {"t": seconds, "values": [v1, ...]}, one value per [[actuator]] of the rod file in
    /// file order: a tendon's tension in N, a chamber's value in the unit its curvature is
    /// per; loopback only, an IP address, port 0: a free one; only the sender named, else
    /// the first of good values, is heard) or ros2:/TOPIC (sensor_msgs/msg/JointState, on
    /// --ros2-interface and ROS_DOMAIN_ID: each actuator's value is the effort of the joint
    /// of its name, in any order; other joints are ignored; t is the header's stamp). Each
    /// sample is estimated with the newest values (or, --actuation-clock sensor, those in
    /// effect at its own timestamp) and publishes them ("actuation"); one whose values are
    /// older than --max-actuation-age-ms, or that comes before the first (estimated with
    /// every value 0), is flagged stale_actuation. Values of the wrong
    /// length (a message without one of the actuators, or not one effort per name), not
    /// finite or a negative tension, whose t goes back, not JSON (not a JointState) or from
    /// another sender are refused and counted. Needs a rod file with [[actuator]] tables.
    #[arg(long, value_name = "udp://127.0.0.1:PORT|ros2:/TOPIC")]
    actuation: Option<String>,
    /// A sample whose newest actuation values arrived longer ago than this is flagged
    /// stale_actuation, ms.
    #[arg(long, default_value_t = 100.0, value_name = "MS", requires = "actuation")]
    max_actuation_age_ms: f64,
    /// Which actuation values a sample is estimated with.
    #[arg(long, value_enum, default_value_t = ClockArg::Arrival, requires = "actuation")]
    actuation_clock: ClockArg,
    /// ros2:/tf: the frame whose orientation is taken [default: the calibration's sensor
    /// frame (turned to the rod's base by the mounting); `base`: the rod's base itself].
    #[arg(long, value_name = "FRAME", requires = "base_pose")]
    base_frame: Option<String>,
    /// ros2:/tf: the world frame, z up (REP 103), the chain's top.
    #[arg(long, value_name = "FRAME", default_value = "world", requires = "base_pose")]
    world_frame: String,
    /// Also publish per point the internal force and moment (N, N·m, base frame), the axial
    /// strain and, with a radius ([section] radius or --radius), the bending and surface
    /// strain, in JSON lines and recordings (the keys of `rodshape shape --internal`).
    #[arg(long)]
    internal: bool,
    /// Estimate the moving shape: each quasi-static shape corrected by a Kalman filter on
    /// the rod's lowest bending modes fed by the base wrench, and every point's velocity
    /// (m/s) and the correction (m, `dynamic_correction`) published in JSON lines. Needs
    /// the rod file's [dynamics] table (docs/MODEL.md, "Moving rods"). With --record,
    /// `replay` runs the same filter over the same samples and reproduces the moving shapes.
    #[arg(long)]
    dynamics: bool,
    /// Estimate every estimate's own tip error (m, `error_estimate`: the same scheme on a
    /// second grid of half the segments, about half an estimate more; planned for), flag it
    /// `inaccurate` above --tip-error, and step to a finer configuration within the budget
    /// while samples are (docs/MODEL.md, "An estimate's own error").
    #[arg(long)]
    error_estimate: bool,
    /// With a rod file's [dynamics] table: every estimate carries `dynamic_error` (m), a
    /// bound of the quasi-static shape's error from the rod's motion (the modal filter of
    /// --dynamics, run on every sample), and is flagged `dynamic` above this fraction of the
    /// length (docs/MODEL.md, "Moving rods").
    #[arg(long, default_value_t = rodshape::daemon::DEFAULT_MAX_DYNAMIC_ERROR, value_name = "FRACTION")]
    max_dynamic_error: f64,
    /// The section's outer radius, m, for the surface strain (--internal, and the
    /// strain_limit flag with [section] max_strain) [default: the rod file's [section] radius].
    #[arg(long, value_name = "M")]
    radius: Option<f64>,
    /// Serve a live 3-D view on HOST:PORT (open http://HOST:PORT/ in a browser)
    /// [default address with the flag alone: 127.0.0.1:8080, loopback only].
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8080")]
    viewer: Option<String>,
    /// Publish on ROS 2 over DDS (no ROS install needed): NAMESPACE/shape (nav_msgs/msg/Path),
    /// NAMESPACE/tip (geometry_msgs/msg/PoseStamped), NAMESPACE/wrench
    /// (geometry_msgs/msg/WrenchStamped), /tf_static (the base frame in the calibration's
    /// sensor frame); the domain is ROS_DOMAIN_ID; QoS: ROS 2's sensor-data profile.
    #[arg(long)]
    ros2: bool,
    /// The namespace of the ROS 2 topics.
    #[arg(long, default_value = rodshape::ros2::DEFAULT_NAMESPACE)]
    ros2_namespace: String,
    /// ROS 2 messages per second per topic at most [default: every estimate].
    #[arg(long)]
    ros2_hz: Option<f64>,
    /// Use only this network interface (e.g. lo: this machine only, no multicast) for ROS 2
    /// (--ros2 and --sensor ros2:) [default: every interface, as DDS does].
    #[arg(long, value_name = "INTERFACE")]
    ros2_interface: Option<String>,
    /// Serve the Foxglove WebSocket protocol on HOST:PORT (open it in the Foxglove app:
    /// "Open connection", Foxglove WebSocket, ws://HOST:PORT)
    /// [default address with the flag alone: 127.0.0.1:8765, loopback only].
    #[arg(long, value_name = "HOST:PORT", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    foxglove: Option<String>,
    /// Foxglove messages per second per topic at most.
    #[arg(long, default_value_t = 60.0)]
    foxglove_hz: f64,
    /// Let browser pages of these origins (each http:// or https:// then HOST[:PORT],
    /// comma-separated) reach --foxglove, besides the Foxglove app's
    /// (https://app.foxglove.dev). Clients that send no Origin (not a browser) are let in.
    #[arg(long, value_name = "ORIGIN[,ORIGIN...]", requires = "foxglove")]
    foxglove_allow_origin: Option<String>,
    /// The token the viewer's page must present (`?token=TOKEN` in its URL): 16 to 256
    /// of A-Z a-z 0-9 - . _ ~ [default: none on loopback; off loopback one is generated
    /// and printed].
    #[arg(long, value_name = "TOKEN", requires = "viewer", value_parser = super::viewer::parse_token)]
    viewer_token: Option<rodshape::viewer::ViewerToken>,
    /// Give every estimate its covariance (docs/MODEL.md, "Uncertainty"): per point the
    /// position covariance (m², base frame), the tip frame's rotation covariance (rad², tip
    /// axes) and `tip_sigma` (m, in the status line), propagated through the scheme by
    /// `--uncertainty-method` (the budget is planned for each scheme's measured cost), from
    /// `--wrench-sigma` or the `--calib` file's `[noise]`, the rod file's `stiffness.covariance`
    /// and with `--actuation` `--actuation-sigma`.
    #[arg(long)]
    uncertainty: bool,
    /// How the covariance is propagated: `linear` (J Sigma J^T, the scheme's Jacobian by
    /// forward mode; rk4 has its own fast tangent pass) or `sigma-point` (the unscented
    /// transform, 2 n + 1 passes; keeps the second-order part where the shape is far from
    /// linear in the noise).
    #[arg(long, default_value = "linear", value_parser = super::shape::parse_method)]
    uncertainty_method: rodshape::uncertainty::Method,
    /// Standard deviations of the base wrench's noise sfx,sfy,sfz,smx,smy,smz, N and N·m (base
    /// frame; independent components), instead of the calibration's `[noise]`. Turns on `--uncertainty`.
    #[arg(long, value_parser = super::shape::parse_sigma, value_name = "SFX,SFY,SFZ,SMX,SMY,SMZ")]
    wrench_sigma: Option<[f64; 6]>,
    /// Standard deviations of the actuators' values s1,s2,... (one per `[[actuator]]`, in
    /// file order, each in its value's unit; one number for all) [default: 0]: the live
    /// actuation's noise in the covariance. Turns on `--uncertainty`.
    #[arg(long, allow_hyphen_values = true, value_parser = super::shape::parse_values, value_name = "S1,S2,...")]
    actuation_sigma: Option<super::shape::Values>,
    /// With `--uncertainty`: flag an estimate `unobservable` when its `tip_sigma` exceeds this, m
    /// [default: 0.05 L].
    #[arg(long, value_name = "METRES")]
    max_tip_sigma: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum Output {
    /// One JSON object per estimate: seq, host_time (s since the Unix epoch),
    /// sensor_time (the sensor's µs counter, wrapping at 2^32; null without one), wrench
    /// (N, N·m, base frame), scheme, segments, compute_ns (ns), positions (m), tip, flags.
    Jsonl,
    /// Nothing (status on stderr only).
    None,
}

/// `--actuation-clock`.
#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum ClockArg {
    /// The newest values received, whatever their t; stale when they arrived longer than
    /// --max-actuation-age-ms before the sample.
    Arrival,
    /// Those in effect at the sample's own timestamp: t is on the sensor's clock (its µs
    /// counter / 1e6, as sensor_time), each value holding from its t to the next one's, so
    /// a controller may send its setpoints ahead; stale when older than
    /// --max-actuation-age-ms on that clock. Needs a sensor with timestamps (Bota, a Bota
    /// scene, csv:).
    Sensor,
}

impl ClockArg {
    fn clock(self) -> ActuationClock {
        match self {
            Self::Arrival => ActuationClock::Arrival,
            Self::Sensor => ActuationClock::Sensor,
        }
    }

    /// What it means, for the start line: "..., stale after N ms".
    fn says(self) -> &'static str {
        match self {
            Self::Arrival => "each sample takes the newest; stale",
            Self::Sensor => "t on the sensor's clock: each sample takes those in effect at its timestamp; stale",
        }
    }
}

/// The built-in scene: a Bota sensor at 800 Hz under the example rod, the tip
/// pushed sideways and swung up and down at 0.5 Hz; no sensor effects.
fn default_scene() -> anyhow::Result<Scene> {
    let rod = Rod::from_toml_str(EXAMPLE_ROD)?;
    let load = LoadProgram::Sine {
        mean_force: [0.0, 0.5, 0.0],
        mean_moment: [0.0; 3],
        amplitude_force: [0.0, 0.0, 0.4],
        amplitude_moment: [0.0; 3],
        frequency_hz: 0.5,
        phase: 0.0,
    };
    Ok(Scene::new(rod, SensorTable::default(), load, Effects::default())?)
}

/// A sensor to open once the plan is made (a simulated one starts its clock when opened).
enum SensorSpec {
    Sim(Box<Scene>, String),
    Serial(Box<ReaderConfig>),
    Ati(Box<NetFtConfig>),
    Ros2(Box<super::ros::Ros2Spec>),
    /// Opened when parsed (its first rows give the sample period), with its mounting and path.
    Csv(Box<CsvSource>, Mounting, PathBuf),
}

impl SensorSpec {
    /// Opens the sensor, waiting up to `wait` for one that is not there yet (the same
    /// back-off as a reconnect), unless `stop` is set first.
    /// A simulated sensor also publishes its base orientations to `poses_to`'s address,
    /// when given, which then hears only the simulator, and its actuation setpoints to
    /// `actuation_to`'s.
    fn open(
        self,
        wait: Duration,
        stop: &AtomicBool,
        clock: Clock,
        poses_to: Option<(std::net::SocketAddr, &mut BasePoseStream)>,
        actuation_to: Option<std::net::SocketAddr>,
    ) -> anyhow::Result<Box<dyn Source>> {
        Ok(match self {
            SensorSpec::Sim(scene, name) => {
                let mut source = SimSource::new(*scene, name.clone()).with_context(|| {
                    format!(
                        "the simulator of scene {name} cannot make its own wrench (the scene's rod and load \
                         give it, no sensor's reading)"
                    )
                })?;
                if let Some(to) = actuation_to {
                    let from;
                    (source, from) = source.with_actuation(to)?;
                    eprintln!("rodshape: the simulator sends its actuation setpoints to udp://{to} from {from}");
                }
                match poses_to {
                    Some((to, poses)) => {
                        let source = source.with_base_pose(to)?;
                        let from = source.base_pose_sender()?;
                        poses.hear_only(from)?;
                        eprintln!("rodshape: the simulator publishes its base orientation to udp://{to} from {from}");
                        Box::new(source)
                    }
                    None => Box::new(source),
                }
            }
            SensorSpec::Ati(config) => {
                let address = config.address;
                let source = AtiSource::open(*config)
                    .with_context(|| format!("the ATI sensor at {address}"))
                    .map_err(|e| Exit::new(EXIT_NO_SENSOR, e))?;
                Box::new(source)
            }
            SensorSpec::Ros2(spec) => spec.open(clock)?,
            SensorSpec::Csv(source, ..) => source,
            SensorSpec::Serial(config) => {
                let start = std::time::Instant::now();
                let mut backoff = Duration::from_millis(100);
                let mut said: Option<String> = None;
                let mut last_said = start;
                loop {
                    match SerialSource::open((*config).clone()) {
                        Ok(source) => {
                            if said.is_some() {
                                eprintln!("rodshape: sensor on {} found", config.port);
                            }
                            break Box::new(source);
                        }
                        Err(e) if start.elapsed() < wait && !stop.load(Ordering::Acquire) => {
                            let message = e.to_string();
                            if said.as_deref() != Some(message.as_str())
                                || last_said.elapsed() >= Duration::from_secs(5)
                            {
                                eprintln!(
                                    "rodshape: waiting for the sensor ({:.0} of {:.0} s; --wait-for-sensor): {message}",
                                    start.elapsed().as_secs_f64(),
                                    wait.as_secs_f64()
                                );
                                said = Some(message);
                                last_said = std::time::Instant::now();
                            }
                            std::thread::sleep(backoff);
                            backoff = (backoff * 2).min(rodshape::daemon::source::MAX_BACKOFF);
                        }
                        Err(e) => {
                            if wait.is_zero() {
                                return Err(Exit::new(EXIT_NO_SENSOR, e).into());
                            }
                            let e = anyhow::Error::from(e).context(format!(
                                "no sensor after waiting {:.0} s",
                                start.elapsed().as_secs_f64()
                            ));
                            return Err(Exit::new(EXIT_NO_SENSOR, e).into());
                        }
                    }
                }
            }
        })
    }

    fn describe(&self) -> String {
        match self {
            SensorSpec::Sim(_, name) => format!("simulated sensor ({name})"),
            SensorSpec::Serial(config) => format!("{} sensor on {}", config.protocol.name(), config.port),
            SensorSpec::Ati(config) => format!("ATI Net F/T at {}", config.address),
            SensorSpec::Ros2(spec) => spec.describe(),
            SensorSpec::Csv(source, ..) => source.describe(),
        }
    }

    fn sample_period(&self) -> f64 {
        match self {
            SensorSpec::Sim(scene, _) => SimSource::sample_period_of(scene),
            SensorSpec::Serial(config) => config.sample_period_us().map_or(0.01, |us| us * 1e-6),
            // Until the device says (its XML or --calib), the fastest it streams.
            SensorSpec::Ati(config) => 1.0 / config.rate_hz.unwrap_or(rodshape::sensor::ati::MAX_RATE_HZ),
            SensorSpec::Ros2(spec) => spec.period,
            SensorSpec::Csv(source, ..) => source.sample_period(),
        }
    }

    /// Whether its samples carry the sensor's own timestamps (`sensor_time`): a Bota's µs
    /// counter, a CSV file's `t`; not a Robotiq's, an ATI's (RDT has a sequence number
    /// only) nor a ROS 2 topic's (its stamps are the host's).
    fn has_timestamps(&self) -> bool {
        match self {
            SensorSpec::Sim(scene, _) => scene.sensor.protocol == Protocol::Bota,
            SensorSpec::Serial(config) => config.protocol == Protocol::Bota,
            SensorSpec::Ati(_) | SensorSpec::Ros2(_) => false,
            SensorSpec::Csv(..) => true,
        }
    }

    /// The sensor's mounting under the base (the scene's for a simulated sensor).
    fn mounting(&self) -> Mounting {
        match self {
            SensorSpec::Sim(scene, _) => scene.mounting,
            SensorSpec::Serial(config) => config.mounting,
            SensorSpec::Ati(config) => config.mounting,
            SensorSpec::Ros2(spec) => spec.mounting,
            SensorSpec::Csv(_, mounting, _) => *mounting,
        }
    }
}

/// `--sensor csv:FILE[,realtime]`, opened now (its header and first rows read, said on stderr):
/// a file that cannot be opened or has no row is a sensor that is not there (exit 2), a bad
/// line among its first rows a bad input.
fn parse_csv(spec: &str, rest: &str, calib: Option<&Path>) -> anyhow::Result<SensorSpec> {
    let mut config = CsvConfig::from_spec(rest).with_context(|| format!("--sensor {spec:?}"))?;
    if let Some(path) = calib {
        config.mounting = Mounting::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
    }
    let (mounting, path) = (config.mounting, config.path.clone());
    let source = CsvSource::open(config).map_err(|e| {
        let code = match e {
            CsvError::Open { .. } | CsvError::Empty { .. } => EXIT_NO_SENSOR,
            _ => super::EXIT_BAD_INPUT,
        };
        Exit::new(code, anyhow::Error::from(e).context(format!("--sensor {spec:?}")))
    })?;
    let r = source.reader();
    eprintln!(
        "rodshape: {}: {}; sample period {:.6} s (the median interval of its first {} rows)",
        r.describe(),
        match (r.has_header(), r.ignored_columns()) {
            (false, _) => "no header, columns t,fx,fy,fz,mx,my,mz".to_owned(),
            (true, []) => "a header".to_owned(),
            (true, ignored) => format!("a header; columns not read: {}", ignored.join(", ")),
        },
        r.sample_period(),
        rodshape::sensor::csv::PERIOD_ROWS
    );
    Ok(SensorSpec::Csv(Box::new(source), mounting, path))
}

fn parse_sensor(
    spec: &str,
    calib: Option<&Path>,
    sinc: u16,
    ros2: &super::ros::Ros2Args,
) -> anyhow::Result<(SensorSpec, Option<Rod>)> {
    const EXPECTED: &str = "expected bota:PORT[@BAUD], robotiq:PORT, ati:IP[:PORT], sim:SCENE.toml, ros2:/TOPIC[@HZ] \
                            or csv:FILE[,realtime]";
    let Some((kind, rest)) = spec.split_once(':') else {
        bail!("--sensor {spec:?}: {EXPECTED}");
    };
    if kind == "csv" {
        return Ok((parse_csv(spec, rest, calib)?, None));
    }
    if kind == "ros2" {
        let spec = super::ros::Ros2Spec::parse(spec, rest, calib, ros2)?;
        return Ok((SensorSpec::Ros2(Box::new(spec)), None));
    }
    if kind == "sim" {
        let scene = Scene::from_file(Path::new(rest)).with_context(|| format!("scene {rest}"))?;
        let rod = scene.rod.clone();
        return Ok((SensorSpec::Sim(Box::new(scene), rest.to_owned()), Some(rod)));
    }
    if kind == "ati" {
        let mut config = NetFtConfig::from_spec(rest).with_context(|| format!("--sensor {spec:?}"))?;
        if let Some(path) = calib {
            let c = Calibration::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
            config.mounting =
                Mounting::from_calibration(&c).with_context(|| format!("calibration {}", path.display()))?;
            config.counts = c
                .ati_counts()
                .with_context(|| format!("calibration {}", path.display()))?;
        }
        return Ok((SensorSpec::Ati(Box::new(config)), None));
    }
    let Ok(protocol) = kind.parse::<Protocol>() else {
        bail!("--sensor {spec:?}: no sensor kind {kind:?}; {EXPECTED}");
    };
    if !protocol.is_serial() {
        bail!("--sensor {spec:?}: {protocol} is not a serial sensor: write ati:IP[:PORT]");
    }
    let (port, baud) = match rest.split_once('@') {
        Some((port, baud)) => {
            let baud: u32 = baud
                .parse()
                .with_context(|| format!("--sensor {spec:?}: baud {baud:?} is not a number"))?;
            let rates = protocol.baud_rates();
            if !rates.contains(&baud) {
                let list: Vec<String> = rates.iter().map(u32::to_string).collect();
                bail!(
                    "--sensor {spec:?}: {protocol} sensors do not speak {baud} baud; they speak {}",
                    list.join(", ")
                );
            }
            (port, baud)
        }
        None => (rest, protocol.default_baud().unwrap_or(0)),
    };
    let mut config = ReaderConfig::new(port, protocol);
    config.baud = baud;
    config.sinc = sinc;
    if let Some(path) = calib {
        config.mounting = Mounting::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
    }
    Ok((SensorSpec::Serial(Box::new(config)), None))
}

/// What `run` made of its arguments before opening anything: every flag checked, every
/// address resolved and the plan made, so that a mistake fails the run at once.
struct Checked {
    sensor: SensorSpec,
    rod: Rod,
    /// `--base-pose`, parsed; the stream opens after the sinks.
    base_pose: Option<BasePoseSpec>,
    /// `--actuation`, parsed; the stream opens after the sinks.
    actuation: Option<ActuationSource>,
    /// `--base-imu`'s topic and `--imu-rotation`, parsed; opened after the base pose.
    base_imu: Option<(String, glam::DQuat)>,
    /// `--publish`, resolved.
    udp: Option<std::net::SocketAddr>,
    viewer_address: Option<rodshape::viewer::ViewerAddress>,
    foxglove_address: Option<std::net::SocketAddr>,
    uncertainty: Option<daemon::UncertaintyConfig>,
    output: Output,
    wait_for_sensor: Duration,
    config: DaemonConfig,
}

/// Checks `run`'s arguments in the order they are said to be wrong (a bad address before
/// the planner runs), reads the sensor's spec and the rod, and plans the daemon's start.
fn check(args: &RunArgs, ros2: &super::ros::Ros2Args) -> anyhow::Result<Checked> {
    let (sensor, rod) = sensor_and_rod(args, ros2)?;
    if args.internal && rod.section.and_then(|s| s.radius).is_none() {
        eprintln!(
            "rodshape: no [section] radius in the rod file (nor --radius): internal loads without the surface strain"
        );
    }
    if args.dynamics {
        if rod.dynamics().is_none() {
            bail!(
                "--dynamics: the rod file has no [dynamics] table (its damping, and its mass in [dynamics] or \
                 [gravity]; docs/MODEL.md, \"Moving rods\")"
            );
        }
        if args.uncertainty {
            bail!("--dynamics with --uncertainty: the covariance of the moving shape is not built yet");
        }
    }
    // Checked before planning: a bad address or a rod without mass is said at once.
    let base_pose = base_pose_spec(args, &rod)?;
    let base_imu = base_imu_spec(args, &rod)?;
    let actuation = actuation_spec(args, &rod)?;
    if args.actuation_clock == ClockArg::Sensor && !sensor.has_timestamps() {
        bail!(
            "--actuation-clock sensor: this sensor ({}) gives no timestamps of its own to put the actuation \
             values on; use --actuation-clock arrival (the newest values)",
            sensor.describe()
        );
    }
    say_bending_frequency(&rod);
    // Every address is checked before the sensor is opened and the planner runs.
    let udp = args.publish.as_deref().map(parse_udp).transpose()?;
    if !(args.publish_hz.is_finite() && args.publish_hz > 0.0) {
        bail!(
            "--publish-hz {}: must be a positive number of datagrams a second",
            args.publish_hz
        );
    }
    let viewer_address = match &args.viewer {
        Some(address) => Some(rodshape::viewer::ViewerAddress::resolve(address).context("--viewer")?),
        None => None,
    };
    let foxglove_address = args.foxglove.as_deref().map(super::ros::foxglove_address).transpose()?;
    if args.busy_poll && !matches!(sensor, SensorSpec::Ati(_)) {
        bail!(
            "--busy-poll: only for an ATI sensor (--sensor ati:IP...): it spins on the RDT socket; \
             this sensor is a {}",
            sensor.describe()
        );
    }
    let budget_ns = args.budget_us.map_or(sensor.sample_period() * 0.5 * 1e9, |b| b * 1e3);
    // The daemon configuration's own checks, before the planner runs (and again, with the
    // plan's front, when the daemon starts: `Daemon::run`).
    let mut config = daemon_config(args, &rod, budget_ns)?;
    config.validate().map_err(|e| said_with_flag(&e, args))?;
    let uncertainty = uncertainty_config(args, &rod)?;
    if let Some(u) = &uncertainty {
        u.validate().map_err(|e| said_with_flag(&e, args))?;
    }
    (config.front, config.start, config.pinned) = start_plan(args, &rod, budget_ns, uncertainty.as_ref())?;
    let output = args.format.unwrap_or(if std::io::stdout().is_terminal() {
        Output::None
    } else {
        Output::Jsonl
    });
    let wait_for_sensor = match args.wait_for_sensor {
        w if w.is_finite() && (0.0..=MAX_SECONDS).contains(&w) => Duration::from_secs_f64(w),
        w => bail!("--wait-for-sensor {w}: must be 0 (do not wait) or a number of seconds"),
    };
    Ok(Checked {
        sensor,
        rod,
        base_pose,
        base_imu,
        actuation,
        udp,
        viewer_address,
        foxglove_address,
        uncertainty,
        output,
        wait_for_sensor,
        config,
    })
}

/// The sensor of `--sensor` (without it, the built-in scene) and the rod: `--rod`'s, else
/// the scene's, else the example rod; its section's radius replaced by `--radius`'s.
fn sensor_and_rod(args: &RunArgs, ros2: &super::ros::Ros2Args) -> anyhow::Result<(SensorSpec, Rod)> {
    let (sensor, scene_rod) = match &args.sensor {
        Some(spec) => parse_sensor(spec, args.calib.as_deref(), args.sinc, ros2)?,
        None => {
            let scene = default_scene()?;
            let rod = scene.rod.clone();
            (SensorSpec::Sim(Box::new(scene), "built-in scene".into()), Some(rod))
        }
    };
    if let (SensorSpec::Sim(..), Some(path)) = (&sensor, &args.calib) {
        // Read and checked all the same: a bad file is refused, not ignored.
        Calibration::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
        eprintln!(
            "rodshape: note: --calib {}: a simulated sensor is mounted by its scene ([sensor] calibration), \
             not by this file; it gives only the sensor frame's name and the [noise] here",
            path.display()
        );
    }
    let rod = match (&args.rod, scene_rod) {
        (Some(path), _) => super::read_rod(path)?,
        (None, Some(rod)) => rod,
        (None, None) => {
            eprintln!("rodshape: no --rod given: using the example rod (calib/example-rod.toml)");
            Rod::from_toml_str(EXAMPLE_ROD)?
        }
    };
    let rod = match args.radius {
        None => rod,
        Some(r) => rod
            .clone()
            .with_section(Some(r), rod.section.and_then(|s| s.max_strain))
            .with_context(|| format!("--radius {r}"))?,
    };
    Ok((sensor, rod))
}

/// `--base-pose`, parsed; refused for a rod without mass (its gravity would change nothing).
fn base_pose_spec(args: &RunArgs, rod: &Rod) -> anyhow::Result<Option<BasePoseSpec>> {
    let Some(text) = &args.base_pose else {
        return Ok(None);
    };
    let spec = BasePoseSpec::parse(text)?;
    if rod.linear_density().is_none() {
        bail!("--base-pose: the rod has no mass; add a [gravity] table with linear_density (kg/m) to the rod file");
    }
    Ok(Some(spec))
}

/// `--actuation`, parsed; refused for a rod without `[[actuator]]` tables, and with what
/// the daemon cannot estimate an actuated rod with yet.
fn actuation_spec(args: &RunArgs, rod: &Rod) -> anyhow::Result<Option<ActuationSource>> {
    let Some(text) = &args.actuation else {
        return Ok(None);
    };
    let spec = ActuationSource::parse(text)?;
    if let ActuationSource::Ros2(topic) = &spec {
        rodshape::ros2::split_topic(topic).with_context(|| format!("--actuation ros2:{topic}"))?;
    }
    if rod.actuators.is_empty() {
        let file = match (&args.rod, &args.sensor) {
            (Some(path), _) => path.display().to_string(),
            (None, Some(s)) if s.starts_with("sim:") => format!("the rod file of scene {}", &s[4..]),
            _ => "calib/example-rod.toml (the default rod)".into(),
        };
        bail!(
            "--actuation: the rod file {file} has no [[actuator]] tables: name its tendons and chambers there \
             (calib/README.md, \"[[actuator]]\"; calib/tendon-rod.toml is an example)"
        );
    }
    let refuse = |what: &str| bail!("--actuation with {what}: not built yet for an actuated rod");
    if args.dynamics || rod.dynamics().is_some() {
        return refuse("--dynamics or a rod file's [dynamics] (the moving estimate)");
    }
    Ok(Some(spec))
}

/// `--base-imu` and `--imu-rotation`, parsed; refused for a rod without mass.
fn base_imu_spec(args: &RunArgs, rod: &Rod) -> anyhow::Result<Option<(String, glam::DQuat)>> {
    let Some(text) = &args.base_imu else {
        return Ok(None);
    };
    let topic = rodshape::daemon::base_pose::parse_imu_spec(text)?;
    let rotation = match &args.imu_rotation {
        Some(q) => unit_quaternion("--imu-rotation", q)?,
        None => glam::DQuat::IDENTITY,
    };
    if rod.linear_density().is_none() {
        bail!("--base-imu: the rod has no mass; add a [gravity] table with linear_density (kg/m) to the rod file");
    }
    Ok(Some((topic, rotation)))
}

/// Says on stderr the rod's first bending frequency, which the loads must stay well below
/// for the quasi-static estimate to hold.
fn say_bending_frequency(rod: &Rod) {
    match rodshape::modal::first_bending_frequency(rod) {
        Some(f) => eprintln!(
            "rodshape: the rod's first bending frequency is {f:.3} Hz: the estimate is quasi-static, loads must vary well below it (under {:.3} Hz for 1%)",
            f / 10.0
        ),
        None => eprintln!(
            "rodshape: the rod's first bending frequency is unknown (no linear_density in the rod file's [gravity] or [dynamics])"
        ),
    }
}

/// The daemon's front, start index and whether it is pinned: `--scheme/--segments` as
/// given, else the planner's choice for the budget and `--tip-error` (with the covariance's
/// cost, measured, under `--uncertainty`).
fn start_plan(
    args: &RunArgs,
    rod: &Rod,
    budget_ns: f64,
    uncertainty: Option<&daemon::UncertaintyConfig>,
) -> anyhow::Result<(Vec<Measurement>, usize, bool)> {
    // The covariance's cost differs by scheme and method: measured, and the budget
    // planned for each scheme's.
    let costs = match uncertainty {
        Some(u) => uncertainty_costs(rod, u)?,
        None => Vec::new(),
    };
    if let (Some(scheme), Some(segments)) = (args.scheme, args.segments) {
        let m = Measurement::unmeasured(scheme, segments);
        return Ok((vec![m], 0, true));
    }
    if !(args.tip_error.is_finite() && args.tip_error > 0.0 && args.tip_error < 1.0) {
        bail!(
            "--tip-error {}: must be a tip error in (0, 1) as a fraction of the rod's length",
            args.tip_error
        );
    }
    plan(rod, budget_ns, args.tip_error, &costs, args.error_estimate)
}

/// The daemon's configuration from the flags, the plan's front left to be filled (the
/// default's), for `DaemonConfig::validate` to check: the flags are only put in its
/// units here (`--stats-every 0`: no status line), and `--base-orientation` read.
fn daemon_config(args: &RunArgs, rod: &Rod, budget_ns: f64) -> anyhow::Result<DaemonConfig> {
    // `shown` as the flag has it, `seconds` in the configuration's unit.
    let seconds = |field, flag, shown: f64, seconds: f64| {
        DaemonConfig::seconds(field, seconds).map_err(|e| anyhow::anyhow!("{flag} {shown}: daemon configuration: {e}"))
    };
    Ok(DaemonConfig {
        budget_ns,
        duration: args
            .duration
            .map(|d| seconds("duration", "--duration", d, d))
            .transpose()?,
        stats_every: match args.stats_every {
            0.0 => None,
            s => Some(seconds("stats_every", "--stats-every", s, s)?),
        },
        realtime: args.realtime,
        cpu: args.cpu,
        busy_poll: args.busy_poll,
        ring_seconds: 1.0,
        stop_on_sink_error: args.stop_on_record_error,
        gravity: match &args.base_orientation {
            Some(text) => Some(base_gravity(text, rod)?),
            None => None,
        },
        max_pose_age: seconds(
            "max_pose_age",
            "--max-pose-age-ms",
            args.max_pose_age_ms,
            args.max_pose_age_ms * 1e-3,
        )?,
        max_actuation_age: seconds(
            "max_actuation_age",
            "--max-actuation-age-ms",
            args.max_actuation_age_ms,
            args.max_actuation_age_ms * 1e-3,
        )?,
        actuation_clock: args.actuation_clock.clock(),
        internal: args.internal,
        dynamics: args.dynamics,
        error_estimate: args.error_estimate.then_some(args.tip_error),
        dynamic_error: rod.dynamics().is_some().then_some(args.max_dynamic_error),
        ..DaemonConfig::default()
    })
}

/// `validate`'s error, said with the flag (and the value) it comes from.
fn said_with_flag(e: &ConfigError, args: &RunArgs) -> anyhow::Error {
    let given = match e.field {
        "budget_ns" => args.budget_us.map(|b| format!("--budget-us {b}")),
        "cpu" => args.cpu.map(|c| format!("--cpu {c}")),
        "duration" => args.duration.map(|d| format!("--duration {d}")),
        "stats_every" => Some(format!("--stats-every {}", args.stats_every)),
        "max_pose_age" => Some(format!("--max-pose-age-ms {}", args.max_pose_age_ms)),
        "max_actuation_age" => Some(format!("--max-actuation-age-ms {}", args.max_actuation_age_ms)),
        "gravity" => args
            .base_orientation
            .as_ref()
            .map(|q| format!("--base-orientation {q}")),
        "max_tip_sigma" => args.max_tip_sigma.map(|s| format!("--max-tip-sigma {s}")),
        "dynamic_error" => Some(format!("--max-dynamic-error {}", args.max_dynamic_error)),
        "error_estimate" => Some(format!("--error-estimate with --tip-error {}", args.tip_error)),
        _ => None,
    };
    match given {
        Some(flag) => anyhow::anyhow!("{flag}: daemon configuration: {e}"),
        None => anyhow::anyhow!("daemon configuration: {e}"),
    }
}

/// The sinks that need no network stack: JSON lines on stdout, `--publish`'s datagrams and
/// `--record`'s file (created here, so a refused path fails before the sensor opens).
fn local_sinks(args: &RunArgs, checked: &Checked, clock: Clock) -> anyhow::Result<Vec<Box<dyn Sink>>> {
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    if checked.output == Output::Jsonl {
        sinks.push(Box::new(JsonLines::stdout(clock)));
    }
    if let Some(target) = checked.udp {
        let max_points = checked.config.front.iter().map(|m| m.segments).max().unwrap_or(1) + 1;
        Udp::check_size(max_points).map_err(|e| anyhow::anyhow!("--publish: {e}"))?;
        sinks.push(Box::new(
            Udp::new(target, args.publish_hz, clock).context("--publish: cannot open a UDP socket")?,
        ));
    }
    if let Some(path) = &args.record {
        refuse_inputs(path, args, &checked.sensor)?;
        let (frame, mounting) = super::ros::calibration(args.calib.as_deref(), checked.sensor.mounting())?;
        sinks.push(Box::new(
            Recorder::create_with(
                path,
                &checked.rod.to_toml_string(),
                checked.config.budget_ns,
                clock,
                args.overwrite,
                checked.config.gravity,
            )
            .and_then(|r| r.with_frames(&frame, mounting.base_in_sensor()))
            .context("--record")?
            .with_shapes(args.record_shapes),
        ));
    }
    Ok(sinks)
}

/// The flag Ctrl-C sets to end the run (after the last estimate, with the summary).
fn stop_on_ctrl_c() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Release)).context("cannot install the Ctrl-C handler")?;
    }
    Ok(stop)
}

/// Adds the bridges' sinks to `sinks`: `--ros2`'s publisher, then `--foxglove`'s server.
fn push_bridges(
    sinks: &mut Vec<Box<dyn Sink>>,
    args: &RunArgs,
    ros2: &super::ros::Ros2Args,
    checked: &Checked,
    clock: Clock,
) -> anyhow::Result<()> {
    let sensor = &checked.sensor;
    if args.ros2 {
        let mounting = sensor.mounting();
        sinks.push(Box::new(super::ros::sink(
            ros2,
            args.calib.as_deref(),
            mounting,
            clock,
        )?));
    }
    if let Some(address) = checked.foxglove_address {
        let origins: Vec<String> = args
            .foxglove_allow_origin
            .iter()
            .flat_map(|o| o.split(','))
            .map(|o| o.trim().to_owned())
            .collect();
        let mut sink = super::ros::foxglove(
            super::ros::FoxgloveFlags {
                address,
                hz: args.foxglove_hz,
                allow_origins: &origins,
            },
            &checked.rod,
            &sensor.describe(),
            args.calib.as_deref(),
            sensor.mounting(),
            clock,
        )?;
        // With live actuation the scene shows the tendons and chambers too.
        if let Some(drawing) = live_actuators(checked) {
            sink.draw_actuators(drawing);
        }
        sinks.push(Box::new(sink));
    }
    Ok(())
}

/// `--viewer`'s server, bound now (so a taken port fails the run before the sensor opens).
fn start_viewer(args: &RunArgs, checked: &Checked) -> anyhow::Result<Option<rodshape::viewer::Viewer>> {
    let Some(address) = &checked.viewer_address else {
        return Ok(None);
    };
    let viewer = super::viewer::start(
        address,
        args.viewer_token.clone(),
        &checked.rod,
        &checked.sensor.describe(),
        &checked.config,
    )?;
    Ok(Some(viewer))
}

/// The live stream of the base's orientation of `--base-pose`, opened (said on stderr for UDP).
fn base_pose_stream(
    args: &RunArgs,
    ros2: &super::ros::Ros2Args,
    spec: Option<&BasePoseSpec>,
    mounting: Mounting,
    simulator_sends: bool,
) -> anyhow::Result<Option<BasePoseStream>> {
    Ok(match spec {
        None => None,
        Some(BasePoseSpec::Udp(address, from)) => {
            use rodshape::daemon::base_pose::Sender;
            let sender = match from {
                Some(f) => Sender::Named(*f),
                // The simulator of the run sends them: heard once it is open.
                None if simulator_sends => Sender::Later,
                None => Sender::First,
            };
            let stream = BasePoseStream::udp(*address, sender)?;
            eprintln!(
                "rodshape: reading the base's orientation on {} (stale after {} ms)",
                stream.describe(),
                args.max_pose_age_ms
            );
            Some(stream)
        }
        Some(BasePoseSpec::Ros2(topic)) => Some(super::ros::base_pose(
            ros2,
            topic,
            args.calib.as_deref(),
            mounting,
            args.base_frame.as_deref(),
            &args.world_frame,
        )?),
    })
}

/// The actuators the live views draw: the rod's, when the run reads live actuation.
fn live_actuators(checked: &Checked) -> Option<rodshape::actuator_view::ActuatorDrawing> {
    checked.actuation.as_ref()?;
    rodshape::actuator_view::ActuatorDrawing::of(&checked.rod)
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let ros2 = super::ros::Ros2Args {
        namespace: args.ros2_namespace.clone(),
        hz: args.ros2_hz,
        interface: args.ros2_interface.clone(),
    };
    // A `Type=notify` systemd unit's: the status until the daemon starts, then the daemon's.
    let notify = Notifier::from_env();
    let say = |status: &str| {
        if let Some(n) = &notify {
            let _ = n.status(status);
        }
    };
    say("checking the configuration and planning");
    let checked = check(&args, &ros2)?;
    let clock = Clock::new();
    let mut sinks = local_sinks(&args, &checked, clock)?;
    let stop = stop_on_ctrl_c()?;
    push_bridges(&mut sinks, &args, &ros2, &checked, clock)?;
    let mut viewer = start_viewer(&args, &checked)?;
    if let Some(mut tap) = viewer.as_mut().and_then(|v| v.take_tap()) {
        // With live actuation the page draws the tendons and chambers too.
        if let Some(drawing) = live_actuators(&checked) {
            let points = checked.config.front.iter().map(|m| m.segments).max().unwrap_or(1) + 1;
            tap.draw_actuators(drawing, points);
        }
        sinks.push(Box::new(ViewerSink::new(tap)));
    }
    let simulator_sends = matches!(&checked.sensor, SensorSpec::Sim(scene, _) if scene.base_pose.is_some());
    let poses = base_pose_stream(
        &args,
        &ros2,
        checked.base_pose.as_ref(),
        checked.sensor.mounting(),
        simulator_sends,
    )?;
    let poses = match &checked.base_imu {
        Some((topic, rotation)) => Some(super::ros::base_imu(
            &ros2,
            topic,
            args.imu_frame.as_deref(),
            *rotation,
            poses,
        )?),
        None => poses,
    };
    let actuation = match &checked.actuation {
        None => None,
        Some(source) => {
            let stream = match source {
                ActuationSource::Udp(spec) => ActuationStream::udp(*spec, &checked.rod)?,
                ActuationSource::Ros2(topic) => super::ros::actuation(&ros2, topic, &checked.rod)?,
            };
            eprintln!(
                "rodshape: reading the actuators' values on {} ({} after {} ms)",
                stream.describe(),
                args.actuation_clock.says(),
                args.max_actuation_age_ms
            );
            Some(stream)
        }
    };
    let Checked {
        sensor,
        rod,
        uncertainty,
        wait_for_sensor,
        config,
        ..
    } = checked;
    // A simulated sensor with a tilting base plays the robot too: it publishes the base's
    // orientation to the daemon's UDP stream.
    let mut poses = poses;
    let poses_to = match (&sensor, poses.as_mut()) {
        (SensorSpec::Sim(scene, _), Some(p)) if scene.base_pose.is_some() => p.udp_address().map(|a| (a, p)),
        _ => None,
    };
    let actuation_to = simulator_actuation_to(&sensor, actuation.as_ref());
    let floor = measure_floor(&config, sensor.sample_period());
    say(&format!("opening the {}", sensor.describe()));
    let source = sensor.open(wait_for_sensor, &stop, clock, poses_to, actuation_to)?;
    let summary = daemon::Daemon::new(config)
        .with_sinks(sinks)
        .with_uncertainty(uncertainty)
        .with_base_pose(poses)
        .with_actuation(actuation)
        .with_notify(notify)
        .with_floor(floor)
        .run(&rod, source, stop)
        .map_err(|e| match e {
            daemon::DaemonError::Config(c) => said_with_flag(&c, &args),
            e => e.into(),
        })?;
    if let Some(viewer) = viewer {
        super::viewer::finish(viewer);
    }
    eprintln!("{summary}");
    ending(&args, &summary)
}

/// An actuated scene plays the actuators' controller too: where its setpoints go (the
/// daemon's UDP actuation stream), said when they go nowhere.
fn simulator_actuation_to(sensor: &SensorSpec, actuation: Option<&ActuationStream>) -> Option<std::net::SocketAddr> {
    match (sensor, actuation) {
        (SensorSpec::Sim(scene, name), Some(a)) if scene.actuation.is_some() => {
            if a.udp_address().is_none() {
                eprintln!(
                    "rodshape: note: scene {name} sends its actuators' setpoints over UDP only: with --actuation \
                     ros2: the shapes use the topic's values, not the scene's"
                );
            }
            a.udp_address()
        }
        (SensorSpec::Sim(scene, name), None) if scene.actuation.is_some() => {
            eprintln!(
                "rodshape: note: scene {name} is actuated ([actuation]) but --actuation is not given: the \
                 shapes are the passive rod's (--actuation udp://127.0.0.1:0 hears the simulator's setpoints)"
            );
            None
        }
        _ => None,
    }
}

/// The machine's wake-up floor, measured before the sensor is opened (`wakeup::floor`:
/// 300 ms of loopback datagrams a sample period apart, the receiver set up as the
/// estimating thread will be); said on stderr, `None` when the probe could not run.
fn measure_floor(config: &daemon::DaemonConfig, period: f64) -> Option<daemon::Percentiles> {
    let period = Duration::try_from_secs_f64(period).unwrap_or(Duration::from_millis(1));
    let measured = daemon::wakeup::Measured {
        realtime: config.realtime,
        cpu: config.cpu,
        busy: config.busy_poll,
    };
    match daemon::wakeup::floor(period, measured) {
        Ok(w) => {
            let p = w.latency;
            eprintln!(
                "rodshape: the machine's floor (a datagram's wake-up on loopback, {} ms, the receiver as the \
                 estimating thread): p50 {:.1} p99 {:.1} p99.9 {:.1} max {:.1} us",
                daemon::wakeup::FLOOR_PROBE.as_millis(),
                p.p50 / 1e3,
                p.p99 / 1e3,
                p.p999 / 1e3,
                p.max / 1e3
            );
            Some(p)
        }
        Err(e) => {
            eprintln!("rodshape: note: the machine's floor was not measured ({e})");
            None
        }
    }
}

/// How a run that ended is judged: a bad line of a `--sensor csv:` file (exit 1), a sink's
/// failure under `--stop-on-record-error` (exit 3), no sample at all (exit 2), samples but
/// no estimate (exit 1: a calibration or a scene to fix), else a clean stop (a `csv:`
/// file's end among them).
fn ending(args: &RunArgs, summary: &daemon::Summary) -> anyhow::Result<()> {
    if let Some(SourceEnd::Failed(e)) = &summary.source_end {
        bail!(
            "the run stopped at a bad line of the sensor's file: {e}. The {} rows before it were read; \
             mend the line (or cut the file before it) and run again",
            summary.decoded
        );
    }
    if args.stop_on_record_error
        && let Some(s) = summary.sinks.iter().find(|s| s.error.is_some())
    {
        let error = s.error.as_deref().unwrap_or_default();
        let e = anyhow::anyhow!(
            "the run stopped: the {} failed (--stop-on-record-error): {error}",
            s.name
        );
        return Err(Exit::new(EXIT_RECORD_ERROR, e).into());
    }
    let non_finite = summary.source.faults.non_finite;
    if summary.decoded == 0 && non_finite > 0 {
        bail!(
            "nothing was estimated: every one of the sensor's {non_finite} frames was not finite once mounted \
             (its calibration: [tare], [mounting], [ati] counts per unit; with a simulated sensor, the scene's)"
        );
    }
    if summary.decoded == 0 {
        let e = anyhow::anyhow!(
            "the sensor never delivered a sample in {:.1} s",
            summary.elapsed.as_secs_f64()
        );
        return Err(Exit::new(EXIT_NO_SENSOR, e).into());
    }
    if summary.estimated == 0 {
        bail!(
            "nothing was estimated: of {} samples, {} had a wrench that is not finite, {} a shape that overflowed, \
             {} were shed. A wrench that is never finite is the calibration's ([ati] counts_per_force and \
             counts_per_torque, [tare], [mounting]) or, with a simulated sensor, the scene's",
            summary.decoded,
            summary.rejected_wrench,
            summary.non_finite_shape,
            summary.shed
        );
    }
    Ok(())
}

/// `--uncertainty`'s sources and threshold; `None` without the flag (or `--wrench-sigma`).
fn uncertainty_config(args: &RunArgs, rod: &Rod) -> anyhow::Result<Option<daemon::UncertaintyConfig>> {
    if !args.uncertainty && args.wrench_sigma.is_none() && args.actuation_sigma.is_none() {
        if args.max_tip_sigma.is_some() {
            bail!("--max-tip-sigma needs --uncertainty (or --wrench-sigma)");
        }
        return Ok(None);
    }
    let noise = match &args.calib {
        Some(path) if args.wrench_sigma.is_none() => super::shape::calibration_noise(path)?,
        _ => None,
    };
    let sigma = super::shape::actuation_sigma(rod, args.actuation_sigma.as_ref())?;
    if sigma.is_some() && args.actuation.is_none() {
        bail!("--actuation-sigma needs --actuation (the live values it is the noise of)");
    }
    let sources = rodshape::uncertainty::Sources::gather(args.wrench_sigma, noise, rod).with_actuation_sigma(sigma);
    if sources.is_empty() {
        bail!(
            "--uncertainty: nothing is uncertain: give --wrench-sigma sfx,sfy,sfz,smx,smy,smz, a --calib file with [noise] \
             (rodshape calibrate tare writes it), a rod file with stiffness.covariance (rodshape calibrate stiffness writes it), \
             or with --actuation --actuation-sigma"
        );
    }
    // `UncertaintyConfig::validate` checks the threshold.
    Ok(Some(daemon::UncertaintyConfig {
        sources,
        method: args.uncertainty_method,
        max_tip_sigma: args.max_tip_sigma.unwrap_or(0.05 * rod.length),
    }))
}

/// The time of a sample with its covariance over the shape alone, per scheme, measured
/// on this machine (16 steps, the design wrenches): what the budget is planned with.
fn uncertainty_costs(rod: &Rod, u: &daemon::UncertaintyConfig) -> anyhow::Result<Vec<rodshape::plan::CovarianceCost>> {
    let costs = rodshape::plan::covariance_costs(
        rod,
        &design_wrenches(rod),
        &u.sources,
        u.method,
        16,
        &TimingOptions::QUICK,
    )?;
    let names: Vec<&str> = u.sources.names();
    let listed: Vec<String> = costs
        .iter()
        .map(|c| format!("{} x{:.1}", c.scheme, c.factor()))
        .collect();
    eprintln!(
        "rodshape: uncertainty ({}; {}): measured cost over the shape alone at 16 segments: {}; \
         the budget is planned for it; unobservable above tip_sigma {:.3e} m",
        u.method.name(),
        names.join(" + "),
        listed.join(", "),
        u.max_tip_sigma
    );
    Ok(costs)
}

/// `--record` never writes over a file this run reads, `--overwrite` or not: the rod,
/// calibration and configuration files, and the scene's files (the scene, its rod and
/// its calibration), compared by device and inode.
fn refuse_inputs(record: &Path, args: &RunArgs, sensor: &SensorSpec) -> anyhow::Result<()> {
    let mut inputs = vec![
        ("--rod", args.rod.as_deref()),
        ("--calib", args.calib.as_deref()),
        ("--config", args.config.as_deref()),
    ];
    if let SensorSpec::Sim(scene, _) = sensor {
        inputs.extend(scene.files.iter().map(|p| ("--sensor sim:", Some(p.as_path()))));
    }
    if let SensorSpec::Csv(_, _, path) = sensor {
        inputs.push(("--sensor csv:", Some(path.as_path())));
    }
    super::refuse_input_as_output("--record", record, &inputs)
}

/// `udp://HOST:PORT`, resolved once, here (a name that does not resolve is an error now,
/// not a dropped datagram per sample later).
fn parse_udp(url: &str) -> anyhow::Result<std::net::SocketAddr> {
    use std::net::ToSocketAddrs;
    let rest = url
        .strip_prefix("udp://")
        .with_context(|| format!("--publish {url:?}: expected udp://HOST:PORT"))?;
    if rest.rsplit_once(':').is_none_or(|(_, p)| p.parse::<u16>().is_err()) {
        bail!("--publish {url:?}: expected udp://HOST:PORT (the port is missing or not a number)");
    }
    rest.to_socket_addrs()
        .with_context(|| format!("--publish {url:?}: cannot resolve {rest}"))?
        .next()
        .with_context(|| format!("--publish {url:?}: {rest} resolves to no address"))
}

/// The daemon's start from the planner (`Plan::for_daemon`), said on stderr.
fn plan(
    rod: &Rod,
    budget_ns: f64,
    tip_error: f64,
    costs: &[rodshape::plan::CovarianceCost],
    error_estimates: bool,
) -> anyhow::Result<(Vec<Measurement>, usize, bool)> {
    let t0 = std::time::Instant::now();
    let StartPlan {
        front, choice, start, ..
    } = super::while_slow("planning", || {
        Plan::for_daemon_with(rod, budget_ns, tip_error, costs, error_estimates)
    })
    .context(
        "cannot plan the discretisation for this rod: the planner's design loads (not a sensor's reading) \
         scale with the rod's stiffness and length",
    )?;
    eprintln!(
        "rodshape: planned in {:.2} s: {}/{} (tip error {:.1e} L, p99 {:.0} ns; budget {:.0} ns, safety x{SAFETY})",
        t0.elapsed().as_secs_f64(),
        choice.scheme,
        choice.segments,
        choice.tip_error,
        choice.ns_p99,
        budget_ns
    );
    Ok((front, start, false))
}

/// Gravity in the base frame from `--base-orientation w,x,y,z`: `R^T (0, 0, -9.81)`.
fn base_gravity(text: &str, rod: &Rod) -> anyhow::Result<glam::DVec3> {
    let q = unit_quaternion("--base-orientation", text)?;
    if rod.linear_density().is_none() {
        bail!(
            "--base-orientation: the rod has no mass; add a [gravity] table with linear_density (kg/m) to the rod file"
        );
    }
    let g = rodshape::rod::gravity_in_base(q);
    eprintln!("rodshape: base orientation {text}: gravity in the base frame {g} m/s²");
    Ok(g)
}

/// `flag`'s unit quaternion w,x,y,z (norm 1 within 1e-6; as given, not normalised).
fn unit_quaternion(flag: &str, text: &str) -> anyhow::Result<glam::DQuat> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 4 && v.iter().all(|x| x.is_finite()))
        .with_context(|| format!("{flag} {text:?}: expected four finite numbers w,x,y,z (a unit quaternion)"))?;
    let q = glam::DQuat::from_xyzw(v[1], v[2], v[3], v[0]);
    if (q.length() - 1.0).abs() > 1e-6 {
        bail!(
            "{flag} {text:?}: |q| = {:.9}, a rotation's quaternion has norm 1 (within 1e-6)",
            q.length()
        );
    }
    Ok(q)
}
