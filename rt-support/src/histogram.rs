//! An allocation-free latency histogram (preallocated at construction).
//!
//! Resolution: 100 ns up to 100 us, 1 us up to 20 ms; values above go to an overflow bin, and the
//! exact maximum is kept. Percentiles report the middle of their bin.

const FINE_BINS: usize = 1_000; // 100 ns each, [0, 100 us)
const FINE_WIDTH_NS: u64 = 100;
const COARSE_BINS: usize = 19_900; // 1 us each, [100 us, 20 ms)
const COARSE_WIDTH_NS: u64 = 1_000;
const FINE_LIMIT_NS: u64 = FINE_BINS as u64 * FINE_WIDTH_NS;
const COARSE_LIMIT_NS: u64 = FINE_LIMIT_NS + COARSE_BINS as u64 * COARSE_WIDTH_NS;

/// Histogram of durations [ns].
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Box<[u32]>,
    overflow: u64,
    count: u64,
    max: u64,
    sum: u128,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHistogram {
    /// An empty histogram (allocates its bins once, 80 KB).
    pub fn new() -> Self {
        Self { bins: vec![0; FINE_BINS + COARSE_BINS].into_boxed_slice(), overflow: 0, count: 0, max: 0, sum: 0 }
    }

    /// Records one duration [ns]. Allocation-free.
    pub fn record(&mut self, ns: u64) {
        self.count += 1;
        self.sum += u128::from(ns);
        self.max = self.max.max(ns);
        let bin = if ns < FINE_LIMIT_NS {
            (ns / FINE_WIDTH_NS) as usize
        } else if ns < COARSE_LIMIT_NS {
            FINE_BINS + ((ns - FINE_LIMIT_NS) / COARSE_WIDTH_NS) as usize
        } else {
            self.overflow += 1;
            return;
        };
        self.bins[bin] += 1;
    }

    /// Number of recorded values.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Largest recorded value [ns] (exact).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// Mean [ns], 0 when empty.
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum as f64 / self.count as f64
        }
    }

    /// The `p`-quantile (`p` in [0, 1]) [ns]: the middle of the bin holding it, the exact maximum
    /// when it lies in the overflow bin, 0 when empty.
    pub fn quantile(&self, p: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let rank = ((p.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &n) in self.bins.iter().enumerate() {
            seen += u64::from(n);
            if seen >= rank {
                let (lo, width) = if i < FINE_BINS {
                    (i as u64 * FINE_WIDTH_NS, FINE_WIDTH_NS)
                } else {
                    (FINE_LIMIT_NS + (i - FINE_BINS) as u64 * COARSE_WIDTH_NS, COARSE_WIDTH_NS)
                };
                return (lo + width / 2).min(self.max);
            }
        }
        self.max
    }

    /// Counts per bin as `(lower edge [ns], width [ns], count)`, skipping empty bins; the
    /// overflow bin is reported with width 0.
    pub fn nonempty_bins(&self) -> impl Iterator<Item = (u64, u64, u64)> + '_ {
        let bins = self.bins.iter().enumerate().filter(|(_, &n)| n > 0).map(|(i, &n)| {
            if i < FINE_BINS {
                (i as u64 * FINE_WIDTH_NS, FINE_WIDTH_NS, u64::from(n))
            } else {
                (FINE_LIMIT_NS + (i - FINE_BINS) as u64 * COARSE_WIDTH_NS, COARSE_WIDTH_NS, u64::from(n))
            }
        });
        bins.chain((self.overflow > 0).then_some((COARSE_LIMIT_NS, 0, self.overflow)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_a_uniform_sample_are_within_one_bin() {
        let mut h = LatencyHistogram::new();
        for v in 1..=10_000u64 {
            h.record(v * 10); // 10 ns .. 100 us
        }
        assert_eq!(h.count(), 10_000);
        assert_eq!(h.max(), 100_000);
        let p50 = h.quantile(0.5) as i64;
        assert!((p50 - 50_000).abs() <= 100, "p50 {p50}");
        let p99 = h.quantile(0.99) as i64;
        assert!((p99 - 99_000).abs() <= 100, "p99 {p99}");
        assert!((h.mean() - 50_005.0).abs() < 1e-6);
    }

    #[test]
    fn values_beyond_the_range_land_in_the_overflow_bin_and_keep_the_max() {
        let mut h = LatencyHistogram::new();
        h.record(1_000);
        h.record(50_000_000);
        assert_eq!(h.quantile(1.0), 50_000_000);
        assert_eq!(h.nonempty_bins().count(), 2);
    }

    #[test]
    fn coarse_bins_have_microsecond_resolution() {
        let mut h = LatencyHistogram::new();
        h.record(1_234_567);
        assert_eq!(h.quantile(0.5), 1_234_500);
    }
}
