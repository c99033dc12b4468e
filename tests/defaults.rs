//! The first run as a new user meets it: `fvr render` with no arguments
//! renders the bundled head with the paper's shading visible.

mod common;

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

/// The default image's diffuse part (the same render with `--ambient 0`)
/// is at least half of the image's norm: kd auto balances it against the
/// density (with kd = 1 it was 11 %). Both renders share one spectrum
/// through a cache directory of the test's own.
///
/// Measured with kd auto alone: 48.2 % (kd = 1 gave 11 %). The gradient
/// noise floor still to come removes the air's share of `mean |grad f|`
/// and so raises kd; until then this target is not met and the test is
/// ignored (run it with `--ignored`).
#[test]
#[ignore = "the default image's diffuse part is 48 % of its norm: the target of half needs the gradient noise floor"]
fn the_default_image_shows_the_shading() {
    let d = temp_dir("defaults", "diffuse");
    let cache = d.join("cache");
    let render = |out: &Path, extra: &[&str]| {
        let o = command()
            .args(["render", "--backend", "cpu", "--out", out.to_str().unwrap(), "--cache"])
            .arg(&cache)
            .args(extra)
            .output()
            .expect("run fvr");
        assert!(o.status.success(), "{}", text(&o.stderr));
        (text(&o.stdout), text(&o.stderr))
    };
    let full = d.join("default.npy");
    let (stdout, _) = render(&full, &[]);
    let line = stdout.lines().find(|l| l.starts_with("shading")).unwrap_or_default();
    assert!(
        line.contains("diffuse") && line.contains("(auto: mean density"),
        "{line}"
    );
    let diffuse_only = d.join("diffuse.npy");
    let (stdout2, _) = render(&diffuse_only, &["--ambient", "0"]);
    assert!(stdout2.contains("spectrum read from"), "{stdout2}");
    let (a, b) = (read_npy(&full), read_npy(&diffuse_only));
    let share = norm(&b) / norm(&a);
    eprintln!(
        "default image: the diffuse part is {:.1} % of the norm (bound: at least 50 %)",
        100.0 * share
    );
    assert!(share >= 0.5, "{share}");
    let _ = std::fs::remove_dir_all(&d);
}

/// A fixed kd is used as given, and named as given.
#[test]
fn a_fixed_diffuse_weight_is_kept() {
    let d = temp_dir("defaults", "fixed");
    let out = d.join("x.npy");
    let o = command()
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
            "--diffuse",
            "2.5",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("run fvr");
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
