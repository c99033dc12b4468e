//! The render plan: which kernel, oversampling and precision a scene needs.
//!
//! ## Error model
//! Interpolating the oversampled spectrum with a kernel leaves, after
//! deapodization, only the aliased copies of the volume weighted by the
//! kernel's transform outside its main lobe. [`Kernel::predicted_error`]
//! evaluates that: the RMS over the volume's extent `|t| <= 1/(2 sigma)` of
//! `sqrt(sum_{p != 0} phi_hat(t + p)^2) / phi_hat(t)`, times `sqrt(3)` for
//! three axes. It is the relative RMSE for a volume with a flat spectrum
//! (white noise, the worst case); smooth data measure lower (see the
//! accuracy tests and docs/ACCURACY.md). At sigma = 2 the
//! exponential-of-semicircle kernel gains about a decade per tap:
//! w = 4: 1.3e-3, w = 6: 1.2e-5, w = 8: 2e-7; trilinear is 8.8e-2.
//!
//! The other terms ([`ErrorTerms`]), each a bound for its worst case:
//! * **band edge**: the band-edge window's tails from the frame's
//!   neighbouring copies ([`crate::window::band_edge_error`]); not a
//!   property of the spectrum but of the frame margin, which every renderer
//!   sizes for the share of the tolerance the plan leaves it
//!   ([`RenderPlan::band_error`], carried by the spectrum as its band
//!   tolerance);
//! * **float**: rounding in the stored spectrum, its FFT and the frame.
//!   The stored values are the spectrum of the *deapodized* volume, so
//!   their rounding is multiplied by the deapodization's RMS gain over the
//!   volume ([`deapodization_gain`]), and by the roundings of the 3D FFT
//!   (`sqrt(log2 M)`) and of the tap sums (`sqrt(3 W)`, the gather is
//!   separable);
//! * **table**: the per-tap polynomials' fit
//!   ([`crate::kernel::KernelTable::sample_error`]: the RMS weight error
//!   relative to the RMS weight, three axes, plus the depth cue's share of
//!   the derivatives' fit, the cue [`PlanRequest::depth_cue`] times
//!   [`crate::kernel::DERIVATIVE_WEIGHT`] times
//!   [`crate::kernel::KernelTable::derivative_error`]), times the same gain.
//!
//! ## Choosing
//! With `--tolerance EPS` the planner tries oversampling 2, 1.5 and 1.25
//! (or the one given), takes for each the narrowest kernel whose kernel,
//! float and table terms sum to at most 3/4 of `EPS` in f32 (or in f64 when
//! f32's rounding cannot: the planner switches precision by the float term,
//! not by a fixed threshold), and keeps the cheapest: frame cost grows with
//! the `w^3` taps per sample, memory with `sigma^3`, so the widest sigma
//! that fits the memory limit usually wins. What is left of `EPS` is the
//! band-edge share. `--kernel` and `--oversampling` override the choice;
//! then the band-edge share is the kernel's own error.

use std::sync::Mutex;

use rayon::prelude::*;
use thiserror::Error;

use crate::kernel::{Kernel, KernelChoice, MAX_WIDTH};
use crate::spectrum::{image_band, SpectrumShape};

/// Floating-point precision of the spectra and the frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Precision {
    /// 32-bit floats: half the memory; relative error floor about 1e-7.
    F32,
    /// 64-bit floats: for accuracy studies below the f32 floor.
    F64,
}

impl Precision {
    /// Bytes per real scalar.
    pub fn bytes(self) -> usize {
        match self {
            Precision::F32 => 4,
            Precision::F64 => 8,
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Precision::F32 => "f32",
            Precision::F64 => "f64",
        })
    }
}

impl std::str::FromStr for Precision {
    type Err = PlanError;
    fn from_str(s: &str) -> Result<Self, PlanError> {
        match s.trim().to_ascii_lowercase().as_str() {
            "f32" | "single" => Ok(Precision::F32),
            "f64" | "double" => Ok(Precision::F64),
            _ => Err(PlanError::BadPrecision(s.to_string())),
        }
    }
}

