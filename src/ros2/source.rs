//! `--sensor ros2:/TOPIC`: a `geometry_msgs/msg/WrenchStamped` subscription as a source.
//!
//! A reader thread takes each message from DDS (which deserialises, and so
//! allocates), checks its frame, mounts it and hands the sample through a bounded
//! lock-free ring to the estimating thread, which waits on the ring (parked, woken
//! by the reader) and so still allocates nothing.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use ros2_client::dds::Subscription;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::{Durability, History, QosProfile, Reliability};

use super::msg::WrenchStamped;
use super::{Network, Ros2Error};
use crate::daemon::source::{Log, Source, SourceCounters};
use crate::output::Clock;
use crate::sensor::mounting::Mounting;
use crate::sensor::{SensorStatus, SensorWrench, WrenchSample};

/// Best effort (it matches both reliable and best-effort publishers, as ROS 2's
/// QoS rules go), volatile, and a deep history so that a burst waits in DDS rather
/// than being replaced before the reader thread takes it.
pub const SUBSCRIPTION: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 4096 });

/// Samples waiting between the reader thread and the estimating thread.
const RING: usize = 1 << 16;

#[derive(Default)]
struct Counts {
    received: AtomicU64,
    wrong_frame: AtomicU64,
    ring_full: AtomicU64,
    unstamped: AtomicU64,
    bytes: AtomicU64,
}

/// Wrench samples from a ROS 2 topic (see the module documentation).
pub struct Ros2Source {
    ring: Arc<ArrayQueue<WrenchSample>>,
    messages: Arc<ArrayQueue<String>>,
    counts: Arc<Counts>,
    stop: Arc<AtomicBool>,
    consumer: Arc<std::sync::OnceLock<thread::Thread>>,
    reader: Option<JoinHandle<()>>,
    next_sequence: u64,
    topic: String,
    period: f64,
}

impl Ros2Source {
    /// Subscribes to `topic` (a ROS 2 name, `/bota/wrench`) on `network`; every
    /// message whose `header.frame_id` is `frame` (the calibration's sensor frame)
    /// becomes a sample: its wrench through `mounting`, its stamp (Unix time, mapped
    /// through `clock`) as the host time. `period` is the rate to plan for, s.
    pub fn open(
        topic: &str,
        network: &Network,
        frame: &str,
        mounting: Mounting,
        clock: Clock,
        period: f64,
    ) -> Result<Self, Ros2Error> {
        let (ns, base) = super::split_topic(topic)?;
        let subscribed = Subscribed::new(network, &ns, &base)?;
        let ring = Arc::new(ArrayQueue::new(RING));
        let messages = Arc::new(ArrayQueue::new(64));
        let counts = Arc::new(Counts::default());
        let stop = Arc::new(AtomicBool::new(false));
        let consumer: Arc<std::sync::OnceLock<thread::Thread>> = Arc::default();
        let full = if ns == "/" {
            format!("/{base}")
        } else {
            format!("{ns}/{base}")
        };
        let reader = {
            let reader = Reader {
                ring: Arc::clone(&ring),
                messages: Arc::clone(&messages),
                counts: Arc::clone(&counts),
                stop: Arc::clone(&stop),
                consumer: Arc::clone(&consumer),
                frame: frame.to_owned(),
                topic: full.clone(),
                mounting,
                clock,
            };
            thread::Builder::new()
                .name("rodshape-ros2-in".into())
                .spawn(move || reader.run(subscribed))
                .map_err(|e| Ros2Error::Dds(format!("cannot start the ROS 2 reader thread: {e}")))?
        };
        Ok(Self {
            ring,
            messages,
            counts,
            stop,
            consumer,
            reader: Some(reader),
            next_sequence: 0,
            topic: full,
            period,
        })
    }

    fn counters_now(&self) -> SourceCounters {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let mut c = SourceCounters::default();
        c.faults.frames = load(&self.counts.received) - load(&self.counts.wrong_frame);
        c.faults.bytes_received = load(&self.counts.bytes);
        // Samples lost because the ring was full (messages in another frame are not
        // samples: they are said in the log and at the end, see `finish`).
        c.faults.lost_samples = load(&self.counts.ring_full);
        c
    }

