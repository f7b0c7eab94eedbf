//! Arithmetic on flat parameter (or gradient) vectors.
//!
//! Every network in this crate keeps its parameters in one `&[f32]`, so meta-learning updates
//! are plain vector arithmetic: Reptile's `theta += beta * (mean(phi) - theta)` is
//! [`mean_into`] then [`lerp`]; MQL's proximal term is [`sq_distance`] and its gradient an
//! [`axpy`]. All functions panic if the slice lengths differ, since that is a programming
//! error (two different network shapes), never a user-input problem.
//!
//! Reductions (`dot`, norms, distances) accumulate in f64 so that results for large vectors do
//! not depend on summation-order rounding more than necessary.

use crate::simd::dispatch;

#[inline]
fn same_len(a: usize, b: usize, what: &str) {
    assert_eq!(a, b, "{what}: parameter vectors differ in length");
}

/// Sets every element to zero (e.g. before accumulating gradients).
pub fn zero(x: &mut [f32]) {
    x.fill(0.0);
}

/// `dst = src`.
pub fn copy(dst: &mut [f32], src: &[f32]) {
    same_len(dst.len(), src.len(), "copy");
    dst.copy_from_slice(src);
}

/// `y += alpha * x`.
pub fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    same_len(x.len(), y.len(), "axpy");
    axpy_kernel(alpha, x, y);
}

dispatch! { fn axpy_kernel(alpha: f32, x: &[f32], y: &mut [f32]) = axpy_impl; }

#[inline(always)]
fn axpy_impl(alpha: f32, x: &[f32], y: &mut [f32]) {
    for (yi, &xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

dispatch! {
    /// `x *= alpha`.
    pub fn scale(alpha: f32, x: &mut [f32]) = scale_impl;
}

#[inline(always)]
fn scale_impl(alpha: f32, x: &mut [f32]) {
    for xi in x {
        *xi *= alpha;
    }
}

/// `dst = a - b`.
pub fn sub_into(dst: &mut [f32], a: &[f32], b: &[f32]) {
    same_len(dst.len(), a.len(), "sub_into");
    same_len(a.len(), b.len(), "sub_into");
    for ((d, &ai), &bi) in dst.iter_mut().zip(a).zip(b) {
        *d = ai - bi;
    }
}

/// `x += t * (target - x)`: moves `x` a fraction `t` of the way to `target` (Reptile's outer
/// step with `t = beta`).
pub fn lerp(x: &mut [f32], target: &[f32], t: f32) {
    same_len(x.len(), target.len(), "lerp");
    for (xi, &ti) in x.iter_mut().zip(target) {
        *xi += t * (ti - *xi);
    }
}

/// `dst = mean(vs)` element-wise. Panics if `vs` is empty.
pub fn mean_into(dst: &mut [f32], vs: &[&[f32]]) {
    assert!(!vs.is_empty(), "mean_into: no vectors to average");
    for v in vs {
        same_len(dst.len(), v.len(), "mean_into");
    }
    let inv = 1.0 / vs.len() as f32;
    dst.copy_from_slice(vs[0]);
    for v in &vs[1..] {
        for (d, &x) in dst.iter_mut().zip(*v) {
            *d += x;
        }
    }
    scale(inv, dst);
}

/// `sum_i a_i b_i`.
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    same_len(a.len(), b.len(), "dot");
    dot_kernel(a, b)
}

dispatch! { fn dot_kernel(a: &[f32], b: &[f32]) -> f32 = dot_impl; }

#[inline(always)]
fn dot_impl(a: &[f32], b: &[f32]) -> f32 {
    // Four f64 lanes keep the loop vectorisable while accumulating in double precision.
    let mut acc = [0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] as f64 * y[k] as f64;
        }
    }
    let mut s = acc.iter().sum::<f64>();
    for (x, y) in ra.iter().zip(rb) {
        s += *x as f64 * *y as f64;
    }
    s as f32
}

/// Euclidean norm `||x||`.
pub fn l2_norm(x: &[f32]) -> f32 {
    (dot(x, x) as f64).sqrt() as f32
}

