//! The tap between the daemon and the viewer: a lock-free single slot with a small pool of
//! preallocated updates ([`ViewerTap`]), and the daemon sink that feeds it ([`ViewerSink`]).

use std::sync::Arc;

use crossbeam_queue::ArrayQueue;
use glam::DVec3;

use super::*;
use crate::actuator_view::ActuatorDrawing;

/// The publisher's end: offers the newest estimate, never waits.
pub struct ViewerTap {
    pub(super) slot: Arc<ArrayQueue<Box<ViewerUpdate>>>,
    pub(super) free: Arc<ArrayQueue<Box<ViewerUpdate>>>,
    pub(super) viewer: thread::Thread,
    pub(super) clock: Clock,
    pub(super) last: Option<Instant>,
    /// Sequence number of the last frame offered.
    pub(super) last_seq: Option<u64>,
    /// An actuated rod's actuators, drawn in every frame that has their values.
    pub(super) actuators: bool,
}

impl ViewerTap {
    /// Draws the actuators of a rod whose run reads live actuation (`run --actuation`):
    /// each frame with the sample's values shows them ([`crate::actuator_view`]), for
    /// shapes of at most `points` points. Before the first offer.
    pub fn draw_actuators(&mut self, actuators: ActuatorDrawing, points: usize) {
        let actuators = Arc::new(actuators);
        let mut frames = Vec::with_capacity(FRAME_POOL);
        while let Some(f) = self.free.pop() {
            frames.push(f);
        }
        for mut f in frames {
            f.draw_actuators(&actuators, points);
            let _ = self.free.push(f);
        }
        self.actuators = true;
    }

    /// Hands the estimate (and the true shape of its sample, if known) to the viewer
    /// thread; replaces an unsent frame, or drops this one when the viewer holds every frame.
    pub fn offer(&mut self, e: &ShapeRecord, true_shape: Option<&[DVec3]>, misses: u64) {
        let now = e.sample.host_time;
        let window = self.last.map(|t| now.saturating_duration_since(t).as_secs_f64());
        let samples = self.last_seq.map_or(0, |s| e.sample.sequence.saturating_sub(s));
        self.last = Some(now);
        self.last_seq = Some(e.sample.sequence);
        let Some(mut f) = self.free.pop() else {
            return;
        };
        f.seq = e.sample.sequence;
        f.host_time = self.clock.unix(now);
        f.wrench = e.sample.wrench.to_array();
        f.scheme = e.scheme.name();
        f.segments = e.segments;
        f.compute_ns = e.compute_ns;
        f.compute_max_ns = e.compute_ns;
        f.rate_hz = match window {
            Some(w) if w > 0.0 => samples as f64 / w,
            _ => 0.0,
        };
        f.misses = misses;
        f.deadline_miss = e.flags & flags::DEADLINE_MISS != 0;
        f.positions.clear();
        f.positions.extend_from_slice(&e.positions);
        f.tip_rotation = e.tip_rotation;
        f.true_positions.clear();
        if let Some(shape) = true_shape.filter(|s| !s.is_empty()) {
            let stride = shape.len().div_ceil(MAX_TRUE_POINTS).max(1);
            f.true_positions.extend(shape.iter().step_by(stride));
            if (shape.len() - 1) % stride != 0 {
                f.true_positions.extend(shape.last());
            }
        }
        f.true_tip = e.true_tip;
        f.position_covariances.clear();
        f.tip_sigma = e.uncertainty.map(|u| u.tip_sigma);
        f.set_actuators(e);
        if e.uncertainty.is_some() {
            // The page's points are all of the estimate's: the covariances come with them.
            f.position_covariances.extend_from_slice(&e.position_covariances);
        }
        if let Some(old) = self.slot.force_push(f) {
            let _ = self.free.push(old);
        }
        self.viewer.unpark();
    }
}

/// The daemon's viewer sink: offers estimates (decimated to [`VIEWER_HZ`] by the
/// daemon) to the viewer's thread, never waiting.
pub struct ViewerSink {
    tap: ViewerTap,
}

impl ViewerSink {
    /// The sink over a viewer's tap.
    pub fn new(tap: ViewerTap) -> Self {
        Self { tap }
    }
}

impl crate::daemon::Sink for ViewerSink {
    fn name(&self) -> &str {
        "viewer"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        Some(VIEWER_HZ)
    }

    fn wants_true_shape(&self) -> bool {
        true
    }

    fn wants_frames(&self) -> bool {
        // Each point's frame places the tendons' paths.
        self.tap.actuators
    }

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), crate::daemon::SinkError> {
        let truth = (!e.true_positions.is_empty()).then_some(e.true_positions.as_slice());
        self.tap.offer(e, truth, e.misses);
        Ok(())
    }
}