/// Errors in choosing a plan.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PlanError {
    /// Tolerance outside (0, 1).
    #[error("tolerance {0} must be a number between 0 and 1 (exclusive), e.g. 1e-5")]
    BadTolerance(f64),
    /// Oversampling outside [1, 4].
    #[error("oversampling factor {0} must be between 1 and 4 (2 is the usual choice)")]
    BadOversampling(f64),
    /// The tolerance is below what the band-edge window allows.
    #[error("tolerance {tolerance:e} is below {floor:e}, the finest the band-edge window supports (its 1e-9 jump at the Nyquist frequency would need frame margins of hundreds of samples)")]
    TooFine {
        /// Requested tolerance.
        tolerance: f64,
        /// The smallest tolerance a plan can meet.
        floor: f64,
    },
    /// No kernel reaches the tolerance.
    #[error("no kernel up to {MAX_WIDTH} taps reaches tolerance {tolerance:e} at oversampling {sigma}; the best predicts {best:.2e}")]
    Unreachable {
        /// Requested tolerance.
        tolerance: f64,
        /// Oversampling tried (the largest).
        sigma: f64,
        /// Best predicted error.
        best: f64,
    },
    /// The spectrum would exceed the memory limit.
    #[error(
        "the spectral volume would need {}, above the limit of {}; a smaller oversampling factor or a narrower kernel needs less",
        mib(*need), mib(*limit)
    )]
    TooLarge {
        /// Bytes needed by the cheapest acceptable plan.
        need: u64,
        /// The limit in bytes.
        limit: u64,
    },
    /// The crop's pixel size is not a positive finite number.
    #[error("pixel size {0} for cropping the spectrum must be positive and finite")]
    BadPixelSize(f64),
    /// Unknown precision name.
    #[error("unknown precision '{0}': expected f32 or f64")]
    BadPrecision(String),
}

/// A plan [`RenderPlan::choose`] gave, with its arguments (dims, terms, request).
type Remembered = ([usize; 3], usize, PlanRequest, RenderPlan);

/// What the user asked of the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanRequest {
    /// A fixed kernel (overrides the tolerance).
    pub kernel: Option<KernelChoice>,
    /// A fixed oversampling factor.
    pub oversampling: Option<f64>,
    /// Target relative error; [`DEFAULT_TOLERANCE`] when neither this nor a kernel is given.
    pub tolerance: Option<f64>,
    /// A fixed precision (otherwise chosen from the tolerance).
    pub precision: Option<Precision>,
    /// Most bytes the spectral volume may take.
    pub memory_limit: u64,
    /// Crop the spectrum to the band images of a given pixel size show
    /// (`None`: keep the whole Nyquist box, for any zoom).
    pub crop: Option<Crop>,
    /// The depth cue the frames will use (0 to 1): it weighs the kernel
    /// derivative's error in the table term.
    pub depth_cue: f64,
}

/// Cropping the spectrum to the band an image shows
/// ([`crate::spectrum::image_band`]): frames at this pixel size or coarser
/// read no sample outside it, so they are unchanged, while the spectrum
/// shrinks with the cube of the ratio of the volume's resolution to the
/// image's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crop {
    /// Pixel size of the images the spectrum will serve, world units.
    pub pixel_size: f64,
    /// Voxel spacing of the volume.
    pub spacing: [f64; 3],
    /// Crop even when the full spectrum fits the memory limit (faster
    /// preprocessing, less memory); otherwise only when it does not.
    pub always: bool,
}

/// The tolerance used when no kernel and no tolerance are given: visually
/// exact (0.2 % of the signal, worst case) with a 4-tap kernel at sigma = 2.
pub const DEFAULT_TOLERANCE: f64 = 2e-3;

/// Bytes with a unit: MiB with one decimal from 0.1 MiB, KiB below, bytes
/// below 1 KiB (so small sizes do not read as 0).
pub(crate) fn mib(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= 0.1 * (1u64 << 20) as f64 {
        format!("{:.1} MiB", b / (1u64 << 20) as f64)
    } else if bytes >= 1024 {
        format!("{:.1} KiB", b / 1024.0)
    } else {
        format!("{bytes} bytes")
    }
}

/// Default limit on spectral memory: 8 GiB.
pub const DEFAULT_MEMORY_LIMIT: u64 = 8 << 30;

impl Default for PlanRequest {
    fn default() -> Self {
        Self {
            kernel: None,
            oversampling: None,
            tolerance: None,
            precision: None,
            memory_limit: DEFAULT_MEMORY_LIMIT,
            crop: None,
            depth_cue: 0.0,
        }
    }
}

/// The error model's terms for a plan, each a worst-case relative error
/// (see the module docs); [`ErrorTerms::total`] is their sum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorTerms {
    /// Kernel aliasing at the plan's oversampling ([`Kernel::predicted_error`]).
    pub kernel: f64,
    /// The band-edge window's periodization: the share the frame margin is sized for.
    pub band: f64,
    /// Rounding (spectrum, FFTs, frame), with the deapodization's gain.
    pub float: f64,
    /// The kernel table's polynomial fit.
    pub table: f64,
}

