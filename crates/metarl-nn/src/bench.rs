//! The three reference workloads of `metarl bench nn` and `cargo bench -p metarl-nn`, built
//! only from this crate's public pieces, so they measure what a learner really runs:
//!
//! - [`Workload::Ppo`]: one PPO minibatch update. A 17-64-64-6 tanh policy with a
//!   state-independent log-std and a 17-64-64-1 tanh value function, batch 64: forward both,
//!   the clipped surrogate with an entropy bonus plus a value MSE, backward, global
//!   gradient-norm clipping (0.5) and Adam on both networks.
//! - [`Workload::Td3`]: one TD3-size critic update. 23-256-256-1 ReLU, batch 256, MSE to fixed
//!   targets, backward, Adam.
//! - [`Workload::Infer`]: policy inference for 8 observations through the 17-64-64-6 tanh
//!   policy.
//!
//! All run single-threaded (`matrixmultiply` is built without its threading feature).

use crate::activation::Activation;
use crate::heads::DiagGaussian;
use crate::init::{GAIN_HIDDEN, GAIN_POLICY_OUTPUT, GAIN_VALUE_OUTPUT};
use crate::mlp::{Mlp, MlpWorkspace};
use crate::optim::{Adam, AdamConfig, clip_grad_norm};
use metarl_core::{Error, Rng, rng_from};
use rand::Rng as _;
use rand_distr::StandardNormal;
use std::time::Instant;

/// One of the reference workloads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Workload {
    /// PPO minibatch update (policy + value, batch 64).
    Ppo,
    /// TD3-size critic update (23-256-256-1 ReLU, batch 256).
    Td3,
    /// Policy inference for 8 observations.
    Infer,
}

impl Workload {
    /// Every workload, in the order reports list them.
    pub const ALL: [Workload; 3] = [Workload::Ppo, Workload::Td3, Workload::Infer];

    /// The name used on the command line (`ppo`, `td3`, `infer`).
    pub fn name(self) -> &'static str {
        match self {
            Workload::Ppo => "ppo",
            Workload::Td3 => "td3",
            Workload::Infer => "infer",
        }
    }

    /// The throughput the neural-core issue asks for, in updates (or inferences) per second.
    pub fn target_per_second(self) -> f64 {
        match self {
            Workload::Ppo => 10_000.0,
            Workload::Td3 => 600.0,
            Workload::Infer => 250_000.0,
        }
    }
}

impl std::fmt::Display for Workload {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Workload {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self, Error> {
        Workload::ALL
            .into_iter()
            .find(|w| w.name() == s)
            .ok_or_else(|| Error::invalid("workload", s, "ppo, td3, infer"))
    }
}

fn normals(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n)
        .map(|_| scale * rng.sample::<f32, _>(StandardNormal))
        .collect()
}

/// State of the PPO minibatch workload.
pub struct PpoUpdate {
    policy: Mlp,
    value: Mlp,
    head: DiagGaussian,
    /// Policy MLP parameters followed by the log-std (one flat vector).
    pp: Vec<f32>,
    vp: Vec<f32>,
    gp: Vec<f32>,
    gv: Vec<f32>,
    adam_p: Adam,
    adam_v: Adam,
    ws_p: MlpWorkspace,
    ws_v: MlpWorkspace,
    obs: Vec<f32>,
    actions: Vec<f32>,
    old_logp: Vec<f32>,
    adv: Vec<f32>,
    returns: Vec<f32>,
    logp: Vec<f32>,
    dlogp: Vec<f32>,
    dmean: Vec<f32>,
    dv: Vec<f32>,
}

/// Minibatch size of the PPO workload.
pub const PPO_BATCH: usize = 64;
const OBS: usize = 17;
const ACT: usize = 6;

