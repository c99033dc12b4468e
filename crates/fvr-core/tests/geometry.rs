//! The geometry contract, checked on images: where an off-centre blob lands
//! for a known view, in FVR, in the ray caster and in the closed form.

use std::sync::Arc;

use fvr_core::kernel::Kernel;
use fvr_core::phantom::{Blob, Phantom};
use fvr_core::raycast::RayCaster;
use fvr_core::renderer::{Renderer, TermWeight};
use fvr_core::spectrum::SpectralVolume;
use fvr_core::{DVec3, Image, ImageGeometry, View};
use glam::DMat3;

fn argmax(img: &Image) -> (usize, usize) {
    let (mut best, mut at) = (f32::NEG_INFINITY, (0, 0));
    for r in 0..img.height() {
        for c in 0..img.width() {
            if img.get(c, r) > best {
                best = img.get(c, r);
                at = (c, r);
            }
        }
    }
    at
}

#[test]
fn an_off_centre_blob_lands_where_the_contract_says() {
    // Volume 40x36x32, spacing 1 x 1.25 x 1; one blob at world (8, -5, 3).
    let centre = DVec3::new(8.0, -5.0, 3.0);
    let phantom = Phantom {
        ellipsoids: vec![],
        blobs: vec![Blob::new(centre, DVec3::splat(2.5), DMat3::IDENTITY, 1.0)],
    };
    let vol = phantom.sample([40, 36, 32], [1.0, 1.25, 1.0], 1);
    // Rays travel +z, up +y: right = z x y = -x, so +x world is on the left
    // and +y world is at the top (row 0).
    let view = View::new(DVec3::Z, DVec3::Y).unwrap();
    assert!((view.right() - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
    assert!((view.up() - DVec3::Y).length() < 1e-12);
    let geom = ImageGeometry::new(41, 39, 1.0).unwrap();
    // Contract: column c = (W-1)/2 + x.right / P, row r = (H-1)/2 - x.up / P.
    let want = (20.0 + centre.dot(view.right()), 19.0 - centre.dot(view.up()));
    assert_eq!(want, (12.0, 24.0));

    let spec = Arc::new(SpectralVolume::<f64>::build(&[&vol], Kernel::exp_semicircle(6, 2.0), 2.0, |_| {}).unwrap());
    let mut r = Renderer::new(spec, geom);
    let mut fvr = r.new_image();
    r.render(&view, &[TermWeight::constant(1.0)], &mut fvr).unwrap();
    let ray = RayCaster::default().render_new(&vol, &view, &geom).unwrap();
    let exact = phantom.project(&view, &geom);
    for (name, img) in [("fvr", &fvr), ("raycast", &ray), ("closed form", &exact)] {
        assert_eq!(argmax(img), (12, 24), "{name}");
    }
    // The peak value is the blob's line integral along z: a sqrt(2 pi) sigma.
    let peak = (2.0 * std::f64::consts::PI).sqrt() * 2.5;
    let got = fvr.get(12, 24) as f64;
    println!("peak: fvr {got:.6}, closed form {peak:.6}");
    assert!((got - peak).abs() < 1e-4 * peak);
}

#[test]
fn even_and_odd_image_sides_put_pixel_centres_on_the_contract() {
    // A blob at the origin: its image is centred between the two middle
    // pixels of an even side and on the middle pixel of an odd side, so the
    // image is symmetric under c -> W-1-c and r -> H-1-r in both cases.
    let phantom = Phantom {
        ellipsoids: vec![],
        blobs: vec![Blob::new(DVec3::ZERO, DVec3::new(3.0, 2.0, 2.5), DMat3::IDENTITY, 1.0)],
    };
    let vol = phantom.sample([32, 33, 30], [1.0; 3], 1);
    let view = View::looking(DVec3::new(0.3, -0.2, 1.0)).unwrap();
    for (w, h) in [(32, 31), (33, 30)] {
        let geom = ImageGeometry::new(w, h, 0.9).unwrap();
        let spec =
            Arc::new(SpectralVolume::<f64>::build(&[&vol], Kernel::exp_semicircle(6, 2.0), 2.0, |_| {}).unwrap());
        let mut r = Renderer::new(spec, geom);
        let mut img = r.new_image();
        r.render(&view, &[TermWeight::constant(1.0)], &mut img).unwrap();
        let mut asym: f64 = 0.0;
        let mut peak: f64 = 0.0;
        for rr in 0..h {
            for c in 0..w {
                let a = img.get(c, rr) as f64;
                let b = img.get(w - 1 - c, h - 1 - rr) as f64;
                asym = asym.max((a - b).abs());
                peak = peak.max(a.abs());
            }
        }
        println!("{w}x{h}: point-symmetry error {:.2e} of the peak", asym / peak);
        // A blob at the origin projects point-symmetrically; es6 error level.
        assert!(asym / peak < 1e-5);
    }
}
