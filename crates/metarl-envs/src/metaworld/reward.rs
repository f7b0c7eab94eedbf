//! Meta-World's reward shaping helpers (`metaworld/utils/reward_utils.py`, after dm_control):
//! `tolerance` with its sigmoids, and the Hamacher t-norm that combines two terms in [0, 1].
//! The formulas are NumPy's, operation for operation, so rewards agree to the last bits.

/// The value [`tolerance`] takes at `margin` distance from its bounds (dm_control's default).
pub const VALUE_AT_MARGIN: f64 = 0.1;

/// How [`tolerance`] falls off outside its bounds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sigmoid {
    /// `exp(-(x s)^2 / 2)`.
    Gaussian,
    /// `1 / cosh(x s)`.
    Hyperbolic,
    /// `1 / ((x s)^2 + 1)`: the one nearly every Meta-World reward uses.
    LongTail,
    /// `1 / (|x| s + 1)`.
    Reciprocal,
    /// `(1 + cos(pi x s)) / 2` inside |x s| < 1, else 0.
    Cosine,
    /// `1 - x s` inside |x s| < 1, else 0.
    Linear,
    /// `1 - (x s)^2` inside |x s| < 1, else 0.
    Quadratic,
    /// `1 - tanh(x s)^2`.
    TanhSquared,
}

/// Maps a distance `x >= 0` (in margins) into (0, 1]: 1 at 0, `value_at_1` at 1.
fn sigmoid(x: f64, value_at_1: f64, kind: Sigmoid) -> f64 {
    use std::f64::consts::PI;
    match kind {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * value_at_1.ln()).sqrt();
            (-0.5 * (x * scale).powi(2)).exp()
        }
        Sigmoid::Hyperbolic => {
            let scale = (1.0 / value_at_1).acosh();
            1.0 / (x * scale).cosh()
        }
        Sigmoid::LongTail => {
            let scale = (1.0 / value_at_1 - 1.0).sqrt();
            1.0 / ((x * scale).powi(2) + 1.0)
        }
        Sigmoid::Reciprocal => {
            let scale = 1.0 / value_at_1 - 1.0;
            1.0 / (x.abs() * scale + 1.0)
        }
        Sigmoid::Cosine => {
            let s = x * ((2.0 * value_at_1 - 1.0).acos() / PI);
            if s.abs() < 1.0 {
                (1.0 + (PI * s).cos()) / 2.0
            } else {
                0.0
            }
        }
        Sigmoid::Linear => {
            let s = x * (1.0 - value_at_1);
            if s.abs() < 1.0 { 1.0 - s } else { 0.0 }
        }
        Sigmoid::Quadratic => {
            let s = x * (1.0 - value_at_1).sqrt();
            if s.abs() < 1.0 { 1.0 - s * s } else { 0.0 }
        }
        Sigmoid::TanhSquared => {
            let scale = (1.0 - value_at_1).sqrt().atanh();
            1.0 - (x * scale).tanh().powi(2)
        }
    }
}

/// 1 when `x` lies in `[lower, upper]`, falling off by `kind` outside so that it is
/// [`VALUE_AT_MARGIN`] at `margin` from the nearest bound; with `margin == 0`, 0 outside.
///
/// Meta-World computes some margins from the initial state; a negative one (which its
/// `tolerance` refuses) would be a bug in the caller, so it is a debug assertion here.
pub fn tolerance(x: f64, bounds: (f64, f64), margin: f64, kind: Sigmoid) -> f64 {
    tolerance_at(x, bounds, margin, kind, VALUE_AT_MARGIN)
}

/// [`tolerance`] with a given value at the margin.
pub fn tolerance_at(
    x: f64,
    (lower, upper): (f64, f64),
    margin: f64,
    kind: Sigmoid,
    value_at_margin: f64,
) -> f64 {
    debug_assert!(
        lower <= upper && margin >= 0.0,
        "tolerance({x}, ({lower}, {upper}), {margin})"
    );
    let in_bounds = lower <= x && x <= upper;
    if in_bounds {
        1.0
    } else if margin == 0.0 {
        0.0
    } else {
        let d = if x < lower { lower - x } else { x - upper } / margin;
        sigmoid(d, value_at_margin, kind)
    }
}

/// 0 inside the bounds, rising towards 1 outside (`1 - tolerance` with value 0 at the margin).
pub fn inverse_tolerance(x: f64, bounds: (f64, f64), margin: f64, kind: Sigmoid) -> f64 {
    1.0 - tolerance_at(x, bounds, margin, kind, 0.0)
}

/// The Hamacher product `a b / (a + b - a b)` of two values in [0, 1] (0 when both are 0).
pub fn hamacher_product(a: f64, b: f64) -> f64 {
    debug_assert!(
        (0.0..=1.0).contains(&a) && (0.0..=1.0).contains(&b),
        "hamacher({a}, {b})"
    );
    let denominator = a + b - a * b;
    if denominator > 0.0 {
        a * b / denominator
    } else {
        0.0
    }
}

/// `reward_utils.rect_prism_tolerance`: inside the box spanned by `zero` and `one`, the
/// product of the per-axis fractions from `zero` towards `one`; 1 outside.
pub fn rect_prism_tolerance(curr: [f64; 3], zero: [f64; 3], one: [f64; 3]) -> f64 {
    let in_range = |a: f64, b: f64, c: f64| {
        if c >= b {
            b <= a && a <= c
        } else {
            c <= a && a <= b
        }
    };
    if (0..3).all(|i| in_range(curr[i], zero[i], one[i])) {
        (0..3)
            .map(|i| (curr[i] - zero[i]) / (one[i] - zero[i]))
            .product()
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_is_one_inside_and_the_margin_value_at_the_margin() {
        assert_eq!(tolerance(0.02, (0.0, 0.05), 0.3, Sigmoid::LongTail), 1.0);
        let at = tolerance(0.35, (0.0, 0.05), 0.3, Sigmoid::LongTail);
        assert!((at - VALUE_AT_MARGIN).abs() < 1e-12, "{at}");
        assert_eq!(tolerance(0.35, (0.0, 0.05), 0.0, Sigmoid::LongTail), 0.0);
        assert_eq!(hamacher_product(0.0, 0.0), 0.0);
        assert!((hamacher_product(0.5, 0.5) - 1.0 / 3.0).abs() < 1e-15);
    }
}
