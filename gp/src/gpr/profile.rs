//! Maximum likelihood with the signal variance profiled out (the *concentrated* likelihood of
//! kriging, e.g. Roustant, Ginsbourger & Deville, *DiceKriging*, J. Stat. Softw. 51, 2012,
//! sec. 2.2), for `k = s2 rbf(l) + n2 delta` with `s2` and `n2` free, `rbf` isotropic or ARD
//! (one length scale per input; below, `l` and `R^2` are then each dimension's).
//!
//! With the jitter `j`, `K = s2 E + (n2 + j) I = s2 (E + lam I)`, `lam = (n2 + j) / s2`. At
//! fixed `(l, lam)`, with `q = y^T (E + lam I)^-1 y` and `L L^T = E + lam I`,
//!
//! ```text
//! -log p(a) = q / (2 s2) + n/2 a + sum_i ln L_ii + n/2 ln(2 pi),   a = ln s2,
//! ```
//!
//! is strictly convex in `a` with its minimum at `s2 = q / n`. The box of `(ln s2, ln l, ln n2)`
//! is, in `(ln l, ln lam)`, again a box: `ln lam` in `[ln(n2_lo + j) - a_hi, ln(n2_hi + j) - a_lo]`
//! and, for each `lam`, `a` in `[max(a_lo, ln(n2_lo + j) - ln lam), min(a_hi, ln(n2_hi + j) - ln lam)]`,
//! never empty. Clamping `ln(q / n)` into that interval therefore gives the exact minimum over
//! `a`, and minimising the profiled `-log p` over the `(ln l, ln lam)` box finds the same optimum
//! as the three-dimensional search, with one variable less and without the variance's flat,
//! badly scaled direction (on the springback data, the 3-D search spent half its iterations
//! crawling along it).
//!
//! The gradient, by the envelope theorem where `a` is interior (`d(-log p)/da = 0` there), and
//! with the chain term `d(-log p)/da * da/dln lam` where `a` sits on a bound set by the noise
//! (`da/dln lam = -1`) or by the variance (`0`):
//!
//! ```text
//! d/dln l   = -(1/2 alpha^T (E o R^2) alpha / s2 - 1/2 tr(P (E o R^2))) / l^2
//! d/dln lam = -lam (1/2 alpha^T alpha / s2 - 1/2 tr P) - [noise bound] (n/2 - q / (2 s2))
//! ```
//!
//! with `alpha = (E + lam I)^-1 y` and `P = (E + lam I)^-1`.

use super::Evaluator;
use crate::covariance::ScaledRbf;
use crate::kernel::{Hyper, Kernel};

/// The profiled problem of one `s2 rbf(l) + n2 delta` kernel.
#[derive(Debug, Clone)]
pub(super) struct Profile {
    /// `ln s2` bounds.
    a: (f64, f64),
    /// `ln(n2 + j)` at the noise bounds.
    c: (f64, f64),
    /// `ln n2` bounds, to keep the recovered noise inside them against rounding.
    noise: (f64, f64),
    /// The length scale, or one per input for ARD.
    lengths: Vec<Hyper>,
    ard: bool,
    jitter: f64,
}

/// What holds the variance of a search point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Held {
    /// Nothing: `s2 = q / n`.
    Free,
    /// One of its own bounds.
    VarianceBound,
    /// A bound of the noise `n2 = lam s2 - j`.
    NoiseBound,
}

/// A point of the profiled search: the variance it implies and what holds it.
#[derive(Debug, Clone, Copy)]
struct Variance {
    a: f64,
    held: Held,
}

impl Variance {
    /// `da/dln lam`: -1 on a bound set by the noise, else 0.
    fn da_dlam(&self) -> f64 {
        if self.held == Held::NoiseBound {
            -1.0
        } else {
            0.0
        }
    }
}

impl Profile {
    /// The profiled problem, if the kernel is `s2 rbf(l) + n2 delta` (isotropic or ARD) with
    /// `s2` and `n2` free.
    pub(super) fn new(kernel: &Kernel, jitter: f64) -> Option<Self> {
        let ScaledRbf {
            variance,
            lengths,
            noise,
            ard,
            ..
        } = ScaledRbf::of(kernel).filter(ScaledRbf::is_standard_order)?;
        let noise = noise?;
        if variance.fixed || noise.fixed {
            return None;
        }
        let ln = |(lo, hi): (f64, f64)| (lo.ln(), hi.ln());
        Some(Self {
            a: ln(variance.bounds),
            c: (
                (noise.bounds.0 + jitter).ln(),
                (noise.bounds.1 + jitter).ln(),
            ),
            noise: ln(noise.bounds),
            lengths,
            ard,
            jitter,
        })
    }

