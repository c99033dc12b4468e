//! End-to-end tests of `fvr paper`: the figure grids, figures.md, and a bad `--out`.

use std::path::{Path, PathBuf};

use fvr::paper::PAPER_FPS;
use ndarray::Array3;
use ndarray_npy::WriteNpyExt;

use crate::common;

use common::{fvr, ok, text};

fn temp_dir_paper(name: &str) -> PathBuf {
    common::temp_dir("paper", name)
}

/// The paper's models in its table's order (plain, linear, cubic, SH).
const MODEL_PREFIXES: [&str; 4] = ["none", "hemispherical", "gchs", "sh"];

/// A small head-like stand-in for the brain: a bright shell around a
/// dimmer ellipsoid with an off-centre blob, smooth enough to shade.
fn write_tiny_brain(path: &Path) {
    let (nz, ny, nx) = (30usize, 36usize, 32usize);
    let a = Array3::from_shape_fn((nz, ny, nx), |(k, j, i)| {
        let p = [
            (i as f64 - (nx - 1) as f64 / 2.0) / 13.0,
            (j as f64 - (ny - 1) as f64 / 2.0) / 15.0,
            (k as f64 - (nz - 1) as f64 / 2.0) / 12.0,
        ];
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let step = |x: f64| 1.0 / (1.0 + (-x * 12.0).exp());
        let shell = step(1.0 - r) - 0.6 * step(0.85 - r);
        let q = [p[0] - 0.3, p[1] + 0.2, p[2] - 0.1];
        let blob = (-(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]) / 0.05).exp();
        (100.0 * shell + 60.0 * blob) as f32
    });
    let file = std::fs::File::create(path).expect("create the npy file");
    a.write_npy(file).expect("write the npy file");
}

/// Decodes a figure, checks its grid size, and that no panel is blank.
fn check_figure(path: &Path, panel: u32, gap: u32) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("decode {}: {e}", path.display()))
        .to_luma8();
    let (w, h) = img.dimensions();
    assert_eq!((w, h), (2 * panel + gap, 3 * panel + 2 * gap), "{}", path.display());
    for row in 0..3 {
        for col in 0..2 {
            let (x0, y0) = (col * (panel + gap), row * (panel + gap));
            let (mut n, mut sum, mut sum2) = (0.0f64, 0.0f64, 0.0f64);
            for y in y0..y0 + panel {
                for x in x0..x0 + panel {
                    let v = img.get_pixel(x, y)[0] as f64;
                    n += 1.0;
                    sum += v;
                    sum2 += v * v;
                }
            }
            let var = sum2 / n - (sum / n).powi(2);
            assert!(
                var > 1.0,
                "{} panel ({row}, {col}) is blank: variance {var}",
                path.display()
            );
        }
        // The gaps are white.
        if row < 2 {
            let y = row * (panel + gap) + panel;
            assert!(
                (0..w).all(|x| img.get_pixel(x, y)[0] == 255),
                "{}: gap row {y}",
                path.display()
            );
        }
    }
}

/// The rows of the markdown table that follows `heading`, split into cells.
fn table_rows(md: &str, heading: &str) -> Vec<Vec<String>> {
    let start = md
        .find(heading)
        .unwrap_or_else(|| panic!("no {heading:?} in figures.md:\n{md}"));
    md[start..]
        .lines()
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| l.trim_matches('|').split('|').map(|c| c.trim().to_string()).collect())
        .collect()
}

