//! The sampling plan: which bend sequences the dataset holds, each drawn from its own seeded
//! random stream so that any sequence can be regenerated alone (shards, tests) and the result
//! does not depend on the order or the thread that runs it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::DatagenError;

/// How bend sequences are drawn (DESIGN.md, datagen). Angles in degrees (an edge of the
/// program); the plant works in radians.
///
/// Every sequence starts from a flat, virgin webbing and has between `min_bends` and
/// `max_bends` bends. Each bending input is drawn from a mixture:
///
/// * with probability `reverse_fraction` a reverse bend, `u ~ U[u_min_deg, 0]`;
/// * with probability `transition_fraction` a bend across the elastic-plastic transition,
///   `u ~ U[2c, 4c]` with `c = S L/(E t)` the Gardiner constant of the plant;
/// * with probability `corrective_fraction` a small corrective bend, `u ~ U[0, corrective_max_deg]`;
/// * otherwise a bend over the whole range, `u ~ U[0, u_max_deg]`.
///
/// A draw whose loaded angle `x[k] + u[k]` would leave `[-max_loaded_deg, max_loaded_deg]` is
/// replaced by `u ~ U[0, max_loaded_deg - x[k]]` (or the mirror image for reverse bends).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SamplingPlan {
    /// Fewest bends in a sequence.
    pub min_bends: usize,
    /// Most bends in a sequence.
    pub max_bends: usize,
    /// Lower end of the input range \[deg\] (reverse bends).
    pub u_min_deg: f64,
    /// Upper end of the input range \[deg\].
    pub u_max_deg: f64,
    /// Largest loaded angle `|x[k] + u[k]|` \[deg\].
    pub max_loaded_deg: f64,
    /// Probability of a reverse bend.
    pub reverse_fraction: f64,
    /// Probability of a bend with `|u|` in `[2c, 4c]`.
    pub transition_fraction: f64,
    /// Probability of a small corrective bend.
    pub corrective_fraction: f64,
    /// Largest corrective bend \[deg\].
    pub corrective_max_deg: f64,
}

impl Default for SamplingPlan {
    fn default() -> Self {
        Self {
            min_bends: 1,
            max_bends: 6,
            u_min_deg: -10.0,
            u_max_deg: 30.0,
            max_loaded_deg: 35.0,
            reverse_fraction: 0.1,
            transition_fraction: 0.2,
            corrective_fraction: 0.2,
            corrective_max_deg: 4.0,
        }
    }
}

fn bad(field: &str, reason: String) -> DatagenError {
    DatagenError::Config {
        field: format!("plan.{field}"),
        reason,
    }
}

impl SamplingPlan {
    /// Checks every field, naming the first invalid one.
    pub fn validate(&self) -> Result<(), DatagenError> {
        for (name, v) in [
            ("u_min_deg", self.u_min_deg),
            ("u_max_deg", self.u_max_deg),
            ("max_loaded_deg", self.max_loaded_deg),
            ("reverse_fraction", self.reverse_fraction),
            ("transition_fraction", self.transition_fraction),
            ("corrective_fraction", self.corrective_fraction),
            ("corrective_max_deg", self.corrective_max_deg),
        ] {
            if !v.is_finite() {
                return Err(bad(name, format!("must be finite, got {v}")));
            }
        }
        if self.min_bends == 0 {
            return Err(bad("min_bends", "must be at least 1".into()));
        }
        if self.max_bends < self.min_bends {
            return Err(bad(
                "max_bends",
                format!(
                    "must be at least min_bends = {}, got {}",
                    self.min_bends, self.max_bends
                ),
            ));
        }
        if self.u_min_deg > 0.0 {
            return Err(bad(
                "u_min_deg",
                format!("must be <= 0, got {}", self.u_min_deg),
            ));
        }
        if self.u_max_deg <= 0.0 {
            return Err(bad(
                "u_max_deg",
                format!("must be positive, got {}", self.u_max_deg),
            ));
        }
        if self.max_loaded_deg <= 0.0 || self.max_loaded_deg >= 180.0 {
            return Err(bad(
                "max_loaded_deg",
                format!("must be in (0, 180), got {}", self.max_loaded_deg),
            ));
        }
        if self.corrective_max_deg <= 0.0 {
            return Err(bad(
                "corrective_max_deg",
                format!("must be positive, got {}", self.corrective_max_deg),
            ));
        }
        for (name, p) in [
            ("reverse_fraction", self.reverse_fraction),
            ("transition_fraction", self.transition_fraction),
            ("corrective_fraction", self.corrective_fraction),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(bad(name, format!("must be in [0, 1], got {p}")));
            }
        }
        let total = self.reverse_fraction + self.transition_fraction + self.corrective_fraction;
        if total > 1.0 + 1e-12 {
            return Err(bad(
                "corrective_fraction",
                format!(
                    "reverse + transition + corrective fractions must not exceed 1, got {total}"
                ),
            ));
        }
        if self.reverse_fraction > 0.0 && self.u_min_deg == 0.0 {
            return Err(bad(
                "u_min_deg",
                "must be negative when reverse_fraction > 0".into(),
            ));
        }
        Ok(())
    }

    /// The random stream of sequence `seq`: ChaCha8 seeded with `seed`, on stream `seq`, so every
    /// sequence is independent of every other and of the thread count.
    pub fn rng(seed: u64, seq: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(seq as u64);
        rng
    }

    /// The number of bends of sequence `seq` (the first draw of its stream).
    pub fn bends_of(&self, rng: &mut ChaCha8Rng) -> usize {
        rng.random_range(self.min_bends..=self.max_bends)
    }

    /// The planned length of every sequence for a dataset of `samples` triplets: sequences are
    /// drawn until their bends add up to `samples`, and the last one is cut to fit.
    pub fn sequence_lengths(&self, samples: usize, seed: u64) -> Vec<usize> {
        let mut lengths = Vec::new();
        let mut total = 0;
        while total < samples {
            let n = self
                .bends_of(&mut Self::rng(seed, lengths.len()))
                .min(samples - total);
            lengths.push(n);
            total += n;
        }
        lengths
    }

    /// Draws the next bending input \[rad\] for a webbing now at `x` \[rad\], with Gardiner
    /// constant `c` \[rad\].
    pub fn draw_input(&self, rng: &mut ChaCha8Rng, x: f64, c: f64) -> f64 {
        let r: f64 = rng.random();
        let u_min = self.u_min_deg.to_radians();
        let u_max = self.u_max_deg.to_radians();
        let lim = self.max_loaded_deg.to_radians();
        let uniform = |rng: &mut ChaCha8Rng, a: f64, b: f64| a + (b - a) * rng.random::<f64>();
        let p1 = self.reverse_fraction;
        let p2 = p1 + self.transition_fraction;
        let p3 = p2 + self.corrective_fraction;
        let u = if r < p1 {
            uniform(rng, u_min, 0.0)
        } else if r < p2 {
            uniform(rng, 2.0 * c, (4.0 * c).min(u_max))
        } else if r < p3 {
            uniform(rng, 0.0, self.corrective_max_deg.to_radians().min(u_max))
        } else {
            uniform(rng, 0.0, u_max)
        };
        if x + u > lim {
            uniform(rng, 0.0, (lim - x).max(0.0))
        } else if x + u < -lim {
            uniform(rng, (-lim - x).min(0.0), 0.0)
        } else {
            u
        }
    }
}
