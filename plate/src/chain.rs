//! The plate as a kinematic chain: eyelets are rigid frames, each webbing a joint.
//!
//! Eyelet `i` has a frame `F_i` (origin at its centre, x along the plate, z along the
//! plate's width, the axis the webbings bend about). Webbing `i` joins eyelets `i` and
//! `i + 1` and bends at a hinge a distance `h` ahead of eyelet `i`'s centre:
//!
//! ```text
//! F_{i+1} = F_i · T(h e_x) · R_i · T((p - h) e_x)
//! ```
//!
//! with `p` the pitch (centre to centre on the flat plate) and `R_i` the joint's rotation
//! ([`Joint::rotation`]). In the plane, the hinge `H_i = P_i + h d(phi_i)` and
//! `P_{i+1} = H_i + (p - h) d(phi_i + theta_i)`, `phi_{i+1} = phi_i + theta_i`, with
//! `d(phi) = (cos phi, sin phi)` and `theta_i` the webbing's released angle. The default
//! hinge is the webbing's middle, `h = p / 2`.

use nalgebra::{DMatrix, DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

pub use crate::curve::wrap;
use crate::curve::Curve;
use crate::PlateError;

/// One webbing's rotation. Planar bending is a rotation by `bend` about the plate's width
/// axis (z, normal to the bending plane), positive counterclockwise: a left turn of the
/// chain. Out-of-plane bending and twist are further rotations about the other two axes;
/// they will enter through [`Joint::rotation`] alone.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Joint {
    /// The released bend angle \[rad\].
    pub bend: f64,
}

impl Joint {
    /// A planar joint bent by `bend` \[rad\].
    pub fn planar(bend: f64) -> Self {
        Self { bend }
    }

    /// Its rotation, `R = Rot_z(bend)`.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.bend)
    }
}

/// The chain's geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    /// Eyelet centre to centre on the flat plate \[mm\].
    pub pitch: f64,
    /// Eyelet centre to the webbing's hinge \[mm\], in `(0, pitch / 2]` (the stable range, see
    /// [`place`]).
    pub hinge: f64,
}

impl Chain {
    /// A checked chain.
    pub fn new(pitch: f64, hinge: f64) -> Result<Self, PlateError> {
        if !(pitch.is_finite() && pitch > 0.0) {
            return Err(PlateError::Input(format!(
                "--pitch-mm: {pitch} must be finite and > 0"
            )));
        }
        if !(hinge.is_finite() && hinge > 0.0 && hinge <= 0.5 * pitch) {
            return Err(PlateError::Input(format!(
                "--hinge-mm: {hinge} must lie in (0, pitch / 2 = {}]: past the middle, an eyelet's heading error grows by hinge / (pitch - hinge) from webbing to webbing when the next eyelets are put on the curve, so no plan is stable; plan such a plate from its other end (reverse the curve)",
                0.5 * pitch
            )));
        }
        Ok(Self { pitch, hinge })
    }

    /// The frames of the `joints.len() + 1` eyelets from eyelet 0's frame `base`.
    pub fn frames(&self, base: &Isometry3<f64>, joints: &[Joint]) -> Vec<Isometry3<f64>> {
        let to_hinge = Translation3::new(self.hinge, 0.0, 0.0);
        let from_hinge = Translation3::new(self.pitch - self.hinge, 0.0, 0.0);
        let mut f = *base;
        let mut out = Vec::with_capacity(joints.len() + 1);
        out.push(f);
        for j in joints {
            f = f * to_hinge * j.rotation() * from_hinge;
            out.push(f);
        }
        out
    }

    /// Eyelet 0's frame at `origin` in the bending plane, its x axis at `heading` \[rad\].
    pub fn base(origin: [f64; 2], heading: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(origin[0], origin[1], 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading),
        )
    }

    /// Planar bends: the eyelet centres and the hinges \[mm\].
    pub fn planar(
        &self,
        origin: [f64; 2],
        heading: f64,
        bends: &[f64],
    ) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        let joints: Vec<Joint> = bends.iter().map(|&b| Joint::planar(b)).collect();
        let frames = self.frames(&Self::base(origin, heading), &joints);
        let xy = |p: Point3<f64>| [p.x, p.y];
        let centres = frames.iter().map(|f| xy(f * Point3::origin())).collect();
        let hinges = frames[..bends.len()]
            .iter()
            .map(|f| xy(f * Point3::new(self.hinge, 0.0, 0.0)))
            .collect();
        (centres, hinges)
    }
}

