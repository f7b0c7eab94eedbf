//! A stochastic policy as one flat vector — an [`Mlp`] followed by an action head — and the
//! derivatives of a *weighted log-likelihood* `J(θ) = sum_b w_b log π_θ(a_b | x_b)` of a fixed
//! batch: its value, its gradient, and exact Hessian-vector products `H v`.
//!
//! Every policy-gradient surrogate on frozen samples is such a `J`: REINFORCE with a baseline is
//! `w_b = -A_b / N`, and second-order MAML needs `H v` of it to differentiate through an inner
//! policy-gradient step.
//!
//! **Parameter layout** (PPO's): the MLP's parameters, then, for a Gaussian head, the `dim`
//! state-independent log-std entries.
//!
//! **Hessian-vector products** are computed by forward-over-reverse differentiation
//! (Pearlmutter 1994, the R-operator): a forward pass, an R-forward pass giving the directional
//! derivative of the network output along `v` ([`Mlp::r_forward`]), the head's gradient and its
//! R-derivative ([`DiagGaussian::log_prob_r_backward`], [`Categorical::log_prob_r_backward`]),
//! then one backward sweep that carries the gradient and its R-derivative together
//! ([`Mlp::r_backward`]). The result is exact up to rounding (no finite differences, no
//! first-order approximation) and costs a small constant multiple of one gradient
//! ([`crate::bench::PolicyHvp`]; `cargo bench -p metarl-nn -- policy_` measures both).

use crate::heads::{Categorical, DiagGaussian};
use crate::mlp::{Mlp, MlpRWorkspace, MlpWorkspace};
use metarl_core::vec_env::Actions;
use metarl_core::{Error, Result};

/// The action distribution on top of the policy network.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionHead {
    /// Diagonal Gaussian with state-independent log-std (the last `dim` parameters).
    Gaussian(DiagGaussian),
    /// Categorical over the network's outputs as logits.
    Categorical(Categorical),
}

/// An MLP policy: network shape and head. Parameters live in one caller-owned slice of
/// [`MlpPolicy::num_params`] floats.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpPolicy {
    net: Mlp,
    head: ActionHead,
}

/// Buffers an [`MlpPolicy`] reuses between calls.
#[derive(Clone, Debug, Default)]
pub struct PolicyWorkspace {
    mlp: MlpWorkspace,
    r: MlpRWorkspace,
    grad_out: Vec<f32>,
    r_grad_out: Vec<f32>,
    r_out: Vec<f32>,
    logp: Vec<f32>,
    log_std_grad: Vec<f32>,
}

impl MlpPolicy {
    /// A policy from a network and a head; the network's output width must be the head's
    /// dimension (Gaussian) or number of classes (categorical).
    pub fn new(net: Mlp, head: ActionHead) -> Result<Self> {
        let want = match head {
            ActionHead::Gaussian(g) => g.dim(),
            ActionHead::Categorical(c) => c.classes(),
        };
        if net.output_dim() != want {
            return Err(Error::invalid(
                "policy network output width",
                net.output_dim(),
                format!("{want}, the action head's dimension"),
            ));
        }
        Ok(MlpPolicy { net, head })
    }

    /// The network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// The head.
    pub fn head(&self) -> ActionHead {
        self.head
    }

    /// Network parameters plus, for a Gaussian, the log-std.
    pub fn num_params(&self) -> usize {
        self.net.num_params() + self.extra()
    }

    fn extra(&self) -> usize {
        match self.head {
            ActionHead::Gaussian(g) => g.dim(),
            ActionHead::Categorical(_) => 0,
        }
    }

    /// A workspace for this policy.
    pub fn workspace(&self) -> PolicyWorkspace {
        PolicyWorkspace::default()
    }

    fn check(&self, params: &[f32], obs: &[f32], actions: Actions<'_>, weights: &[f32]) {
        assert_eq!(
            params.len(),
            self.num_params(),
            "policy parameters have the wrong length"
        );
        let d = self.net.input_dim();
        assert!(
            obs.len().is_multiple_of(d),
            "observations must be batch x {d} (got {} values)",
            obs.len()
        );
        let batch = obs.len() / d;
        assert_eq!(weights.len(), batch, "one weight per observation row");
        match (self.head, actions) {
            (ActionHead::Gaussian(g), Actions::Continuous(a)) => {
                assert_eq!(a.len(), batch * g.dim(), "actions must be batch x dim")
            }
            (ActionHead::Categorical(_), Actions::Discrete(a)) => {
                assert_eq!(a.len(), batch, "one action per observation row")
            }
            _ => panic!("actions do not match the policy's head"),
        }
    }

