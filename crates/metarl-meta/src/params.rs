//! The meta-learner's theta: the PPO agent's two flat parameter vectors plus its observation
//! normaliser, and the exact vector arithmetic the outer loops need.
//!
//! The normaliser is part of theta because the parameters only mean something for the inputs
//! they were trained on: an initialisation handed to a fine-tuning run without its statistics
//! would see differently scaled observations.

use metarl_algos::ppo::{Ppo, PpoParams};
use metarl_core::stats::RunningStats;
use metarl_core::{Error, Result};
use metarl_nn::params::Fingerprint;
use serde::{Deserialize, Serialize};

/// Serialises `f32` vectors as their bit patterns, so a JSON round trip is exact.
mod f32_bits {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        v.iter()
            .map(|x| x.to_bits())
            .collect::<Vec<u32>>()
            .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        Ok(Vec::<u32>::deserialize(d)?
            .into_iter()
            .map(f32::from_bits)
            .collect())
    }
}

/// Serialises [`RunningStats`] as bit patterns (the JSON number parser is not trusted with
/// the last bit of an `f64` by every reader a job may pass through).
mod stats_bits {
    use metarl_core::stats::RunningStats;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Bits {
        mean: Vec<u64>,
        var: Vec<u64>,
        count: u64,
    }

    pub fn serialize<S: Serializer>(v: &RunningStats, s: S) -> Result<S::Ok, S::Error> {
        Bits {
            mean: v.mean.iter().map(|x| x.to_bits()).collect(),
            var: v.var.iter().map(|x| x.to_bits()).collect(),
            count: v.count.to_bits(),
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<RunningStats, D::Error> {
        let b = Bits::deserialize(d)?;
        Ok(RunningStats {
            mean: b.mean.into_iter().map(f64::from_bits).collect(),
            var: b.var.into_iter().map(f64::from_bits).collect(),
            count: f64::from_bits(b.count),
        })
    }
}

/// Theta: policy and value parameters and the observation statistics that go with them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetaParams {
    /// Policy MLP parameters followed by the Gaussian log-std ([`PpoParams::policy`]).
    #[serde(with = "f32_bits")]
    pub policy: Vec<f32>,
    /// Value MLP parameters.
    #[serde(with = "f32_bits")]
    pub value: Vec<f32>,
    /// Observation normaliser statistics (unused when the PPO config has `norm_obs = false`).
    #[serde(with = "stats_bits")]
    pub obs_stats: RunningStats,
}

impl MetaParams {
    /// Theta as a PPO learner currently holds it.
    pub fn from_ppo(ppo: &Ppo) -> Self {
        let p = ppo.params();
        MetaParams {
            policy: p.policy.clone(),
            value: p.value.clone(),
            obs_stats: ppo.obs_stats().clone(),
        }
    }

    /// Loads theta into a PPO learner (parameters and normaliser; optimiser state is kept).
    pub fn load_into(&self, ppo: &mut Ppo) -> Result<()> {
        ppo.set_params(&self.ppo_params())?;
        ppo.set_obs_stats(self.obs_stats.clone())
    }

    /// The two parameter vectors as PPO's type.
    pub fn ppo_params(&self) -> PpoParams {
        PpoParams {
            policy: self.policy.clone(),
            value: self.value.clone(),
        }
    }

    /// Total number of trainable parameters.
    pub fn len(&self) -> usize {
        self.policy.len() + self.value.len()
    }

    /// Whether there are no parameters at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The parameter fingerprint ([`metarl_nn::params::Fingerprint`], the hash every learner
    /// prints) fed theta's parameters as [`PpoParams::fingerprint`] is (policy, then value),
    /// then the normaliser's mean, variance and count: equal for bit-identical thetas, and
    /// different for thetas that differ only in their statistics.
    pub fn fingerprint(&self) -> u64 {
        let s = &self.obs_stats;
        let mut h = Fingerprint::new();
        h.f32s(&self.policy).f32s(&self.value);
        h.f64s(&s.mean).f64s(&s.var).f64s(&[s.count]);
        h.finish()
    }

    /// Checks that `other` has the same shape (parameter counts, statistics dimension).
    pub fn check_same_shape(&self, other: &MetaParams, what: &str) -> Result<()> {
        let shape = |p: &MetaParams| (p.policy.len(), p.value.len(), p.obs_stats.dim());
        if shape(self) != shape(other) {
            return Err(Error::invalid(
                what,
                format!("{:?} (policy, value, observation dims)", shape(other)),
                format!("{:?}, the shape of theta", shape(self)),
            ));
        }
        Ok(())
    }

