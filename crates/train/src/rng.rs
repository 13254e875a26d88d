//! Counter-based randomness: every random choice of a run is a pure function of
//! `(seed, epoch, index)`, so a resumed run draws exactly what the uninterrupted run would
//! have drawn, and the "RNG state" of a checkpoint is its seed, epoch and step.

/// SplitMix64 (Steele, Lea & Flood 2014; the seeder of `java.util.SplittableRandom` and of
/// xoshiro): a 64-bit mixer with full period, good enough for shuffling and augmentation.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// A stream keyed by `parts` (e.g. `[seed, epoch, index]`).
    pub fn keyed(parts: &[u64]) -> Self {
        let mut state = 0x6a09_e667_f3bc_c909u64; // fractional bits of sqrt(2)
        for p in parts {
            state = Self(state ^ p).next_u64();
        }
        Self(state)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `[lo, hi)`.
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }

    /// Uniform in `0..n` (n > 0), by Lemire's multiply-shift (bias < n / 2^64).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
}

/// The sample order of `epoch`: a Fisher–Yates permutation of `0..n` keyed by `(seed, epoch)`.
pub fn epoch_order(n: usize, seed: u64, epoch: usize) -> Vec<usize> {
    let mut rng = SplitMix64::keyed(&[seed, 0x5348_5546, epoch as u64]); // "SHUF"
    let mut order: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        order.swap(i, rng.below(i + 1));
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orders_are_permutations_that_depend_on_seed_and_epoch() {
        let a = epoch_order(100, 1, 0);
        let mut sorted = a.clone();
        sorted.sort();
        assert_eq!(sorted, (0..100).collect::<Vec<_>>());
        assert_eq!(a, epoch_order(100, 1, 0));
        assert_ne!(a, epoch_order(100, 1, 1));
        assert_ne!(a, epoch_order(100, 2, 0));
    }

    #[test]
    fn uniform_draws_cover_the_interval_evenly() {
        let mut rng = SplitMix64::keyed(&[7]);
        let draws: Vec<f64> = (0..20_000).map(|_| rng.uniform(0.8, 1.2)).collect();
        assert!(draws.iter().all(|v| (0.8..1.2).contains(v)));
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        assert!((mean - 1.0).abs() < 0.005, "mean {mean}");
        let low = draws.iter().filter(|v| **v < 0.9).count() as f64 / draws.len() as f64;
        assert!((low - 0.25).abs() < 0.02, "share below 0.9: {low}");
    }
}
