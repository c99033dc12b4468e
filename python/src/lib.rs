//! `fvr._fvr`: the extension module behind the `fvr` Python package.
//!
//! A thin layer over the libraries: volumes come in as numpy arrays (or
//! through the CLI's loaders), the scene and plan are built as `fvr render`
//! builds them, the spectrum is prepared once by [`Fvr::prepare`], and
//! frames come out as numpy arrays: one view through the backend's
//! renderer, a batch through [`Prepared::render_many`] on every core with
//! the interpreter released. Errors are Python exceptions: `ValueError`
//! for arguments, `OSError` for files, `RuntimeError` for a device or a
//! frame that fails.
//!
//! Conventions are the libraries': arrays are `(nz, ny, nx)` with x
//! fastest (as `.npy` input), images `(H, W)` with row 0 at the top, view
//! directions the way the rays travel, light directions towards the light.

use std::path::PathBuf;
use std::str::FromStr;
use std::sync::{Arc, Mutex, MutexGuard};

use numpy::ndarray::{Array2, Array3, ArrayView3};
use numpy::{PyArray2, PyArray3, PyReadonlyArray3};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyUserWarning, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use fvr::scene::{NoiseFloor, SceneOptions};
use fvr::Diffuse;
use fvr_core::cache::{SpectralCache, DEFAULT_MAX_BYTES};
use fvr_core::io::{DType, Endian, LoadOptions, RawLayout};
use fvr_core::kernel::KernelChoice;
use fvr_core::pipeline::{BatchLighting, Fvr, Prepared};
use fvr_core::plan::{Crop, PlanRequest, Precision};
use fvr_core::shading::{Light, ShadingModel};
use fvr_core::{DVec3, Image, ImageGeometry, View, Volume};
use fvr_gpu::{Backend, Device, SpectrumFormat};

/// A `ValueError` with `message`.
fn value_error(message: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(message.to_string())
}

/// A `RuntimeError` with `message`.
fn runtime_error(message: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(message.to_string())
}

/// A 3-vector from a Python sequence of three numbers, named `what` in errors.
fn vec3(what: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let values: Vec<f64> = v
        .extract()
        .map_err(|_| value_error(format!("{what}: expected three numbers (x, y, z)")))?;
    match values[..] {
        [x, y, z] if values.iter().all(|c| c.is_finite()) => Ok([x, y, z]),
        [_, _, _] => Err(value_error(format!("{what} {values:?}: not finite"))),
        _ => Err(value_error(format!(
            "{what}: expected three numbers (x, y, z), got {}",
            values.len()
        ))),
    }
}

/// The view of rays along `direction` with `up` on screen; without `up`,
/// `fvr render --view`'s rule (+z, or +y when looking along z).
fn make_view(direction: [f64; 3], up: Option<[f64; 3]>) -> PyResult<View> {
    let d = DVec3::from_array(direction);
    match up {
        Some(u) => View::new(d, DVec3::from_array(u)),
        None => View::looking(d),
    }
    .map_err(|e| value_error(format!("view {direction:?}: {e}")))
}

/// The samples of an aligned, native-byte-order array of a common real
/// dtype as C-order float32, converted in one pass whatever its strides;
/// `None` for any other array.
fn samples_direct(a: &Bound<'_, PyAny>) -> PyResult<Option<Array3<f32>>> {
    if !a.getattr("flags")?.getattr("aligned")?.extract::<bool>()? {
        return Ok(None);
    }
    macro_rules! convert {
        ($($t:ty),*) => {$(
            if let Ok(array) = a.extract::<PyReadonlyArray3<'_, $t>>() {
                return Ok(Some(c_order(array.as_array(), |x| x as f32)));
            }
        )*};
    }
    if let Ok(array) = a.extract::<PyReadonlyArray3<'_, f32>>() {
        return Ok(Some(array.as_array().as_standard_layout().into_owned()));
    }
    convert!(f64, i8, u8, i16, u16, i32, u32, i64, u64);
    if let Ok(array) = a.extract::<PyReadonlyArray3<'_, bool>>() {
        return Ok(Some(c_order(array.as_array(), |x| f32::from(u8::from(x)))));
    }
    Ok(None)
}

/// `f` of every sample, in C order (the view's logical order), in one pass.
fn c_order<T: Copy>(view: ArrayView3<'_, T>, f: impl Fn(T) -> f32) -> Array3<f32> {
    let samples: Vec<f32> = view.iter().map(|&x| f(x)).collect();
    Array3::from_shape_vec(view.raw_dim(), samples).expect("as many samples as the array's shape holds")
}

