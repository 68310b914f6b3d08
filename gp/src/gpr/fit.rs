//! Fitting: the maximum-likelihood search over the kernel's log-hyperparameters (seeded
//! restarts, each a local search from L-BFGS-B's first step), conditioning on the data, and
//! online growth by one observation.

use faer::Mat;
use rand::{Rng, SeedableRng};

use super::*;
use crate::covariance::Pairs;

impl GaussianProcess {
    /// Fits a GP to inputs `x` (row-major, `n x dim`) and targets `y`.
    pub fn fit(
        kernel: Kernel,
        x: &[f64],
        dim: usize,
        y: &[f64],
        opts: &GpOptions,
    ) -> Result<Self, GpError> {
        let n = y.len();
        check_data(x, dim, y)?;
        kernel.validate().map_err(GpError::Kernel)?;
        if let Some(d) = kernel.input_dim() {
            if d != dim {
                return Err(GpError::Kernel(format!(
                    "ARD kernel has {d} length scales for {dim} inputs"
                )));
            }
        }
        if !(opts.jitter.is_finite() && opts.jitter >= 0.0) {
            return Err(GpError::Options(format!(
                "jitter must be >= 0, got {}",
                opts.jitter
            )));
        }
        let norm = normalisation(x, dim, y, opts.normalize_x, opts.normalize_y);
        let (xn, yn) = (norm.inputs(x), norm.targets(y));
        let Normalisation {
            x_mean,
            x_std,
            y_mean,
            y_std,
        } = norm;

        // The pairwise distances the scaled-RBF kernel reads, made once for every restart.
        let rbf = ScaledRbf::of(&kernel);
        let r2 = match &rbf {
            Some(r) if !r.ard => sq_dists(&xn, dim),
            _ => Vec::new(),
        };
        let d2 = match &rbf {
            Some(r) if r.ard => sq_diffs(&xn, dim),
            _ => Vec::new(),
        };
        let data = Data {
            x: &xn,
            y: &yn,
            dim,
            r2: &r2,
            d2: &d2,
        };
        let mut kernel = kernel;
        let mut report = None;
        if opts.optimize && kernel.n_free() > 0 {
            let (k, r) = optimize(kernel, &data, opts);
            kernel = k;
            report = Some(r);
        }
        // Final factorisation with the jitter ladder.
        let mut jitter = opts.jitter;
        let mut ev = data.evaluator(jitter);
        ev.fill(&kernel);
        let scale = (0..n).map(|i| ev.k[(i, i)]).sum::<f64>() / n as f64;
        let mut attempt = 0;
        let lml = loop {
            if let Some(lml) = ev.fac.factor(&ev.k, &yn) {
                break lml;
            }
            attempt += 1;
            if attempt > 8 {
                return Err(GpError::NotPositiveDefinite { jitter });
            }
            jitter = (jitter * 10.0).max(1e-10 * scale.max(f64::MIN_POSITIVE));
            ev.jitter = jitter;
            ev.fill(&kernel);
        };
        let Factor { l: chol, alpha, .. } = ev.fac;
        let mut gp = Self::assemble(
            Conditioned {
                kernel,
                options: opts.clone(),
                dim,
                x_raw: x.to_vec(),
                y_raw: y.to_vec(),
                x_mean,
                x_std,
                y_mean,
                y_std,
                x: xn,
                alpha: alpha.col_as_slice(0).to_vec(),
                chol,
                jitter_used: jitter,
            },
            lml,
        );
        gp.fit_report = report;
        Ok(gp)
    }

