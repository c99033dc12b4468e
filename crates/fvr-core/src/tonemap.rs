//! Tone mapping: projection values to display colours, through a window
//! (level and width), a gamma and a colormap.
//!
//! This is the reference definition both renderers follow: the CPU one here
//! (PNG output, the viewer's CPU fallback) and the GPU pass
//! `shaders/tonemap.wgsl`, which receives the same [`Colormap::lut`] and
//! the same f64-derived window coefficients.
//!
//! A value `v` maps to `t = clamp((v - lo) / (hi - lo), 0, 1)` (NaN to 0),
//! then `t^(1/gamma)`, then the colormap: a table of [`LUT_SIZE`] RGB
//! entries at `t = i / (LUT_SIZE - 1)`, linearly interpolated. Every
//! colormap here is defined by a closed form sampled into that table.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// Entries of a colormap's table.
pub const LUT_SIZE: usize = 256;

/// A window, gamma or colormap name that cannot be used.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ToneMapError {
    /// The window is not finite or not increasing.
    #[error("window [{lo}, {hi}] must be finite with lo < hi")]
    Window {
        /// Value mapped to the colormap's start.
        lo: f32,
        /// Value mapped to its end.
        hi: f32,
    },
    /// The gamma is not positive and finite.
    #[error("gamma {0} must be positive and finite")]
    Gamma(f64),
}

/// How `t in [0, 1]` becomes a colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Colormap {
    /// Black to white (radiographs: dense is bright).
    #[default]
    Grey,
    /// White to black (film-style radiographs: dense is dark).
    Inverted,
    /// Black, red, yellow, white (matplotlib's `hot`: each channel a ramp
    /// over one third of the range).
    Hot,
    /// Dave Green's cubehelix (start 0.5, rotations -1.5, hue 1, gamma 1):
    /// a colour helix whose luminance rises monotonically, so it prints in
    /// grey and reads for colour-blind viewers (Bull. Astr. Soc. India 39, 2011).
    Cubehelix,
}

impl Colormap {
    /// Every colormap, in the order the CLI lists them.
    pub const ALL: [Colormap; 4] = [Colormap::Grey, Colormap::Inverted, Colormap::Hot, Colormap::Cubehelix];

    /// The colormap's name, as [`FromStr`] reads it.
    pub fn name(self) -> &'static str {
        match self {
            Colormap::Grey => "grey",
            Colormap::Inverted => "inverted",
            Colormap::Hot => "hot",
            Colormap::Cubehelix => "cubehelix",
        }
    }

    /// Whether every entry is grey (PNG output can then be one channel).
    pub fn is_grey(self) -> bool {
        matches!(self, Colormap::Grey | Colormap::Inverted)
    }

    /// The closed form at `t in [0, 1]`, RGB in `[0, 1]`.
    pub fn eval(self, t: f64) -> [f64; 3] {
        let t = t.clamp(0.0, 1.0);
        match self {
            Colormap::Grey => [t; 3],
            Colormap::Inverted => [1.0 - t; 3],
            Colormap::Hot => {
                let ramp = |a: f64| ((t - a) * 3.0).clamp(0.0, 1.0);
                [ramp(0.0), ramp(1.0 / 3.0), ramp(2.0 / 3.0)]
            }
            Colormap::Cubehelix => {
                let (start, rotations, hue) = (0.5, -1.5, 1.0);
                let phi = 2.0 * std::f64::consts::PI * (start / 3.0 + 1.0 + rotations * t);
                let amp = hue * t * (1.0 - t) / 2.0;
                let (s, c) = phi.sin_cos();
                [
                    t + amp * (-0.14861 * c + 1.78277 * s),
                    t + amp * (-0.29227 * c - 0.90649 * s),
                    t + amp * (1.97294 * c),
                ]
                .map(|v| v.clamp(0.0, 1.0))
            }
        }
    }

    /// The table the tone map interpolates: entry `i` is
    /// [`Colormap::eval`] at `i / (LUT_SIZE - 1)`, RGBA with alpha 1
    /// (16-byte entries, as the GPU pass reads them).
    pub fn lut(self) -> Vec<[f32; 4]> {
        (0..LUT_SIZE)
            .map(|i| {
                let [r, g, b] = self.eval(i as f64 / (LUT_SIZE - 1) as f64);
                [r as f32, g as f32, b as f32, 1.0]
            })
            .collect()
    }
}

impl fmt::Display for Colormap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Colormap {
    type Err = String;
    /// `grey` (or `gray`), `inverted`, `hot` or `cubehelix`.
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s.to_ascii_lowercase().as_str() {
            "grey" | "gray" => Colormap::Grey,
            "inverted" | "invert" => Colormap::Inverted,
            "hot" => Colormap::Hot,
            "cubehelix" => Colormap::Cubehelix,
            other => {
                return Err(format!(
                    "unknown colormap '{other}': use grey, inverted, hot or cubehelix"
                ))
            }
        })
    }
}