    /// Messages received in another frame than the calibration's (not used).
    pub fn wrong_frame(&self) -> u64 {
        self.counts.wrong_frame.load(Ordering::Relaxed)
    }
}

/// The subscription to the topic, with the DDS participant and node it lives in (kept
/// alive by the reader thread) and the poll it is registered with.
struct Subscribed {
    context: ros2_client::Context,
    node: ros2_client::Node,
    poll: Poll,
    subscription: Subscription<WrenchStamped>,
}

impl Subscribed {
    /// Joins DDS on `network` and subscribes to `ns`/`base` with [`SUBSCRIPTION`]'s QoS.
    fn new(network: &Network, ns: &str, base: &str) -> Result<Self, Ros2Error> {
        let context = super::context(network)?;
        let mut node = super::node(&context, "/rodshape", "rodshape_source")?;
        let dds = |e: &dyn std::fmt::Debug| Ros2Error::Dds(format!("{e:?}"));
        let t = node
            .create_topic(
                &super::name(ns, base)?,
                super::type_name("geometry_msgs", "WrenchStamped"),
                &SUBSCRIPTION,
            )
            .map_err(|e| dds(&e))?;
        let subscription: Subscription<WrenchStamped> = node.create_subscription(&t, None).map_err(|e| dds(&e))?;
        let poll = Poll::new().map_err(|e| dds(&e))?;
        let mut subscription = subscription;
        poll.registry()
            .register(&mut subscription, Token(0), Interest::READABLE)
            .map_err(|e| dds(&e))?;
        Ok(Self {
            context,
            node,
            poll,
            subscription,
        })
    }
}

/// The reader thread's state: what it hands samples and messages to, and how it makes
/// a message a sample.
struct Reader {
    ring: Arc<ArrayQueue<WrenchSample>>,
    messages: Arc<ArrayQueue<String>>,
    counts: Arc<Counts>,
    stop: Arc<AtomicBool>,
    consumer: Arc<std::sync::OnceLock<thread::Thread>>,
    /// The calibration's sensor frame: a message in another is not used.
    frame: String,
    topic: String,
    mounting: Mounting,
    clock: Clock,
}