/// The eyelets placed on a curve: eyelet 0 at its first point, along its tangent there,
/// and each next eyelet where the curve leaves the circle of radius `p - h` about the
/// hinge ahead of the one before.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// Eyelet 0's centre \[mm\].
    pub origin: [f64; 2],
    /// Eyelet 0's heading \[rad\].
    pub heading: f64,
    /// Each webbing's target angle \[rad\].
    pub bends: Vec<f64>,
    /// The eyelet centres \[mm\].
    pub centres: Vec<[f64; 2]>,
    /// Arc length of each eyelet along the curve \[mm\].
    pub arc: Vec<f64>,
}

/// Places eyelets on `curve`: `eyelets` of them, or as many as it holds when `None`.
///
/// Every heading of eyelet 0 puts every eyelet on the curve; they differ in how the bends
/// alternate. A heading error `e` of eyelet `i` (against the curve's direction) leaves
/// eyelet `i + 1` with about `-(h / (p - h)) e`: a midway hinge carries it on unchanged, one
/// before the middle damps it (one past it would amplify it from webbing to webbing, which
/// is why [`Chain::new`] refuses it: the same growth would swing every re-targeted plan).
/// So eyelet 0's heading is the
/// one, within 0.1 rad of the curve's tangent ([`Curve::start_heading`]), that minimises the
/// roughness `sum_i (theta_{i+1} - theta_i)^2` over the webbings the tangent's placement has
/// (a scan of 400 headings, then Brent's minimiser in the best one's cell; placements with
/// fewer eyelets are refused).
pub fn place(
    curve: &Curve,
    chain: &Chain,
    eyelets: Option<usize>,
) -> Result<Placement, PlateError> {
    let tangent = curve.start_heading(0.5 * chain.pitch);
    let first = place_from(curve, chain, eyelets, tangent)?;
    let m = first.bends.len();
    if m < 2 {
        return Ok(first);
    }
    let rough = |b: &[f64]| b.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>();
    let cost = |phi: f64| match place_from(curve, chain, eyelets, phi) {
        Ok(p) if p.bends.len() >= m => rough(&p.bends[..m]),
        _ => f64::INFINITY,
    };
    // A scan (the valley narrows as the amplification grows), then Brent in the best cell.
    const SCAN: usize = 400;
    let width = 0.1;
    let step = 2.0 * width / SCAN as f64;
    let best = (0..=SCAN)
        .map(|k| tangent - width + step * k as f64)
        .map(|phi| (phi, cost(phi)))
        .fold((tangent, rough(&first.bends)), |a, b| {
            if b.1 < a.1 {
                b
            } else {
                a
            }
        });
    let (phi, c, _) = mpc::brent::fmin(cost, best.0 - step, best.0 + step, 1e-15, 200);
    let (phi, c) = if c < best.1 { (phi, c) } else { best };
    if c < rough(&first.bends) {
        place_from(curve, chain, eyelets, phi)
    } else {
        Ok(first)
    }
}

/// [`place`] with eyelet 0's heading given \[rad\].
pub fn place_from(
    curve: &Curve,
    chain: &Chain,
    eyelets: Option<usize>,
    heading: f64,
) -> Result<Placement, PlateError> {
    if let Some(n) = eyelets {
        if n < 2 {
            return Err(PlateError::Input(format!(
                "--eyelets: a plate has at least 2 eyelets, not {n}"
            )));
        }
    }
    let origin = curve.points()[0];
    let mut p = origin;
    let mut phi = heading;
    let mut s = 0.0;
    let mut out = Placement {
        origin,
        heading,
        bends: Vec::new(),
        centres: vec![origin],
        arc: vec![0.0],
    };
    let b = chain.pitch - chain.hinge;
    while eyelets.is_none_or(|n| out.centres.len() < n) {
        let h = [
            p[0] + chain.hinge * phi.cos(),
            p[1] + chain.hinge * phi.sin(),
        ];
        let Some((s_next, q)) = curve.exit_from_circle(h, b, s) else {
            break;
        };
        let theta = wrap((q[1] - h[1]).atan2(q[0] - h[0]) - phi);
        out.bends.push(theta);
        out.centres.push(q);
        out.arc.push(s_next);
        phi += theta;
        p = q;
        s = s_next;
    }
    let n = out.centres.len();
    if eyelets.is_some_and(|want| n < want) || n < 2 {
        return Err(PlateError::Input(format!(
            "curve {}: too short for the plate: {} mm long, it holds {n} eyelet{} at a pitch of {} mm{}",
            curve.name(),
            curve.length(),
            if n == 1 { "" } else { "s" },
            chain.pitch,
            eyelets.map_or(String::new(), |w| format!(", the plate has {w}"))
        )));
    }
    Ok(out)
}

