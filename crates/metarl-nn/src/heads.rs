//! Action distributions on top of a network's output: a diagonal Gaussian with a
//! state-independent log-std parameter, its tanh-squashed variant, and a categorical over
//! logits.
//!
//! All batch quantities are row-major (`batch x dim`). Every `*_backward` function *adds* into
//! its gradient outputs, like the layers, so a loss made of several terms (PPO's surrogate plus
//! entropy bonus) accumulates into one buffer.

use metarl_core::Rng;
use rand::Rng as _;
use rand_distr::StandardNormal;

/// `ln(2π) / 2`.
const HALF_LN_2PI: f32 = 0.918_938_5;

/// A diagonal Gaussian `N(mean, diag(exp(log_std))²)` whose `log_std` is a parameter vector of
/// length `dim` shared by every state (CleanRL's continuous PPO). Keep `log_std` in the same
/// flat buffer as the mean network (e.g. the last `dim` entries of the policy parameters) so
/// the policy stays one vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DiagGaussian {
    dim: usize,
}

impl DiagGaussian {
    /// A Gaussian over `dim`-dimensional actions.
    pub fn new(dim: usize) -> Self {
        DiagGaussian { dim }
    }

    /// Action dimension (also the number of `log_std` parameters).
    pub fn dim(&self) -> usize {
        self.dim
    }

    fn check(&self, mean: &[f32], log_std: &[f32], other: &[f32]) -> usize {
        assert_eq!(
            log_std.len(),
            self.dim,
            "log_std must have one entry per action dimension"
        );
        assert!(
            mean.len().is_multiple_of(self.dim),
            "mean must be batch x dim"
        );
        assert_eq!(
            other.len(),
            mean.len(),
            "actions must have the shape of mean"
        );
        mean.len() / self.dim
    }

    /// Draws `actions = mean + exp(log_std) * eps`, `eps ~ N(0, I)`.
    pub fn sample(&self, mean: &[f32], log_std: &[f32], rng: &mut Rng, actions: &mut [f32]) {
        self.check(mean, log_std, actions);
        for (row_a, row_m) in actions
            .chunks_exact_mut(self.dim)
            .zip(mean.chunks_exact(self.dim))
        {
            for ((a, &m), &ls) in row_a.iter_mut().zip(row_m).zip(log_std) {
                let eps: f32 = rng.sample(StandardNormal);
                *a = m + ls.exp() * eps;
            }
        }
    }

    /// `out[b] = log N(actions[b]; mean[b], exp(log_std)²)`, summed over dimensions.
    pub fn log_prob(&self, mean: &[f32], log_std: &[f32], actions: &[f32], out: &mut [f32]) {
        let batch = self.check(mean, log_std, actions);
        assert_eq!(out.len(), batch, "out must have one entry per row");
        let norm: f32 = log_std.iter().sum::<f32>() + self.dim as f32 * HALF_LN_2PI;
        for ((o, row_m), row_a) in out
            .iter_mut()
            .zip(mean.chunks_exact(self.dim))
            .zip(actions.chunks_exact(self.dim))
        {
            let mut q = 0.0;
            for ((&m, &a), &ls) in row_m.iter().zip(row_a).zip(log_std) {
                let u = (a - m) * (-ls).exp();
                q += u * u;
            }
            *o = -0.5 * q - norm;
        }
    }

    /// Entropy of the distribution, the same for every state: `sum(log_std) + dim (1 + ln 2π)/2`.
    pub fn entropy(&self, log_std: &[f32]) -> f32 {
        assert_eq!(
            log_std.len(),
            self.dim,
            "log_std must have one entry per action dimension"
        );
        log_std.iter().sum::<f32>() + self.dim as f32 * (0.5 + HALF_LN_2PI)
    }

    /// Given `grad_logp[b] = dL/d log_prob[b]`, adds `dL/dmean` (`batch x dim`) into
    /// `grad_mean` and `dL/dlog_std` into `grad_log_std`:
    /// `d logp/dmean = (a - mean) / σ²`, `d logp/dlog σ = ((a - mean)/σ)² - 1`.
    pub fn log_prob_backward(
        &self,
        mean: &[f32],
        log_std: &[f32],
        actions: &[f32],
        grad_logp: &[f32],
        grad_mean: &mut [f32],
        grad_log_std: &mut [f32],
    ) {
        let batch = self.check(mean, log_std, actions);
        assert_eq!(
            grad_logp.len(),
            batch,
            "grad_logp must have one entry per row"
        );
        assert_eq!(
            grad_mean.len(),
            mean.len(),
            "grad_mean must have the shape of mean"
        );
        assert_eq!(
            grad_log_std.len(),
            self.dim,
            "grad_log_std must have length dim"
        );
        let d = self.dim;
        for b in 0..batch {
            let g = grad_logp[b];
            for k in 0..d {
                let inv_std = (-log_std[k]).exp();
                let u = (actions[b * d + k] - mean[b * d + k]) * inv_std;
                grad_mean[b * d + k] += g * u * inv_std;
                grad_log_std[k] += g * (u * u - 1.0);
            }
        }
    }