impl ErrorTerms {
    /// The sum of the terms.
    pub fn total(&self) -> f64 {
        self.kernel + self.band + self.float + self.table
    }
}

/// The RMS over the volume of the deapodization `phi_hat(0) / phi_hat(x)`
/// (per axis the mean square over the `n_a` sample positions, the product
/// over the axes, the square root): how much larger the stored spectrum is
/// than the volume's, and so how much its rounding and the table's fit
/// error grow.
pub fn deapodization_gain(kernel: &Kernel, dims: [usize; 3], grid: [usize; 3]) -> f64 {
    deapodization_moments(kernel, dims, grid).0
}

/// `(RMS of phi_hat(0)/phi_hat(x), RMS of phi_hat(x)/phi_hat(0))` over the
/// volume, per axis over at most 65 positions, multiplied over the axes.
fn deapodization_moments(kernel: &Kernel, dims: [usize; 3], grid: [usize; 3]) -> (f64, f64) {
    let centre = kernel.transform(0.0);
    let per_axis: Vec<(f64, f64)> = (0..3)
        .map(|a| {
            let n = dims[a];
            // At most 65 positions per axis: the factor is smooth in x.
            let count = n.min(65);
            let (mut acc, mut back) = (0.0, 0.0);
            for i in 0..count {
                let p = if count == n {
                    i as f64 - (n / 2) as f64
                } else {
                    -((n / 2) as f64) + (n - 1) as f64 * i as f64 / (count - 1) as f64
                };
                let r = centre / kernel.transform(p / grid[a] as f64);
                acc += r * r;
                back += 1.0 / (r * r);
            }
            (acc / count as f64, back / count as f64)
        })
        .collect();
    let gain = per_axis.iter().map(|m| m.0).product::<f64>().sqrt();
    let rho = per_axis.iter().map(|m| m.1).product::<f64>().sqrt();
    (gain, rho)
}

/// Unit roundoff of a precision.
fn unit_roundoff(p: Precision) -> f64 {
    match p {
        Precision::F32 => f32::EPSILON as f64 / 2.0,
        Precision::F64 => f64::EPSILON / 2.0,
    }
}

/// The float and table terms of `kernel` at `sigma` in `precision` for a
/// volume of `dims` on the padded `grid`.
/// `depth_cue` weighs the kernel derivative's fit (0 without a cue).
pub fn rounding_terms(
    kernel: &Kernel,
    sigma: f64,
    precision: Precision,
    dims: [usize; 3],
    grid: [usize; 3],
    depth_cue: f64,
) -> (f64, f64) {
    let (gain, rho) = deapodization_moments(kernel, dims, grid);
    let w = kernel.width() as f64;
    let u = unit_roundoff(precision);
    let log_m = grid.iter().map(|&m| (m.max(2) as f64).log2()).sum::<f64>();
    let padding = dims
        .iter()
        .zip(&grid)
        .map(|(&n, &m)| n as f64 / m as f64)
        .product::<f64>()
        .sqrt();
    // Storage and the 3D FFT (about sqrt(log2 M) roundings per value),
    // then the W^3-tap sum of a sample (separable: sqrt(3 W)), all at the
    // deapodized scale (gain); that noise is white over the padded grid, of
    // which the volume keeps sqrt(n/M) per axis, weighted by the kernel's
    // transform there (rho). The frame's 2D FFT is at the image's scale.
    let float = u * (gain * rho * padding * (2.0 + log_m.sqrt() + (3.0 * w).sqrt()) + 2.0 * log_m.sqrt());
    let table = crate::kernel::KernelTable::new(*kernel, sigma);
    let cue = if depth_cue.is_finite() {
        depth_cue.clamp(0.0, 1.0)
    } else {
        1.0
    };
    let fit = table.sample_error() + cue * crate::kernel::DERIVATIVE_WEIGHT * table.derivative_error();
    (float, gain * fit)
}

/// The decision: kernel, oversampling, precision, and what they cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderPlan {
    /// Interpolation kernel.
    pub kernel: Kernel,
    /// Oversampling factor (per axis the grid is the next fast size above `sigma n`).
    pub sigma: f64,
    /// Precision of spectra and frames.
    pub precision: Precision,
    /// The error model's prediction (relative error, worst case): the sum of [`RenderPlan::errors`].
    pub predicted_error: f64,
    /// Each term of the error model.
    pub errors: ErrorTerms,
    /// Storage shape of the spectral volume.
    pub shape: SpectrumShape,
}

