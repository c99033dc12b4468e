//! Interpolation kernels for resampling the oversampled spectrum.
//!
//! A kernel `phi(u)` is separable (applied per axis) and measured in cells of
//! the oversampled frequency grid. Interpolating the spectrum with `phi`
//! multiplies the volume by `phi_hat(x)` (the kernel's Fourier transform at
//! the sample's position, in units of the padded grid length) and folds in
//! aliased copies weighted by `phi_hat(x + p)`, `p != 0`. Preprocessing
//! divides the volume by `phi_hat` per axis (deapodization), so only the
//! aliases remain; their size is the kernel's error, see [`Kernel::predicted_error`].

use std::fmt;
use std::str::FromStr;

/// The interpolation kernel used to sample the spectrum on the slice plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kernel {
    /// Nearest neighbour (a box of one cell): the crudest FVR.
    Nearest,
    /// Linear per axis (trilinear in 3D): classic FVR, error about 5e-2 at sigma = 2.
    Trilinear,
    /// Keys cubic convolution (a = -1/2), four taps per axis.
    KeysCubic,
    /// The "exponential of semicircle" kernel of NUFFT libraries,
    /// `exp(beta (sqrt(1 - (2u/w)^2) - 1))` on `|u| <= w/2`: error falls like
    /// `exp(-pi w sqrt(1 - 1/sigma))`.
    ExpSemicircle {
        /// Taps per axis (support width in grid cells), 2..=16.
        width: usize,
        /// Shape parameter; [`Kernel::exp_semicircle`] picks the usual one.
        beta: f64,
    },
}

/// Largest supported kernel width (taps per axis).
pub const MAX_WIDTH: usize = 16;

impl Kernel {
    /// The exponential-of-semicircle kernel of `width` taps with the shape
    /// parameter tuned for oversampling `sigma` (as in FINUFFT:
    /// `beta = 0.97 pi w (1 - 1/(2 sigma))`, about `2.30 w` at sigma = 2).
    pub fn exp_semicircle(width: usize, sigma: f64) -> Self {
        let beta = 0.97 * std::f64::consts::PI * width as f64 * (1.0 - 0.5 / sigma);
        Kernel::ExpSemicircle { width, beta }
    }

    /// Taps per axis.
    pub fn width(&self) -> usize {
        match *self {
            Kernel::Nearest => 1,
            Kernel::Trilinear => 2,
            Kernel::KeysCubic => 4,
            Kernel::ExpSemicircle { width, .. } => width,
        }
    }

    /// First tap of the stencil around the (continuous) grid coordinate `u`:
    /// the taps are `first_tap(u) .. first_tap(u) + width`.
    #[inline(always)]
    pub fn first_tap(&self, u: f64) -> i64 {
        ceil_to_i64(u - self.width() as f64 / 2.0)
    }

    /// `phi(u)`, zero outside `|u| <= w/2`.
    #[inline]
    pub fn eval(&self, u: f64) -> f64 {
        let a = u.abs();
        match *self {
            Kernel::Nearest => {
                if a < 0.5 || u == 0.5 {
                    1.0
                } else {
                    0.0
                }
            }
            Kernel::Trilinear => (1.0 - a).max(0.0),
            Kernel::KeysCubic => {
                if a < 1.0 {
                    (1.5 * a - 2.5) * a * a + 1.0
                } else if a < 2.0 {
                    ((-0.5 * a + 2.5) * a - 4.0) * a + 2.0
                } else {
                    0.0
                }
            }
            Kernel::ExpSemicircle { width, beta } => {
                let z = 2.0 * u / width as f64;
                let s = 1.0 - z * z;
                if s < 0.0 {
                    0.0
                } else {
                    (beta * (s.sqrt() - 1.0)).exp()
                }
            }
        }
    }

