//! Real spherical harmonics up to band 4 and diffuse (clamped-cosine)
//! lighting in the SH basis, for spherical-harmonic shading of volumes
//! (Entezari et al. 2002, section 5; Ramamoorthi & Hanrahan 2001).
//!
//! ## Convention
//! Real orthonormal harmonics as in Ramamoorthi & Hanrahan (2001) and
//! Sloan's "Stupid SH tricks", without the Condon-Shortley phase:
//! `Y_00 = 1/(2 sqrt(pi))`, `Y_1,-1 = c y`, `Y_10 = c z`, `Y_11 = c x` with
//! `c = sqrt(3/(4 pi))`, and in general `Y_lm ~ P_l^|m|(cos theta) cos(m phi)`
//! for `m > 0`, `sin(|m| phi)` for `m < 0`, `theta` the polar angle from +z
//! and `phi` the azimuth from +x towards +y. Coefficient `(l, m)` is stored
//! at index `l*l + l + m`. The basis is evaluated as polynomials in the
//! components of a unit vector (no trigonometry).
//!
//! ## Diffuse lighting
//! For radiance `L(w)` arriving from directions `w` (pointing from the
//! surface towards the light), the irradiance at normal `n` is
//! `E(n) = integral L(w) max(0, n.w) dw`. With `L = sum L_lm Y_lm` and the
//! clamped cosine's zonal coefficients `A_l` ([`clamped_cosine_band`]),
//! `E_lm = A_l L_lm` and `E(n) = sum E_lm Y_lm(n)` (the Funk-Hecke theorem).
//! A directional light of intensity `I` from `d` has `L_lm = I Y_lm(d)`, so
//! the truncated series approximates `I max(0, n.d)`.

use std::f64::consts::PI;

use glam::DVec3;
use rayon::prelude::*;
use thiserror::Error;

use crate::io::EnvMap;

/// Highest band [`eval_basis`] evaluates.
pub const MAX_ORDER: usize = 4;

/// Number of coefficients of bands `0..=order`: `(order + 1)^2`.
pub const fn coefficient_count(order: usize) -> usize {
    (order + 1) * (order + 1)
}

/// Index of coefficient `(l, m)`, `-l <= m <= l`: `l*l + l + m`.
pub const fn index(l: usize, m: isize) -> usize {
    (l * l + l).wrapping_add_signed(m)
}

/// Errors building SH lighting.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ShError {
    /// The light direction is zero, NaN or infinite.
    #[error("light direction {0:?} must be finite and non-zero")]
    BadDirection([f64; 3]),
    /// The light intensity is NaN or infinite.
    #[error("light intensity {0} must be finite")]
    BadIntensity(f64),
    /// The SH order is above [`MAX_ORDER`].
    #[error("spherical-harmonic order {0} is above the supported maximum {MAX_ORDER}")]
    BadOrder(usize),
    /// A coefficient vector of the wrong length for its order.
    #[error("order {order} needs {expected} coefficients, {found} given")]
    CoefficientCount {
        /// The order.
        order: usize,
        /// `(order + 1)^2`.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A coefficient is NaN or infinite.
    #[error("SH coefficient {index} is {value}: coefficients must be finite")]
    NonFinite {
        /// Its index `l*l + l + m`.
        index: usize,
        /// The value.
        value: f64,
    },
}

fn check_order(order: usize) -> Result<(), ShError> {
    if order > MAX_ORDER {
        Err(ShError::BadOrder(order))
    } else {
        Ok(())
    }
}

