//! [`Ppo::collect`]: one rollout, in the stages of a step of the batch: act on the batch
//! (observe, sample, value), step it and record what came back (learning rewards, dones,
//! truncated episodes bootstrapped), then the values after the last step and GAE.
//!
//! Every stage checks what it produced before anything uses it, so a non-finite quantity stops
//! the rollout at the step that made it ([`Error::NonFinite`]).

use super::{Ppo, RolloutBuffer, STREAM_ACTIONS, STREAM_ENV_RESET};
use crate::check_finite_as;
use metarl_core::vec_env::{ActionBatch, Actions, VecEnv};
use metarl_core::{Env, Error, Result, Rng, derive_seed, rng_from};
use metarl_nn::ActionHead;

/// The buffers of one step of the batch, allocated once per rollout rather than once per step.
struct StepBuffers {
    /// The observations the policy sees (normalised if the learner normalises), one row per
    /// copy.
    obs: Vec<f32>,
    /// The actions sent to the environment: a Gaussian policy's samples clipped into the
    /// action box (empty for a categorical policy, whose samples go as they are).
    env_act: Vec<f32>,
    /// The step's learning rewards, kept in `f64` until they are recorded.
    rewards: Vec<f64>,
    /// The copies whose episode a time limit cut short and that reported a final
    /// observation...
    final_rows: Vec<usize>,
    /// ...and those final observations, one row each.
    final_obs: Vec<f32>,
}

impl Ppo {
    /// Collects `steps` steps from every copy of `env` with the current (stochastic) policy,
    /// then computes GAE. The first call resets `env` with `derive_seed(seed, [3])`; later calls
    /// continue its episodes (call [`VecEnv::reset`] yourself to start fresh ones, e.g. after
    /// switching tasks). Observation and return statistics are updated as the rollout goes.
    pub fn collect<E: Env>(&mut self, env: &mut VecEnv<E>, steps: usize) -> Result<RolloutBuffer> {
        self.start_rollout(env, steps)?;
        let n = env.num_envs();
        let mut rng = rng_from(derive_seed(
            self.seed,
            &[STREAM_ACTIONS, self.counters.rollouts],
        ));
        let mut buf = self.empty_rollout(steps, n);
        let mut sb = StepBuffers {
            obs: vec![0.0; n * self.obs_dim],
            env_act: vec![0.0; n * self.bounds.low.len()],
            rewards: Vec::with_capacity(n),
            final_rows: Vec::new(),
            final_obs: Vec::new(),
        };
        for t in 0..steps {
            let r0 = t * n;
            self.act_on_batch(env.obs(), r0, &mut buf, &mut sb, &mut rng)?;
            // A box gets the clipped samples, a discrete space the recorded class indices.
            env.step(match &buf.actions {
                ActionBatch::Continuous(_) => Actions::Continuous(&sb.env_act),
                ActionBatch::Discrete(a) => Actions::Discrete(&a[r0..r0 + n]),
            })?;
            self.counters.global_step += n as u64;
            self.record_step(env, r0, &mut buf, &mut sb)?;
        }
        let next_values = self.next_values(env.obs(), &mut sb.obs)?;
        self.counters.rollouts += 1;
        buf.global_step = self.counters.global_step;
        buf.compute_gae(&next_values, self.config.gamma, self.config.gae_lambda);
        Ok(buf)
    }

    /// Checks that `env` fits this learner and `steps` is positive, sizes the discounted
    /// returns to the batch and, for a fresh learner on a fresh batch, resets it: with nothing
    /// to continue, resetting here (rather than asking the caller) keeps "same seed, same run"
    /// true by default.
    fn start_rollout<E: Env>(&mut self, env: &mut VecEnv<E>, steps: usize) -> Result<()> {
        if steps == 0 {
            return Err(Error::invalid("rollout steps", 0, "at least 1"));
        }
        if env.obs_dim() != self.obs_dim || !self.action_space_matches(env.action_space()) {
            return Err(Error::Usage(format!(
                "the VecEnv's spaces ({}-D observations, {:?}) differ from the ones this PPO \
                 learner was built for ({}-D observations)",
                env.obs_dim(),
                env.action_space(),
                self.obs_dim
            )));
        }
        let n = env.num_envs();
        if self.disc_returns.len() != n {
            self.disc_returns = vec![0.0; n];
        }
        if self.counters.rollouts == 0
            && self.counters.global_step == 0
            && env.pending_episodes() == 0
        {
            env.reset(derive_seed(self.seed, &[STREAM_ENV_RESET]))?;
        }
        Ok(())
    }

