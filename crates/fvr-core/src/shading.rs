//! Shading in the frequency domain (Entezari et al. 2002, sections 3 to 5):
//! the emission model, the light-independent term volumes each model
//! needs, and the light-dependent weights that combine their slices.
//!
//! ## The model
//! A pixel is the line integral of the emission
//! `e(x) = g(x) (ka f(x) + kd |grad_s f(x)| S(N(x) . L))`, where
//! `grad_s f = grad (G_s * f)` is the gradient smoothed by an isotropic
//! Gaussian of std `s` world units ([`crate::gradient`]), the normal is
//! `N = -grad_s f / |grad_s f|` (the outward normal of bright structures:
//! a light at `L` lights the faces of bright matter that look towards `L`;
//! the paper's eq. 24 writes `+grad f`, which lights the far side), `L` the
//! unit direction towards the light, and `g` the depth cue
//! ([`crate::renderer::Emission`]). [`ShadingModel::None`] is plain FVR:
//! `e = g f`, the ambient and diffuse weights do not apply.
//!
//! ## Term volumes
//! Every model is written as `sum_t (c_t T_t(x) + g_t . grad_s f(x))` with
//! light-independent volumes `T_t` and light-dependent weights: the linear
//! part `grad_s f . L` comes free from the density's own spectrum (the
//! slicer multiplies it by `2 pi i w G_s(w)`), so no model stores it
//! (unless a noise floor is set: see below).
//!
//! | model | volumes |
//! |---|---|
//! | none | `f` |
//! | hemispherical, `S = (1 + N.L)/2` | `f`, `|grad f|` |
//! | GCHS baked, `S = ((1 + N.L)/2)^3` | `f`, the shaded volume for fixed lights |
//! | GCHS relightable | `f`, `|grad f| Y_00`, 5 `|grad f| Y_2m(N)`, 7 `|grad f| Y_3m(N)` (band 1 is linear; `S` is a cubic in `N.L`, so bands 0 to 3 hold it exactly) |
//! | SH order 2 | `f`, `|grad f| Y_00`, 5 `|grad f| Y_2m(N)` (band 1 is linear) |
//! | SH order 4 | the above and 9 `|grad f| Y_4m(N)` (band 3 of the clamped cosine is zero) |
//! | exact diffuse, `S = max(0, N.L)` | `f`, the shaded volume (baked: not linear in `L`) |
//!
//! Where `|grad f| = 0` every term is 0: each is bounded by `|grad f|`
//! (times a constant), so the terms are continuous there.
//!
//! ## The noise floor
//! With a noise floor `t` ([`Scene::noise_floor`], estimated by
//! [`AutoNoiseFloor`]) every term is built from the floored gradient
//! `g (|g| - t)+ / |g|`: its direction kept, its magnitude less `t`, zero
//! below. The floored gradient is not the gradient of anything, so its
//! linear part cannot come from the density's spectrum: a floored set
//! holds its three components as volumes ([`Term::Linear`], three more).

use std::fmt;
use std::str::FromStr;

use glam::DVec3;
use rayon::prelude::*;
use thiserror::Error;

use crate::gradient::{smoothed_gradient, Gradient, GradientError};
use crate::renderer::{Emission, TermWeight};
use crate::sh::{self, ShError, ShLighting};
use crate::volume::Volume;

/// Errors from building terms or weights.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ShadingError {
    /// A light vector is zero or not finite.
    #[error("light direction {0:?} must be finite and non-zero")]
    BadLight([f64; 3]),
    /// A light intensity is negative or not finite.
    #[error("light intensity {0} must be finite and >= 0")]
    BadIntensity(f64),
    /// A weight (ambient, diffuse, depth cue, smoothing) is out of range.
    #[error("{name} = {value} is out of range: {expected}")]
    BadParameter {
        /// Which one.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// An environment map was given to a model other than SH.
    #[error(
        "environment lighting needs spherical-harmonic shading (it is projected onto the SH bands); {0} cannot use it"
    )]
    EnvironmentNeedsSh(ShadingModel),
    /// The SH order is not 2 or 4.
    #[error("spherical-harmonic order {0} is not supported: use 2 or 4")]
    BadShOrder(usize),
    /// The scene needs terms this term set does not hold.
    #[error("the term volumes were built for {built}; the scene needs {wanted}: rebuild them")]
    Stale {
        /// What the terms were built for.
        built: String,
        /// What the scene asks.
        wanted: String,
    },
    /// The output slice has the wrong length.
    #[error("{got} weights requested, the term set has {want} terms")]
    WeightCount {
        /// Slots given.
        got: usize,
        /// Terms held.
        want: usize,
    },
    /// SH lighting failed.
    #[error(transparent)]
    Sh(#[from] ShError),
    /// The gradient could not be computed.
    #[error(transparent)]
    Gradient(#[from] GradientError),
    /// A precomputed gradient is not the one the term set needs.
    #[error(
        "the gradient given was smoothed with {smoothing} or is of another volume; the terms need smoothing {want}"
    )]
    GradientMismatch {
        /// The given gradient's smoothing.
        smoothing: f64,
        /// The term set's.
        want: f64,
    },
}

/// The shading function `S(N . L)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ShadingModel {
    /// No diffuse term: plain FVR of `f`.
    None,
    /// `S = (1 + N.L)/2` (Totsuka and Levoy).
    Hemispherical,
    /// Gamma-corrected hemispherical, `S = ((1 + N.L)/2)^3` (paper eq. 3-11).
    Gchs,
    /// The truncated spherical-harmonic series of `max(0, N.L)`, bands `0..=order`.
    Sh {
        /// 2 or 4.
        order: usize,
    },
    /// Exact Lambertian `S = max(0, N.L)` (baked; the reference).
    Diffuse,
}

impl ShadingModel {
    /// Whether the model needs the gradient.
    pub fn is_shaded(self) -> bool {
        self != ShadingModel::None
    }

