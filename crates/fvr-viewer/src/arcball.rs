//! Arcball rotation (Shoemake, *ARCBALL*, Graphics Interface 1992) for the
//! view and the light, with glam quaternions.
//!
//! ## Coordinates
//! *Camera space* has `x` to the image's right, `y` up and `z` towards the
//! viewer, so rays travel along `-z`. An [`Orientation`] is the rotation
//! from camera space to world space: the view direction is `q (-z)`, the
//! image up `q y` and right `q x`, the same frame as [`View`] builds
//! (`right = direction x up`).
//!
//! *Disc coordinates* are a pointer position relative to the arcball's
//! centre, divided by its radius, with `y` up (screen `y` runs down, so the
//! caller flips it). Inside the unit disc a point lifts onto the front of
//! the unit sphere; outside it lands on the sphere's rim, which makes
//! dragging around the rim a roll about the view axis.
//!
//! Drags are applied incrementally (from the previous pointer position to
//! the current one, every frame), so the rotation follows the pointer and
//! a drag there and back again returns to where it started.

use fvr_core::geometry::GeometryError;
use fvr_core::View;
use glam::{DMat3, DQuat, DVec2, DVec3};

/// The point of the unit sphere under disc coordinates `p` (see the module
/// docs): `(x, y, sqrt(1 - x^2 - y^2))` inside the unit disc, the nearest
/// rim point `(x, y, 0) / |(x, y)|` outside it.
pub fn sphere_point(p: DVec2) -> DVec3 {
    let r2 = p.length_squared();
    if r2 <= 1.0 {
        DVec3::new(p.x, p.y, (1.0 - r2).sqrt())
    } else {
        let n = p / r2.sqrt();
        DVec3::new(n.x, n.y, 0.0)
    }
}

/// The camera-space rotation that carries the sphere point under `from` to
/// the one under `to`: what a drag from `from` to `to` does to the object.
pub fn drag_rotation(from: DVec2, to: DVec2) -> DQuat {
    let (a, b) = (sphere_point(from), sphere_point(to));
    if a.abs_diff_eq(b, 1e-15) {
        return DQuat::IDENTITY;
    }
    DQuat::from_rotation_arc(a, b)
}

/// Disc coordinates of screen point `pos` for an arcball centred at
/// `center` with `radius` (screen units, `y` down).
pub fn disc_point(pos: [f32; 2], center: [f32; 2], radius: f32) -> DVec2 {
    let r = f64::from(radius.max(1e-3));
    DVec2::new(f64::from(pos[0] - center[0]) / r, f64::from(center[1] - pos[1]) / r)
}

/// The camera's orientation: the rotation from camera space to world space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orientation {
    q: DQuat,
}

impl Orientation {
    /// The orientation whose [`Orientation::view`] is `view`.
    pub fn from_view(view: &View) -> Self {
        let m = DMat3::from_cols(view.right(), view.up(), -view.direction());
        Self {
            q: DQuat::from_mat3(&m).normalize(),
        }
    }

    /// The quaternion (camera to world).
    pub fn quaternion(&self) -> DQuat {
        self.q
    }

    /// The view this orientation looks along.
    pub fn view(&self) -> Result<View, GeometryError> {
        View::new(self.q * DVec3::NEG_Z, self.q * DVec3::Y)
    }

    /// A world direction in camera coordinates.
    pub fn to_camera(&self, world: DVec3) -> DVec3 {
        self.q.inverse() * world
    }

    /// A camera direction in world coordinates.
    pub fn to_world(&self, camera: DVec3) -> DVec3 {
        self.q * camera
    }

    /// Rotates the object by a drag from `from` to `to` (disc coordinates):
    /// the point under the pointer stays under it. The camera turns the
    /// other way, `q <- q R^-1`.
    pub fn drag(&mut self, from: DVec2, to: DVec2) {
        let r = drag_rotation(from, to);
        // Renormalised every step so thousands of drags do not drift.
        self.q = (self.q * r.inverse()).normalize();
    }

    /// `light` (a world direction) rotated by a drag from `from` to `to`
    /// in this camera's space: the light's projection follows the pointer
    /// as the object's surface does under [`Orientation::drag`].
    pub fn drag_light(&self, light: DVec3, from: DVec2, to: DVec2) -> DVec3 {
        let r = drag_rotation(from, to);
        let l = self.to_world(r * self.to_camera(light));
        l.normalize_or(light)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: DVec3, b: DVec3, eps: f64) -> bool {
        (a - b).length() < eps
    }

    #[test]
    fn sphere_points_are_unit_and_the_centre_is_the_front() {
        for p in [
            DVec2::ZERO,
            DVec2::new(0.3, -0.4),
            DVec2::new(1.0, 0.0),
            DVec2::new(3.0, 4.0),
            DVec2::new(-0.01, 0.99),
        ] {
            let s = sphere_point(p);
            assert!((s.length() - 1.0).abs() < 1e-12, "{p}: {s}");
            assert!(s.z >= 0.0, "{p}: the front half");
        }
        assert_eq!(sphere_point(DVec2::ZERO), DVec3::Z);
        assert!(close(
            sphere_point(DVec2::new(3.0, 4.0)),
            DVec3::new(0.6, 0.8, 0.0),
            1e-12
        ));
    }

