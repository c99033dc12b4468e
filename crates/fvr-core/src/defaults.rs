//! What fvr starts with when nothing is asked: the view, the light, the
//! shading weights and the bundled dataset. One definition for the command
//! line and the viewer, so `fvr render` and `fvr view` open on the same
//! picture.

use std::path::Path;

use crate::geometry::View;
use crate::io::{self, LoadError, LoadOptions, VolumeInfo};
use crate::shading::Light;
use crate::DVec3;

/// Rays travel this way by default: from the front-left-above of the head
/// (RAS world axes), downwards.
pub const VIEW_DIRECTION: [f64; 3] = [0.5, -1.0, -0.45];

/// The world axis that is up on screen by default (superior).
pub const VIEW_UP: [f64; 3] = [0.0, 0.0, 1.0];

/// Default ambient weight `ka` (the paper's).
pub const AMBIENT: f64 = 0.3;

/// Default diffuse weight `kd`.
pub const DIFFUSE: f64 = 1.0;

/// The bundled Colin27 T1 head, `assets/colin27_t1.nii.gz` (NIfTI-1, gzip),
/// built into the library so that an installed binary has it too:
/// `fvr render` and `fvr view` open it when no file is given.
pub const BUNDLED_VOLUME_NII_GZ: &[u8] = include_bytes!("../../../assets/colin27_t1.nii.gz");

/// The file name of [`BUNDLED_VOLUME_NII_GZ`], which stands for it in the
/// loader's messages.
pub const BUNDLED_VOLUME_NAME: &str = "colin27_t1.nii.gz";

/// What users are told the bundled volume is.
pub const BUNDLED_VOLUME_DESCRIPTION: &str = "the bundled Colin27 head";

/// The bundled head ([`BUNDLED_VOLUME_NII_GZ`]), decoded.
pub fn bundled_volume() -> Result<crate::Volume, LoadError> {
    bundled_volume_with(&LoadOptions::default()).map(|(v, _)| v)
}

/// The bundled head loaded with `opts` (a spacing override, say), with its
/// header information and the loader's warnings, as
/// [`io::load_volume_with_info`] gives them for a file.
pub fn bundled_volume_with(opts: &LoadOptions) -> Result<(crate::Volume, VolumeInfo), LoadError> {
    io::load_nifti_bytes_with_info(Path::new(BUNDLED_VOLUME_NAME), BUNDLED_VOLUME_NII_GZ, opts)
}

/// The header of the bundled head, read without decoding the samples, as
/// [`io::probe`] reads a file's.
pub fn bundled_volume_info(opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    io::probe_nifti_bytes(Path::new(BUNDLED_VOLUME_NAME), BUNDLED_VOLUME_NII_GZ, opts)
}

/// The default view: [`VIEW_DIRECTION`] with [`VIEW_UP`] up.
pub fn view() -> View {
    View::new(DVec3::from_array(VIEW_DIRECTION), DVec3::from_array(VIEW_UP))
        .expect("the default direction is not parallel to the default up")
}

/// The default light of `view`: from its upper left, towards the viewer,
/// `normalize(-right + up - direction)`, intensity 1.
pub fn light(view: &View) -> Light {
    Light::new(-view.right() + view.up() - view.direction(), 1.0).expect("an orthonormal frame gives a non-zero sum")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_light_is_upper_left_towards_the_viewer() {
        let v = view();
        let l = light(&v);
        assert!((l.direction.length() - 1.0).abs() < 1e-12);
        assert!(l.direction.dot(v.right()) < 0.0, "left");
        assert!(l.direction.dot(v.up()) > 0.0, "up");
        assert!(l.direction.dot(v.direction()) < 0.0, "towards the viewer");
        assert_eq!(l.intensity, 1.0);
    }

    #[test]
    fn the_embedded_bundled_volume_decodes() {
        let (v, info) = bundled_volume_with(&LoadOptions::default()).unwrap();
        assert_eq!(v.dims(), [181, 217, 181]);
        assert_eq!(v.spacing(), [1.0; 3]);
        assert_eq!(info.dims, [181, 217, 181]);
        assert_eq!(info.dtype, io::DType::U8);
        assert_eq!(info.format, io::VolumeFormat::NiftiGz);
        assert_eq!(info.file_size, BUNDLED_VOLUME_NII_GZ.len() as u64);
        assert!(info.warnings.is_empty(), "{:?}", info.warnings);
        // The header alone says the same.
        assert_eq!(bundled_volume_info(&LoadOptions::default()).unwrap(), info);
        // A head, not an empty grid: values 0 to 254 (as `fvr info` reports).
        let (lo, hi) = v
            .data()
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
        assert_eq!((lo, hi), (0.0, 254.0));
    }

    #[test]
    fn options_apply_to_the_bundled_volume() {
        let opts = LoadOptions {
            spacing: Some([0.5, 1.0, 2.0]),
            ..LoadOptions::default()
        };
        assert_eq!(bundled_volume_info(&opts).unwrap().spacing, [0.5, 1.0, 2.0]);
        let opts = LoadOptions {
            spacing: Some([0.0, 1.0, 1.0]),
            ..LoadOptions::default()
        };
        let e = bundled_volume_info(&opts).unwrap_err().to_string();
        assert!(e.starts_with(BUNDLED_VOLUME_NAME), "{e}");
    }
}
