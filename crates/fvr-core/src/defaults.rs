//! What fvr starts with when nothing is asked: the view, the light, the
//! shading weights and the bundled dataset. One definition for the command
//! line and the viewer, so `fvr render` and `fvr view` open on the same
//! picture.

use std::path::PathBuf;

use crate::geometry::View;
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

/// The bundled Colin27 T1 head (`assets/colin27_t1.nii.gz`), found through
/// the source tree at run time: `fvr render` and `fvr view` open it when
/// no file is given.
pub fn bundled_volume() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/colin27_t1.nii.gz"))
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
    fn the_bundled_volume_is_in_the_source_tree() {
        assert!(bundled_volume().is_file(), "{}", bundled_volume().display());
    }
}