    /// Conditions on one more observation `(x, y)` (raw units) with the hyperparameters, the
    /// normalisation and the jitter kept: the Cholesky factor grows by one row,
    /// `l = L^-1 k(X, x)`, `d = sqrt(k(x, x) + jitter - l^T l)`, the whitened targets
    /// `z = L^-1 y` grow by `(y - l^T z) / d`, and `alpha = L^-T z` is solved again through the
    /// grown factor: two triangular solves, O(n^2) in all, in place. No hyperparameter is refitted
    /// (see [`GaussianProcess::refit`]).
    pub fn add_observation(&mut self, x: &[f64], y: f64) -> Result<(), GpError> {
        self.check_point(x)?;
        if !y.is_finite() {
            return Err(GpError::NonFinite {
                what: "target",
                row: self.len(),
            });
        }
        let n = self.len();
        let dim = self.dim;
        let isa = simd::isa();
        let mut xn = vec![0.0; dim];
        self.normalise(x, &mut xn);
        // l = L^-1 k*, through the packed rows.
        let mut l = self.kernel_vector(&xn);
        simd::forward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut l);
        let d2 = self.cov.k_same(&xn) + self.jitter_used - simd::dot(isa, &l, &l);
        if !(d2 > 0.0 && d2.is_finite()) {
            return Err(GpError::NotPositiveDefinite {
                jitter: self.jitter_used,
            });
        }
        let d = d2.sqrt();
        // Grow the factor by its row n.
        self.chol_rows.extend_from_slice(&l);
        self.chol_rows.push(d);
        self.chol_inv_diag.push(1.0 / d);
        // Data and the column layout of the fast path.
        self.x_raw.extend_from_slice(x);
        self.y_raw.push(y);
        self.x.extend_from_slice(&xn);
        let n_pad = (n + 1).div_ceil(simd::PAD) * simd::PAD;
        if n_pad == self.alpha_pad.len() {
            for (dd, v) in xn.iter().enumerate() {
                self.xt_pad[dd * n_pad + n] = *v;
            }
        } else {
            self.xt_pad = vec![0.0; dim * n_pad];
            for i in 0..=n {
                for dd in 0..dim {
                    self.xt_pad[dd * n_pad + i] = self.x[i * dim + dd];
                }
            }
        }
        // alpha = L^-T z, with z = L^-1 y_n grown by its last entry: the forward solve's row
        // n, (y_n - l . z) / d (a solve from scratch sums the same products in blocks, so the
        // two agree to rounding).
        let yn = self.normalised_targets(&self.y_raw);
        let z_new = (yn[n] - simd::dot(isa, &l, &self.whitened)) * self.chol_inv_diag[n];
        self.whitened.push(z_new);
        let mut alpha = self.whitened.clone();
        simd::backward_packed(isa, &self.chol_rows, &self.chol_inv_diag, &mut alpha);
        self.lml = Self::lml_of(&yn, &alpha, &self.chol_rows);
        self.alpha_pad.clone_from(&alpha);
        self.alpha_pad.resize(n_pad, 0.0);
        self.alpha = alpha;
        Ok(())
    }

    /// The same data fitted again by maximum likelihood, starting from this model's
    /// hyperparameters with no random restart (the fit's other options kept): the periodic
    /// refit of a model that grew by [`GaussianProcess::add_observation`]. The normalisation
    /// is recomputed from the data, as a fit does; the likelihood at the result is at least
    /// the one at the start (a local search from it).
    pub fn refit_hyperparameters(&self) -> Result<Self, GpError> {
        let opts = GpOptions {
            optimize: true,
            restarts: 0,
            ..self.options.clone()
        };
        Self::fit(
            self.kernel.clone(),
            &self.x_raw,
            self.dim,
            &self.y_raw,
            &opts,
        )
    }

    /// The same model conditioned from scratch, O(n^3), on its data with its hyperparameters,
    /// normalisation and jitter: the reference [`GaussianProcess::add_observation`] is tested
    /// against, and a way to drop observations (`keep` selects the rows kept).
    pub fn refit(&self, keep: impl Fn(usize) -> bool) -> Result<Self, GpError> {
        let dim = self.dim;
        let rows: Vec<usize> = (0..self.len()).filter(|&i| keep(i)).collect();
        if rows.is_empty() {
            return Err(GpError::EmptyData);
        }
        let x_raw: Vec<f64> = rows
            .iter()
            .flat_map(|&i| self.x_raw[i * dim..(i + 1) * dim].iter().copied())
            .collect();
        let y_raw: Vec<f64> = rows.iter().map(|&i| self.y_raw[i]).collect();
        Self::condition(
            self.kernel.clone(),
            self.options.clone(),
            dim,
            x_raw,
            y_raw,
            self.normalisation(),
            self.jitter_used,
        )
    }

    /// The model on raw data `(x_raw, y_raw)` with the given kernel, normalisation and jitter,
    /// conditioned from scratch (O(n^3)): the Gram matrix by the kernel's covariance, as a fit
    /// builds it, so the same data, normalisation and jitter give the fit's model bit for bit.
    pub(super) fn condition(
        kernel: Kernel,
        options: GpOptions,
        dim: usize,
        x_raw: Vec<f64>,
        y_raw: Vec<f64>,
        norm: Normalisation,
        jitter: f64,
    ) -> Result<Self, GpError> {
        let n = y_raw.len();
        if n == 0 {
            return Err(GpError::EmptyData);
        }
        let (x, yn) = (norm.inputs(&x_raw), norm.targets(&y_raw));
        let mut k = Mat::zeros(n, n);
        Compiled::of(&kernel).gram(&mut Pairs::new(&x, dim, &[], &[]), jitter, &mut k);
        let mut fac = Factor::new(n);
        let lml = fac
            .factor(&k, &yn)
            .ok_or(GpError::NotPositiveDefinite { jitter })?;
        let Factor { l: chol, alpha, .. } = fac;
        Ok(Self::assemble(
            Conditioned {
                kernel,
                options,
                dim,
                x_raw,
                y_raw,
                x_mean: norm.x_mean,
                x_std: norm.x_std,
                y_mean: norm.y_mean,
                y_std: norm.y_std,
                x,
                alpha: alpha.col_as_slice(0).to_vec(),
                chol,
                jitter_used: jitter,
            },
            lml,
        ))
    }

    /// Log marginal likelihood (and its gradient) of the training data at log-hyperparameters
    /// `theta` of this GP's kernel, on the data as normalised at fit time.
    pub fn lml_at(&self, theta: &[f64]) -> Result<(f64, Vec<f64>), GpError> {
        let mut k = self.kernel.clone();
        k.set_theta(theta)?;
        let yn = self.normalised_targets(&self.y_raw);
        let mut ev = Evaluator::new(&self.x, &yn, self.dim, self.options.jitter);
        let mut g = vec![0.0; k.n_free()];
        match ev.neg_lml(&k, Some(&mut g)) {
            Some(v) => Ok((-v, g.iter().map(|x| -x).collect())),
            None => Err(GpError::NotPositiveDefinite {
                jitter: self.options.jitter,
            }),
        }
    }
}

