//! The beam element: a displacement-based Euler-Bernoulli fiber element in its 3-dof basic
//! system, and the 2-D corotational transformation that carries it through large rotations.
//!
//! **Basic system** (no rigid-body modes): `v = (u_bar, th1_bar, th2_bar)`, the chord stretch
//! and the two end rotations relative to the chord, with basic forces `q = (N, M1, M2)`.
//! Along the element, at `xi = x/L0`, the section strains are
//!
//! ```text
//! eps0 = u_bar / L0,     kappa = ((6 xi - 4) th1_bar + (6 xi - 2) th2_bar) / L0,
//! q = sum_g w_g L0 b_g^T (N_g, M_g),    k_b = sum_g w_g L0 b_g^T k_s,g b_g
//! ```
//!
//! with Gauss-Legendre points on `[0, 1]` (a constant curvature is represented exactly, so a
//! pure moment is reproduced element by element).
//!
//! **Corotational transformation** (Crisfield, *Non-linear FE Analysis of Solids and
//! Structures*, vol. 1, ch. 7; Battini's notation): with the current chord length `Ln`,
//! direction `(c, s)` and rigid rotation `alpha`, `u_bar = Ln - L0`, `th_i_bar = th_i - alpha`,
//!
//! ```text
//! f = B^T q,    K = B^T k_b B + N/Ln z z^T + (M1 + M2)/Ln^2 (r z^T + z r^T),
//! r = (-c, -s, 0, c, s, 0),   z = (s, -c, 0, -s, c, 0),
//! B = [ r ; -z/Ln + (0,0,1,0,0,0) ; -z/Ln + (0,0,0,0,0,1) ]
//! ```
//!
//! so the element code never sees the kinematics and the kinematics never see the material.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use crate::material::FiberState;
use crate::section::Section;

/// 6x6 element matrix in global coordinates.
pub type Mat6 = SMatrix<f64, 6, 6>;
/// 6-vector of element end displacements or forces `(u1, v1, th1, u2, v2, th2)`.
pub type Vec6 = SVector<f64, 6>;

/// Integration points per element (Gauss-Legendre on `[0, 1]`).
pub const GAUSS_POINTS: usize = 3;
const GAUSS_XI: [f64; GAUSS_POINTS] = [
    0.5 - 0.387_298_334_620_741_7, // 0.5 (1 - sqrt(3/5))
    0.5,
    0.5 + 0.387_298_334_620_741_7,
];
const GAUSS_W: [f64; GAUSS_POINTS] = [5.0 / 18.0, 8.0 / 18.0, 5.0 / 18.0];

/// Position of integration point `g` along an element, as a fraction of its length.
pub fn gauss_point(g: usize) -> f64 {
    GAUSS_XI[g]
}

/// Result of the basic element: basic forces `q` and basic tangent `k_b`.
#[derive(Debug, Clone, Copy)]
pub struct BasicResponse {
    /// `(N, M1, M2)`.
    pub q: Vector3<f64>,
    /// `d q / d v`.
    pub k: Matrix3<f64>,
}