    #[test]
    fn no_drag_is_no_rotation() {
        let p = DVec2::new(0.2, 0.1);
        assert_eq!(drag_rotation(p, p), DQuat::IDENTITY);
        let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).unwrap();
        let mut o = Orientation::from_view(&view);
        let before = o;
        o.drag(p, p);
        assert_eq!(o, before);
    }

    #[test]
    fn orientation_reproduces_its_view() {
        for dir in [
            DVec3::new(0.5, -1.0, -0.45),
            DVec3::X,
            DVec3::new(0.0, 0.0, -1.0),
            DVec3::new(-0.2, 0.9, 0.3),
        ] {
            let view = View::looking(dir).unwrap();
            let o = Orientation::from_view(&view);
            let back = o.view().unwrap();
            assert!(close(back.direction(), view.direction(), 1e-12), "{dir}");
            assert!(close(back.up(), view.up(), 1e-12), "{dir}");
            assert!(close(back.right(), view.right(), 1e-12), "{dir}");
            assert!(close(o.to_world(DVec3::X), view.right(), 1e-12));
            assert!(close(o.to_camera(view.direction()), DVec3::NEG_Z, 1e-12));
        }
    }

    /// Dragging from the centre to the right edge turns the object a
    /// quarter turn about the image's up axis: the point that faced the
    /// viewer now sits at the right, and the camera, having orbited to the
    /// object's left side, looks along the old image right.
    #[test]
    fn a_drag_to_the_right_turns_the_front_to_the_right() {
        let view = View::new(DVec3::Y, DVec3::Z).unwrap();
        let mut o = Orientation::from_view(&view);
        let front = -view.direction(); // the world point nearest the viewer
        o.drag(DVec2::ZERO, DVec2::new(1.0, 0.0));
        assert!(close(o.to_camera(front), DVec3::X, 1e-12), "{}", o.to_camera(front));
        let v = o.view().unwrap();
        assert!(close(v.up(), view.up(), 1e-12), "the up axis is the rotation axis");
        assert!(close(v.direction(), view.right(), 1e-12), "{}", v.direction());
    }

    #[test]
    fn a_drag_there_and_back_returns_and_many_drags_stay_orthonormal() {
        let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).unwrap();
        let start = Orientation::from_view(&view);
        let mut o = start;
        let path: Vec<DVec2> = (0..=200)
            .map(|i| {
                let t = i as f64 / 200.0;
                DVec2::new(1.4 * t - 0.2, 0.8 * (6.0 * t).sin())
            })
            .collect();
        for w in path.windows(2) {
            o.drag(w[0], w[1]);
        }
        assert!(
            !close(o.view().unwrap().direction(), view.direction(), 1e-3),
            "it moved"
        );
        for w in path.windows(2).rev() {
            o.drag(w[1], w[0]);
        }
        assert!(close(o.view().unwrap().direction(), view.direction(), 1e-9));
        assert!(close(o.view().unwrap().up(), view.up(), 1e-9));
        // Thousands of small drags: still a rotation.
        for i in 0..5000 {
            let a = DVec2::new((i as f64 * 0.01).sin() * 0.5, 0.1);
            o.drag(a, a + DVec2::new(0.003, -0.002));
        }
        let v = o.view().unwrap();
        assert!((o.quaternion().length() - 1.0).abs() < 1e-12);
        assert!(v.direction().dot(v.up()).abs() < 1e-12);
        assert!((v.right() - v.direction().cross(v.up())).length() < 1e-12);
    }

    #[test]
    fn the_light_follows_the_pointer_in_camera_space() {
        let view = View::looking(DVec3::new(0.5, -1.0, -0.45)).unwrap();
        let o = Orientation::from_view(&view);
        // A light straight from the viewer, dragged to the top of the ball,
        // ends up pointing along the image's up axis.
        let light = -view.direction();
        let moved = o.drag_light(light, DVec2::ZERO, DVec2::new(0.0, 1.0));
        assert!(close(moved, view.up(), 1e-12), "{moved}");
        assert!((moved.length() - 1.0).abs() < 1e-12);
        // Rotating the view leaves a world light where it is.
        let mut o2 = o;
        o2.drag(DVec2::ZERO, DVec2::new(0.5, 0.2));
        assert!(!close(o2.to_camera(light), o.to_camera(light), 1e-3));
    }

    #[test]
    fn disc_points_flip_the_screen_y_axis() {
        let p = disc_point([150.0, 50.0], [100.0, 100.0], 50.0);
        assert_eq!(p, DVec2::new(1.0, 1.0));
    }
}