    /// `S(x)` for `x = N . L`, the models that are functions of `N . L`
    /// alone (all but SH with an environment, whose response comes from
    /// [`ShLighting::irradiance`]). SH here is the truncated clamped-cosine
    /// series for one directional light.
    pub fn response(self, x: f64) -> f64 {
        match self {
            ShadingModel::None => 0.0,
            ShadingModel::Hemispherical => 0.5 * (1.0 + x),
            ShadingModel::Gchs => (0.5 * (1.0 + x)).powi(3),
            ShadingModel::Diffuse => x.max(0.0),
            ShadingModel::Sh { order } => {
                // Zonal: sum_l A_l (2l+1)/(4 pi) P_l(x).
                let mut p = [1.0, x, 0.0, 0.0, 0.0];
                for l in 2..=4 {
                    p[l] = ((2 * l - 1) as f64 * x * p[l - 1] - (l - 1) as f64 * p[l - 2]) / l as f64;
                }
                (0..=order.min(sh::MAX_ORDER))
                    .map(|l| sh::clamped_cosine_band(l) * (2 * l + 1) as f64 / (4.0 * std::f64::consts::PI) * p[l])
                    .sum()
            }
        }
    }

    /// The mean of `S(N . L)` over all normals (`N . L` uniform on
    /// `[-1, 1]`) for one light of intensity 1: 1/2 hemispherical, 1/4
    /// GCHS and exact diffuse, and 1/4 for SH too (its band 0, the mean,
    /// is the clamped cosine's own); 0 for plain FVR.
    pub fn mean_response(self) -> f64 {
        match self {
            ShadingModel::None => 0.0,
            ShadingModel::Hemispherical => 0.5,
            ShadingModel::Gchs | ShadingModel::Diffuse => 0.25,
            ShadingModel::Sh { .. } => sh::clamped_cosine_band(0) / (4.0 * std::f64::consts::PI),
        }
    }
}

impl fmt::Display for ShadingModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ShadingModel::None => write!(f, "none"),
            ShadingModel::Hemispherical => write!(f, "hemispherical"),
            ShadingModel::Gchs => write!(f, "gchs"),
            ShadingModel::Sh { order } => write!(f, "sh order {order}"),
            ShadingModel::Diffuse => write!(f, "diffuse"),
        }
    }
}

impl FromStr for ShadingModel {
    type Err = String;
    /// `none`, `hemispherical`, `gchs`, `sh` (order 2; `sh2`, `sh4`) or `diffuse`.
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "none" => ShadingModel::None,
            "hemispherical" | "hemi" => ShadingModel::Hemispherical,
            "gchs" => ShadingModel::Gchs,
            "sh" | "sh2" => ShadingModel::Sh { order: 2 },
            "sh4" => ShadingModel::Sh { order: 4 },
            "diffuse" => ShadingModel::Diffuse,
            other => {
                return Err(format!(
                    "unknown shading '{other}': use none, hemispherical, gchs, sh, sh4 or diffuse"
                ))
            }
        })
    }
}

/// A directional light: unit `direction` towards the light, `intensity`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// Unit vector from the scene towards the light.
    pub direction: DVec3,
    /// Radiant intensity (the diffuse weight multiplies it).
    pub intensity: f64,
}

impl Light {
    /// A light towards `direction` (normalised here) of `intensity`.
    pub fn new(direction: DVec3, intensity: f64) -> Result<Self, ShadingError> {
        let len = direction.length();
        if !(len.is_finite() && len > 1e-300) {
            return Err(ShadingError::BadLight(direction.to_array()));
        }
        if !(intensity.is_finite() && intensity >= 0.0) {
            return Err(ShadingError::BadIntensity(intensity));
        }
        Ok(Self {
            direction: direction / len,
            intensity,
        })
    }

    /// A light of intensity 1 from the scene towards `(x, y, z)`. A zero or
    /// non-finite direction is kept as given and refused where the scene is
    /// validated ([`Scene::validate`], which every renderer calls).
    pub fn towards(x: f64, y: f64, z: f64) -> Self {
        let d = DVec3::new(x, y, z);
        Self::new(d, 1.0).unwrap_or(Self {
            direction: d,
            intensity: 1.0,
        })
    }
}

/// Everything that decides the emission of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The shading function.
    pub model: ShadingModel,
    /// `ka`, the weight of `f` (paper default 0.3).
    pub ambient: f64,
    /// `kd`, the weight of the diffuse term.
    pub diffuse: f64,
    /// `s`, the gradient smoothing std in world units.
    pub smoothing: f64,
    /// Directional lights.
    pub lights: Vec<Light>,
    /// Environment lighting (SH only), already projected onto the bands.
    pub environment: Option<ShLighting>,
    /// Depth-cue strength `C`, 0..=1.
    pub depth_cue: f64,
    /// `t`, the gradient noise floor in the volume's value unit per world
    /// unit (0: none): the diffuse part sees `max(|grad_s f| - t, 0)`, the
    /// normal kept, so the background's noise does not light the volume's
    /// box ([`AutoNoiseFloor`] estimates it).
    pub noise_floor: f64,
}

impl Scene {
    /// A scene of `model` with ambient 0.3, diffuse 1, gradient smoothing of
    /// one world unit, no depth cue and no lights (add them with
    /// [`Scene::light`]).
    pub fn shaded(model: ShadingModel) -> Self {
        Self {
            model,
            ..Self::unshaded(1.0)
        }
    }

    /// Spherical-harmonic shading of `order` (2 or 4).
    pub fn sh(order: usize) -> Self {
        Self::shaded(ShadingModel::Sh { order })
    }

    /// Gamma-corrected hemispherical shading.
    pub fn gchs() -> Self {
        Self::shaded(ShadingModel::Gchs)
    }