    /// A rollout of `steps` steps of `n` copies with every column allocated (zeros) but GAE
    /// not computed yet; actions are continuous or discrete as the policy's head is.
    fn empty_rollout(&self, steps: usize, n: usize) -> RolloutBuffer {
        let rows = steps * n;
        RolloutBuffer {
            num_steps: steps,
            num_envs: n,
            obs_dim: self.obs_dim,
            obs: vec![0.0; rows * self.obs_dim],
            actions: match self.policy.head() {
                ActionHead::Gaussian(g) => ActionBatch::Continuous(vec![0.0; rows * g.dim()]),
                ActionHead::Categorical(_) => ActionBatch::Discrete(vec![0; rows]),
            },
            logprobs: vec![0.0; rows],
            rewards: vec![0.0; rows],
            dones: vec![false; rows],
            values: vec![0.0; rows],
            advantages: Vec::new(),
            returns: Vec::new(),
            episodes: Vec::new(),
            global_step: 0,
        }
    }

    /// The first stage of a step: checks the raw observations `raw` (one row per copy),
    /// updates the observation statistics with them *before* normalising (as Gymnasium's
    /// `NormalizeObservation` does), records them normalised in the rollout's rows `r0..`,
    /// samples the actions and records the value estimates.
    fn act_on_batch(
        &mut self,
        raw: &[f32],
        r0: usize,
        buf: &mut RolloutBuffer,
        sb: &mut StepBuffers,
        rng: &mut Rng,
    ) -> Result<()> {
        let (d, n, step) = (self.obs_dim, buf.num_envs, self.counters.global_step);
        Self::check_obs(raw, d, step, "observation")?;
        if self.config.norm_obs {
            self.obs_stats.update_batch(raw);
        }
        self.normalize_into(raw, &mut sb.obs);
        buf.obs[r0 * d..(r0 + n) * d].copy_from_slice(&sb.obs);
        self.sample_actions(&sb.obs, r0, buf, &mut sb.env_act, rng)?;
        let v = self
            .value_net
            .forward(&self.params.value, &sb.obs, &mut self.scratch.ws_v);
        check_finite_as(v, step, |p, _| {
            format!("value estimate of environment copy {p}")
        })?;
        buf.values[r0..r0 + n].copy_from_slice(v);
        Ok(())
    }

    /// Samples one action per copy from the policy at the normalised observations `obs` into
    /// the rollout's rows `r0..`, with its log-probability. A Gaussian's samples are stored as
    /// drawn (their log-probability is of the unclipped sample, as CleanRL's `ClipAction`
    /// wrapper has it) and sent clipped into the box (`env_act`).
    fn sample_actions(
        &mut self,
        obs: &[f32],
        r0: usize,
        buf: &mut RolloutBuffer,
        env_act: &mut [f32],
        rng: &mut Rng,
    ) -> Result<()> {
        let (n, step) = (buf.num_envs, self.counters.global_step);
        // `MlpPolicy` has no sampling method: the head samples from the network's output.
        let net = self.policy.net();
        let (net_params, log_std) = self.params.policy.split_at(net.num_params());
        let out = net.forward(net_params, obs, &mut self.scratch.ws_p);
        check_finite_as(out, step, |p, _| format!("policy output[{p}]"))?;
        let lp = &mut buf.logprobs[r0..r0 + n];
        match (self.policy.head(), &mut buf.actions) {
            (ActionHead::Gaussian(g), ActionBatch::Continuous(actions)) => {
                let ad = g.dim();
                let a = &mut actions[r0 * ad..(r0 + n) * ad];
                g.sample(out, log_std, rng, a);
                g.log_prob(out, log_std, a, lp);
                self.bounds.clip_into(a, env_act);
                // A finite network output can still give an infinite sample (a huge log-std).
                check_finite_as(a, step, |p, _| {
                    format!("sampled action[{}] of environment copy {}", p % ad, p / ad)
                })?;
            }
            (ActionHead::Categorical(c), ActionBatch::Discrete(actions)) => {
                let a = &mut actions[r0..r0 + n];
                c.sample(out, rng, a);
                c.log_prob(out, a, lp);
            }
            _ => unreachable!("empty_rollout allocates the actions the head samples"),
        }
        check_finite_as(lp, step, |i, _| {
            format!("action log-probability of environment copy {i}")
        })
    }

