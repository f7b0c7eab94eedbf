//! MQL's pieces against known answers: the logistic regression against a closed form and a
//! hand-derived regularised optimum, clipped importance weights and the effective sample size
//! on exact cases, the propensity model's preference for data near the new task, the context
//! encoder's gradient through a network's input against finite differences, and the proximal
//! term's pull towards the meta-parameters.

use metarl_core::rng_from;
use metarl_meta::mql::{
    ContextEncoder, ContextShape, ContextWorkspace, History, LogisticConfig, LogisticRegression,
    WeightConfig, effective_sample_size, propensity_weights, proximal_coefficient,
};
use metarl_nn::gradcheck::{central_differences, max_error};
use metarl_nn::{Activation, Adam, AdamConfig, Mlp, init};
use rand_distr::{Distribution, StandardNormal};

/// The value of the proximal term, `lambda ||theta - anchor||²` (its gradient discarded).
fn proximal_penalty(theta: &[f32], anchor: &[f32], lambda: f64) -> f64 {
    let mut scratch = vec![0.0; theta.len()];
    metarl_nn::params::add_proximal(theta, anchor, lambda, &mut scratch)
}

fn cfg(c: f64, standardize: bool) -> LogisticConfig {
    LogisticConfig {
        c,
        standardize,
        ..LogisticConfig::default()
    }
}

#[test]
fn unregularised_logistic_regression_reproduces_empirical_frequencies() {
    // One binary feature: the maximum-likelihood fit has sigma(b) = P(+1 | x = 0) = 0.75 and
    // sigma(w + b) = P(+1 | x = 1) = 0.25, so b = ln 3 and w = -2 ln 3. A huge C makes the
    // L2 term negligible.
    let mut x = Vec::new();
    let mut y = Vec::new();
    for (xv, pos, neg) in [(0.0f32, 30, 10), (1.0, 10, 30)] {
        for k in 0..pos + neg {
            x.push(xv);
            y.push(k < pos);
        }
    }
    let m = LogisticRegression::fit(&x, 1, &y, &cfg(1e9, false)).unwrap();
    let l3 = 3f64.ln();
    assert!((m.bias - l3).abs() < 1e-6, "{m:?}");
    assert!((m.weights[0] + 2.0 * l3).abs() < 1e-6, "{m:?}");
    let p = m.predict_proba(&[0.0, 1.0]);
    assert!(
        (p[0] - 0.75).abs() < 1e-7 && (p[1] - 0.25).abs() < 1e-7,
        "{p:?}"
    );
    assert!(m.iterations < 30, "{}", m.iterations);
}

#[test]
fn regularised_fit_matches_the_hand_derived_optimum() {
    // Points x = +1 (label +1) and x = -1 (label -1): by symmetry b = 0, and the objective
    // 0.5 w^2 + 2 C log(1 + e^-w) is stationary where w = 2 C sigma(-w). Solve that by
    // bisection and compare, for several C (the standardised features are the same points).
    for c in [0.05, 0.5, 3.0] {
        let m = LogisticRegression::fit(&[1.0, -1.0], 1, &[true, false], &cfg(c, true)).unwrap();
        let (mut lo, mut hi) = (0.0f64, 2.0 * c);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if mid - 2.0 * c / (1.0 + mid.exp()) > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        assert!(
            (m.weights[0] - lo).abs() < 1e-10,
            "C {c}: {} vs {lo}",
            m.weights[0]
        );
        assert!(m.bias.abs() < 1e-12, "C {c}: bias {}", m.bias);
    }
}