    /// `phi'(u)` (one-sided at the kinks), used for depth cueing.
    pub fn derivative(&self, u: f64) -> f64 {
        let a = u.abs();
        let sign = if u < 0.0 { -1.0 } else { 1.0 };
        match *self {
            Kernel::Nearest => 0.0,
            Kernel::Trilinear => {
                if a < 1.0 {
                    -sign
                } else {
                    0.0
                }
            }
            Kernel::KeysCubic => {
                let d = if a < 1.0 {
                    (4.5 * a - 5.0) * a
                } else if a < 2.0 {
                    (-1.5 * a + 5.0) * a - 4.0
                } else {
                    0.0
                };
                sign * d
            }
            Kernel::ExpSemicircle { width, beta } => {
                let w = width as f64;
                let z = 2.0 * u / w;
                let s = 1.0 - z * z;
                if s <= 0.0 {
                    0.0
                } else {
                    let r = s.sqrt();
                    self.eval(u) * beta * (-z / r) * (2.0 / w)
                }
            }
        }
    }

    /// The kernel's Fourier transform `phi_hat(t) = integral phi(u) exp(-2 pi i u t) du`
    /// (real and even), in closed form for nearest and linear, by
    /// Gauss-Legendre quadrature on the kernel's smooth pieces otherwise
    /// (accurate to about 1e-15).
    pub fn transform(&self, t: f64) -> f64 {
        use std::f64::consts::PI;
        let sinc = |x: f64| {
            if x.abs() < 1e-12 {
                1.0
            } else {
                (PI * x).sin() / (PI * x)
            }
        };
        match *self {
            Kernel::Nearest => sinc(t),
            Kernel::Trilinear => sinc(t).powi(2),
            Kernel::KeysCubic => {
                // Smooth on [0,1] and [1,2]; even, so 2 * integral over [0, 2].
                2.0 * (gauss_legendre(
                    |u| self.eval(u) * (2.0 * PI * u * t).cos(),
                    0.0,
                    1.0,
                    4 + (2.0 * t.abs()).ceil() as usize,
                ) + gauss_legendre(
                    |u| self.eval(u) * (2.0 * PI * u * t).cos(),
                    1.0,
                    2.0,
                    4 + (2.0 * t.abs()).ceil() as usize,
                ))
            }
            Kernel::ExpSemicircle { width, .. } => {
                // Even: 2 * integral over [0, w/2]. The square-root edge is
                // resolved by substituting u = (w/2) sin(theta), which makes the
                // integrand smooth.
                let h = width as f64 / 2.0;
                2.0 * gauss_legendre(
                    |th| {
                        let u = h * th.sin();
                        self.eval(u) * (2.0 * PI * u * t).cos() * h * th.cos()
                    },
                    0.0,
                    PI / 2.0,
                    4 + width + (width as f64 * t.abs()).ceil() as usize,
                )
            }
        }
    }

    /// The predicted relative error of interpolating at oversampling `sigma`,
    /// from the aliasing model: the RMS over the volume's extent
    /// `|t| <= 1/(2 sigma)` of `sqrt(sum_{p != 0} phi_hat(t+p)^2) / phi_hat(t)`
    /// per axis, times `sqrt(3)` for three axes. Measured errors against the
    /// exact DTFT slice sit below this figure (see the accuracy tests).
    pub fn predicted_error(&self, sigma: f64) -> f64 {
        let tmax = 0.5 / sigma;
        let n = 24;
        let mut acc = 0.0;
        for s in 0..=n {
            let t = tmax * s as f64 / n as f64;
            let main = self.transform(t);
            let mut alias = 0.0;
            for p in 1..=4 {
                let a = self.transform(t + p as f64);
                let b = self.transform(t - p as f64);
                alias += a * a + b * b;
            }
            let r = alias.sqrt() / main.abs().max(1e-300);
            acc += r * r;
        }
        (acc / (n + 1) as f64).sqrt() * 3f64.sqrt()
    }

    /// The kernel's family, its shape parameter dropped: its short name is
    /// `choice().to_string()` (`trilinear`, `es4`, ...).
    pub fn choice(&self) -> KernelChoice {
        match *self {
            Kernel::Nearest => KernelChoice::Nearest,
            Kernel::Trilinear => KernelChoice::Trilinear,
            Kernel::KeysCubic => KernelChoice::KeysCubic,
            Kernel::ExpSemicircle { width, .. } => KernelChoice::ExpSemicircle(width),
        }
    }

    /// The kernel's name and parameters, for reports.
    pub fn describe(&self) -> String {
        match *self {
            Kernel::Nearest => "nearest".into(),
            Kernel::Trilinear => "trilinear".into(),
            Kernel::KeysCubic => "keys-cubic".into(),
            Kernel::ExpSemicircle { width, beta } => format!("exp-semicircle(w={width}, beta={beta:.2})"),
        }
    }
}

