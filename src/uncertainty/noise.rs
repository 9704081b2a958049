//! The sensor's noise from a recording of the unloaded rod: the mean (the bias), a
//! linear drift, and the covariance of what is left (offline, for `rodshape calibrate tare`).

use crate::covariance::Matrix6;

/// What an unloaded recording says about the sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseEstimate {
    /// Samples used.
    pub samples: usize,
    /// The mean wrench, N and N·m (in the recording's frame).
    pub mean: [f64; 6],
    /// The linear drift of each component, per second (or per sample when the recording
    /// has no times), removed before the covariance.
    pub drift: [f64; 6],
    /// The covariance of one reading about the drift line (`n - 2` degrees of freedom).
    pub covariance: Matrix6,
    /// The white-noise standard deviation of each component from successive
    /// differences, `std(w_(i+1) - w_i) / sqrt 2`: insensitive to slow changes.
    pub difference_sigma: [f64; 6],
}

impl NoiseEstimate {
    /// The standard deviations about the drift line, the square roots of the diagonal.
    pub fn sigma(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.covariance[i][i].max(0.0).sqrt())
    }

    /// Per component, the standard deviation about the drift line over the white-noise
    /// one from successive differences: about 1 for a sensor reading noise alone, far
    /// above it when the wrench changes between samples more slowly than noise does
    /// (a rod being loaded, touched or swinging). 1 where the spread is at round-off
    /// (1e-12) of the mean.
    pub fn spread_ratio(&self) -> [f64; 6] {
        let s = self.sigma();
        std::array::from_fn(|i| {
            // Spreads at round-off of the values (a noiseless stream) count as none.
            let floor = 1e-12 * self.mean[i].abs();
            if s[i] <= floor {
                1.0
            } else if self.difference_sigma[i] <= floor {
                f64::INFINITY
            } else {
                s[i] / self.difference_sigma[i]
            }
        })
    }
}

/// The mean, drift and noise covariance of wrenches `w` taken at times `t` (s; `None`
/// for evenly spaced samples). At least three samples are needed for a covariance
/// about a line; with fewer the covariance is zero.
#[allow(clippy::needless_range_loop)] // indices as in the matrix formulas
pub fn estimate_noise(t: &[Option<f64>], w: &[[f64; 6]]) -> NoiseEstimate {
    let n = w.len();
    let times: Vec<f64> = if t.len() == n && t.iter().all(Option::is_some) {
        t.iter().map(|v| v.expect("checked")).collect()
    } else {
        (0..n).map(|i| i as f64).collect()
    };
    let nf = n.max(1) as f64;
    let t_mean = times.iter().sum::<f64>() / nf;
    let mean: [f64; 6] = std::array::from_fn(|k| w.iter().map(|s| s[k]).sum::<f64>() / nf);
    let stt: f64 = times.iter().map(|x| (x - t_mean).powi(2)).sum();
    let drift: [f64; 6] = std::array::from_fn(|k| {
        if stt > 0.0 {
            times
                .iter()
                .zip(w)
                .map(|(x, s)| (x - t_mean) * (s[k] - mean[k]))
                .sum::<f64>()
                / stt
        } else {
            0.0
        }
    });
    let residual = |i: usize, k: usize| w[i][k] - mean[k] - drift[k] * (times[i] - t_mean);
    let mut covariance = [[0.0; 6]; 6];
    if n >= 3 {
        for a in 0..6 {
            for b in 0..6 {
                covariance[a][b] = (0..n).map(|i| residual(i, a) * residual(i, b)).sum::<f64>() / (n - 2) as f64;
            }
        }
    }
    let difference_sigma: [f64; 6] = std::array::from_fn(|k| {
        if n < 3 {
            return 0.0;
        }
        let d: Vec<f64> = w.windows(2).map(|p| p[1][k] - p[0][k]).collect();
        let m = d.iter().sum::<f64>() / d.len() as f64;
        (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (d.len() - 1) as f64 / 2.0).sqrt()
    });
    NoiseEstimate {
        samples: n,
        mean,
        drift,
        covariance,
        difference_sigma,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn gaussian(rng: &mut Rng) -> f64 {
        rng.normal()
    }

    #[test]
    fn noise_about_a_drift_is_recovered_and_a_slow_load_is_not_noise() {
        let mut rng = Rng::new(3);
        let sigma = [0.01, 0.02, 0.03, 1e-3, 2e-3, 3e-3];
        let n = 20_000;
        let t: Vec<Option<f64>> = (0..n).map(|i| Some(i as f64 * 1e-3)).collect();
        // Correlated noise: fy carries half of fx's.
        let w: Vec<[f64; 6]> = (0..n)
            .map(|i| {
                let z: [f64; 6] = std::array::from_fn(|_| gaussian(&mut rng));
                let mut s: [f64; 6] = std::array::from_fn(|k| 1.0 + 0.5 * k as f64 + sigma[k] * z[k]);
                s[1] += 0.5 * sigma[0] * z[0];
                s[2] += 0.2 * i as f64 * 1e-3; // a drift of 0.2 N/s
                s
            })
            .collect();
        let e = estimate_noise(&t, &w);
        assert!((e.drift[2] - 0.2).abs() < 1e-3, "{:?}", e.drift);
        assert!((e.sigma()[2] / sigma[2] - 1.0).abs() < 0.03, "{:?}", e.sigma());
        let want_01 = 0.5 * sigma[0] * sigma[0];
        assert!(
            (e.covariance[0][1] / want_01 - 1.0).abs() < 0.05,
            "{}",
            e.covariance[0][1]
        );
        assert!(
            e.spread_ratio().iter().all(|r| (r - 1.0).abs() < 0.05),
            "{:?}",
            e.spread_ratio()
        );
        // A load that comes and goes over the recording is far beyond the noise.
        let loaded: Vec<[f64; 6]> = w
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let mut s = *s;
                s[4] += 0.1 * (i as f64 * 1e-3).sin();
                s
            })
            .collect();
        let e = estimate_noise(&t, &loaded);
        assert!(e.spread_ratio()[4] > 5.0, "{:?}", e.spread_ratio());
    }
}