/// Writes `Y_lm(n)` for every `l <= order` into `out[index(l, m)]`.
///
/// `n` must be a unit vector (it is not normalised here: the polynomials
/// use `x^2 + y^2 + z^2 = 1`). Only the first `coefficient_count(order)`
/// entries of `out` are written.
///
/// # Panics
/// If `order > MAX_ORDER` or `out` is shorter than `coefficient_count(order)`.
pub fn eval_basis(order: usize, n: DVec3, out: &mut [f64]) {
    assert!(order <= MAX_ORDER, "SH order {order} is above {MAX_ORDER}");
    let count = coefficient_count(order);
    assert!(
        out.len() >= count,
        "SH order {order} needs {count} outputs, the slice holds {}",
        out.len()
    );
    // Normalisation constants (Wikipedia's "table of spherical harmonics",
    // real forms without the Condon-Shortley phase).
    const K00: f64 = 0.282_094_791_773_878_14; // 1/(2 sqrt(pi))
    const K1: f64 = 0.488_602_511_902_919_9; // sqrt(3/(4 pi))
    const K2A: f64 = 1.092_548_430_592_079_2; // 1/2 sqrt(15/pi)
    const K20: f64 = 0.315_391_565_252_520_05; // 1/4 sqrt(5/pi)
    const K22: f64 = 0.546_274_215_296_039_6; // 1/4 sqrt(15/pi)
    const K33: f64 = 0.590_043_589_926_643_5; // 1/4 sqrt(35/(2 pi))
    const K32A: f64 = 2.890_611_442_640_554; // 1/2 sqrt(105/pi)
    const K31: f64 = 0.457_045_799_464_465_8; // 1/4 sqrt(21/(2 pi))
    const K30: f64 = 0.373_176_332_590_115_4; // 1/4 sqrt(7/pi)
    const K32B: f64 = 1.445_305_721_320_277; // 1/4 sqrt(105/pi)
    const K44: f64 = 2.503_342_941_796_705; // 3/4 sqrt(35/pi)
    const K43: f64 = 1.770_130_769_779_930_5; // 3/4 sqrt(35/(2 pi))
    const K42: f64 = 0.946_174_695_757_560_1; // 3/4 sqrt(5/pi)
    const K41: f64 = 0.669_046_543_557_289_1; // 3/4 sqrt(5/(2 pi))
    const K40: f64 = 0.105_785_546_915_204_2; // 3/16 sqrt(1/pi)
    const K42B: f64 = 0.473_087_347_878_780_04; // 3/8 sqrt(5/pi)
    const K44B: f64 = 0.625_835_735_449_176_1; // 3/16 sqrt(35/pi)
    let (x, y, z) = (n.x, n.y, n.z);
    out[0] = K00;
    if order == 0 {
        return;
    }
    out[1] = K1 * y;
    out[2] = K1 * z;
    out[3] = K1 * x;
    if order == 1 {
        return;
    }
    let (x2, y2, z2) = (x * x, y * y, z * z);
    out[4] = K2A * x * y;
    out[5] = K2A * y * z;
    out[6] = K20 * (3.0 * z2 - 1.0);
    out[7] = K2A * x * z;
    out[8] = K22 * (x2 - y2);
    if order == 2 {
        return;
    }
    out[9] = K33 * y * (3.0 * x2 - y2);
    out[10] = K32A * x * y * z;
    out[11] = K31 * y * (5.0 * z2 - 1.0);
    out[12] = K30 * z * (5.0 * z2 - 3.0);
    out[13] = K31 * x * (5.0 * z2 - 1.0);
    out[14] = K32B * z * (x2 - y2);
    out[15] = K33 * x * (x2 - 3.0 * y2);
    if order == 3 {
        return;
    }
    out[16] = K44 * x * y * (x2 - y2);
    out[17] = K43 * y * z * (3.0 * x2 - y2);
    out[18] = K42 * x * y * (7.0 * z2 - 1.0);
    out[19] = K41 * y * z * (7.0 * z2 - 3.0);
    out[20] = K40 * (35.0 * z2 * z2 - 30.0 * z2 + 3.0);
    out[21] = K41 * x * z * (7.0 * z2 - 3.0);
    out[22] = K42B * (x2 - y2) * (7.0 * z2 - 1.0);
    out[23] = K43 * x * z * (x2 - 3.0 * y2);
    out[24] = K44B * (x2 * (x2 - 3.0 * y2) - y2 * (3.0 * x2 - y2));
}

/// The zonal coefficient `A_l` of the clamped cosine `max(0, cos theta)`,
/// normalised so that `max(0, n.w) = sum_l A_l sum_m Y_lm(w) Y_lm(n)`:
/// `A_0 = pi`, `A_1 = 2 pi / 3`, `A_l = 0` for odd `l > 1`, and for even `l`
/// `A_l = 2 pi (-1)^(l/2 - 1) / ((l + 2)(l - 1)) * l! / (2^l ((l/2)!)^2)`
/// (`A_2 = pi/4`, `A_4 = -pi/24`; Ramamoorthi & Hanrahan 2001, eq. 8).
pub fn clamped_cosine_band(l: usize) -> f64 {
    match l {
        0 => PI,
        1 => 2.0 * PI / 3.0,
        _ if l % 2 == 1 => 0.0,
        _ => {
            // l! / (2^l ((l/2)!)^2) = prod_{k=1}^{l/2} (2k - 1) / (2k), no overflow.
            let central: f64 = (1..=l / 2).map(|k| (2 * k - 1) as f64 / (2 * k) as f64).product();
            let sign = if (l / 2) % 2 == 1 { 1.0 } else { -1.0 };
            2.0 * PI * sign * central / ((l + 2) as f64 * (l - 1) as f64)
        }
    }
}

