//! `--base-pose ros2:/tf`: the base's orientation from ROS 2's transforms
//! (`tf2_msgs/msg/TFMessage` on `/tf`, and the fixed ones on `/tf_static`), into the
//! daemon's base-pose slot ([`crate::daemon::base_pose`]).
//!
//! A robot publishes one hop per transform (world -> base_link -> ... -> tool0 on `/tf`
//! for its moving joints, tool0 -> ft_sensor on `/tf_static` for fixed ones), so the
//! reader keeps the newest rotation of every frame in its parent and composes the chain
//! from the base frame (`--base-frame`, default the calibration's sensor frame, turned to
//! the rod's base by the mounting) up to the world frame (`--world-frame`, default
//! `world`, z up as REP 103 has it). The orientation is offered each time a transform on
//! the chain changes; its time is the oldest stamp of the chain's moving transforms, and
//! its arrival the oldest arrival of theirs, so a moving joint that stops being published
//! makes the samples `stale_gravity`. Read on its own thread (DDS deserialises and
//! allocates there), like the WrenchStamped source.

use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::thread;
use std::time::{Duration, Instant};

use glam::{DMat3, DQuat};
use ros2_client::dds::Subscription;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};

use super::msg::TFMessage;
use super::{Network, Ros2Error};
use crate::daemon::base_pose::{BasePoseStream, PoseInput};

/// `/tf` as tf2 listens: best effort matches tf2's reliable broadcasters too; deep.
const TF: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 100 });

/// `/tf_static` as tf2 listens: reliable and transient local, so the fixed transforms
/// published before rodshape started arrive too.
const TF_STATIC: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::Reliable {
        when_full: WhenFull::Wait(Duration::from_millis(100)),
    })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 100 });

/// Most hops from the base frame up to the world frame.
const MAX_HOPS: usize = 64;

/// Most frames the tree keeps (a robot's has tens to hundreds); a new one past it is not
/// kept, and said (at most every few seconds).
const MAX_FRAMES: usize = 1024;

/// Longest frame name kept, bytes (ROS frame ids are short names).
const MAX_FRAME_NAME: usize = 256;

/// Where the base's orientation is read from ROS 2.
#[derive(Clone, Debug)]
pub struct TfOptions {
    /// Domain and interface.
    pub network: Network,
    /// The topic of the moving transforms (`/tf`); `/tf_static` is read beside it.
    pub topic: String,
    /// The frame whose orientation is taken (the child end of the chain).
    pub frame: String,
    /// The world frame, z up (the parent end of the chain).
    pub world: String,
    /// The rod's base in `frame` (the calibration's sensor-to-base rotation when `frame`
    /// is the sensor's; identity when it is the base itself).
    pub base_in_frame: DMat3,
}

/// One hop: the child's rotation in its parent.
#[derive(Clone, Debug)]
struct Hop {
    parent: String,
    rotation: DQuat,
    stamp: f64,
    arrival: Instant,
    fixed: bool,
}

/// The newest hop of every child frame, composed on demand.
#[derive(Default)]
struct Tree {
    hops: HashMap<String, Hop>,
}

/// The chain's composition from `frame` up to `world`: rotation (world from frame), the
/// oldest stamp and arrival of its moving hops (`None` when every hop is fixed).
type Chain = (DQuat, Option<(f64, Instant)>);

impl Tree {
    fn chain(&self, frame: &str, world: &str) -> Result<Chain, String> {
        let mut rotation = DQuat::IDENTITY;
        let mut oldest: Option<(f64, Instant)> = None;
        let mut at = frame;
        for _ in 0..MAX_HOPS {
            if at == world {
                return Ok((rotation, oldest));
            }
            let Some(hop) = self.hops.get(at) else {
                return Err(format!("no transform of frame {at:?} in its parent yet"));
            };
            rotation = hop.rotation * rotation;
            if !hop.fixed {
                oldest = Some(match oldest {
                    None => (hop.stamp, hop.arrival),
                    Some((s, a)) => (s.min(hop.stamp), a.min(hop.arrival)),
                });
            }
            at = &hop.parent;
        }
        Err(format!(
            "more than {MAX_HOPS} hops from {frame:?} without reaching {world:?} (a loop?)"
        ))
    }
}

