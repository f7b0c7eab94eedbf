//! A GRU cell unrolled over a sequence, with backpropagation through time (MQL's context
//! encoder).
//!
//! Equations and parameter layout follow PyTorch's `nn.GRU` (one layer), gates in the order
//! reset `r`, update `z`, candidate `n`:
//!
//! ```text
//! r = σ(W_ir x + b_ir + W_hr h + b_hr)
//! z = σ(W_iz x + b_iz + W_hz h + b_hz)
//! n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
//! h' = (1 - z) ⊙ n + z ⊙ h
//! ```
//!
//! The flat parameter vector is `[weight_ih (3H x I), weight_hh (3H x H), bias_ih (3H),
//! bias_hh (3H)]`, each row-major, so the four blocks map one-to-one onto PyTorch's tensors.
//! Sequences are time-major: `inputs` is `steps x batch x input`.

use crate::activation::{sigmoid, tanh};
use crate::gemm::{Op, add_column_sums, gemm};
use crate::init;
use crate::simd::dispatch;
use metarl_core::{Error, Result, Rng};

/// The shape of a single-layer GRU; parameters live in a caller's slice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Gru {
    input: usize,
    hidden: usize,
}

/// Buffers a [`Gru`] keeps between forward and backward: the input projections and gate values
/// of every step. They grow to the largest `steps x batch` seen and are reused.
#[derive(Clone, Debug, Default)]
pub struct GruWorkspace {
    steps: usize,
    batch: usize,
    /// Copy of the inputs (`T x B x I`).
    x: Vec<f32>,
    /// `h_0 .. h_T` (`(T + 1) x B x H`); `h[0]` is the initial state.
    h: Vec<f32>,
    /// Per step the planes `r`, `z`, `n` after their nonlinearity, each `B x H` (`T x 3 x B x
    /// H`): the layout the vectorised gate loops read and write, with no reshuffle.
    gates: Vec<f32>,
    /// Per step `W_hn h + b_hn` (`T x B x H`), needed for the gradient of `r`.
    hn: Vec<f32>,
    /// Scratch: input projections of all steps, later reused for their gradients (`T x B x 3H`).
    gi: Vec<f32>,
    /// Scratch: hidden projections for one step / their gradients (`B x 3H`).
    gh: Vec<f32>,
    /// Scratch: running `dL/dh` (`B x H`).
    dh: Vec<f32>,
    /// Scratch: one step's gate-gradient planes (`4 x B x H`).
    pre: Vec<f32>,
}

impl GruWorkspace {
    /// Hidden states `h_1 .. h_T` of the last forward pass (`T x B x H`).
    pub fn outputs(&self, hidden: usize) -> &[f32] {
        &self.h[self.batch * hidden..(self.steps + 1) * self.batch * hidden]
    }
}

dispatch! {
    /// The gates and the next state of one step for every sequence of the batch, from the
    /// input and hidden projections (`batch x 3H` each); `gates` receives the planes `r`,
    /// `z`, `n` (`3 x batch x H`). Compiled for the widest vector unit (the gate loop was a
    /// quarter of an MQL update as scalar code). The pre-activations are gathered into the
    /// planes first, so the transcendental part runs over `batch x H` lanes rather than rows
    /// of `H` (8-30: too short to fill a vector). [`tanh`] and [`sigmoid`] are branch-free and
    /// Rust does not contract or reorder float operations, so every lane computes the scalar
    /// code's bits.
    fn gate_step(
        h: usize,
        gi_t: &[f32],
        gh: &[f32],
        b_ih: &[f32],
        b_hh: &[f32],
        h_prev: &[f32],
        gates: &mut [f32],
        hn: &mut [f32],
        h_next: &mut [f32],
    ) = gate_step_impl;
}

