//! Writing projections: PNG (windowed grey), EXR and `.npy` (exact `f32`).

use crate::image::Image;
use crate::tonemap::{Colormap, ToneMap};
use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use thiserror::Error;

/// Errors from [`save_image`]; each message starts with the target path.
#[derive(Debug, Error)]
pub enum SaveError {
    /// The extension is not `.png`, `.exr` or `.npy`.
    #[error("{}: unknown image format: expected a .png, .exr or .npy file name", .path.display())]
    UnknownFormat {
        /// The target.
        path: PathBuf,
    },
    /// Creating, writing, syncing or renaming failed.
    #[error("{}: {op}: {source}", .path.display())]
    Io {
        /// The target.
        path: PathBuf,
        /// What was being done.
        op: String,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The encoder refused the image.
    #[error("{}: cannot encode the image: {reason}", .path.display())]
    Encode {
        /// The target.
        path: PathBuf,
        /// The encoder's message.
        reason: String,
    },
    /// A window, percentile pair or gamma that cannot be used.
    #[error("{}: {reason}", .path.display())]
    BadOptions {
        /// The target.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The image has no pixels.
    #[error("{}: the image is {width}x{height}; it must have at least one pixel", .path.display())]
    EmptyImage {
        /// The target.
        path: PathBuf,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
}

/// Output formats, from the extension (case-insensitive).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImageFormat {
    /// Greyscale PNG through a window.
    Png,
    /// OpenEXR, one `f32` channel `"Y"`, exact values.
    Exr,
    /// numpy `float32` array of shape `(H, W)`, row 0 on top.
    Npy,
}

impl ImageFormat {
    /// The format a file name asks for.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_string_lossy().to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(ImageFormat::Png),
            "exr" => Some(ImageFormat::Exr),
            "npy" => Some(ImageFormat::Npy),
            _ => None,
        }
    }
}

/// PNG sample depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BitDepth {
    /// 8 bits per pixel.
    #[default]
    Eight,
    /// 16 bits per pixel, for windows wider than 256 useful levels.
    Sixteen,
}

/// How [`save_image`] maps values to grey levels (PNG only; EXR and npy are exact).
#[derive(Debug, Clone, PartialEq)]
pub struct SaveOptions {
    /// Values mapped to black and white; `None`: from [`SaveOptions::percentiles`].
    pub window: Option<(f32, f32)>,
    /// Percentiles (0..100) of the finite values that set the window when
    /// none is given; the defaults ignore a few outlier pixels.
    pub percentiles: (f64, f64),
    /// Grey = t^(1/gamma) for t in [0, 1] across the window: gamma > 1
    /// brightens the mid-tones (as ImageMagick's `-gamma`).
    pub gamma: f64,
    /// PNG depth.
    pub bit_depth: BitDepth,
    /// How `t` in the window becomes a colour: grey and inverted write a
    /// one-channel PNG, the others RGB.
    pub colormap: Colormap,
}

impl Default for SaveOptions {
    fn default() -> Self {
        Self {
            window: None,
            percentiles: (0.5, 99.5),
            gamma: 1.0,
            bit_depth: BitDepth::Eight,
            colormap: Colormap::Grey,
        }
    }
}

/// What [`save_image`] wrote, for the caller to report.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedImage {
    /// The file written.
    pub path: PathBuf,
    /// Its format.
    pub format: ImageFormat,
    /// The window used (PNG only).
    pub window: Option<(f32, f32)>,
    /// The PNG depth (PNG only).
    pub bit_depth: Option<BitDepth>,
    /// Size of the file in bytes.
    pub bytes: u64,
}