    /// The second stage of a step, after the batch stepped: records the learning rewards of
    /// the rollout's rows `r0..` (scaled, truncated episodes bootstrapped), whether each
    /// copy's episode ended there (terminated or truncated: no value flows back across it) and
    /// the episodes that finished.
    fn record_step<E: Env>(
        &mut self,
        env: &mut VecEnv<E>,
        r0: usize,
        buf: &mut RolloutBuffer,
        sb: &mut StepBuffers,
    ) -> Result<()> {
        let n = buf.num_envs;
        self.scale_rewards(env.rewards(), &mut sb.rewards)?;
        sb.final_rows.clear();
        sb.final_obs.clear();
        let (term, trunc) = (env.terminated(), env.truncated());
        for i in 0..n {
            let done = term[i] || trunc[i];
            buf.dones[r0 + i] = done;
            if done {
                self.disc_returns[i] = 0.0;
            }
            if trunc[i]
                && !term[i]
                && let Some(f) = env.final_obs(i)
            {
                sb.final_rows.push(i);
                sb.final_obs.extend_from_slice(f);
            }
        }
        self.bootstrap_truncated(sb)?;
        for (dst, &r) in buf.rewards[r0..r0 + n].iter_mut().zip(&sb.rewards) {
            *dst = r as f32;
        }
        buf.episodes.extend(env.drain_episodes());
        Ok(())
    }

    /// Checks the raw rewards and writes the ones PPO learns from into `scaled`: with
    /// `norm_reward`, divided by the running std of each copy's discounted return and clipped
    /// (Gymnasium's `NormalizeReward`: the return statistics see this step's returns before
    /// they scale it); otherwise as they came.
    fn scale_rewards(&mut self, raw: &[f64], scaled: &mut Vec<f64>) -> Result<()> {
        check_finite_as(raw, self.counters.global_step, |i, r| {
            format!("reward of environment copy {i} ({r})")
        })?;
        scaled.clear();
        scaled.extend_from_slice(raw);
        if self.config.norm_reward {
            let g = self.config.gamma;
            for (dr, &r) in self.disc_returns.iter_mut().zip(raw) {
                *dr = *dr * g + r;
            }
            self.ret_stats.update_batch(&self.disc_returns);
            let s = (self.ret_stats.var[0] + 1e-8).sqrt();
            let c = self.config.reward_clip;
            for r in scaled {
                *r = (*r / s).clamp(-c, c);
            }
        }
        Ok(())
    }

    /// Adds `gamma * V(final observation)` to the (scaled) reward of every copy in
    /// `sb.final_rows`: an episode a time limit cut short is bootstrapped from where it was
    /// cut rather than treated as terminal.
    fn bootstrap_truncated(&mut self, sb: &mut StepBuffers) -> Result<()> {
        if sb.final_rows.is_empty() {
            return Ok(());
        }
        let step = self.counters.global_step;
        Self::check_obs(&sb.final_obs, self.obs_dim, step, "final observation")?;
        let mut fo = vec![0.0f32; sb.final_obs.len()];
        self.normalize_into(&sb.final_obs, &mut fo);
        let fv = self
            .value_net
            .forward(&self.params.value, &fo, &mut self.scratch.ws_v);
        check_finite_as(fv, step, |p, _| {
            format!(
                "value of the final observation of copy {}",
                sb.final_rows[p]
            )
        })?;
        let g = self.config.gamma;
        for (&i, &v) in sb.final_rows.iter().zip(fv) {
            sb.rewards[i] += g * f64::from(v);
        }
        Ok(())
    }

    /// The value estimates of the raw observations `raw` after the rollout's last step (GAE
    /// bootstraps from them), normalised through `obs`; the statistics are not updated (the
    /// next rollout's first step does that).
    fn next_values(&mut self, raw: &[f32], obs: &mut [f32]) -> Result<Vec<f32>> {
        let step = self.counters.global_step;
        Self::check_obs(raw, self.obs_dim, step, "observation")?;
        self.normalize_into(raw, obs);
        let v = self
            .value_net
            .forward(&self.params.value, obs, &mut self.scratch.ws_v)
            .to_vec();
        check_finite_as(&v, step, |_, _| {
            "value estimate of the next observation".to_string()
        })?;
        Ok(v)
    }
}