    /// Forward pass and the head's `dJ/d(output)` into `ws.grad_out`; returns `J`. Adds the
    /// log-std gradient into `grad_extra` if given.
    fn forward_head(
        &self,
        params: &[f32],
        obs: &[f32],
        actions: Actions<'_>,
        weights: &[f32],
        ws: &mut PolicyWorkspace,
        grad_extra: Option<&mut [f32]>,
    ) -> f64 {
        let np = self.net.num_params();
        let out = self.net.forward(&params[..np], obs, &mut ws.mlp);
        let PolicyWorkspace {
            grad_out,
            logp,
            log_std_grad,
            ..
        } = ws;
        logp.clear();
        logp.resize(weights.len(), 0.0);
        grad_out.clear();
        grad_out.resize(out.len(), 0.0);
        match (self.head, actions) {
            (ActionHead::Gaussian(g), Actions::Continuous(a)) => {
                let log_std = &params[np..];
                g.log_prob(out, log_std, a, logp);
                let gl = match grad_extra {
                    Some(gl) => gl,
                    None => {
                        log_std_grad.clear();
                        log_std_grad.resize(g.dim(), 0.0);
                        &mut log_std_grad[..]
                    }
                };
                g.log_prob_backward(out, log_std, a, weights, grad_out, gl);
            }
            (ActionHead::Categorical(c), Actions::Discrete(a)) => {
                c.log_prob(out, a, logp);
                c.log_prob_backward(out, a, weights, grad_out);
            }
            _ => unreachable!("checked by MlpPolicy::check"),
        }
        logp.iter()
            .zip(weights)
            .map(|(&l, &w)| f64::from(l) * f64::from(w))
            .sum()
    }

    /// `J = sum_b w_b log π(a_b | obs_b)`; adds `dJ/dparams` into `grad` (zero it first for a
    /// fresh gradient).
    pub fn weighted_log_prob(
        &self,
        params: &[f32],
        obs: &[f32],
        actions: Actions<'_>,
        weights: &[f32],
        ws: &mut PolicyWorkspace,
        grad: &mut [f32],
    ) -> f64 {
        self.check(params, obs, actions, weights);
        assert_eq!(
            grad.len(),
            self.num_params(),
            "gradient has the wrong length"
        );
        let np = self.net.num_params();
        let (g_net, g_extra) = grad.split_at_mut(np);
        let j = self.forward_head(params, obs, actions, weights, ws, Some(g_extra));
        let PolicyWorkspace { mlp, grad_out, .. } = ws;
        self.net.backward(&params[..np], mlp, grad_out, g_net, None);
        j
    }

    /// The exact Hessian-vector product of `J` at `params` along `v`: adds `H v` (`H =
    /// d²J/dparams²`) into `hv` and, if given, `dJ/dparams` into `grad` (one sweep computes
    /// both). Returns `J`. For a loss `L = -J` negate the result (or the weights).
    #[allow(clippy::too_many_arguments)]
    pub fn weighted_log_prob_hvp(
        &self,
        params: &[f32],
        obs: &[f32],
        actions: Actions<'_>,
        weights: &[f32],
        v: &[f32],
        ws: &mut PolicyWorkspace,
        hv: &mut [f32],
        grad: Option<&mut [f32]>,
    ) -> f64 {
        self.check(params, obs, actions, weights);
        let n = self.num_params();
        assert_eq!(v.len(), n, "direction has the wrong length");
        assert_eq!(hv.len(), n, "Hessian-vector product has the wrong length");
        let np = self.net.num_params();
        let (g_net, g_extra) = match grad {
            Some(g) => {
                assert_eq!(g.len(), n, "gradient has the wrong length");
                let (a, b) = g.split_at_mut(np);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        let j = self.forward_head(params, obs, actions, weights, ws, g_extra);
        let (p_net, v_net) = (&params[..np], &v[..np]);
        let PolicyWorkspace {
            mlp,
            r,
            grad_out,
            r_grad_out,
            r_out,
            ..
        } = ws;
        let rout = self.net.r_forward(p_net, v_net, mlp, r);
        r_out.clear();
        r_out.extend_from_slice(rout);
        r_grad_out.clear();
        r_grad_out.resize(r_out.len(), 0.0);
        let (hv_net, hv_extra) = hv.split_at_mut(np);
        let out = mlp.output();
        match (self.head, actions) {
            (ActionHead::Gaussian(g), Actions::Continuous(a)) => {
                g.log_prob_r_backward(
                    out,
                    &params[np..],
                    a,
                    weights,
                    r_out,
                    &v[np..],
                    r_grad_out,
                    hv_extra,
                );
            }
            (ActionHead::Categorical(c), Actions::Discrete(a)) => {
                c.log_prob_r_backward(out, a, weights, r_out, r_grad_out);
            }
            _ => unreachable!("checked by MlpPolicy::check"),
        }
        self.net
            .r_backward(p_net, v_net, mlp, r, grad_out, r_grad_out, g_net, hv_net);
        j
    }
}