/// A volume: samples on a grid of `spacing` world units per voxel.
#[pyclass(name = "Volume", module = "fvr", frozen)]
pub struct PyVolume {
    volume: Arc<Volume>,
    /// Where it came from, in words.
    input: String,
}

#[pymethods]
impl PyVolume {
    /// A volume from a 3-D array of shape `(nz, ny, nx)` (x fastest, as a
    /// `.npy` file holds it) and the voxel spacing `(sx, sy, sz)` in world
    /// units. Any real dtype, byte order and layout is accepted and
    /// converted to float32; complex, empty, non-3-D and non-finite arrays
    /// are refused.
    #[new]
    #[pyo3(signature = (array, spacing = (1.0, 1.0, 1.0)))]
    fn new(py: Python<'_>, array: &Bound<'_, PyAny>, spacing: (f64, f64, f64)) -> PyResult<Self> {
        let np = py.import("numpy")?;
        let a = np.call_method1("asarray", (array,))?;
        let kind: String = a.getattr("dtype")?.getattr("kind")?.extract()?;
        if !matches!(kind.as_str(), "f" | "i" | "u" | "b") {
            let dtype = a.getattr("dtype")?.str()?.to_string();
            return Err(value_error(format!(
                "volume array: dtype {dtype} is not a real number type (use float, int, uint or bool)"
            )));
        }
        let shape: Vec<usize> = a.getattr("shape")?.extract()?;
        if shape.len() != 3 {
            return Err(value_error(format!(
                "volume array: shape {shape:?} has {} dimensions; a volume is 3-D, (nz, ny, nx)",
                shape.len()
            )));
        }
        if shape.contains(&0) {
            return Err(value_error(format!("volume array: shape {shape:?} is empty")));
        }
        let data = match samples_direct(&a)? {
            Some(data) => data,
            None => {
                // Other dtypes and byte orders, or an unaligned buffer (an
                // array unpickled by dask or multiprocessing may be
                // contiguous but unaligned, which no slice may point at):
                // numpy converts to aligned native float32 first.
                let kwargs = PyDict::new(py);
                kwargs.set_item("dtype", np.getattr("float32")?)?;
                kwargs.set_item("requirements", ["C", "A"])?;
                let converted = np.call_method("require", (a,), Some(&kwargs))?;
                let array: PyReadonlyArray3<'_, f32> = converted.extract()?;
                array.as_array().to_owned()
            }
        };
        let spacing = [spacing.0, spacing.1, spacing.2];
        let volume = Volume::new(data, spacing).map_err(|e| value_error(format!("volume: {e}")))?;
        volume
            .check_finite()
            .map_err(|e| value_error(format!("volume array: {e}")))?;
        let [nx, ny, nz] = volume.dims();
        Ok(Self {
            volume: Arc::new(volume),
            input: format!("numpy array {nz}x{ny}x{nx} (z, y, x), spacing {spacing:?}"),
        })
    }

    /// `(nz, ny, nx)`, the array's shape.
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [nx, ny, nz] = self.volume.dims();
        (nz, ny, nx)
    }

    /// `(sx, sy, sz)`, world units per voxel.
    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let [x, y, z] = self.volume.spacing();
        (x, y, z)
    }

    /// A float32 copy of the samples, shape `(nz, ny, nx)`.
    fn to_numpy<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f32>> {
        PyArray3::from_owned_array(py, self.volume.data().clone())
    }

    fn __repr__(&self) -> String {
        format!("fvr.Volume({})", self.input)
    }
}