/// The window `[lo, hi]` between the `lo_pct` and `hi_pct` percentiles
/// (0..100, linear interpolation) of the finite values.
///
/// Always returns finite `lo < hi`, so mapping never divides by zero: when
/// the percentiles coincide the full finite range is used, and a constant
/// image gets a window centred on its value (it comes out mid grey). With no
/// finite values at all the window is `(0, 1)`. NaN percentiles mean 0 and 100.
pub fn percentile_window(values: &[f32], lo_pct: f64, hi_pct: f64) -> (f32, f32) {
    let mut v: Vec<f32> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    let clean = |p: f64, default: f64| {
        if p.is_nan() {
            default
        } else {
            p.clamp(0.0, 100.0)
        }
    };
    let (mut lo_p, mut hi_p) = (clean(lo_pct, 0.0), clean(hi_pct, 100.0));
    if lo_p > hi_p {
        std::mem::swap(&mut lo_p, &mut hi_p);
    }
    let lo = quantile(&mut v, lo_p);
    let hi = quantile(&mut v, hi_p);
    if hi > lo {
        return (lo, hi);
    }
    let (mn, mx) = v
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    if mx > mn {
        return (mn, mx);
    }
    let c = mn as f64;
    let d = (c.abs() * 0.5).max(1.0);
    let lo = (c - d).max(-(f32::MAX as f64)) as f32;
    let hi = (c + d).min(f32::MAX as f64) as f32;
    (lo, hi)
}

/// The `p`-th percentile (0..100) of non-empty finite `v`, reordering `v`.
fn quantile(v: &mut [f32], p: f64) -> f32 {
    let n = v.len();
    let pos = p / 100.0 * (n - 1) as f64;
    let k = (pos.floor() as usize).min(n - 1);
    let frac = pos - k as f64;
    let (_, &mut a, rest) = v.select_nth_unstable_by(k, f32::total_cmp);
    if frac == 0.0 || rest.is_empty() {
        return a;
    }
    let b = rest.iter().copied().fold(f32::INFINITY, f32::min);
    (a as f64 + (b as f64 - a as f64) * frac) as f32
}

/// Writes `image` to `path` in the format its extension names, atomically:
/// the file appears complete under `path` or not at all.
pub fn save_image(image: &Image, path: &Path, opts: &SaveOptions) -> Result<SavedImage, SaveError> {
    let format = ImageFormat::from_path(path).ok_or_else(|| SaveError::UnknownFormat {
        path: path.to_path_buf(),
    })?;
    let (w, h) = (image.width(), image.height());
    if w == 0 || h == 0 {
        return Err(SaveError::EmptyImage {
            path: path.to_path_buf(),
            width: w,
            height: h,
        });
    }
    let bad = |reason: String| SaveError::BadOptions {
        path: path.to_path_buf(),
        reason,
    };
    let encode = |reason: String| SaveError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    let (window, bit_depth, bytes) = match format {
        ImageFormat::Png => {
            if !(opts.gamma.is_finite() && opts.gamma > 0.0) {
                return Err(bad(format!("gamma {} must be positive and finite", opts.gamma)));
            }
            let window = match opts.window {
                Some((lo, hi)) => {
                    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
                        return Err(bad(format!("window [{lo}, {hi}] must be finite with lo < hi")));
                    }
                    (lo, hi)
                }
                None => {
                    let (a, b) = opts.percentiles;
                    if !(a.is_finite()
                        && b.is_finite()
                        && (0.0..=100.0).contains(&a)
                        && (0.0..=100.0).contains(&b)
                        && a < b)
                    {
                        return Err(bad(format!("percentiles ({a}, {b}) must satisfy 0 <= lo < hi <= 100")));
                    }
                    percentile_window(image.data(), a, b)
                }
            };
            let (wu, hu) = match (u32::try_from(w), u32::try_from(h)) {
                (Ok(a), Ok(b)) => (a, b),
                _ => return Err(bad(format!("image {w}x{h} is too large for PNG"))),
            };
            let (pixels, color) = if opts.colormap == Colormap::Grey {
                let color = match opts.bit_depth {
                    BitDepth::Eight => ::image::ExtendedColorType::L8,
                    BitDepth::Sixteen => ::image::ExtendedColorType::L16,
                };
                (map_to_grey(image.data(), window, opts.gamma, opts.bit_depth), color)
            } else {
                let tone = ToneMap::new(window, opts.gamma, opts.colormap).map_err(|e| bad(e.to_string()))?;
                map_to_colour(image.data(), &tone, opts.bit_depth)
            };
            let bytes = write_atomic(path, |out| {
                use ::image::ImageEncoder;
                ::image::codecs::png::PngEncoder::new(out)
                    .write_image(&pixels, wu, hu, color)
                    .map_err(|e| encode(e.to_string()))
            })?;
            (Some(window), Some(opts.bit_depth), bytes)
        }
        ImageFormat::Exr => {
            use ::exr::prelude::{
                AnyChannel, AnyChannels, Encoding, FlatSamples, LayerAttributes, SmallVec, WritableImage,
            };
            let channel = AnyChannel::new("Y", FlatSamples::F32(image.data().to_vec()));
            let layer = ::exr::prelude::Layer::new(
                (w, h),
                LayerAttributes::default(),
                Encoding::SMALL_LOSSLESS,
                AnyChannels::sort(SmallVec::from_vec(vec![channel])),
            );
            let img = ::exr::prelude::Image::from_layer(layer);
            let bytes = write_atomic(path, |out| {
                img.write().to_buffered(out).map_err(|e| encode(e.to_string()))
            })?;
            (None, None, bytes)
        }
        ImageFormat::Npy => {
            use ndarray_npy::WriteNpyExt;
            let arr = ndarray::ArrayView2::from_shape((h, w), image.data())
                .map_err(|e| encode(format!("image shape: {e}")))?;
            let bytes = write_atomic(path, |out| arr.write_npy(out).map_err(|e| encode(e.to_string())))?;
            (None, None, bytes)
        }
    };
    Ok(SavedImage {
        path: path.to_path_buf(),
        format,
        window,
        bit_depth,
        bytes,
    })
}