#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn gate_step_impl(
    h: usize,
    gi_t: &[f32],
    gh: &[f32],
    b_ih: &[f32],
    b_hh: &[f32],
    h_prev: &[f32],
    gates: &mut [f32],
    hn: &mut [f32],
    h_next: &mut [f32],
) {
    let g3 = 3 * h;
    let bh = hn.len();
    let (pr, rest) = gates[..3 * bh].split_at_mut(bh);
    let (pz, pn) = rest.split_at_mut(bh);
    let (b_ir, b_iz, b_in) = (&b_ih[..h], &b_ih[h..2 * h], &b_ih[2 * h..g3]);
    let (b_hr, b_hz, b_hn) = (&b_hh[..h], &b_hh[h..2 * h], &b_hh[2 * h..g3]);
    // 1. Pre-activations, row by row (additions in the scalar code's order).
    for (((gi_b, gh_b), hn_b), ((pr_b, pz_b), pn_b)) in gi_t
        .chunks_exact(g3)
        .zip(gh.chunks_exact(g3))
        .zip(hn.chunks_exact_mut(h))
        .zip(
            pr.chunks_exact_mut(h)
                .zip(pz.chunks_exact_mut(h))
                .zip(pn.chunks_exact_mut(h)),
        )
    {
        for k in 0..h {
            pr_b[k] = gi_b[k] + b_ir[k] + gh_b[k] + b_hr[k];
            pz_b[k] = gi_b[h + k] + b_iz[k] + gh_b[h + k] + b_hz[k];
            pn_b[k] = gi_b[2 * h + k] + b_in[k];
            hn_b[k] = gh_b[2 * h + k] + b_hn[k];
        }
    }
    // 2. The nonlinearities and the new state over all batch x H lanes at once, in place.
    let (hn, h_prev) = (&hn[..bh], &h_prev[..bh]);
    let h_next = &mut h_next[..bh];
    for j in 0..bh {
        let r = sigmoid(pr[j]);
        let z = sigmoid(pz[j]);
        let n = tanh(pn[j] + r * hn[j]);
        pr[j] = r;
        pz[j] = z;
        pn[j] = n;
        h_next[j] = (1.0 - z) * n + z * h_prev[j];
    }
}

dispatch! {
    /// The gradients of one step's gate pre-activations from `dL/dh'` (`dh`, replaced by its
    /// direct part `dL/dh' * z`), over all `batch x H` lanes at once like [`gate_step`];
    /// `planes` receives `da_r`, `da_z`, `da_n` and `da_n * r` (`4 x batch x H`).
    fn gate_grad(
        gates: &[f32],
        hn: &[f32],
        h_prev: &[f32],
        dh: &mut [f32],
        planes: &mut [f32],
    ) = gate_grad_impl;
}

#[inline(always)]
fn gate_grad_impl(gates: &[f32], hn: &[f32], h_prev: &[f32], dh: &mut [f32], planes: &mut [f32]) {
    let bh = dh.len();
    let (r, z, n) = (&gates[..bh], &gates[bh..2 * bh], &gates[2 * bh..3 * bh]);
    let (hn, h_prev) = (&hn[..bh], &h_prev[..bh]);
    let (a_r, rest) = planes[..4 * bh].split_at_mut(bh);
    let (a_z, rest) = rest.split_at_mut(bh);
    let (a_n, a_nr) = rest.split_at_mut(bh);
    for j in 0..bh {
        let (r, z, n) = (r[j], z[j], n[j]);
        let d = dh[j];
        let dn = d * (1.0 - z);
        let dz = d * (h_prev[j] - n);
        let da_n = dn * (1.0 - n * n);
        a_r[j] = da_n * hn[j] * r * (1.0 - r);
        a_z[j] = dz * z * (1.0 - z);
        a_n[j] = da_n;
        a_nr[j] = da_n * r;
        // The direct path h -> h' through the update gate.
        dh[j] = d * z;
    }
}

impl Gru {
    /// A GRU with `input` features per step and `hidden` state units (both positive).
    pub fn new(input: usize, hidden: usize) -> Result<Self> {
        if input == 0 || hidden == 0 {
            return Err(Error::invalid(
                "gru",
                format!("input {input}, hidden {hidden}"),
                "positive input and hidden sizes",
            ));
        }
        Ok(Gru { input, hidden })
    }

    /// Input width per step.
    pub fn input_dim(&self) -> usize {
        self.input
    }

    /// Hidden state width.
    pub fn hidden_dim(&self) -> usize {
        self.hidden
    }

    /// Length of the flat parameter vector: `3H (I + H) + 6H`.
    pub fn num_params(&self) -> usize {
        3 * self.hidden * (self.input + self.hidden) + 6 * self.hidden
    }

    /// A new parameter vector of zeros.
    pub fn zeros(&self) -> Vec<f32> {
        vec![0.0; self.num_params()]
    }

    /// A workspace for this cell (sized on first use).
    pub fn workspace(&self) -> GruWorkspace {
        GruWorkspace::default()
    }