/// Reads a volume file in any format `fvr render --input` reads (NIfTI,
/// NRRD, MetaImage, DICOM series, `.npy`, raw with `dims` and `dtype`).
/// `spacing` overrides the file's. Loader warnings become Python warnings.
#[pyfunction]
#[pyo3(signature = (path, spacing = None, dims = None, dtype = None, endian = None))]
fn load(
    py: Python<'_>,
    path: PathBuf,
    spacing: Option<(f64, f64, f64)>,
    dims: Option<(usize, usize, usize)>,
    dtype: Option<&str>,
    endian: Option<&str>,
) -> PyResult<PyVolume> {
    let raw = match (dims, dtype, endian) {
        (None, None, None) => None,
        (Some((nx, ny, nz)), dtype, endian) => Some(RawLayout {
            dims: [nx, ny, nz],
            dtype: match dtype {
                Some(d) => DType::from_str(d).map_err(|e| value_error(format!("dtype {d:?}: {e}")))?,
                None => DType::F32,
            },
            endian: match endian {
                Some(e) => Endian::from_str(e).map_err(|m| value_error(format!("endian {e:?}: {m}")))?,
                None => Endian::default(),
            },
        }),
        (None, _, _) => {
            return Err(value_error(
                "dtype and endian describe a raw file: give its dims (nx, ny, nz) too",
            ))
        }
    };
    let opts = LoadOptions {
        spacing: spacing.map(|(x, y, z)| [x, y, z]),
        raw,
        ..LoadOptions::default()
    };
    let loaded = py.detach(|| {
        let source = fvr::source::Source::open(Some(&path), opts)?;
        let (volume, warnings) = source.load()?;
        Ok::<_, fvr::Error>((source.describe(), volume, warnings))
    });
    let (input, volume, warnings) = loaded.map_err(|e| match e {
        fvr::Error::Input { .. } | fvr::Error::Io { .. } => PyOSError::new_err(e.to_string()),
        e => value_error(e),
    })?;
    for w in warnings {
        PyErr::warn(
            py,
            &py.get_type::<PyUserWarning>(),
            &std::ffi::CString::new(w).unwrap_or_default(),
            1,
        )?;
    }
    Ok(PyVolume {
        volume: Arc::new(volume),
        input,
    })
}

/// What a renderer holds between frames.
struct Frames {
    prepared: Prepared,
    renderer: fvr_gpu::Renderer,
    image: Image,
}

/// A prepared scene: the spectrum of a volume's term volumes, built once,
/// and the frame buffers its views are rendered with.
#[pyclass(name = "Renderer", module = "fvr")]
pub struct PyRenderer {
    frames: Mutex<Frames>,
    geom: ImageGeometry,
    /// Whether the default light follows each view (no `lights` given).
    follow: bool,
    /// The plan as `fvr plan --json` prints it.
    plan_json: String,
    /// Where the frames run, in words.
    backend: String,
}

/// A light from `(x, y, z)` or `(x, y, z, intensity)`.
fn light(v: &Bound<'_, PyAny>) -> PyResult<Light> {
    let values: Vec<f64> = v
        .extract()
        .map_err(|_| value_error("lights: each light is (x, y, z) or (x, y, z, intensity)"))?;
    let (d, intensity) = match values[..] {
        [x, y, z] => ([x, y, z], 1.0),
        [x, y, z, i] => ([x, y, z], i),
        _ => {
            return Err(value_error(format!(
                "lights: {values:?}: each light is (x, y, z) or (x, y, z, intensity)"
            )))
        }
    };
    Light::new(DVec3::from_array(d), intensity).map_err(|e| value_error(format!("lights: {values:?}: {e}")))
}

/// A number or the word `"auto"` (`None` for auto).
fn number_or_auto(what: &str, v: &Bound<'_, PyAny>) -> PyResult<Option<f64>> {
    if let Ok(s) = v.extract::<String>() {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(None);
        }
        return Err(value_error(format!("{what} {s:?}: expected a number or \"auto\"")));
    }
    v.extract::<f64>()
        .map(Some)
        .map_err(|_| value_error(format!("{what}: expected a number or \"auto\"")))
}

/// The spectral cache `cache` asks for: `True` the CLI's default
/// ([`fvr::spectral_cache`]: `$FVR_CACHE_DIR`, else the user's cache
/// directory; `$FVR_NO_CACHE=1` turns it off), `False` none, a path that
/// directory.
fn spectral_cache(cache: &Bound<'_, PyAny>) -> PyResult<Option<SpectralCache>> {
    let dir = match cache.extract::<bool>() {
        Ok(false) => return Ok(None),
        Ok(true) => None,
        Err(_) => Some(
            cache
                .extract::<PathBuf>()
                .map_err(|_| value_error("cache: expected True, False or a directory"))?,
        ),
    };
    let location = fvr::spectral_cache::locate(dir.as_deref()).map_err(|e| match &dir {
        Some(_) => PyOSError::new_err(format!("cache {e}")),
        None => PyOSError::new_err(e.to_string()),
    })?;
    Ok(location.cache(DEFAULT_MAX_BYTES))
}