/// Evaluates the basic element of initial length `l0` at basic deformations `v`.
///
/// `sections[g]` is the section at Gauss point `g`, `committed` the element's fiber states laid
/// out `[g * fibers + i]`; when `trial` is given the trial states are written into it.
pub fn basic_element(
    sections: &[Section; GAUSS_POINTS],
    l0: f64,
    v: Vector3<f64>,
    committed: &[FiberState],
    mut trial: Option<&mut [FiberState]>,
) -> BasicResponse {
    let mut q = Vector3::zeros();
    let mut k = Matrix3::zeros();
    let eps0 = v[0] / l0;
    let mut offset = 0;
    for g in 0..GAUSS_POINTS {
        let xi = GAUSS_XI[g];
        let w = GAUSS_W[g] * l0;
        let b1 = (6.0 * xi - 4.0) / l0;
        let b2 = (6.0 * xi - 2.0) / l0;
        let kappa = b1 * v[1] + b2 * v[2];
        let sec = &sections[g];
        let nf = sec.fibers;
        let st = &committed[offset..offset + nf];
        let r = match trial.as_deref_mut() {
            Some(t) => sec.evaluate(st, eps0, kappa, Some(&mut t[offset..offset + nf])),
            None => sec.evaluate(st, eps0, kappa, None),
        };
        offset += nf;
        // b_g = [[1/L0, 0, 0], [0, b1, b2]]
        let bg = [[1.0 / l0, 0.0, 0.0], [0.0, b1, b2]];
        let s = [r.axial, r.moment];
        for a in 0..3 {
            q[a] += w * (bg[0][a] * s[0] + bg[1][a] * s[1]);
            for b in 0..3 {
                let mut acc = 0.0;
                for i in 0..2 {
                    for j in 0..2 {
                        acc += bg[i][a] * r.tangent[i][j] * bg[j][b];
                    }
                }
                k[(a, b)] += w * acc;
            }
        }
    }
    BasicResponse { q, k }
}

/// Corotational kinematics of one element: basic deformations and the transformation.
#[derive(Debug, Clone, Copy)]
pub struct Corotational {
    /// Basic deformations `(u_bar, th1_bar, th2_bar)`.
    pub v: Vector3<f64>,
    /// Current chord length `Ln`.
    pub ln: f64,
    r: Vec6,
    z: Vec6,
}

impl Corotational {
    /// Kinematics of an element with initial end coordinates `x1, x2` and global end
    /// displacements `d = (u1, v1, th1, u2, v2, th2)`.
    pub fn new(x1: [f64; 2], x2: [f64; 2], d: &Vec6) -> Self {
        let dx0 = x2[0] - x1[0];
        let dy0 = x2[1] - x1[1];
        let l0 = dx0.hypot(dy0);
        let (c0, s0) = (dx0 / l0, dy0 / l0);
        let dx = dx0 + d[3] - d[0];
        let dy = dy0 + d[4] - d[1];
        let ln = dx.hypot(dy);
        let (c, s) = (dx / ln, dy / ln);
        // Rigid rotation of the chord, alpha = beta - beta0, in (-pi, pi].
        let alpha = (c0 * s - s0 * c).atan2(c0 * c + s0 * s);
        // u_bar = Ln - L0 written without cancellation.
        let u_bar = (ln * ln - l0 * l0) / (ln + l0);
        let v = Vector3::new(u_bar, d[2] - alpha, d[5] - alpha);
        let r = Vec6::from_column_slice(&[-c, -s, 0.0, c, s, 0.0]);
        let z = Vec6::from_column_slice(&[s, -c, 0.0, -s, c, 0.0]);
        Self { v, ln, r, z }
    }

    /// Row `i` of `B = d v / d d`.
    fn b_row(&self, i: usize) -> Vec6 {
        match i {
            0 => self.r,
            _ => {
                let mut row = -self.z / self.ln;
                row[if i == 1 { 2 } else { 5 }] += 1.0;
                row
            }
        }
    }

    /// Global internal force `f = B^T q`.
    pub fn force(&self, q: &Vector3<f64>) -> Vec6 {
        let mut f = Vec6::zeros();
        for i in 0..3 {
            f += self.b_row(i) * q[i];
        }
        f
    }

    /// Entrywise `|B|^T |q|`: the size of the terms whose sum is `f = B^T q`, a bound on what
    /// rounding can leave in a residual assembled from them.
    pub fn force_magnitude(&self, q: &Vector3<f64>) -> Vec6 {
        let mut f = Vec6::zeros();
        for i in 0..3 {
            f += self.b_row(i).abs() * q[i].abs();
        }
        f
    }

