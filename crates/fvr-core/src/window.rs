//! The band-edge window: what a frame renders, so that it can be computed
//! to any tolerance.
//!
//! The band-limited (sinc) interpolant of sharp samples has a spectrum cut
//! off at the Nyquist box, and its projection decays only like `1/r`
//! outside the object. A frame samples the slice at `1 / (mu P)`, which
//! periodizes the projection with period `mu P`: the slow tails of the
//! neighbouring copies land in the image, and the image changes with its
//! size (the FFT grid) by up to 1e-3 on sharp data, whatever the kernel.
//!
//! fvr therefore renders the slice spectrum times a smooth taper:
//!
//! ```text
//! W(w) = prod_a T(2 s_a w_a)  x  T(2 P u) T(2 P v)
//! ```
//!
//! `w` the frequency on the slice (cycles per world unit), `s_a` the voxel
//! spacing (so `2 s_a w_a = 1` at the volume's Nyquist frequency on axis
//! `a`), `(u, v)` its image coordinates and `P` the pixel size (`2 P u = 1`
//! at the image Nyquist). The taper is the indicator of `|x| <= X_C`
//! smoothed by a Gaussian of std `SIGMA` (in units of the band edge):
//!
//! ```text
//! T(x) = (erfc((|x| - X_C) / (sqrt(2) SIGMA)) - erfc((|x| + X_C) / (sqrt(2) SIGMA))) / 2,  |x| <= 1
//! ```
//!
//! and 0 beyond the band edge. `T = 1` to below 6e-17 for `|x| <= PASS`
//! (0.64 of the band edge), 1/2 at `X_C = 0.85`, and `9.9e-10` at the edge.
//! The per-axis volume factor is a separable low-pass of the volume (the
//! volume is interpolated with the windowed-sinc kernel whose transform is
//! `prod_a T(2 s_a w_a)` rather than with the sinc), the image factor an
//! anti-aliasing filter of the image (rather than the ideal low-pass).
//! Their kernels decay like Gaussians of std `s / (pi SIGMA)` (about 12.7
//! voxels or pixels), so a frame margin of a few of those, chosen from the
//! tolerance ([`frame_margin`]), keeps the copies' tails below it: a
//! pixel's value no longer depends on the image size beyond the tolerance.
//! On smooth data (no spectrum beyond 0.64 of the Nyquist frequency) the
//! window changes nothing.

use std::f64::consts::{PI, SQRT_2};

/// Where the taper is 1/2, in units of the band edge.
pub const X_C: f64 = 0.85;

/// Std of the Gaussian that smooths the taper's edge, in units of the band edge.
pub const SIGMA: f64 = 0.025;

/// Below this `|x|` the taper is 1 to within 6e-17 (the frame skips it).
pub const PASS: f64 = 0.64;

/// The taper `T(x)` (see the module docs), `x` in units of the band edge.
#[inline]
pub fn taper(x: f64) -> f64 {
    let a = x.abs();
    if a <= PASS {
        1.0
    } else if a > 1.0 {
        0.0
    } else {
        let k = 1.0 / (SQRT_2 * SIGMA);
        0.5 * (libm::erfc((a - X_C) * k) - libm::erfc((a + X_C) * k))
    }
}

/// The taper at the band edge, `T(1)`: the jump the window leaves at the
/// Nyquist box (9.9e-10).
pub fn edge_value() -> f64 {
    taper(1.0)
}

/// The band-edge window's error model: a bound on the relative error that
/// the neighbouring copies' tails put into the image when the frame's
/// period leaves `gap` world units between the image and the nearest copy
/// of the projected volume.
///
/// `scale` is the sample length of the window's kernel in world units
/// ([`window_scale`]). In units of it the 1D kernel is
/// `K(y) = sin(2 pi u_c y) / (pi y) exp(-2 pi^2 s^2 y^2)` with
/// `u_c = X_C / 2`, `s = SIGMA / 2` (cycles per sample), and the image of a
/// unit step at distance `G` from its edge deviates by
/// `|integral_G^inf K| <= exp(-2 pi^2 s^2 G^2) / (pi^2 u_c G)` (one
/// integration by parts). Copies along both image axes reach an image
/// corner, so the bound is doubled; the jump `T(1)` left at the band edge
/// adds the same step tail of an unwindowed sinc, `T(1) / (pi^2 u_c G)`.
pub fn band_edge_error(gap: f64, scale: f64) -> f64 {
    // Also a NaN gap: no margin, no bound.
    if gap.is_nan() || gap <= 0.0 {
        return 1.0;
    }
    let g = gap / scale;
    let s = SIGMA / 2.0;
    let uc = X_C / 2.0;
    let tail = (-2.0 * PI * PI * s * s * g * g).exp() / (PI * PI * uc * g);
    (2.0 * (tail + edge_value() / (PI * PI * uc * g))).min(1.0)
}