/// Waits up to 50 ms for `poll`'s subscriptions to be readable; a failure is said (waiting
/// for `what` on `topic`) and waited out, so that a reader's loop never spins.
pub(super) fn wait_readable(poll: &mut Poll, events: &mut Events, say: &dyn Fn(String), topic: &str, what: &str) {
    if let Err(e) = poll.poll(events, Some(Duration::from_millis(50)))
        && e.kind() != std::io::ErrorKind::Interrupted
    {
        say(format!("{topic}: waiting for {what} failed: {e}"));
        thread::sleep(Duration::from_millis(50));
    }
}

/// Subscribes to `/tf` and `/tf_static` and feeds the base's orientation into a
/// base-pose stream.
pub fn base_pose_stream(options: &TfOptions) -> Result<BasePoseStream, Ros2Error> {
    let (ns, base) = super::split_topic(&options.topic)?;
    let subscribed = TfSubscriptions::new(&options.network, &ns, &base)?;
    let topic = if ns == "/" {
        format!("/{base}")
    } else {
        format!("{ns}/{base}")
    };
    let (stream, input) = BasePoseStream::new(format!(
        "base poses from ROS 2 {topic} (frame {:?} in {:?})",
        options.frame, options.world
    ));
    let reader = TfReader {
        stop: stream.stop_flag(),
        frame: options.frame.clone(),
        world: options.world.clone(),
        base_in_frame: DQuat::from_mat3(&options.base_in_frame).normalize(),
        topic,
        input,
        tree: Tree::default(),
        said_missing: None,
        missing: crate::ratelimit::RateLimited::default(),
        crowded: crate::ratelimit::RateLimited::default(),
        all_fixed: false,
    };
    let thread = thread::Builder::new()
        .name("rodshape-ros2-tf".into())
        .spawn(move || reader.run(subscribed))
        .map_err(|e| Ros2Error::Dds(format!("cannot start the ROS 2 /tf reader thread: {e}")))?;
    Ok(stream.with_thread(thread))
}

/// The subscriptions to the moving and the fixed transforms, with the DDS participant and
/// node they live in (kept alive by the reader thread) and the poll they are registered with.
struct TfSubscriptions {
    context: ros2_client::Context,
    node: ros2_client::Node,
    poll: Poll,
    moving: Subscription<TFMessage>,
    fixed: Subscription<TFMessage>,
}

impl TfSubscriptions {
    /// Joins DDS on `network` and subscribes to `ns`/`base` (the moving transforms) and to
    /// `/tf_static`, each with the QoS tf2 listens with.
    fn new(network: &Network, ns: &str, base: &str) -> Result<Self, Ros2Error> {
        let context = super::context(network)?;
        let mut node = super::node(&context, "/rodshape", "rodshape_base_pose")?;
        let dds = |e: &dyn std::fmt::Debug| Ros2Error::Dds(format!("{e:?}"));
        let ty = || super::type_name("tf2_msgs", "TFMessage");
        let moving = node
            .create_topic(&super::name(ns, base)?, ty(), &TF)
            .map_err(|e| dds(&e))?;
        let fixed = node
            .create_topic(&super::name("/", "tf_static")?, ty(), &TF_STATIC)
            .map_err(|e| dds(&e))?;
        let mut moving: Subscription<TFMessage> = node.create_subscription(&moving, None).map_err(|e| dds(&e))?;
        let mut fixed: Subscription<TFMessage> = node.create_subscription(&fixed, None).map_err(|e| dds(&e))?;
        let poll = Poll::new().map_err(|e| dds(&e))?;
        poll.registry()
            .register(&mut moving, Token(0), Interest::READABLE)
            .map_err(|e| dds(&e))?;
        poll.registry()
            .register(&mut fixed, Token(1), Interest::READABLE)
            .map_err(|e| dds(&e))?;
        Ok(Self {
            context,
            node,
            poll,
            moving,
            fixed,
        })
    }
}

/// The /tf reader thread's state: the tree of the newest hops, and where the chain's
/// orientation goes.
struct TfReader {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// The frame whose orientation is taken, and the world frame.
    frame: String,
    world: String,
    /// The rod's base in `frame`.
    base_in_frame: DQuat,
    topic: String,
    input: PoseInput,
    tree: Tree,
    /// The last reason said for having no chain (said again only when it changes, and
    /// then at most once every few seconds: the frames named come from the input).
    said_missing: Option<String>,
    missing: crate::ratelimit::RateLimited,
    /// Transforms not kept (past [`MAX_FRAMES`] or [`MAX_FRAME_NAME`]), said at most every few seconds.
    crowded: crate::ratelimit::RateLimited,
    /// True when the last chain had fixed hops only.
    all_fixed: bool,
}

