//! Exact Hessian-vector products of a policy's weighted log-likelihood (forward-over-reverse,
//! `MlpPolicy::weighted_log_prob_hvp`) against central finite differences of an independent f64
//! analytic gradient (`gradcheck::PolicyRef`), for tanh and ReLU MLPs with Gaussian and
//! categorical heads, several random points and directions; plus the symmetry `u·Hv = v·Hu`.
//!
//! Tolerance: the reference `(g(θ + h v) - g(θ - h v)) / 2h` in f64 with `h = 1e-5` has
//! truncation error ~h² |g'''| ≈ 1e-10 and rounding error ~1e-16 / h ≈ 1e-11, so it is exact
//! for our purpose. The f32 product goes through four passes (forward, R-forward, backward,
//! R-backward) of sums of <= 16 terms and the fast tanh, so its relative error is of order
//! 1e-6 to 1e-5. We require `gradcheck::max_error` <= 1e-3 (relative, with a floor at 1e-3 of
//! the product's scale): 50x above that noise, while a wrong term (a missing `act''`, the
//! log-std coupling, a transposed `V_W`) gives errors of order 0.1 to 1. The figures measured
//! are printed (`cargo test -- --nocapture`).

use metarl_core::rng_from;
use metarl_core::vec_env::Actions;
use metarl_nn::gradcheck::{DEFAULT_STEP, PolicyRef, RefActions, central_differences, max_error};
use metarl_nn::{ActionHead, Activation, Categorical, DiagGaussian, Mlp, MlpPolicy, params};
use rand::Rng as _;

const TOL: f64 = 1e-3;
const H: f64 = 1e-5;

fn random(n: usize, seed: u64, scale: f32) -> Vec<f32> {
    let mut r = rng_from(seed);
    (0..n).map(|_| r.random_range(-scale..scale)).collect()
}

fn to64(x: &[f32]) -> Vec<f64> {
    x.iter().map(|&v| f64::from(v)).collect()
}

/// A policy, a batch and owned actions for both precisions.
struct Case {
    policy: MlpPolicy,
    obs: Vec<f32>,
    cont: Vec<f32>,
    disc: Vec<usize>,
    weights: Vec<f32>,
}

impl Case {
    fn new(widths: &[usize], act: Activation, gaussian: bool, batch: usize, seed: u64) -> Self {
        let net = Mlp::new(widths, act).unwrap();
        let out = *widths.last().unwrap();
        let head = if gaussian {
            ActionHead::Gaussian(DiagGaussian::new(out))
        } else {
            ActionHead::Categorical(Categorical::new(out))
        };
        let policy = MlpPolicy::new(net, head).unwrap();
        let mut r = rng_from(seed ^ 0xabc);
        Case {
            policy,
            obs: random(batch * widths[0], seed + 1, 1.5),
            cont: random(batch * out, seed + 2, 1.5),
            disc: (0..batch).map(|_| r.random_range(0..out)).collect(),
            // Signed weights, like advantages.
            weights: random(batch, seed + 3, 1.0),
        }
    }