/// The world length one sample of the window's kernel spans: the largest
/// voxel spacing, combined with the pixel size when the image factor of
/// the window can act for some view (pixels coarser than
/// `PASS / |1/s|_2`: the slice can then reach past the image pass band).
/// The projected kernel is the volume factor's kernel convolved with the
/// image factor's, so their Gaussian envelopes add in quadrature.
pub fn window_scale(spacing: [f64; 3], pixel_size: f64) -> f64 {
    let s_max = spacing.iter().fold(0.0f64, |m, &s| m.max(s));
    let inv = spacing.iter().map(|s| 1.0 / (s * s)).sum::<f64>().sqrt();
    if pixel_size * inv <= PASS {
        s_max
    } else {
        (s_max * s_max + pixel_size * pixel_size).sqrt()
    }
}

/// The smallest band-edge tolerance a frame is sized for: below it the
/// jump `T(1)` left at the band edge, whose tail decays only like `1/G`,
/// would need margins of hundreds of samples. Plans refuse tolerances whose
/// band-edge share falls below it.
pub const MIN_TOLERANCE: f64 = 1e-11;

/// The share of a band tolerance spent on skipping the outermost slice
/// samples, where the window is below [`SKIP_SHARE`] times the tolerance
/// ([`skip_edge`]); the margin is sized for the rest.
pub const SKIP_SHARE: f64 = 0.01;