/// Writes a stack of `count` images of `height x width` values (`values`,
/// image after image, row-major) as one `(count, height, width)` f32
/// `.npy` array, atomically (complete or not at all); returns its size in
/// bytes.
pub fn save_stack(values: &[f32], count: usize, width: usize, height: usize, path: &Path) -> Result<u64, SaveError> {
    if ImageFormat::from_path(path) != Some(ImageFormat::Npy) {
        return Err(SaveError::BadOptions {
            path: path.to_path_buf(),
            reason: "a stack of images is written as .npy".into(),
        });
    }
    if count == 0 || width == 0 || height == 0 {
        return Err(SaveError::EmptyImage {
            path: path.to_path_buf(),
            width,
            height,
        });
    }
    let encode = |reason: String| SaveError::Encode {
        path: path.to_path_buf(),
        reason,
    };
    use ndarray_npy::WriteNpyExt;
    let arr = ndarray::ArrayView3::from_shape((count, height, width), values)
        .map_err(|e| encode(format!("stack shape: {e}")))?;
    write_atomic(path, |out| arr.write_npy(out).map_err(|e| encode(e.to_string())))
}

/// Grey levels as PNG encoder bytes (native-endian for 16 bits, which the
/// encoder swaps). NaN is black; values outside the window clamp.
fn map_to_grey(data: &[f32], (lo, hi): (f32, f32), gamma: f64, depth: BitDepth) -> Vec<u8> {
    // f64 so that hi - lo cannot overflow and 1/(hi - lo) stays finite.
    let lo = lo as f64;
    let inv = 1.0 / (hi as f64 - lo);
    let inv_gamma = 1.0 / gamma;
    let unit = |v: f32| -> f64 {
        if v.is_nan() {
            return 0.0;
        }
        let t = ((v as f64 - lo) * inv).clamp(0.0, 1.0);
        if inv_gamma == 1.0 {
            t
        } else {
            t.powf(inv_gamma)
        }
    };
    match depth {
        BitDepth::Eight => data.iter().map(|&v| (unit(v) * 255.0).round() as u8).collect(),
        BitDepth::Sixteen => data
            .iter()
            .flat_map(|&v| ((unit(v) * 65535.0).round() as u16).to_ne_bytes())
            .collect(),
    }
}

/// Colours through `tone` as PNG encoder bytes: one channel for the grey
/// colormaps, RGB for the others (16-bit samples native-endian).
fn map_to_colour(data: &[f32], tone: &ToneMap, depth: BitDepth) -> (Vec<u8>, ::image::ExtendedColorType) {
    use ::image::ExtendedColorType as C;
    let grey = tone.colormap().is_grey();
    let channels = if grey { 1 } else { 3 };
    let mut out = Vec::with_capacity(data.len() * channels * if depth == BitDepth::Eight { 1 } else { 2 });
    for &v in data {
        let rgb = tone.map(v);
        for &x in &rgb[..channels] {
            match depth {
                BitDepth::Eight => out.push((x * 255.0).round().clamp(0.0, 255.0) as u8),
                BitDepth::Sixteen => out.extend(((x * 65535.0).round().clamp(0.0, 65535.0) as u16).to_ne_bytes()),
            }
        }
    }
    let color = match (grey, depth) {
        (true, BitDepth::Eight) => C::L8,
        (true, BitDepth::Sixteen) => C::L16,
        (false, BitDepth::Eight) => C::Rgb8,
        (false, BitDepth::Sixteen) => C::Rgb16,
    };
    (out, color)
}