/// Gauss-Legendre quadrature of `f` over `[a, b]`, split into `pieces` equal
/// panels of 16 nodes each.
fn gauss_legendre(f: impl Fn(f64) -> f64, a: f64, b: f64, pieces: usize) -> f64 {
    // 16-point nodes/weights on [-1, 1] (positive half; symmetric).
    const X: [f64; 8] = [
        0.095_012_509_837_637_44,
        0.281_603_550_779_258_9,
        0.458_016_777_657_227_4,
        0.617_876_244_402_643_7,
        0.755_404_408_355_003,
        0.865_631_202_387_831_8,
        0.944_575_023_073_232_6,
        0.989_400_934_991_649_9,
    ];
    const W: [f64; 8] = [
        0.189_450_610_455_068_5,
        0.182_603_415_044_923_6,
        0.169_156_519_395_002_5,
        0.149_595_988_816_576_7,
        0.124_628_971_255_533_9,
        0.095_158_511_682_492_78,
        0.062_253_523_938_647_89,
        0.027_152_459_411_754_09,
    ];
    let h = (b - a) / pieces as f64;
    let mut sum = 0.0;
    for p in 0..pieces {
        let lo = a + p as f64 * h;
        let mid = lo + h / 2.0;
        let half = h / 2.0;
        for (x, w) in X.iter().zip(W.iter()) {
            sum += w * (f(mid - half * x) + f(mid + half * x)) * half;
        }
    }
    sum
}

/// A kernel name as the CLI spells it: `nearest`, `trilinear`, `cubic`, `es4`..`es16`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelChoice {
    /// [`Kernel::Nearest`].
    Nearest,
    /// [`Kernel::Trilinear`].
    Trilinear,
    /// [`Kernel::KeysCubic`].
    KeysCubic,
    /// [`Kernel::ExpSemicircle`] with this many taps; beta follows sigma.
    ExpSemicircle(usize),
}

impl KernelChoice {
    /// The kernel at oversampling `sigma`.
    pub fn at(self, sigma: f64) -> Kernel {
        match self {
            KernelChoice::Nearest => Kernel::Nearest,
            KernelChoice::Trilinear => Kernel::Trilinear,
            KernelChoice::KeysCubic => Kernel::KeysCubic,
            KernelChoice::ExpSemicircle(w) => Kernel::exp_semicircle(w, sigma),
        }
    }
}

impl fmt::Display for KernelChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            KernelChoice::Nearest => write!(f, "nearest"),
            KernelChoice::Trilinear => write!(f, "trilinear"),
            KernelChoice::KeysCubic => write!(f, "cubic"),
            KernelChoice::ExpSemicircle(w) => write!(f, "es{w}"),
        }
    }
}

/// An unknown kernel name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown kernel '{0}': expected nearest, trilinear, cubic, or es2..es16 (exponential of semicircle with that many taps)")]
pub struct ParseKernelError(pub String);

