//! Multi-layer perceptrons: a list of widths, one activation for the hidden layers and one for
//! the output, on one flat parameter slice.

use crate::activation::Activation;
use crate::gemm::{Beta, Op, add_column_sums, gemm, gemm_rows};
use crate::init;
use crate::linear::Linear;
use metarl_core::{Error, Result, Rng};

/// The shape of an MLP. Parameters are one flat slice of [`Mlp::num_params`] floats: the
/// layers' `[W, b]` blocks (see [`Linear`]) one after another.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mlp {
    widths: Vec<usize>,
    hidden: Activation,
    output: Activation,
    layers: Vec<Linear>,
    offsets: Vec<usize>,
    num_params: usize,
}

/// Buffers an [`Mlp`] reuses between calls: the activations of the last forward pass (kept for
/// backward) and two gradient scratch buffers. They grow to the largest batch seen and are never
/// shrunk, so steady-state calls allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct MlpWorkspace {
    batch: usize,
    /// `batch x output_dim` of the last forward pass (the buffers may be longer).
    out_len: usize,
    /// `acts[0]` is a copy of the input, `acts[l + 1]` the output of layer `l`.
    acts: Vec<Vec<f32>>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
}

impl MlpWorkspace {
    /// Batch size of the last forward pass.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Output of the last forward pass (`batch x output_dim`).
    pub fn output(&self) -> &[f32] {
        self.acts.last().map(|a| &a[..self.out_len]).unwrap_or(&[])
    }
}

/// Buffers of the R-operator passes ([`Mlp::r_forward`], [`Mlp::r_backward`]): the
/// directional derivatives `R{y_l}` of every layer's output and four gradient scratch buffers.
/// Like [`MlpWorkspace`], they grow to the largest batch seen and are never shrunk.
#[derive(Clone, Debug, Default)]
pub struct MlpRWorkspace {
    /// `r_acts[l + 1]` is `R{output of layer l}`; `r_acts[0]` (the input's) is zero and unused.
    r_acts: Vec<Vec<f32>>,
    grad_a: Vec<f32>,
    grad_b: Vec<f32>,
    r_grad_a: Vec<f32>,
    r_grad_b: Vec<f32>,
}

impl Mlp {
    /// An MLP with layer widths `widths` (input first, output last; at least two entries, all
    /// positive), `hidden` after every hidden layer and the identity on the output.
    pub fn new(widths: &[usize], hidden: Activation) -> Result<Self> {
        Self::with_output(widths, hidden, Activation::Identity)
    }

    /// Like [`Mlp::new`] with an explicit output activation (e.g. tanh for a TD3 actor).
    pub fn with_output(widths: &[usize], hidden: Activation, output: Activation) -> Result<Self> {
        if widths.len() < 2 || widths.contains(&0) {
            return Err(Error::invalid(
                "mlp.widths",
                format!("{widths:?}"),
                "at least two positive widths, input first and output last",
            ));
        }
        let layers: Vec<Linear> = widths.windows(2).map(|w| Linear::new(w[0], w[1])).collect();
        let mut offsets = Vec::with_capacity(layers.len() + 1);
        let mut total = 0;
        for l in &layers {
            offsets.push(total);
            total += l.num_params();
        }
        offsets.push(total);
        Ok(Mlp {
            widths: widths.to_vec(),
            hidden,
            output,
            layers,
            offsets,
            num_params: total,
        })
    }

