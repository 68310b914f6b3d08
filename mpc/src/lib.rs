//! Springback models and nonlinear MPC (filled by the mpc issue).