impl RenderPlan {
    /// The band-edge share of the tolerance: what renderers size the frame
    /// margin for (give it to the spectrum with
    /// [`crate::spectrum::SpectralVolume::with_band_tolerance`]).
    pub fn band_error(&self) -> f64 {
        self.errors.band
    }

    /// Bytes the spectral volume will take.
    pub fn spectrum_bytes(&self) -> u64 {
        self.shape.bytes(self.precision.bytes())
    }

    /// Whether the spectrum keeps less than the Nyquist box on some axis.
    pub fn is_cropped(&self) -> bool {
        (0..3).any(|a| self.shape.is_cropped(a))
    }

    /// Bytes of the two intermediate arrays of preprocessing for a volume
    /// of `dims` (`nz` planes of the kept `x, y` band, then the kept
    /// `x, y, z` band), held besides the spectrum while one term transforms.
    pub fn working_bytes(&self, dims: [usize; 3]) -> u64 {
        let (planes, band) = self.working_parts(dims);
        planes + band
    }

    /// The most bytes preprocessing holds at once (spectrum and working
    /// arrays, not the input): the plane array is freed before the last
    /// term's layout, and terms are interleaved, so one term needs
    /// `max(planes + band, band + spectrum)` and more terms
    /// `planes + band + spectrum`.
    pub fn peak_bytes(&self, dims: [usize; 3]) -> u64 {
        let (planes, band) = self.working_parts(dims);
        let spectrum = self.spectrum_bytes();
        if self.shape.terms > 1 {
            planes + band + spectrum
        } else {
            (planes + band).max(band + spectrum)
        }
    }

    fn working_parts(&self, dims: [usize; 3]) -> (u64, u64) {
        let [kx, ky, kz] = self.shape.kept().map(|k| k as u64);
        let complex = 2 * self.precision.bytes() as u64;
        (dims[2] as u64 * ky * kx * complex, ky * kz * kx * complex)
    }

    /// Chooses a plan for a volume of `dims` with `terms` term volumes.
    pub fn choose(dims: [usize; 3], terms: usize, req: &PlanRequest) -> Result<Self, PlanError> {
        // The choice is a pure function of its arguments, and every front end
        // asks it more than once per scene (the CLI before loading, the GPU's
        // memory check, the preparation): the last few answers are kept.
        static RECENT: Mutex<Vec<Remembered>> = Mutex::new(Vec::new());
        let found = RECENT.lock().ok().and_then(|r| {
            r.iter()
                .find(|e| e.0 == dims && e.1 == terms && e.2 == *req)
                .map(|e| e.3)
        });
        if let Some(plan) = found {
            return Ok(plan);
        }
        let plan = Self::search(dims, terms, req)?;
        if let Ok(mut r) = RECENT.lock() {
            if r.len() >= 8 {
                r.remove(0);
            }
            r.push((dims, terms, *req, plan));
        }
        Ok(plan)
    }