/// Squared Euclidean distance `||a - b||^2` (MQL's proximal term).
pub fn sq_distance(a: &[f32], b: &[f32]) -> f32 {
    same_len(a.len(), b.len(), "sq_distance");
    let mut s = 0f64;
    for (&x, &y) in a.iter().zip(b) {
        let d = (x - y) as f64;
        s += d * d;
    }
    s as f32
}

/// Euclidean distance `||a - b||`.
pub fn l2_distance(a: &[f32], b: &[f32]) -> f32 {
    (sq_distance(a, b) as f64).sqrt() as f32
}

/// True if every element is finite (no NaN or infinity).
pub fn all_finite(x: &[f32]) -> bool {
    x.iter().all(|v| v.is_finite())
}

/// The proximal term `coef * ||theta - anchor||^2`, which keeps `theta` near `anchor` (TD3's
/// optional regulariser, MQL's adaptation): adds its gradient `2 coef (theta - anchor)` into
/// `grad` and returns its value.
///
/// The coefficient multiplies the squared distance itself, as MQL's code has it; the MQL paper
/// writes `(λ / 2) ||θ - θ_meta||²`, the same term with the coefficient doubled.
pub fn add_proximal(theta: &[f32], anchor: &[f32], coef: f64, grad: &mut [f32]) -> f64 {
    same_len(theta.len(), anchor.len(), "proximal term");
    same_len(theta.len(), grad.len(), "proximal term gradient");
    // 2 * coef is exact in f32 as in f64, so this is the same bits however it is grouped.
    let c = (2.0 * coef) as f32;
    for ((g, &t), &a) in grad.iter_mut().zip(theta).zip(anchor) {
        *g += c * (t - a);
    }
    coef * f64::from(sq_distance(theta, anchor))
}

/// The one definition of a fingerprint of numbers: 64-bit FNV-1a over the little-endian
/// bytes of every value fed to it, in order. Equal for bit-identical inputs (`0.0` and `-0.0`
/// differ, every NaN payload counts) and the same however the values are split between calls,
/// so it is what run summaries print to compare two runs at a glance: [`fingerprint`] for
/// parameter vectors, and for anything with more parts (a meta-learner's theta with its
/// normaliser's `f64` statistics, a build's kernel results) the parts fed one after another.
///
/// ```
/// use metarl_nn::params::{Fingerprint, fingerprint};
/// let mut h = Fingerprint::new();
/// h.f32s(&[1.0, 2.0]).f32s(&[3.0]);
/// assert_eq!(h.finish(), fingerprint(&[&[1.0, 2.0, 3.0]]));
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fingerprint(u64);

impl Fingerprint {
    /// FNV-1a's offset basis: the fingerprint of no bytes at all.
    const OFFSET_BASIS: u64 = 0xcbf2_9ce4_8422_2325;
    /// FNV's 64-bit prime.
    const PRIME: u64 = 0x0000_0100_0000_01b3;

    /// A fingerprint of nothing yet.
    pub fn new() -> Self {
        Fingerprint(Self::OFFSET_BASIS)
    }

    #[inline]
    fn bytes<const N: usize>(&mut self, bytes: [u8; N]) {
        for b in bytes {
            self.0 ^= u64::from(b);
            self.0 = self.0.wrapping_mul(Self::PRIME);
        }
    }

    /// Feeds the 4 bytes of each value's bit pattern.
    pub fn f32s(&mut self, xs: &[f32]) -> &mut Self {
        for x in xs {
            self.bytes(x.to_bits().to_le_bytes());
        }
        self
    }

    /// Feeds the 8 bytes of each value's bit pattern.
    pub fn f64s(&mut self, xs: &[f64]) -> &mut Self {
        for x in xs {
            self.bytes(x.to_bits().to_le_bytes());
        }
        self
    }

    /// Feeds the 8 bytes of `x`.
    pub fn u64(&mut self, x: u64) -> &mut Self {
        self.bytes(x.to_le_bytes());
        self
    }

    /// The hash of everything fed so far.
    pub fn finish(&self) -> u64 {
        self.0
    }
}

impl Default for Fingerprint {
    fn default() -> Self {
        Self::new()
    }
}

