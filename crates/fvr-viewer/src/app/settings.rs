//! What the user controls, and the two keys that sort a change by its cost.
//!
//! A change of the [`Settings`] either needs new term volumes and a new
//! spectrum (it changes the [`BuildKey`]: a background job rebuilds them)
//! or only a new frame (it changes the [`FrameKey`]: the next frame
//! renders it). Both keys live here, beside the settings they are made
//! of, so that where a new setting belongs is decided in one place.

use std::path::PathBuf;

use fvr_core::kernel::KernelChoice;
use fvr_core::plan::{PlanRequest, Precision};
use fvr_core::shading::{Light, Scene, ShadingModel};
use fvr_core::tonemap::Colormap;
use fvr_core::{ImageGeometry, View};

use crate::arcball::Orientation;
use crate::{Backend, ViewerOptions};

/// Lights a scene may have (each one more set of weights per frame).
pub const MAX_LIGHTS: usize = 8;

/// What the user controls. Everything here is either a per-frame
/// parameter or part of the key that decides a rebuild of the term volumes.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// The shading model.
    pub model: ShadingModel,
    /// GCHS: the 14 relightable term volumes instead of the baked one.
    pub relightable: bool,
    /// `ka`.
    pub ambient: f64,
    /// `kd`.
    pub diffuse: f64,
    /// Whether `kd` follows the volume (`fvr_core::shading::AutoDiffuse`:
    /// the diffuse part balanced against the paper's ambient part), set when a volume's spectrum is
    /// built; moving the slider turns it off.
    pub diffuse_auto: bool,
    /// Whether the shaded models floor the gradient at the noise measured
    /// on the volume's background (`fvr_core::shading::AutoNoiseFloor`,
    /// measured at every build; 0 for a background without noise).
    pub noise_floor: bool,
    /// Depth-cue strength, 0..=1.
    pub depth_cue: f64,
    /// Gradient smoothing in world units; `None`: the smallest voxel spacing.
    pub smoothing: Option<f64>,
    /// The directional lights (one at least, [`MAX_LIGHTS`] at most).
    pub lights: Vec<Light>,
    /// The light a right-drag moves (an index into `lights`).
    pub selected_light: usize,
    /// An equirectangular EXR environment map lighting SH shading
    /// (projected onto the SH bands, order 4), added to the lights.
    pub environment: Option<PathBuf>,
    /// The environment map's weight.
    pub environment_strength: f64,
    /// A fixed kernel, or `None` for the narrowest meeting `tolerance`.
    pub kernel: Option<KernelChoice>,
    /// Target predicted error when the kernel is not fixed.
    pub tolerance: f64,
    /// Tone-map window `(lo, hi)`; `None` until the first auto window.
    pub window: Option<(f32, f32)>,
    /// Tone-map gamma.
    pub gamma: f64,
    /// Colormap.
    pub colormap: Colormap,
    /// Where frames run.
    pub backend: Backend,
    /// Rendered pixels per screen pixel, `(0, 1]` (lower is faster).
    pub render_scale: f32,
    /// The resolution of frames rendered while a drag or zoom is moving.
    pub drag_preview: DragPreview,
}

/// How frames are rendered while the mouse drags the view or a light: a
/// lower resolution keeps up with the mouse, and the frame after the drag
/// refines at full resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DragPreview {
    /// Full resolution until a drag runs below 30 frames per second, then
    /// half of it while dragging (until the spectrum changes).
    Auto,
    /// Always full resolution.
    Off,
    /// This fraction of the render scale, `(0, 1)`, while dragging.
    Scale(f32),
}

impl Settings {
    pub(crate) fn new(options: &ViewerOptions, view: &View) -> Self {
        Self {
            model: options.model,
            relightable: false,
            ambient: 0.3,
            diffuse: 1.0,
            diffuse_auto: true,
            noise_floor: true,
            depth_cue: 0.25,
            smoothing: None,
            lights: vec![default_light(view)],
            selected_light: 0,
            environment: None,
            environment_strength: 1.0,
            kernel: None,
            tolerance: fvr_core::plan::DEFAULT_TOLERANCE,
            window: None,
            gamma: 1.0,
            colormap: Colormap::Grey,
            backend: options.backend,
            render_scale: options.render_scale.clamp(0.05, 1.0),
            drag_preview: DragPreview::Auto,
        }
    }

