//! MQL's propensity model: an L2-regularised logistic regression that tells meta-training
//! context features (label +1) from new-task ones (label -1), the importance weights it gives
//! the meta-training data, and their effective sample size.
//!
//! The model is `P(meta | x) = σ(w·x + b)`, fitted by minimising scikit-learn's objective
//!
//! ```text
//! 0.5 ||w||² + C Σ_i log(1 + exp(-y_i (w·x_i + b)))      (y_i in {-1, +1}, b not penalised)
//! ```
//!
//! with Newton's method (iteratively reweighted least squares) and a backtracking line search.
//! The objective is strictly convex in `w` and, whenever both labels occur, in `b` too, so
//! Newton converges to the unique optimum in a handful of steps at MQL's sizes (tens of
//! features, a few thousand samples). Features can be standardised first (pooled mean and
//! standard deviation), which keeps `C` meaningful whatever the scale of the context.
//!
//! The weight of a meta-training sample is the density ratio
//! `β(x) = P(new | x) / P(meta | x) = exp(-(w·x + b))` (with `p = P(new | x)`, `β = p / (1 - p)`),
//! computed as MQL's code does: the logit is clamped below at `-beta_clip` (so `β <= e^clip`)
//! and weights under `min_beta` are set to 0. The normalised effective sample size
//! `ESS = (Σ β)² / (n Σ β²)` is 1 when every weight is equal and near `1/n` when one sample
//! carries all the weight; MQL's proximal coefficient is `λ = 1 - ESS`.

use metarl_core::validate::{Validate, at_least, non_negative, positive};
use metarl_core::{Error, Result};
use serde::{Deserialize, Serialize};

/// Settings of the logistic regression fit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogisticConfig {
    /// Inverse regularisation strength (scikit-learn's `C`; MQL uses 0.05-0.5).
    pub c: f64,
    /// Standardise features with their pooled mean and standard deviation before fitting.
    pub standardize: bool,
    /// Newton iterations at most.
    pub max_iter: usize,
    /// Stop once the gradient's largest component is below `tol * (1 + C n)`.
    pub tol: f64,
}

impl Default for LogisticConfig {
    fn default() -> Self {
        LogisticConfig {
            c: 0.1,
            standardize: true,
            max_iter: 100,
            tol: 1e-10,
        }
    }
}

impl Validate for LogisticConfig {
    fn validate(&self) -> Result<()> {
        positive("mql.propensity.c", self.c)?;
        at_least("mql.propensity.max_iter", self.max_iter as u64, 1)?;
        positive("mql.propensity.tol", self.tol)
    }
}

/// A fitted logistic regression `P(y = +1 | x) = σ(w·z(x) + b)`, `z` the standardisation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LogisticRegression {
    /// Weights on the (standardised) features.
    pub weights: Vec<f64>,
    /// Intercept.
    pub bias: f64,
    /// Feature means subtracted before the weights apply (zeros without standardisation).
    pub mean: Vec<f64>,
    /// Feature scales divided by (ones without standardisation).
    pub scale: Vec<f64>,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Largest gradient component at the solution.
    pub grad_max: f64,
}

fn log1p_exp(t: f64) -> f64 {
    // log(1 + e^t) without overflow.
    if t > 0.0 {
        t + (-t).exp().ln_1p()
    } else {
        t.exp().ln_1p()
    }
}

fn sigmoid(t: f64) -> f64 {
    if t >= 0.0 {
        1.0 / (1.0 + (-t).exp())
    } else {
        let e = t.exp();
        e / (1.0 + e)
    }
}

/// Solves `a x = b` for a symmetric positive-definite `a` (`n x n`, row-major) by Cholesky.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> Result<()> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d <= 0.0 || !d.is_finite() {
            return Err(Error::Other(format!(
                "logistic regression: the Newton system is not positive definite (pivot {j}: {d})"
            )));
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    Ok(())
}

