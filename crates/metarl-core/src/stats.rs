//! Running statistics: the mean and variance that learners keep to normalise observations and
//! scale rewards (PPO, the policy-gradient inner loop, a meta-learner's theta), as plain
//! serialisable data so a checkpoint stores them and an evaluation can freeze them.

use crate::validate::positive;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Running mean and variance per dimension, merged with the parallel (Chan et al.) formula so
/// that a batch, a single sample or another accumulator combine the same way.
///
/// Starts like Gymnasium's `RunningMeanStd`: mean 0, variance 1, a pseudo-count of 1e-4, so the
/// first sample dominates almost at once and the variance is never zero.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningStats {
    /// Mean per dimension.
    pub mean: Vec<f64>,
    /// Population variance per dimension.
    pub var: Vec<f64>,
    /// Number of samples seen (plus the initial pseudo-count).
    pub count: f64,
}

impl RunningStats {
    /// Gymnasium's initial pseudo-count.
    pub const INITIAL_COUNT: f64 = 1e-4;

    /// Fresh statistics for `dim` dimensions.
    pub fn new(dim: usize) -> Self {
        RunningStats {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: Self::INITIAL_COUNT,
        }
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Adds one sample.
    pub fn update<T: Copy + Into<f64>>(&mut self, x: &[T]) {
        debug_assert_eq!(x.len(), self.dim());
        let tot = self.count + 1.0;
        for ((m, v), &xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = xi.into() - *m;
            *m += delta / tot;
            // M2 of the merged set: old M2 + delta^2 * n_a * n_b / n (the batch has M2 = 0).
            *v = (*v * self.count + delta * delta * self.count / tot) / tot;
        }
        self.count = tot;
    }

    /// Adds a batch of samples, `rows.len() / dim` rows, row-major.
    pub fn update_batch<T: Copy + Into<f64>>(&mut self, rows: &[T]) {
        let d = self.dim();
        if d == 0 || rows.is_empty() {
            return;
        }
        let n = (rows.len() / d) as f64;
        let mut batch = RunningStats {
            mean: vec![0.0; d],
            var: vec![0.0; d],
            count: n,
        };
        for row in rows.chunks_exact(d) {
            for (m, &x) in batch.mean.iter_mut().zip(row) {
                *m += x.into();
            }
        }
        for m in &mut batch.mean {
            *m /= n;
        }
        for row in rows.chunks_exact(d) {
            for ((v, m), &x) in batch.var.iter_mut().zip(&batch.mean).zip(row) {
                let e = x.into() - m;
                *v += e * e;
            }
        }
        for v in &mut batch.var {
            *v /= n;
        }
        self.merge(&batch);
    }

    /// Merges another accumulator over the same dimensions into this one (e.g. the statistics
    /// of several environment copies into one for evaluation).
    pub fn merge(&mut self, other: &RunningStats) {
        debug_assert_eq!(other.dim(), self.dim());
        let tot = self.count + other.count;
        for (((m, v), om), ov) in self
            .mean
            .iter_mut()
            .zip(&mut self.var)
            .zip(&other.mean)
            .zip(&other.var)
        {
            let delta = om - *m;
            *m += delta * other.count / tot;
            let m2 =
                *v * self.count + ov * other.count + delta * delta * self.count * other.count / tot;
            *v = m2 / tot;
        }
        self.count = tot;
    }

    /// Checks that imported statistics fit `dim` dimensions and are usable.
    pub fn check(&self, dim: usize) -> Result<()> {
        if self.mean.len() != dim || self.var.len() != dim {
            return Err(Error::invalid(
                "running_stats",
                format!(
                    "mean of length {}, var of length {}",
                    self.mean.len(),
                    self.var.len()
                ),
                format!("both of length {dim}"),
            ));
        }
        positive("running_stats.count", self.count)?;
        if let Some(i) = self.mean.iter().position(|m| !m.is_finite()) {
            return Err(Error::invalid(
                format!("running_stats.mean[{i}]"),
                self.mean[i],
                "finite",
            ));
        }
        if let Some(i) = self.var.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(Error::invalid(
                format!("running_stats.var[{i}]"),
                self.var[i],
                "a finite number >= 0",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_follow_gymnasium_and_merge_exactly() {
        let mut s = RunningStats::new(1);
        s.update(&[1.0f32]);
        s.update(&[3.0f32]);
        assert!((s.mean[0] - 1.999_900_004_999_750_2).abs() < 1e-15, "{s:?}");
        assert!((s.var[0] - 1.000_199_980_001_500_2).abs() < 1e-15, "{s:?}");
        assert!((s.count - 2.0001).abs() < 1e-15);

        // One batch, single samples and a merge of two halves give the same statistics.
        let rows: Vec<f64> = (0..20).map(|i| f64::from(i * i % 7) - 2.5).collect();
        let mut batch = RunningStats::new(2);
        batch.update_batch(&rows);
        let mut single = RunningStats::new(2);
        for r in rows.chunks(2) {
            single.update(r);
        }
        let mut a = RunningStats::new(2);
        a.update_batch(&rows[..8]);
        let mut b = RunningStats {
            mean: vec![0.0; 2],
            var: vec![0.0; 2],
            count: 0.0,
        };
        b.update_batch(&rows[8..]);
        a.merge(&b);
        for other in [&single, &a] {
            assert!((other.count - batch.count).abs() < 1e-12);
            for k in 0..2 {
                assert!(
                    (other.mean[k] - batch.mean[k]).abs() < 1e-12,
                    "{other:?} {batch:?}"
                );
                assert!(
                    (other.var[k] - batch.var[k]).abs() < 1e-12,
                    "{other:?} {batch:?}"
                );
            }
        }
    }
}
