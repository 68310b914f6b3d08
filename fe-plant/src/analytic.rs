//! Closed-form references: Gardiner's springback equation and the elastic-plastic
//! moment-curvature relation of a rectangular EPP section under pure bending.

/// Gardiner's post-springback angle of a virgin strip bent to the loaded angle `a` \[rad\]:
/// `g(a) = 4 c^3 / a^2 + a - 3 c` for `|a| >= 2c`, `0` for `|a| < 2c` (elastic), odd in `a`;
/// `c = S L / (E t)`.
pub fn gardiner(a: f64, c: f64) -> f64 {
    let m = a.abs();
    if m < 2.0 * c {
        0.0
    } else {
        a.signum() * (4.0 * c * c * c / (m * m) + m - 3.0 * c)
    }
}

/// Virgin moment-curvature relation of a rectangular EPP section (`b`, `t`, flow stress `s`,
/// modulus `e`) under pure bending: `M = E I kappa` for `|kappa| <= kappa_y = 2 s / (e t)`,
/// else `M = M_p (1 - (kappa_y / kappa)^2 / 3) sign(kappa)` with `M_p = s b t^2 / 4`.
pub fn moment_curvature(kappa: f64, b: f64, t: f64, e: f64, s: f64) -> f64 {
    let ky = 2.0 * s / (e * t);
    let k = kappa.abs();
    if k <= ky {
        e * b * t.powi(3) / 12.0 * kappa
    } else {
        kappa.signum() * s * b * t * t / 4.0 * (1.0 - (ky / k).powi(2) / 3.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gardiner_is_continuous_at_the_elastic_limit() {
        let c = 0.024;
        assert!(gardiner(2.0 * c, c).abs() < 1e-15);
        assert!(gardiner(2.0 * c * (1.0 - 1e-12), c) == 0.0);
        assert_eq!(gardiner(-0.3, c), -gardiner(0.3, c));
        // Large bends: springback tends to 3c.
        assert!((1.0 - gardiner(1.0, c) - 3.0 * c).abs() < 4.0 * c.powi(3));
    }

    #[test]
    fn moment_curvature_is_continuous_at_yield() {
        let (b, t, e, s) = (2.5e-3, 1e-3, 68.9e9, 276e6);
        let ky = 2.0 * s / (e * t);
        let my = s * b * t * t / 6.0;
        assert!((moment_curvature(ky, b, t, e, s) - my).abs() < 1e-12 * my);
        assert!((moment_curvature(ky * (1.0 + 1e-9), b, t, e, s) - my).abs() < 1e-8 * my);
    }
}
