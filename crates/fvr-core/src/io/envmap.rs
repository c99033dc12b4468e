//! Equirectangular environment maps (luminance), read from OpenEXR.

use std::io;
use std::path::{Path, PathBuf};

use glam::DVec3;
use thiserror::Error;

/// Largest environment map accepted, in pixels (checked from the header
/// before any pixel is decoded): 2^28, a 23170 x 11585 map.
pub const MAX_ENV_PIXELS: usize = 1 << 28;

/// An equirectangular environment map of luminance (radiance arriving from
/// each direction), row-major, row 0 on top.
///
/// Pixel `(u, v)` (column, row) of a `W x H` map looks along
/// [`EnvMap::direction`]: azimuth `phi = 2 pi (u + 0.5) / W` measured from
/// +x towards +y, polar angle `theta = pi (v + 0.5) / H` from +z, so row 0 is
/// the +z pole ("up" in the volume's world frame, where +z is up) and the
/// middle column pair straddles -x. Any `W : H` is accepted (2 : 1 is
/// usual). Values are finite; [`load_env_map`] also refuses negative ones.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvMap {
    width: usize,
    height: usize,
    luminance: Vec<f32>,
}

impl EnvMap {
    /// A `width x height` map with `f(direction)` at each pixel centre
    /// (rounded to `f32`), e.g. a known function for tests. Signed values are
    /// allowed (SH projection is linear).
    ///
    /// # Panics
    /// If a side is zero, the map is larger than [`MAX_ENV_PIXELS`], or `f`
    /// returns a value that is not finite as `f32`.
    pub fn from_fn(width: usize, height: usize, f: impl Fn(DVec3) -> f64) -> Self {
        assert!(
            width > 0 && height > 0 && width.saturating_mul(height) <= MAX_ENV_PIXELS,
            "environment map size {width}x{height} must be non-empty and at most {MAX_ENV_PIXELS} pixels"
        );
        let mut luminance = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                let d = direction(width, height, u, v);
                let value = f(d) as f32;
                assert!(
                    value.is_finite(),
                    "environment map pixel (u={u}, v={v}) at direction {d} is {value}: values must be finite"
                );
                luminance.push(value);
            }
        }
        Self {
            width,
            height,
            luminance,
        }
    }

    /// Columns (azimuth samples).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows (polar-angle samples).
    pub fn height(&self) -> usize {
        self.height
    }

    /// Luminance, row-major (`v * width + u`), row 0 at the +z pole.
    pub fn luminance(&self) -> &[f32] {
        &self.luminance
    }

    /// Luminance of pixel `(u, v)`.
    ///
    /// # Panics
    /// If `(u, v)` is outside the map.
    pub fn get(&self, u: usize, v: usize) -> f32 {
        assert!(u < self.width && v < self.height, "pixel ({u}, {v}) outside the map");
        self.luminance[v * self.width + u]
    }

    /// Unit direction of pixel `(u, v)`'s centre:
    /// `(sin theta cos phi, sin theta sin phi, cos theta)` with
    /// `phi = 2 pi (u + 0.5) / W`, `theta = pi (v + 0.5) / H`.
    pub fn direction(&self, u: usize, v: usize) -> DVec3 {
        direction(self.width, self.height, u, v)
    }
}

fn direction(width: usize, height: usize, u: usize, v: usize) -> DVec3 {
    let phi = std::f64::consts::TAU * (u as f64 + 0.5) / width as f64;
    let theta = std::f64::consts::PI * (v as f64 + 0.5) / height as f64;
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    DVec3::new(st * cp, st * sp, ct)
}

/// Errors from [`load_env_map`]; each message starts with the file's path.
#[derive(Debug, Error)]
pub enum EnvMapError {
    /// The file could not be opened or read.
    #[error("{}: {op}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        op: String,
        /// The underlying error.
        #[source]
        source: io::Error,
    },
    /// The file is not a readable OpenEXR image.
    #[error("{}: not a readable OpenEXR environment map: {reason}", .path.display())]
    NotExr {
        /// The file.
        path: PathBuf,
        /// The decoder's message.
        reason: String,
    },
    /// No layer holds R, G and B channels (or a single luminance channel Y).
    #[error("{}: no layer has R, G, B (or Y) channels at full resolution; channels found: {channels}", .path.display())]
    NoColour {
        /// The file.
        path: PathBuf,
        /// The channel names per layer.
        channels: String,
    },
    /// The map has no pixels or more than [`MAX_ENV_PIXELS`].
    #[error("{}: environment map size {width}x{height} must be non-empty and at most {MAX_ENV_PIXELS} pixels", .path.display())]
    BadSize {
        /// The file.
        path: PathBuf,
        /// Columns.
        width: usize,
        /// Rows.
        height: usize,
    },
    /// A pixel is NaN, infinite or negative.
    #[error("{}: pixel (u={u}, v={v}) channel {channel} is {value}: environment maps must hold finite, non-negative radiance", .path.display())]
    BadPixel {
        /// The file.
        path: PathBuf,
        /// Column.
        u: usize,
        /// Row (0 on top).
        v: usize,
        /// The channel name.
        channel: String,
        /// The value.
        value: f32,
    },
}