impl PpoUpdate {
    /// Networks initialised as CleanRL does and a synthetic minibatch, all from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = rng_from(seed);
        let policy = Mlp::new(&[OBS, 64, 64, ACT], Activation::Tanh).expect("valid widths");
        let value = Mlp::new(&[OBS, 64, 64, 1], Activation::Tanh).expect("valid widths");
        let n_pol = policy.num_params();
        let mut pp = vec![0.0; n_pol + ACT];
        policy.init_orthogonal(&mut pp[..n_pol], GAIN_HIDDEN, GAIN_POLICY_OUTPUT, &mut rng);
        let mut vp = value.zeros();
        value.init_orthogonal(&mut vp, GAIN_HIDDEN, GAIN_VALUE_OUTPUT, &mut rng);
        let cfg = AdamConfig {
            lr: 3e-4,
            eps: 1e-5,
            ..AdamConfig::default()
        };
        let b = PPO_BATCH;
        let obs = normals(&mut rng, b * OBS, 1.0);
        let actions = normals(&mut rng, b * ACT, 1.0);
        // Old log-probs near the current ones so that the clip is active for some samples.
        let head = DiagGaussian::new(ACT);
        let mut ws = policy.workspace();
        let mean = policy.forward(&pp[..n_pol], &obs, &mut ws).to_vec();
        let mut old_logp = vec![0.0; b];
        head.log_prob(&mean, &pp[n_pol..], &actions, &mut old_logp);
        for (i, l) in old_logp.iter_mut().enumerate() {
            *l += 0.3 * ((i as f32 * 0.7).sin());
        }
        PpoUpdate {
            gp: vec![0.0; pp.len()],
            gv: vec![0.0; vp.len()],
            adam_p: Adam::new(pp.len(), cfg),
            adam_v: Adam::new(vp.len(), cfg),
            ws_p: ws,
            ws_v: value.workspace(),
            adv: normals(&mut rng, b, 1.0),
            returns: normals(&mut rng, b, 1.0),
            obs,
            actions,
            old_logp,
            logp: vec![0.0; b],
            dlogp: vec![0.0; b],
            dmean: vec![0.0; b * ACT],
            dv: vec![0.0; b],
            policy,
            value,
            head,
            pp,
            vp,
        }
    }

    /// One update; returns the loss (so that the work cannot be optimised away).
    pub fn step(&mut self) -> f32 {
        const CLIP: f32 = 0.2;
        const ENT_COEF: f32 = 0.01;
        const VF_COEF: f32 = 0.5;
        let b = PPO_BATCH as f32;
        let n_pol = self.policy.num_params();
        let (pp, log_std) = self.pp.split_at(n_pol);
        let mean = self.policy.forward(pp, &self.obs, &mut self.ws_p);
        self.head
            .log_prob(mean, log_std, &self.actions, &mut self.logp);
        let mut loss = 0.0;
        for i in 0..PPO_BATCH {
            let ratio = (self.logp[i] - self.old_logp[i]).exp();
            let a = self.adv[i];
            let unclipped = ratio * a;
            let clipped = ratio.clamp(1.0 - CLIP, 1.0 + CLIP) * a;
            // loss_i = -min(unclipped, clipped) / B; its gradient flows only through the
            // unclipped branch when that is the minimum.
            loss -= unclipped.min(clipped) / b;
            self.dlogp[i] = if unclipped <= clipped {
                -a * ratio / b
            } else {
                0.0
            };
        }
        loss -= ENT_COEF * self.head.entropy(log_std);
        self.gp.fill(0.0);
        self.dmean.fill(0.0);
        let (gpm, gls) = self.gp.split_at_mut(n_pol);
        self.head.log_prob_backward(
            mean,
            log_std,
            &self.actions,
            &self.dlogp,
            &mut self.dmean,
            gls,
        );
        self.head.entropy_backward(-ENT_COEF, gls);
        self.policy
            .backward(pp, &mut self.ws_p, &self.dmean, gpm, None);

        let v = self.value.forward(&self.vp, &self.obs, &mut self.ws_v);
        for ((dv, &vi), &ret) in self.dv.iter_mut().zip(v).zip(&self.returns) {
            let d = vi - ret;
            loss += VF_COEF * 0.5 * d * d / b;
            *dv = VF_COEF * d / b;
        }
        self.gv.fill(0.0);
        self.value
            .backward(&self.vp, &mut self.ws_v, &self.dv, &mut self.gv, None);
        clip_grad_norm(&mut [&mut self.gp, &mut self.gv], 0.5);
        self.adam_p.step(&mut self.pp, &self.gp);
        self.adam_v.step(&mut self.vp, &self.gv);
        loss
    }
}