/// Checks [`LogisticRegression::fit`]'s inputs: `labels.len()` rows of `dim >= 1` finite
/// features, both classes present (otherwise the intercept has no finite optimum).
fn check_fit_inputs(features: &[f32], dim: usize, labels: &[bool]) -> Result<()> {
    let n = labels.len();
    if dim == 0 || features.len() != n * dim {
        return Err(Error::invalid(
            "propensity features",
            format!(
                "{} values for {n} labels of dimension {dim}",
                features.len()
            ),
            "labels x dim values, dim >= 1",
        ));
    }
    let pos = labels.iter().filter(|&&y| y).count();
    if pos == 0 || pos == n {
        return Err(Error::invalid(
            "propensity labels",
            format!("{pos} of {n} positive"),
            "both classes (meta-training and new-task samples)",
        ));
    }
    if let Some(i) = features.iter().position(|x| !x.is_finite()) {
        return Err(Error::NonFinite {
            quantity: format!("propensity feature {} of sample {}", i % dim, i / dim),
            step: 0,
        });
    }
    Ok(())
}

/// The pooled per-feature mean and standard deviation of the `n` rows of `features` (the
/// standardisation `z = (x - mean) / scale`), or zeros and ones when `standardize` is off.
fn standardisation(
    features: &[f32],
    dim: usize,
    n: usize,
    standardize: bool,
) -> (Vec<f64>, Vec<f64>) {
    let mut mean = vec![0.0; dim];
    let mut scale = vec![1.0; dim];
    if standardize {
        for row in features.chunks_exact(dim) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += f64::from(x);
            }
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let mut var = vec![0.0; dim];
        for row in features.chunks_exact(dim) {
            for ((v, &x), m) in var.iter_mut().zip(row).zip(&mean) {
                *v += (f64::from(x) - m).powi(2);
            }
        }
        for (s, v) in scale.iter_mut().zip(var) {
            let sd = (v / n as f64).sqrt();
            // A constant feature carries no information; leave it unscaled.
            *s = if sd > 1e-12 { sd } else { 1.0 };
        }
    }
    (mean, scale)
}

/// scikit-learn's objective on standardised rows `z` (`n x dim`) with labels `y` in {-1, +1},
/// as a function of `theta = [w, b]` (`dim + 1` values, the intercept last).
struct Objective {
    z: Vec<f64>,
    y: Vec<f64>,
    dim: usize,
    c: f64,
}

impl Objective {
    /// `0.5 ||w||² + C Σ_i log(1 + exp(-y_i (w·z_i + b)))`.
    fn value(&self, theta: &[f64]) -> f64 {
        let (dim, c) = (self.dim, self.c);
        let w = &theta[..dim];
        let mut f = 0.5 * w.iter().map(|v| v * v).sum::<f64>();
        for (row, &yi) in self.z.chunks_exact(dim).zip(&self.y) {
            let t = row.iter().zip(w).map(|(a, b)| a * b).sum::<f64>() + theta[dim];
            f += c * log1p_exp(-yi * t);
        }
        f
    }

    /// The gradient at `theta` into `grad` and the lower triangle of the Hessian into `hess`
    /// (`(dim + 1)²`, row-major); both are overwritten.
    fn gradient_hessian(&self, theta: &[f64], grad: &mut [f64], hess: &mut [f64]) {
        let (dim, c) = (self.dim, self.c);
        let p = dim + 1;
        grad.fill(0.0);
        hess.fill(0.0);
        // The regulariser's part: w (the intercept is not penalised) and the identity.
        for (g, &w) in grad.iter_mut().zip(&theta[..dim]) {
            *g = w;
        }
        for j in 0..dim {
            hess[j * p + j] = 1.0;
        }
        for (row, &yi) in self.z.chunks_exact(dim).zip(&self.y) {
            let t = row.iter().zip(theta).map(|(a, b)| a * b).sum::<f64>() + theta[dim];
            // d/dt of log(1 + exp(-y t)) = -y σ(-y t); second derivative σ(t)(1 - σ(t)).
            let g1 = -yi * sigmoid(-yi * t) * c;
            let s = sigmoid(t);
            let h1 = c * s * (1.0 - s);
            for j in 0..p {
                let xj = if j < dim { row[j] } else { 1.0 };
                grad[j] += g1 * xj;
                for k in 0..=j {
                    let xk = if k < dim { row[k] } else { 1.0 };
                    hess[j * p + k] += h1 * xj * xk;
                }
            }
        }
    }

