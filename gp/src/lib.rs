//! # gp
//!
//! Exact Gaussian-process regression, generic (it knows nothing about plates): kernels with
//! hyperparameters in log space ([`kernel`]), the log marginal likelihood with its analytic
//! gradient through one Cholesky factorisation, maximum likelihood by a projected BFGS in log
//! space with seeded restarts ([`optim`]), predictions of mean and variance with their input
//! gradients ([`GaussianProcess`]).
//!
//! ```
//! use gp::{GaussianProcess, GpOptions, Hyper, Kernel};
//! let x: Vec<f64> = (0..20).map(|i| i as f64 / 19.0).collect();
//! let y: Vec<f64> = x.iter().map(|v| (6.0 * v).sin()).collect();
//! let k = Kernel::constant_rbf_white(Hyper::new(1.0, 1e-3, 1e3), Hyper::new(0.3, 1e-2, 1e2),
//!                                    Hyper::new(1e-6, 1e-10, 1e-1));
//! let gp = GaussianProcess::fit(k, &x, 1, &y, &GpOptions::default()).unwrap();
//! assert!((gp.predict_mean(&[0.5]).unwrap() - 3f64.sin()).abs() < 1e-2);
//! ```

pub mod any;
pub mod covariance;
pub mod error;
mod fastexp;
pub mod gpr;
pub mod kernel;
pub mod optim;
mod simd;
pub mod sparse;

pub use any::AnyGp;
pub use covariance::{Compiled, ScaledRbf, Slot};
pub use error::GpError;
pub use gpr::{normal_quantile, FitReport, GaussianProcess, GpOptions, Prediction, StartReport};
pub use kernel::{Hyper, Kernel};
pub use optim::Termination;
pub use sparse::{SparseGp, SparseOptions, SparseReport};