pub(crate) fn column_stats(x: &[f64], dim: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len() / dim;
    let mut mean = vec![0.0; dim];
    let mut std = vec![0.0; dim];
    for r in x.chunks(dim) {
        for d in 0..dim {
            mean[d] += r[d] / n as f64;
        }
    }
    for r in x.chunks(dim) {
        for d in 0..dim {
            std[d] += (r[d] - mean[d]).powi(2) / n as f64;
        }
    }
    for s in &mut std {
        *s = if *s > 0.0 { s.sqrt() } else { 1.0 };
    }
    (mean, std)
}

/// The end of one local search: its objective, log-hyperparameters, and how it stopped.
pub(super) struct Searched {
    pub(super) f: f64,
    pub(super) theta: Vec<f64>,
    pub(super) termination: Option<Termination>,
    pub(super) iterations: usize,
}

/// One local search of `-log p` from the kernel's log-hyperparameters `start`: L-BFGS-B's
/// first iteration ([`cauchy_step`]), then the projected BFGS of [`minimize_box`] over the
/// profiled likelihood if `profile` is given (the `profile` module), else over all free
/// log-hyperparameters. Returns the minimum and the kernel's log-hyperparameters there.
///
/// The first iteration is taken in the kernel's own coordinates, as scikit-learn's optimiser
/// takes it, because where it lands decides the basin: from the default start
/// `(1, 1, 1e-2)` the profiled search alone can stay in a weak local optimum that this first
/// step leaves, as L-BFGS-B does (the README has the measurement against scikit-learn).
pub(super) fn search(
    kernel: &Kernel,
    profile: Option<&profile::Profile>,
    data: &Data<'_>,
    start: &[f64],
    opts: &GpOptions,
) -> Searched {
    let bounds = kernel.log_bounds();
    let mut ev = data.evaluator(opts.jitter);
    let mut work = kernel.clone();
    let mut f = |theta: &[f64], g: Option<&mut [f64]>| {
        // The optimiser's vectors have the kernel's length by construction.
        if work.set_theta(theta).is_err() {
            return BAD_NEG_LML;
        }
        // Not positive definite: a finite bad value (the gradient buffer is left as it is; the
        // line search asks for gradients only at accepted points).
        ev.neg_lml(&work, g).unwrap_or(BAD_NEG_LML)
    };
    let (first, f_first) = match cauchy_step(&mut f, start, &bounds) {
        Some(step) => step,
        None => (start.to_vec(), f64::INFINITY),
    };
    let Some(p) = profile else {
        let r = minimize_box(f, &first, &bounds, opts.max_iter, opts.gtol, opts.ftol);
        return Searched {
            f: r.f,
            theta: r.x,
            termination: Some(r.termination),
            iterations: r.iterations,
        };
    };
    // The profiled likelihood has the jitter inside lam: the same buffers, without it.
    ev.jitter = 0.0;
    ev.cache = None;
    let fp =
        |z: &[f64], g: Option<&mut [f64]>| p.neg_lml(&mut ev, z, g).map_or(BAD_NEG_LML, |(f, _)| f);
    let r = minimize_box(
        fp,
        &p.to_search(&first),
        &p.bounds(),
        opts.max_iter,
        opts.gtol,
        opts.ftol,
    );
    if r.f >= BAD_NEG_LML && f_first < BAD_NEG_LML {
        // No positive-definite point in the profiled search (it starts from the first step's
        // point, where the profiled value is at most `f_first`): keep the first step.
        return Searched {
            f: f_first,
            theta: first,
            termination: None,
            iterations: r.iterations,
        };
    }
    // The hyperparameters at the minimum (from the cached factorisation if the optimiser's
    // last call was there).
    let theta = p
        .neg_lml(&mut ev, &r.x, None)
        .map_or_else(|| first.clone(), |(_, t)| t);
    Searched {
        f: r.f,
        theta,
        termination: Some(r.termination),
        iterations: r.iterations,
    }
}