    /// Offsets of `weight_ih`, `weight_hh`, `bias_ih`, `bias_hh` and the end.
    fn blocks(&self) -> [usize; 5] {
        let (i, h) = (self.input, self.hidden);
        let a = 3 * h * i;
        let b = a + 3 * h * h;
        [0, a, b, b + 3 * h, b + 6 * h]
    }

    fn check_params(&self, len: usize, what: &str) {
        assert_eq!(
            len,
            self.num_params(),
            "Gru {}->{}: {what} has the wrong length",
            self.input,
            self.hidden
        );
    }

    /// PyTorch's default GRU init: every parameter uniform in `±1/sqrt(hidden)`.
    pub fn init_uniform(&self, params: &mut [f32], rng: &mut Rng) {
        self.check_params(params.len(), "params");
        init::uniform(params, 1.0 / (self.hidden as f32).sqrt(), rng);
    }

    /// Orthogonal input and recurrent weights per gate (gain 1), zero biases: a common choice
    /// for stable recurrent training.
    pub fn init_orthogonal(&self, params: &mut [f32], rng: &mut Rng) {
        self.check_params(params.len(), "params");
        let [wi, wh, bi, _, _] = self.blocks();
        let (i, h) = (self.input, self.hidden);
        for g in 0..3 {
            init::orthogonal(
                &mut params[wi + g * h * i..wi + (g + 1) * h * i],
                h,
                i,
                1.0,
                rng,
            );
            init::orthogonal(
                &mut params[wh + g * h * h..wh + (g + 1) * h * h],
                h,
                h,
                1.0,
                rng,
            );
        }
        params[bi..].fill(0.0);
    }

    fn reserve(&self, ws: &mut GruWorkspace, steps: usize, batch: usize) {
        let (i, h) = (self.input, self.hidden);
        let grow = |v: &mut Vec<f32>, n: usize| {
            if v.len() < n {
                v.resize(n, 0.0);
            }
        };
        grow(&mut ws.x, steps * batch * i);
        grow(&mut ws.h, (steps + 1) * batch * h);
        grow(&mut ws.gates, steps * batch * 3 * h);
        grow(&mut ws.hn, steps * batch * h);
        grow(&mut ws.gi, steps * batch * 3 * h);
        grow(&mut ws.gh, batch * 3 * h);
        grow(&mut ws.dh, batch * h);
        grow(&mut ws.pre, 4 * batch * h);
    }

