//! Which configuration the daemon runs: the planner's choice, stepped down
//! after a run of deadline misses and back up when there is slack; with error estimates,
//! stepped up past it while samples are inaccurate, and back when they are not.

use crate::plan::Measurement;

/// Steps along the planner's Pareto front (cheapest first). Pure logic: it is
/// told each sample's compute time and answers whether to change configuration.
#[derive(Clone, Debug)]
pub struct Controller {
    front: Vec<Measurement>,
    /// Index into `front` of the configuration running now.
    current: usize,
    /// Steps above this index (the planner's choice for the budget) only for inaccurate
    /// samples ([`Controller::observe_error`]), up to the front's last.
    ceiling: usize,
    budget_ns: f64,
    /// Consecutive misses that trigger a step down.
    miss_run: u32,
    /// Samples without a miss, each under `slack` of the budget, before a step up is tried.
    calm_run: u32,
    /// Fraction of the budget under which a sample counts as calm.
    slack: f64,
    misses_in_a_row: u32,
    calm_in_a_row: u32,
    /// Samples in a row the next cheaper configuration would have kept accurate.
    accurate_in_a_row: u32,
    pinned: bool,
}

/// A change of configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Change {
    /// From this configuration.
    pub from: Measurement,
    /// To this one.
    pub to: Measurement,
    /// True when stepping down, false when stepping up.
    pub down: bool,
    /// Why: `"a run of deadline misses"`, `"sustained slack"`, `"an inaccurate sample"` or
    /// `"accurate samples again"`.
    pub why: &'static str,
}

impl Controller {
    /// A controller starting at `front[start]`, going above it only for inaccurate samples.
    /// `pinned` controllers never change (misses are still counted by the caller).
    pub fn new(front: Vec<Measurement>, start: usize, budget_ns: f64, pinned: bool) -> Self {
        assert!(start < front.len(), "the start is on the front");
        Self {
            front,
            current: start,
            ceiling: start,
            budget_ns,
            miss_run: 3,
            calm_run: 2000,
            slack: 0.25,
            misses_in_a_row: 0,
            calm_in_a_row: 0,
            accurate_in_a_row: 0,
            pinned,
        }
    }

    /// The configuration running now.
    pub fn current(&self) -> Measurement {
        self.front[self.current]
    }

    /// Index of the configuration running now in [`Controller::front`].
    pub fn index(&self) -> usize {
        self.current
    }

    /// The configurations it steps along, cheapest first.
    pub fn front(&self) -> &[Measurement] {
        &self.front
    }

    /// Records one sample's compute time; returns a change to make, if any.
    /// A miss is a compute time over the budget.
    pub fn observe(&mut self, compute_ns: f64) -> Option<Change> {
        if self.pinned {
            return None;
        }
        if compute_ns > self.budget_ns {
            self.misses_in_a_row += 1;
            self.calm_in_a_row = 0;
            if self.misses_in_a_row >= self.miss_run && self.current > 0 {
                self.misses_in_a_row = 0;
                return Some(self.step(self.current - 1, true, "a run of deadline misses"));
            }
            return None;
        }
        self.misses_in_a_row = 0;
        // Calm: this sample, scaled to the next configuration's cost, would still
        // have a wide margin.
        if self.current < self.ceiling {
            let ratio = self.front[self.current + 1].ns_median / self.front[self.current].ns_median;
            if compute_ns * ratio < self.slack * self.budget_ns {
                self.calm_in_a_row += 1;
            } else {
                self.calm_in_a_row = 0;
            }
            if self.calm_in_a_row >= self.calm_run {
                self.calm_in_a_row = 0;
                return Some(self.step(self.current + 1, false, "sustained slack"));
            }
        }
        None
    }