    /// The scene with `light` added.
    pub fn light(mut self, light: Light) -> Self {
        self.lights.push(light);
        self
    }

    /// The scene with depth cue `cue` (0: none, 1: the far side black).
    pub fn depth_cue(mut self, cue: f64) -> Self {
        self.depth_cue = cue;
        self
    }

    /// The scene with ambient weight `ka`.
    pub fn ambient(mut self, ka: f64) -> Self {
        self.ambient = ka;
        self
    }

    /// The scene with diffuse weight `kd`.
    pub fn diffuse(mut self, kd: f64) -> Self {
        self.diffuse = kd;
        self
    }

    /// The scene with gradient smoothing `s` (std of the Gaussian applied
    /// before the gradient, world units).
    pub fn smoothing(mut self, s: f64) -> Self {
        self.smoothing = s;
        self
    }

    /// The scene with gradient noise floor `t` (0: none; see
    /// [`Scene::noise_floor`]).
    pub fn noise_floor(mut self, t: f64) -> Self {
        self.noise_floor = t;
        self
    }

    /// Plain FVR (`e = f`) with smoothing `s`.
    pub fn unshaded(smoothing: f64) -> Self {
        Self {
            model: ShadingModel::None,
            ambient: 0.3,
            diffuse: 1.0,
            smoothing,
            lights: Vec::new(),
            environment: None,
            depth_cue: 0.0,
            noise_floor: 0.0,
        }
    }

    /// `(|g| - t)+ / |g|`: the factor the noise floor scales a smoothed
    /// gradient `g` of magnitude `m` by (1 without a floor, 0 at or below it).
    #[inline]
    pub fn floor_factor(&self, m: f64) -> f64 {
        floor_factor(self.noise_floor, m)
    }

    /// Checks every number and combination.
    pub fn validate(&self) -> Result<(), ShadingError> {
        let check = |name: &'static str, v: f64, ok: bool, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(ShadingError::BadParameter {
                    name,
                    value: v,
                    expected,
                })
            }
        };
        check("ambient", self.ambient, self.ambient.is_finite(), "finite")?;
        check("diffuse", self.diffuse, self.diffuse.is_finite(), "finite")?;
        check(
            "smoothing",
            self.smoothing,
            self.smoothing.is_finite() && self.smoothing >= 0.0,
            "finite and >= 0 (world units)",
        )?;
        check(
            "depth cue",
            self.depth_cue,
            (0.0..=1.0).contains(&self.depth_cue),
            "between 0 and 1",
        )?;
        check(
            "noise floor",
            self.noise_floor,
            self.noise_floor.is_finite() && self.noise_floor >= 0.0,
            "finite and >= 0 (value units per world unit)",
        )?;

        for l in &self.lights {
            Light::new(l.direction, l.intensity)?;
        }
        if let ShadingModel::Sh { order } = self.model {
            if order != 2 && order != 4 {
                return Err(ShadingError::BadShOrder(order));
            }
        } else if self.environment.is_some() {
            return Err(ShadingError::EnvironmentNeedsSh(self.model));
        }
        Ok(())
    }

    /// The direct (spatial-domain) shading of one point: `ka f + kd (|grad| - t)+ S`
    /// for gradient `grad = grad_s f` (no depth cue), or `f` for
    /// [`ShadingModel::None`]. The reference every term set is measured
    /// against. For many points use [`Scene::shader`], which builds the SH
    /// lighting once.
    pub fn shade(&self, f: f64, grad: DVec3) -> f64 {
        match self.shader() {
            Ok(s) => s.shade(f, grad),
            Err(_) => f64::NAN,
        }
    }

    /// The scene's shading function with its lighting evaluated once.
    pub fn shader(&self) -> Result<Shader<'_>, ShadingError> {
        let sh = match self.model {
            ShadingModel::Sh { order } => Some(self.sh_lighting(order)?),
            _ => None,
        };
        Ok(Shader { scene: self, sh })
    }

    /// The SH radiance of every light and the environment.
    pub fn sh_lighting(&self, order: usize) -> Result<ShLighting, ShadingError> {
        let mut total = ShLighting::zero(order)?;
        for l in &self.lights {
            total.add(&ShLighting::directional(order, l.direction, l.intensity)?);
        }
        if let Some(env) = &self.environment {
            let mut e = env.clone();
            // Keep bands 0..=order only.
            if e.order() > order {
                e = ShLighting::from_coefficients(order, e.coefficients()[..sh::coefficient_count(order)].to_vec())?;
            }
            total.add(&e);
        }
        Ok(total)
    }
}

/// [`Scene::shade`] with the lighting prepared: cheap per point.
#[derive(Debug, Clone)]
pub struct Shader<'a> {
    scene: &'a Scene,
    sh: Option<ShLighting>,
}

impl Shader<'_> {
    /// `ka f + kd (|grad| - t)+ S(N . L)` (or `f` for [`ShadingModel::None`]).
    pub fn shade(&self, f: f64, grad: DVec3) -> f64 {
        let sc = self.scene;
        if sc.model == ShadingModel::None {
            return f;
        }
        let full = grad.length();
        let m = full * sc.floor_factor(full);
        if m.is_nan() || m <= 0.0 {
            return sc.ambient * f;
        }
        let n = -grad / full;
        let diffuse = match &self.sh {
            Some(light) => light.irradiance(n),
            None => sc
                .lights
                .iter()
                .map(|l| l.intensity * sc.model.response(n.dot(l.direction)))
                .sum(),
        };
        sc.ambient * f + sc.diffuse * m * diffuse
    }
}

/// One light-independent term volume.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Term {
    /// The density `f` itself.
    Density,
    /// `|grad_s f|`.
    GradientMagnitude,
    /// `f_i`, a component of the floored gradient (axes 0, 1, 2 = x, y,
    /// z): with a noise floor the linear part no longer comes from the
    /// density's spectrum.
    Linear(usize),
    /// `|grad_s f| Y_lm(N)`.
    Harmonic {
        /// Band.
        l: usize,
        /// Order within the band.
        m: isize,
    },
    /// `|grad_s f| sum_j I_j S(N . L_j)` for the term set's fixed lights.
    Baked,
}

