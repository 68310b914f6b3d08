//! The evaluation's statistics: one cell's counts and summaries of its runs ([`Cell`], with
//! Wilson 95 % intervals on every count, [`wilson95`]; nearest-rank quantiles), and counts
//! pooled over cells ([`Pooled`]).

use serde::{Deserialize, Serialize};

use crate::eval::{RunRecord, INTERPOLATION_LIMIT_DEG};

/// One cell's counts and statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Controller id.
    pub controller: String,
    /// Batch name.
    pub batch: String,
    /// Target \[deg\].
    pub target_deg: f64,
    /// Start.
    pub start: String,
    /// Measurement noise sd \[deg\].
    pub noise_deg: f64,
    /// Whether the target lies beyond [`INTERPOLATION_LIMIT_DEG`].
    pub extrapolation: bool,
    /// True starting angle \[deg\].
    pub start_deg: f64,
    /// Runs (1 for a deterministic cell: no noise, or the oracle).
    pub runs: usize,
    /// Runs whose true angle ever passed `target + tolerance`.
    pub overbent: usize,
    /// Wilson 95 % interval of the overbent fraction.
    pub overbent_ci95: [f64; 2],
    /// Runs whose true final angle is within tolerance.
    pub success: usize,
    /// Wilson 95 % interval of the success fraction.
    pub success_ci95: [f64; 2],
    /// Mean bends per run.
    pub bends_mean: f64,
    /// Median bends.
    pub bends_median: f64,
    /// 90th percentile of bends (nearest rank).
    pub bends_p90: f64,
    /// Runs by bends applied: entry `k` counts runs with `k` bends.
    pub bends_hist: Vec<usize>,
    /// Mean `|x_final - target|` over runs the plant completed \[deg\].
    pub true_error_abs_mean_deg: f64,
    /// Runs that stopped on a measurement within tolerance while truly outside.
    pub false_converged: usize,
    /// Runs that ended short without effect.
    pub stalled: usize,
    /// Reverse bends (negative inputs) over all runs.
    pub reverse_bends: usize,
    /// Runs in which the plant failed.
    pub plant_failed: usize,
    /// The first plant failure's message.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plant_error: Option<String>,
    /// Mean accumulated permanent rotation per run \[deg\].
    pub plastic_rotation_mean_deg: f64,
    /// Mean plastic work per run \[mJ\] (the fatigue proxy; mesh-objective).
    pub plastic_work_mean_mj: f64,
    /// Mean solve time per decision \[us\].
    pub solve_us_mean: f64,
    /// Mean measurements per run the controller asked for beyond the one after each bend
    /// (`measure` decisions of the stopping test).
    pub measurements_mean: f64,
}

/// Wilson score interval of `k` successes in `n` trials at 95 %.
pub fn wilson95(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let n_f = n as f64;
    let p = k as f64 / n_f;
    let z2 = z * z;
    let denom = 1.0 + z2 / n_f;
    let centre = (p + z2 / (2.0 * n_f)) / denom;
    let half = z * (p * (1.0 - p) / n_f + z2 / (4.0 * n_f * n_f)).sqrt() / denom;
    // The bounds are exactly 0 at k = 0 and 1 at k = n; rounding must not move them inside.
    let lo = if k == 0 {
        0.0
    } else {
        (centre - half).max(0.0)
    };
    let hi = if k >= n {
        1.0
    } else {
        (centre + half).min(1.0)
    };
    [lo, hi]
}

/// Nearest-rank quantile of `v` (sorted in place).
fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = (q * v.len() as f64).ceil().max(1.0) as usize;
    v[rank.min(v.len()) - 1]
}