#[test]
fn fit_is_stationary_on_random_data_and_separable_data_stays_finite() {
    let mut rng = rng_from(3);
    let (n, d) = (400, 3);
    let mut x = Vec::new();
    let mut y = Vec::new();
    for i in 0..n {
        let pos = i % 2 == 0;
        for k in 0..d {
            let g: f64 = StandardNormal.sample(&mut rng);
            let shift = if pos { 0.7 * (k as f64 + 1.0) } else { 0.0 };
            x.push((g + shift) as f32);
        }
        y.push(pos);
    }
    let c = 0.2;
    let m = LogisticRegression::fit(&x, d, &y, &cfg(c, false)).unwrap();
    // Gradient of 0.5 |w|^2 + C sum log(1 + exp(-y t)), computed here independently.
    let mut g = m.weights.clone();
    g.push(0.0);
    for (row, &yi) in x.chunks_exact(d).zip(&y) {
        let s = if yi { 1.0 } else { -1.0 };
        let t: f64 = row
            .iter()
            .zip(&m.weights)
            .map(|(a, b)| f64::from(*a) * b)
            .sum::<f64>()
            + m.bias;
        let coef = -s * c / (1.0 + (s * t).exp());
        for k in 0..d {
            g[k] += coef * f64::from(row[k]);
        }
        g[d] += coef;
    }
    assert!(g.iter().all(|v| v.abs() < 1e-8), "{g:?}");
    assert!(m.accuracy(&x, &y) > 0.8, "{}", m.accuracy(&x, &y));
    // Perfectly separable data: the L2 term keeps the optimum finite.
    let sep = LogisticRegression::fit(
        &[-2.0, -1.0, 1.0, 2.0],
        1,
        &[false, false, true, true],
        &cfg(10.0, true),
    )
    .unwrap();
    assert!(
        sep.weights[0].is_finite() && sep.weights[0] > 1.0,
        "{sep:?}"
    );
    assert_eq!(
        sep.accuracy(&[-2.0, -1.0, 1.0, 2.0], &[false, false, true, true]),
        1.0
    );
}

#[test]
fn bad_inputs_are_named() {
    let e = LogisticRegression::fit(&[1.0, 2.0], 1, &[true, true], &cfg(1.0, true)).unwrap_err();
    assert!(e.to_string().contains("both classes"), "{e}");
    let e =
        LogisticRegression::fit(&[1.0, 2.0, 3.0], 2, &[true, false], &cfg(1.0, true)).unwrap_err();
    assert!(e.to_string().contains("propensity features"), "{e}");
    let e =
        LogisticRegression::fit(&[1.0, f32::NAN], 1, &[true, false], &cfg(1.0, true)).unwrap_err();
    assert!(e.to_string().contains("sample 1"), "{e}");
    let e = LogisticRegression::fit(&[1.0, 2.0], 1, &[true, false], &cfg(0.0, true)).unwrap_err();
    assert!(e.to_string().contains("mql.propensity.c"), "{e}");
}

#[test]
fn weights_are_clipped_and_cut_as_mql_does() {
    let w = WeightConfig {
        beta_clip: 1.2,
        min_beta: 0.1,
        normalize: false,
    };
    // Logit -5 is clamped to -1.2 (weight e^1.2); logit 0 gives 1; logit 3 gives e^-3 < 0.1
    // and is cut; ln 20 gives exactly 0.05, cut too.
    let b = propensity_weights(&[-5.0, 0.0, 3.0, 20f64.ln()], &w);
    assert_eq!(b, vec![1.2f64.exp(), 1.0, 0.0, 0.0]);
    let nb = propensity_weights(
        &[0.0, -(2f64.ln())],
        &WeightConfig {
            normalize: true,
            ..w.clone()
        },
    );
    // weights 1 and 2, mean 1.5
    assert!(
        (nb[0] - 2.0 / 3.0).abs() < 1e-15 && (nb[1] - 4.0 / 3.0).abs() < 1e-15,
        "{nb:?}"
    );
}

#[test]
fn effective_sample_size_on_known_cases() {
    assert_eq!(effective_sample_size(&[0.7; 8]), 1.0);
    assert_eq!(effective_sample_size(&[3.0, 0.0, 0.0, 0.0]), 0.25);
    // (1 + 2 + 3)^2 / (3 (1 + 4 + 9)) = 36 / 42
    let e = effective_sample_size(&[1.0, 2.0, 3.0]);
    assert!((e - 6.0 / 7.0).abs() < 1e-15, "{e}");
    assert!((proximal_coefficient(e, 0.1) - 1.0 / 7.0).abs() < 1e-15);
    assert_eq!(effective_sample_size(&[]), 0.0);
    assert_eq!(effective_sample_size(&[0.0, 0.0]), 0.0);
    assert_eq!(proximal_coefficient(f64::NAN, 0.1), 0.1);
}