impl Term {
    /// The term's value at a voxel with density `f` and smoothed gradient
    /// `g`; `baked` evaluates [`Term::Baked`].
    pub fn value(&self, f: f64, g: DVec3, baked: &dyn Fn(DVec3) -> f64) -> f64 {
        if *self == Term::Density {
            return f;
        }
        let m = g.length();
        if m.is_nan() || m <= 0.0 {
            return 0.0;
        }
        let a = g.to_array();
        match *self {
            Term::Density => f,
            Term::GradientMagnitude => m,
            Term::Linear(i) => a[i],
            Term::Harmonic { l, m: mm } => {
                let mut y = [0.0; sh::coefficient_count(sh::MAX_ORDER)];
                sh::eval_basis(l, -g / m, &mut y);
                m * y[sh::index(l, mm)]
            }
            Term::Baked => m * baked(-g / m),
        }
    }
}

impl fmt::Display for Term {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const AX: [char; 3] = ['x', 'y', 'z'];
        match *self {
            Term::Density => write!(f, "f"),
            Term::GradientMagnitude => write!(f, "|grad f|"),
            Term::Linear(i) => write!(f, "f{}", AX[i]),
            Term::Harmonic { l, m } => write!(f, "|grad f| Y({l},{m})"),
            Term::Baked => write!(f, "baked shading"),
        }
    }
}

/// GCHS's zonal SH factors `a_l = 4 pi c_l / (2l + 1)`, from its Legendre
/// series `((1 + x)/2)^3 = P0/4 + 9 P1/20 + P2/4 + P3/20` and the addition
/// theorem: `S(N.L) = sum_l a_l sum_m Y_lm(L) Y_lm(N)`, exactly.
const GCHS_BANDS: [f64; 4] = [
    std::f64::consts::PI,
    3.0 * std::f64::consts::PI / 5.0,
    std::f64::consts::PI / 5.0,
    std::f64::consts::PI / 35.0,
];

/// `(m - t)+ / m`: the noise floor's factor for a gradient of magnitude `m`.
#[inline]
fn floor_factor(t: f64, m: f64) -> f64 {
    if t <= 0.0 {
        1.0
    } else if m > t {
        (m - t) / m
    } else {
        0.0
    }
}

/// The term volumes a scene needs and how to weight them per frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TermSet {
    model: ShadingModel,
    terms: Vec<Term>,
    smoothing: f64,
    /// The gradient noise floor the volumes are built with.
    noise_floor: f64,
    /// The lights a baked term holds.
    baked_lights: Vec<Light>,
}

impl TermSet {
    /// The fewest term volumes that render `scene`. GCHS is baked for the
    /// scene's lights unless `relightable` (then 14 volumes that serve any
    /// light: its SH bands 0 to 3); exact diffuse is always baked. With a
    /// noise floor the models whose linear part comes from the density's
    /// spectrum (hemispherical, relightable GCHS, SH) take the floored
    /// gradient's three components as volumes instead.
    pub fn plan(scene: &Scene, relightable: bool) -> Result<Self, ShadingError> {
        Self::plan_floored(scene, relightable, scene.noise_floor > 0.0)
    }

    /// [`TermSet::plan`], with the floored gradient's linear volumes when
    /// `floored` (a plan made before an automatic floor is measured).
    pub(crate) fn plan_floored(scene: &Scene, relightable: bool, floored: bool) -> Result<Self, ShadingError> {
        scene.validate()?;
        use Term::*;
        let mut terms = match scene.model {
            ShadingModel::None => vec![Density],
            ShadingModel::Hemispherical => vec![Density, GradientMagnitude],
            // S is a cubic in N.L: SH bands 0 to 3, band 1 linear in g.
            ShadingModel::Gchs if relightable => {
                let mut t = vec![Density, GradientMagnitude];
                for l in 2..=3 {
                    for m in -(l as isize)..=(l as isize) {
                        t.push(Harmonic { l, m });
                    }
                }
                t
            }
            ShadingModel::Gchs | ShadingModel::Diffuse => vec![Density, Baked],
            ShadingModel::Sh { order } => {
                let mut t = vec![Density, GradientMagnitude];
                for l in (2..=order).step_by(2) {
                    for m in -(l as isize)..=(l as isize) {
                        t.push(Harmonic { l, m });
                    }
                }
                t
            }
        };
        if floored && terms.contains(&GradientMagnitude) {
            terms.extend((0..3).map(Linear));
        }
        let baked_lights = if terms.contains(&Baked) {
            scene.lights.clone()
        } else {
            Vec::new()
        };
        Ok(Self {
            model: scene.model,
            terms,
            smoothing: scene.smoothing,
            noise_floor: if scene.model.is_shaded() {
                scene.noise_floor
            } else {
                0.0
            },
            baked_lights,
        })
    }

    /// The terms, in spectrum order.
    pub fn terms(&self) -> &[Term] {
        &self.terms
    }

    /// The shading model the set was planned for.
    pub fn model(&self) -> ShadingModel {
        self.model
    }

    /// The gradient smoothing the volumes use.
    pub fn smoothing(&self) -> f64 {
        self.smoothing
    }

    /// The gradient noise floor the volumes are built with (0: none).
    pub fn noise_floor(&self) -> f64 {
        self.noise_floor
    }

    /// The smoothed gradient the term volumes are built from: `grad_s f`
    /// at the set's smoothing.
    pub fn gradient(&self, volume: &Volume, progress: impl FnMut(f64)) -> Result<Gradient, ShadingError> {
        Ok(smoothed_gradient(volume, self.smoothing, progress)?)
    }

