//! Summary statistics of a sample: mean, median, 95th percentile.

use serde::{Deserialize, Serialize};

/// Mean, median and 95th percentile of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Arithmetic mean.
    pub mean: f64,
    /// 50th percentile.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
}

impl Stats {
    /// The statistics of the finite values, `None` when there are none.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Stats> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(Stats {
            mean: v.iter().sum::<f64>() / v.len() as f64,
            median: percentile(&v, 50.0),
            p95: percentile(&v, 95.0),
        })
    }
}

/// The `p`-th percentile (0–100) of `sorted` (ascending, non-empty), linearly
/// interpolated between order statistics (Hyndman & Fan type 7, as numpy's
/// default), so that it is monotone in `p` and exact at 0 and 100.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 1 {
        return sorted[0];
    }
    let h = (n - 1) as f64 * (p / 100.0).clamp(0.0, 1.0);
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(n - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn percentiles_match_numpy_type_7() {
        let v = [1.0, 2.0, 3.0, 4.0, 10.0];
        // numpy.percentile([1,2,3,4,10], [50, 95]) = [3.0, 8.8]
        assert_relative_eq!(percentile(&v, 50.0), 3.0);
        assert_relative_eq!(percentile(&v, 95.0), 8.8, epsilon = 1e-12);
        assert_relative_eq!(percentile(&v, 0.0), 1.0);
        assert_relative_eq!(percentile(&v, 100.0), 10.0);
    }

    #[test]
    fn stats_ignore_non_finite_values_and_order() {
        let s = Stats::of([4.0, f64::NAN, 2.0, 1.0, 3.0]).unwrap();
        assert_relative_eq!(s.mean, 2.5);
        assert_relative_eq!(s.median, 2.5);
        assert_relative_eq!(s.p95, 3.85, epsilon = 1e-12);
        assert!(Stats::of([f64::NAN]).is_none());
        assert!(Stats::of(std::iter::empty()).is_none());
        let one = Stats::of([7.0]).unwrap();
        assert_eq!((one.mean, one.median, one.p95), (7.0, 7.0, 7.0));
    }
}
