//! A fingerprint of this build's numerical kernels on this CPU.
//!
//! Results are the same bits whatever the thread count, but not across instruction sets
//! (AVX-512 and AVX2 paths sum in other orders) or across versions whose kernels change. A run
//! resumed by another build would silently mix the two. [`fingerprint`] runs a small fixed
//! workload through the kernels training uses (the GEMM paths of wide and narrow layers,
//! activations, the GRU cell forward and backward, Adam) and hashes the result bits, so a
//! checkpoint can record which kernels wrote it and a resume can say when they differ.

use crate::optim::{Adam, AdamConfig};
use crate::params::Fingerprint;
use crate::{Activation, Gru, Mlp};
use metarl_core::rng::{rng_from, splitmix64};
use std::sync::OnceLock;

/// The fingerprint of this build's kernels on this CPU (computed once per process, about a
/// millisecond).
pub fn fingerprint() -> u64 {
    static F: OnceLock<u64> = OnceLock::new();
    *F.get_or_init(compute)
}

/// Values in [-1, 1) from a counter, independent of any generator's implementation.
fn inputs(n: usize, salt: u64) -> Vec<f32> {
    (0..n as u64)
        .map(|i| {
            let r = splitmix64(salt.wrapping_mul(0x9e37_79b9).wrapping_add(i)) >> 40;
            r as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

fn compute() -> u64 {
    // The parameter fingerprint's hash over every result, in order.
    let mut h = Fingerprint::new();
    // A TD3-like critic (wide layers: the packed GEMM) with a narrow output (packing-free
    // kernel), forward, backward with the input gradient, and one Adam step.
    let batch = 48;
    for (widths, act) in [
        (&[43usize, 128, 128, 6][..], Activation::Relu),
        (&[17usize, 64, 64, 1][..], Activation::Tanh),
    ] {
        let mlp = Mlp::new(widths, act).expect("fixed widths");
        let mut params = mlp.zeros();
        mlp.init_fan_in_uniform(&mut params, &mut rng_from(7));
        let mut ws = mlp.workspace();
        let x = inputs(batch * widths[0], 1);
        let y = mlp.forward(&params, &x, &mut ws).to_vec();
        h.f32s(&y);
        let gy = inputs(y.len(), 2);
        let mut gp = mlp.zeros();
        let mut gx = vec![0.0; x.len()];
        mlp.backward(&params, &mut ws, &gy, &mut gp, Some(&mut gx));
        h.f32s(&gp);
        h.f32s(&gx);
        let mut adam = Adam::new(params.len(), AdamConfig::default());
        adam.step(&mut params, &gp);
        h.f32s(&params);
    }
    // An MQL-like context GRU over a short history.
    let (input, hidden, steps, seqs) = (24, 20, 5, 40);
    let gru = Gru::new(input, hidden).expect("fixed sizes");
    let mut params = gru.zeros();
    gru.init_uniform(&mut params, &mut rng_from(8));
    let mut ws = gru.workspace();
    let x = inputs(steps * seqs * input, 3);
    let out = gru
        .forward(&params, &x, &vec![0.0; seqs * hidden], steps, &mut ws)
        .to_vec();
    h.f32s(&out);
    let gfinal = inputs(seqs * hidden, 4);
    let mut gp = gru.zeros();
    let mut gx = vec![0.0; x.len()];
    gru.backward(
        &params,
        &mut ws,
        None,
        Some(&gfinal),
        &mut gp,
        Some(&mut gx),
        None,
    );
    h.f32s(&gp);
    h.f32s(&gx);
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fingerprint_is_the_same_in_every_thread() {
        let f = fingerprint();
        let other = std::thread::spawn(compute).join().unwrap();
        assert_eq!(f, other);
    }
}