impl TfReader {
    /// Takes the transforms as they come until told to stop, and offers the chain's
    /// orientation each time a hop changed (each round for a chain of fixed hops only).
    fn run(mut self, subscribed: TfSubscriptions) {
        let TfSubscriptions {
            context,
            node,
            mut poll,
            mut moving,
            mut fixed,
        } = subscribed;
        let _keep = (context, node);
        let mut events = Events::with_capacity(4);
        while !self.stop.load(Ordering::Acquire) {
            wait_readable(
                &mut poll,
                &mut events,
                &|m| self.input.say(m),
                &self.topic,
                "transforms",
            );
            let mut changed = false;
            for (sub, is_fixed) in [(&mut fixed, true), (&mut moving, false)] {
                changed |= self.take_all(sub, is_fixed);
            }
            // A chain of fixed transforms only never goes stale: offered again each round.
            if !changed && !self.all_fixed {
                continue;
            }
            self.offer_chain();
        }
    }

    /// Takes every message there is on `sub` (the poll is edge-triggered) into the tree;
    /// true when a hop changed. A bad transform is counted when it is the base's own.
    fn take_all(&mut self, sub: &mut Subscription<TFMessage>, is_fixed: bool) -> bool {
        let topic = &self.topic;
        let mut changed = false;
        loop {
            let m = match sub.take() {
                Ok(Some((m, _))) => m,
                Ok(None) => break,
                Err(e) => {
                    self.input.say(format!("{topic}: a TFMessage could not be read: {e:?}"));
                    continue;
                }
            };
            let arrival = Instant::now();
            for t in m.transforms {
                let r = t.transform.rotation;
                let wxyz = [r.w, r.x, r.y, r.z];
                // Checked like a datagram; a bad one is counted when it is the base's own.
                let ours = t.child_frame_id == self.frame;
                match crate::daemon::base_pose::check(t.header.stamp.unix(), wxyz) {
                    Ok(_)
                        if t.child_frame_id.len() > MAX_FRAME_NAME
                            || t.header.frame_id.len() > MAX_FRAME_NAME
                            || (self.tree.hops.len() >= MAX_FRAMES
                                && !self.tree.hops.contains_key(&t.child_frame_id)) =>
                    {
                        if let Some(held) = self.crowded.admit() {
                            self.input.say(format!(
                                "{topic}: a transform of {} in {} not kept: at most {MAX_FRAMES} frames of at most \
                                 {MAX_FRAME_NAME} bytes are{}",
                                crate::ratelimit::echo(&t.child_frame_id),
                                crate::ratelimit::echo(&t.header.frame_id),
                                crate::ratelimit::RateLimited::held_note(held)
                            ));
                        }
                    }
                    Ok((stamp, q)) => {
                        self.tree.hops.insert(
                            t.child_frame_id,
                            Hop {
                                parent: t.header.frame_id,
                                rotation: q,
                                stamp,
                                arrival,
                                fixed: is_fixed,
                            },
                        );
                        changed = true;
                    }
                    Err(e) if ours => self
                        .input
                        .reject_in(&format!("{topic}: the transform of {:?}", t.child_frame_id), &e),
                    Err(_) => {}
                }
            }
        }
        changed
    }

    /// Offers the chain's orientation from the frame up to the world, turned to the rod's
    /// base; says why there is none (once per reason).
    fn offer_chain(&mut self) {
        match self.tree.chain(&self.frame, &self.world) {
            Ok((rotation, oldest)) => {
                self.said_missing = None;
                self.all_fixed = oldest.is_none();
                let (stamp, arrival) = oldest.unwrap_or((0.0, Instant::now()));
                let q = rotation * self.base_in_frame;
                self.input.offer(stamp, [q.w, q.x, q.y, q.z], [0.0; 3], arrival);
            }
            Err(why) => {
                self.all_fixed = false;
                if self.said_missing.as_deref() != Some(why.as_str()) && self.missing.admit().is_some() {
                    let why = crate::ratelimit::cut(why, 4 * crate::ratelimit::MAX_ECHO);
                    let (topic, frame, world) = (&self.topic, &self.frame, &self.world);
                    self.input
                        .say(format!("{topic}: no orientation of {frame:?} in {world:?} yet: {why}"));
                    self.said_missing = Some(why);
                }
            }
        }
    }
}