/// A checked tone map: window, gamma, colormap.
#[derive(Debug, Clone, PartialEq)]
pub struct ToneMap {
    lo: f32,
    hi: f32,
    gamma: f64,
    colormap: Colormap,
    lut: Vec<[f32; 4]>,
}

/// The tone map's window and gamma for an f32 evaluator (the GPU pass):
/// `t = (v * prescale - lo) * inv_range`, then `t^inv_gamma`.
///
/// The difference `v - lo` first keeps a narrow window far from zero exact
/// (a scale-and-offset form would cancel); `prescale`, a power of two below
/// 1 only for windows wider than about 1e30, keeps `inv_range` a normal f32.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToneCoefficients {
    /// Power of two applied to `v` and folded into `lo` and `inv_range`.
    pub prescale: f64,
    /// The window's low end, times `prescale`.
    pub lo: f64,
    /// `1 / ((hi - lo) prescale)`.
    pub inv_range: f64,
    /// `1 / gamma`.
    pub inv_gamma: f64,
}

impl ToneMap {
    /// A tone map of `window = (lo, hi)` (values mapped to the colormap's
    /// start and end), `gamma` (`t^(1/gamma)`: above 1 brightens the
    /// mid-tones, as ImageMagick's `-gamma`) and `colormap`.
    pub fn new(window: (f32, f32), gamma: f64, colormap: Colormap) -> Result<Self, ToneMapError> {
        let (lo, hi) = window;
        if !(lo.is_finite() && hi.is_finite() && hi > lo) {
            return Err(ToneMapError::Window { lo, hi });
        }
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(ToneMapError::Gamma(gamma));
        }
        Ok(Self {
            lo,
            hi,
            gamma,
            colormap,
            lut: colormap.lut(),
        })
    }

    /// A window given as level (centre) and width.
    pub fn from_level_width(level: f32, width: f32, gamma: f64, colormap: Colormap) -> Result<Self, ToneMapError> {
        let (l, w) = (level as f64, width as f64);
        Self::new(((l - w / 2.0) as f32, (l + w / 2.0) as f32), gamma, colormap)
    }

    /// `(lo, hi)`.
    pub fn window(&self) -> (f32, f32) {
        (self.lo, self.hi)
    }

    /// The gamma.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The colormap.
    pub fn colormap(&self) -> Colormap {
        self.colormap
    }

    /// The colormap's table ([`Colormap::lut`]).
    pub fn lut(&self) -> &[[f32; 4]] {
        &self.lut
    }

    /// The window and gamma as the coefficients the GPU pass uses.
    pub fn coefficients(&self) -> ToneCoefficients {
        // f64 so that hi - lo cannot overflow.
        let (lo, hi) = (self.lo as f64, self.hi as f64);
        let range = hi - lo;
        let prescale = if range > 1e30 {
            2f64.powi(-(range.log2().ceil() as i32) + 60)
        } else {
            1.0
        };
        ToneCoefficients {
            prescale,
            lo: lo * prescale,
            inv_range: 1.0 / (range * prescale),
            inv_gamma: 1.0 / self.gamma,
        }
    }

    /// `t^(1/gamma)` of `v` through the window, in `[0, 1]`; NaN is 0.
    pub fn unit(&self, v: f32) -> f64 {
        if v.is_nan() {
            return 0.0;
        }
        let (lo, hi) = (self.lo as f64, self.hi as f64);
        let t = ((v as f64 - lo) / (hi - lo)).clamp(0.0, 1.0);
        if self.gamma == 1.0 || t == 0.0 {
            t
        } else {
            t.powf(1.0 / self.gamma)
        }
    }

    /// The interpolated colormap at `t in [0, 1]`.
    pub fn color(&self, t: f64) -> [f64; 3] {
        let x = t.clamp(0.0, 1.0) * (LUT_SIZE - 1) as f64;
        let i = (x.floor() as usize).min(LUT_SIZE - 2);
        let f = x - i as f64;
        let (a, b) = (self.lut[i], self.lut[i + 1]);
        std::array::from_fn(|c| a[c] as f64 + (b[c] as f64 - a[c] as f64) * f)
    }

    /// The colour of `v`.
    pub fn map(&self, v: f32) -> [f64; 3] {
        self.color(self.unit(v))
    }

    /// `data` as 8-bit RGBA (alpha 255), row-major like the image: what the
    /// GPU pass writes into its `rgba8unorm` texture.
    pub fn rgba8(&self, data: &[f32]) -> Vec<u8> {
        let q = |x: f64| (x * 255.0).round().clamp(0.0, 255.0) as u8;
        data.iter()
            .flat_map(|&v| {
                let [r, g, b] = self.map(v);
                [q(r), q(g), q(b), 255]
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_is_the_identity_of_the_window() {
        let tm = ToneMap::new((-1.0, 3.0), 1.0, Colormap::Grey).unwrap();
        for (v, t) in [
            (-2.0f32, 0.0),
            (-1.0, 0.0),
            (0.0, 0.25),
            (1.0, 0.5),
            (3.0, 1.0),
            (9.0, 1.0),
        ] {
            let c = tm.map(v);
            for x in c {
                assert!((x - t).abs() < 1e-7, "{v}: {c:?} vs {t}");
            }
        }
        assert_eq!(tm.map(f32::NAN), [0.0; 3]);
        let inv = ToneMap::new((0.0, 1.0), 1.0, Colormap::Inverted).unwrap();
        assert!((inv.map(0.25)[1] - 0.75).abs() < 1e-7);
    }

    #[test]
    fn gamma_brightens_mid_tones() {
        let tm = ToneMap::new((0.0, 1.0), 2.0, Colormap::Grey).unwrap();
        assert!((tm.unit(0.25) - 0.5).abs() < 1e-12);
        assert_eq!(tm.unit(0.0), 0.0);
    }

    #[test]
    fn level_width_is_a_window() {
        let tm = ToneMap::from_level_width(10.0, 4.0, 1.0, Colormap::Hot).unwrap();
        assert_eq!(tm.window(), (8.0, 12.0));
    }

    #[test]
    fn bad_windows_and_gammas_are_refused() {
        assert!(ToneMap::new((1.0, 1.0), 1.0, Colormap::Grey).is_err());
        assert!(ToneMap::new((f32::NAN, 1.0), 1.0, Colormap::Grey).is_err());
        assert!(ToneMap::new((0.0, f32::INFINITY), 1.0, Colormap::Grey).is_err());
        let e = ToneMap::new((0.0, 1.0), 0.0, Colormap::Grey).unwrap_err();
        assert_eq!(e.to_string(), "gamma 0 must be positive and finite");
        // The widest finite window does not overflow.
        let tm = ToneMap::new((-f32::MAX, f32::MAX), 1.0, Colormap::Grey).unwrap();
        assert!((tm.unit(0.0) - 0.5).abs() < 1e-12);
        // And its f32 coefficients stay normal numbers that give the same t.
        let c = tm.coefficients();
        let (pre, lo, inv) = (c.prescale as f32, c.lo as f32, c.inv_range as f32);
        assert!(inv.is_normal() && pre.is_normal(), "{c:?}");
        for v in [-f32::MAX, -1e38, 0.0, 1e38, f32::MAX] {
            let t = ((v * pre - lo) * inv).clamp(0.0, 1.0) as f64;
            assert!((t - tm.unit(v)).abs() < 1e-6, "{v}: {t} vs {}", tm.unit(v));
        }
    }

    #[test]
    fn colormaps_start_and_end_where_they_should() {
        assert_eq!(Colormap::Hot.eval(0.0), [0.0; 3]);
        assert_eq!(Colormap::Hot.eval(1.0), [1.0; 3]);
        let mid = Colormap::Hot.eval(0.5);
        assert!(
            mid[0] == 1.0 && (mid[1] - 0.5).abs() < 1e-12 && mid[2] == 0.0,
            "{mid:?}"
        );
        // Cubehelix runs black to white with rising luminance.
        let luma = |c: [f64; 3]| 0.30 * c[0] + 0.59 * c[1] + 0.11 * c[2];
        assert!(luma(Colormap::Cubehelix.eval(0.0)) < 1e-12);
        assert!((luma(Colormap::Cubehelix.eval(1.0)) - 1.0).abs() < 1e-12);
        let mut prev = -1.0;
        for i in 0..=100 {
            let l = luma(Colormap::Cubehelix.eval(i as f64 / 100.0));
            assert!(l > prev - 1e-3, "luminance falls at {i}: {l} < {prev}");
            prev = l;
        }
        for c in Colormap::ALL {
            assert_eq!(c.name().parse::<Colormap>(), Ok(c));
            assert_eq!(c.lut().len(), LUT_SIZE);
        }
        assert!("viridis".parse::<Colormap>().unwrap_err().contains("cubehelix"));
    }

    #[test]
    fn the_table_interpolates_the_closed_form() {
        for c in Colormap::ALL {
            let tm = ToneMap::new((0.0, 1.0), 1.0, c).unwrap();
            let mut worst = 0.0f64;
            for i in 0..=1000 {
                let t = i as f64 / 1000.0;
                let (a, b) = (tm.color(t), c.eval(t));
                for k in 0..3 {
                    worst = worst.max((a[k] - b[k]).abs());
                }
            }
            // Half an 8-bit level: the table is invisible in 8-bit output.
            assert!(worst < 0.5 / 255.0, "{c}: {worst:e}");
        }
    }
}