    /// The R-operator of [`DiagGaussian::log_prob_backward`] for a constant `grad_logp`: given
    /// the directional derivatives `r_mean` of the mean (`batch x dim`) and `r_log_std` of the
    /// log-std, adds `R{dL/dmean}` into `r_grad_mean` and `R{dL/dlog_std}` into
    /// `r_grad_log_std`. With `u = (a - mean)/σ` and `g = grad_logp[b]`:
    /// `R{dL/dmean} = -g (R{mean} + 2 (a - mean) R{log σ}) / σ²` and
    /// `R{dL/dlog σ} = -2 g u (R{mean}/σ + u R{log σ})`. Used for Hessian-vector products of
    /// a weighted log-likelihood (see [`crate::policy`]).
    // Rows and dimensions index four buffers at once; iterators would hide the layout.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    pub fn log_prob_r_backward(
        &self,
        mean: &[f32],
        log_std: &[f32],
        actions: &[f32],
        grad_logp: &[f32],
        r_mean: &[f32],
        r_log_std: &[f32],
        r_grad_mean: &mut [f32],
        r_grad_log_std: &mut [f32],
    ) {
        let batch = self.check(mean, log_std, actions);
        assert_eq!(
            grad_logp.len(),
            batch,
            "grad_logp must have one entry per row"
        );
        assert_eq!(
            r_mean.len(),
            mean.len(),
            "r_mean must have the shape of mean"
        );
        assert_eq!(r_log_std.len(), self.dim, "r_log_std must have length dim");
        assert_eq!(
            r_grad_mean.len(),
            mean.len(),
            "r_grad_mean must have the shape of mean"
        );
        assert_eq!(
            r_grad_log_std.len(),
            self.dim,
            "r_grad_log_std must have length dim"
        );
        let d = self.dim;
        for b in 0..batch {
            let g = grad_logp[b];
            for k in 0..d {
                let inv_std = (-log_std[k]).exp();
                let i = b * d + k;
                let u = (actions[i] - mean[i]) * inv_std;
                let (rm, rs) = (r_mean[i], r_log_std[k]);
                r_grad_mean[i] -= g * (rm + 2.0 * (actions[i] - mean[i]) * rs) * inv_std * inv_std;
                r_grad_log_std[k] -= 2.0 * g * u * (rm * inv_std + u * rs);
            }
        }
    }

    /// Adds `grad_entropy * d entropy / d log_std` (which is 1 per dimension) into
    /// `grad_log_std`.
    pub fn entropy_backward(&self, grad_entropy: f32, grad_log_std: &mut [f32]) {
        assert_eq!(
            grad_log_std.len(),
            self.dim,
            "grad_log_std must have length dim"
        );
        for g in grad_log_std {
            *g += grad_entropy;
        }
    }
}

/// `ln(1 - tanh(u)²)` computed stably as `2 (ln 2 - u - softplus(-2u))` for `u >= 0` (it is
/// even in `u`), so that it stays finite where `tanh(u)` rounds to ±1.
#[inline]
fn log_one_minus_tanh_sq(u: f32) -> f32 {
    let a = u.abs();
    2.0 * (std::f32::consts::LN_2 - a - (-2.0 * a).exp().ln_1p())
}

/// A tanh-squashed diagonal Gaussian: `u ~ N(mean, σ²)`, `action = tanh(u)` in `(-1, 1)^dim`,
/// with density `log p(a) = log N(u) - sum ln(1 - tanh(u)²)` (change of variables). Keep the
/// pre-squash sample `u`: inverting tanh near ±1 loses all precision.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TanhGaussian {
    base: DiagGaussian,
}

impl TanhGaussian {
    /// A squashed Gaussian over `dim`-dimensional actions.
    pub fn new(dim: usize) -> Self {
        TanhGaussian {
            base: DiagGaussian::new(dim),
        }
    }

    /// Action dimension.
    pub fn dim(&self) -> usize {
        self.base.dim
    }

    /// The underlying Gaussian over pre-squash values.
    pub fn base(&self) -> DiagGaussian {
        self.base
    }

