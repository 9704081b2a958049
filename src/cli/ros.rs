//! `rodshape run --ros2`, `--sensor ros2:/TOPIC` and `--foxglove`: building the sinks and
//! the source from the flags and the calibration file.

use std::net::SocketAddr;
use std::path::Path;

use anyhow::{Context as _, bail};
use rodshape::Rod;
use rodshape::daemon::source::Source;
use rodshape::foxglove::{FoxgloveOptions, FoxgloveSink};
use rodshape::output::Clock;
use rodshape::ros2::{self, Network, Ros2Sink, Ros2SinkOptions, Ros2Source};
use rodshape::sensor::mounting::{Calibration, DEFAULT_SENSOR_FRAME, Mounting};

/// The ROS 2 flags of `rodshape run`.
pub struct Ros2Args {
    pub namespace: String,
    pub hz: Option<f64>,
    pub interface: Option<String>,
}

impl Ros2Args {
    fn network(&self) -> anyhow::Result<Network> {
        let network = Network {
            domain_id: ros2::domain_id_from_env()?,
            interface: self.interface.clone(),
        };
        if let Some(i) = &network.interface {
            // Fails now, naming the interfaces there are, rather than in the DDS participant.
            ros2::interface_addresses(i)?;
        }
        Ok(network)
    }
}

/// The calibration's sensor frame and mounting (the default frame and `fallback` without a file).
pub fn calibration(calib: Option<&Path>, fallback: Mounting) -> anyhow::Result<(String, Mounting)> {
    let Some(path) = calib else {
        return Ok((DEFAULT_SENSOR_FRAME.to_owned(), fallback));
    };
    let c = Calibration::from_file(path).with_context(|| format!("calibration {}", path.display()))?;
    let m = Mounting::from_calibration(&c)?;
    Ok((c.mounting.frame, m))
}

/// `--sensor ros2:/TOPIC[@HZ]`, to open once the plan is made.
pub struct Ros2Spec {
    topic: String,
    network: Network,
    frame: String,
    pub mounting: Mounting,
    pub period: f64,
}

/// Slowest rate `--sensor ros2:/TOPIC@HZ` takes, Hz.
const MIN_TOPIC_HZ: f64 = 0.1;
/// Fastest rate `--sensor ros2:/TOPIC@HZ` takes, Hz (an ATI sensor streams at 7 kHz).
const MAX_TOPIC_HZ: f64 = 20_000.0;

impl Ros2Spec {
    pub fn parse(spec: &str, rest: &str, calib: Option<&Path>, args: &Ros2Args) -> anyhow::Result<Self> {
        let (topic, hz) = match rest.rsplit_once('@') {
            Some((topic, hz)) => {
                let hz: f64 = hz
                    .parse()
                    .ok()
                    .filter(|h: &f64| h.is_finite() && *h > 0.0)
                    .with_context(|| format!("--sensor {spec:?}: the rate {hz:?} is not a positive number of Hz"))?;
                if !(MIN_TOPIC_HZ..=MAX_TOPIC_HZ).contains(&hz) {
                    bail!(
                        "--sensor {spec:?}: a rate of {hz} Hz is outside {MIN_TOPIC_HZ} to {MAX_TOPIC_HZ} Hz, \
                         the rates a force/torque topic is published at (each sample's budget is its period: \
                         {hz} Hz would give {:.3e} s)",
                        1.0 / hz
                    );
                }
                (topic, hz)
            }
            None => (rest, 1000.0),
        };
        ros2::split_topic(topic).with_context(|| format!("--sensor {spec:?}"))?;
        let (frame, mounting) = calibration(calib, Mounting::IDENTITY)?;
        Ok(Self {
            topic: topic.to_owned(),
            network: args.network()?,
            frame,
            mounting,
            period: 1.0 / hz,
        })
    }