    /// Backtracking (Armijo) along the Newton direction `-step` from `theta`, whose objective
    /// is `f` and gradient `grad`: halves the step from 1 until the objective drops enough
    /// (or the step is below 1e-10). Writes the accepted point into `next`, returns its
    /// objective.
    fn backtrack(
        &self,
        theta: &[f64],
        step: &[f64],
        grad: &[f64],
        f: f64,
        next: &mut [f64],
    ) -> f64 {
        let slope: f64 = -grad.iter().zip(step).map(|(g, s)| g * s).sum::<f64>();
        let mut t = 1.0;
        loop {
            for ((n, th), s) in next.iter_mut().zip(theta).zip(step) {
                *n = th - t * s;
            }
            let fn_ = self.value(next);
            if fn_ <= f + 1e-4 * t * slope || t < 1e-10 {
                return fn_;
            }
            t *= 0.5;
        }
    }

    /// Newton's method from zero: at most `config.max_iter` steps, stopping once the
    /// gradient's largest component is below `tol * (1 + C n)`. Returns `theta`, the steps
    /// taken and the final gradient's largest component.
    fn minimise(&self, config: &LogisticConfig) -> Result<(Vec<f64>, usize, f64)> {
        let n = self.y.len();
        let p = self.dim + 1;
        let mut theta = vec![0.0; p];
        let mut grad = vec![0.0; p];
        let mut hess = vec![0.0; p * p];
        let mut next = vec![0.0; p];
        let mut f = self.value(&theta);
        let mut iterations = 0;
        let mut grad_max = f64::INFINITY;
        for it in 0..=config.max_iter {
            self.gradient_hessian(&theta, &mut grad, &mut hess);
            grad_max = grad.iter().fold(0.0, |m: f64, g| m.max(g.abs()));
            // The gradient scales with C n, so the tolerance does too (a fit with a huge C,
            // almost unregularised, cannot get its gradient below 1e-10 in f64).
            if grad_max < config.tol * (1.0 + self.c * n as f64) || it == config.max_iter {
                break;
            }
            for j in 0..p {
                for k in j + 1..p {
                    hess[j * p + k] = hess[k * p + j];
                }
            }
            let mut step = grad.clone();
            cholesky_solve(&mut hess, &mut step, p)?;
            f = self.backtrack(&theta, &step, &grad, f, &mut next);
            theta.copy_from_slice(&next);
            iterations = it + 1;
        }
        Ok((theta, iterations, grad_max))
    }
}

impl LogisticRegression {
    /// Fits the model to the rows of `features` (`n x dim`, row-major) with labels `labels`
    /// (`true` = +1, the meta-training class). Both classes must occur.
    pub fn fit(
        features: &[f32],
        dim: usize,
        labels: &[bool],
        config: &LogisticConfig,
    ) -> Result<Self> {
        config.validate()?;
        check_fit_inputs(features, dim, labels)?;
        let n = labels.len();
        let (mean, scale) = standardisation(features, dim, n, config.standardize);
        let z: Vec<f64> = features
            .chunks_exact(dim)
            .flat_map(|row| {
                row.iter()
                    .zip(&mean)
                    .zip(&scale)
                    .map(|((&x, m), s)| (f64::from(x) - m) / s)
            })
            .collect();
        let y: Vec<f64> = labels.iter().map(|&l| if l { 1.0 } else { -1.0 }).collect();
        let objective = Objective {
            z,
            y,
            dim,
            c: config.c,
        };
        let (theta, iterations, grad_max) = objective.minimise(config)?;
        if theta.iter().any(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                quantity: "propensity model parameters".into(),
                step: iterations as u64,
            });
        }
        Ok(LogisticRegression {
            bias: theta[dim],
            weights: theta[..dim].to_vec(),
            mean,
            scale,
            iterations,
            grad_max,
        })
    }

    /// Feature dimension.
    pub fn dim(&self) -> usize {
        self.weights.len()
    }

    /// The logit `w·z(x) + b` of every row of `features` (`rows x dim`).
    pub fn logits(&self, features: &[f32]) -> Vec<f64> {
        let d = self.dim();
        features
            .chunks_exact(d)
            .map(|row| {
                row.iter()
                    .zip(&self.weights)
                    .zip(self.mean.iter().zip(&self.scale))
                    .map(|((&x, w), (m, s))| w * (f64::from(x) - m) / s)
                    .sum::<f64>()
                    + self.bias
            })
            .collect()
    }

    /// `P(y = +1 | x)` for every row.
    pub fn predict_proba(&self, features: &[f32]) -> Vec<f64> {
        self.logits(features).into_iter().map(sigmoid).collect()
    }

    /// Fraction of rows classified correctly (threshold 0.5).
    pub fn accuracy(&self, features: &[f32], labels: &[bool]) -> f64 {
        let ok = self
            .logits(features)
            .iter()
            .zip(labels)
            .filter(|(t, y)| (**t > 0.0) == **y)
            .count();
        ok as f64 / labels.len().max(1) as f64
    }
}