/// A library error of preparing or rendering as a Python exception:
/// `ValueError` for what the arguments ask that cannot be done, else
/// `RuntimeError`.
fn core_error(e: fvr_core::Error) -> PyErr {
    match e {
        fvr_core::Error::Plan(_)
        | fvr_core::Error::Shading(_)
        | fvr_core::Error::Geometry(_)
        | fvr_core::Error::Volume(_) => value_error(e),
        e => runtime_error(e),
    }
}

/// A backend error as a Python exception.
fn gpu_error(e: fvr_gpu::GpuError) -> PyErr {
    match e {
        fvr_gpu::GpuError::Core(e) => core_error(e),
        e => runtime_error(format!("backend: {e}")),
    }
}

impl PyRenderer {
    fn lock(&self) -> PyResult<MutexGuard<'_, Frames>> {
        self.frames
            .lock()
            .map_err(|_| runtime_error("the renderer failed in another thread"))
    }
}

#[pymethods]
impl PyRenderer {
    /// Prepares `volume` for frames of `size = (W, H)` pixels: plans the
    /// spectrum for `tolerance`, builds the shading's term volumes and
    /// their 3D FFT once (or reads them from the spectral cache). The
    /// options are `fvr render`'s, with its defaults but for `depth_cue`
    /// (0 here: the X-ray line integral; the CLI's default is 0.25).
    /// `lights=None` gives each view its default light from its upper
    /// left, as `fvr render` does (GCHS then plans its relightable term
    /// volumes). `tolerance=None` is the CLI's default: 2e-3, or what the
    /// `kernel` given reaches. `progress(step, fraction)` is called while
    /// preparing.
    #[new]
    #[pyo3(signature = (
        volume, size = (512, 512), pixel_size = None, shading = "none", depth_cue = 0.0,
        tolerance = None, kernel = None, sh_order = 2, lights = None, ambient = 0.3,
        diffuse = None, backend = "auto", cache = None, relightable = false, smooth = None,
        noise_floor = None, oversampling = None, precision = None, memory_limit = None,
        progress = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        volume: &PyVolume,
        size: (usize, usize),
        pixel_size: Option<f64>,
        shading: &str,
        depth_cue: f64,
        tolerance: Option<f64>,
        kernel: Option<&str>,
        sh_order: usize,
        lights: Option<Vec<Bound<'_, PyAny>>>,
        ambient: f64,
        diffuse: Option<Bound<'_, PyAny>>,
        backend: &str,
        cache: Option<Bound<'_, PyAny>>,
        relightable: bool,
        smooth: Option<f64>,
        noise_floor: Option<Bound<'_, PyAny>>,
        oversampling: Option<f64>,
        precision: Option<&str>,
        memory_limit: Option<u64>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Self> {
        let mut model = ShadingModel::from_str(shading).map_err(|e| value_error(format!("shading: {e}")))?;
        if let ShadingModel::Sh { order } = &mut model {
            if shading.eq_ignore_ascii_case("sh") {
                *order = sh_order;
            }
        }
        let kernel = kernel
            .map(|k| KernelChoice::from_str(k).map_err(|e| value_error(format!("kernel {k:?}: {e}"))))
            .transpose()?;
        let precision = precision
            .map(|p| Precision::from_str(p).map_err(|e| value_error(format!("precision {p:?}: {e}"))))
            .transpose()?;
        let backend_choice =
            Backend::from_str(backend).map_err(|e| value_error(format!("backend {backend:?}: {e}")))?;
        let lights = lights
            .map(|ls| ls.iter().map(light).collect::<PyResult<Vec<_>>>())
            .transpose()?;
        let diffuse = diffuse.map(|d| number_or_auto("diffuse", &d)).transpose()?.flatten();
        let noise_floor = noise_floor
            .map(|d| number_or_auto("noise_floor", &d))
            .transpose()?
            .flatten();
        let cache = match &cache {
            Some(c) => spectral_cache(c)?,
            None => spectral_cache(pyo3::types::PyBool::new(py, true).as_any())?,
        };
        let options = SceneOptions {
            model,
            lights,
            ambient: Some(ambient),
            diffuse: diffuse.map_or(Diffuse::Auto, Diffuse::Fixed),
            smoothing: smooth,
            noise_floor: noise_floor.map_or(NoiseFloor::Auto, NoiseFloor::Fixed),
            depth_cue,
        };
        let follow = options.lights.is_none() && model.is_shaded();
        let relightable = if follow {
            fvr::relightable_for_moving_lights(model, relightable)
                .map_err(|e| value_error(format!("shading {shading:?} with lights=None: {e} (lights=[...])")))?
        } else {
            relightable
        };

        let vol = Arc::clone(&volume.volume);
        let spacing = vol.spacing();
        let (w, h) = size;
        let geom = match pixel_size {
            Some(p) => ImageGeometry::new(w, h, p),
            None => ImageGeometry::covering(w, h, vol.bounding_radius()),
        }
        .map_err(|e| value_error(format!("size {size:?}, pixel_size {pixel_size:?}: {e}")))?;
        let view = fvr_core::defaults::view();
        let scene = options.scene(spacing, &view).map_err(value_error)?;
        let (auto_diffuse, auto_noise_floor) = (options.auto_diffuse(), options.auto_noise_floor());
        let request = PlanRequest {
            kernel,
            oversampling,
            tolerance,
            precision,
            memory_limit: memory_limit.unwrap_or(fvr_core::plan::DEFAULT_MEMORY_LIMIT),
            crop: Some(Crop {
                pixel_size: geom.pixel_size,
                spacing,
                always: false,
            }),
            depth_cue,
        };
        let input = volume.input.clone();
        let memory = request.memory_limit;
        let prepared = py.detach(move || -> PyResult<_> {
            let mut device = Device::open(backend_choice)
                .map_err(|e| runtime_error(format!("backend {backend:?}: {e}")))?
                .textures(SpectrumFormat::Complex32);
            let fvr = Fvr::new(&vol)
                .scene(scene)
                .relightable(relightable)
                .auto_diffuse(auto_diffuse)
                .auto_noise_floor(auto_noise_floor)
                .request(request)
                .cache(cache);
            let fvr = device.fit(fvr).map_err(gpu_error)?;
            let prepared = fvr
                .prepare(|p| {
                    if let Some(cb) = &progress {
                        Python::attach(|py| {
                            // A failing callback does not stop the preparation.
                            let _ = cb.call1(py, (p.step.to_string(), p.fraction));
                        });
                    }
                })
                .map_err(core_error)?;
            let renderer = device.renderer(&prepared, geom).map_err(gpu_error)?;
            Ok((prepared, renderer))
        })?;
        let (prepared, renderer) = prepared;
        let plan_json = fvr::report::plan_json(&fvr::report::PlanFacts {
            input: &input,
            dims: volume.volume.dims(),
            spacing,
            view: &view,
            geom,
            scene: prepared.scene(),
            terms: prepared.terms(),
            auto_diffuse: false,
            auto_noise_floor: false,
            environment: None,
            plan: prepared.plan(),
            memory_limit: memory,
        })
        .to_string();
        let backend = renderer.describe();
        let image = renderer.new_image();
        Ok(Self {
            frames: Mutex::new(Frames {
                prepared,
                renderer,
                image,
            }),
            geom,
            follow,
            plan_json,
            backend,
        })
    }

