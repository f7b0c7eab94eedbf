//! NumPy's legacy global random stream (`np.random.seed(s)`, `np.random.uniform`), which
//! Meta-World's benchmarks draw their task parameters from: an MT19937 seeded with
//! `init_genrand(s)`, doubles from two 32-bit outputs (`genrand_res53`), and `uniform(low,
//! high)` as `low + (high - low) * u`. Reproducing it is what makes `ML1("push", seed=s)` here
//! give the same goals as `metaworld.ML1("push-v3", seed=s)`.

const N: usize = 624;
const M: usize = 397;

/// The legacy `numpy.random.RandomState` stream (MT19937).
#[derive(Clone)]
pub struct LegacyRandomState {
    mt: [u32; N],
    index: usize,
}

impl LegacyRandomState {
    /// `np.random.seed(seed)` for an integer seed (NumPy accepts 0 to 2^32 - 1).
    pub fn new(seed: u32) -> Self {
        let mut mt = [0u32; N];
        mt[0] = seed;
        for i in 1..N {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        Self { mt, index: N }
    }

    fn refill(&mut self) {
        const UPPER: u32 = 0x8000_0000;
        const LOWER: u32 = 0x7fff_ffff;
        for i in 0..N {
            let y = (self.mt[i] & UPPER) | (self.mt[(i + 1) % N] & LOWER);
            let mag = if y & 1 == 1 { 0x9908_b0df } else { 0 };
            self.mt[i] = self.mt[(i + M) % N] ^ (y >> 1) ^ mag;
        }
        self.index = 0;
    }

    /// The next 32-bit output.
    pub fn next_u32(&mut self) -> u32 {
        if self.index >= N {
            self.refill();
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `np.random.random_sample()`: a double in [0, 1) with 53 random bits.
    pub fn random_sample(&mut self) -> f64 {
        let a = (self.next_u32() >> 5) as f64;
        let b = (self.next_u32() >> 6) as f64;
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// `np.random.uniform(low, high)` element by element, in order.
    pub fn uniform(&mut self, low: &[f64], high: &[f64]) -> Vec<f64> {
        low.iter()
            .zip(high)
            .map(|(&lo, &hi)| {
                let range = hi - lo;
                lo + range * self.random_sample()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_numpy_legacy_seeding() {
        // `np.random.seed(0); np.random.random_sample(3)` and `seed(1)`'s first draw.
        let mut r = LegacyRandomState::new(0);
        assert_eq!(r.random_sample(), 0.548_813_503_927_324_8);
        assert_eq!(r.random_sample(), 0.715_189_366_372_419_5);
        assert_eq!(r.random_sample(), 0.602_763_376_071_643_9);
        assert_eq!(
            LegacyRandomState::new(1).random_sample(),
            0.417_022_004_702_574
        );
    }
}
