//! Small neural networks with hand-written kernels, heads, optimisers and safetensors
//! checkpoints.
//!
//! At reinforcement-learning sizes (two hidden layers of 64 to 300 units, batches of 8 to 256)
//! a framework's per-operation overhead dominates, so this crate does the little that RL needs
//! by hand, fast:
//!
//! - A network is a *shape* ([`Mlp`], [`Gru`], [`Linear`]) plus one flat `&[f32]` of
//!   parameters; meta-learning updates are vector arithmetic on those slices ([`params`]).
//! - Forward and backward passes over a batch run on `matrixmultiply`'s sgemm with buffers kept
//!   in a workspace ([`MlpWorkspace`], [`GruWorkspace`]), so steady-state calls allocate
//!   nothing. The tanh layers use a branch-free approximation ([`activation::tanh`]).
//! - Exact Hessian-vector products by forward-over-reverse (Pearlmutter's R-operator:
//!   [`Mlp::r_forward`], [`Mlp::r_backward`]) for policies' weighted log-likelihoods
//!   ([`policy::MlpPolicy`]), which second-order MAML differentiates through.
//! - Heads turn network outputs into action distributions ([`heads`]); optimisers update flat
//!   vectors ([`optim`]); checkpoints hold named tensors and metadata ([`Checkpoint`]).
//!
//! **Gradient convention:** every backward function *adds* into the gradient buffers it is
//! given (parameters, inputs, initial states), like PyTorch's `.grad`; zero them first
//! ([`params::zero`]) when a fresh gradient is wanted.
//!
//! ```
//! use metarl_nn::{Activation, Adam, AdamConfig, Mlp, init, params};
//! let net = Mlp::new(&[3, 16, 1], Activation::Tanh).unwrap();
//! let mut p = net.zeros();
//! net.init_orthogonal(&mut p, init::GAIN_HIDDEN, init::GAIN_VALUE_OUTPUT, &mut metarl_core::rng_from(0));
//! let mut ws = net.workspace();
//! let mut grad = net.zeros();
//! let mut adam = Adam::new(p.len(), AdamConfig { lr: 1e-2, ..AdamConfig::default() });
//! let x = [0.5, -1.0, 2.0, 1.0, 0.0, -0.5]; // a batch of two inputs
//! let target = [1.0, -1.0];
//! for _ in 0..200 {
//!     let y = net.forward(&p, &x, &mut ws);
//!     let dy: Vec<f32> = y.iter().zip(&target).map(|(y, t)| y - t).collect();
//!     params::zero(&mut grad);
//!     net.backward(&p, &mut ws, &dy, &mut grad, None);
//!     adam.step(&mut p, &grad);
//! }
//! let y = net.forward(&p, &x, &mut ws);
//! assert!((y[0] - 1.0).abs() < 0.05 && (y[1] + 1.0).abs() < 0.05);
//! ```

#![warn(missing_docs)]

pub mod activation;
pub mod bench;
pub mod checkpoint;
mod gemm;
pub mod gradcheck;
pub mod gru;
pub mod heads;
pub mod init;
pub mod kernels;
pub mod linear;
pub mod mlp;
pub mod optim;
pub mod params;
pub mod policy;
mod simd;

pub use activation::Activation;
pub use checkpoint::Checkpoint;
pub use gru::{Gru, GruWorkspace};
pub use heads::{Categorical, DiagGaussian, TanhGaussian};
pub use linear::Linear;
pub use mlp::{Mlp, MlpRWorkspace, MlpWorkspace};
pub use optim::{Adam, AdamConfig, LrSchedule, Sgd, clip_grad_norm, global_norm};
pub use policy::{ActionHead, MlpPolicy, PolicyWorkspace};