    /// Runs the cell over `steps` steps of `batch` sequences from the initial state `h0`
    /// (`batch x hidden`; zeros for a fresh context). Returns all hidden states `h_1 .. h_T`
    /// (`steps x batch x hidden`); the last `batch x hidden` block is the final state.
    pub fn forward<'w>(
        &self,
        params: &[f32],
        inputs: &[f32],
        h0: &[f32],
        steps: usize,
        ws: &'w mut GruWorkspace,
    ) -> &'w [f32] {
        self.check_params(params.len(), "params");
        let (i, h) = (self.input, self.hidden);
        assert!(
            h0.len().is_multiple_of(h),
            "h0 length {} is not a multiple of hidden {h}",
            h0.len()
        );
        let batch = h0.len() / h;
        assert_eq!(
            inputs.len(),
            steps * batch * i,
            "inputs must be steps x batch x input"
        );
        self.stage_inputs(ws, steps, batch).copy_from_slice(inputs);
        ws.h[..batch * h].copy_from_slice(h0);
        self.run(params, ws)
    }

    /// The input buffer of `ws` for a [`Gru::forward_staged`] over `steps` steps of `batch`
    /// sequences (`steps x batch x input`, to be filled completely): a caller that builds
    /// its inputs anyway (a transposition, say) writes them here instead of copying them in.
    pub fn stage_inputs<'w>(
        &self,
        ws: &'w mut GruWorkspace,
        steps: usize,
        batch: usize,
    ) -> &'w mut [f32] {
        self.reserve(ws, steps, batch);
        ws.steps = steps;
        ws.batch = batch;
        &mut ws.x[..steps * batch * self.input]
    }

    /// [`Gru::forward`] over the inputs staged with [`Gru::stage_inputs`], from a zero initial
    /// state.
    pub fn forward_staged<'w>(&self, params: &[f32], ws: &'w mut GruWorkspace) -> &'w [f32] {
        self.check_params(params.len(), "params");
        ws.h[..ws.batch * self.hidden].fill(0.0);
        self.run(params, ws)
    }

    /// The recurrence over `ws.x` from `ws.h[0]` (sizes reserved and recorded in `ws`).
    fn run<'w>(&self, params: &[f32], ws: &'w mut GruWorkspace) -> &'w [f32] {
        let (i, h) = (self.input, self.hidden);
        let (steps, batch) = (ws.steps, ws.batch);
        let [wi, wh, bi, bh, end] = self.blocks();
        let (w_ih, w_hh) = (&params[wi..wh], &params[wh..bi]);
        let (b_ih, b_hh) = (&params[bi..bh], &params[bh..end]);
        let (g3, bh_len) = (3 * h, batch * h);
        // All input projections in one product: they do not depend on the recurrence.
        let gi = &mut ws.gi[..steps * batch * g3];
        gemm(
            steps * batch,
            i,
            g3,
            1.0,
            &ws.x[..steps * batch * i],
            Op::N,
            w_ih,
            Op::T,
            0.0,
            gi,
        );
        for t in 0..steps {
            let (h_done, h_rest) = ws.h.split_at_mut((t + 1) * bh_len);
            let h_prev = &h_done[t * bh_len..];
            let h_next = &mut h_rest[..bh_len];
            let gh = &mut ws.gh[..batch * g3];
            gemm(batch, h, g3, 1.0, h_prev, Op::N, w_hh, Op::T, 0.0, gh);
            let gates = &mut ws.gates[t * batch * g3..(t + 1) * batch * g3];
            let hn = &mut ws.hn[t * bh_len..(t + 1) * bh_len];
            let gi_t = &ws.gi[t * batch * g3..(t + 1) * batch * g3];
            gate_step(h, gi_t, gh, b_ih, b_hh, h_prev, gates, hn, h_next);
        }
        ws.outputs(h)
    }

    /// Backpropagation through time for the last [`Gru::forward`] made with `ws` (same
    /// `params`). `grad_outputs` is `dL/dh_t` for every step (`steps x batch x hidden`) and/or
    /// `grad_final` is `dL/dh_T` (`batch x hidden`); either may be omitted. Adds `dL/dparams`
    /// into `grad_params` and, if given, `dL/dinputs` into `grad_inputs` (`steps x batch x
    /// input`) and `dL/dh0` into `grad_h0` (`batch x hidden`).
    #[allow(clippy::too_many_arguments)]
    pub fn backward(
        &self,
        params: &[f32],
        ws: &mut GruWorkspace,
        grad_outputs: Option<&[f32]>,
        grad_final: Option<&[f32]>,
        grad_params: &mut [f32],
        grad_inputs: Option<&mut [f32]>,
        grad_h0: Option<&mut [f32]>,
    ) {
        self.check_params(params.len(), "params");
        self.check_params(grad_params.len(), "grad_params");
        let bh_len = ws.batch * self.hidden;
        if let Some(g) = grad_outputs {
            assert_eq!(
                g.len(),
                ws.steps * bh_len,
                "grad_outputs must be steps x batch x hidden"
            );
        }
        if let Some(g) = grad_final {
            assert_eq!(g.len(), bh_len, "grad_final must be batch x hidden");
        }
        let [wi, wh, bi, bh, end] = self.blocks();
        let (w_ih, w_hh) = (&params[wi..wh], &params[wh..bi]);
        let (gw_ih, rest) = grad_params.split_at_mut(wh);
        let (gw_hh, rest) = rest.split_at_mut(bi - wh);
        let (gb_ih, gb_hh) = rest.split_at_mut(bh - bi);
        debug_assert_eq!(gb_hh.len(), end - bh);
        self.backward_through_time(w_hh, ws, grad_outputs, grad_final, gw_hh, gb_hh);
        if let Some(g0) = grad_h0 {
            assert_eq!(g0.len(), bh_len, "grad_h0 must be batch x hidden");
            for (a, &d) in g0.iter_mut().zip(ws.dh[..bh_len].iter()) {
                *a += d;
            }
        }
        self.backward_inputs(w_ih, ws, gw_ih, gb_ih, grad_inputs);
    }

    /// The recurrent half of [`Gru::backward`]: walks the steps last to first carrying
    /// `dL/dh` in `ws.dh`, adds the hidden-side gradients (`dW_hh`, `db_hh`) as it goes, and
    /// leaves each step's input-projection gradient in `ws.gi` (over the projections, which
    /// backward no longer needs) and `dL/dh_0` in `ws.dh`. The input side is one product over
    /// all steps afterwards ([`Gru::backward_inputs`]): it is not part of the recurrence.
    #[inline]
    fn backward_through_time(
        &self,
        w_hh: &[f32],
        ws: &mut GruWorkspace,
        grad_outputs: Option<&[f32]>,
        grad_final: Option<&[f32]>,
        gw_hh: &mut [f32],
        gb_hh: &mut [f32],
    ) {
        let h = self.hidden;
        let (steps, batch) = (ws.steps, ws.batch);
        let (g3, bh_len) = (3 * h, batch * h);
        let dh = &mut ws.dh[..bh_len];
        match grad_final {
            Some(g) => dh.copy_from_slice(g),
            None => dh.fill(0.0),
        }
        for t in (0..steps).rev() {
            if let Some(g) = grad_outputs {
                for (d, &x) in dh.iter_mut().zip(&g[t * bh_len..(t + 1) * bh_len]) {
                    *d += x;
                }
            }
            let h_prev = &ws.h[t * bh_len..(t + 1) * bh_len];
            let gates = &ws.gates[t * batch * g3..(t + 1) * batch * g3];
            let hn = &ws.hn[t * bh_len..(t + 1) * bh_len];
            // `gi` now receives the gradient w.r.t. the input projections of step t.
            let dgi = &mut ws.gi[t * batch * g3..(t + 1) * batch * g3];
            let dgh = &mut ws.gh[..batch * g3];
            let planes = &mut ws.pre[..4 * bh_len];
            gate_grad(gates, hn, h_prev, dh, planes);
            planes_to_rows(h, planes, dgi, dgh);
            // dW_hh += dGhᵀ h_prev; db_hh += colsum(dGh); dh_prev += dGh W_hh
            gemm(g3, batch, h, 1.0, dgh, Op::T, h_prev, Op::N, 1.0, gw_hh);
            add_column_sums(gb_hh, dgh);
            gemm(batch, g3, h, 1.0, dgh, Op::N, w_hh, Op::N, 1.0, dh);
        }
    }

    /// The input side of [`Gru::backward`], all steps at once from the input-projection
    /// gradients that [`Gru::backward_through_time`] left in `ws.gi`: `dW_ih`, `db_ih` and, if
    /// asked for, `dL/dinputs` (`steps x batch x input`, added into `grad_inputs`).
    #[inline]
    fn backward_inputs(
        &self,
        w_ih: &[f32],
        ws: &GruWorkspace,
        gw_ih: &mut [f32],
        gb_ih: &mut [f32],
        grad_inputs: Option<&mut [f32]>,
    ) {
        let (i, g3) = (self.input, 3 * self.hidden);
        let tb = ws.steps * ws.batch;
        let dgi = &ws.gi[..tb * g3];
        let x = &ws.x[..tb * i];
        gemm(g3, tb, i, 1.0, dgi, Op::T, x, Op::N, 1.0, gw_ih);
        add_column_sums(gb_ih, dgi);
        if let Some(gx) = grad_inputs {
            assert_eq!(
                gx.len(),
                tb * i,
                "grad_inputs must be steps x batch x input"
            );
            gemm(tb, g3, i, 1.0, dgi, Op::N, w_ih, Op::N, 1.0, gx);
        }
    }
}

