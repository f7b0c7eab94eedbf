//! The PPO loss of one minibatch and its gradient, in the loss's own parts: the rows gathered
//! (advantages normalised), the clipped surrogate with the entropy bonus through the policy,
//! the (clipped) value loss through the value network, then the per-row sums turned into
//! means ([`MbStats`]).
//!
//! Every sum runs over the rows in minibatch order, accumulating in `f64`, and every per-row
//! term is computed in `f32` as CleanRL's PyTorch code does; the parts keep that order exactly
//! (a checkpoint resumes, and a refactor reproduces, the same bits).

use super::{Ppo, PpoConfig, RolloutBuffer};
use metarl_core::vec_env::ActionBatch;
use metarl_nn::{ActionHead, Mlp, MlpPolicy, MlpWorkspace};

/// Buffers of a minibatch step (not part of the learner's state).
#[derive(Default)]
pub(super) struct Scratch {
    /// Policy-network workspace (also used for rollouts and deterministic actions).
    pub(super) ws_p: MlpWorkspace,
    /// Value-network workspace (also used for rollouts).
    pub(super) ws_v: MlpWorkspace,
    rows: Minibatch,
    terms: LossTerms,
}

/// The rows of one minibatch, gathered from the rollout in minibatch order.
#[derive(Default)]
struct Minibatch {
    obs: Vec<f32>,
    /// Actions of a Gaussian policy (`rows * dim`)...
    act_f: Vec<f32>,
    /// ...or of a categorical one.
    act_d: Vec<usize>,
    old_logp: Vec<f32>,
    adv: Vec<f32>,
    ret: Vec<f32>,
    old_v: Vec<f32>,
}

/// Per-row terms of the loss and the gradients flowing back from it.
#[derive(Default)]
struct LossTerms {
    /// Log-probabilities of the actions under the current policy.
    logp: Vec<f32>,
    /// d loss / d logp.
    dlogp: Vec<f32>,
    /// d loss / d policy-network output.
    dout: Vec<f32>,
    /// d loss / d value.
    dv: Vec<f32>,
    /// Categorical entropy of each row, and d loss / d that entropy.
    ent: Vec<f32>,
    dent: Vec<f32>,
}

/// Per-minibatch loss terms: sums over rows while the loss is built, means after
/// [`MbStats::into_means`].
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct MbStats {
    pub(super) loss: f64,
    pub(super) pg_loss: f64,
    pub(super) v_loss: f64,
    pub(super) entropy: f64,
    pub(super) old_kl: f64,
    pub(super) kl: f64,
    pub(super) clipfrac: f64,
}

impl MbStats {
    /// Adds another minibatch's terms (an update's running sums over its minibatches).
    pub(super) fn add(&mut self, o: &MbStats) {
        self.loss += o.loss;
        self.pg_loss += o.pg_loss;
        self.v_loss += o.v_loss;
        self.entropy += o.entropy;
        self.old_kl += o.old_kl;
        self.kl += o.kl;
        self.clipfrac += o.clipfrac;
    }

    /// Turns the row sums of `m` rows into means (the entropy is a mean already) and adds
    /// them up to the total loss `pg - ent_coef * entropy + vf_coef * v`.
    fn into_means(mut self, m: usize, cfg: &PpoConfig) -> MbStats {
        let mfd = m as f64;
        self.pg_loss /= mfd;
        self.v_loss /= mfd;
        self.old_kl /= mfd;
        self.kl /= mfd;
        self.clipfrac /= mfd;
        self.loss = self.pg_loss - cfg.ent_coef * self.entropy + cfg.vf_coef * self.v_loss;
        self
    }
}

impl Ppo {
    /// Accumulates the gradient of the PPO loss over the rows `idx` of `buf` into `gp` / `gv`
    /// (which the caller zeroes) and returns the loss terms (per-minibatch means).
    pub(super) fn minibatch_grad(
        &mut self,
        buf: &RolloutBuffer,
        idx: &[usize],
        gp: &mut [f32],
        gv: &mut [f32],
    ) -> MbStats {
        let Ppo {
            config: cfg,
            policy,
            value_net,
            params,
            scratch: s,
            ..
        } = self;
        s.rows.gather(buf, idx, policy.head());
        if cfg.norm_adv && idx.len() > 1 {
            normalize_advantages(&mut s.rows.adv);
        }
        let mut st = policy_loss_grad(cfg, policy, &params.policy, s, gp);
        st.v_loss = value_loss_grad(cfg, value_net, &params.value, s, gv);
        st.into_means(idx.len(), cfg)
    }
}