/// Refuses a placement whose webbings must turn beyond `reach` \[rad\], naming the curve's
/// line at the bend.
pub fn check_reach(
    curve: &Curve,
    chain: &Chain,
    placed: &Placement,
    reach: f64,
) -> Result<(), PlateError> {
    let (_, hinges) = chain.planar(placed.origin, placed.heading, &placed.bends);
    for (j, (&theta, h)) in placed.bends.iter().zip(&hinges).enumerate() {
        if theta.abs() > reach {
            let line = curve.line_at(curve.nearest(*h).s);
            return Err(PlateError::Input(format!(
                "{}:{line}: webbing {j} must turn {:.2} deg, beyond the reach of {:.2} deg (--reach-deg); a contour this sharp needs a shorter pitch",
                curve.name(),
                theta.to_degrees(),
                reach.to_degrees()
            )));
        }
    }
    Ok(())
}

/// Signed distances to the curve of the eyelets that a bend in `free` moves (eyelets
/// `min(free) + 2 ..= n`, as rows in order; the others are constants of the problem, and
/// adding them would drown its last digits) and their Jacobian with respect to the bends in
/// `free` (one column per free bend, in order).
fn residuals(
    curve: &Curve,
    chain: &Chain,
    placed: &Placement,
    bends: &[f64],
    free: &[usize],
) -> (DVector<f64>, DMatrix<f64>) {
    let (centres, hinges) = chain.planar(placed.origin, placed.heading, bends);
    let first = free.iter().min().map_or(centres.len(), |&j| j + 1);
    let rows = centres.len().saturating_sub(first);
    let mut r = DVector::zeros(rows);
    let mut jac = DMatrix::zeros(rows, free.len());
    for (row, i) in (first..centres.len()).enumerate() {
        let q = curve.nearest(centres[i]);
        r[row] = q.distance;
        for (c, &j) in free.iter().enumerate() {
            if j < i {
                // dP_i/dtheta_j = e_z x (P_i - H_j).
                let v = [centres[i][0] - hinges[j][0], centres[i][1] - hinges[j][1]];
                jac[(row, c)] = q.gradient[0] * -v[1] + q.gradient[1] * v[0];
            }
        }
    }
    (r, jac)
}

/// The result of a re-targeting.
#[derive(Debug, Clone, PartialEq)]
pub struct Retarget {
    /// Every webbing's angle: the fixed ones as given, the free ones re-targeted \[rad\].
    pub bends: Vec<f64>,
    /// RMS distance to the curve, at these angles, of the eyelets the free bends move
    /// \[mm\].
    pub rms_mm: f64,
    /// Levenberg-Marquardt iterations.
    pub iterations: usize,
}