    /// The free length scales (in order).
    fn free_lengths(&self) -> impl Iterator<Item = &Hyper> {
        self.lengths.iter().filter(|h| !h.fixed)
    }

    /// Number of search variables: the free `ln l`, then `ln lam`.
    #[cfg(test)]
    fn dim(&self) -> usize {
        self.free_lengths().count() + 1
    }

    /// Bounds of the search variables.
    pub(super) fn bounds(&self) -> Vec<(f64, f64)> {
        let mut b: Vec<(f64, f64)> = self
            .free_lengths()
            .map(|h| (h.bounds.0.ln(), h.bounds.1.ln()))
            .collect();
        b.push((self.c.0 - self.a.1, self.c.1 - self.a.0));
        b
    }

    /// The search point of the kernel's log-hyperparameters `theta = (ln s2, free ln l..,
    /// ln n2)`, each first clamped into its bounds.
    pub(super) fn to_search(&self, theta: &[f64]) -> Vec<f64> {
        let a = theta[0].clamp(self.a.0, self.a.1);
        let n2 = theta[theta.len() - 1]
            .clamp(self.noise.0, self.noise.1)
            .exp();
        let mut z: Vec<f64> = self
            .free_lengths()
            .zip(&theta[1..])
            .map(|(h, t)| t.clamp(h.bounds.0.ln(), h.bounds.1.ln()))
            .collect();
        z.push((n2 + self.jitter).ln() - a);
        z
    }

    /// The kernel's log-hyperparameters at search point `z` with `ln s2 = a`.
    fn to_theta(&self, z: &[f64], a: f64) -> Vec<f64> {
        let ln_lam = z[z.len() - 1];
        let n2 = (ln_lam + a).exp() - self.jitter;
        let ln_n2 = if n2 > 0.0 { n2.ln() } else { self.noise.0 };
        let mut theta = vec![a];
        theta.extend_from_slice(&z[..z.len() - 1]);
        theta.push(ln_n2.clamp(self.noise.0, self.noise.1));
        theta
    }

    /// The length scales at search point `z` (the fixed ones at their values).
    fn length_values(&self, z: &[f64]) -> Vec<f64> {
        let mut free = z.iter();
        self.lengths
            .iter()
            .map(|h| {
                if h.fixed {
                    h.value
                } else {
                    free.next().map_or(h.value, |v| v.exp())
                }
            })
            .collect()
    }

    /// `ln s2` at `ln lam` for `q / n`: the minimiser clamped into the feasible interval.
    fn variance(&self, ln_lam: f64, ln_opt: f64) -> Variance {
        let (noise_lo, noise_hi) = (self.c.0 - ln_lam, self.c.1 - ln_lam);
        let (lo, lo_noise) = if noise_lo > self.a.0 {
            (noise_lo, true)
        } else {
            (self.a.0, false)
        };
        let (hi, hi_noise) = if noise_hi < self.a.1 {
            (noise_hi, true)
        } else {
            (self.a.1, false)
        };
        let held = |noise: bool| {
            if noise {
                Held::NoiseBound
            } else {
                Held::VarianceBound
            }
        };
        // At the box's corners rounding can cross the two ends; the lower one then holds.
        if ln_opt <= lo || hi <= lo {
            Variance {
                a: lo,
                held: held(lo_noise),
            }
        } else if ln_opt >= hi {
            Variance {
                a: hi,
                held: held(hi_noise),
            }
        } else {
            Variance {
                a: ln_opt,
                held: Held::Free,
            }
        }
    }