impl Minibatch {
    /// Copies the rows `idx` of `buf` (observations, the actions of the policy's `head`,
    /// their log-probabilities and values at collection, advantages, returns).
    fn gather(&mut self, buf: &RolloutBuffer, idx: &[usize], head: ActionHead) {
        let d = buf.obs_dim;
        self.obs.clear();
        self.old_logp.clear();
        self.adv.clear();
        self.ret.clear();
        self.old_v.clear();
        for &r in idx {
            self.obs.extend_from_slice(&buf.obs[r * d..(r + 1) * d]);
            self.old_logp.push(buf.logprobs[r]);
            self.adv.push(buf.advantages[r]);
            self.ret.push(buf.returns[r]);
            self.old_v.push(buf.values[r]);
        }
        match (head, &buf.actions) {
            (ActionHead::Gaussian(g), ActionBatch::Continuous(a)) => {
                let ad = g.dim();
                self.act_f.clear();
                for &r in idx {
                    self.act_f.extend_from_slice(&a[r * ad..(r + 1) * ad]);
                }
            }
            (ActionHead::Categorical(_), ActionBatch::Discrete(a)) => {
                self.act_d.clear();
                self.act_d.extend(idx.iter().map(|&r| a[r]));
            }
            _ => unreachable!("Ppo::check_buffer matched the rollout's actions to the head"),
        }
    }
}

/// CleanRL's per-minibatch advantage normalisation: minus the mean, over the sample standard
/// deviation (`n - 1`) plus `1e-8`, in `f64`. Needs at least two rows.
fn normalize_advantages(adv: &mut [f32]) {
    let m = adv.len();
    let mean = adv.iter().map(|&a| f64::from(a)).sum::<f64>() / m as f64;
    let var = adv
        .iter()
        .map(|&a| (f64::from(a) - mean).powi(2))
        .sum::<f64>()
        / (m - 1) as f64;
    let sd = var.sqrt() + 1e-8;
    for a in adv {
        *a = ((f64::from(*a) - mean) / sd) as f32;
    }
}

/// The policy's part of the loss: the clipped surrogate and the entropy bonus of the gathered
/// rows, their gradient added into `gp` (network parameters, then a Gaussian's log-std).
/// Returns the row sums of the surrogate, the KL estimates and the clip count, and the mean
/// entropy.
///
/// The surrogate's gradient is [`MlpPolicy::weighted_log_prob`]'s with the weights `dlogp`,
/// written out here because those weights depend on the log-probabilities of the same forward
/// pass (the method takes them before its own forward pass: using it would cost a second
/// one), and because a categorical's entropy gradient joins `d loss / d output` before the one
/// backward pass through the network: a second backward pass would add the two gradients into
/// `gp` in another order and change its bits.
fn policy_loss_grad(
    cfg: &PpoConfig,
    policy: &MlpPolicy,
    params: &[f32],
    s: &mut Scratch,
    gp: &mut [f32],
) -> MbStats {
    let m = s.rows.adv.len();
    let net = policy.net();
    let np = net.num_params();
    let (pp, log_std) = params.split_at(np);
    let (gp_net, gp_log_std) = gp.split_at_mut(np);
    let out = net.forward(pp, &s.rows.obs, &mut s.ws_p);
    let t = &mut s.terms;
    t.logp.resize(m, 0.0);
    t.dlogp.resize(m, 0.0);
    t.dout.clear();
    t.dout.resize(out.len(), 0.0);
    let entropy = log_probs_and_entropy(policy.head(), out, log_std, &s.rows, t);
    let mut st = MbStats {
        entropy,
        ..MbStats::default()
    };
    surrogate(&s.rows, t, cfg.clip_coef as f32, &mut st);
    head_backward(
        policy.head(),
        out,
        log_std,
        &s.rows,
        t,
        cfg.ent_coef as f32,
        gp_log_std,
    );
    net.backward(pp, &mut s.ws_p, &t.dout, gp_net, None);
    st
}

/// The log-probabilities of the rows' actions under the policy output `out` (into `t.logp`)
/// and the mean entropy: a Gaussian's from its log-std alone, a categorical's averaged over
/// the rows.
fn log_probs_and_entropy(
    head: ActionHead,
    out: &[f32],
    log_std: &[f32],
    rows: &Minibatch,
    t: &mut LossTerms,
) -> f64 {
    match head {
        ActionHead::Gaussian(g) => {
            g.log_prob(out, log_std, &rows.act_f, &mut t.logp);
            f64::from(g.entropy(log_std))
        }
        ActionHead::Categorical(c) => {
            let m = rows.act_d.len();
            c.log_prob(out, &rows.act_d, &mut t.logp);
            t.ent.resize(m, 0.0);
            c.entropy(out, &mut t.ent);
            t.ent.iter().map(|&e| f64::from(e)).sum::<f64>() / m as f64
        }
    }
}