/// Re-targets the webbings in `free`: the angles that minimise `sum_i d_i^2`, `d_i` the
/// distance of eyelet `i` to the curve (over the eyelets they move), with every other webbing at its angle in `bends`
/// (the angles reached); Levenberg-Marquardt from `bends`, with the Jacobian
/// `dd_i/dtheta_j = grad d_i · (e_z x (P_i - H_j))` for `j < i`.
pub fn retarget(
    curve: &Curve,
    chain: &Chain,
    placed: &Placement,
    bends: &[f64],
    free: &[usize],
) -> Retarget {
    let cost = |r: &DVector<f64>| r.norm_squared();
    let mut x = bends.to_vec();
    let (mut r, mut jac) = residuals(curve, chain, placed, &x, free);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    if !free.is_empty() {
        for _ in 0..200 {
            iterations += 1;
            let g = jac.transpose() * &r;
            if g.amax() <= 1e-15 {
                break;
            }
            let a = jac.transpose() * &jac;
            let mut step = None;
            for _ in 0..30 {
                let mut m = a.clone();
                for k in 0..free.len() {
                    m[(k, k)] += lambda * a[(k, k)].max(1e-12);
                }
                let Some(ch) = m.cholesky() else {
                    lambda *= 10.0;
                    continue;
                };
                let d = ch.solve(&(-&g));
                let mut xt = x.clone();
                for (c, &j) in free.iter().enumerate() {
                    xt[j] += d[c];
                }
                let (rt, jt) = residuals(curve, chain, placed, &xt, free);
                if cost(&rt) < cost(&r) {
                    step = Some((xt, rt, jt, d.amax()));
                    lambda = (lambda / 3.0).max(1e-12);
                    break;
                }
                lambda *= 4.0;
            }
            let Some((xt, rt, jt, dmax)) = step else {
                break;
            };
            x = xt;
            r = rt;
            jac = jt;
            if dmax <= 1e-14 || cost(&r) <= 1e-28 {
                break;
            }
        }
    }
    let n = r.len().max(1) as f64;
    Retarget {
        rms_mm: (cost(&r) / n).sqrt(),
        bends: x,
        iterations,
    }
}