/// The starts of a hyperparameter search: the kernel's own log-hyperparameters, then
/// `restarts` points drawn log-uniformly in its bounds from `ChaCha8(seed)` (a prefix-stable
/// stream: more restarts add starts and change none).
pub(crate) fn starts(kernel: &Kernel, restarts: usize, seed: u64) -> Vec<Vec<f64>> {
    let bounds = kernel.log_bounds();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = vec![kernel.theta()];
    for _ in 0..restarts {
        out.push(
            bounds
                .iter()
                .map(|&(lo, hi)| {
                    if hi > lo {
                        rng.random_range(lo..hi)
                    } else {
                        lo
                    }
                })
                .collect(),
        );
    }
    out
}

/// Maximum likelihood: the kernel's own values as the first start, then `restarts` starts drawn
/// log-uniformly in the bounds from `ChaCha8(seed)`; the best optimum wins. The draws are a
/// prefix-stable stream, so more restarts can only raise the optimum.
pub(super) fn optimize(kernel: Kernel, data: &Data<'_>, opts: &GpOptions) -> (Kernel, FitReport) {
    let bounds = kernel.log_bounds();
    let starts = starts(&kernel, opts.restarts, opts.seed);
    // The starts run in parallel, each with its own evaluator; the best is chosen in start
    // order (strictly lower wins), so the result does not depend on the thread count.
    use rayon::prelude::*;
    let profile = if opts.profile_variance {
        profile::Profile::new(&kernel, opts.jitter)
    } else {
        None
    };
    let results: Vec<Searched> = starts
        .par_iter()
        .map(|s| search(&kernel, profile.as_ref(), data, s, opts))
        .collect();
    // Ranked by the likelihood the fit ends with (the Gram matrix with the jitter on its
    // diagonal), not by each search's own objective: the profiled search keeps the jitter
    // inside its variance, and two optima within ~1e-6 of each other could swap order.
    let mut ev = data.evaluator(opts.jitter);
    let mut report = FitReport::default();
    let mut best: Option<(f64, Vec<f64>)> = None;
    for (i, (r, start)) in results.into_iter().zip(starts).enumerate() {
        let mut exact = BAD_NEG_LML;
        let mut k = kernel.clone();
        if r.f < BAD_NEG_LML && k.set_theta(&r.theta).is_ok() {
            exact = ev.neg_lml(&k, None).unwrap_or(BAD_NEG_LML);
        }
        if exact < BAD_NEG_LML && best.as_ref().is_none_or(|(bf, _)| exact < *bf) {
            best = Some((exact, r.theta.clone()));
            report.best = Some(i);
        }
        let at_bound = r
            .theta
            .iter()
            .zip(&bounds)
            .map(|(&t, &(lo, hi))| (t - lo).abs() <= 1e-6 || (hi - t).abs() <= 1e-6)
            .collect();
        report.starts.push(StartReport {
            start,
            theta: r.theta,
            lml: if exact < BAD_NEG_LML {
                -exact
            } else {
                f64::NEG_INFINITY
            },
            termination: r.termination,
            iterations: r.iterations,
            at_bound,
        });
    }
    let mut out = kernel;
    if let Some((_, theta)) = best {
        // The best start's vector has the kernel's length by construction.
        let _ = out.set_theta(&theta);
    }
    (out, report)
}