    /// Element-wise mean of thetas of one shape, observation statistics included.
    ///
    /// Accumulated in f64, so the mean of N bit-identical vectors is that vector, bit for
    /// bit (a sum of fewer than 2^29 equal `f32` is exact in f64 and so is its division by N):
    /// multi-headed Reptile on identical heads is Reptile.
    pub fn mean(items: &[&MetaParams]) -> Result<MetaParams> {
        let first = items
            .first()
            .ok_or_else(|| Error::invalid("thetas to average", 0, "at least 1"))?;
        for p in &items[1..] {
            first.check_same_shape(p, "theta to average")?;
        }
        let n = items.len() as f64;
        let mean32 = |get: &dyn Fn(&MetaParams) -> &[f32]| -> Vec<f32> {
            let mut acc = vec![0.0f64; get(first).len()];
            for p in items {
                for (a, &x) in acc.iter_mut().zip(get(p)) {
                    *a += f64::from(x);
                }
            }
            acc.into_iter().map(|a| (a / n) as f32).collect()
        };
        // f64 statistics: a running mean `m += (x - m) / k` keeps identical inputs exact.
        let mean64 = |get: &dyn Fn(&MetaParams) -> &[f64]| -> Vec<f64> {
            let mut m = get(first).to_vec();
            for (k, p) in items.iter().enumerate().skip(1) {
                for (mi, &x) in m.iter_mut().zip(get(p)) {
                    *mi += (x - *mi) / (k + 1) as f64;
                }
            }
            m
        };
        let mut count = first.obs_stats.count;
        for (k, p) in items.iter().enumerate().skip(1) {
            count += (p.obs_stats.count - count) / (k + 1) as f64;
        }
        Ok(MetaParams {
            policy: mean32(&|p| &p.policy),
            value: mean32(&|p| &p.value),
            obs_stats: RunningStats {
                mean: mean64(&|p| &p.obs_stats.mean),
                var: mean64(&|p| &p.obs_stats.var),
                count,
            },
        })
    }

    /// Reptile's outer step on the parameters: `theta += beta * (target - theta)`; with
    /// `beta == 1` theta becomes `target` exactly (the general formula can be one rounding off).
    pub fn move_towards(&mut self, target: &MetaParams, beta: f32) -> Result<()> {
        self.check_same_shape(target, "Reptile target")?;
        if beta == 1.0 {
            self.policy.copy_from_slice(&target.policy);
            self.value.copy_from_slice(&target.value);
        } else {
            metarl_nn::params::lerp(&mut self.policy, &target.policy, beta);
            metarl_nn::params::lerp(&mut self.value, &target.value, beta);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn theta(x: f32) -> MetaParams {
        MetaParams {
            policy: vec![x, x / 3.0, -0.1],
            value: vec![0.7 * x],
            obs_stats: RunningStats {
                mean: vec![f64::from(x) / 7.0],
                var: vec![1.3],
                count: 1000.0001,
            },
        }
    }

    #[test]
    fn mean_of_identical_thetas_is_exact() {
        let t = theta(0.123_456_7);
        for n in 1..8 {
            let items = vec![&t; n];
            assert_eq!(MetaParams::mean(&items).unwrap(), t, "n = {n}");
        }
        let (a, b) = (theta(1.0), theta(3.0));
        let m = MetaParams::mean(&[&a, &b]).unwrap();
        assert_eq!(m.policy[0], 2.0);
        assert!(MetaParams::mean(&[]).is_err());
    }

    #[test]
    fn json_round_trip_is_bit_exact() {
        let t = theta(0.1);
        let s = serde_json::to_string(&t).unwrap();
        let back: MetaParams = serde_json::from_str(&s).unwrap();
        assert_eq!(back.fingerprint(), t.fingerprint());
    }

    #[test]
    fn beta_one_lands_on_the_target() {
        let mut a = theta(0.3);
        let b = theta(0.7);
        a.move_towards(&b, 1.0).unwrap();
        assert_eq!(a.policy, b.policy);
        let mut c = theta(0.0);
        c.move_towards(&theta(1.0), 0.5).unwrap();
        assert!((c.policy[0] - 0.5).abs() < 1e-7);
    }
}