    /// Global tangent `K = B^T k_b B + N/Ln z z^T + (M1+M2)/Ln^2 (r z^T + z r^T)`.
    pub fn tangent(&self, q: &Vector3<f64>, kb: &Matrix3<f64>) -> Mat6 {
        let rows = [self.b_row(0), self.b_row(1), self.b_row(2)];
        let mut k = Mat6::zeros();
        for i in 0..3 {
            for j in 0..3 {
                let kij = kb[(i, j)];
                if kij != 0.0 {
                    k += rows[i] * rows[j].transpose() * kij;
                }
            }
        }
        k += self.z * self.z.transpose() * (q[0] / self.ln);
        let rz = self.r * self.z.transpose();
        k += (rz + rz.transpose()) * ((q[1] + q[2]) / (self.ln * self.ln));
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::{Material, SectionKind};

    fn sections() -> [Section; GAUSS_POINTS] {
        [Section {
            material: Material::AL6061,
            kind: SectionKind::Uniaxial,
            width: 2.5e-3,
            thickness: 1e-3,
            fibers: 12,
        }; GAUSS_POINTS]
    }

    fn element_force(d: &Vec6, st: &[FiberState]) -> (Vec6, Mat6) {
        let x1 = [0.0, 0.0];
        let x2 = [0.6e-3, 0.0];
        let cr = Corotational::new(x1, x2, d);
        let b = basic_element(&sections(), 0.6e-3, cr.v, st, None);
        (cr.force(&b.q), cr.tangent(&b.q, &b.k))
    }

    #[test]
    fn rigid_body_motion_is_stress_free() {
        let st = vec![FiberState::default(); 36];
        let th: f64 = 1.1;
        let l = 0.6e-3;
        // Rigid rotation by th about node 1 plus a translation.
        let d = Vec6::from_column_slice(&[
            1e-4,
            -2e-4,
            th,
            1e-4 + l * (th.cos() - 1.0),
            -2e-4 + l * th.sin(),
            th,
        ]);
        let (f, _) = element_force(&d, &st);
        assert!(f.norm() < 1e-9, "{f}");
    }

    #[test]
    fn corotational_tangent_matches_finite_differences() {
        // A committed plastic state and a large-rotation, plastically loaded configuration.
        let zero = vec![FiberState::default(); 36];
        let mut st = zero.clone();
        let secs = sections();
        let cr0 = Corotational::new(
            [0.0, 0.0],
            [0.6e-3, 0.0],
            &Vec6::from_column_slice(&[0.0, 0.0, -0.02, 0.0, 0.0, 0.02]),
        );
        basic_element(&secs, 0.6e-3, cr0.v, &zero, Some(&mut st));
        let d = Vec6::from_column_slice(&[1e-5, 2e-5, 0.31, -4e-5, 2.1e-4, 0.36]);
        let (_, k) = element_force(&d, &st);
        // Scale rows and columns to moment units (translations times the element length) so
        // that force and moment entries are compared on one scale.
        let unit = |a: usize| if a == 2 || a == 5 { 1.0 } else { 0.6e-3 };
        let scaled = |m: &Mat6, i: usize, j: usize| m[(i, j)] * unit(i) * unit(j);
        let mut scale = 0.0f64;
        for i in 0..6 {
            for j in 0..6 {
                scale = scale.max(scaled(&k, i, j).abs());
            }
        }
        for j in 0..6 {
            let h = 1e-6 * unit(j);
            let f = |t: f64| {
                let mut dd = d;
                dd[j] += t;
                element_force(&dd, &st).0
            };
            let fd = (-f(2.0 * h) + f(h) * 8.0 - f(-h) * 8.0 + f(-2.0 * h)) / (12.0 * h);
            for i in 0..6 {
                let err = (k[(i, j)] - fd[i]).abs() * unit(i) * unit(j);
                assert!(
                    err < 1e-6 * scale,
                    "K[{i},{j}] = {} vs fd {}",
                    k[(i, j)],
                    fd[i]
                );
            }
        }
    }
}