/// Copies one step's gate-gradient planes (`da_r`, `da_z`, `da_n`, `da_n ⊙ r`, each `batch x
/// H`, as [`gate_grad`] writes them) back into the rows (`batch x 3H`) that the products of
/// [`Gru::backward_through_time`] read: `dgi` gets `[da_r, da_z, da_n]` (the input
/// projections' gradients), `dgh` gets `[da_r, da_z, da_n ⊙ r]` (the hidden projections',
/// where the reset gate multiplies `W_hn h + b_hn`).
#[inline]
fn planes_to_rows(h: usize, planes: &[f32], dgi: &mut [f32], dgh: &mut [f32]) {
    let bh_len = planes.len() / 4;
    let g3 = 3 * h;
    let (a_r, rest) = planes.split_at(bh_len);
    let (a_z, rest) = rest.split_at(bh_len);
    let (a_n, a_nr) = rest.split_at(bh_len);
    for (b, (dgi_b, dgh_b)) in dgi
        .chunks_exact_mut(g3)
        .zip(dgh.chunks_exact_mut(g3))
        .enumerate()
    {
        let lanes = b * h..(b + 1) * h;
        dgi_b[..h].copy_from_slice(&a_r[lanes.clone()]);
        dgi_b[h..2 * h].copy_from_slice(&a_z[lanes.clone()]);
        dgi_b[2 * h..].copy_from_slice(&a_n[lanes.clone()]);
        dgh_b[..h].copy_from_slice(&a_r[lanes.clone()]);
        dgh_b[h..2 * h].copy_from_slice(&a_z[lanes.clone()]);
        dgh_b[2 * h..].copy_from_slice(&a_nr[lanes]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use metarl_core::rng_from;

    /// The gate loop as plain scalar code (the form it had before it was vectorised).
    fn reference(gru: &Gru, p: &[f32], x: &[f32], h0: &[f32], steps: usize) -> Vec<f32> {
        let (i, h) = (gru.input, gru.hidden);
        let [wi, wh, bi, bh, end] = gru.blocks();
        let (b_ih, b_hh) = (&p[bi..bh], &p[bh..end]);
        let batch = h0.len() / h;
        let g3 = 3 * h;
        let mut gi = vec![0.0; steps * batch * g3];
        gemm(
            steps * batch,
            i,
            g3,
            1.0,
            x,
            Op::N,
            &p[wi..wh],
            Op::T,
            0.0,
            &mut gi,
        );
        let mut hs = h0.to_vec();
        let mut out = Vec::new();
        for t in 0..steps {
            let mut gh = vec![0.0; batch * g3];
            gemm(
                batch,
                h,
                g3,
                1.0,
                &hs,
                Op::N,
                &p[wh..bi],
                Op::T,
                0.0,
                &mut gh,
            );
            let mut next = vec![0.0; batch * h];
            for b in 0..batch {
                let gi_b = &gi[(t * batch + b) * g3..(t * batch + b + 1) * g3];
                let gh_b = &gh[b * g3..(b + 1) * g3];
                for k in 0..h {
                    let r = sigmoid(gi_b[k] + b_ih[k] + gh_b[k] + b_hh[k]);
                    let z = sigmoid(gi_b[h + k] + b_ih[h + k] + gh_b[h + k] + b_hh[h + k]);
                    let hn_k = gh_b[2 * h + k] + b_hh[2 * h + k];
                    let n = tanh(gi_b[2 * h + k] + b_ih[2 * h + k] + r * hn_k);
                    next[b * h + k] = (1.0 - z) * n + z * hs[b * h + k];
                }
            }
            hs = next;
            out.extend_from_slice(&hs);
        }
        out
    }

    #[test]
    fn staged_inputs_give_forwards_bits() {
        let (i, h, batch, steps) = (6, 5, 9, 4);
        let gru = Gru::new(i, h).unwrap();
        let mut p = gru.zeros();
        gru.init_uniform(&mut p, &mut rng_from(8));
        let x: Vec<f32> = (0..steps * batch * i)
            .map(|j| (j as f32 * 0.29).cos())
            .collect();
        let mut ws = gru.workspace();
        let want = gru
            .forward(&p, &x, &vec![0.0; batch * h], steps, &mut ws)
            .to_vec();
        // A workspace that last ran something larger, with another initial state.
        let mut staged = gru.workspace();
        gru.forward(&p, &[0.5; 7 * 11 * 6], &[0.3; 11 * 5], 7, &mut staged);
        gru.stage_inputs(&mut staged, steps, batch)
            .copy_from_slice(&x);
        let got = gru.forward_staged(&p, &mut staged).to_vec();
        assert_eq!(got, want);
    }

    #[test]
    fn vectorised_gates_give_the_scalar_bits() {
        for &(i, h, batch, steps) in &[(5, 8, 128, 4), (24, 20, 7, 20), (36, 30, 33, 3)] {
            let gru = Gru::new(i, h).unwrap();
            let mut p = gru.zeros();
            gru.init_uniform(&mut p, &mut rng_from(3));
            let x: Vec<f32> = (0..steps * batch * i)
                .map(|j| (j as f32 * 0.37).sin() * 2.0)
                .collect();
            let h0: Vec<f32> = (0..batch * h).map(|j| (j as f32 * 0.11).cos()).collect();
            let mut ws = gru.workspace();
            let got = gru.forward(&p, &x, &h0, steps, &mut ws).to_vec();
            let want = reference(&gru, &p, &x, &h0, steps);
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(
                bits(&got),
                bits(&want),
                "input {i}, hidden {h}, batch {batch}"
            );
        }
    }
}