    /// Draws pre-squash samples `pre` and the squashed actions `actions = tanh(pre)`.
    pub fn sample(
        &self,
        mean: &[f32],
        log_std: &[f32],
        rng: &mut Rng,
        pre: &mut [f32],
        actions: &mut [f32],
    ) {
        self.base.sample(mean, log_std, rng, pre);
        assert_eq!(
            actions.len(),
            pre.len(),
            "actions must have the shape of mean"
        );
        for (a, &u) in actions.iter_mut().zip(pre.iter()) {
            *a = u.tanh();
        }
    }

    /// `out[b] = log p(tanh(pre[b]))` including the change-of-variables correction.
    pub fn log_prob(&self, mean: &[f32], log_std: &[f32], pre: &[f32], out: &mut [f32]) {
        self.base.log_prob(mean, log_std, pre, out);
        for (o, row) in out.iter_mut().zip(pre.chunks_exact(self.base.dim)) {
            *o -= row.iter().map(|&u| log_one_minus_tanh_sq(u)).sum::<f32>();
        }
    }

    /// Gradients of [`TanhGaussian::log_prob`] w.r.t. `mean` and `log_std` for fixed `pre`
    /// (as when re-scoring stored samples in PPO): the correction does not depend on the
    /// parameters then, so these equal the base Gaussian's.
    pub fn log_prob_backward(
        &self,
        mean: &[f32],
        log_std: &[f32],
        pre: &[f32],
        grad_logp: &[f32],
        grad_mean: &mut [f32],
        grad_log_std: &mut [f32],
    ) {
        self.base
            .log_prob_backward(mean, log_std, pre, grad_logp, grad_mean, grad_log_std);
    }

    /// `atanh` of actions clamped just inside `(-1, 1)`, to score actions that were not
    /// sampled here (the clamp bounds the pre-squash value at about ±9).
    pub fn pre_from_actions(actions: &[f32], pre: &mut [f32]) {
        assert_eq!(
            actions.len(),
            pre.len(),
            "pre must have the shape of actions"
        );
        let lim = 1.0 - 1e-7;
        for (u, &a) in pre.iter_mut().zip(actions) {
            *u = (a.clamp(-lim, lim) as f64).atanh() as f32;
        }
    }
}

/// A categorical distribution over `n` classes parameterised by unnormalised logits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Categorical {
    n: usize,
}

impl Categorical {
    /// A categorical over `n` classes (`n >= 1`).
    pub fn new(n: usize) -> Self {
        assert!(n >= 1, "a categorical needs at least one class");
        Categorical { n }
    }

    /// Number of classes.
    pub fn classes(&self) -> usize {
        self.n
    }

    fn rows(&self, logits: &[f32]) -> usize {
        assert!(
            logits.len().is_multiple_of(self.n),
            "logits must be batch x classes"
        );
        logits.len() / self.n
    }

    /// Writes `log softmax(logits)` of one row into `out` (max-shifted, so large logits do not
    /// overflow).
    pub fn log_softmax_row(row: &[f32], out: &mut [f32]) {
        let (m, ls) = Self::shifted_lse(row);
        for (o, &x) in out.iter_mut().zip(row) {
            *o = (x - m) - ls;
        }
    }

    /// `(max, ln sum exp(row - max))`. Log-probabilities are then `(x - max) - ln_sum`, which
    /// keeps full precision even for logits of magnitude 1000 (where `x - lse` would cancel).
    fn shifted_lse(row: &[f32]) -> (f32, f32) {
        let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        (m, row.iter().map(|&x| (x - m).exp()).sum::<f32>().ln())
    }

    fn check_action(&self, a: usize) {
        assert!(a < self.n, "action {a} out of range for {} classes", self.n);
    }

    /// `out[b] = log p(actions[b])`.
    pub fn log_prob(&self, logits: &[f32], actions: &[usize], out: &mut [f32]) {
        let batch = self.rows(logits);
        assert_eq!(actions.len(), batch, "one action per row");
        assert_eq!(out.len(), batch, "one output per row");
        for ((o, row), &a) in out.iter_mut().zip(logits.chunks_exact(self.n)).zip(actions) {
            self.check_action(a);
            let (m, ls) = Self::shifted_lse(row);
            *o = (row[a] - m) - ls;
        }
    }

    /// `out[b] = -sum_k p_k log p_k` for each row.
    pub fn entropy(&self, logits: &[f32], out: &mut [f32]) {
        assert_eq!(out.len(), self.rows(logits), "one output per row");
        for (o, row) in out.iter_mut().zip(logits.chunks_exact(self.n)) {
            let (m, ls) = Self::shifted_lse(row);
            *o = -row
                .iter()
                .map(|&x| ((x - m) - ls).exp() * ((x - m) - ls))
                .sum::<f32>();
        }
    }