/// Reads an equirectangular OpenEXR environment map (convention of
/// [`EnvMap`]) as luminance `0.2126 R + 0.7152 G + 0.0722 B` (Rec. 709) from
/// the first layer with R, G and B channels; a file with only a `Y`
/// channel (as [`save_image`](crate::io::save_image) writes) is read as
/// luminance directly. Alpha and other channels are ignored.
///
/// The size is checked from the header before decoding; NaN, infinite or
/// negative samples are refused, naming the pixel.
pub fn load_env_map(path: &Path) -> Result<EnvMap, EnvMapError> {
    use ::exr::prelude::{read, FlatSamples, MetaData, ReadChannels, ReadLayers};

    let p = || path.to_path_buf();
    let meta = std::fs::metadata(path).map_err(|e| EnvMapError::Io {
        path: p(),
        op: "cannot open".into(),
        source: e,
    })?;
    if meta.is_dir() {
        return Err(EnvMapError::Io {
            path: p(),
            op: "cannot read".into(),
            source: io::Error::other("it is a directory, not an EXR file"),
        });
    }
    let not_exr = |e: ::exr::error::Error| match e {
        ::exr::error::Error::Io(source) if source.kind() != io::ErrorKind::UnexpectedEof => EnvMapError::Io {
            path: p(),
            op: "reading".into(),
            source,
        },
        other => EnvMapError::NotExr {
            path: p(),
            reason: other.to_string(),
        },
    };
    // Header first: refuse absurd sizes before the decoder allocates.
    let headers = MetaData::read_from_file(path, false).map_err(not_exr)?.headers;
    for h in headers.iter() {
        let (w, ht) = (h.layer_size.width(), h.layer_size.height());
        if w == 0 || ht == 0 || w.saturating_mul(ht) > MAX_ENV_PIXELS {
            return Err(EnvMapError::BadSize {
                path: p(),
                width: w,
                height: ht,
            });
        }
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        .from_file(path)
        .map_err(not_exr)?;

    let full_res = |c: &&::exr::prelude::AnyChannel<FlatSamples>| c.sampling.width() == 1 && c.sampling.height() == 1;
    let mut chosen = None;
    for layer in image.layer_data.iter() {
        let list = &layer.channel_data.list;
        let find = |name: &str| list.iter().filter(full_res).find(|c| c.name.eq(name));
        if let (Some(r), Some(g), Some(b)) = (find("R"), find("G"), find("B")) {
            chosen = Some((layer.size, vec![(r, 0.2126), (g, 0.7152), (b, 0.0722)]));
            break;
        }
        if chosen.is_none() {
            if let Some(y) = find("Y") {
                chosen = Some((layer.size, vec![(y, 1.0)]));
            }
        }
    }
    let Some((size, channels)) = chosen else {
        let channels = image
            .layer_data
            .iter()
            .map(|l| {
                let names: Vec<String> = l.channel_data.list.iter().map(|c| c.name.to_string()).collect();
                format!("[{}]", names.join(", "))
            })
            .collect::<Vec<_>>()
            .join(" ");
        return Err(EnvMapError::NoColour { path: p(), channels });
    };
    let (width, height) = (size.width(), size.height());
    let mut luminance = vec![0.0f32; width * height];
    for (channel, weight) in channels {
        let samples = &channel.sample_data;
        for (i, out) in luminance.iter_mut().enumerate() {
            let value = samples.value_by_flat_index(i).to_f32();
            if !(value.is_finite() && value >= 0.0) {
                return Err(EnvMapError::BadPixel {
                    path: p(),
                    u: i % width,
                    v: i / width,
                    channel: channel.name.to_string(),
                    value,
                });
            }
            *out += weight * value;
        }
    }
    Ok(EnvMap {
        width,
        height,
        luminance,
    })
}
