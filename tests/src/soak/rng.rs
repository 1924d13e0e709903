//! A small seeded generator for the soak's schedule (xorshift64*): the same seed gives the same
//! sequence of events.

/// Seeded pseudo-random numbers.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator for `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng((seed ^ 0x9E37_79B9_7F4A_7C15) | 1)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        (x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n - 1)
    }

    /// An exponentially distributed interval with mean `mean_s` seconds (a Poisson process of
    /// events), at least a tenth of the mean.
    pub fn interval_s(&mut self, mean_s: f64) -> f64 {
        (-(1.0 - self.uniform()).ln() * mean_s).max(0.1 * mean_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_sane_ranges() {
        let (mut a, mut b) = (Rng::new(7), Rng::new(7));
        let mut sum = 0.0;
        for _ in 0..10_000 {
            let (x, y) = (a.uniform(), b.uniform());
            assert_eq!(x, y);
            assert!((0.0..1.0).contains(&x));
            sum += x;
        }
        assert!((sum / 10_000.0 - 0.5).abs() < 0.02);
        assert!((0..1000).all(|_| a.below(3) < 3));
        let mean: f64 = (0..10_000).map(|_| a.interval_s(2.0)).sum::<f64>() / 10_000.0;
        assert!((mean - 2.0).abs() < 0.2, "{mean}");
    }
}