/// How logits become importance weights (MQL's `beta_clip` and the small-weight cut).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WeightConfig {
    /// The logit is clamped below at `-beta_clip`, so no weight exceeds `exp(beta_clip)`
    /// (MQL: 1-2).
    pub beta_clip: f64,
    /// Weights below this are set to 0 (MQL: 0.1).
    pub min_beta: f64,
    /// Divide the weights by their mean (after clipping) so they average 1.
    pub normalize: bool,
}

impl Default for WeightConfig {
    fn default() -> Self {
        WeightConfig {
            beta_clip: 1.2,
            min_beta: 0.1,
            normalize: false,
        }
    }
}

impl Validate for WeightConfig {
    fn validate(&self) -> Result<()> {
        non_negative("mql.weights.beta_clip", self.beta_clip)?;
        non_negative("mql.weights.min_beta", self.min_beta)
    }
}

/// Importance weights `β = exp(-max(logit, -beta_clip))` with weights below `min_beta` set to
/// 0, optionally normalised to mean 1 (all-zero weights stay zero).
pub fn propensity_weights(logits: &[f64], config: &WeightConfig) -> Vec<f64> {
    let mut w: Vec<f64> = logits
        .iter()
        .map(|&t| {
            let b = (-t.max(-config.beta_clip)).exp();
            if b < config.min_beta { 0.0 } else { b }
        })
        .collect();
    if config.normalize {
        let m = w.iter().sum::<f64>() / w.len().max(1) as f64;
        if m > 0.0 {
            w.iter_mut().for_each(|x| *x /= m);
        }
    }
    w
}

/// Normalised effective sample size `(Σ w)² / (n Σ w²)`, in `[1/n, 1]` for non-negative
/// weights that are not all zero; 0 for no weights or all-zero weights.
pub fn effective_sample_size(weights: &[f64]) -> f64 {
    let s: f64 = weights.iter().sum();
    let s2: f64 = weights.iter().map(|w| w * w).sum();
    if weights.is_empty() || s2 <= 0.0 {
        0.0
    } else {
        // At most 1 by Cauchy-Schwarz; the clamp removes rounding above it.
        (s * s / (weights.len() as f64 * s2)).min(1.0)
    }
}

/// MQL's proximal coefficient `λ = 1 - ESS`, or `fallback` (MQL: 0.1) when the ESS is not a
/// number in `[0, 1]`.
pub fn proximal_coefficient(ess: f64, fallback: f64) -> f64 {
    if ess.is_finite() && (0.0..=1.0).contains(&ess) {
        1.0 - ess
    } else {
        fallback
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_small_system() {
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        let mut b = vec![2.0, 1.0];
        cholesky_solve(&mut a, &mut b, 2).unwrap();
        // 4x + 2y = 2, 2x + 3y = 1 -> x = 0.5, y = 0.
        assert!((b[0] - 0.5).abs() < 1e-14 && b[1].abs() < 1e-14, "{b:?}");
    }

    #[test]
    fn log1p_exp_is_stable() {
        assert!((log1p_exp(800.0) - 800.0).abs() < 1e-12);
        assert!(log1p_exp(-800.0) >= 0.0 && log1p_exp(-800.0) < 1e-300);
        assert!((log1p_exp(0.0) - 2f64.ln()).abs() < 1e-15);
    }
}