    fn actions(&self) -> Actions<'_> {
        match self.policy.head() {
            ActionHead::Gaussian(_) => Actions::Continuous(&self.cont),
            ActionHead::Categorical(_) => Actions::Discrete(&self.disc),
        }
    }

    fn params(&self, seed: u64) -> Vec<f32> {
        let mut p = random(self.policy.num_params(), seed, 0.6);
        if let ActionHead::Gaussian(g) = self.policy.head() {
            // log-std around -0.5, so sigma is not 1 and its terms are visible.
            let n = p.len();
            for (k, x) in p[n - g.dim()..].iter_mut().enumerate() {
                *x = -0.5 + 0.2 * k as f32;
            }
        }
        p
    }

    fn check(&self, what: &str, point_seed: u64) {
        let reference = PolicyRef::of(&self.policy);
        let cont64 = to64(&self.cont);
        let ref_actions = match self.policy.head() {
            ActionHead::Gaussian(_) => RefActions::Continuous(&cont64),
            ActionHead::Categorical(_) => RefActions::Discrete(&self.disc),
        };
        let (obs64, w64) = (to64(&self.obs), to64(&self.weights));
        let theta = self.params(point_seed);
        let t64 = to64(&theta);
        let n = theta.len();

        // The reference gradient is itself checked against differences of the reference value.
        let g64 = reference.gradient(&t64, &obs64, ref_actions, &w64);
        let fd = central_differences(
            |p| reference.value(p, &obs64, ref_actions, &w64),
            &t64,
            DEFAULT_STEP,
        );
        let g64_32: Vec<f32> = g64.iter().map(|&x| x as f32).collect();
        let (e, i) = max_error(&g64_32, &fd);
        assert!(e < 1e-6, "{what}: reference gradient off at {i} ({e:e})");

        let mut ws = self.policy.workspace();
        let mut grad = vec![0.0f32; n];
        let j = self.policy.weighted_log_prob(
            &theta,
            &self.obs,
            self.actions(),
            &self.weights,
            &mut ws,
            &mut grad,
        );
        let j64 = reference.value(&t64, &obs64, ref_actions, &w64);
        assert!(
            (j - j64).abs() <= 1e-4 * (1.0 + j64.abs()),
            "{what}: J {j} vs {j64}"
        );
        let (e, i) = max_error(&grad, &g64);
        assert!(e <= 2e-4, "{what}: gradient off at {i} ({e:e})");

        let mut hvs = Vec::new();
        let mut worst = 0f64;
        for k in 0..3u64 {
            let v = random(n, point_seed * 31 + k, 1.0);
            let mut hv = vec![0.0f32; n];
            let mut g2 = vec![0.0f32; n];
            let j2 = self.policy.weighted_log_prob_hvp(
                &theta,
                &self.obs,
                self.actions(),
                &self.weights,
                &v,
                &mut ws,
                &mut hv,
                Some(&mut g2),
            );
            assert_eq!(j2, j, "{what}: J from the HVP sweep");
            assert_eq!(
                g2, grad,
                "{what}: the HVP sweep's gradient is the gradient, bit for bit"
            );
            let grad_at = |s: f64| {
                let p: Vec<f64> = t64
                    .iter()
                    .zip(&v)
                    .map(|(&t, &d)| t + s * f64::from(d))
                    .collect();
                reference.gradient(&p, &obs64, ref_actions, &w64)
            };
            let (up, down) = (grad_at(H), grad_at(-H));
            let numeric: Vec<f64> = up
                .iter()
                .zip(&down)
                .map(|(a, b)| (a - b) / (2.0 * H))
                .collect();
            let (e, i) = max_error(&hv, &numeric);
            worst = worst.max(e);
            assert!(
                e <= TOL,
                "{what}, direction {k}: Hv off at {i} ({e:e}; analytic {}, numeric {})",
                hv[i],
                numeric[i]
            );
            // Without a gradient buffer the product is the same.
            let mut hv_only = vec![0.0f32; n];
            self.policy.weighted_log_prob_hvp(
                &theta,
                &self.obs,
                self.actions(),
                &self.weights,
                &v,
                &mut ws,
                &mut hv_only,
                None,
            );
            assert_eq!(hv_only, hv, "{what}: Hv with and without the gradient");
            hvs.push((v, hv));
        }
        // Symmetry of the Hessian: u·Hv = v·Hu for every pair of directions.
        for a in 0..hvs.len() {
            for b in a + 1..hvs.len() {
                let uhv = f64::from(params::dot(&hvs[a].0, &hvs[b].1));
                let vhu = f64::from(params::dot(&hvs[b].0, &hvs[a].1));
                let scale = f64::from(params::l2_norm(&hvs[a].0) * params::l2_norm(&hvs[b].1));
                assert!(
                    (uhv - vhu).abs() <= 1e-5 * scale,
                    "{what}: u·Hv = {uhv} but v·Hu = {vhu}"
                );
            }
        }
        println!("{what}: worst Hv error {worst:.2e} over 3 directions ({n} parameters)");
    }
}