pub(crate) fn summarise(
    key: &CellKey,
    start_deg: f64,
    runs: &[RunRecord],
    max_bends: usize,
) -> Cell {
    let n = runs.len();
    let count = |f: &dyn Fn(&RunRecord) -> bool| runs.iter().filter(|r| f(r)).count();
    let overbent = count(&|r| r.overbent);
    let success = count(&|r| r.success);
    let mut bends: Vec<f64> = runs.iter().map(|r| r.bends() as f64).collect();
    let mut hist = vec![0usize; max_bends + 1];
    for r in runs {
        hist[r.bends().min(max_bends)] += 1;
    }
    let done: Vec<&RunRecord> = runs.iter().filter(|r| r.plant_failed.is_none()).collect();
    let err = if done.is_empty() {
        f64::NAN
    } else {
        done.iter()
            .map(|r| (r.states_deg.last().copied().unwrap_or(f64::NAN) - key.target_deg).abs())
            .sum::<f64>()
            / done.len() as f64
    };
    let decisions: usize = runs.iter().map(|r| r.decisions).sum();
    Cell {
        controller: key.controller.clone(),
        batch: key.batch.clone(),
        target_deg: key.target_deg,
        start: key.start.clone(),
        noise_deg: key.noise_deg,
        extrapolation: key.target_deg > INTERPOLATION_LIMIT_DEG,
        start_deg,
        runs: n,
        overbent,
        overbent_ci95: wilson95(overbent, n),
        success,
        success_ci95: wilson95(success, n),
        bends_mean: bends.iter().sum::<f64>() / n.max(1) as f64,
        bends_median: crate::timing::median(bends.clone()),
        bends_p90: quantile(&mut bends, 0.9),
        bends_hist: hist,
        true_error_abs_mean_deg: err,
        false_converged: count(&|r| r.measured_converged && !r.success),
        stalled: count(&|r| r.stalled),
        reverse_bends: runs
            .iter()
            .map(|r| r.inputs_deg.iter().filter(|u| **u < 0.0).count())
            .sum(),
        plant_failed: count(&|r| r.plant_failed.is_some()),
        plant_error: runs.iter().find_map(|r| r.plant_failed.clone()),
        plastic_rotation_mean_deg: if done.is_empty() {
            f64::NAN
        } else {
            done.iter().map(|r| r.plastic_rotation_deg).sum::<f64>() / done.len() as f64
        },
        plastic_work_mean_mj: if done.is_empty() {
            f64::NAN
        } else {
            done.iter().map(|r| r.plastic_work_mj).sum::<f64>() / done.len() as f64
        },
        solve_us_mean: runs.iter().map(|r| r.solve_s).sum::<f64>() * 1e6 / decisions.max(1) as f64,
        measurements_mean: runs.iter().map(|r| r.measurements as f64).sum::<f64>()
            / n.max(1) as f64,
    }
}

#[derive(Debug, Clone)]
pub(crate) struct CellKey {
    pub(crate) controller: String,
    pub(crate) batch: String,
    pub(crate) target_deg: f64,
    pub(crate) start: String,
    pub(crate) noise_deg: f64,
}

/// Pooled counts over a set of cells.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pooled {
    /// Runs.
    pub runs: usize,
    /// Overbent runs.
    pub overbent: usize,
    /// Successful runs.
    pub success: usize,
    /// Sum of bends.
    pub bends: usize,
}

impl Pooled {
    pub(crate) fn add(&mut self, c: &Cell) {
        self.runs += c.runs;
        self.overbent += c.overbent;
        self.success += c.success;
        self.bends += c
            .bends_hist
            .iter()
            .enumerate()
            .map(|(k, n)| k * n)
            .sum::<usize>();
    }

    /// Mean bends per run.
    pub fn bends_mean(&self) -> f64 {
        self.bends as f64 / self.runs.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_matches_the_textbook() {
        // Brown, Cai & DasGupta (2001), Table: 0 of 10 -> [0, 0.2775]; 5 of 10 ->
        // [0.2366, 0.7634].
        let a = wilson95(0, 10);
        assert!(a[0] == 0.0 && (a[1] - 0.2775).abs() < 5e-4, "{a:?}");
        let b = wilson95(5, 10);
        assert!(
            (b[0] - 0.2366).abs() < 5e-4 && (b[1] - 0.7634).abs() < 5e-4,
            "{b:?}"
        );
        let c = wilson95(100, 100);
        assert!((c[0] - 0.9630).abs() < 5e-4 && c[1] == 1.0, "{c:?}");
    }

    #[test]
    fn quantiles_use_nearest_rank() {
        let mut v = vec![5.0, 1.0, 2.0, 3.0, 4.0, 1.0, 1.0, 2.0, 2.0, 9.0];
        assert_eq!(quantile(&mut v, 0.9), 5.0);
        assert_eq!(crate::timing::median(v), 2.0);
        assert_eq!(quantile(&mut [7.0], 0.9), 7.0);
    }
}
