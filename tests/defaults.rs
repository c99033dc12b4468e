//! The first run as a new user meets it: `fvr render` with no arguments
//! renders the bundled head with the paper's shading visible.

use crate::common;

use std::path::Path;

use common::{command, temp_dir, text};
use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

fn read_npy(path: &Path) -> Array2<f32> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    Array2::<f32>::read_npy(file).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

fn norm(a: &Array2<f32>) -> f64 {
    a.iter().map(|&v| (v as f64).powi(2)).sum::<f64>().sqrt()
}

/// The default image shows the shading on a dark background.
///
/// - Its diffuse part (the same render with `--ambient 0`) is at least half
///   of its norm: kd auto balances the diffuse emission against the
///   paper's ambient one. Measured 53.4 % (kd 8.51; kd = 1 gave 11 %).
/// - The air whose rays cross the volume's box is dark: pixels at least 8
///   pixels from where the plain projection reaches 1 % of its peak (the
///   band-limited image's blur and ringing at the silhouette are not fog)
///   average at most 0.1 % of the image's peak. With the border's mean as
///   the background (12, the neck's cut) the box's faces showed at 0.074 %
///   (SH, 256^2; 0.84 % hemispherical, ray-cast); measured now 0.0002 %
///   (mean magnitude 0.011 %).
/// - The head's air is masked to 0, so the automatic noise floor measures
///   none and says so.
///
/// The two shaded renders share one spectrum through a cache directory of
/// the test's own.
#[test]
fn the_default_image_shows_the_shading_on_a_dark_background() {
    use fvr_core::geometry::box_chord;
    let d = temp_dir("defaults", "first-run");
    let cache = d.join("cache");
    let render = |out: &Path, extra: &[&str]| {
        let o = command()
            .args(["render", "--backend", "cpu", "--out", out.to_str().unwrap(), "--cache"])
            .arg(&cache)
            .args(extra)
            .output()
            .expect("run fvr");
        assert!(o.status.success(), "{}", text(&o.stderr));
        text(&o.stdout)
    };
    let (full, diffuse_only, plain) = (d.join("default.npy"), d.join("diffuse.npy"), d.join("plain.npy"));
    let report = render(&full, &[]);
    let line = |prefix: &str| {
        report
            .lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_default()
            .to_string()
    };
    assert!(
        line("shading").contains("diffuse") && line("shading").contains("(auto: 0.3 x mean density"),
        "{report}"
    );
    assert!(line("noise floor").contains("0 (auto: the background"), "{report}");
    let report2 = render(&diffuse_only, &["--ambient", "0"]);
    assert!(report2.contains("spectrum read from"), "{report2}");
    render(&plain, &["--shading", "none"]);
    let (a, b, plain) = (read_npy(&full), read_npy(&diffuse_only), read_npy(&plain));
    let share = norm(&b) / norm(&a);
    eprintln!(
        "default image: the diffuse part is {:.1} % of the norm (bound: at least 50 %)",
        100.0 * share
    );
    assert!(share >= 0.5, "{share}");

    let volume = fvr_core::defaults::bundled_volume().expect("the bundled head");
    let view = fvr_core::defaults::view();
    let (h, w) = plain.dim();
    let geometry = fvr_core::ImageGeometry::covering(w, h, volume.bounding_radius()).expect("geometry");
    let peak_plain = plain.iter().fold(0.0f32, |m, &v| m.max(v));
    let head: Vec<bool> = plain.iter().map(|&v| v >= 0.01 * peak_plain).collect();
    let near_head = |r: usize, c: usize| {
        let (r0, r1) = (r.saturating_sub(8), (r + 8).min(h - 1));
        let (c0, c1) = (c.saturating_sub(8), (c + 8).min(w - 1));
        (r0..=r1).any(|rr| (c0..=c1).any(|cc| head[rr * w + cc]))
    };
    let half = volume.half_extent();
    let air: Vec<usize> = (0..h * w)
        .filter(|&i| {
            let (r, c) = (i / w, i % w);
            box_chord(geometry.pixel_center(&view, c, r), view.direction(), half) > 0.0 && !near_head(r, c)
        })
        .collect();
    assert!(air.len() > 1000, "{} air pixels in the box", air.len());
    let peak = a.iter().fold(0.0f64, |m, &v| m.max(v as f64));
    let flat = a.as_slice().expect("standard layout");
    let mean = air.iter().map(|&i| flat[i] as f64).sum::<f64>() / air.len() as f64 / peak;
    let mean_abs = air.iter().map(|&i| (flat[i] as f64).abs()).sum::<f64>() / air.len() as f64 / peak;
    eprintln!(
        "in-box air ({} pixels): mean {:.4} % of the peak (bound 0.1 %), mean magnitude {:.4} %",
        air.len(),
        100.0 * mean,
        100.0 * mean_abs
    );
    assert!(mean.abs() <= 1e-3, "{mean:e}");
    let _ = std::fs::remove_dir_all(&d);
}

/// `fvr render` of a small spheres phantom on the CPU into `out`, with `extra` flags.
fn small_render(out: &Path, extra: &[&str]) -> std::process::Output {
    command()
        .args([
            "render",
            "--phantom",
            "spheres",
            "--phantom-size",
            "24",
            "--size",
            "32x32",
            "--backend",
            "cpu",
        ])
        .arg("--out")
        .arg(out)
        .args(extra)
        .output()
        .expect("run fvr")
}

/// `--noise-floor` sets the floor, names itself in errors, and a floor
/// makes SH's linear part three term volumes of its own.
#[test]
fn a_fixed_noise_floor_is_kept() {
    let d = temp_dir("defaults", "floor");
    let out = d.join("x.npy");
    let run = |extra: &[&str]| small_render(&out, extra);
    let o = run(&["--noise-floor", "0.02"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(stdout.lines().any(|l| l == "noise floor 0.02"), "{stdout}");
    assert!(stdout.contains("10 term volumes, noise floor 0.0200"), "{stdout}");
    let o = run(&["--noise-floor", "off"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert!(
        stdout.lines().any(|l| l == "noise floor off") && stdout.contains("7 term volumes"),
        "{stdout}"
    );
    let bad = run(&["--noise-floor", "-1"]);
    assert!(!bad.status.success());
    assert!(text(&bad.stderr).contains("--noise-floor"), "{}", text(&bad.stderr));
    let _ = std::fs::remove_dir_all(&d);
}

/// A fixed kd is used as given, and named as given.
#[test]
fn a_fixed_diffuse_weight_is_kept() {
    let d = temp_dir("defaults", "fixed");
    let out = d.join("x.npy");
    let o = small_render(&out, &["--diffuse", "2.5"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    let line = stdout.lines().find(|l| l.starts_with("shading")).unwrap_or_default();
    assert!(line.contains("diffuse 2.5,") && !line.contains("auto"), "{line}");
    let bad = command()
        .args(["render", "--diffuse", "-1", "--out"])
        .arg(&out)
        .output()
        .expect("run fvr");
    assert!(!bad.status.success());
    assert!(text(&bad.stderr).contains("--diffuse"), "{}", text(&bad.stderr));
    let _ = std::fs::remove_dir_all(&d);
}