    /// The kernel `E + lam I` with unit variance (the evaluator's jitter is 0: it is in `lam`).
    fn unit_kernel(&self, z: &[f64]) -> Kernel {
        let lam = z[z.len() - 1].exp();
        // Values as bounds; the length scales keep their fixed flags, so that the kernel's
        // free hyperparameters are the search variables.
        let h = |v: f64, fixed: bool| Hyper {
            value: v,
            bounds: (v, v),
            fixed,
        };
        let unit = h(1.0, true);
        let lengths: Vec<Hyper> = self
            .lengths
            .iter()
            .zip(self.length_values(z))
            .map(|(l, v)| h(v, l.fixed))
            .collect();
        if !self.ard {
            return Kernel::constant_rbf_white(unit, lengths[0], h(lam, false));
        }
        Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Constant { variance: unit }),
                Box::new(Kernel::Ard {
                    length_scales: lengths,
                }),
            )),
            Box::new(Kernel::White {
                noise: h(lam, false),
            }),
        )
    }

    /// The profiled `-log p` at `z` and, with `grad`, its gradient; also the kernel's
    /// log-hyperparameters there. `ev` must have been made with zero jitter. `None` if
    /// `E + lam I` is not positive definite.
    pub(super) fn neg_lml(
        &self,
        ev: &mut Evaluator<'_>,
        z: &[f64],
        grad: Option<&mut [f64]>,
    ) -> Option<(f64, Vec<f64>)> {
        debug_assert_eq!(ev.jitter, 0.0);
        let unit = self.unit_kernel(z);
        let neg_unit = ev.factorise(&unit, grad.is_some())?;
        let n = ev.y.len() as f64;
        let alpha = ev.fac.alpha.col_as_slice(0);
        let q: f64 = ev.y.iter().zip(alpha).map(|(y, a)| y * a).sum();
        if !q.is_finite() {
            return None;
        }
        // q = y^T P y >= 0; it is 0 (to rounding) only for y = 0, whose best variance is the
        // smallest feasible one.
        let ln_opt = if q > 0.0 {
            (q / n).ln()
        } else {
            f64::NEG_INFINITY
        };
        let ln_lam = z[z.len() - 1];
        let v = self.variance(ln_lam, ln_opt);
        let s2 = v.a.exp();
        // -log p(s2 K1) = -log p(K1) + q/2 (1/s2 - 1) + n/2 ln s2.
        let f = neg_unit + 0.5 * q * (1.0 / s2 - 1.0) + 0.5 * n * v.a;
        if let Some(grad) = grad {
            let lam = ln_lam.exp();
            let rbf = ScaledRbf::of(&unit)?;
            let traces = rbf.traces(
                &ev.pairs,
                lam,
                &ev.k,
                ev.fac.alpha.col_as_slice(0),
                &ev.inv.kinv,
            )?;
            let (dn, tn) = traces.noise;
            let mut it = grad.iter_mut();
            let free = rbf.lengths.iter().filter(|h| !h.fixed);
            for ((dl, tl), h) in traces.lengths.into_iter().zip(free) {
                *it.next()? = (tl - dl / s2) / (h.value * h.value);
            }
            let dfa = 0.5 * n - 0.5 * q / s2;
            *it.next()? = lam * (tn - dn / s2) + dfa * v.da_dlam();
        }
        Some((f, self.to_theta(z, v.a)))
    }

    /// What holds the variance at `z` (tests: which branch a point exercises).
    #[cfg(test)]
    fn held(&self, ev: &mut Evaluator<'_>, z: &[f64]) -> Held {
        let (_, theta) = self.neg_lml(ev, z, None).expect("positive definite");
        let n = ev.y.len() as f64;
        let q: f64 =
            ev.y.iter()
                .zip(ev.fac.alpha.col_as_slice(0))
                .map(|(y, a)| y * a)
                .sum();
        let v = self.variance(z[z.len() - 1], (q / n).ln());
        assert_eq!(v.a, theta[0]);
        v.held
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data() -> (Vec<f64>, Vec<f64>) {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..30 {
            let t = i as f64 / 29.0;
            x.extend([t, (3.0 * t).sin()]);
            y.push((4.0 * t).sin() + 0.1 * (17.0 * t).cos());
        }
        let m = y.iter().sum::<f64>() / y.len() as f64;
        y.iter_mut().for_each(|v| *v -= m);
        (x, y)
    }

    /// Bounds narrow enough that every branch of the variance is reached with a well-conditioned
    /// `E + lam I` (`lam >= 5e-3`), so values agree to near rounding.
    fn kernel(length_fixed: bool) -> Kernel {
        let mut length = Hyper::new(0.5, 1e-2, 1e2);
        length.fixed = length_fixed;
        Kernel::constant_rbf_white(
            Hyper::new(0.3, 0.05, 2.0),
            length,
            Hyper::new(0.05, 1e-2, 1.0),
        )
    }

    /// The same bounds with one length scale per input, the second fixed if `second_fixed`.
    fn ard_kernel(second_fixed: bool) -> Kernel {
        let mut second = Hyper::new(0.7, 1e-2, 1e2);
        second.fixed = second_fixed;
        Kernel::Sum(
            Box::new(Kernel::Product(
                Box::new(Kernel::Constant {
                    variance: Hyper::new(0.3, 0.05, 2.0),
                }),
                Box::new(Kernel::Ard {
                    length_scales: vec![Hyper::new(0.5, 1e-2, 1e2), second],
                }),
            )),
            Box::new(Kernel::White {
                noise: Hyper::new(0.05, 1e-2, 1.0),
            }),
        )
    }

    /// Isotropic with a free and a fixed length scale, ARD with both free and one fixed.
    fn kernels() -> Vec<Kernel> {
        vec![
            kernel(false),
            kernel(true),
            ard_kernel(false),
            ard_kernel(true),
        ]
    }

    const JITTER: f64 = 1e-10;

    /// A grid over the search box, checked to reach the variance's every branch: free, on its
    /// own bounds and on the noise's.
    fn points(p: &Profile, ev: &mut Evaluator<'_>) -> Vec<Vec<f64>> {
        let b = p.bounds();
        let lam = b[b.len() - 1];
        let mut out = Vec::new();
        let mut seen = Vec::new();
        let ln_l = [-1.5, -0.3, 0.8];
        for i in 0..9 {
            let ln_lam = lam.0 + 0.05 + (lam.1 - lam.0 - 0.1) * i as f64 / 8.0;
            for k in 0..3 {
                // The free length scales, different from each other under ARD.
                let mut z: Vec<f64> = (0..b.len() - 1).map(|d| ln_l[(k + d) % 3]).collect();
                z.push(ln_lam);
                let held = p.held(ev, &z);
                if !seen.contains(&held) {
                    seen.push(held);
                }
                out.push(z);
            }
        }
        for h in [Held::Free, Held::VarianceBound, Held::NoiseBound] {
            assert!(seen.contains(&h), "no grid point with the variance {h:?}");
        }
        out
    }

    #[test]
    fn the_profiled_value_is_the_likelihood_at_the_implied_hyperparameters() {
        let (x, y) = data();
        for k in kernels() {
            let p = Profile::new(&k, JITTER).expect("profilable");
            let mut ev = Evaluator::new(&x, &y, 2, 0.0);
            let mut ev3 = Evaluator::new(&x, &y, 2, JITTER);
            for z in points(&p, &mut ev) {
                let (f, theta) = p.neg_lml(&mut ev, &z, None).expect("positive definite");
                let mut k3 = k.clone();
                k3.set_theta(&theta).expect("theta length");
                let f3 = ev3.neg_lml(&k3, None).expect("positive definite");
                assert!(
                    (f - f3).abs() <= 1e-9 * f3.abs().max(1.0),
                    "{z:?}: {f} vs {f3}"
                );
            }
        }
    }

    #[test]
    fn the_profiled_value_is_the_minimum_over_the_variance() {
        // At each point, no feasible ln s2 on a fine grid gives a lower 3-D -log p.
        let (x, y) = data();
        for k in [kernel(false), ard_kernel(false)] {
            let p = Profile::new(&k, JITTER).expect("profilable");
            let mut ev = Evaluator::new(&x, &y, 2, 0.0);
            let mut ev3 = Evaluator::new(&x, &y, 2, JITTER);
            for z in points(&p, &mut ev) {
                let (f, theta) = p.neg_lml(&mut ev, &z, None).expect("positive definite");
                let ln_lam = z[z.len() - 1];
                for i in 0..=400 {
                    let a = p.a.0 + (p.a.1 - p.a.0) * i as f64 / 400.0;
                    let n2 = (ln_lam + a).exp() - JITTER;
                    if !(n2 > 0.0 && n2.ln() >= p.noise.0 && n2.ln() <= p.noise.1) {
                        continue;
                    }
                    let mut k3 = k.clone();
                    let mut t = vec![a];
                    t.extend_from_slice(&z[..z.len() - 1]);
                    t.push(n2.ln());
                    k3.set_theta(&t).expect("theta length");
                    let f3 = ev3.neg_lml(&k3, None).expect("positive definite");
                    assert!(
                        f <= f3 + 1e-9 * f3.abs(),
                        "{z:?}: profiled {f} at {theta:?}, {f3} at a = {a}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_profiled_gradient_matches_finite_differences() {
        let (x, y) = data();
        for k in kernels() {
            let p = Profile::new(&k, JITTER).expect("profilable");
            let mut ev = Evaluator::new(&x, &y, 2, 0.0);
            for z in points(&p, &mut ev) {
                let mut g = vec![0.0; p.dim()];
                p.neg_lml(&mut ev, &z, Some(&mut g))
                    .expect("positive definite");
                for i in 0..z.len() {
                    let h = 1e-5;
                    let mut zp = z.clone();
                    zp[i] += h;
                    let mut zm = z.clone();
                    zm[i] -= h;
                    let fp = p.neg_lml(&mut ev, &zp, None).expect("positive definite").0;
                    let fm = p.neg_lml(&mut ev, &zm, None).expect("positive definite").0;
                    let fd = (fp - fm) / (2.0 * h);
                    assert!(
                        (g[i] - fd).abs() <= 1e-5 * (1.0 + fd.abs()),
                        "z {z:?} component {i}: analytic {} vs central difference {fd}",
                        g[i]
                    );
                }
            }
        }
    }

    #[test]
    fn search_points_and_hyperparameters_map_back_and_forth() {
        for (k, theta) in [
            (kernel(false), vec![0.2, -0.4, -3.0]),
            (ard_kernel(false), vec![0.2, -0.4, 0.6, -3.0]),
        ] {
            let p = Profile::new(&k, JITTER).expect("profilable");
            let z = p.to_search(&theta);
            assert_eq!(z.len(), theta.len() - 1);
            let ln_lam = z[z.len() - 1];
            let back = p.to_theta(&z, theta[0]);
            for (a, b) in theta.iter().zip(&back) {
                assert!((a - b).abs() < 1e-12, "{theta:?} -> {z:?} -> {back:?}");
            }
            assert!((ln_lam - ((-3.0f64).exp() + JITTER).ln() + 0.2).abs() < 1e-15);
        }
    }

    #[test]
    fn only_free_variance_and_noise_are_profiled() {
        let mut k = kernel(false);
        assert!(Profile::new(&k, JITTER).is_some());
        if let Kernel::Sum(_, white) = &mut k {
            if let Kernel::White { noise } = white.as_mut() {
                noise.fixed = true;
            }
        }
        assert!(Profile::new(&k, JITTER).is_none());
        let plain = Kernel::Product(
            Box::new(Kernel::Constant {
                variance: Hyper::new(1.0, 1e-3, 1e3),
            }),
            Box::new(Kernel::Rbf {
                length_scale: Hyper::new(0.5, 1e-2, 1e2),
            }),
        );
        assert!(Profile::new(&plain, JITTER).is_none());
    }

    #[test]
    fn the_profiled_search_reaches_the_three_dimensional_optimum() {
        // Wide bounds as in the springback fit; from the kernel's own start and five others,
        // the best profiled optimum is at least as good as the best 3-D one and at the same
        // place.
        let (x, y) = data();
        let k = Kernel::constant_rbf_white(
            Hyper::new(1.0, 1e-5, 1e5),
            Hyper::new(1.0, 1e-3, 1e3),
            Hyper::new(1e-2, 1e-10, 1e1),
        );
        let opts = crate::GpOptions::default();
        let p = Profile::new(&k, opts.jitter).expect("profilable");
        let starts = [
            k.theta(),
            vec![2.0, -2.0, -8.0],
            vec![-3.0, 1.5, -1.0],
            vec![6.0, -4.0, -15.0],
            vec![0.0, 3.0, 0.5],
            vec![-8.0, 0.0, -20.0],
        ];
        let best = |r: Vec<(f64, Vec<f64>)>| {
            r.into_iter()
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .expect("starts")
        };
        let r2 = crate::covariance::sq_dists(&x, 2);
        let data = super::super::Data {
            x: &x,
            y: &y,
            dim: 2,
            r2: &r2,
            d2: &[],
        };
        let full = best(
            starts
                .iter()
                .map(|s| super::super::search(&k, None, &data, s, &opts))
                .map(|r| (r.f, r.theta))
                .collect(),
        );
        let prof = best(
            starts
                .iter()
                .map(|s| super::super::search(&k, Some(&p), &data, s, &opts))
                .map(|r| (r.f, r.theta))
                .collect(),
        );
        assert!(
            prof.0 <= full.0 + 1e-7 * full.0.abs().max(1.0),
            "profiled {prof:?} vs 3-D {full:?}"
        );
        for (a, b) in prof.1.iter().zip(&full.1) {
            assert!((a - b).abs() < 1e-2, "profiled {prof:?} vs 3-D {full:?}");
        }
    }
}