/// Distinguishes temporary files of concurrent saves within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Removes the temporary file unless the rename succeeded (also on panic).
struct TempGuard {
    path: PathBuf,
    armed: bool,
}

impl Drop for TempGuard {
    fn drop(&mut self) {
        if self.armed {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Runs `write` on a temporary file beside `path`, then syncs it and renames
/// it over `path`; returns the file's size. On any error the temporary file
/// is removed and `path` is left as it was.
fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<(), SaveError>,
) -> Result<u64, SaveError> {
    if path.file_name().is_none() {
        return Err(SaveError::BadOptions {
            path: path.to_path_buf(),
            reason: "the path has no file name".into(),
        });
    }
    write_atomic_with(
        path,
        |op, source| SaveError::Io {
            path: path.to_path_buf(),
            op,
            source,
        },
        Durability::Synced,
        write,
    )
}

/// Whether [`write_atomic_with`] waits for the file to reach the disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Durability {
    /// The file and the rename are synced before the call returns: a
    /// crash afterwards cannot lose or tear it (the user's outputs).
    Synced,
    /// Left to the kernel's write-back: the rename is still atomic while
    /// the system runs, and a file torn by a crash must be detectable by
    /// its reader (the spectral cache's entries carry a checksum, and a
    /// torn one is rebuilt), in exchange for not waiting on the disk.
    WriteBack,
}

/// The temporary name [`write_atomic_with`] uses for `name` in `dir`:
/// `.{name}.tmp-{pid}-{n}` (hidden, and recognisable by its owner, e.g. to
/// clean up after a crash).
fn temp_name(dir: &Path, name: &std::ffi::OsStr) -> PathBuf {
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    dir.join(format!(".{}.tmp-{}-{n}", name.to_string_lossy(), std::process::id()))
}

/// Runs `write` on a temporary file beside `path` (see [`temp_name`]), then
/// syncs it (as `durability` says) and renames it over `path`; returns the file's size. On any
/// error the temporary file is removed and `path` is left as it was. I/O
/// failures become errors through `io_err(what was being done, error)`; a
/// `path` without a file name is an `InvalidInput` error.
pub(crate) fn write_atomic_with<E>(
    path: &Path,
    io_err: impl Fn(String, io::Error) -> E,
    durability: Durability,
    write: impl FnOnce(&mut BufWriter<File>) -> Result<(), E>,
) -> Result<u64, E> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let Some(name) = path.file_name() else {
        return Err(io_err(
            "cannot write".into(),
            io::Error::new(io::ErrorKind::InvalidInput, "the path has no file name"),
        ));
    };
    let temp = temp_name(dir, name);
    let file = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&temp)
        .map_err(|e| io_err(format!("cannot create a temporary file in {}", dir.display()), e))?;
    let mut guard = TempGuard {
        path: temp.clone(),
        armed: true,
    };
    let mut out = BufWriter::with_capacity(1 << 16, file);
    write(&mut out)?;
    let file = out
        .into_inner()
        .map_err(|e| io_err("cannot write".into(), e.into_error()))?;
    if durability == Durability::Synced {
        file.sync_all()
            .map_err(|e| io_err("cannot sync the written file".into(), e))?;
    }
    let bytes = file.metadata().map(|m| m.len()).unwrap_or(0);
    drop(file);
    std::fs::rename(&temp, path).map_err(|e| {
        io_err(
            format!("cannot rename the temporary file {} onto it", temp.display()),
            e,
        )
    })?;
    guard.armed = false;
    // Persist the rename itself; not every platform lets a directory be synced.
    if durability == Durability::Synced {
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_interpolates() {
        let mut v = vec![4.0, 1.0, 3.0, 2.0];
        assert_eq!(quantile(&mut v, 0.0), 1.0);
        assert_eq!(quantile(&mut v, 100.0), 4.0);
        assert_eq!(quantile(&mut v, 50.0), 2.5);
    }
}