/// The normalisation of a fit's data: per input the mean and population standard deviation
/// (1 where an input is constant) when `normalize_x`, the targets' likewise when
/// `normalize_y`, else the identity.
pub(crate) fn normalisation(
    x: &[f64],
    dim: usize,
    y: &[f64],
    normalize_x: bool,
    normalize_y: bool,
) -> Normalisation {
    let n = y.len();
    let (x_mean, x_std) = if normalize_x {
        column_stats(x, dim)
    } else {
        (vec![0.0; dim], vec![1.0; dim])
    };
    let (y_mean, y_std) = if normalize_y {
        let m = y.iter().sum::<f64>() / n as f64;
        let s = (y.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64).sqrt();
        (m, if s > 0.0 { s } else { 1.0 })
    } else {
        (0.0, 1.0)
    };
    Normalisation {
        x_mean,
        x_std,
        y_mean,
        y_std,
    }
}

/// The checks of a line of test points: a valid start, an input that exists, a finite step.
pub(crate) fn check_line(x: &[f64], dims: usize, dim: usize, dt: f64) -> Result<(), GpError> {
    check_point(x, dims)?;
    if dim >= dims || !dt.is_finite() {
        return Err(GpError::Options(format!(
            "a line along input {dim} of {dims} with step {dt}"
        )));
    }
    Ok(())
}

/// The checks every fit makes of its training data: points, a positive dimension, `n x dim`
/// inputs, every value finite (the error names the first bad row).
pub(crate) fn check_data(x: &[f64], dim: usize, y: &[f64]) -> Result<(), GpError> {
    let n = y.len();
    if n == 0 {
        return Err(GpError::EmptyData);
    }
    if dim == 0 || x.len() != n * dim {
        return Err(GpError::ShapeMismatch {
            inputs: x.len(),
            dim,
            targets: n,
        });
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Err(GpError::NonFinite {
            what: "input",
            row: i / dim,
        });
    }
    if let Some(i) = y.iter().position(|v| !v.is_finite()) {
        return Err(GpError::NonFinite {
            what: "target",
            row: i,
        });
    }
    Ok(())
}

/// The checks of a test point: `dim` values, every one finite.
pub(crate) fn check_point(x: &[f64], dim: usize) -> Result<(), GpError> {
    if x.len() != dim {
        return Err(GpError::ShapeMismatch {
            inputs: x.len(),
            dim,
            targets: 1,
        });
    }
    if x.iter().any(|v| !v.is_finite()) {
        return Err(GpError::NonFinite {
            what: "test input",
            row: 0,
        });
    }
    Ok(())
}
