//! The actuation values the estimating thread holds (`run --actuation`): what the reader
//! thread took, in order, and which of them a sample is estimated with.
//!
//! - `--actuation-clock arrival` (the default): the newest taken, whatever its `t`.
//! - `--actuation-clock sensor`: the values' `t` is on the sensor's clock (the seconds its
//!   timestamps count, as a Bota's µs counter / 1e6), and each value holds from its `t`
//!   until the next one's. A sample is estimated with the values in effect at its own
//!   timestamp: a sender may send them ahead (a controller streaming its setpoints before
//!   their instants), and a sample that comes late, after the next values arrived, still
//!   gets its own instant's. The values taken are kept from the one in effect on, up to
//!   [`HISTORY`] of them.
//!
//! The reader hands each value to a bounded lock-free queue ([`QUEUE`] long: when the
//! estimating thread falls that far behind, the oldest are dropped); each carries its
//! number among those the reader took, so a value lost between two taken is known: a
//! sample that falls after a gap is not sure of its values, and is flagged
//! `stale_actuation`, as one with none in effect (before the first) or whose values are
//! older than `--max-actuation-age-ms` on the sensor's clock.
//!
//! Nothing here waits or allocates once made: the queue and the history are made with
//! their room.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

use crossbeam_queue::ArrayQueue;

use crate::rod::MAX_ACTUATORS;
use crate::sensor::csv::sensor_time_us;

/// Values the reader may hand on before the estimating thread takes them.
pub const QUEUE: usize = 256;
/// Values the estimating thread keeps (sensor clock): from the one in effect to the newest,
/// so a second of setpoints ahead at 1 kHz.
pub const HISTORY: usize = 1024;

/// Which of the values taken a sample is estimated with (`--actuation-clock`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ActuationClock {
    /// The newest taken; stale by how long ago it arrived.
    #[default]
    Arrival,
    /// Those in effect at the sample's own timestamp, the values' `t` on the sensor's
    /// clock; stale by their age on that clock.
    Sensor,
}

/// One set of values, as the reader took it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Setpoint {
    /// The sender's time, s.
    pub t: f64,
    /// `t` as a sensor's µs counter (wrapping at 2³²).
    pub t_us: u32,
    /// When it arrived on this host.
    pub arrival: Instant,
    /// Its number among the values the reader took, from 0.
    pub number: u64,
    /// One per actuator in file order, the rest 0.
    pub values: [f64; MAX_ACTUATORS],
}

impl Setpoint {
    /// Values of time `t` arrived at `arrival`, the reader's `number`-th.
    pub fn new(t: f64, arrival: Instant, number: u64, values: &[f64]) -> Self {
        let mut v = [0.0; MAX_ACTUATORS];
        v[..values.len()].copy_from_slice(values);
        Self {
            t,
            t_us: sensor_time_us(t),
            arrival,
            number,
            values: v,
        }
    }

    /// Seconds from this setpoint's `t` to a sample's timestamp `us` (negative: it is
    /// ahead of the sample), taken within ±35 minutes of each other (µs counters wrap).
    pub fn age_at(&self, us: u32) -> f64 {
        us.wrapping_sub(self.t_us) as i32 as f64 * 1e-6
    }
}

/// The values a sample is estimated with on the sensor's clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InEffect<'a> {
    /// The setpoint whose values hold at the sample's timestamp.
    pub setpoint: &'a Setpoint,
    /// Seconds from its `t` to the sample's timestamp (0 or more).
    pub age: f64,
    /// Whether a value the reader took was lost between it and the next one kept: the one
    /// in effect may be a lost one.
    pub unsure: bool,
}

/// The reader's end: hands values on (never waits; the oldest not taken dropped when full).
#[derive(Clone, Debug)]
pub struct SetpointSender {
    queue: Arc<ArrayQueue<Setpoint>>,
}

impl SetpointSender {
    /// Hands `setpoint` on.
    pub fn send(&self, setpoint: Setpoint) {
        self.queue.force_push(setpoint);
    }
}

/// The estimating thread's end: the values taken, in order.
#[derive(Debug)]
pub struct Setpoints {
    queue: Arc<ArrayQueue<Setpoint>>,
    history: VecDeque<Setpoint>,
}

/// A queue between the reader and the estimating thread: its two ends.
pub fn setpoint_queue() -> (SetpointSender, Setpoints) {
    let queue = Arc::new(ArrayQueue::new(QUEUE));
    (
        SetpointSender {
            queue: Arc::clone(&queue),
        },
        Setpoints {
            queue,
            history: VecDeque::with_capacity(HISTORY),
        },
    )
}

impl Setpoints {
    /// The newest values taken (`--actuation-clock arrival`); only it is kept.
    pub fn newest(&mut self) -> Option<&Setpoint> {
        while let Some(s) = self.queue.pop() {
            self.history.clear();
            self.history.push_back(s);
        }
        self.history.back()
    }