impl FromStr for KernelChoice {
    type Err = ParseKernelError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let l = s.trim().to_ascii_lowercase();
        match l.as_str() {
            "nearest" => Ok(KernelChoice::Nearest),
            "trilinear" | "linear" => Ok(KernelChoice::Trilinear),
            "cubic" | "keys" | "keys-cubic" => Ok(KernelChoice::KeysCubic),
            _ => {
                let w = l
                    .strip_prefix("es")
                    .or_else(|| l.strip_prefix("exp-semicircle"))
                    .map(|r| r.trim_start_matches(['-', '=', ':']))
                    .and_then(|r| r.parse::<usize>().ok());
                match w {
                    Some(w) if (2..=MAX_WIDTH).contains(&w) => Ok(KernelChoice::ExpSemicircle(w)),
                    _ => Err(ParseKernelError(s.to_string())),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table's derivative weights against central differences of its
    /// own weights (consistency) and against `Kernel::derivative` for the
    /// piecewise-polynomial kernels (exact fits).
    #[test]
    fn table_derivatives_match_the_kernel() {
        fn check<const W: usize>(kernel: Kernel) -> f64 {
            let table = KernelTable::new(kernel, 2.0);
            let mut worst = 0.0f64;
            for i in 0..400 {
                let u = -3.0 + 6.0 * (i as f64 + 0.37) / 400.0;
                let (q, _, d) = table.weights_and_derivatives::<W>(u);
                let h = 1e-6;
                let (qp, wp) = table.weights::<W>(u + h);
                let (qm, wm) = table.weights::<W>(u - h);
                for t in 0..W {
                    if qp == q && qm == q {
                        worst = worst.max((d[t] - (wp[t] - wm[t]) / (2.0 * h)).abs());
                    }
                    if !matches!(kernel, Kernel::ExpSemicircle { .. }) {
                        let exact = kernel.derivative(u - (q + t as i64) as f64);
                        worst = worst.max((d[t] - exact).abs());
                    }
                }
            }
            worst
        }
        let e_lin = check::<2>(Kernel::Trilinear);
        let e_cub = check::<4>(Kernel::KeysCubic);
        let e_es6 = check::<6>(Kernel::exp_semicircle(6, 2.0));
        println!("derivative weights: trilinear {e_lin:.1e}, cubic {e_cub:.1e}, es6 (vs differences) {e_es6:.1e}");
        assert!(e_lin < 1e-8 && e_cub < 1e-8 && e_es6 < 1e-6);
    }

    /// Brute-force transform by a fine midpoint rule, an independent reference.
    fn brute_transform(k: &Kernel, t: f64) -> f64 {
        let h = k.width() as f64 / 2.0;
        let n = 400_000;
        let du = 2.0 * h / n as f64;
        (0..n)
            .map(|i| {
                let u = -h + (i as f64 + 0.5) * du;
                k.eval(u) * (2.0 * std::f64::consts::PI * u * t).cos() * du
            })
            .sum()
    }

    #[test]
    fn transforms_match_brute_force() {
        for k in [
            Kernel::Trilinear,
            Kernel::KeysCubic,
            Kernel::exp_semicircle(6, 2.0),
            Kernel::exp_semicircle(8, 2.0),
        ] {
            for t in [0.0, 0.1, 0.25, 0.7, 1.3] {
                let a = k.transform(t);
                let b = brute_transform(&k, t);
                // Midpoint rule with 4e5 panels: error ~1e-10 of phi_hat(0).
                assert!((a - b).abs() < 1e-8, "{k:?} t={t}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn derivative_matches_finite_difference() {
        for k in [Kernel::Trilinear, Kernel::KeysCubic, Kernel::exp_semicircle(6, 2.0)] {
            for u in [-1.7, -0.6, 0.3, 0.9, 1.4] {
                let h = 1e-6;
                let fd = (k.eval(u + h) - k.eval(u - h)) / (2.0 * h);
                assert!((k.derivative(u) - fd).abs() < 1e-6, "{k:?} u={u}");
            }
        }
    }

    #[test]
    fn interpolating_kernels_partition_unity() {
        for k in [Kernel::Nearest, Kernel::Trilinear, Kernel::KeysCubic] {
            for u in [0.0, 0.2, 0.5, 0.77] {
                let q0 = k.first_tap(u);
                let s: f64 = (0..k.width() as i64).map(|t| k.eval(u - (q0 + t) as f64)).sum();
                assert!((s - 1.0).abs() < 1e-12, "{k:?} at {u}: sum {s}");
            }
        }
    }

    #[test]
    fn error_model_falls_with_width() {
        let e4 = Kernel::exp_semicircle(4, 2.0).predicted_error(2.0);
        let e6 = Kernel::exp_semicircle(6, 2.0).predicted_error(2.0);
        let e8 = Kernel::exp_semicircle(8, 2.0).predicted_error(2.0);
        let tri = Kernel::Trilinear.predicted_error(2.0);
        println!("predicted: trilinear {tri:.2e} es4 {e4:.2e} es6 {e6:.2e} es8 {e8:.2e}");
        assert!(tri > 1e-2 && tri < 0.3);
        assert!(e4 > e6 && e6 > e8);
        assert!(e6 < 1e-4 && e8 < 1e-6);
    }

    #[test]
    fn parses_names() {
        assert_eq!("es6".parse::<KernelChoice>(), Ok(KernelChoice::ExpSemicircle(6)));
        assert_eq!("trilinear".parse::<KernelChoice>(), Ok(KernelChoice::Trilinear));
        assert!("es1".parse::<KernelChoice>().is_err());
        assert!("gauss".parse::<KernelChoice>().is_err());
    }
}

/// How much of a depth-cued sample the kernel derivative's error can
/// reach, relative to the value's: the cue's derivative term is
/// `C / (2 pi D)` times the derivative along the view in world frequency,
/// `s M` per grid cell, so its weight is `C sigma n s / (2 pi D) <= sigma /
/// (2 pi sqrt 3)`, 0.18 at sigma 2 and full cue `C = 1`; 0.2 covers it.
pub const DERIVATIVE_WEIGHT: f64 = 0.2;

/// Highest polynomial degree a [`KernelTable`] uses.
pub const MAX_DEGREE: usize = 20;

/// Fast kernel weights: for each tap, `phi` as a polynomial in the
/// sample's fractional position, fitted once at Chebyshev nodes, so a
/// frame evaluates `W` weights per axis by Horner's rule instead of `W`
/// exponentials and square roots.
///
/// Tap `t` of the stencil starting at `q0 = first_tap(u)` has distance
/// `d = u - q0 - t`, and `x = u - q0 - (w/2 - 1)` lies in `(0, 1]`; each
/// tap's weight is smooth in `x` there (the kernel's kinks sit at the ends),
/// so a low-degree polynomial in `z = 2x - 1` reproduces it to near machine
/// precision.
#[derive(Debug, Clone, PartialEq)]
pub struct KernelTable {
    kernel: Kernel,
    degree: usize,
    /// `coeffs[d * width + t]`: coefficient of `z^d` for tap `t`.
    coeffs: Vec<f64>,
    /// Largest fitting error seen on a fine check grid.
    fit_error: f64,
    /// The relative error the fit puts into a sample of white data.
    sample_error: f64,
    /// The same for the taps' derivatives, against the analytic derivative.
    derivative_error: f64,
}

impl KernelTable {
    /// Fits the kernel's taps, raising the degree until the error the fit
    /// puts into a sample ([`KernelTable::sample_error`]) is below a
    /// twentieth of the kernel's own error at the oversampling `sigma` the
    /// spectrum uses (and at most 1e-14 for the piecewise-polynomial
    /// kernels, which are fitted exactly), or [`MAX_DEGREE`] is reached. The
    /// exponential of semicircle has a square-root edge of height
    /// `exp(-beta)`, which is what limits its fit; the sample error is what
    /// the plan's error model adds for it.
    pub fn new(kernel: Kernel, sigma: f64) -> Self {
        let w = kernel.width();
        let target = match kernel {
            Kernel::ExpSemicircle { .. } => (5e-2 * kernel.predicted_error(sigma)).max(1e-14),
            _ => 1e-14,
        };
        let mut best: Option<KernelTable> = None;
        for degree in 1..=MAX_DEGREE {
            let table = Self::fit(kernel, degree);
            // Values only: the derivative's fit converges slowly at the
            // square-root edge (es4 needs degree 19 for a fifth of its
            // error), so the depth cue's share is a term of the error model.
            let good = table.sample_error < target;
            if best.as_ref().is_none_or(|b| table.sample_error < b.sample_error) {
                best = Some(table);
            }
            if good || (w <= 2 && degree >= 1 && matches!(kernel, Kernel::Nearest | Kernel::Trilinear)) {
                break;
            }
        }
        best.expect("at least one degree is tried")
    }

    fn fit(kernel: Kernel, degree: usize) -> Self {
        use std::f64::consts::PI;
        let w = kernel.width();
        let half = w as f64 / 2.0 - 1.0;
        let n = degree + 1;
        // Chebyshev nodes in z, the tap's weight there, then the monomial
        // coefficients of the interpolating polynomial (solve the small
        // Vandermonde system; n <= 21, nodes well spread).
        let nodes: Vec<f64> = (0..n).map(|i| (PI * (i as f64 + 0.5) / n as f64).cos()).collect();
        let mut coeffs = vec![0.0; n * w];
        for t in 0..w {
            let values: Vec<f64> = nodes
                .iter()
                .map(|&z| {
                    let x = (z + 1.0) / 2.0;
                    kernel.eval(x + half - t as f64)
                })
                .collect();
            let c = solve_vandermonde(&nodes, &values);
            for (d, cd) in c.iter().enumerate() {
                coeffs[d * w + t] = *cd;
            }
        }
        let mut table = Self {
            kernel,
            degree,
            coeffs,
            fit_error: 0.0,
            sample_error: 0.0,
            derivative_error: 0.0,
        };
        let (mut err, mut sq_err, mut sq_w) = (0.0f64, 0.0f64, 0.0f64);
        let (mut abs_derr, mut abs_d) = (0.0f64, 0.0f64);
        let mut ws = [0.0f64; MAX_WIDTH];
        let mut ds = [0.0f64; MAX_WIDTH];
        for i in 1..=997 {
            let x = i as f64 / 997.0;
            table.eval_into(2.0 * x - 1.0, &mut ws[..w]);
            table.eval_derivative_into(2.0 * x - 1.0, &mut ds[..w]);
            for (t, (&wt, &dt)) in ws[..w].iter().zip(&ds[..w]).enumerate() {
                let exact = kernel.eval(x + half - t as f64);
                err = err.max((wt - exact).abs());
                sq_err += (wt - exact).powi(2);
                sq_w += exact * exact;
                let d_exact = kernel.derivative(x + half - t as f64);
                abs_derr += (dt - d_exact).abs();
                abs_d += d_exact.abs();
            }
        }
        table.fit_error = err;
        // The analytic derivative is unbounded at the square-root edge (its
        // square does not integrate), so the mean absolute error relative to
        // the mean absolute derivative, times sqrt(3) for three axes.
        table.derivative_error = 3f64.sqrt() * abs_derr / abs_d.max(1e-300);
        // A weight error e_t on one axis changes a sample of white data by
        // sqrt(sum_t e_t^2) against its sqrt(sum_t phi_t^2) (the other axes'
        // weights scale both alike); three axes add in quadrature. RMS over
        // the stencil position.
        table.sample_error = (3.0 * sq_err / sq_w.max(1e-300)).sqrt();
        table
    }

    /// The derivatives with respect to `u` of the tap polynomials at `z`.
    fn eval_derivative_into(&self, z: f64, out: &mut [f64]) {
        let w = self.kernel.width();
        for (t, o) in out.iter_mut().enumerate() {
            let mut acc = 0.0;
            for d in (1..=self.degree).rev() {
                acc = acc * z + d as f64 * self.coeffs[d * w + t];
            }
            // dz/du = 2.
            *o = 2.0 * acc;
        }
    }

    fn eval_into(&self, z: f64, out: &mut [f64]) {
        let w = self.kernel.width();
        for (t, o) in out.iter_mut().enumerate() {
            let mut acc = self.coeffs[self.degree * w + t];
            for d in (0..self.degree).rev() {
                acc = acc * z + self.coeffs[d * w + t];
            }
            *o = acc;
        }
    }

    /// The kernel this table evaluates.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }
    /// Polynomial degree used.
    pub fn degree(&self) -> usize {
        self.degree
    }
    /// Largest absolute fitting error found when the table was built.
    pub fn fit_error(&self) -> f64 {
        self.fit_error
    }
    /// The relative error the fit puts into a sample of white data: the
    /// taps' RMS weight error over their RMS weight, over the stencil
    /// position, for three axes (before the deapodization's gain).
    pub fn sample_error(&self) -> f64 {
        self.sample_error
    }
    /// [`KernelTable::sample_error`] for the taps' derivatives (the depth
    /// cue's), against [`Kernel::derivative`]: the mean absolute error of
    /// the fitted polynomials' derivatives relative to the mean absolute
    /// derivative, times `sqrt(3)`.
    /// Near the exponential of semicircle's square-root edge the analytic
    /// derivative has a singularity of height `exp(-beta)`, which a
    /// polynomial follows worse than the kernel itself.
    pub fn derivative_error(&self) -> f64 {
        self.derivative_error
    }

    /// The first tap and the `W` weights around grid coordinate `u`.
    ///
    /// # Panics
    /// If `W` is not the kernel's width (debug builds).
    #[inline(always)]
    pub fn weights<const W: usize>(&self, u: f64) -> (i64, [f64; W]) {
        debug_assert_eq!(W, self.kernel.width());
        let q0 = ceil_to_i64(u - W as f64 / 2.0);
        let x = u - q0 as f64 - (W as f64 / 2.0 - 1.0);
        let z = 2.0 * x - 1.0;
        let mut out = [0.0; W];
        let c = &self.coeffs[..(self.degree + 1) * W];
        out.copy_from_slice(&c[self.degree * W..(self.degree + 1) * W]);
        for d in (0..self.degree).rev() {
            let row = &c[d * W..(d + 1) * W];
            for (o, &cd) in out.iter_mut().zip(row) {
                *o = *o * z + cd;
            }
        }
        (q0, out)
    }
}

impl KernelTable {
    /// The first tap, the `W` weights around `u` and their derivatives with
    /// respect to `u` (the derivative of the fitted polynomial).
    ///
    /// # Panics
    /// If `W` is not the kernel's width (debug builds).
    #[inline(always)]
    pub fn weights_and_derivatives<const W: usize>(&self, u: f64) -> (i64, [f64; W], [f64; W]) {
        debug_assert_eq!(W, self.kernel.width());
        let q0 = ceil_to_i64(u - W as f64 / 2.0);
        let x = u - q0 as f64 - (W as f64 / 2.0 - 1.0);
        let z = 2.0 * x - 1.0;
        let mut p = [0.0; W];
        let mut dp = [0.0; W];
        let c = &self.coeffs[..(self.degree + 1) * W];
        p.copy_from_slice(&c[self.degree * W..(self.degree + 1) * W]);
        for d in (0..self.degree).rev() {
            let row = &c[d * W..(d + 1) * W];
            for ((o, dv), &cd) in p.iter_mut().zip(dp.iter_mut()).zip(row) {
                *dv = *dv * z + *o;
                *o = *o * z + cd;
            }
        }
        // dz/du = 2.
        (q0, p, dp.map(|v| 2.0 * v))
    }
}

/// `ceil(x)` as an integer without a libm call (baseline x86-64 has no
/// rounding instruction, and this runs three times per slice sample).
/// Valid for `|x| < 2^62`.
#[inline(always)]
pub fn ceil_to_i64(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) < x {
        t + 1
    } else {
        t
    }
}

/// Solves `sum_d c_d z_i^d = v_i` by Gaussian elimination with partial pivoting.
fn solve_vandermonde(z: &[f64], v: &[f64]) -> Vec<f64> {
    let n = z.len();
    let mut a: Vec<Vec<f64>> = z
        .iter()
        .zip(v)
        .map(|(&zi, &vi)| {
            let mut row: Vec<f64> = (0..n).map(|d| zi.powi(d as i32)).collect();
            row.push(vi);
            row
        })
        .collect();
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, piv);
        let p = a[col][col];
        if p == 0.0 {
            continue;
        }
        let pivot_row = a[col].clone();
        for row in a.iter_mut().skip(col + 1) {
            let f = row[col] / p;
            if f != 0.0 {
                for (x, &pv) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *x -= f * pv;
                }
            }
        }
    }
    let mut c = vec![0.0; n];
    for row in (0..n).rev() {
        let mut s = a[row][n];
        for k in row + 1..n {
            s -= a[row][k] * c[k];
        }
        c[row] = if a[row][row] != 0.0 { s / a[row][row] } else { 0.0 };
    }
    c
}

#[cfg(test)]
mod table_tests {
    use super::*;

    #[test]
    fn tables_reproduce_the_kernels() {
        for k in [
            Kernel::Nearest,
            Kernel::Trilinear,
            Kernel::KeysCubic,
            Kernel::exp_semicircle(4, 2.0),
            Kernel::exp_semicircle(6, 2.0),
            Kernel::exp_semicircle(8, 2.0),
            Kernel::exp_semicircle(12, 2.0),
        ] {
            let t = KernelTable::new(k, 2.0);
            println!(
                "{}: degree {} fit error {:.2e}",
                k.describe(),
                t.degree(),
                t.fit_error()
            );
            // Far below the kernel's own aliasing error.
            let bound = (5e-2 * k.predicted_error(2.0)).max(1e-14);
            assert!(t.sample_error() < bound, "{k:?}: {} >= {bound}", t.sample_error());
        }
    }

    /// The derivative tables against the analytic derivative
    /// (`Kernel::derivative`): the depth cue's share of the error model
    /// (`plan::rounding_terms`) is the cue times [`DERIVATIVE_WEIGHT`] times
    /// the table's derivative error; that figure, recomputed here on other
    /// positions, must agree with the table's to a factor 1.5, and the
    /// maximum error is printed beside it.
    #[test]
    fn derivative_tables_match_the_analytic_derivative() {
        for (w, sigma) in [(4, 2.0), (6, 2.0), (8, 2.0), (6, 1.25), (8, 4.0), (12, 2.0)] {
            let k = Kernel::exp_semicircle(w, sigma);
            let t = KernelTable::new(k, sigma);
            let mut worst = 0.0f64;
            let (mut abs_err, mut abs_ref) = (0.0f64, 0.0f64);
            for i in 0..2000 {
                let u = -3.0 + 6.0 * (i as f64 + 0.37) / 2000.0;
                let (q, _, d) = match w {
                    4 => {
                        let (q, a, b) = t.weights_and_derivatives::<4>(u);
                        (q, a.to_vec(), b.to_vec())
                    }
                    6 => {
                        let (q, a, b) = t.weights_and_derivatives::<6>(u);
                        (q, a.to_vec(), b.to_vec())
                    }
                    8 => {
                        let (q, a, b) = t.weights_and_derivatives::<8>(u);
                        (q, a.to_vec(), b.to_vec())
                    }
                    _ => {
                        let (q, a, b) = t.weights_and_derivatives::<12>(u);
                        (q, a.to_vec(), b.to_vec())
                    }
                };
                for (tap, dv) in d.iter().enumerate() {
                    let exact = k.derivative(u - (q + tap as i64) as f64);
                    worst = worst.max((dv - exact).abs());
                    abs_err += (dv - exact).abs();
                    abs_ref += exact.abs();
                }
            }
            let aliasing = k.predicted_error(sigma);
            println!(
                "es{w} sigma {sigma}: degree {}, derivative sample error {:.2e} (kernel error {aliasing:.2e}), max abs {worst:.2e} (peak |phi'| {:.2})",
                t.degree(),
                t.derivative_error(),
                (0..1000).map(|i| k.derivative(i as f64 * w as f64 / 2000.0).abs()).fold(0.0, f64::max)
            );
            // The figure the error model uses, recomputed here on other
            // positions (the test's own mean absolute tap error relative to
            // the mean absolute derivative, three axes), must agree with the
            // table's.
            let own = 3f64.sqrt() * abs_err / abs_ref;
            println!("    recomputed on 2000 positions: {own:.2e}");
            assert!(
                own < 1.5 * t.derivative_error() && own > t.derivative_error() / 1.5,
                "{own:e}"
            );
        }
    }

    /// Each table is fitted for its own oversampling: at sigma 4 the
    /// kernels' aliasing is far below sigma 2's, and so is the fit error
    /// wherever the polynomial degree can reach it; where it cannot, the
    /// fit error is what the error model adds.
    #[test]
    fn tables_follow_their_own_sigma() {
        for (w, sigma) in [(6, 4.0), (8, 4.0), (6, 1.25), (12, 1.25), (8, 1.5)] {
            let k = Kernel::exp_semicircle(w, sigma);
            let t = KernelTable::new(k, sigma);
            let aliasing = k.predicted_error(sigma);
            let at_two = KernelTable::new(k, 2.0).sample_error();
            println!(
                "es{w} sigma {sigma}: degree {} sample error {:.2e}, max weight error {:.2e} (kernel error {aliasing:.2e}; fitted for sigma 2: {at_two:.2e})",
                t.degree(),
                t.sample_error(),
                t.fit_error()
            );
            // Reaches its target (a twentieth of its own aliasing error), or
            // the highest degree; above sigma 2 that is finer than the
            // sigma-2 fit.
            assert!(t.sample_error() < 5e-2 * aliasing || t.degree() == MAX_DEGREE);
            if sigma > 2.0 {
                assert!(t.sample_error() <= at_two);
            }
        }
        // The case: es8 at sigma 4 predicts 7e-9; a sigma-2 target
        // stopped at 1.9e-6.
        let k = Kernel::exp_semicircle(8, 4.0);
        let t = KernelTable::new(k, 4.0);
        assert!(
            t.sample_error() < 5e-2 * k.predicted_error(4.0),
            "{:e}",
            t.sample_error()
        );
    }
}