impl Reader {
    /// Takes the messages as they come until told to stop, waking the estimating thread
    /// after each batch.
    fn run(self, subscribed: Subscribed) {
        let Subscribed {
            context,
            node,
            mut poll,
            mut subscription,
        } = subscribed;
        let _keep = (context, node);
        let mut events = Events::with_capacity(4);
        let mut wrong = crate::ratelimit::RateLimited::default();
        while !self.stop.load(Ordering::Acquire) {
            if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(50))) {
                if e.kind() != std::io::ErrorKind::Interrupted {
                    self.say(format!("{}: waiting for messages failed: {e}", self.topic));
                    thread::sleep(Duration::from_millis(50));
                }
            }
            let any = self.take_all(&mut subscription, &mut wrong);
            if any && let Some(t) = self.consumer.get() {
                t.unpark();
            }
        }
    }

    /// Hands a message on to `poll`'s log (the oldest one goes when it is full).
    fn say(&self, m: String) {
        self.messages.force_push(m);
    }

    /// Takes everything there is (the poll is edge-triggered) into the ring; `wrong` limits
    /// how often a message in another frame is said. True when any sample was handed on.
    fn take_all(
        &self,
        subscription: &mut Subscription<WrenchStamped>,
        wrong: &mut crate::ratelimit::RateLimited,
    ) -> bool {
        let mut any = false;
        loop {
            let (m, _info) = match subscription.take() {
                Ok(Some(x)) => x,
                Ok(None) => break,
                Err(e) => {
                    self.say(format!("{}: a message could not be read: {e:?}", self.topic));
                    continue;
                }
            };
            let read_time = Instant::now();
            self.counts.received.fetch_add(1, Ordering::Relaxed);
            if m.header.frame_id != self.frame {
                self.wrong_frame(&m, wrong);
                continue;
            }
            let sample = self.sample(&m, read_time);
            self.counts
                .bytes
                .fetch_add(96 + m.header.frame_id.len() as u64, Ordering::Relaxed);
            if self.ring.push(sample).is_err() {
                self.counts.ring_full.fetch_add(1, Ordering::Relaxed);
            }
            any = true;
        }
        any
    }

    /// Counts a message in another frame than the calibration's, and says so: the first,
    /// then at most once every few seconds with the count ([`crate::ratelimit`]; nothing
    /// kept per frame, the frame's name cut to a few dozen characters).
    fn wrong_frame(&self, m: &WrenchStamped, wrong: &mut crate::ratelimit::RateLimited) {
        let (topic, frame) = (&self.topic, &self.frame);
        let n = self.counts.wrong_frame.fetch_add(1, Ordering::Relaxed) + 1;
        if let Some(held) = wrong.admit() {
            let theirs = crate::ratelimit::echo(&m.header.frame_id);
            self.say(format!(
                "{topic}: a WrenchStamped in frame {theirs}, but the calibration's sensor frame \
                 is {frame:?}: not used ({n} so far{}). Set `frame` under [mounting] in the \
                 calibration file to that frame if it is the sensor, with its rotation and offset",
                crate::ratelimit::RateLimited::held_note(held)
            ));
        }
    }

    /// The message as a sample: its wrench mounted, its host time its stamp (no later than
    /// its arrival), or its arrival when the stamp cannot be placed (said once).
    fn sample(&self, m: &WrenchStamped, read_time: Instant) -> WrenchSample {
        let unix = m.header.stamp.unix();
        let host_time = match self.clock.instant(unix) {
            Some(t) if m.header.stamp != super::msg::Time::default() => t.min(read_time),
            _ => {
                if self.counts.unstamped.fetch_add(1, Ordering::Relaxed) == 0 {
                    self.say(format!(
                        "{}: a message stamped {}.{:09} s, which the host clock cannot \
                         place: using its arrival time (and for any other such message)",
                        self.topic, m.header.stamp.sec, m.header.stamp.nanosec
                    ));
                }
                read_time
            }
        };
        let w = &m.wrench;
        let reading = SensorWrench::from_array([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]);
        WrenchSample {
            host_time,
            read_time,
            sensor_time_us: None,
            wrench: self.mounting.apply(&reading),
            status: SensorStatus(0),
            sequence: 0,
        }
    }
}

impl Source for Ros2Source {
    fn poll(&mut self, timeout: Duration, out: &mut Vec<WrenchSample>, log: &Log) -> usize {
        let _ = self.consumer.set(thread::current());
        while let Some(m) = self.messages.pop() {
            log.force_push(m);
        }
        let deadline = Instant::now() + timeout;
        let before = out.len();
        loop {
            while out.len() < out.capacity() {
                let Some(mut s) = self.ring.pop() else { break };
                s.sequence = self.next_sequence;
                self.next_sequence += 1;
                out.push(s);
            }
            let now = Instant::now();
            if out.len() > before || now >= deadline || out.len() == out.capacity() {
                return out.len() - before;
            }
            thread::park_timeout(deadline - now);
        }
    }

    fn counters(&self) -> SourceCounters {
        self.counters_now()
    }

    fn finish(&mut self) -> SourceCounters {
        self.stop.store(true, Ordering::Release);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let mut c = self.counters_now();
        // Samples the reader handed on that were never taken.
        c.skipped = self.ring.len() as u64;
        if self.wrong_frame() > 0 {
            log::warn!(
                "{}: {} messages in another frame than the calibration's were not used",
                self.topic,
                self.wrong_frame()
            );
        }
        c
    }

    fn sample_period(&self) -> f64 {
        self.period
    }

    fn describe(&self) -> String {
        format!("ROS 2 topic {} (geometry_msgs/msg/WrenchStamped)", self.topic)
    }
}

impl Drop for Ros2Source {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}