    pub fn open(self, clock: Clock) -> anyhow::Result<Box<dyn Source>> {
        let source = Ros2Source::open(
            &self.topic,
            &self.network,
            &self.frame,
            self.mounting,
            clock,
            self.period,
        )?;
        eprintln!(
            "rodshape: subscribed to {} (geometry_msgs/msg/WrenchStamped, frame {:?}) on ROS 2 domain {}",
            self.topic, self.frame, self.network.domain_id
        );
        Ok(Box::new(source))
    }

    pub fn describe(&self) -> String {
        format!("ROS 2 topic {}", self.topic)
    }
}

/// The ROS 2 sink of `--ros2`.
pub fn sink(args: &Ros2Args, calib: Option<&Path>, mounting: Mounting, clock: Clock) -> anyhow::Result<Ros2Sink> {
    if let Some(hz) = args.hz
        && !(hz.is_finite() && hz > 0.0)
    {
        bail!("--ros2-hz {hz}: must be a positive number of messages a second");
    }
    let (frame, mounting) = calibration(calib, mounting)?;
    let options = Ros2SinkOptions {
        network: args.network()?,
        namespace: ros2::normalise_namespace(&args.namespace).context("--ros2-namespace")?,
        parent_frame: frame,
        base_in_parent: mounting.base_in_sensor(),
        max_rate_hz: args.hz,
    };
    let sink = Ros2Sink::new(&options, clock).context("--ros2")?;
    let ns = if options.namespace == "/" {
        ""
    } else {
        options.namespace.as_str()
    };
    eprintln!(
        "rodshape: ROS 2 on domain {}: {ns}/shape, {ns}/tip, {ns}/wrench, /tf_static ({} -> base)",
        options.network.domain_id, options.parent_frame
    );
    Ok(sink)
}

/// The address of `--foxglove ADDR` (checked before the planner runs).
pub fn foxglove_address(address: &str) -> anyhow::Result<SocketAddr> {
    address
        .parse()
        .with_context(|| format!("--foxglove {address:?}: expected IP:PORT, e.g. 127.0.0.1:8765"))
}

/// `--foxglove ADDR`, `--foxglove-hz` and `--foxglove-allow-origin`.
pub struct FoxgloveFlags<'a> {
    /// Where to listen.
    pub address: SocketAddr,
    /// Messages a second per topic at most.
    pub hz: f64,
    /// Origins of browser pages let in besides the Foxglove app's.
    pub allow_origins: &'a [String],
}

/// The Foxglove sink of `--foxglove ADDR`.
pub fn foxglove(
    flags: FoxgloveFlags<'_>,
    rod: &Rod,
    source: &str,
    calib: Option<&Path>,
    mounting: Mounting,
    clock: Clock,
) -> anyhow::Result<FoxgloveSink> {
    let (frame, mounting) = calibration(calib, mounting)?;
    let sink = FoxgloveSink::start(
        FoxgloveOptions {
            address: flags.address,
            parent_frame: frame,
            base_in_parent: mounting.base_in_sensor(),
            rod_length: rod.length,
            max_rate_hz: flags.hz,
            name: format!("rodshape: {source}"),
            allow_origins: flags.allow_origins.to_vec(),
        },
        clock,
    )?;
    let bound = sink.address();
    if !bound.ip().is_loopback() {
        eprintln!(
            "rodshape: warning: the Foxglove server is reachable from other machines on {bound} (no authentication)"
        );
    }
    eprintln!(
        "rodshape: Foxglove WebSocket on ws://{bound} (Foxglove app: Open connection, Foxglove WebSocket; \
         at most {} clients at once, {} from one address)",
        rodshape::foxglove::MAX_CLIENTS,
        rodshape::foxglove::MAX_CLIENTS_PER_ADDRESS
    );
    Ok(sink)
}

