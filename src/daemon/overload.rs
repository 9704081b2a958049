//! Whether the estimating thread sheds the oldest of a read's backlog: only under real
//! overload, judged from warm estimates.
//!
//! The cost of a sample is what the estimating thread spends on it (estimate, flags,
//! hand-off to the sinks). The first estimates of a run are slow for reasons that say
//! nothing of the next ones (page faults, cold caches, the sinks' first records), and a
//! loaded machine preempts single samples; so the first [`WARM_UP_ESTIMATES`] estimates are
//! a warm-up, not judged, and after it the cost is the median of the newest
//! [`COST_WINDOW`] estimates (a spike in fewer than half of them does not move it).
//!
//! - During the warm-up the machine is taken to keep up: a backlog is cleared, late,
//!   unless even at the lowest cost measured so far it would take longer than the
//!   sinks' rings hold.
//! - After it, the machine keeps up when the median cost is under 0.9 of the sample
//!   period. Then a backlog is shed only past the rings, as in the warm-up; otherwise
//!   (overload) the oldest are shed while the backlog would not clear within the budget.
//!
//! Fixed storage, no allocation, no lock: called for every sample.

/// How many estimates of a run are its warm-up: overload is judged only after them.
pub const WARM_UP_ESTIMATES: u64 = 128;

/// Overload is judged from the median cost of this many newest estimates.
pub const COST_WINDOW: usize = 32;

/// The machine keeps up while a sample costs less than this share of the sample period.
const KEEPING_UP_SHARE: f64 = 0.9;

/// Why a sample is shed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Shed {
    /// True when the machine keeps up (or is warming up) and the backlog would not clear
    /// before the rings overflow; false under overload (the backlog would not clear
    /// within the budget, and a sample costs about the sample period or more).
    pub keeping_up: bool,
    /// The cost the backlog was judged by, ns.
    pub cost_ns: u64,
}

/// The measured costs and the shedding rule.
#[derive(Clone, Debug)]
pub(crate) struct Overload {
    /// The newest costs, ns, a ring indexed by `estimates`.
    recent: [u64; COST_WINDOW],
    /// Estimates measured so far.
    estimates: u64,
    /// The lowest cost measured so far, ns.
    lowest: u64,
    /// The median of `recent`, while no cost came since it was taken.
    median: Option<u64>,
    period_ns: f64,
    budget_ns: f64,
    ring_ns: f64,
}

impl Overload {
    /// For a sensor of this sample period, a budget and rings holding `ring_ns` of samples.
    pub fn new(period_ns: f64, budget_ns: f64, ring_ns: f64) -> Self {
        Self {
            recent: [0; COST_WINDOW],
            estimates: 0,
            lowest: u64::MAX,
            median: None,
            period_ns,
            budget_ns,
            ring_ns,
        }
    }

    /// One estimate's cost, ns.
    pub fn record(&mut self, cost_ns: u64) {
        self.recent[(self.estimates % COST_WINDOW as u64) as usize] = cost_ns;
        self.estimates += 1;
        self.lowest = self.lowest.min(cost_ns);
        self.median = None;
    }

    /// True once the warm-up is over.
    pub fn warm(&self) -> bool {
        self.estimates >= WARM_UP_ESTIMATES
    }

    /// The cost of one more sample, ns: warm, the median of the newest [`COST_WINDOW`];
    /// during the warm-up the lowest measured (0 before the first estimate).
    pub fn cost(&mut self) -> u64 {
        if !self.warm() {
            return if self.estimates == 0 { 0 } else { self.lowest };
        }
        if let Some(m) = self.median {
            return m;
        }
        let mut sorted = self.recent;
        let (_, m, _) = sorted.select_nth_unstable(COST_WINDOW / 2);
        let m = *m;
        self.median = Some(m);
        m
    }

