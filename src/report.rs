//! What a render plans, in numbers: the work of one frame predicted from
//! the plan ([`FrameWork`]), and the plan as one JSON object
//! ([`plan_json`], what `fvr plan --json` prints and the Python package's
//! `Renderer.plan` returns).

use fvr_core::plan::RenderPlan;
use fvr_core::renderer::FrameGrid;
use fvr_core::shading::{Scene, TermSet};
use fvr_core::{ImageGeometry, View};
use serde_json::{json, Value};

/// What one FVR frame computes, predicted from the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameWork {
    /// The image FFT grid.
    pub grid: FrameGrid,
    /// Slice samples inside the volume's Nyquist box (each one stencil).
    pub samples: u64,
    /// Kernel taps per sample, `W^3`.
    pub taps: u64,
    /// Term volumes per tap.
    pub terms: u64,
    /// Whether the depth cue adds the kernel derivative on the same stencil
    /// (as many multiply-adds again).
    pub derivative: bool,
}

impl FrameWork {
    /// Predicts the work of a frame of `view` at `geom` for a volume of
    /// `dims` x `spacing` with `plan` and `terms` term volumes.
    pub fn predict(
        view: &View,
        geom: ImageGeometry,
        dims: [usize; 3],
        spacing: [f64; 3],
        plan: &RenderPlan,
        terms: usize,
        depth_cue: f64,
    ) -> Self {
        let radius = crate::source::bounding_radius(dims, spacing);
        let grid = FrameGrid::for_tolerance(geom, radius, spacing, plan.band_error());
        let w = plan.kernel.width() as u64;
        Self {
            grid,
            samples: grid.slice_samples(view, spacing),
            taps: w * w * w,
            terms: terms as u64,
            derivative: depth_cue > 0.0,
        }
    }

    /// Complex multiply-adds of the slice: samples x taps x terms (twice
    /// that with the depth cue's derivative).
    pub fn multiply_adds(&self) -> u64 {
        self.samples * self.taps * self.terms * if self.derivative { 2 } else { 1 }
    }
}

/// What [`plan_json`] describes: a volume's header, the view and image, the
/// scene and its term volumes, and their plan.
#[derive(Debug, Clone, Copy)]
pub struct PlanFacts<'a> {
    /// The input in words.
    pub input: &'a str,
    /// `(nx, ny, nz)`.
    pub dims: [usize; 3],
    /// Voxel spacing.
    pub spacing: [f64; 3],
    /// The view the per-frame work is predicted for.
    pub view: &'a View,
    /// The image.
    pub geom: ImageGeometry,
    /// The scene (kd and the noise floor as set, or as measured).
    pub scene: &'a Scene,
    /// The scene's term volumes.
    pub terms: &'a TermSet,
    /// Whether kd is still to be measured on the volume (`"auto"`).
    pub auto_diffuse: bool,
    /// Whether the noise floor is still to be measured (`"auto"`).
    pub auto_noise_floor: bool,
    /// The environment map's file, when one lights the scene.
    pub environment: Option<&'a str>,
    /// The plan.
    pub plan: &'a RenderPlan,
    /// The memory limit the plan was made under, in bytes.
    pub memory_limit: u64,
}

/// The plan as one JSON object: the input, view and image, the shading and
/// its term volumes, the kernel, oversampling, precision and predicted
/// error with its parts, the spectrum's grid, band and bytes, and the
/// predicted work of one frame.
pub fn plan_json(f: &PlanFacts<'_>) -> Value {
    let (plan, scene) = (f.plan, f.scene);
    let terms = f.terms.terms();
    let n = terms.len();
    let per_term = plan.spectrum_bytes() / n as u64;
    let work = FrameWork::predict(f.view, f.geom, f.dims, f.spacing, plan, n, scene.depth_cue);
    let (mu, mv) = (work.grid.mu, work.grid.mv);
    let term_list: Vec<_> = terms
        .iter()
        .map(|t| json!({ "name": t.to_string(), "precision": plan.precision.to_string(), "bytes": per_term }))
        .collect();
    let lights: Vec<_> = scene
        .lights
        .iter()
        .map(|l| json!({ "direction": l.direction.to_array(), "intensity": l.intensity }))
        .collect();
    json!({
        "input": f.input,
        "dims": f.dims,
        "spacing": f.spacing,
        "view": f.view.direction().to_array(),
        "image": { "width": f.geom.width, "height": f.geom.height, "pixel_size": f.geom.pixel_size },
        "shading": {
            "model": scene.model.to_string(),
            "term_set": f.terms.describe(),
            "ambient": scene.ambient,
            "diffuse": if f.auto_diffuse { json!("auto") } else { json!(scene.diffuse) },
            "noise_floor": if f.auto_noise_floor { json!("auto") } else { json!(scene.noise_floor) },
            "smoothing": scene.smoothing,
            "depth_cue": scene.depth_cue,
            "lights": lights,
            "environment": f.environment,
        },
        "terms": term_list,
        "term_count": n,
        "kernel": plan.kernel.describe(),
        "kernel_width": plan.kernel.width(),
        "sigma": plan.sigma,
        "precision": plan.precision.to_string(),
        "predicted_error": plan.predicted_error,
        "error_terms": {
            "kernel": plan.errors.kernel,
            "band_edge": plan.errors.band,
            "float": plan.errors.float,
            "table": plan.errors.table,
        },
        "spectrum_grid": plan.shape.grid,
        "spectral_bytes": plan.spectrum_bytes(),
        "band": plan.shape.band,
        "band_cropped": plan.is_cropped(),
        "working_bytes": plan.working_bytes(f.dims),
        "memory_limit_bytes": f.memory_limit,
        "frame_grid": [mu, mv],
        "per_frame": {
            "slice_samples": work.samples,
            "kernel_taps": work.taps,
            "terms": work.terms,
            "depth_cue_derivative": work.derivative,
            "complex_multiply_adds": work.multiply_adds(),
            "inverse_fft": [mu, mv],
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fvr_core::DVec3;

    #[test]
    fn slice_samples_fill_the_nyquist_box_along_an_axis() {
        // Looking along z at a cube of spacing 1 with pixels of 1: the slice
        // plane is the (x, y) plane, the box |w| <= 1/2, the image band too.
        let view = View::new(DVec3::Z, DVec3::Y).unwrap();
        let geom = ImageGeometry::new(64, 64, 1.0).unwrap();
        let grid = FrameGrid::new(geom, 40.0, 0.0);
        let n = grid.slice_samples(&view, [1.0; 3]);
        // Every bin of the half plane: (mu/2 + 1) columns x (mv + 1) rows.
        assert_eq!(n, (grid.mu as u64 / 2 + 1) * (grid.mv as u64 + 1));
        // Spacing 2 halves the box: about a quarter of the bins.
        let m = grid.slice_samples(&view, [2.0; 3]);
        assert!(
            m * 4 < n + 2 * grid.mv as u64 && m * 4 > n - 4 * grid.mv as u64,
            "{m} vs {n}"
        );
    }
}
