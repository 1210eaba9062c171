//! Random draws for sweep axes: a small deterministic generator and the two
//! distributions a spec can name.
//!
//! The generator is SplitMix64 (Steele, Lea & Flood, OOPSLA 2014), written out here
//! so that a sweep's numbers depend on this file alone: a crate update cannot change
//! the draws of a published study.

/// SplitMix64: 64-bit state, one add and a finaliser per output.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

/// The golden-ratio increment of SplitMix64.
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;

/// SplitMix64's finaliser (a bijection of u64 with good avalanche): also how a
/// stream's start is derived from (sweep seed, sample).
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// The stream of sample `sample` of a sweep seeded `seed`: state
    /// `mix64(seed) ^ mix64(sample + GAMMA)`, so neighbouring seeds and samples get
    /// unrelated streams.
    pub fn for_sample(seed: u64, sample: u64) -> SplitMix64 {
        SplitMix64(mix64(seed) ^ mix64(sample.wrapping_add(GAMMA)))
    }

    /// The next 64 bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        mix64(self.0)
    }

    /// Uniform in [0, 1): the top 53 bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A distribution named in a spec: `uniform(a, b)` or `normal(mu, sigma)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distribution {
    /// Uniform on [a, b): one generator output per value.
    Uniform(f64, f64),
    /// Gaussian, by Box–Muller from two generator outputs per value.
    Normal(f64, f64),
}

impl Distribution {
    /// Parse `uniform(a, b)` (a < b) or `normal(mu, sigma)` (sigma ≥ 0).
    pub fn parse(s: &str) -> Result<Distribution, String> {
        let expected = "expected `uniform(a, b)` with a < b or `normal(mu, sigma)` with sigma ≥ 0";
        let s = s.trim();
        let (name, rest) = s.split_once('(').ok_or_else(|| format!("`{s}`: {expected}"))?;
        let args = rest.strip_suffix(')').ok_or_else(|| format!("`{s}`: {expected}"))?;
        let nums: Vec<f64> = args
            .split(',')
            .map(|a| a.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| format!("`{s}`: the arguments must be finite numbers; {expected}"))?;
        match (name.trim(), nums.as_slice()) {
            ("uniform", [a, b]) if a < b => Ok(Distribution::Uniform(*a, *b)),
            ("normal", [m, sd]) if *sd >= 0.0 => Ok(Distribution::Normal(*m, *sd)),
            _ => Err(format!("`{s}`: {expected}")),
        }
    }

    /// One value from `rng`.
    pub fn sample(&self, rng: &mut SplitMix64) -> f64 {
        match *self {
            Distribution::Uniform(a, b) => {
                // a + (b − a)·u can round up to b for u just below 1; keep [a, b).
                let x = a + (b - a) * rng.next_f64();
                if x < b {
                    x
                } else {
                    a
                }
            }
            Distribution::Normal(mu, sigma) => {
                let u1 = 1.0 - rng.next_f64(); // (0, 1]: ln is finite
                let u2 = rng.next_f64();
                mu + sigma * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
            }
        }
    }
}

impl std::fmt::Display for Distribution {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Distribution::Uniform(a, b) => write!(f, "uniform({a}, {b})"),
            Distribution::Normal(m, s) => write!(f, "normal({m}, {s})"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_the_reference_sequence() {
        // The reference implementation seeded with 1234567 (state incremented before
        // the finaliser), first outputs.
        let mut r = SplitMix64(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
    }

    #[test]
    fn uniform_stays_in_range_and_fills_it() {
        let d = Distribution::parse("uniform(0.8, 1.2)").unwrap();
        let mut r = SplitMix64::for_sample(7, 0);
        let xs: Vec<f64> = (0..20000).map(|_| d.sample(&mut r)).collect();
        assert!(xs.iter().all(|x| (0.8..1.2).contains(x)));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 1.0).abs() < 0.005, "mean {mean}");
        // every tenth of the range is hit about as often
        let mut bins = [0usize; 10];
        for x in &xs {
            bins[((x - 0.8) / 0.04) as usize] += 1;
        }
        assert!(bins.iter().all(|&b| (1800..2200).contains(&b)), "{bins:?}");
    }

    #[test]
    fn normal_has_its_moments() {
        let d = Distribution::parse("normal(2, 0.5)").unwrap();
        let mut r = SplitMix64::for_sample(3, 9);
        let xs: Vec<f64> = (0..20000).map(|_| d.sample(&mut r)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!((mean - 2.0).abs() < 0.02 && (var.sqrt() - 0.5).abs() < 0.02, "{mean} {var}");
    }

    #[test]
    fn streams_are_seeded_and_distinct() {
        let a: Vec<u64> = (0..4).map(|_| SplitMix64::for_sample(1, 5).next_u64()).collect();
        assert!(a.windows(2).all(|w| w[0] == w[1]));
        assert_ne!(SplitMix64::for_sample(1, 5).next_u64(), SplitMix64::for_sample(1, 6).next_u64());
        assert_ne!(SplitMix64::for_sample(1, 5).next_u64(), SplitMix64::for_sample(2, 5).next_u64());
    }

    #[test]
    fn bad_distributions_are_refused() {
        for s in ["uniform(1)", "uniform(2, 1)", "uniform(a, b)", "normal(0, -1)", "beta(1, 2)", "uniform 1, 2", ""] {
            assert!(Distribution::parse(s).is_err(), "{s}");
        }
    }
}