    /// Whether the set can render `scene` without rebuilding its volumes
    /// (same model, smoothing and noise floor, and for baked terms the same
    /// lights).
    pub fn serves(&self, scene: &Scene) -> bool {
        let baked_ok = !self.terms.contains(&Term::Baked) || self.baked_lights == scene.lights;
        let model_ok = self.model == scene.model || (!self.model.is_shaded() && !scene.model.is_shaded());
        let gradient_ok =
            self.terms.len() == 1 || (self.smoothing == scene.smoothing && self.noise_floor == scene.noise_floor);
        model_ok && gradient_ok && baked_ok
    }

    /// The term volumes for `volume` (the smoothed gradient is computed
    /// once when any term needs it). `progress` gets the fraction done.
    pub fn build_volumes(&self, volume: &Volume, progress: impl FnMut(f64)) -> Result<Vec<Volume>, ShadingError> {
        self.build_volumes_with(volume, None, progress)
    }

    /// [`TermSet::build_volumes`] with the gradient already computed
    /// ([`TermSet::gradient`]), when one is given.
    pub fn build_volumes_with(
        &self,
        volume: &Volume,
        gradient: Option<&Gradient>,
        mut progress: impl FnMut(f64),
    ) -> Result<Vec<Volume>, ShadingError> {
        let needs_gradient = self.terms.iter().any(|t| *t != Term::Density);
        let computed: Option<Gradient>;
        let gradient: Option<&Gradient> = match gradient {
            Some(g) if needs_gradient => {
                if g.smoothing != self.smoothing || g.components[0].dims() != volume.dims() {
                    return Err(ShadingError::GradientMismatch {
                        smoothing: g.smoothing,
                        want: self.smoothing,
                    });
                }
                Some(g)
            }
            None if needs_gradient => {
                computed = Some(self.gradient(volume, |f| progress(0.6 * f))?);
                computed.as_ref()
            }
            _ => None,
        };
        let model = self.model;
        let lights = &self.baked_lights;
        let baked = |n: DVec3| -> f64 {
            lights
                .iter()
                .map(|l| l.intensity * model.response(n.dot(l.direction)))
                .sum()
        };
        let n = self.terms.len();
        let mut out = Vec::with_capacity(n);
        for (i, term) in self.terms.iter().enumerate() {
            let v = match (term, gradient) {
                (Term::Density, _) | (_, None) => volume.clone(),
                (term, Some(g)) => {
                    let src = volume.as_slice();
                    let t = self.noise_floor;
                    let mut values = vec![0.0f32; src.len()];
                    values.par_iter_mut().enumerate().for_each(|(idx, o)| {
                        let gv = DVec3::from_array(g.at_index(idx));
                        let gv = gv * floor_factor(t, gv.length());
                        *o = term.value(src[idx] as f64, gv, &baked) as f32;
                    });
                    Volume::from_vec(volume.dims(), volume.spacing(), values).expect("same dimensions as the input")
                }
            };
            out.push(v);
            progress(if needs_gradient {
                0.6 + 0.4 * (i + 1) as f64 / n as f64
            } else {
                1.0
            });
        }
        Ok(out)
    }

    /// Puts `lights` in place of `scene`'s lights and their weights into
    /// `weights` ([`TermSet::weights`]); the old lights go to `spare`, so
    /// relighting allocates nothing once the vectors have held as many
    /// lights. Refused (the volumes serve fixed lights only, a light is
    /// bad): `scene` and `weights` stay as they were.
    pub fn relight(
        &self,
        scene: &mut Scene,
        lights: &[Light],
        spare: &mut Vec<Light>,
        weights: &mut [TermWeight],
    ) -> Result<(), ShadingError> {
        spare.clear();
        spare.extend_from_slice(lights);
        std::mem::swap(&mut scene.lights, spare);
        if let Err(e) = self.weights(scene, weights) {
            std::mem::swap(&mut scene.lights, spare);
            let _ = self.weights(scene, weights);
            return Err(e);
        }
        Ok(())
    }

    /// The per-frame weights of the terms for `scene` into `out` (one per
    /// term). Allocates nothing, so a viewer can relight every frame.
    pub fn weights(&self, scene: &Scene, out: &mut [TermWeight]) -> Result<(), ShadingError> {
        scene.validate()?;
        if out.len() != self.terms.len() {
            return Err(ShadingError::WeightCount {
                got: out.len(),
                want: self.terms.len(),
            });
        }
        if !self.serves(scene) {
            return Err(ShadingError::Stale {
                built: self.describe(),
                wanted: format!(
                    "{} (smoothing {}, noise floor {}, {} lights)",
                    scene.model,
                    scene.smoothing,
                    scene.noise_floor,
                    scene.lights.len()
                ),
            });
        }
        out.iter_mut().for_each(|w| *w = TermWeight::constant(0.0));
        let (ka, kd) = (scene.ambient, scene.diffuse);
        let index = |t: Term| self.terms.iter().position(|&x| x == t);
        let density = index(Term::Density).expect("every set holds the density");
        if !scene.model.is_shaded() {
            out[density] = TermWeight::constant(1.0);
            return Ok(());
        }
        out[density].constant = ka;
        match scene.model {
            ShadingModel::None => {}
            ShadingModel::Hemispherical => {
                // kd |g| (1 + N.L)/2 = kd/2 |g| - kd/2 g.L
                let gm = index(Term::GradientMagnitude).expect("planned");
                for l in &scene.lights {
                    out[gm].constant += 0.5 * kd * l.intensity;
                    out[density].gradient -= 0.5 * kd * l.intensity * l.direction;
                }
            }
            ShadingModel::Gchs | ShadingModel::Diffuse if self.terms.contains(&Term::Baked) => {
                out[index(Term::Baked).expect("planned")].constant = kd;
            }
            ShadingModel::Diffuse => unreachable!("diffuse is always planned baked"),
            ShadingModel::Gchs => self.harmonic_weights(scene, 3, |l| GCHS_BANDS[l], out),
            ShadingModel::Sh { order } => self.harmonic_weights(scene, order, sh::clamped_cosine_band, out),
        }
        // A floored set holds the linear part as volumes of its own.
        if let Some(first) = index(Term::Linear(0)) {
            let g = std::mem::replace(&mut out[density].gradient, DVec3::ZERO).to_array();
            for (a, ga) in g.into_iter().enumerate() {
                out[first + a].constant = ga;
            }
        }
        Ok(())
    }