/// The clipped surrogate `max(-A r, -A clip(r, 1 - eps, 1 + eps))` of every row (ratio `r`
/// of the new probability to the collecting one), summed into `st` with both KL estimates
/// and the count of rows whose ratio left the clip range; its gradient with respect to each
/// log-probability (already divided by the row count: the loss is a mean) into `t.dlogp`.
fn surrogate(rows: &Minibatch, t: &mut LossTerms, clip: f32, st: &mut MbStats) {
    let m = t.logp.len();
    let mf = m as f32;
    for i in 0..m {
        let logratio = t.logp[i] - rows.old_logp[i];
        let ratio = logratio.exp();
        let a = rows.adv[i];
        let l1 = -a * ratio;
        let l2 = -a * ratio.clamp(1.0 - clip, 1.0 + clip);
        st.pg_loss += f64::from(l1.max(l2));
        // The max picks the unclipped term unless clipping made the loss larger; only
        // then does the sample stop contributing gradient.
        t.dlogp[i] = if l1 >= l2 { -a * ratio / mf } else { 0.0 };
        st.old_kl += f64::from(-logratio);
        st.kl += f64::from((ratio - 1.0) - logratio);
        if (ratio - 1.0).abs() > clip {
            st.clipfrac += 1.0;
        }
    }
}

/// Carries `t.dlogp` and the entropy bonus (`-ent_coef` times the mean entropy) back through
/// the head: into `t.dout` (d loss / d network output) and, for a Gaussian, whose entropy
/// depends on the log-std alone, into the log-std gradient `g_log_std`.
fn head_backward(
    head: ActionHead,
    out: &[f32],
    log_std: &[f32],
    rows: &Minibatch,
    t: &mut LossTerms,
    ent_coef: f32,
    g_log_std: &mut [f32],
) {
    match head {
        ActionHead::Gaussian(g) => {
            g.log_prob_backward(out, log_std, &rows.act_f, &t.dlogp, &mut t.dout, g_log_std);
            g.entropy_backward(-ent_coef, g_log_std);
        }
        ActionHead::Categorical(c) => {
            c.log_prob_backward(out, &rows.act_d, &t.dlogp, &mut t.dout);
            if ent_coef != 0.0 {
                let m = rows.act_d.len();
                t.dent.clear();
                t.dent.resize(m, -ent_coef / m as f32);
                c.entropy_backward(out, &t.dent, &mut t.dout);
            }
        }
    }
}

/// The value part of the loss: the row sum of `0.5 * (V - R)^2` (clipped around the
/// collecting values with `clip_vloss`), its gradient times `vf_coef` (divided by the row
/// count) carried back into `gv`.
fn value_loss_grad(
    cfg: &PpoConfig,
    net: &Mlp,
    params: &[f32],
    s: &mut Scratch,
    gv: &mut [f32],
) -> f64 {
    let m = s.rows.ret.len();
    let mf = m as f32;
    let clip = cfg.clip_coef as f32;
    let vf = cfg.vf_coef as f32;
    let v = net.forward(params, &s.rows.obs, &mut s.ws_v);
    let dv = &mut s.terms.dv;
    dv.resize(m, 0.0);
    let mut v_loss = 0.0;
    for (i, &vi) in v.iter().enumerate().take(m) {
        let (loss, grad) = value_error(vi, s.rows.ret[i], s.rows.old_v[i], clip, cfg.clip_vloss);
        v_loss += 0.5 * f64::from(loss);
        dv[i] = vf * grad / mf;
    }
    net.backward(params, &mut s.ws_v, dv, gv, None);
    v_loss
}

/// One row's squared value error and `d(error^2 / 2) / dV`. Clipped (CleanRL's `clip_vloss`),
/// the loss is the larger of the plain error and that of the value moved at most `clip` from
/// the collecting one `old_v`; the clipped term passes gradient only while the clamp is
/// inactive.
fn value_error(v: f32, ret: f32, old_v: f32, clip: f32, clip_vloss: bool) -> (f32, f32) {
    let e1 = v - ret;
    let l1 = e1 * e1;
    if !clip_vloss {
        return (l1, e1);
    }
    let dvi = v - old_v;
    let vc = old_v + dvi.clamp(-clip, clip);
    let e2 = vc - ret;
    let l2 = e2 * e2;
    if l1 >= l2 {
        (l1, e1)
    } else if dvi.abs() < clip {
        (l2, e2)
    } else {
        (l2, 0.0)
    }
}