    /// Layer widths, input first.
    pub fn widths(&self) -> &[usize] {
        &self.widths
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.widths[0]
    }

    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.widths[self.widths.len() - 1]
    }

    /// Length of the flat parameter vector.
    pub fn num_params(&self) -> usize {
        self.num_params
    }

    /// The layers, input side first.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }

    /// Activation of hidden layers.
    pub fn hidden_activation(&self) -> Activation {
        self.hidden
    }

    /// Activation of the output layer.
    pub fn output_activation(&self) -> Activation {
        self.output
    }

    /// Range of layer `l`'s parameters inside the flat vector.
    pub fn layer_range(&self, l: usize) -> std::ops::Range<usize> {
        self.offsets[l]..self.offsets[l + 1]
    }

    fn activation(&self, l: usize) -> Activation {
        if l + 1 == self.layers.len() {
            self.output
        } else {
            self.hidden
        }
    }

    fn check_params(&self, len: usize, what: &str) {
        assert_eq!(
            len, self.num_params,
            "Mlp {:?}: {what} has length {len}, expected {}",
            self.widths, self.num_params
        );
    }

    /// A new parameter vector of zeros.
    pub fn zeros(&self) -> Vec<f32> {
        vec![0.0; self.num_params]
    }

    /// A workspace for this network (buffers are sized on first use).
    pub fn workspace(&self) -> MlpWorkspace {
        MlpWorkspace::default()
    }

    /// Orthogonal weights with `hidden_gain` on hidden layers and `output_gain` on the last
    /// layer, zero biases (CleanRL's `layer_init`; see the `GAIN_*` constants in [`init`]).
    pub fn init_orthogonal(
        &self,
        params: &mut [f32],
        hidden_gain: f32,
        output_gain: f32,
        rng: &mut Rng,
    ) {
        let gains: Vec<f32> = (0..self.layers.len())
            .map(|l| {
                if l + 1 == self.layers.len() {
                    output_gain
                } else {
                    hidden_gain
                }
            })
            .collect();
        self.init_orthogonal_gains(params, &gains, rng);
    }

    /// Orthogonal weights with one gain per layer, zero biases.
    pub fn init_orthogonal_gains(&self, params: &mut [f32], gains: &[f32], rng: &mut Rng) {
        self.check_params(params.len(), "params");
        assert_eq!(gains.len(), self.layers.len(), "one gain per layer");
        for (l, layer) in self.layers.iter().enumerate() {
            let (w, b) = layer.weight_bias_mut(&mut params[self.layer_range(l)]);
            // Stored as Wᵀ (input x output); orthogonality does not care which side is which.
            init::orthogonal(w, layer.input, layer.output, gains[l], rng);
            b.fill(0.0);
        }
    }

    /// PyTorch's default `nn.Linear` init: weights and biases uniform in `±1/sqrt(fan_in)`
    /// (what CleanRL's TD3 and DQN use).
    pub fn init_fan_in_uniform(&self, params: &mut [f32], rng: &mut Rng) {
        self.check_params(params.len(), "params");
        for (l, layer) in self.layers.iter().enumerate() {
            let bound = 1.0 / (layer.input as f32).sqrt();
            init::uniform(&mut params[self.layer_range(l)], bound, rng);
        }
    }

    /// Forward pass for `input.len() / input_dim` rows (row-major); returns the output
    /// (`batch x output_dim`), which stays in `ws` for [`Mlp::backward`].
    pub fn forward<'w>(
        &self,
        params: &[f32],
        input: &[f32],
        ws: &'w mut MlpWorkspace,
    ) -> &'w [f32] {
        self.check_params(params.len(), "params");
        let d = self.input_dim();
        assert!(
            input.len().is_multiple_of(d),
            "Mlp {:?}: input length {} is not a multiple of the input width {d}",
            self.widths,
            input.len()
        );
        let batch = input.len() / d;
        self.reserve(ws, batch);
        ws.batch = batch;
        ws.out_len = batch * self.output_dim();
        ws.acts[0][..input.len()].copy_from_slice(input);
        for (l, layer) in self.layers.iter().enumerate() {
            let (before, after) = ws.acts.split_at_mut(l + 1);
            let x = &before[l][..batch * layer.input];
            let y = &mut after[0][..batch * layer.output];
            layer.forward(
                &params[self.layer_range(l)],
                x,
                batch,
                y,
                self.activation(l),
            );
        }
        &ws.acts[self.layers.len()][..batch * self.output_dim()]
    }

    /// Backward pass through the last [`Mlp::forward`] made with `ws` (the same `params` must be
    /// passed). `grad_output` is `dL/d(output)` (`batch x output_dim`). Adds `dL/dparams` into
    /// `grad_params` and, if given, adds `dL/d(input)` into `grad_input` (`batch x input_dim`).
    pub fn backward(
        &self,
        params: &[f32],
        ws: &mut MlpWorkspace,
        grad_output: &[f32],
        grad_params: &mut [f32],
        mut grad_input: Option<&mut [f32]>,
    ) {
        self.check_params(params.len(), "params");
        self.check_params(grad_params.len(), "grad_params");
        let batch = ws.batch;
        assert_eq!(
            grad_output.len(),
            batch * self.output_dim(),
            "grad_output has the wrong length"
        );
        if let Some(gi) = grad_input.as_deref() {
            assert_eq!(
                gi.len(),
                batch * self.input_dim(),
                "grad_input has the wrong length"
            );
        }
        let n = self.layers.len();
        let MlpWorkspace {
            acts,
            grad_a,
            grad_b,
            ..
        } = ws;
        // `cur` holds dL/d(output of layer l); turned into dL/d(pre-activation) in place.
        let (mut cur, mut next) = (grad_a, grad_b);
        cur[..grad_output.len()].copy_from_slice(grad_output);
        for l in (0..n).rev() {
            let layer = self.layers[l];
            let len_out = batch * layer.output;
            let gz = &mut cur[..len_out];
            self.activation(l)
                .backward_inplace(gz, &acts[l + 1][..len_out]);
            let x = &acts[l][..batch * layer.input];
            let range = self.layer_range(l);
            let (p, gp) = (&params[range.clone()], &mut grad_params[range]);
            if l > 0 {
                let gx = &mut next[..batch * layer.input];
                layer.backward_beta(p, x, gz, batch, gp, Some(gx), 0.0);
                std::mem::swap(&mut cur, &mut next);
            } else {
                layer.backward_beta(p, x, gz, batch, gp, grad_input.take(), 1.0);
            }
        }
    }

    /// A workspace for the R-operator passes.
    pub fn r_workspace(&self) -> MlpRWorkspace {
        MlpRWorkspace::default()
    }

    /// Pearlmutter's R-forward pass: the directional derivative `R{output} = d output(params +
    /// t v) / dt` at `t = 0`, for the inputs of the last [`Mlp::forward`] made with `ws` (the
    /// same `params` must be passed; the input is held fixed). Returns `R{output}`
    /// (`batch x output_dim`), which stays in `rws` for [`Mlp::r_backward`].
    ///
    /// Per layer, with `z = x Wᵀ + b` and `y = act(z)`: `R{z} = R{x} Wᵀ + x V_Wᵀ + v_b` and
    /// `R{y} = act'(z) R{z}`.
    pub fn r_forward<'w>(
        &self,
        params: &[f32],
        v: &[f32],
        ws: &MlpWorkspace,
        rws: &'w mut MlpRWorkspace,
    ) -> &'w [f32] {
        self.check_params(params.len(), "params");
        self.check_params(v.len(), "direction");
        let batch = ws.batch;
        assert_eq!(
            ws.acts.len(),
            self.widths.len(),
            "Mlp {:?}: r_forward needs a forward pass first",
            self.widths
        );
        self.reserve_r(rws, batch);
        for (l, layer) in self.layers.iter().enumerate() {
            let range = self.layer_range(l);
            let (p, vl) = (&params[range.clone()], &v[range]);
            let (w, vw, vb) = (layer.weight(p), layer.weight(vl), layer.bias(vl));
            let x = &ws.acts[l][..batch * layer.input];
            let y = &ws.acts[l + 1][..batch * layer.output];
            let (before, after) = rws.r_acts.split_at_mut(l + 1);
            let rz = &mut after[0][..batch * layer.output];
            // x V_Wᵀ (V_Wᵀ is stored input x output, like the weight).
            gemm_rows(
                batch,
                layer.input,
                layer.output,
                x,
                layer.input,
                1,
                vw,
                Beta::Zero,
                rz,
            );
            if l > 0 {
                // + R{x} Wᵀ; the network input does not depend on the parameters.
                let rx = &before[l][..batch * layer.input];
                gemm_rows(
                    batch,
                    layer.input,
                    layer.output,
                    rx,
                    layer.input,
                    1,
                    w,
                    Beta::One,
                    rz,
                );
            }
            Activation::Identity.bias_forward(rz, vb);
            // act'(z) expressed through y, as in the backward pass.
            self.activation(l).backward_inplace(rz, y);
        }
        &rws.r_acts[self.layers.len()][..batch * self.output_dim()]
    }

    /// Backward pass and its R-operator in one sweep (forward-over-reverse): given
    /// `grad_output = dL/d(output)` and its directional derivative `r_grad_output =
    /// R{dL/d(output)}` (which the loss supplies from [`Mlp::r_forward`]'s `R{output}`), adds
    /// `R{dL/dparams}` into `r_grad_params` and, if given, `dL/dparams` into `grad_params`.
    /// With `L` a loss of the output, `R{dL/dparams}` is the Hessian-vector product `H v` of
    /// `L` w.r.t. the parameters. Needs the last [`Mlp::forward`] (with `ws`) and
    /// [`Mlp::r_forward`] (with `rws`) made with the same `params` and `v`.
    ///
    /// Per layer, from `dy = dL/dy` and `R{dy}`: `dz = act'(z) dy`, `R{dz} = act'(z) R{dy} +
    /// act''(z) R{z} dy` (tanh: `act'' R{z} = -2 y R{y}`; ReLU and identity: 0), `R{dW} =
    /// R{x}ᵀ dz + xᵀ R{dz}`, `R{db} = sum R{dz}`, `R{dx} = R{dz} W + dz V_W`.
    #[allow(clippy::too_many_arguments)]
    pub fn r_backward(
        &self,
        params: &[f32],
        v: &[f32],
        ws: &MlpWorkspace,
        rws: &mut MlpRWorkspace,
        grad_output: &[f32],
        r_grad_output: &[f32],
        mut grad_params: Option<&mut [f32]>,
        r_grad_params: &mut [f32],
    ) {
        self.check_r_backward(
            params.len(),
            v.len(),
            ws.batch,
            rws,
            grad_output.len(),
            r_grad_output.len(),
            grad_params.as_deref().map(<[f32]>::len),
            r_grad_params.len(),
        );
        let batch = ws.batch;
        let out_len = batch * self.output_dim();
        let MlpRWorkspace {
            r_acts,
            grad_a,
            grad_b,
            r_grad_a,
            r_grad_b,
        } = rws;
        let acts = &ws.acts;
        // `cur` / `rcur` hold dL/dy and R{dL/dy} of layer l's output, turned into dz and
        // R{dz} in place; `next` / `rnext` receive the same for its input (layer l - 1).
        let (mut cur, mut next) = (grad_a, grad_b);
        let (mut rcur, mut rnext) = (r_grad_a, r_grad_b);
        cur[..out_len].copy_from_slice(grad_output);
        rcur[..out_len].copy_from_slice(r_grad_output);
        for l in (0..self.layers.len()).rev() {
            let layer = self.layers[l];
            let len_out = batch * layer.output;
            let len_in = batch * layer.input;
            let y = &acts[l + 1][..len_out];
            let ry = &r_acts[l + 1][..len_out];
            let (dz, rdz) = (&mut cur[..len_out], &mut rcur[..len_out]);
            r_activation_backward(self.activation(l), y, ry, dz, rdz);
            let range = self.layer_range(l);
            let (p, vl) = (&params[range.clone()], &v[range.clone()]);
            let x = &acts[l][..len_in];
            if let Some(gp) = grad_params.as_deref_mut() {
                layer.backward_beta(p, x, dz, batch, &mut gp[range.clone()], None, 0.0);
            }
            // The network input does not depend on the parameters: no R{x} term at layer 0,
            // and no gradient to pass further down.
            let rx = (l > 0).then(|| &r_acts[l][..len_in]);
            r_param_grads(layer, batch, x, rx, dz, rdz, &mut r_grad_params[range]);
            if l > 0 {
                let (dx, rdx) = (&mut next[..len_in], &mut rnext[..len_in]);
                r_input_grads(layer, batch, p, vl, dz, rdz, dx, rdx);
                std::mem::swap(&mut cur, &mut next);
                std::mem::swap(&mut rcur, &mut rnext);
            }
        }
    }

    /// The length checks of [`Mlp::r_backward`] (a wrong length is a caller's bug).
    #[allow(clippy::too_many_arguments)]
    fn check_r_backward(
        &self,
        params: usize,
        v: usize,
        batch: usize,
        rws: &MlpRWorkspace,
        grad_output: usize,
        r_grad_output: usize,
        grad_params: Option<usize>,
        r_grad_params: usize,
    ) {
        self.check_params(params, "params");
        self.check_params(v, "direction");
        self.check_params(r_grad_params, "r_grad_params");
        if let Some(g) = grad_params {
            self.check_params(g, "grad_params");
        }
        let out_len = batch * self.output_dim();
        assert_eq!(grad_output, out_len, "grad_output has the wrong length");
        assert_eq!(r_grad_output, out_len, "r_grad_output has the wrong length");
        assert!(
            rws.r_acts.len() == self.widths.len() && rws.r_acts[self.layers.len()].len() >= out_len,
            "Mlp {:?}: r_backward needs r_forward first",
            self.widths
        );
    }

    fn reserve_r(&self, rws: &mut MlpRWorkspace, batch: usize) {
        if rws.r_acts.len() != self.widths.len() {
            rws.r_acts = vec![Vec::new(); self.widths.len()];
        }
        for (a, &w) in rws.r_acts.iter_mut().zip(&self.widths).skip(1) {
            if a.len() < batch * w {
                a.resize(batch * w, 0.0);
            }
        }
        let widest = self.widths.iter().copied().max().unwrap_or(0) * batch;
        for g in [
            &mut rws.grad_a,
            &mut rws.grad_b,
            &mut rws.r_grad_a,
            &mut rws.r_grad_b,
        ] {
            if g.len() < widest {
                g.resize(widest, 0.0);
            }
        }
    }

    /// Like [`Mlp::backward`] but computes only `dL/d(input)`, *added* into `grad_input`
    /// (`batch x input_dim`), skipping every parameter gradient: about half the work, for
    /// differentiating through a network that is not being trained by this loss (a TD3
    /// actor's step through its critic).
    pub fn backward_input(
        &self,
        params: &[f32],
        ws: &mut MlpWorkspace,
        grad_output: &[f32],
        grad_input: &mut [f32],
    ) {
        self.check_params(params.len(), "params");
        let batch = ws.batch;
        assert_eq!(
            grad_output.len(),
            batch * self.output_dim(),
            "grad_output has the wrong length"
        );
        assert_eq!(
            grad_input.len(),
            batch * self.input_dim(),
            "grad_input has the wrong length"
        );
        let n = self.layers.len();
        let MlpWorkspace {
            acts,
            grad_a,
            grad_b,
            ..
        } = ws;
        let (mut cur, mut next) = (grad_a, grad_b);
        cur[..grad_output.len()].copy_from_slice(grad_output);
        for l in (0..n).rev() {
            let layer = self.layers[l];
            let len_out = batch * layer.output;
            let gz = &mut cur[..len_out];
            self.activation(l)
                .backward_inplace(gz, &acts[l + 1][..len_out]);
            let p = &params[self.layer_range(l)];
            if l > 0 {
                let gx = &mut next[..batch * layer.input];
                layer.backward_input(p, gz, batch, gx, 0.0);
                std::mem::swap(&mut cur, &mut next);
            } else {
                layer.backward_input(p, gz, batch, grad_input, 1.0);
            }
        }
    }

    fn reserve(&self, ws: &mut MlpWorkspace, batch: usize) {
        if ws.acts.len() != self.widths.len() {
            ws.acts = vec![Vec::new(); self.widths.len()];
        }
        for (a, &w) in ws.acts.iter_mut().zip(&self.widths) {
            if a.len() < batch * w {
                a.resize(batch * w, 0.0);
            }
        }
        let widest = self.widths.iter().copied().max().unwrap_or(0) * batch;
        for g in [&mut ws.grad_a, &mut ws.grad_b] {
            if g.len() < widest {
                g.resize(widest, 0.0);
            }
        }
    }
}