/// The parameter fingerprint of `vectors` (a [`Fingerprint`] fed each vector in order):
/// what every learner's `fingerprint` returns.
pub fn fingerprint(vectors: &[&[f32]]) -> u64 {
    let mut h = Fingerprint::new();
    for v in vectors {
        h.f32s(v);
    }
    h.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fingerprint_sees_bits_not_how_vectors_are_split() {
        let whole = fingerprint(&[&[1.0, 2.0, 3.0]]);
        assert_eq!(whole, fingerprint(&[&[1.0], &[2.0, 3.0]]));
        assert_eq!(whole, fingerprint(&[&[1.0, 2.0], &[], &[3.0]]));
        assert_ne!(fingerprint(&[&[0.0]]), fingerprint(&[&[-0.0]]));
        assert_ne!(whole, fingerprint(&[&[1.0, 3.0, 2.0]]));
        // FNV-1a's offset basis for no bytes at all.
        assert_eq!(fingerprint(&[]), 0xcbf2_9ce4_8422_2325);
    }

    #[test]
    fn the_fingerprint_is_fnv1a_over_little_endian_bytes() {
        // FNV-1a's published test vector: the single byte 'a'.
        let mut h = Fingerprint::new();
        h.bytes([b'a']);
        assert_eq!(h.finish(), 0xaf63_dc4c_8601_ec8c);
        // A value is its bytes, least significant first, whatever its type.
        let x = 1.5f64;
        let (mut a, mut b) = (Fingerprint::new(), Fingerprint::new());
        a.f64s(&[x]);
        b.u64(x.to_bits());
        assert_eq!(a, b);
        let mut c = Fingerprint::new();
        c.f32s(&[f32::from_bits(0x0403_0201)]);
        let mut d = Fingerprint::new();
        d.bytes([1u8, 2, 3, 4]);
        assert_eq!(c, d);
    }

    #[test]
    fn arithmetic_matches_hand_values() {
        let a = [1.0f32, 2.0, 3.0];
        let b = [4.0f32, -1.0, 0.5];
        let mut y = a;
        axpy(2.0, &b, &mut y);
        assert_eq!(y, [9.0, 0.0, 4.0]);
        scale(0.5, &mut y);
        assert_eq!(y, [4.5, 0.0, 2.0]);
        let mut d = [0f32; 3];
        sub_into(&mut d, &a, &b);
        assert_eq!(d, [-3.0, 3.0, 2.5]);
        copy(&mut d, &b);
        assert_eq!(d, b);
        zero(&mut d);
        assert_eq!(d, [0.0; 3]);
        assert_eq!(dot(&a, &b), 3.5);
        assert_eq!(sq_distance(&a, &b), 9.0 + 9.0 + 6.25);
        assert!((l2_distance(&a, &b) - 24.25f32.sqrt()).abs() < 1e-6);
        assert!((l2_norm(&[3.0, 4.0]) - 5.0).abs() < 1e-6);
        assert!(all_finite(&a) && !all_finite(&[1.0, f32::NAN]));
    }

    #[test]
    fn mean_and_lerp_give_reptile_step() {
        let theta = [0.0f32, 1.0, 2.0, 3.0, 4.0];
        let p1 = [2.0f32, 1.0, 0.0, 3.0, 8.0];
        let p2 = [4.0f32, 3.0, 2.0, 1.0, 0.0];
        let mut mean = [0f32; 5];
        mean_into(&mut mean, &[&p1, &p2]);
        assert_eq!(mean, [3.0, 2.0, 1.0, 2.0, 4.0]);
        let mut t = theta;
        lerp(&mut t, &mean, 0.5);
        assert_eq!(t, [1.5, 1.5, 1.5, 2.5, 4.0]);
        let mut t1 = theta;
        lerp(&mut t1, &mean, 1.0);
        assert_eq!(t1, mean);
    }

    #[test]
    fn dot_handles_lengths_not_multiple_of_four() {
        let a: Vec<f32> = (0..11).map(|i| i as f32).collect();
        assert_eq!(dot(&a, &a), (0..11).map(|i| (i * i) as f32).sum::<f32>());
    }

    #[test]
    #[should_panic(expected = "differ in length")]
    fn mismatched_lengths_panic() {
        axpy(1.0, &[1.0, 2.0], &mut [0.0]);
    }
}