    /// Draws one class per row by inverting the CDF of `softmax(logits)`.
    pub fn sample(&self, logits: &[f32], rng: &mut Rng, out: &mut [usize]) {
        assert_eq!(out.len(), self.rows(logits), "one output per row");
        for (o, row) in out.iter_mut().zip(logits.chunks_exact(self.n)) {
            let m = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let total: f32 = row.iter().map(|&x| (x - m).exp()).sum();
            let target = rng.random::<f32>() * total;
            let mut acc = 0.0;
            // Falls back to the last class with positive mass if rounding leaves
            // `target` above the running sum.
            *o = self.n - 1;
            for (k, &x) in row.iter().enumerate() {
                acc += (x - m).exp();
                if target < acc {
                    *o = k;
                    break;
                }
            }
        }
    }

    /// Adds `grad_logp[b] * (onehot(a_b) - softmax(logits_b))` into `grad_logits`.
    pub fn log_prob_backward(
        &self,
        logits: &[f32],
        actions: &[usize],
        grad_logp: &[f32],
        grad_logits: &mut [f32],
    ) {
        let batch = self.rows(logits);
        assert_eq!(actions.len(), batch, "one action per row");
        assert_eq!(grad_logp.len(), batch, "one gradient per row");
        assert_eq!(
            grad_logits.len(),
            logits.len(),
            "grad_logits must have the shape of logits"
        );
        for b in 0..batch {
            let row = &logits[b * self.n..(b + 1) * self.n];
            let grow = &mut grad_logits[b * self.n..(b + 1) * self.n];
            let a = actions[b];
            self.check_action(a);
            let (m, ls) = Self::shifted_lse(row);
            for (k, (g, &x)) in grow.iter_mut().zip(row).enumerate() {
                let p = ((x - m) - ls).exp();
                let onehot = if k == a { 1.0 } else { 0.0 };
                *g += grad_logp[b] * (onehot - p);
            }
        }
    }

    /// The R-operator of [`Categorical::log_prob_backward`] for a constant `grad_logp`: given
    /// the directional derivative `r_logits` of the logits, adds `R{dL/dlogits}` into
    /// `r_grad_logits`: `-grad_logp[b] (p ⊙ R{z} - p (p · R{z}))` (the softmax Jacobian; the
    /// one-hot term is constant).
    pub fn log_prob_r_backward(
        &self,
        logits: &[f32],
        actions: &[usize],
        grad_logp: &[f32],
        r_logits: &[f32],
        r_grad_logits: &mut [f32],
    ) {
        let batch = self.rows(logits);
        assert_eq!(actions.len(), batch, "one action per row");
        assert_eq!(grad_logp.len(), batch, "one gradient per row");
        assert_eq!(
            r_logits.len(),
            logits.len(),
            "r_logits must have the shape of logits"
        );
        assert_eq!(
            r_grad_logits.len(),
            logits.len(),
            "r_grad_logits must have the shape of logits"
        );
        let n = self.n;
        for b in 0..batch {
            self.check_action(actions[b]);
            let row = &logits[b * n..(b + 1) * n];
            let rrow = &r_logits[b * n..(b + 1) * n];
            let (m, ls) = Self::shifted_lse(row);
            let p_dot_r: f32 = row
                .iter()
                .zip(rrow)
                .map(|(&x, &r)| ((x - m) - ls).exp() * r)
                .sum();
            for ((o, &x), &r) in r_grad_logits[b * n..(b + 1) * n]
                .iter_mut()
                .zip(row)
                .zip(rrow)
            {
                let p = ((x - m) - ls).exp();
                *o -= grad_logp[b] * p * (r - p_dot_r);
            }
        }
    }

    /// Adds `grad_entropy[b] * dH_b/dlogits_b` into `grad_logits`, where
    /// `dH/dlogit_k = -p_k (log p_k + H)`.
    pub fn entropy_backward(&self, logits: &[f32], grad_entropy: &[f32], grad_logits: &mut [f32]) {
        let batch = self.rows(logits);
        assert_eq!(grad_entropy.len(), batch, "one gradient per row");
        assert_eq!(
            grad_logits.len(),
            logits.len(),
            "grad_logits must have the shape of logits"
        );
        for b in 0..batch {
            let row = &logits[b * self.n..(b + 1) * self.n];
            let grow = &mut grad_logits[b * self.n..(b + 1) * self.n];
            let (m, ls) = Self::shifted_lse(row);
            let h: f32 = -row
                .iter()
                .map(|&x| ((x - m) - ls).exp() * ((x - m) - ls))
                .sum::<f32>();
            for (g, &x) in grow.iter_mut().zip(row) {
                let lp = (x - m) - ls;
                *g += grad_entropy[b] * (-lp.exp() * (lp + h));
            }
        }
    }
}