    /// The values in effect at a sample's timestamp `us` on the sensor's clock
    /// (`--actuation-clock sensor`): the newest whose `t` is not after it, or `None` when
    /// every value kept is ahead of it (none yet, or the sample is before the first). The
    /// ones before it are let go.
    pub fn in_effect_at(&mut self, us: u32) -> Option<InEffect<'_>> {
        loop {
            // Takes what the history has room for (a full one leaves the rest queued: the
            // queue drops its oldest if it fills, a gap the numbers then show).
            while self.history.len() < HISTORY
                && let Some(s) = self.queue.pop()
            {
                self.take(s);
            }
            let at = self.history.iter().rposition(|s| s.age_at(us) >= 0.0)?;
            self.history.drain(..at);
            // Room was made: what is still queued may be in effect.
            if at == 0 || self.queue.is_empty() {
                break;
            }
        }
        let setpoint = &self.history[0];
        let unsure = self
            .history
            .get(1)
            .is_some_and(|next| next.number != setpoint.number + 1);
        Some(InEffect {
            setpoint,
            age: setpoint.age_at(us),
            unsure,
        })
    }

    /// Keeps `s` after the others; a sender whose time went back (it started anew, after
    /// a silence: the reader took it) starts the history anew.
    fn take(&mut self, s: Setpoint) {
        if self.history.back().is_some_and(|last| s.t < last.t) {
            self.history.clear();
        }
        self.history.push_back(s);
    }

    /// Values kept (the tests' view of the memory held).
    #[cfg(test)]
    fn kept(&self) -> usize {
        self.history.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(t: f64, number: u64, value: f64) -> Setpoint {
        Setpoint::new(t, Instant::now(), number, &[value, 2.0 * value])
    }

    fn us(t: f64) -> u32 {
        sensor_time_us(t)
    }

    /// Each sample gets the values in effect at its own timestamp, whatever has arrived
    /// since: sent ahead, or the sample late.
    #[test]
    fn a_sample_gets_the_values_of_its_own_instant() {
        let (tx, mut rx) = setpoint_queue();
        assert!(rx.in_effect_at(us(0.0)).is_none());
        for k in 0..10 {
            tx.send(point(0.01 * k as f64, k, k as f64));
        }
        // Before the first value's instant: none in effect, none let go.
        assert!(rx.in_effect_at(us(-0.001)).is_none());
        assert_eq!(rx.kept(), 10);
        let e = rx.in_effect_at(us(0.0345)).unwrap();
        assert_eq!((e.setpoint.values[..2].to_vec(), e.unsure), (vec![3.0, 6.0], false));
        assert!((e.age - 0.0045).abs() < 1e-9, "{}", e.age);
        // On the instant itself, the new value holds.
        assert_eq!(rx.in_effect_at(us(0.04)).unwrap().setpoint.number, 4);
        assert_eq!(rx.kept(), 6);
        // Past the newest: the newest, its age growing.
        let e = rx.in_effect_at(us(0.5)).unwrap();
        assert_eq!(e.setpoint.number, 9);
        assert!((e.age - 0.41).abs() < 1e-9);
        assert_eq!(rx.kept(), 1);
    }

    /// A value lost between two kept (the queue full) makes the samples after the first
    /// unsure of theirs; and the counters wrap as a sensor's do.
    #[test]
    fn a_gap_is_unsure_and_the_clock_wraps() {
        let (tx, mut rx) = setpoint_queue();
        let wrap = 4294.967296;
        tx.send(point(wrap - 0.002, 0, 1.0));
        tx.send(point(wrap + 0.001, 2, 2.0));
        let e = rx.in_effect_at(us(wrap - 0.001)).unwrap();
        assert_eq!((e.setpoint.number, e.unsure), (0, true));
        let e = rx.in_effect_at(us(wrap + 0.0015)).unwrap();
        assert_eq!((e.setpoint.number, e.unsure), (2, false));
        assert!((e.age - 0.0005).abs() < 1e-9, "{}", e.age);
    }

    /// The queue drops its oldest when full; the history holds at most [`HISTORY`] and
    /// takes the rest as the samples move on; a sender that started anew starts it anew.
    #[test]
    fn memory_is_bounded_whatever_is_sent() {
        let (tx, mut rx) = setpoint_queue();
        for k in 0..(QUEUE as u64 + 10) {
            tx.send(point(k as f64 * 1e-3, k, 0.0));
        }
        // The first ten were dropped: the first kept is number 10, ahead of t = 5 ms.
        assert!(rx.in_effect_at(us(0.005)).is_none());
        assert_eq!(rx.in_effect_at(us(0.0105)).unwrap().setpoint.number, 10);
        let (tx, mut rx) = setpoint_queue();
        let mut sent = 0;
        for round in 0..8 {
            for _ in 0..QUEUE {
                tx.send(point(sent as f64 * 1e-3, sent, 0.0));
                sent += 1;
            }
            rx.in_effect_at(us(-1.0));
            assert!(rx.kept() <= HISTORY, "round {round}: {}", rx.kept());
        }
        assert_eq!(rx.kept(), HISTORY);
        // As the samples move on, what was queued is taken: the newest is in effect.
        let e = rx.in_effect_at(us(10.0)).unwrap();
        assert_eq!(e.setpoint.number, sent - 1);
        tx.send(point(0.5, sent, 7.0));
        assert_eq!(rx.newest().unwrap().values[0], 7.0);
        assert_eq!(rx.kept(), 1);
    }
}