#[test]
fn gaussian_tanh_mlp_hvp_matches_finite_differences() {
    let case = Case::new(&[3, 8, 6, 2], Activation::Tanh, true, 16, 1);
    for point in 0..3 {
        case.check(&format!("gaussian tanh, point {point}"), 100 + point);
    }
}

#[test]
fn gaussian_relu_mlp_hvp_matches_finite_differences() {
    let case = Case::new(&[3, 8, 6, 2], Activation::Relu, true, 16, 2);
    for point in 0..3 {
        case.check(&format!("gaussian relu, point {point}"), 200 + point);
    }
}

#[test]
fn categorical_mlp_hvp_matches_finite_differences() {
    for (act, seed) in [(Activation::Tanh, 3), (Activation::Relu, 4)] {
        let case = Case::new(&[4, 10, 3], act, false, 12, seed);
        for point in 0..2 {
            case.check(
                &format!("categorical {act}, point {point}"),
                300 + seed * 10 + point,
            );
        }
    }
}

#[test]
fn a_deeper_tanh_network_and_a_single_row() {
    // Three hidden layers (R{x} flows through two layers before the output) and batch 1.
    let case = Case::new(&[2, 5, 7, 4, 3], Activation::Tanh, true, 1, 5);
    case.check("gaussian tanh, depth 4, batch 1", 500);
}

#[test]
fn hvp_is_linear_in_the_direction() {
    let case = Case::new(&[3, 8, 6, 2], Activation::Tanh, true, 16, 6);
    let theta = case.params(600);
    let n = theta.len();
    let (u, v) = (random(n, 601, 1.0), random(n, 602, 1.0));
    let mut ws = case.policy.workspace();
    let hvp = |d: &[f32], ws: &mut _| {
        let mut out = vec![0.0f32; n];
        case.policy.weighted_log_prob_hvp(
            &theta,
            &case.obs,
            case.actions(),
            &case.weights,
            d,
            ws,
            &mut out,
            None,
        );
        out
    };
    let (hu, hv) = (hvp(&u, &mut ws), hvp(&v, &mut ws));
    let sum: Vec<f32> = u.iter().zip(&v).map(|(a, b)| 2.0 * a - b).collect();
    let h_sum = hvp(&sum, &mut ws);
    let expect: Vec<f64> = hu
        .iter()
        .zip(&hv)
        .map(|(a, b)| 2.0 * f64::from(*a) - f64::from(*b))
        .collect();
    let (e, i) = max_error(&h_sum, &expect);
    assert!(e <= 1e-4, "H(2u - v) != 2Hu - Hv at {i} ({e:e})");
    assert!(
        hvp(&vec![0.0; n], &mut ws).iter().all(|&x| x == 0.0),
        "H 0 = 0"
    );
}

#[test]
fn a_workspace_reused_across_batch_sizes_gives_the_same_products() {
    // Buffers grow to the largest batch and are not shrunk: a smaller batch after a larger one
    // must read only its own rows.
    let big = Case::new(&[3, 8, 6, 2], Activation::Tanh, true, 16, 7);
    let small = Case::new(&[3, 8, 6, 2], Activation::Tanh, true, 5, 8);
    let theta = big.params(700);
    let n = theta.len();
    let v = random(n, 701, 1.0);
    let run = |c: &Case, ws: &mut metarl_nn::PolicyWorkspace| {
        let (mut hv, mut g) = (vec![0.0f32; n], vec![0.0f32; n]);
        c.policy.weighted_log_prob_hvp(
            &theta,
            &c.obs,
            c.actions(),
            &c.weights,
            &v,
            ws,
            &mut hv,
            Some(&mut g),
        );
        (hv, g)
    };
    let fresh = run(&small, &mut small.policy.workspace());
    let mut ws = big.policy.workspace();
    run(&big, &mut ws);
    assert_eq!(run(&small, &mut ws), fresh);
}