    /// The weights of a response zonal in `N.L` held as SH bands
    /// `0..=order`: `S(N.L) = sum_l a_l sum_m Y_lm(L) Y_lm(N)` with
    /// `a_l = band(l)` (the addition theorem), so `kd |g| S = kd sum_lm E_lm |g| Y_lm(N)`,
    /// `E_lm = a_l (sum_j I_j Y_lm(L_j) + env_lm)`; band 1 is
    /// `|g| Y_1m(N) = -c3 g_axis`, the density's gradient weight.
    fn harmonic_weights(&self, scene: &Scene, order: usize, band: impl Fn(usize) -> f64, out: &mut [TermWeight]) {
        let index = |t: Term| self.terms.iter().position(|&x| x == t);
        let density = index(Term::Density).expect("every set holds the density");
        let kd = scene.diffuse;
        // On the stack: a viewer relights every frame.
        let count = sh::coefficient_count(order);
        let mut e = [0.0; sh::coefficient_count(sh::MAX_ORDER)];
        let mut y = [0.0; sh::coefficient_count(sh::MAX_ORDER)];
        for l in &scene.lights {
            sh::eval_basis(order, l.direction, &mut y);
            e[..count].iter_mut().zip(&y).for_each(|(e, y)| *e += l.intensity * y);
        }
        if let Some(env) = &scene.environment {
            e.iter_mut()
                .zip(env.coefficients())
                .take(count)
                .for_each(|(e, c)| *e += c);
        }
        for l in 0..=order {
            let a = band(l);
            e[l * l..(l + 1) * (l + 1)].iter_mut().for_each(|c| *c *= a);
        }
        let gm = index(Term::GradientMagnitude).expect("planned");
        out[gm].constant = kd * e[0] * 0.5 / std::f64::consts::PI.sqrt();
        let c3 = (3.0 / (4.0 * std::f64::consts::PI)).sqrt();
        let e1 = DVec3::new(e[sh::index(1, 1)], e[sh::index(1, -1)], e[sh::index(1, 0)]);
        out[density].gradient = -kd * c3 * e1;
        for (t, w) in self.terms.iter().zip(out.iter_mut()) {
            if let Term::Harmonic { l, m } = *t {
                w.constant = kd * e[sh::index(l, m)];
            }
        }
    }

    /// The frame's emission for `scene` with `weights` from [`TermSet::weights`].
    pub fn emission<'a>(&self, scene: &Scene, weights: &'a [TermWeight]) -> Emission<'a> {
        Emission {
            weights,
            gradient_smoothing: self.smoothing,
            depth_cue: scene.depth_cue,
        }
    }

    /// One line: the model, how many volumes, and how.
    pub fn describe(&self) -> String {
        let how = if self.terms.contains(&Term::Baked) {
            ", baked for fixed lights"
        } else if self.model == ShadingModel::Gchs {
            ", relightable"
        } else {
            ""
        };
        let n = self.terms.len();
        let plural = if n == 1 { "" } else { "s" };
        let floor = if self.noise_floor > 0.0 {
            format!(", noise floor {:.4}", self.noise_floor)
        } else {
            String::new()
        };
        format!("{} ({n} term volume{plural}{how}{floor})", self.model)
    }
}

/// The diffuse weight that balances the diffuse part against the ambient
/// one: `kd = 0.3 mean f / (S_mean mean |grad_s f|)` over the volume, with
/// `S_mean` the model's mean response ([`ShadingModel::mean_response`]),
/// so that with one light of intensity 1 the diffuse emission averages the
/// paper's ambient emission `0.3 f` whatever the volume's size, units and
/// value range and whatever the scene's own `ka` (`kd = 1` lets the density
/// outweigh a head's diffuse part ninefold). The means are over every
/// voxel, world units; `|grad_s f|` is taken above the scene's noise floor,
/// as the diffuse part sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoDiffuse {
    /// The weight, or 1 when a mean is not positive.
    pub kd: f64,
    /// The mean density.
    pub mean_density: f64,
    /// The mean smoothed gradient magnitude (above the noise floor).
    pub mean_gradient: f64,
    /// The model's mean response `S_mean`.
    pub mean_response: f64,
}

impl AutoDiffuse {
    /// The ambient weight the diffuse part is balanced against: the paper's.
    pub const REFERENCE_AMBIENT: f64 = 0.3;

    /// The weight for `scene`'s model and noise floor on `volume`, whose
    /// smoothed gradient is `gradient`.
    pub fn of(volume: &Volume, gradient: &Gradient, scene: &Scene) -> Self {
        let noise_floor = scene.noise_floor;
        let n = volume.len().max(1) as f64;
        let mean_density = volume.summary().sum / n;
        let [gx, gy, gz] = &gradient.components;
        let mean_gradient = (gx.as_slice(), gy.as_slice(), gz.as_slice())
            .into_par_iter()
            .map(|(&x, &y, &z)| (DVec3::new(x as f64, y as f64, z as f64).length() - noise_floor).max(0.0))
            .sum::<f64>()
            / n;
        let mean_response = scene.model.mean_response();
        let kd = if mean_density > 0.0 && mean_gradient > 0.0 && mean_response > 0.0 {
            Self::REFERENCE_AMBIENT * mean_density / (mean_response * mean_gradient)
        } else {
            1.0
        };
        Self {
            kd,
            mean_density,
            mean_gradient,
            mean_response,
        }
    }