/// State of the TD3 critic workload.
pub struct Td3CriticUpdate {
    critic: Mlp,
    params: Vec<f32>,
    grads: Vec<f32>,
    adam: Adam,
    ws: MlpWorkspace,
    inputs: Vec<f32>,
    targets: Vec<f32>,
    dq: Vec<f32>,
}

/// Batch size of the TD3 workload.
pub const TD3_BATCH: usize = 256;

impl Td3CriticUpdate {
    /// A critic with PyTorch's default init and a synthetic batch, from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = rng_from(seed);
        let critic = Mlp::new(&[OBS + ACT, 256, 256, 1], Activation::Relu).expect("valid widths");
        let mut params = critic.zeros();
        critic.init_fan_in_uniform(&mut params, &mut rng);
        Td3CriticUpdate {
            grads: critic.zeros(),
            adam: Adam::new(params.len(), AdamConfig::default()),
            ws: critic.workspace(),
            inputs: normals(&mut rng, TD3_BATCH * (OBS + ACT), 1.0),
            targets: normals(&mut rng, TD3_BATCH, 1.0),
            dq: vec![0.0; TD3_BATCH],
            critic,
            params,
        }
    }

    /// One update; returns the loss.
    pub fn step(&mut self) -> f32 {
        let q = self
            .critic
            .forward(&self.params, &self.inputs, &mut self.ws);
        let mut loss = 0.0;
        let b = TD3_BATCH as f32;
        for ((dq, &qi), &t) in self.dq.iter_mut().zip(q).zip(&self.targets) {
            let d = qi - t;
            loss += d * d / b;
            *dq = 2.0 * d / b;
        }
        self.grads.fill(0.0);
        self.critic
            .backward(&self.params, &mut self.ws, &self.dq, &mut self.grads, None);
        self.adam.step(&mut self.params, &self.grads);
        loss
    }
}

/// State of the inference workload.
pub struct PolicyInference {
    policy: Mlp,
    params: Vec<f32>,
    ws: MlpWorkspace,
    obs: Vec<f32>,
}

/// Observations per inference call.
pub const INFER_BATCH: usize = 8;

impl PolicyInference {
    /// A CleanRL-initialised policy and 8 synthetic observations, from `seed`.
    pub fn new(seed: u64) -> Self {
        let mut rng = rng_from(seed);
        let policy = Mlp::new(&[OBS, 64, 64, ACT], Activation::Tanh).expect("valid widths");
        let mut params = policy.zeros();
        policy.init_orthogonal(&mut params, GAIN_HIDDEN, GAIN_POLICY_OUTPUT, &mut rng);
        PolicyInference {
            ws: policy.workspace(),
            obs: normals(&mut rng, INFER_BATCH * OBS, 1.0),
            policy,
            params,
        }
    }

    /// One inference; returns the first action mean.
    pub fn step(&mut self) -> f32 {
        self.policy.forward(&self.params, &self.obs, &mut self.ws)[0]
    }
}

/// State of the Hessian-vector-product workload (not one of the [`Workload`]s; measured by
/// `cargo bench -p metarl-nn` beside the gradient it extends): the weighted log-likelihood of
/// the 17-64-64-6 tanh Gaussian policy over a batch of 64, its gradient
/// ([`PolicyHvp::gradient`]) and its exact Hessian-vector product ([`PolicyHvp::hvp`]).
pub struct PolicyHvp {
    policy: crate::policy::MlpPolicy,
    params: Vec<f32>,
    ws: crate::policy::PolicyWorkspace,
    obs: Vec<f32>,
    actions: Vec<f32>,
    weights: Vec<f32>,
    v: Vec<f32>,
    out: Vec<f32>,
}