    /// Records one sample's estimated tip error as a multiple `over` of the target (with
    /// `--error-estimate`); returns a change to make, if any. Above the target, the next finer
    /// configuration of the front at once (from the planner's choice or past it: not while
    /// stepped down for time); past the choice, back down after a run of samples the cheaper
    /// configuration would have kept within half the target (by the ratio of the two's
    /// planned errors).
    pub fn observe_error(&mut self, over: f64) -> Option<Change> {
        if self.pinned {
            return None;
        }
        if over > 1.0 {
            self.accurate_in_a_row = 0;
            if self.current >= self.ceiling && self.current + 1 < self.front.len() {
                return Some(self.step(self.current + 1, false, "an inaccurate sample"));
            }
            return None;
        }
        if self.current > self.ceiling {
            let ratio = self.front[self.current - 1].tip_error / self.front[self.current].tip_error;
            if over * ratio < 0.5 {
                self.accurate_in_a_row += 1;
            } else {
                self.accurate_in_a_row = 0;
            }
            if self.accurate_in_a_row >= self.calm_run {
                self.accurate_in_a_row = 0;
                return Some(self.step(self.current - 1, true, "accurate samples again"));
            }
        }
        None
    }

    fn step(&mut self, to: usize, down: bool, why: &'static str) -> Change {
        let from = self.front[self.current];
        self.current = to;
        Change {
            from,
            to: self.front[to],
            down,
            why,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scheme;

    fn front() -> Vec<Measurement> {
        [(4, 400.0), (8, 800.0), (16, 1600.0)]
            .into_iter()
            .map(|(n, ns)| Measurement {
                scheme: Scheme::Rk4,
                segments: n,
                tip_error: 1.0 / (n * n * n * n) as f64,
                max_error: 0.0,
                ns_median: ns,
                ns_p99: ns * 1.2,
            })
            .collect()
    }

    #[test]
    fn steps_down_after_a_run_of_misses_and_back_up_with_slack() {
        let mut c = Controller::new(front(), 2, 2000.0, false);
        assert_eq!(c.observe(2500.0), None);
        assert_eq!(c.observe(2500.0), None);
        let change = c.observe(2500.0).unwrap();
        assert!(change.down && change.to.segments == 8);
        // An isolated miss does not step down.
        assert_eq!(c.observe(2500.0), None);
        assert_eq!(c.observe(100.0), None);
        assert_eq!(c.observe(2500.0), None);
        assert_eq!(c.current().segments, 8);
        // Calm samples (x2 for the next configuration, still under 25% of the budget).
        let mut up = None;
        for _ in 0..2000 {
            up = up.or(c.observe(200.0));
        }
        let up = up.unwrap();
        assert!(!up.down && up.to.segments == 16);
        // Never above the planner's choice.
        for _ in 0..5000 {
            assert_eq!(c.observe(1.0), None);
        }
    }

    #[test]
    fn the_cheapest_is_the_floor_and_pinned_never_moves() {
        let mut c = Controller::new(front(), 0, 100.0, false);
        for _ in 0..10 {
            assert_eq!(c.observe(1e6), None);
        }
        let mut p = Controller::new(front(), 1, 100.0, true);
        for _ in 0..10 {
            assert_eq!(p.observe(1e6), None);
        }
        assert_eq!(p.current().segments, 8);
    }

    #[test]
    fn inaccurate_samples_step_past_the_choice_and_accurate_ones_back() {
        // The planner chose 8 segments; 16 is finer and within the budget.
        let mut c = Controller::new(front(), 1, 2000.0, false);
        assert_eq!(c.observe_error(0.5), None);
        let up = c.observe_error(4.0).unwrap();
        assert!(!up.down && up.to.segments == 16 && up.why == "an inaccurate sample");
        // Nothing finer: still inaccurate, no change.
        assert_eq!(c.observe_error(4.0), None);
        // 8 segments' error is 16 times 16's: 0.01 * 16 is within half the target.
        for _ in 1..c.calm_run {
            assert_eq!(c.observe_error(0.01), None);
        }
        let back = c.observe_error(0.01).unwrap();
        assert!(back.down && back.to.segments == 8 && back.why == "accurate samples again");
        // At the choice, accurate samples change nothing; a sample whose cheaper
        // configuration would not be accurate resets the run.
        assert_eq!(c.observe_error(0.0), None);
        c.observe_error(4.0).unwrap();
        for _ in 1..c.calm_run {
            c.observe_error(0.01);
        }
        assert_eq!(c.observe_error(0.05), None);
        assert_eq!(c.index(), 2);
        // Pinned: never.
        let mut p = Controller::new(front(), 1, 2000.0, true);
        assert_eq!(p.observe_error(10.0), None);
    }
}