/// Distant lighting as SH coefficients of the incident radiance `L_lm`,
/// bands `0..=order`.
#[derive(Debug, Clone, PartialEq)]
pub struct ShLighting {
    order: usize,
    coeffs: Vec<f64>,
}

impl ShLighting {
    /// No light, bands `0..=order`.
    pub fn zero(order: usize) -> Result<Self, ShError> {
        check_order(order)?;
        Ok(Self {
            order,
            coeffs: vec![0.0; coefficient_count(order)],
        })
    }

    /// Lighting from radiance coefficients `L_lm` (index `l*l + l + m`);
    /// `coeffs` must hold exactly `(order + 1)^2` finite values.
    pub fn from_coefficients(order: usize, coeffs: Vec<f64>) -> Result<Self, ShError> {
        check_order(order)?;
        let expected = coefficient_count(order);
        if coeffs.len() != expected {
            return Err(ShError::CoefficientCount {
                order,
                expected,
                found: coeffs.len(),
            });
        }
        if let Some((index, &value)) = coeffs.iter().enumerate().find(|(_, c)| !c.is_finite()) {
            return Err(ShError::NonFinite { index, value });
        }
        Ok(Self { order, coeffs })
    }

    /// A directional (delta) light of `intensity` arriving from `dir` (which
    /// points from the surface towards the light; normalised here):
    /// `L_lm = intensity * Y_lm(dir)`. Its irradiance approximates
    /// `intensity * max(0, n.dir)`.
    pub fn directional(order: usize, dir: DVec3, intensity: f64) -> Result<Self, ShError> {
        check_order(order)?;
        let len = dir.length();
        if !(len.is_finite() && len > 0.0) {
            return Err(ShError::BadDirection(dir.to_array()));
        }
        if !intensity.is_finite() {
            return Err(ShError::BadIntensity(intensity));
        }
        let mut coeffs = vec![0.0; coefficient_count(order)];
        eval_basis(order, dir / len, &mut coeffs);
        coeffs.iter_mut().for_each(|c| *c *= intensity);
        Ok(Self { order, coeffs })
    }

    /// Highest band held.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The radiance coefficients `L_lm`, index `l*l + l + m`.
    pub fn coefficients(&self) -> &[f64] {
        &self.coeffs
    }

    /// Adds `other`'s radiance (lights superpose linearly). The result has
    /// the larger of the two orders; missing bands count as zero.
    pub fn add(&mut self, other: &ShLighting) {
        if other.order > self.order {
            self.coeffs.resize(other.coeffs.len(), 0.0);
            self.order = other.order;
        }
        for (a, b) in self.coeffs.iter_mut().zip(&other.coeffs) {
            *a += b;
        }
    }

    /// Irradiance coefficients `E_lm = A_l L_lm` ([`clamped_cosine_band`]).
    pub fn irradiance_coefficients(&self) -> Vec<f64> {
        let mut e = self.coeffs.clone();
        for l in 0..=self.order {
            let a = clamped_cosine_band(l);
            e[l * l..(l + 1) * (l + 1)].iter_mut().for_each(|c| *c *= a);
        }
        e
    }

    /// Irradiance at unit normal `n`: `sum E_lm Y_lm(n)`, the truncated SH
    /// series of `integral L(w) max(0, n.w) dw`. Allocates nothing.
    pub fn irradiance(&self, n: DVec3) -> f64 {
        let mut y = [0.0; coefficient_count(MAX_ORDER)];
        eval_basis(self.order, n, &mut y);
        let mut sum = 0.0;
        for l in 0..=self.order {
            let band: f64 = (l * l..(l + 1) * (l + 1)).map(|i| self.coeffs[i] * y[i]).sum();
            sum += clamped_cosine_band(l) * band;
        }
        sum
    }
}

