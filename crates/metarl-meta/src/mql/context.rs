//! MQL's context: a GRU over the last `history_length` (previous action, previous reward,
//! previous observation) tuples, whose final hidden state is the context vector concatenated
//! to the actor's and the critic's inputs.
//!
//! [`ContextEncoder`] is the GRU with batch-major histories (`batch x history x tuple`, oldest
//! tuple first) as a learner stores them; it transposes them into the GRU's time-major layout
//! and back for the gradients. [`History`] keeps the tuples of one running episode: it starts
//! as zeros (as MQL's deques do) and shifts left as tuples arrive, so the newest tuple is
//! always last.
//!
//! The gradient path is the one MQL's code trains: a network that takes `[obs, context]`
//! backpropagates `dL/dinput`; the context part of it ([`ContextEncoder::split_input_grad`])
//! goes into [`ContextEncoder::backward`], so the critic's TD loss trains the critic's encoder
//! and the actor's loss the actor's (each network owns its encoder there).

use metarl_core::{Error, Result, Rng};
use metarl_nn::{Gru, GruWorkspace};
use serde::{Deserialize, Serialize};

/// Shape of one context encoder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct ContextShape {
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Tuples in a history (MQL: 30 by default; cheetah 20, ant 25).
    pub history: usize,
    /// Context width, the GRU's hidden size (MQL: 30; cheetah 15-20).
    pub context: usize,
}

impl ContextShape {
    /// Floats per tuple: action, reward, observation.
    pub fn tuple_dim(&self) -> usize {
        self.act_dim + 1 + self.obs_dim
    }

    /// Floats per history.
    pub fn history_dim(&self) -> usize {
        self.history * self.tuple_dim()
    }
}

/// The GRU context encoder (parameters live in the caller's slice).
#[derive(Clone, Debug, PartialEq)]
pub struct ContextEncoder {
    shape: ContextShape,
    gru: Gru,
}

/// Buffers of a [`ContextEncoder`] between forward and backward.
#[derive(Clone, Debug, Default)]
pub struct ContextWorkspace {
    gru: GruWorkspace,
    batch: usize,
    out: Vec<f32>,
}

impl ContextEncoder {
    /// An encoder of the given shape (every size positive).
    pub fn new(shape: ContextShape) -> Result<Self> {
        if shape.obs_dim == 0 || shape.act_dim == 0 || shape.history == 0 || shape.context == 0 {
            return Err(Error::invalid(
                "context encoder",
                format!("{shape:?}"),
                "positive obs_dim, act_dim, history and context",
            ));
        }
        Ok(ContextEncoder {
            gru: Gru::new(shape.tuple_dim(), shape.context)?,
            shape,
        })
    }

    /// The shape.
    pub fn shape(&self) -> ContextShape {
        self.shape
    }

    /// Parameters of the GRU.
    pub fn num_params(&self) -> usize {
        self.gru.num_params()
    }

    /// Fresh parameters with PyTorch's GRU initialisation (uniform in `±1/sqrt(context)`).
    pub fn init(&self, rng: &mut Rng) -> Vec<f32> {
        let mut p = self.gru.zeros();
        self.gru.init_uniform(&mut p, rng);
        p
    }

    /// The context of every history in `histories` (`batch x history x tuple`, oldest first):
    /// the GRU's final state from a zero initial state (`batch x context`).
    pub fn forward<'w>(
        &self,
        params: &[f32],
        histories: &[f32],
        ws: &'w mut ContextWorkspace,
    ) -> &'w [f32] {
        let (h, d, c) = (
            self.shape.history,
            self.shape.tuple_dim(),
            self.shape.context,
        );
        assert!(
            histories.len().is_multiple_of(h * d),
            "histories must be batch x {h} x {d}"
        );
        let batch = histories.len() / (h * d);
        ws.batch = batch;
        // Transposed straight into the GRU's own input buffer.
        let time_major = self.gru.stage_inputs(&mut ws.gru, h, batch);
        for b in 0..batch {
            for t in 0..h {
                let src = &histories[(b * h + t) * d..(b * h + t + 1) * d];
                time_major[(t * batch + b) * d..(t * batch + b + 1) * d].copy_from_slice(src);
            }
        }
        let all = self.gru.forward_staged(params, &mut ws.gru);
        ws.out.clear();
        ws.out.extend_from_slice(&all[(h - 1) * batch * c..]);
        &ws.out
    }

    /// Adds `dL/dparams` for the last forward pass given `dL/dcontext` (`batch x context`).
    pub fn backward(
        &self,
        params: &[f32],
        ws: &mut ContextWorkspace,
        grad_context: &[f32],
        grad_params: &mut [f32],
    ) {
        assert_eq!(
            grad_context.len(),
            ws.batch * self.shape.context,
            "grad_context must be batch x context"
        );
        self.gru.backward(
            params,
            &mut ws.gru,
            None,
            Some(grad_context),
            grad_params,
            None,
            None,
        );
    }

    /// Rows `[x, context]` for a network whose input is `x` (`batch x x_dim`) followed by the
    /// context (`batch x context`).
    pub fn concat(x: &[f32], x_dim: usize, context: &[f32], c: usize, out: &mut Vec<f32>) {
        let batch = x.len() / x_dim.max(1);
        out.clear();
        out.reserve(batch * (x_dim + c));
        for b in 0..batch {
            out.extend_from_slice(&x[b * x_dim..(b + 1) * x_dim]);
            out.extend_from_slice(&context[b * c..(b + 1) * c]);
        }
    }

    /// The context part of `dL/dinput` of a network fed by [`ContextEncoder::concat`]
    /// (`batch x (x_dim + c)` -> `batch x c`).
    pub fn split_input_grad(grad_input: &[f32], x_dim: usize, c: usize, out: &mut Vec<f32>) {
        let w = x_dim + c;
        out.clear();
        for row in grad_input.chunks_exact(w) {
            out.extend_from_slice(&row[x_dim..]);
        }
    }
}

/// The running history of one episode: `history` tuples, oldest first, zeros before the
/// episode's first step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct History {
    shape: ContextShape,
    data: Vec<f32>,
}

impl History {
    /// An all-zero history.
    pub fn new(shape: ContextShape) -> Self {
        History {
            data: vec![0.0; shape.history_dim()],
            shape,
        }
    }

    /// Back to zeros (a new episode).
    pub fn clear(&mut self) {
        self.data.fill(0.0);
    }

    /// Appends the tuple of a step just taken: the action, its reward and the observation
    /// it was taken in; the oldest tuple drops out.
    pub fn push(&mut self, action: &[f32], reward: f32, obs: &[f32]) {
        let s = self.shape;
        assert_eq!(action.len(), s.act_dim, "history action width");
        assert_eq!(obs.len(), s.obs_dim, "history observation width");
        let d = s.tuple_dim();
        self.data.copy_within(d.., 0);
        let n = self.data.len();
        let last = &mut self.data[n - d..];
        last[..s.act_dim].copy_from_slice(action);
        last[s.act_dim] = reward;
        last[s.act_dim + 1..].copy_from_slice(obs);
    }

    /// The tuples, oldest first (`history x tuple`).
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Replaces the tuples (a restored episode); `data` must be `history x tuple` long.
    pub fn set(&mut self, data: &[f32]) -> Result<()> {
        if data.len() != self.data.len() {
            return Err(Error::invalid(
                "history",
                format!("{} values", data.len()),
                format!("{} (history x tuple)", self.data.len()),
            ));
        }
        self.data.copy_from_slice(data);
        Ok(())
    }
}