#[test]
fn propensity_weights_favour_meta_data_near_the_new_task() {
    // Context features of a task with parameter m: m plus noise in 4 dimensions. Three
    // meta-training tasks at -1, 0.3 and 1.5; the new task at 1.2. The weights of each meta
    // task's samples must be ordered by closeness to the new task.
    let mut rng = rng_from(9);
    let d = 4;
    let mut sample = |m: f64, n: usize| -> Vec<f32> {
        (0..n * d)
            .map(|_| {
                let g: f64 = StandardNormal.sample(&mut rng);
                (m + 0.5 * g) as f32
            })
            .collect()
    };
    let meta_params = [-1.0, 0.3, 1.5];
    let metas: Vec<Vec<f32>> = meta_params.iter().map(|&m| sample(m, 200)).collect();
    let new = sample(1.2, 100);
    let mut x: Vec<f32> = metas.concat();
    let mut y = vec![true; 600];
    x.extend_from_slice(&new);
    y.extend(std::iter::repeat_n(false, 100));
    let m = LogisticRegression::fit(&x, d, &y, &cfg(0.1, true)).unwrap();
    let wc = WeightConfig::default();
    let mean_w: Vec<f64> = metas
        .iter()
        .map(|f| {
            let w = propensity_weights(&m.logits(f), &wc);
            w.iter().sum::<f64>() / w.len() as f64
        })
        .collect();
    println!("mean weight per meta task (params {meta_params:?}): {mean_w:?}");
    assert!(mean_w[2] > mean_w[1] && mean_w[1] > mean_w[0], "{mean_w:?}");
    assert!(mean_w[2] > 5.0 * mean_w[0], "{mean_w:?}");
    let all: Vec<f64> = propensity_weights(&m.logits(&metas.concat()), &wc);
    let ess = effective_sample_size(&all);
    assert!(ess > 0.0 && ess < 0.9, "{ess}");
}