    /// The weight for `scene` on `volume`, its smoothed gradient computed.
    pub fn compute(volume: &Volume, scene: &Scene) -> Result<Self, ShadingError> {
        Ok(Self::of(
            volume,
            &smoothed_gradient(volume, scene.smoothing, |_| {})?,
            scene,
        ))
    }
}

/// The gradient noise floor measured on a volume's background: a scanner's
/// noise has a gradient too, so `kd |grad_s f| S` would light every voxel
/// of the air and fill the volume's box with a fog whose faces show in the
/// image (in ray casting too: it is the emission model). The floor is
/// [`AutoNoiseFloor::FACTOR`] times the median `|grad_s f|` over the
/// background's voxels: those within three noise deviations of the
/// background level ([`Volume::background`], the border's median), the
/// deviation being the border's median absolute deviation x 1.4826 (the
/// std of Gaussian noise). A background without noise (a template's mask,
/// a phantom: a border of one value, to [`AutoNoiseFloor::NOISE_RESOLUTION`])
/// gets no floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutoNoiseFloor {
    /// The floor `t`, value units per world unit (0: none).
    pub threshold: f64,
    /// The background level.
    pub background: f64,
    /// The background's noise deviation (robust std).
    pub noise: f64,
    /// How many voxels were taken as the background.
    pub voxels: usize,
    /// Their median smoothed gradient magnitude.
    pub median_gradient: f64,
}

impl AutoNoiseFloor {
    /// The floor in medians of the background's `|grad_s f|`: for Gaussian
    /// noise the smoothed gradient is a 3-vector of normals, whose
    /// magnitude has its median at 1.54 of their std and exceeds 4.6 (three
    /// medians) with probability 4e-4, so the fog goes while edges, tens of
    /// noise deviations strong, lose a few percent.
    pub const FACTOR: f64 = 3.0;

    /// Gaussian noise's std in median absolute deviations.
    const MAD_TO_STD: f64 = 1.4826;

    /// Deviations below this fraction of the volume's largest deviation
    /// from the background are rounding (f32 keeps 6e-8), or a phantom's
    /// tails, not noise: a scanner's noise is thousands of times stronger.
    pub const NOISE_RESOLUTION: f64 = 1e-5;

    /// The background level and its noise deviation, from the border alone
    /// (cheap: whether a floor will be needed, before the gradient exists).
    pub fn background_noise(volume: &Volume) -> (f64, f64) {
        let summary = volume.summary();
        let level = summary.background;
        let noise = Self::MAD_TO_STD * summary.border_mad;
        let (lo, hi) = (summary.min, summary.max);
        let range = (hi as f64 - level).abs().max((lo as f64 - level).abs());
        (
            level,
            if noise > Self::NOISE_RESOLUTION * range {
                noise
            } else {
                0.0
            },
        )
    }

    /// The floor of `volume` whose smoothed gradient is `gradient`.
    pub fn of(volume: &Volume, gradient: &Gradient) -> Self {
        let (background, noise) = Self::background_noise(volume);
        let mut out = Self {
            threshold: 0.0,
            background,
            noise,
            voxels: 0,
            median_gradient: 0.0,
        };
        if noise.is_nan() || noise <= 0.0 {
            return out;
        }
        let [gx, gy, gz] = &gradient.components;
        let band = 3.0 * noise;
        let mut mags: Vec<f32> = (volume.as_slice(), gx.as_slice(), gy.as_slice(), gz.as_slice())
            .into_par_iter()
            .filter(|(v, ..)| (**v as f64 - background).abs() <= band)
            .map(|(_, &x, &y, &z)| DVec3::new(x as f64, y as f64, z as f64).length() as f32)
            .collect();
        out.voxels = mags.len();
        out.median_gradient = crate::volume::median(&mut mags);
        out.threshold = Self::FACTOR * out.median_gradient;
        out
    }
}

impl fmt::Display for AutoNoiseFloor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.noise > 0.0 {
            write!(
                f,
                "{:.4} (auto: {} x the median |grad f| {:.4} of {} background voxels, noise {:.4} around {:.4})",
                self.threshold,
                Self::FACTOR,
                self.median_gradient,
                self.voxels,
                self.noise,
                self.background
            )
        } else {
            write!(
                f,
                "0 (auto: the background, {:.4} at the border, has no noise)",
                self.background
            )
        }
    }
}