/// Projects an environment map onto bands `0..=order`:
/// `L_lm = integral L(w) Y_lm(w) dw` with `L` the map's luminance and `w`
/// the direction of each pixel centre ([`EnvMap::direction`]: column `u`
/// at azimuth `phi = 2 pi (u + 0.5) / W` from +x towards +y, row `v` at
/// polar angle `theta = pi (v + 0.5) / H` from +z, row 0 at the +z pole).
///
/// Each pixel's weight is `(2 pi / W) w_v`, where `w_v` is the weight of
/// Fejer's first quadrature rule in `cos theta` on the row centres: all
/// positive, summing to 2 (the weights add up to the sphere's `4 pi`), within
/// `O(1/H^2)` of the pixel's exact solid angle `(cos theta_0 - cos theta_1)
/// 2 pi / W`, and exact for band-limited maps (polynomial in `cos theta` of
/// degree below `H` once integrated over `phi`, trigonometric of degree
/// below `W` in `phi`), so a map of an SH function of low order is
/// projected to rounding error rather than to the `O(1/H^2)` of the
/// midpoint rule.
pub fn project_environment(env: &EnvMap, order: usize) -> Result<ShLighting, ShError> {
    check_order(order)?;
    let (w, h) = (env.width(), env.height());
    let row_weights = fejer_weights(h);
    let dphi = 2.0 * PI / w as f64;
    let count = coefficient_count(order);
    let rows: Vec<Vec<f64>> = (0..h)
        .into_par_iter()
        .map(|v| {
            let mut acc = vec![0.0; count];
            let mut y = [0.0; coefficient_count(MAX_ORDER)];
            let lum = &env.luminance()[v * w..(v + 1) * w];
            for (u, &l) in lum.iter().enumerate() {
                if l == 0.0 {
                    continue;
                }
                eval_basis(order, env.direction(u, v), &mut y);
                for (a, b) in acc.iter_mut().zip(&y) {
                    *a += l as f64 * b;
                }
            }
            let wt = row_weights[v] * dphi;
            acc.iter_mut().for_each(|a| *a *= wt);
            acc
        })
        .collect();
    let mut coeffs = vec![0.0; count];
    for row in &rows {
        for (a, b) in coeffs.iter_mut().zip(row) {
            *a += b;
        }
    }
    ShLighting::from_coefficients(order, coeffs)
}

/// Fejer's first rule on `n` nodes `t_k = cos(pi (k + 0.5) / n)`: weights
/// `w_k = (2/n) (1 - 2 sum_{j=1}^{n/2} cos(2 j theta_k) / (4 j^2 - 1))` for
/// `integral_{-1}^{1} g(t) dt` (Waldvogel 2006). Positive, sum 2, exact for
/// polynomials of degree below `n`.
fn fejer_weights(n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let theta = PI * (k as f64 + 0.5) / n as f64;
            let c2 = (2.0 * theta).cos();
            // cos(2 j theta) by the Chebyshev recurrence.
            let (mut prev, mut cur) = (1.0, c2);
            let mut s = 0.0;
            for j in 1..=n / 2 {
                s += cur / (4.0 * (j * j) as f64 - 1.0);
                let next = 2.0 * c2 * cur - prev;
                prev = cur;
                cur = next;
            }
            2.0 / n as f64 * (1.0 - 2.0 * s)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fejer_rule_integrates_polynomials() {
        for n in [1, 2, 3, 8, 65, 128] {
            let w = fejer_weights(n);
            assert!(w.iter().all(|&x| x > 0.0), "n={n}: weights must be positive");
            let t: Vec<f64> = (0..n).map(|k| (PI * (k as f64 + 0.5) / n as f64).cos()).collect();
            for p in 0..n {
                let q: f64 = w.iter().zip(&t).map(|(w, t)| w * t.powi(p as i32)).sum();
                let exact = if p % 2 == 1 { 0.0 } else { 2.0 / (p as f64 + 1.0) };
                // Exact for degree < n, up to rounding (bound: a few ulps times n).
                assert!((q - exact).abs() < 1e-13 * n as f64, "n={n} p={p}: {q} vs {exact}");
            }
        }
    }

    #[test]
    fn clamped_cosine_values() {
        let expect = [PI, 2.0 * PI / 3.0, PI / 4.0, 0.0, -PI / 24.0, 0.0, PI / 64.0];
        for (l, &e) in expect.iter().enumerate() {
            assert!((clamped_cosine_band(l) - e).abs() < 1e-15, "A_{l}");
        }
    }

    #[test]
    fn index_layout() {
        assert_eq!(index(0, 0), 0);
        assert_eq!(index(1, -1), 1);
        assert_eq!(index(2, 0), 6);
        assert_eq!(index(4, 4), 24);
    }
}