impl PolicyHvp {
    /// A CleanRL-initialised policy, a synthetic batch of 64 and a random direction.
    pub fn new(seed: u64) -> Self {
        let mut rng = rng_from(seed);
        let net = Mlp::new(&[OBS, 64, 64, ACT], Activation::Tanh).expect("valid widths");
        let mut params = vec![0.0; net.num_params() + ACT];
        let np = net.num_params();
        net.init_orthogonal(&mut params[..np], GAIN_HIDDEN, GAIN_POLICY_OUTPUT, &mut rng);
        let policy = crate::policy::MlpPolicy::new(
            net,
            crate::policy::ActionHead::Gaussian(DiagGaussian::new(ACT)),
        )
        .expect("matching head");
        let n = policy.num_params();
        PolicyHvp {
            ws: policy.workspace(),
            obs: normals(&mut rng, PPO_BATCH * OBS, 1.0),
            actions: normals(&mut rng, PPO_BATCH * ACT, 1.0),
            weights: normals(&mut rng, PPO_BATCH, 1.0 / PPO_BATCH as f32),
            v: normals(&mut rng, n, 1.0),
            out: vec![0.0; n],
            policy,
            params,
        }
    }

    /// One gradient of the weighted log-likelihood; returns its first entry.
    pub fn gradient(&mut self) -> f32 {
        self.out.fill(0.0);
        self.policy.weighted_log_prob(
            &self.params,
            &self.obs,
            metarl_core::vec_env::Actions::Continuous(&self.actions),
            &self.weights,
            &mut self.ws,
            &mut self.out,
        );
        self.out[0]
    }

    /// One Hessian-vector product (without the gradient); returns its first entry.
    pub fn hvp(&mut self) -> f32 {
        self.out.fill(0.0);
        self.policy.weighted_log_prob_hvp(
            &self.params,
            &self.obs,
            metarl_core::vec_env::Actions::Continuous(&self.actions),
            &self.weights,
            &self.v,
            &mut self.ws,
            &mut self.out,
            None,
        );
        self.out[0]
    }
}

/// Calls `step` 20 times to warm up, then for at least `min_seconds` (in rounds of 16
/// calls), and returns calls per second: the timing loop of every workload, also used by the
/// workloads that live with their learners (`metarl_algos::td3::bench`).
pub fn rate(mut step: impl FnMut() -> f32, min_seconds: f64) -> f64 {
    for _ in 0..20 {
        std::hint::black_box(step());
    }
    let start = Instant::now();
    let mut n = 0u64;
    loop {
        // Check the clock every few calls: cheap next to the work, still precise.
        for _ in 0..16 {
            std::hint::black_box(step());
        }
        n += 16;
        let t = start.elapsed().as_secs_f64();
        if t >= min_seconds {
            return n as f64 / t;
        }
    }
}

/// Runs `workload` for at least `min_seconds` (after a short warm-up) on the calling thread
/// and returns updates (or inference calls) per second.
pub fn run_workload(workload: Workload, min_seconds: f64) -> f64 {
    match workload {
        Workload::Ppo => {
            let mut w = PpoUpdate::new(1);
            rate(|| w.step(), min_seconds)
        }
        Workload::Td3 => {
            let mut w = Td3CriticUpdate::new(1);
            rate(|| w.step(), min_seconds)
        }
        Workload::Infer => {
            let mut w = PolicyInference::new(1);
            rate(|| w.step(), min_seconds)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn workloads_parse_and_learn() {
        assert_eq!("td3".parse::<Workload>().unwrap(), Workload::Td3);
        assert!("sac".parse::<Workload>().is_err());
        // The update workloads really optimise: the loss on their fixed batch falls.
        let mut td3 = Td3CriticUpdate::new(3);
        let first = td3.step();
        let mut last = first;
        for _ in 0..200 {
            last = td3.step();
        }
        assert!(last < 0.5 * first, "TD3 critic loss {first} -> {last}");
        let mut ppo = PpoUpdate::new(3);
        let first = ppo.step();
        let mut last = first;
        for _ in 0..200 {
            last = ppo.step();
        }
        assert!(last < first, "PPO loss {first} -> {last}");
        let mut inf = PolicyInference::new(3);
        assert!(inf.step().is_finite());
        // With no minimum duration the runner still does (and counts) real work.
        for w in Workload::ALL {
            let rate = run_workload(w, 0.0);
            assert!(rate.is_finite() && rate > 0.0, "{w}: {rate}");
        }
    }
}