/// The smallest gap (world units) between the image and the nearest copy
/// of the projected volume for which [`band_edge_error`] is at most
/// `(1 - SKIP_SHARE) tolerance`. Grows like `sqrt(ln(1/tolerance))`: about
/// 27 samples of [`window_scale`] at 2e-3, 47 at 1e-5, 66 at 1e-8.
pub fn frame_margin(tolerance: f64, spacing: [f64; 3], pixel_size: f64) -> f64 {
    let scale = window_scale(spacing, pixel_size);
    let tol = (1.0 - SKIP_SHARE) * tolerance.clamp(MIN_TOLERANCE, 1.0);
    // The bound falls monotonically in the gap: bisect in samples.
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    while band_edge_error(hi * scale, scale) > tol && hi < 1e6 {
        lo = hi;
        hi *= 2.0;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if band_edge_error(mid * scale, scale) > tol {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi * scale
}

/// The band-edge coordinate beyond which the taper is below
/// `SKIP_SHARE tolerance`: slice samples with any `|x_a|` past it are
/// left out (their window factor is below that, so the image changes by
/// less), which saves the slice 8 % of its samples at the default
/// tolerance. 1 (nothing skipped) when the level is below `T(1)`.
pub fn skip_edge(tolerance: f64) -> f64 {
    let level = SKIP_SHARE * tolerance.clamp(MIN_TOLERANCE, 1.0);
    if level <= edge_value() {
        return 1.0;
    }
    // T falls monotonically on [X_C, 1]: bisect for T(x) = level.
    let (mut lo, mut hi) = (PASS, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if taper(mid) > level {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

/// The derivative of the taper on `(PASS, 1]` (for `x > 0`).
fn taper_slope(a: f64) -> f64 {
    let k = 1.0 / (SQRT_2 * SIGMA);
    let (p, q) = ((a - X_C) * k, (a + X_C) * k);
    -k / PI.sqrt() * ((-p * p).exp() - (-q * q).exp())
}

/// Intervals of the taper's table on `[PASS, 1]`.
const TABLE_STEPS: usize = 4096;

/// The taper and its slope (times the node spacing) at `TABLE_STEPS + 1`
/// nodes of `[PASS, 1]`, for cubic Hermite interpolation: the volume factor
/// is taken at half of a frame's slice samples, where two `erfc` per axis
/// cost the frame a fifth of its time.
static TABLE: std::sync::LazyLock<Vec<[f64; 2]>> = std::sync::LazyLock::new(|| {
    let h = (1.0 - PASS) / TABLE_STEPS as f64;
    (0..=TABLE_STEPS)
        .map(|i| {
            let x = PASS + i as f64 * h;
            [taper(x), taper_slope(x) * h]
        })
        .collect()
});

/// [`taper`] by cubic Hermite interpolation of a table: the error is at
/// most `h^4 / 384 max |T^(4)| = 5.5e-13` with `h = 0.36 / 4096` and
/// `max |T^(4)| = 1.38 / SIGMA^4` (the Gaussian's third derivative).
#[inline(always)]
pub fn taper_fast(x: f64) -> f64 {
    let a = x.abs();
    if a <= PASS {
        return 1.0;
    }
    if a > 1.0 {
        return 0.0;
    }
    let t = (a - PASS) * (TABLE_STEPS as f64 / (1.0 - PASS));
    let i = (t as usize).min(TABLE_STEPS - 1);
    let f = t - i as f64;
    let table = &*TABLE;
    let ([y0, d0], [y1, d1]) = (table[i], table[i + 1]);
    // The Hermite basis on [0, 1]; the slopes are already scaled by h.
    let f2 = f * f;
    let f3 = f2 * f;
    (2.0 * f3 - 3.0 * f2 + 1.0) * y0 + (f3 - 2.0 * f2 + f) * d0 + (3.0 * f2 - 2.0 * f3) * y1 + (f3 - f2) * d1
}

/// The volume factor `prod_a T(x_a)` of the window at grid coordinates `u`
/// (cells of the padded grid) with `inv_half[a] = 2 / M_a`: 1 when every
/// axis is inside the pass band.
#[inline(always)]
pub fn volume_factor(u: [f64; 3], inv_half: [f64; 3]) -> f64 {
    let x = [u[0] * inv_half[0], u[1] * inv_half[1], u[2] * inv_half[2]];
    let mut w = 1.0;
    for xa in x {
        if xa.abs() > PASS {
            w *= taper_fast(xa);
        }
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_matches_the_taper() {
        // Bound 6e-13: the Hermite bound, 5.5e-13, and the erfc's rounding.
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = 0.6 + 0.42 * i as f64 / 200_000.0;
            worst = worst
                .max((taper_fast(x) - taper(x)).abs())
                .max((taper_fast(-x) - taper(-x)).abs());
        }
        println!("taper table: max error {worst:.1e} (bound 6e-13)");
        assert!(worst < 6e-13, "{worst:e}");
        // The slope against a central difference of the taper.
        for x in [0.7, 0.8, 0.85, 0.9, 0.97] {
            let h = 1e-6;
            let fd = (taper(x + h) - taper(x - h)) / (2.0 * h);
            assert!((taper_slope(x) - fd).abs() < 1e-6 * fd.abs().max(1.0), "{x}");
        }
    }

    #[test]
    fn taper_shape() {
        // 1 in the pass band, 1/2 at X_C, tiny at the edge, monotone between.
        assert_eq!(taper(0.0), 1.0);
        assert_eq!(taper(PASS), 1.0);
        let just_above = taper(PASS + 1e-9);
        assert!((1.0 - just_above).abs() < 6e-17, "{just_above}");
        assert!((taper(X_C) - 0.5).abs() < 1e-15);
        let e = edge_value();
        assert!(e > 9.8e-10 && e < 9.9e-10, "{e:e}");
        let mut prev = 1.0;
        for i in 0..=1000 {
            let x = PASS + (1.0 - PASS) * i as f64 / 1000.0;
            let t = taper(x);
            assert!(t <= prev && t >= 0.0);
            prev = t;
        }
        assert_eq!(taper(1.0 + 1e-12), 0.0);
        assert_eq!(taper(-0.9), taper(0.9));
    }

    #[test]
    fn skip_edge_leaves_out_only_what_the_share_allows() {
        for tol in [2e-3, 1e-5, 1e-8] {
            let x = skip_edge(tol);
            println!(
                "tolerance {tol:e}: samples beyond {x:.4} of the band edge skipped, T there {:.2e}",
                taper(x)
            );
            // Either nothing is skipped, or only where the taper is below the level.
            assert!(x == 1.0 || (taper(x) <= SKIP_SHARE * tol * (1.0 + 1e-9) && x > X_C && x < 1.0));
        }
        assert_eq!(skip_edge(1e-12), 1.0);
    }

    #[test]
    fn margin_meets_its_bound_and_grows_slowly() {
        let s = [1.0, 1.0, 1.0];
        let mut prev = 0.0;
        for tol in [1e-2, 2e-3, 1e-5, 1e-8, 1e-11, 1e-12] {
            let g = frame_margin(tol, s, 0.3);
            let e = band_edge_error(g, window_scale(s, 0.3));
            println!("tolerance {tol:e}: margin {g:.1} samples, bound {e:.2e}");
            assert!(e <= tol.max(MIN_TOLERANCE) * (1.0 + 1e-9) && g >= prev);
            prev = g;
        }
    }
}