    /// The image of the rays along `view` with `up` on screen, shape
    /// `(H, W)` float32: the values `fvr render --out x.npy` writes.
    /// Without `up`, +z is up (+y when looking along z).
    #[pyo3(signature = (view = None, up = None))]
    fn render<'py>(
        &self,
        py: Python<'py>,
        view: Option<Bound<'py, PyAny>>,
        up: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let v = match &view {
            None if up.is_none() => fvr_core::defaults::view(),
            None => make_view(
                fvr_core::defaults::VIEW_DIRECTION,
                Some(vec3("up", up.as_ref().unwrap())?),
            )?,
            Some(v) => make_view(vec3("view", v)?, up.as_ref().map(|u| vec3("up", u)).transpose()?)?,
        };
        let follow = self.follow;
        let data = py.detach(|| -> PyResult<Vec<f32>> {
            let mut frames = self.lock()?;
            let Frames { renderer, image, .. } = &mut *frames;
            if follow {
                renderer
                    .set_lights(&[fvr_core::defaults::light(&v)])
                    .map_err(gpu_error)?;
            }
            renderer.render_into(&v, image).map_err(gpu_error)?;
            Ok(image.data().to_vec())
        })?;
        let array = Array2::from_shape_vec((self.geom.height, self.geom.width), data)
            .map_err(|e| runtime_error(format!("image shape: {e}")))?;
        Ok(PyArray2::from_owned_array(py, array))
    }

    /// The images of `views` (an `(N, 3)` array of ray directions, or
    /// `(N, 6)` with each view's up after its direction), shape `(N, H, W)`
    /// float32, each equal to `render` of that view. `up` is the up of the
    /// `(N, 3)` views (without it, `render`'s rule). The interpreter is
    /// released and every core renders (one frame buffer per thread, the
    /// spectrum shared); a GPU renders the views one after another.
    #[pyo3(signature = (views, up = None))]
    fn render_many<'py>(
        &self,
        py: Python<'py>,
        views: &Bound<'py, PyAny>,
        up: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let np = py.import("numpy")?;
        let kwargs = PyDict::new(py);
        kwargs.set_item("dtype", np.getattr("float64")?)?;
        let a = np
            .call_method("asarray", (views,), Some(&kwargs))
            .map_err(|e| value_error(format!("views: not an array of numbers ({e})")))?;
        let shape: Vec<usize> = a.getattr("shape")?.extract()?;
        if shape.len() != 2 || (shape[1] != 3 && shape[1] != 6) {
            return Err(value_error(format!(
                "views: shape {shape:?}; expected (N, 3) directions or (N, 6) directions and ups"
            )));
        }
        let rows: Vec<Vec<f64>> = a.call_method0("tolist")?.extract()?;
        let up = up.as_ref().map(|u| vec3("up", u)).transpose()?;
        let views = rows
            .iter()
            .enumerate()
            .map(|(i, r)| {
                if let Some(x) = r.iter().find(|x| !x.is_finite()) {
                    return Err(value_error(format!("views: row {i}: {x} is not finite")));
                }
                let row_up = (r.len() == 6).then(|| [r[3], r[4], r[5]]).or(up);
                make_view([r[0], r[1], r[2]], row_up).map_err(|e| value_error(format!("views: row {i}: {e}")))
            })
            .collect::<PyResult<Vec<View>>>()?;
        let (h, w) = (self.geom.height, self.geom.width);
        let follow = self.follow;
        let stack = py.detach(|| -> PyResult<Vec<f32>> {
            let mut frames = self.lock()?;
            let mut stack = vec![0.0f32; views.len() * w * h];
            let Frames {
                prepared,
                renderer,
                image,
            } = &mut *frames;
            let lighting = if follow {
                BatchLighting::FollowView
            } else {
                BatchLighting::Scene
            };
            if renderer.is_gpu() {
                renderer
                    .render_views(&views, lighting, image, &mut stack, |_| {})
                    .map_err(gpu_error)?;
            } else {
                prepared
                    .render_many(self.geom, &views, lighting, &mut stack, |_| {})
                    .map_err(core_error)?;
            }
            Ok(stack)
        })?;
        let array = Array3::from_shape_vec((views.len(), h, w), stack)
            .map_err(|e| runtime_error(format!("stack shape: {e}")))?;
        Ok(PyArray3::from_owned_array(py, array))
    }

    /// The plan as `fvr plan --json` prints it (kernel, oversampling,
    /// precision, predicted error and its parts, the spectrum's grid and
    /// bytes, the term volumes, the per-frame work for the default view),
    /// as a JSON text; `fvr.Renderer.plan` gives it as a dict.
    #[getter]
    fn plan_json(&self) -> &str {
        &self.plan_json
    }

    /// The plan as a dict: the `fvr plan --json` object (see `plan_json`).
    #[getter]
    fn plan<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        py.import("json")?.call_method1("loads", (&self.plan_json,))
    }

    /// Where the frames run, in words (the CPU, or the GPU adapter).
    #[getter]
    fn backend(&self) -> &str {
        &self.backend
    }

    /// `(W, H)` in pixels.
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.geom.width, self.geom.height)
    }

    /// The pixel size in world units.
    #[getter]
    fn pixel_size(&self) -> f64 {
        self.geom.pixel_size
    }

    fn __repr__(&self) -> String {
        format!(
            "fvr.Renderer({}x{} pixels of {:.6}, {})",
            self.geom.width, self.geom.height, self.geom.pixel_size, self.backend
        )
    }
}

/// The extension module.
#[pymodule]
fn _fvr(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyVolume>()?;
    m.add_class::<PyRenderer>()?;
    m.add_function(wrap_pyfunction!(load, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