#[test]
fn history_shifts_in_new_tuples_after_zeros() {
    let s = ContextShape {
        obs_dim: 2,
        act_dim: 1,
        history: 3,
        context: 4,
    };
    let mut h = History::new(s);
    assert_eq!(h.as_slice(), &[0.0; 12]);
    h.push(&[1.0], 2.0, &[3.0, 4.0]);
    h.push(&[5.0], 6.0, &[7.0, 8.0]);
    assert_eq!(
        h.as_slice(),
        &[0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    );
    h.push(&[9.0], 10.0, &[11.0, 12.0]);
    h.push(&[13.0], 14.0, &[15.0, 16.0]);
    assert_eq!(&h.as_slice()[..4], &[5.0, 6.0, 7.0, 8.0]);
    h.clear();
    assert_eq!(h.as_slice(), &[0.0; 12]);
}

#[test]
fn context_gradient_through_a_critic_input_matches_finite_differences() {
    // Loss = sum_k v_k * Q([x, context(history)])_k with Q a tanh MLP: the gradient of the GRU
    // parameters flows through Q's input gradient, as the critic loss trains it in MQL.
    let s = ContextShape {
        obs_dim: 3,
        act_dim: 2,
        history: 4,
        context: 5,
    };
    let enc = ContextEncoder::new(s).unwrap();
    let mut rng = rng_from(17);
    let gp = enc.init(&mut rng);
    let xd = 3;
    let q = Mlp::new(&[xd + s.context, 8, 1], Activation::Tanh).unwrap();
    let mut qp = q.zeros();
    q.init_orthogonal(&mut qp, init::GAIN_HIDDEN, 1.0, &mut rng);
    let batch = 3;
    let rand = |n: usize, rng: &mut metarl_core::Rng| -> Vec<f32> {
        (0..n)
            .map(|_| {
                let g: f64 = StandardNormal.sample(rng);
                g as f32
            })
            .collect()
    };
    let hist = rand(batch * s.history_dim(), &mut rng);
    let x = rand(batch * xd, &mut rng);
    let v = rand(batch, &mut rng);
    let loss = |gp: &[f32]| -> f64 {
        let mut ws = ContextWorkspace::default();
        let ctx = enc.forward(gp, &hist, &mut ws).to_vec();
        let mut inp = Vec::new();
        ContextEncoder::concat(&x, xd, &ctx, s.context, &mut inp);
        let mut qws = q.workspace();
        let out = q.forward(&qp, &inp, &mut qws);
        out.iter()
            .zip(&v)
            .map(|(o, v)| f64::from(*o) * f64::from(*v))
            .sum()
    };
    let mut ws = ContextWorkspace::default();
    let ctx = enc.forward(&gp, &hist, &mut ws).to_vec();
    let mut inp = Vec::new();
    ContextEncoder::concat(&x, xd, &ctx, s.context, &mut inp);
    let mut qws = q.workspace();
    q.forward(&qp, &inp, &mut qws);
    let mut gq = q.zeros();
    let mut gin = vec![0.0; inp.len()];
    q.backward(&qp, &mut qws, &v, &mut gq, Some(&mut gin));
    let mut gctx = Vec::new();
    ContextEncoder::split_input_grad(&gin, xd, s.context, &mut gctx);
    let mut g = vec![0.0; enc.num_params()];
    enc.backward(&gp, &mut ws, &gctx, &mut g);
    let p64: Vec<f64> = gp.iter().map(|&x| f64::from(x)).collect();
    let numeric = central_differences(
        |p| loss(&p.iter().map(|&x| x as f32).collect::<Vec<_>>()),
        &p64,
        1e-2,
    );
    let (err, at) = max_error(&g, &numeric);
    assert!(
        err < 2e-2,
        "error {err} at {at}: {} vs {}",
        g[at],
        numeric[at]
    );
    assert!(g.iter().any(|x| x.abs() > 1e-3));
}

#[test]
fn proximal_term_keeps_adapted_parameters_nearer_the_anchor_as_lambda_grows() {
    // Adapt a small regression net, meta-trained on one target function, to another one with
    // the loss MSE + lambda |theta - theta_meta|^2: the distance moved shrinks with lambda.
    let net = Mlp::new(&[1, 16, 1], Activation::Tanh).unwrap();
    let mut meta = net.zeros();
    net.init_orthogonal(&mut meta, init::GAIN_HIDDEN, 1.0, &mut rng_from(5));
    let xs: Vec<f32> = (0..32).map(|i| -1.0 + i as f32 / 16.0).collect();
    let ys: Vec<f32> = xs.iter().map(|x| (3.0 * x).sin()).collect();
    let adapt = |lambda: f64| -> f64 {
        let mut p = meta.clone();
        let mut adam = Adam::new(
            p.len(),
            AdamConfig {
                lr: 1e-2,
                ..AdamConfig::default()
            },
        );
        let mut ws = net.workspace();
        let mut g = net.zeros();
        for _ in 0..400 {
            let out = net.forward(&p, &xs, &mut ws).to_vec();
            let d: Vec<f32> = out
                .iter()
                .zip(&ys)
                .map(|(o, y)| 2.0 * (o - y) / 32.0)
                .collect();
            g.fill(0.0);
            net.backward(&p, &mut ws, &d, &mut g, None);
            metarl_nn::params::add_proximal(&p, &meta, lambda, &mut g);
            adam.step(&mut p, &g);
        }
        assert!(proximal_penalty(&p, &meta, lambda).is_finite());
        metarl_nn::params::l2_distance(&p, &meta) as f64
    };
    let dist: Vec<f64> = [0.0, 0.1, 1.0, 10.0].iter().map(|&l| adapt(l)).collect();
    println!("distance to theta_meta for lambda 0, 0.1, 1, 10: {dist:?}");
    assert!(dist.windows(2).all(|w| w[1] < w[0]), "{dist:?}");
    assert!(dist[3] < 0.2 * dist[0], "{dist:?}");
    assert_eq!(proximal_penalty(&[1.0, 2.0], &[0.0, 0.0], 0.5), 2.5);
}