    /// The light a drag moves.
    pub(crate) fn selected(&self) -> &Light {
        &self.lights[self.selected_light.min(self.lights.len() - 1)]
    }

    /// One light, the default one of the default view.
    pub(crate) fn reset_lights(&mut self) {
        self.lights = vec![default_light(&fvr_core::defaults::view())];
        self.selected_light = 0;
    }

    /// Whether the model's shading is baked into a term volume for fixed
    /// lights (a light change then needs new term volumes).
    pub(crate) fn baked(&self) -> bool {
        self.model == ShadingModel::Diffuse || (self.model == ShadingModel::Gchs && !self.relightable)
    }

    /// What the term volumes and the spectrum depend on.
    pub(crate) fn build_key(&self) -> BuildKey {
        let shaded = self.model.is_shaded();
        BuildKey {
            model: self.model,
            relightable: self.model == ShadingModel::Gchs && self.relightable,
            smoothing: if shaded { self.smoothing } else { None },
            noise_floor: shaded && self.noise_floor,
            baked_lights: self.baked().then(|| {
                self.lights
                    .iter()
                    .map(|l| (l.direction.to_array(), l.intensity))
                    .collect()
            }),
            kernel: self.kernel,
            tolerance: self.kernel.is_none().then_some(self.tolerance),
        }
    }

    pub(crate) fn plan_request(&self) -> PlanRequest {
        PlanRequest {
            kernel: self.kernel,
            tolerance: self.kernel.is_none().then_some(self.tolerance),
            // The GPU renders f32 plans, and the tolerances offered are all above f32's floor.
            precision: Some(Precision::F32),
            depth_cue: self.depth_cue,
            ..PlanRequest::default()
        }
    }

    pub(crate) fn scene(&self, smoothing: f64) -> Scene {
        Scene {
            model: self.model,
            ambient: self.ambient,
            diffuse: self.diffuse,
            smoothing,
            lights: self.lights.clone(),
            environment: None,
            depth_cue: self.depth_cue,
            noise_floor: 0.0,
        }
    }
}

/// The light of `fvr render`: from the upper left of the view, towards the viewer.
fn default_light(view: &View) -> Light {
    fvr_core::defaults::light(view)
}

/// What the term volumes and their spectrum were (or are to be) built for.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BuildKey {
    model: ShadingModel,
    relightable: bool,
    smoothing: Option<f64>,
    noise_floor: bool,
    baked_lights: Option<Vec<([f64; 3], f64)>>,
    kernel: Option<KernelChoice>,
    tolerance: Option<f64>,
}

/// Everything a frame's image depends on: when it equals the last frame's,
/// nothing is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FrameKey {
    generation: u64,
    gpu: bool,
    orientation: [f64; 4],
    geometry: ImageGeometry,
    /// Direction and intensity of each light (the first `light_count`).
    lights: [[f64; 4]; MAX_LIGHTS],
    light_count: usize,
    /// The environment map in use (its load count) and its strength.
    environment: Option<(u64, f64)>,
    ambient: f64,
    diffuse: f64,
    depth_cue: f64,
    window: (f32, f32),
    gamma: f64,
    colormap: Colormap,
}

impl FrameKey {
    /// The key of a frame of `settings` seen from `orientation` at
    /// `geometry`, on the spectrum of `generation` (on the GPU or not),
    /// lit by the environment map load `environment` (with its strength).
    pub(crate) fn new(
        settings: &Settings,
        generation: u64,
        gpu: bool,
        orientation: &Orientation,
        geometry: ImageGeometry,
        environment: Option<(u64, f64)>,
    ) -> Self {
        let s = settings;
        let mut lights = [[0.0; 4]; MAX_LIGHTS];
        for (k, l) in lights.iter_mut().zip(&s.lights) {
            let d = l.direction;
            *k = [d.x, d.y, d.z, l.intensity];
        }
        Self {
            generation,
            gpu,
            orientation: orientation.quaternion().to_array(),
            geometry,
            lights,
            light_count: s.lights.len().min(MAX_LIGHTS),
            environment,
            ambient: s.ambient,
            diffuse: s.diffuse,
            depth_cue: s.depth_cue,
            window: s.window.unwrap_or((0.0, 1.0)),
            gamma: s.gamma,
            colormap: s.colormap,
        }
    }
}