    /// Whether the oldest of a read's `backlog` samples not yet estimated (this one
    /// included) is shed, and why.
    pub fn judge(&mut self, backlog: usize) -> Option<Shed> {
        if backlog <= 1 {
            return None;
        }
        let cost = self.cost();
        // An unknown period (NaN) is never kept up with: the budget alone decides.
        let keeping_up = !self.warm() || (cost as f64) < KEEPING_UP_SHARE * self.period_ns;
        let limit = if keeping_up { self.ring_ns } else { self.budget_ns };
        (backlog as f64 * cost as f64 > limit).then_some(Shed {
            keeping_up,
            cost_ns: cost,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: f64 = 1e6; // 1 kHz
    const BUDGET: f64 = 5e6;
    const RING: f64 = 1e9;

    fn overload() -> Overload {
        Overload::new(PERIOD, BUDGET, RING)
    }

    #[test]
    fn a_cold_start_is_not_overload() {
        let mut o = overload();
        // The whole warm-up ten times the period: a backlog that clears within the rings'
        // second is not shed...
        for _ in 0..WARM_UP_ESTIMATES {
            assert_eq!(o.judge(50), None);
            o.record(10_000_000);
        }
        // ... and once warm at 3 us, a sample costs 3 us again within half a window.
        for _ in 0..=COST_WINDOW / 2 {
            o.record(3_000);
        }
        assert_eq!(o.cost(), 3_000);
        assert_eq!(o.judge(300), None);
    }

    #[test]
    fn the_warm_up_sheds_only_past_the_rings() {
        let mut o = overload();
        o.record(20_000_000);
        o.record(2_000_000);
        // At the lowest measured, 2 ms, 500 samples clear in a second, 501 do not.
        assert_eq!(o.judge(500), None);
        assert_eq!(
            o.judge(501),
            Some(Shed {
                keeping_up: true,
                cost_ns: 2_000_000
            })
        );
    }

    #[test]
    fn spikes_in_fewer_than_half_the_window_are_not_overload() {
        let mut o = overload();
        for k in 0..WARM_UP_ESTIMATES + 10 * COST_WINDOW as u64 {
            // Every third sample preempted for 4 ms.
            o.record(if k % 3 == 0 { 4_000_000 } else { 3_000 });
            if o.warm() {
                assert_eq!(o.judge(1000), None, "after {k}");
            }
        }
    }

    #[test]
    fn a_sustained_overload_is_shed_right_after_the_warm_up() {
        let mut o = overload();
        for _ in 0..WARM_UP_ESTIMATES {
            assert_eq!(o.judge(10), None);
            o.record(2_000_000);
        }
        let shed = Some(Shed {
            keeping_up: false,
            cost_ns: 2_000_000,
        });
        // 2 ms a sample at 1 kHz: a backlog of 3 would not clear within 5 ms.
        assert_eq!(o.judge(3), shed);
        assert_eq!(o.judge(2), None);
        assert_eq!(o.judge(1), None);
    }

    #[test]
    fn an_overload_after_a_calm_start_is_shed_within_half_a_window() {
        let mut o = overload();
        for _ in 0..WARM_UP_ESTIMATES + COST_WINDOW as u64 {
            o.record(3_000);
        }
        let mut judged_calm = 0;
        while o.judge(10).is_none() {
            o.record(1_500_000);
            judged_calm += 1;
        }
        assert_eq!(judged_calm, COST_WINDOW / 2);
        assert!(!o.judge(10).unwrap().keeping_up);
    }

    #[test]
    fn an_unknown_period_leaves_the_budget_to_decide() {
        let mut o = Overload::new(f64::NAN, BUDGET, RING);
        for _ in 0..WARM_UP_ESTIMATES {
            o.record(1_000);
        }
        assert_eq!(o.judge(5000), None);
        assert_eq!(
            o.judge(5001),
            Some(Shed {
                keeping_up: false,
                cost_ns: 1_000
            })
        );
    }
}