    /// [`RenderPlan::choose`] without the memo.
    fn search(dims: [usize; 3], terms: usize, req: &PlanRequest) -> Result<Self, PlanError> {
        if let Some(s) = req.oversampling {
            if !(s.is_finite() && (1.0..=4.0).contains(&s)) {
                return Err(PlanError::BadOversampling(s));
            }
        }
        if let Some(t) = req.tolerance {
            if !(t.is_finite() && t > 0.0 && t < 1.0) {
                return Err(PlanError::BadTolerance(t));
            }
            // The band edge needs at least a quarter of it.
            let floor = 4.0 * crate::window::MIN_TOLERANCE;
            if t < floor {
                return Err(PlanError::TooFine { tolerance: t, floor });
            }
        }
        if let Some(c) = req.crop {
            if !(c.pixel_size.is_finite() && c.pixel_size > 0.0) {
                return Err(PlanError::BadPixelSize(c.pixel_size));
            }
        }
        let make = |kernel: Kernel, sigma: f64, precision: Precision| {
            let full = SpectrumShape::new(dims, sigma, kernel.width(), terms);
            let shape = match req.crop {
                Some(c) if c.always || full.bytes(precision.bytes()) > req.memory_limit => {
                    let band = image_band(full.grid, c.spacing, c.pixel_size);
                    SpectrumShape::with_band(dims, sigma, kernel.width(), terms, band)
                }
                _ => full,
            };
            let kernel_error = kernel.predicted_error(sigma);
            let (float, table) = rounding_terms(&kernel, sigma, precision, dims, full.grid, req.depth_cue);
            let errors = ErrorTerms {
                kernel: kernel_error,
                band: kernel_error.clamp(1e-15, 1.0),
                float,
                table,
            };
            RenderPlan {
                kernel,
                sigma,
                precision,
                predicted_error: errors.total(),
                errors,
                shape,
            }
        };
        // A plan for a tolerance: the band edge gets what the other terms leave.
        let with_band = |mut p: RenderPlan, tol: f64| {
            p.errors.band = (tol - p.errors.kernel - p.errors.float - p.errors.table).max(1e-15);
            p.predicted_error = p.errors.total();
            p
        };
        let check_memory = |p: RenderPlan| {
            if p.spectrum_bytes() > req.memory_limit {
                Err(PlanError::TooLarge {
                    need: p.spectrum_bytes(),
                    limit: req.memory_limit,
                })
            } else {
                Ok(p)
            }
        };
        if let Some(choice) = req.kernel {
            // A fixed kernel: f32 unless a given tolerance needs f64's
            // rounding; the band edge gets what the tolerance leaves, or the
            // kernel's own error.
            let fixed = |sigma: f64| {
                let kernel = choice.at(sigma);
                let p = make(kernel, sigma, req.precision.unwrap_or(Precision::F32));
                match req.tolerance {
                    Some(t) => {
                        let p = if req.precision.is_none() && p.errors.float > 0.25 * t {
                            make(kernel, sigma, Precision::F64)
                        } else {
                            p
                        };
                        if p.errors.kernel + p.errors.float + p.errors.table < t {
                            with_band(p, t)
                        } else {
                            p
                        }
                    }
                    None => p,
                }
            };
            // Sigma 2 unless given, or the largest smaller oversampling that
            // fits the memory limit.
            if let Some(sigma) = req.oversampling {
                return check_memory(fixed(sigma));
            }
            let first = check_memory(fixed(2.0));
            return first.or_else(|e| {
                [1.5, 1.25]
                    .into_iter()
                    .map(fixed)
                    .find(|p| p.spectrum_bytes() <= req.memory_limit)
                    .ok_or(e)
            });
        }
        let tol = req.tolerance.unwrap_or(DEFAULT_TOLERANCE);
        let precisions: Vec<Precision> = match req.precision {
            Some(p) => vec![p],
            None => vec![Precision::F32, Precision::F64],
        };
        let sigmas: Vec<f64> = match req.oversampling {
            Some(s) => vec![s],
            None => vec![2.0, 1.5, 1.25],
        };
        // Per oversampling, the narrowest kernel that fits (and the smallest
        // error reached): the oversamplings are searched in parallel, then
        // taken in order, so the choice is the sequential one.
        let per_sigma: Vec<(Option<RenderPlan>, f64)> = sigmas
            .par_iter()
            .map(|&sigma| {
                let mut best_error = f64::INFINITY;
                let candidates =
                    std::iter::once(Kernel::Trilinear).chain((3..=MAX_WIDTH).map(|w| Kernel::exp_semicircle(w, sigma)));
                for kernel in candidates {
                    // f32 unless its rounding (with the deapodization gain) is
                    // what keeps the kernel from the tolerance.
                    let fits = |p: &RenderPlan| {
                        let rest = p.errors.kernel + p.errors.float + p.errors.table;
                        rest <= 0.75 * tol && tol - rest >= crate::window::MIN_TOLERANCE
                    };
                    let mut tried = precisions.iter().map(|&pr| make(kernel, sigma, pr));
                    let first = tried.next().expect("at least one precision");
                    let plan = if fits(&first) {
                        first
                    } else {
                        tried.find(|p| fits(p)).unwrap_or(first)
                    };
                    let plan = with_band(plan, tol);
                    best_error = best_error.min(plan.errors.kernel + plan.errors.float + plan.errors.table);
                    if fits(&plan) {
                        return (Some(plan), best_error);
                    }
                }
                (None, best_error)
            })
            .collect();
        let mut best: Option<RenderPlan> = None;
        let mut best_error = f64::INFINITY;
        let mut smallest_fit: Option<RenderPlan> = None;
        for (fit, error) in per_sigma {
            best_error = best_error.min(error);
            let Some(plan) = fit else { continue };
            if smallest_fit.is_none_or(|s| plan.spectrum_bytes() < s.spectrum_bytes()) {
                smallest_fit = Some(plan);
            }
            if plan.spectrum_bytes() <= req.memory_limit {
                let cost = |p: &RenderPlan| (p.kernel.width().pow(3), p.spectrum_bytes());
                if best.is_none_or(|b| cost(&plan) < cost(&b)) {
                    best = Some(plan);
                }
            }
        }
        match (best, smallest_fit) {
            (Some(p), _) => Ok(p),
            (None, Some(s)) => Err(PlanError::TooLarge {
                need: s.spectrum_bytes(),
                limit: req.memory_limit,
            }),
            (None, None) => Err(PlanError::Unreachable {
                tolerance: tol,
                sigma: sigmas[0],
                best: best_error / 0.75,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_picks_the_narrowest_kernel_that_meets_it() {
        let dims = [64, 64, 64];
        for tol in [1e-1, 1e-2, DEFAULT_TOLERANCE, 1e-3, 1e-5, 1e-7] {
            let p = RenderPlan::choose(
                dims,
                1,
                &PlanRequest {
                    tolerance: Some(tol),
                    ..Default::default()
                },
            )
            .unwrap();
            println!(
                "tol {tol:e}: {} sigma {} {} predicted {:.2e} (kernel {:.2e}, band {:.2e}, float {:.2e}, table {:.2e})",
                p.kernel.describe(),
                p.sigma,
                p.precision,
                p.predicted_error,
                p.errors.kernel,
                p.errors.band,
                p.errors.float,
                p.errors.table
            );
            assert!(p.predicted_error <= tol * (1.0 + 1e-12));
            let e = p.errors;
            assert!(e.kernel + e.float + e.table <= 0.75 * tol && e.band > 0.0);
            // The next narrower kernel at the same sigma would not meet its share.
            if let Kernel::ExpSemicircle { width, .. } = p.kernel {
                if width > 3 {
                    assert!(
                        Kernel::exp_semicircle(width - 1, p.sigma).predicted_error(p.sigma)
                            > 0.75 * tol - e.float - e.table
                    );
                }
            }
        }
        let p = RenderPlan::choose(
            dims,
            1,
            &PlanRequest {
                tolerance: Some(1e-7),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.precision, Precision::F64);
    }

    #[test]
    fn memory_limit_lowers_oversampling_or_refuses() {
        let dims = [256, 256, 256];
        // Sigma 2 needs 545 MiB at 1e-5; under 520 MiB the plan drops to
        // sigma 1.5 (in f64: the deapodization's gain there keeps f32's
        // rounding above the tolerance's share).
        let req = PlanRequest {
            tolerance: Some(1e-5),
            memory_limit: 520 << 20,
            ..Default::default()
        };
        let p = RenderPlan::choose(dims, 1, &req).unwrap_or_else(|e| panic!("{e}"));
        assert!(p.sigma < 2.0 && p.spectrum_bytes() <= 520 << 20, "{p:?}");
        let req = PlanRequest {
            tolerance: Some(1e-5),
            memory_limit: 10 << 20,
            ..Default::default()
        };
        assert!(matches!(
            RenderPlan::choose(dims, 1, &req),
            Err(PlanError::TooLarge { .. })
        ));
        // A fixed kernel with free oversampling: seven SH terms of 256^3 at
        // sigma 2 need 3.9 GB; under a 2 GiB limit sigma drops to fit.
        let req = PlanRequest {
            kernel: Some("trilinear".parse().unwrap()),
            memory_limit: 2 << 30,
            ..Default::default()
        };
        let p = RenderPlan::choose(dims, 7, &req).unwrap();
        assert!(p.sigma < 2.0 && p.spectrum_bytes() <= 2 << 30, "{p:?}");
        let err = RenderPlan::choose(
            dims,
            7,
            &PlanRequest {
                memory_limit: 1 << 20,
                ..req
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("MiB"), "{err}");
    }

    #[test]
    fn bad_requests_are_refused() {
        for t in [0.0, -1.0, 1.0, f64::NAN] {
            let r = PlanRequest {
                tolerance: Some(t),
                ..Default::default()
            };
            assert!(matches!(
                RenderPlan::choose([8, 8, 8], 1, &r),
                Err(PlanError::BadTolerance(_))
            ));
        }
        let r = PlanRequest {
            oversampling: Some(0.5),
            ..Default::default()
        };
        assert!(matches!(
            RenderPlan::choose([8, 8, 8], 1, &r),
            Err(PlanError::BadOversampling(_))
        ));
    }
}
