//! Seeded, allocation-free noise: SplitMix64 for uniform bits (also the simulator's fault noise), Box–Muller
//! for the sensors' normals.

/// SplitMix64: 64 uniform bits per call; the same seed gives the same sequence on every machine.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SplitMix64(u64);

impl SplitMix64 {
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// Deterministic normal-variate source.
#[derive(Clone, Debug)]
pub(crate) struct GaussianNoise {
    bits: SplitMix64,
    spare: Option<f64>,
}

impl GaussianNoise {
    pub(crate) fn new(seed: u64) -> Self {
        Self {
            bits: SplitMix64::new(seed),
            spare: None,
        }
    }

    /// Uniform in (0, 1]: never 0, so ln() below stays finite.
    fn next_open01(&mut self) -> f64 {
        ((self.bits.next_u64() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// One standard normal variate.
    pub(crate) fn standard_normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let radius = (-2.0 * self.next_open01().ln()).sqrt();
        let angle = 2.0 * std::f64::consts::PI * self.next_open01();
        self.spare = Some(radius * angle.sin());
        radius * angle.cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_and_one_sigma_mass_are_those_of_a_standard_normal() {
        let mut g = GaussianNoise::new(7);
        let n = 200_000;
        let (mut sum, mut sum_sq, mut within) = (0.0, 0.0, 0usize);
        for _ in 0..n {
            let z = g.standard_normal();
            assert!(z.is_finite());
            sum += z;
            sum_sq += z * z;
            within += usize::from(z.abs() < 1.0);
        }
        let mean = sum / n as f64;
        let var = sum_sq / n as f64 - mean * mean;
        // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) = 0.0032, mass 0.001.
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.015, "variance {var}");
        assert!((within as f64 / n as f64 - 0.6827).abs() < 0.005);
    }

    #[test]
    fn same_seed_same_sequence_other_seed_other_sequence() {
        let (mut a, mut b, mut c) = (
            GaussianNoise::new(1),
            GaussianNoise::new(1),
            GaussianNoise::new(2),
        );
        let mut differs = false;
        for _ in 0..100 {
            let (x, y, z) = (
                a.standard_normal(),
                b.standard_normal(),
                c.standard_normal(),
            );
            assert_eq!(x.to_bits(), y.to_bits());
            differs |= x != z;
        }
        assert!(differs);
    }
}