impl fmt::Display for AutoDiffuse {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:.4} (auto: {} x mean density {:.4} / (mean response {} x mean |grad f| {:.4}))",
            self.kd,
            Self::REFERENCE_AMBIENT,
            self.mean_density,
            self.mean_response,
            self.mean_gradient
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auto_diffuse_is_the_ratio_of_the_means() {
        // f alternates 1 and 3 (mean 2); the gradient is (3c, 4c, 0) with c
        // alternating 1 and 2 (|g| 5 and 10, mean 7.5): for SH (mean
        // response 1/4) kd = 0.3 x 2 / (7.5 / 4); hemispherical (1/2) half
        // of that; a floor of 2 leaves |g| 3 and 8 (mean 5.5).
        let dims = [4, 3, 2];
        let n = 24;
        let f: Vec<f32> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { 3.0 }).collect();
        let c = |i: usize| if i % 2 == 0 { 1.0f32 } else { 2.0 };
        let comp = |k: f32| Volume::from_vec(dims, [1.0; 3], (0..n).map(|i| k * c(i)).collect()).unwrap();
        let volume = Volume::from_vec(dims, [1.0; 3], f).unwrap();
        let g = Gradient {
            components: [comp(3.0), comp(4.0), comp(0.0)],
            smoothing: 1.0,
        };
        let sh = Scene::sh(2);
        let a = AutoDiffuse::of(&volume, &g, &sh);
        assert!((a.mean_density - 2.0).abs() < 1e-12, "{a:?}");
        assert!((a.mean_gradient - 7.5).abs() < 1e-12, "{a:?}");
        assert!((a.kd - 0.3 * 2.0 / (0.25 * 7.5)).abs() < 1e-12, "{a:?}");
        let hemi = AutoDiffuse::of(&volume, &g, &Scene::shaded(ShadingModel::Hemispherical));
        assert!((hemi.kd - 0.3 * 2.0 / (0.5 * 7.5)).abs() < 1e-12, "{hemi:?}");
        let floored = AutoDiffuse::of(&volume, &g, &sh.clone().noise_floor(2.0));
        assert!((floored.mean_gradient - 5.5).abs() < 1e-12, "{floored:?}");
        // A flat volume has no gradient: kd falls back to 1.
        let flat = Gradient {
            components: [comp(0.0), comp(0.0), comp(0.0)],
            smoothing: 1.0,
        };
        assert_eq!(AutoDiffuse::of(&volume, &flat, &sh).kd, 1.0);
    }

    #[test]
    fn mean_responses_are_the_averages_over_the_sphere() {
        // N . L is uniform on [-1, 1] for uniform normals: the midpoint sum
        // of S over 2e5 cells (error ~1e-11 for the smooth models, the
        // diffuse kink at 0 falls on a cell edge).
        let n = 200_000;
        for model in [
            ShadingModel::Hemispherical,
            ShadingModel::Gchs,
            ShadingModel::Diffuse,
            ShadingModel::Sh { order: 2 },
            ShadingModel::Sh { order: 4 },
        ] {
            let mean = (0..n)
                .map(|i| model.response(-1.0 + (i as f64 + 0.5) * 2.0 / n as f64))
                .sum::<f64>()
                / n as f64;
            assert!((mean - model.mean_response()).abs() < 1e-9, "{model}: {mean}");
        }
    }

    fn scene(model: ShadingModel) -> Scene {
        Scene {
            model,
            ambient: 0.3,
            diffuse: 0.9,
            smoothing: 1.0,
            lights: vec![
                Light::new(DVec3::new(1.0, 0.4, -0.6), 1.0).unwrap(),
                Light::new(DVec3::new(-0.3, 0.8, 0.5), 0.6).unwrap(),
            ],
            environment: None,
            depth_cue: 0.0,
            noise_floor: 0.0,
        }
    }

    /// The weighted terms, evaluated point-wise (gradient parts as
    /// `g_t . grad`), must reproduce the direct shading of every model:
    /// this checks the coefficient algebra of each expansion, and the
    /// counting in the table of the module docs.
    #[test]
    fn weighted_terms_reproduce_the_direct_shading() {
        let models = [
            (ShadingModel::None, false, 1),
            (ShadingModel::Hemispherical, false, 2),
            (ShadingModel::Gchs, false, 2),
            (ShadingModel::Gchs, true, 14),
            (ShadingModel::Sh { order: 2 }, false, 7),
            (ShadingModel::Sh { order: 4 }, false, 16),
            (ShadingModel::Diffuse, false, 2),
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for (model, relight, count) in models {
            let sc = scene(model);
            let set = TermSet::plan(&sc, relight).unwrap();
            assert_eq!(set.terms().len(), count, "{model}");
            let mut w = vec![TermWeight::constant(0.0); count];
            set.weights(&sc, &mut w).unwrap();
            let baked = |n: DVec3| -> f64 {
                sc.lights
                    .iter()
                    .map(|l| l.intensity * model.response(n.dot(l.direction)))
                    .sum()
            };
            let mut worst = 0.0f64;
            for _ in 0..200 {
                let f = rnd();
                let g = DVec3::new(rnd(), rnd(), rnd()) * 3.0;
                let got: f64 = set
                    .terms()
                    .iter()
                    .zip(&w)
                    .map(|(t, w)| w.constant * t.value(f, g, &baked) + w.gradient.dot(g))
                    .sum();
                worst = worst.max((got - sc.shade(f, g)).abs());
            }
            assert!(worst < 1e-12, "{model} relight {relight}: {worst:e}");
        }
    }

    #[test]
    fn sh_response_is_the_series_of_one_light() {
        // The zonal form in `response` against the SH irradiance of a light.
        let l = DVec3::new(0.2, -0.5, 0.8).normalize();
        for order in [2, 4] {
            let light = ShLighting::directional(order, l, 1.0).unwrap();
            for i in 0..50 {
                let n = DVec3::new((i as f64).sin(), (i as f64 * 1.7).cos(), 0.3 * i as f64 - 7.0).normalize();
                let want = light.irradiance(n);
                let got = ShadingModel::Sh { order }.response(n.dot(l));
                assert!((got - want).abs() < 1e-12, "order {order}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn zero_gradient_gives_bounded_terms_and_bad_lights_are_errors() {
        let none = |_: DVec3| 1.0;
        for t in TermSet::plan(&scene(ShadingModel::Gchs), true).unwrap().terms() {
            let v = t.value(0.5, DVec3::ZERO, &none);
            assert!(v.is_finite());
            let tiny = t.value(0.5, DVec3::new(1e-30, -1e-30, 2e-30), &none);
            assert!(
                tiny.is_finite() && (*t == Term::Density || tiny.abs() < 1e-29),
                "{t}: {tiny}"
            );
        }
        assert!(Light::new(DVec3::ZERO, 1.0).is_err());
        assert!(Light::new(DVec3::new(f64::NAN, 0.0, 1.0), 1.0).is_err());
        assert!(Light::new(DVec3::X, -1.0).is_err());
        let mut s = scene(ShadingModel::Hemispherical);
        s.depth_cue = 2.0;
        assert!(TermSet::plan(&s, false).is_err());
    }
}