/// [`Mlp::r_backward`]'s activation step of one layer: turns `dz = dL/dy` and `rdz = R{dL/dy}`
/// into `dL/dz = act'(z) dy` and `R{dL/dz} = act'(z) R{dy} + act''(z) R{z} dy` in place,
/// with `y = act(z)` and `ry = R{y}` (tanh: `act''(z) R{z} = -2 y R{y}`; ReLU and identity:
/// 0). `R{dz}` comes first because it reads `dy` before `dy` becomes `dz`.
#[inline]
fn r_activation_backward(act: Activation, y: &[f32], ry: &[f32], dz: &mut [f32], rdz: &mut [f32]) {
    act.backward_inplace(rdz, y);
    if act == Activation::Tanh {
        for ((r, &d), (&yi, &ryi)) in rdz.iter_mut().zip(dz.iter()).zip(y.iter().zip(ry)) {
            *r -= 2.0 * yi * ryi * d;
        }
    }
    act.backward_inplace(dz, y);
}

/// [`Mlp::r_backward`]'s parameter step of one layer: adds `R{dW} = xᵀ R{dz} + R{x}ᵀ dz` and
/// `R{db} = sum R{dz}` into the layer's block `rgp` of `R{dL/dparams}` (`rx = R{x}` is `None`
/// at the first layer, whose input is data). The two products accumulate in this order.
#[inline]
fn r_param_grads(
    layer: Linear,
    batch: usize,
    x: &[f32],
    rx: Option<&[f32]>,
    dz: &[f32],
    rdz: &[f32],
    rgp: &mut [f32],
) {
    let (rgw, rgb) = layer.weight_bias_mut(rgp);
    // R{dW} is stored input x output, like the weight: xᵀ R{dz}.
    gemm_rows(
        layer.input,
        batch,
        layer.output,
        x,
        1,
        layer.input,
        rdz,
        Beta::One,
        rgw,
    );
    add_column_sums(rgb, rdz);
    if let Some(rx) = rx {
        // + R{x}ᵀ dz.
        gemm_rows(
            layer.input,
            batch,
            layer.output,
            rx,
            1,
            layer.input,
            dz,
            Beta::One,
            rgw,
        );
    }
}

/// [`Mlp::r_backward`]'s input step of one layer: `dx = dz W` and `R{dx} = R{dz} W + dz V_W`
/// (`p` the layer's parameters, `vl` its block of the direction; W stored transposed, hence
/// `Op::T`), overwriting `dx` and `rdx`.
#[allow(clippy::too_many_arguments)]
#[inline]
fn r_input_grads(
    layer: Linear,
    batch: usize,
    p: &[f32],
    vl: &[f32],
    dz: &[f32],
    rdz: &[f32],
    dx: &mut [f32],
    rdx: &mut [f32],
) {
    let (w, vw) = (layer.weight(p), layer.weight(vl));
    gemm(
        batch,
        layer.output,
        layer.input,
        1.0,
        dz,
        Op::N,
        w,
        Op::T,
        0.0,
        dx,
    );
    gemm(
        batch,
        layer.output,
        layer.input,
        1.0,
        rdz,
        Op::N,
        w,
        Op::T,
        0.0,
        rdx,
    );
    gemm(
        batch,
        layer.output,
        layer.input,
        1.0,
        dz,
        Op::N,
        vw,
        Op::T,
        1.0,
        rdx,
    );
}