/// `--base-pose ros2:/TOPIC`: the base's orientation from the transforms of `topic` (and
/// `/tf_static`), the chain from `world` down to `frame` (default: the calibration's sensor
/// frame, turned to the rod's base by the mounting; `base`: the rod's base itself).
pub fn base_pose(
    args: &Ros2Args,
    topic: &str,
    calib: Option<&Path>,
    mounting: Mounting,
    frame: Option<&str>,
    world: &str,
) -> anyhow::Result<rodshape::daemon::base_pose::BasePoseStream> {
    ros2::split_topic(topic).with_context(|| format!("--base-pose ros2:{topic}"))?;
    let (sensor_frame, mounting) = calibration(calib, mounting)?;
    let frame = frame.unwrap_or(&sensor_frame).to_owned();
    // The rod's base in `frame`: the mounting's rotation when it is the sensor's frame.
    let base_in_frame = if frame == ros2::BASE_FRAME {
        glam::DMat3::IDENTITY
    } else if frame == sensor_frame {
        mounting.base_in_sensor().0
    } else {
        bail!(
            "--base-frame {frame:?}: the rod's base is known in the calibration's sensor frame {sensor_frame:?} \
             (its [mounting]) or as {:?} itself; give one of them (a robot's tf tree reaches either \
             through /tf_static)",
            ros2::BASE_FRAME
        );
    };
    let options = ros2::TfOptions {
        network: args.network()?,
        topic: topic.to_owned(),
        frame,
        world: world.to_owned(),
        base_in_frame,
    };
    let stream = ros2::base_pose_stream(&options).context("--base-pose")?;
    eprintln!(
        "rodshape: reading the base's orientation from ROS 2 {topic} and /tf_static: frame {:?} in {:?}, domain {}",
        options.frame, options.world, options.network.domain_id
    );
    Ok(stream)
}

/// `--actuation ros2:/TOPIC`: the actuators' values of `rod` from the joint states of `topic`.
pub fn actuation(
    args: &Ros2Args,
    topic: &str,
    rod: &rodshape::Rod,
) -> anyhow::Result<rodshape::daemon::actuation::ActuationStream> {
    let network = args.network()?;
    let stream = ros2::actuation_stream(&network, topic, rod).context("--actuation")?;
    eprintln!(
        "rodshape: the actuators' values are the efforts of the joints named {} in ROS 2 {topic}, domain {}",
        (0..rod.actuators.len())
            .map(|i| rod.actuator_name(i))
            .collect::<Vec<_>>()
            .join(", "),
        network.domain_id
    );
    Ok(stream)
}

/// `--base-imu ros2:/TOPIC`: the base's apparent gravity from an IMU on it at `rotation`
/// (`v_base = R v_imu`), in frame `frame` (default: the first used reading's), beside the
/// orientation stream `poses` when there is one (the IMU's reading wins).
pub fn base_imu(
    args: &Ros2Args,
    topic: &str,
    frame: Option<&str>,
    rotation: glam::DQuat,
    poses: Option<rodshape::daemon::base_pose::BasePoseStream>,
) -> anyhow::Result<rodshape::daemon::base_pose::BasePoseStream> {
    ros2::split_topic(topic).with_context(|| format!("--base-imu ros2:{topic}"))?;
    let options = ros2::ImuOptions {
        network: args.network()?,
        topic: topic.to_owned(),
        frame: frame.map(str::to_owned),
        imu_in_base: rotation,
    };
    let beside = poses.is_some();
    let stream = ros2::base_imu_stream(&options, poses).context("--base-imu")?;
    eprintln!(
        "rodshape: reading the base's apparent gravity from the IMU on ROS 2 {topic} (frame {}, on the base at \
         [{}, {}, {}, {}] w,x,y,z), domain {}{}",
        frame.map_or_else(|| "the first used reading's".to_owned(), |f| format!("{f:?}")),
        rotation.w,
        rotation.x,
        rotation.y,
        rotation.z,
        options.network.domain_id,
        if beside {
            "; its readings win over the base pose's, which is used until the first"
        } else {
            ""
        }
    );
    Ok(stream)
}