/// The frame-rate table holds the paper's numbers for every dataset run and
/// finite measured rates; the error table finite errors below 1 for the
/// better approximations.
fn check_tables(md: &str, datasets: &[(&str, [[f64; 2]; 4])]) {
    let rows = table_rows(md, "## Frame rates");
    assert_eq!(rows.len(), 8 * datasets.len(), "{md}");
    for (d, (name, paper)) in datasets.iter().enumerate() {
        for (m, pair) in paper.iter().enumerate() {
            for (c, &want) in pair.iter().enumerate() {
                let row = &rows[8 * d + 2 * m + c];
                assert_eq!(row[0], *name, "{row:?}");
                // The paper's rates are quoted beside ours: the row's model
                // and cue are the paper's (its rate is the one for them).
                let got: f64 = row[4].parse().unwrap_or_else(|_| panic!("paper fps in {row:?}"));
                assert_eq!(got, want, "{row:?}: not the paper's rate for this model and cue");
                assert!(row[1].to_lowercase().starts_with(MODEL_PREFIXES[m]), "{row:?}");
                assert_eq!(row[2], if c == 0 { "no" } else { "0.5" }, "{row:?}");
                // The depth cue is a kernel change, not a term volume: both
                // rows of a model slice the same number of volumes.
                let terms: usize = row[3].parse().unwrap_or_else(|_| panic!("term volumes in {row:?}"));
                let other: usize = rows[8 * d + 2 * m + (1 - c)][3].parse().unwrap();
                assert!(terms >= 1 && terms == other, "{row:?}");
                // Two timed sizes: the panel size and 512x512, each fps and ratio.
                assert_eq!(row.len(), 9, "{row:?}");
                for i in [5, 7] {
                    let fps: f64 = row[i].parse().unwrap_or_else(|_| panic!("fps in {row:?}"));
                    assert!(fps.is_finite() && fps > 0.0, "{row:?}");
                    let ratio: f64 = row[i + 1].parse().unwrap_or_else(|_| panic!("ratio in {row:?}"));
                    assert!((ratio - fps / want).abs() <= 0.01 * ratio.max(1.0), "{row:?}");
                }
            }
        }
    }
    let errors = table_rows(md, "## Approximation error");
    assert_eq!(errors.len(), 4 * datasets.len(), "{md}");
    for row in &errors {
        for i in [3, 4] {
            let e: f64 = row[i].parse().unwrap_or_else(|_| panic!("error in {row:?}"));
            assert!(e.is_finite() && e > 0.0, "{row:?}");
        }
    }
    // GCHS and SH approximate max(0, N.L) better than the hemispherical model.
    for d in 0..datasets.len() {
        let e = |m: usize| -> f64 { errors[4 * d + m][3].parse().unwrap() };
        assert!(e(1) < e(0) && e(2) < e(0) && e(3) < e(0), "{errors:?}");
    }
}

#[test]
fn paper_quick_writes_every_figure_and_the_tables() {
    let dir = temp_dir_paper("all");
    let brain = dir.join("brain.npy");
    write_tiny_brain(&brain);
    // A directory that does not exist yet: `paper` creates it.
    let out = dir.join("figures").join("quick");
    let stdout = ok(&[
        "paper",
        "--quick",
        "--spheres-size",
        "40",
        "--input",
        brain.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    for n in 3..=7 {
        check_figure(&out.join(format!("fig{n}.png")), 128, 2);
    }
    let md = std::fs::read_to_string(out.join("figures.md")).expect("figures.md");
    let (spheres, brain) = (PAPER_FPS.map(|r| r.spheres), PAPER_FPS.map(|r| r.brain));
    check_tables(&md, &[("spheres", spheres), ("brain", brain)]);
    assert!(md.contains("Pentium 4") && md.contains("depth cue C = 0.5"), "{md}");
    for n in 3..=7 {
        assert!(
            md.contains(&format!("(fig{n}.png)")),
            "figure {n} missing in figures.md"
        );
    }
    // The table also goes to stdout, with the machine.
    assert!(
        stdout.contains("| spheres | none (plain FVR) | no | 1 | 116 |"),
        "{stdout}"
    );
    assert!(stdout.contains("machine"), "{stdout}");
    // Nothing but the figures and the table is left behind.
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["fig3.png", "fig4.png", "fig5.png", "fig6.png", "fig7.png", "figures.md"]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn paper_without_the_brain_writes_the_spheres_figures() {
    let dir = temp_dir_paper("spheres");
    ok(&[
        "paper",
        "--quick",
        "--no-brain",
        "--spheres-size",
        "32",
        "--panel-size",
        "48",
        "--window",
        "panel",
        "--out",
        dir.to_str().unwrap(),
    ]);
    for n in [3, 5, 7] {
        check_figure(&dir.join(format!("fig{n}.png")), 48, 2);
    }
    assert!(!dir.join("fig4.png").exists() && !dir.join("fig6.png").exists());
    let md = std::fs::read_to_string(dir.join("figures.md")).expect("figures.md");
    check_tables(&md, &[("spheres", PAPER_FPS.map(|r| r.spheres))]);
    assert!(md.contains("**Figure 4**: skipped"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unwritable_out_is_a_clear_error() {
    let dir = temp_dir_paper("bad-out");
    let file = dir.join("a-file");
    std::fs::write(&file, b"not a directory").unwrap();
    for bad in [file.join("sub"), file.clone()] {
        let out = fvr(&["paper", "--quick", "--no-brain", "--out", bad.to_str().unwrap()]);
        assert!(!out.status.success(), "{bad:?} accepted");
        let err = text(&out.stderr);
        assert!(
            err.contains(&format!("--out {}", bad.display())) && err.contains("directory"),
            "{err}"
        );
        assert!(text(&out.stdout).is_empty(), "work was done before the check");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
