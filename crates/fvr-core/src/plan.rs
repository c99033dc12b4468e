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
//! ## Choosing
//! With `--tolerance EPS` the planner tries oversampling 2, 1.5 and 1.25
//! (or the one given), takes for each the narrowest kernel whose predicted
//! error is at most `EPS`, and keeps the cheapest: frame cost grows with the
//! `w^3` taps per sample, memory with `sigma^3`, so the widest sigma that
//! fits the memory limit usually wins. Below 5e-7 the f32 floor would
//! dominate, so the plan switches to f64. `--kernel` and `--oversampling`
//! override the choice.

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
    /// No kernel reaches the tolerance.
    #[error("no kernel up to {MAX_WIDTH} taps reaches tolerance {tolerance:e} at oversampling {sigma}; the best predicts {best:e}")]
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
        "the spectral volume would need {} MiB, above the limit of {} MiB; try a smaller --oversampling or a narrower kernel",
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

/// Bytes as MiB with one decimal (so small sizes do not read as 0).
fn mib(bytes: u64) -> String {
    format!("{:.1}", bytes as f64 / (1u64 << 20) as f64)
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
        }
    }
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
    /// The error model's prediction (relative RMSE, worst case).
    pub predicted_error: f64,
    /// Storage shape of the spectral volume.
    pub shape: SpectrumShape,
}

impl RenderPlan {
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
        if let Some(s) = req.oversampling {
            if !(s.is_finite() && (1.0..=4.0).contains(&s)) {
                return Err(PlanError::BadOversampling(s));
            }
        }
        if let Some(t) = req.tolerance {
            if !(t.is_finite() && t > 0.0 && t < 1.0) {
                return Err(PlanError::BadTolerance(t));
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
            RenderPlan {
                kernel,
                sigma,
                precision,
                predicted_error: kernel.predicted_error(sigma),
                shape,
            }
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
            let precision = req.precision.unwrap_or(match req.tolerance {
                Some(t) if t < 5e-7 => Precision::F64,
                _ => Precision::F32,
            });
            // A fixed kernel: sigma 2 unless given, or the largest smaller
            // oversampling that fits the memory limit.
            if let Some(sigma) = req.oversampling {
                return check_memory(make(choice.at(sigma), sigma, precision));
            }
            let first = check_memory(make(choice.at(2.0), 2.0, precision));
            return first.or_else(|e| {
                [1.5, 1.25]
                    .into_iter()
                    .map(|sigma| make(choice.at(sigma), sigma, precision))
                    .find(|p| p.spectrum_bytes() <= req.memory_limit)
                    .ok_or(e)
            });
        }
        let tol = req.tolerance.unwrap_or(DEFAULT_TOLERANCE);
        let precision = req
            .precision
            .unwrap_or(if tol < 5e-7 { Precision::F64 } else { Precision::F32 });
        let sigmas: Vec<f64> = match req.oversampling {
            Some(s) => vec![s],
            None => vec![2.0, 1.5, 1.25],
        };
        let mut best: Option<RenderPlan> = None;
        let mut best_error = f64::INFINITY;
        let mut smallest_fit: Option<RenderPlan> = None;
        for &sigma in &sigmas {
            let candidates =
                std::iter::once(Kernel::Trilinear).chain((3..=MAX_WIDTH).map(|w| Kernel::exp_semicircle(w, sigma)));
            for kernel in candidates {
                let plan = make(kernel, sigma, precision);
                best_error = best_error.min(plan.predicted_error);
                if plan.predicted_error <= tol {
                    if smallest_fit.is_none_or(|s| plan.spectrum_bytes() < s.spectrum_bytes()) {
                        smallest_fit = Some(plan);
                    }
                    if plan.spectrum_bytes() <= req.memory_limit {
                        let cost = |p: &RenderPlan| (p.kernel.width().pow(3), p.spectrum_bytes());
                        if best.is_none_or(|b| cost(&plan) < cost(&b)) {
                            best = Some(plan);
                        }
                    }
                    break;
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
                best: best_error,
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
        for tol in [1e-1, 1e-2, 1e-3, 1e-5, 1e-7] {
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
                "tol {tol:e}: {} sigma {} {} predicted {:.2e}",
                p.kernel.describe(),
                p.sigma,
                p.precision,
                p.predicted_error
            );
            assert!(p.predicted_error <= tol);
            // The next narrower kernel at the same sigma would not meet it.
            if let Kernel::ExpSemicircle { width, .. } = p.kernel {
                if width > 3 {
                    assert!(Kernel::exp_semicircle(width - 1, p.sigma).predicted_error(p.sigma) > tol);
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
        let req = PlanRequest {
            tolerance: Some(1e-5),
            memory_limit: 400 << 20,
            ..Default::default()
        };
        let p = RenderPlan::choose(dims, 1, &req).unwrap();
        assert!(p.sigma < 2.0 && p.spectrum_bytes() <= 400 << 20);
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
