//! The shading scene from a front end's options, with one set of defaults
//! and checks for `fvr render`, `fvr plan` and the Python package: each
//! maps its own spelling of the options (flags, keyword arguments) to
//! [`SceneOptions`] and gets the same [`Scene`] back.

use fvr_core::shading::{Light, Scene, ShadingError, ShadingModel};
use fvr_core::View;

use crate::Diffuse;

/// A gradient noise floor `t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum NoiseFloor {
    /// Measured on the volume's background once it is loaded
    /// (`fvr_core::shading::AutoNoiseFloor`).
    #[default]
    Auto,
    /// None.
    Off,
    /// This floor, value units per world unit.
    Fixed(f64),
}

/// A front end's shading options; `None` and the `Auto` variants are the
/// defaults. The volume-dependent defaults (kd, the noise floor) are
/// filled in when the volume is loaded (`fvr_core::pipeline::Fvr`'s
/// `auto_diffuse` and `auto_noise_floor`, as [`SceneOptions::auto_diffuse`]
/// and [`SceneOptions::auto_noise_floor`] say).
#[derive(Debug, Clone)]
pub struct SceneOptions {
    /// The shading function.
    pub model: ShadingModel,
    /// Directional lights; `None` is one default light for the view
    /// (`fvr_core::defaults::light`), `Some(vec![])` none (an environment
    /// map, which the front end projects into `Scene::environment`, lights
    /// the scene).
    pub lights: Option<Vec<Light>>,
    /// `ka` [default: `fvr_core::defaults::AMBIENT`].
    pub ambient: Option<f64>,
    /// `kd`.
    pub diffuse: Diffuse,
    /// Gradient smoothing std in world units [default: the smallest voxel
    /// spacing].
    pub smoothing: Option<f64>,
    /// The gradient noise floor (shaded models only).
    pub noise_floor: NoiseFloor,
    /// Depth-cue strength `C`.
    pub depth_cue: f64,
}

impl SceneOptions {
    /// Options for `model` with every other option at its default and no
    /// depth cue.
    pub fn new(model: ShadingModel) -> Self {
        Self {
            model,
            lights: None,
            ambient: None,
            diffuse: Diffuse::Auto,
            smoothing: None,
            noise_floor: NoiseFloor::Auto,
            depth_cue: 0.0,
        }
    }

    /// The scene for a volume of voxel `spacing` (the default smoothing)
    /// seen along `view` (the default light); kd and the noise floor are
    /// placeholders where they are measured on the volume later. Refuses
    /// bad numbers and combinations ([`Scene::validate`]).
    pub fn scene(&self, spacing: [f64; 3], view: &View) -> Result<Scene, ShadingError> {
        let shaded = self.model.is_shaded();
        let scene = Scene {
            model: self.model,
            ambient: self.ambient.unwrap_or(fvr_core::defaults::AMBIENT),
            diffuse: match self.diffuse {
                Diffuse::Fixed(kd) => kd,
                Diffuse::Auto => fvr_core::defaults::DIFFUSE,
            },
            smoothing: self.smoothing.unwrap_or(spacing[0].min(spacing[1]).min(spacing[2])),
            lights: self
                .lights
                .clone()
                .unwrap_or_else(|| vec![fvr_core::defaults::light(view)]),
            // An environment map is read and projected by the front end.
            environment: None,
            depth_cue: self.depth_cue,
            noise_floor: match self.noise_floor {
                NoiseFloor::Fixed(t) if shaded => t,
                _ => 0.0,
            },
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Whether kd is the volume's balanced weight, measured once it is loaded.
    pub fn auto_diffuse(&self) -> bool {
        self.model.is_shaded() && self.diffuse == Diffuse::Auto
    }

    /// Whether the noise floor is measured on the volume's background once
    /// it is loaded.
    pub fn auto_noise_floor(&self) -> bool {
        self.model.is_shaded() && self.noise_floor == NoiseFloor::Auto
    }
}