/// Distances of eyelets `1..n` to the curve at `bends` \[mm\] (unsigned).
pub fn deviations(curve: &Curve, chain: &Chain, placed: &Placement, bends: &[f64]) -> Vec<f64> {
    let (centres, _) = chain.planar(placed.origin, placed.heading, bends);
    centres[1..]
        .iter()
        .map(|&c| curve.nearest(c).distance.abs())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 2], b: [f64; 2], tol: f64) -> bool {
        (a[0] - b[0]).abs() <= tol && (a[1] - b[1]).abs() <= tol
    }

    #[test]
    fn forward_kinematics_of_a_hand_computed_chain() {
        let chain = Chain::new(8.0, 4.0).unwrap();
        let half = std::f64::consts::FRAC_PI_2;
        // Left 90 deg at the first hinge (4, 0), right 90 deg at the second (4, 8):
        // centres (0,0), (4,4), (8,8) ... by hand: P1 = (4,0) + 4 (0,1) = (4,4);
        // H1 = P1 + 4 (0,1) = (4,8); P2 = H1 + 4 (1,0) = (8,8).
        let (c, h) = chain.planar([0.0, 0.0], 0.0, &[half, -half]);
        assert!(close(c[1], [4.0, 4.0], 1e-14), "{c:?}");
        assert!(close(c[2], [8.0, 8.0], 1e-14), "{c:?}");
        assert!(close(h[0], [4.0, 0.0], 1e-14) && close(h[1], [4.0, 8.0], 1e-14));
        // Off-centre hinge, 30 deg then 0, from (1, 2) heading 90 deg.
        assert!(Chain::new(6.0, 3.5).is_err());
        let chain = Chain::new(6.0, 1.5).unwrap();
        let t = 30f64.to_radians();
        let (c, _) = chain.planar([1.0, 2.0], half, &[t, 0.0]);
        let p1 = [1.0 - 4.5 * t.sin(), 2.0 + 1.5 + 4.5 * t.cos()];
        let p2 = [p1[0] - 6.0 * t.sin(), p1[1] + 6.0 * t.cos()];
        assert!(close(c[1], p1, 1e-13) && close(c[2], p2, 1e-13), "{c:?}");
        // The frame of the last eyelet turns by the sum of the bends.
        let frames = chain.frames(&Chain::base([0.0, 0.0], 0.0), &[Joint::planar(0.3); 4]);
        assert!((frames[4].rotation.angle() - 1.2).abs() < 1e-14);
    }

    #[test]
    fn an_arc_is_placed_at_the_closed_form_angle() {
        // A circle of radius R through (0,0) tangent to x, sampled finely: with the hinge
        // midway, eyelets on the circle and tangent to it need theta = 2 atan(h / R).
        let r = 25.0;
        let pts: Vec<[f64; 2]> = (0..=15_000)
            .map(|i| {
                let a = 2.5 * i as f64 / 15_000.0;
                [r * a.sin(), r * (1.0 - a.cos())]
            })
            .collect();
        let curve = Curve::new("arc", pts.clone(), (1..=pts.len()).collect()).unwrap();
        let chain = Chain::new(8.0, 4.0).unwrap();
        // Eyelet 0 along the exact tangent; the chords' sagitta (9e-8 mm) bounds the
        // agreement.
        let placed = place_from(&curve, &chain, Some(6), 0.0).unwrap();
        let want = 2.0 * (4.0f64 / r).atan();
        for &t in &placed.bends {
            assert!((t - want).abs() < 1e-6, "{t} vs {want}");
        }
        assert!(deviations(&curve, &chain, &placed, &placed.bends)
            .iter()
            .all(|&d| d < 1e-9));
        // More eyelets than the arc holds is an error naming the length.
        let e = place(&curve, &chain, Some(40)).unwrap_err().to_string();
        assert!(
            e.contains("too short") && e.contains("the plate has 40"),
            "{e}"
        );
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let curve = Curve::builtin("s-curve").unwrap();
        let chain = Chain::new(8.0, 4.0).unwrap();
        let placed = place(&curve, &chain, Some(8)).unwrap();
        let mut bends = placed.bends.clone();
        bends[1] += 0.02;
        bends[4] -= 0.03;
        let free = [2, 3, 5];
        let (_, jac) = residuals(&curve, &chain, &placed, &bends, &free);
        let step = 1e-7;
        for (c, &j) in free.iter().enumerate() {
            let mut up = bends.clone();
            up[j] += step;
            let mut dn = bends.clone();
            dn[j] -= step;
            let (ru, _) = residuals(&curve, &chain, &placed, &up, &free);
            let (rd, _) = residuals(&curve, &chain, &placed, &dn, &free);
            for i in 0..ru.len() {
                let fd = (ru[i] - rd[i]) / (2.0 * step);
                assert!(
                    (fd - jac[(i, c)]).abs() < 1e-5,
                    "i {i} j {j}: {fd} vs {}",
                    jac[(i, c)]
                );
            }
        }
    }

    #[test]
    fn retargeting_the_rest_of_the_chain_reaches_the_curve_exactly() {
        let curve = Curve::builtin("s-curve").unwrap();
        let chain = Chain::new(8.0, 4.0).unwrap();
        let placed = place(&curve, &chain, None).unwrap();
        let n = placed.bends.len();
        assert!(n >= 9, "{n}");
        // The first k webbings missed their targets by up to a degree.
        for k in 1..n - 1 {
            let mut bends = placed.bends.clone();
            for (j, b) in bends.iter_mut().enumerate().take(k) {
                *b += 0.015 * if j % 2 == 0 { 1.0 } else { -0.7 };
            }
            let free: Vec<usize> = (k..n).collect();
            let r = retarget(&curve, &chain, &placed, &bends, &free);
            let dev = deviations(&curve, &chain, &placed, &r.bends);
            // Eyelet k (positioned by webbing k - 1, the last one bent) cannot move; every
            // eyelet after it lands on the curve to rounding.
            assert!(dev[k - 1] > 1e-3, "k {k}: {dev:?}");
            for (i, d) in dev.iter().enumerate().skip(k) {
                assert!(*d < 1e-11, "k {k}: eyelet {} off by {d} mm", i + 1);
            }
            for j in 0..k {
                assert_eq!(r.bends[j], bends[j]);
            }
        }
    }

    #[test]
    fn a_reversed_retarget_is_a_least_squares_optimum() {
        let curve = Curve::builtin("mandible").unwrap();
        let chain = Chain::new(8.0, 4.0).unwrap();
        let placed = place(&curve, &chain, Some(10)).unwrap();
        let n = placed.bends.len();
        // The last three webbings were bent (with errors); the first six are free.
        let mut bends = placed.bends.clone();
        bends[n - 1] += 0.02;
        bends[n - 2] -= 0.015;
        bends[n - 3] += 0.01;
        let free: Vec<usize> = (0..n - 3).collect();
        let r = retarget(&curve, &chain, &placed, &bends, &free);
        let cost = |b: &[f64]| -> f64 {
            deviations(&curve, &chain, &placed, b)
                .iter()
                .map(|d| d * d)
                .sum()
        };
        let c0 = cost(&r.bends);
        assert!(c0 < cost(&bends), "{c0} vs {}", cost(&bends));
        // No perturbation of a free angle, alone or in pairs, lowers the cost.
        for &j in &free {
            for &k in &free {
                for (dj, dk) in [(1e-5, 0.0), (-1e-5, 0.0), (1e-5, 1e-5), (1e-5, -1e-5)] {
                    let mut b = r.bends.clone();
                    b[j] += dj;
                    b[k] += dk;
                    assert!(cost(&b) >= c0 - 1e-15, "{j} {k}: {} < {c0}", cost(&b));
                }
            }
        }
    }

    #[test]
    fn a_seeded_sweep_of_curves_and_chains_places_and_retargets_exactly() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(18);
        for case in 0..40 {
            // A smooth random curve: y = sum_k a_k sin(k pi x / 100 + p_k), x in 0..100 mm,
            // sampled every 0.05 mm; |a_k| <= 15 / k^3 keeps its curvature below
            // 15e-3 pi^2 / 100^2 ... sum 1/k < 0.031 / mm, so no webbing turns past 30 deg
            // (2 atan(h / R) with h <= 8.4 mm, R >= 32 mm): the legal range.
            let modes: Vec<(f64, f64)> = (1..=4)
                .map(|k| {
                    let a = rng.random_range(-1.0..1.0) * 15.0 / (k * k * k) as f64;
                    (a, rng.random_range(0.0..std::f64::consts::TAU))
                })
                .collect();
            let pts: Vec<[f64; 2]> = (0..=2000)
                .map(|i| {
                    let x = 0.05 * i as f64;
                    let y: f64 = modes
                        .iter()
                        .enumerate()
                        .map(|(k, (a, p))| {
                            a * ((k + 1) as f64 * std::f64::consts::PI * x / 100.0 + p).sin()
                        })
                        .sum();
                    [x, y]
                })
                .collect();
            let curve = Curve::new("sweep", pts.clone(), (1..=pts.len()).collect()).unwrap();
            let pitch = rng.random_range(5.0..12.0);
            let chain = Chain::new(pitch, pitch * rng.random_range(0.3..=0.5)).unwrap();
            let placed = place(&curve, &chain, None).unwrap();
            let n = placed.bends.len();
            assert!(
                n >= 7,
                "case {case}: {n} webbings, bends {:?}",
                placed.bends
            );
            check_reach(&curve, &chain, &placed, 30f64.to_radians()).unwrap();
            let dev = deviations(&curve, &chain, &placed, &placed.bends);
            assert!(dev.iter().all(|&d| d < 1e-9), "case {case}: placed {dev:?}");
            // The eyelets advance along the curve.
            assert!(placed.arc.windows(2).all(|w| w[1] > w[0]), "case {case}");
            // As the planner goes: each webbing misses its current target by up to 1 deg,
            // then the ones after it are re-targeted; every eyelet after the one it places
            // lands back on the curve.
            let mut bends = placed.bends.clone();
            for j in 0..n - 1 {
                bends[j] += rng.random_range(-1.0..1.0f64).to_radians();
                let free: Vec<usize> = (j + 1..n).collect();
                let r = retarget(&curve, &chain, &placed, &bends, &free);
                let dev = deviations(&curve, &chain, &placed, &r.bends);
                for (i, d) in dev.iter().enumerate().skip(j + 1) {
                    assert!(
                        *d < 1e-9,
                        "case {case} j {j}: eyelet {} off by {d} mm",
                        i + 1
                    );
                }
                assert_eq!(r.bends[..=j], bends[..=j]);
                bends = r.bends;
            }
        }
    }

    #[test]
    fn wrap_stays_in_the_half_open_interval() {
        use std::f64::consts::PI;
        assert_eq!(wrap(PI), PI);
        assert_eq!(wrap(-PI), PI);
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-15);
        assert_eq!(wrap(0.25), 0.25);
    }
}
