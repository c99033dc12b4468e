//! End-to-end tests of `fvr bench`: a quick run's tables, JSON and plot,
//! the accuracy figures it measures, and bad flags.
//!
//! Only numbers that do not depend on the machine's speed are checked
//! (errors against the direct-DFT and closed-form references, sizes, term
//! counts, memory); the times are reported, not asserted.

use std::path::Path;

use serde_json::Value;

use crate::common;

use common::{fvr, ok, text};

fn number(v: &Value, what: &str) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{what}: not a number: {v}"))
}

#[test]
fn a_quick_run_writes_its_tables_json_and_plot() {
    let dir = common::temp_dir("bench", "quick");
    let (json, plot) = (dir.join("bench.json"), dir.join("front.png"));
    let out = ok(&[
        "bench",
        "--quick",
        "--json",
        json.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    for heading in [
        "## 1. The paper's frame rates",
        "## 2. Speed against error",
        "## 3. Scaling",
        "## 4. Memory",
        "## 6. Batches of views",
        "## 7. The GPU frame",
        "Summary:",
    ] {
        assert!(out.contains(heading), "{heading} missing:\n{out}");
    }
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).expect("valid JSON");
    assert!(doc["machine"]["cpu"].is_string() && doc["machine"]["logical_cores"].as_u64().unwrap() >= 1);
    for key in ["raycast_speedup_256", "sh2_over_unshaded_256"] {
        let v = number(&doc[key]["value"], key);
        assert!(v.is_finite() && v > 0.0, "{key} = {v}");
        assert_eq!(doc[key]["unit"], "ratio");
    }

    // The paper's table: 2 datasets x 4 models x (no cue, cue), the paper's figures beside.
    let rows = doc["paper_table"].as_array().unwrap();
    assert_eq!(rows.len(), 16);
    let paper: Vec<f64> = rows.iter().map(|r| number(&r["paper_fps"], "paper_fps")).collect();
    assert_eq!(
        paper,
        [116.0, 79.0, 98.0, 64.0, 98.0, 64.0, 21.0, 13.0, 27.0, 17.0, 21.0, 14.0, 21.0, 14.0, 5.0, 3.0]
    );

    // Speed against error: 6 kernels x 3 oversampling factors and the ray caster.
    let points = doc["speed_vs_error"].as_array().unwrap();
    assert_eq!(points.len(), 19);
    let exact = |kernel_prefix: &str, sigma: f64| {
        let p = points
            .iter()
            .find(|p| p["kernel"].as_str().is_some_and(|k| k.starts_with(kernel_prefix)) && p["sigma"] == sigma)
            .unwrap_or_else(|| panic!("{kernel_prefix} sigma {sigma} missing"));
        number(&p["relative_rmse_vs_exact_slice"], "exact")
    };
    // The interpolation error falls with the kernel's width at sigma 2
    // (measured on 20^3: trilinear 1.8e-2, cubic 4.2e-3, es4 4.0e-4, es6
    // 4.4e-6, es8 1.5e-7).
    let at2: Vec<f64> = [
        "trilinear",
        "keys-cubic",
        "exp-semicircle(w=4",
        "exp-semicircle(w=6",
        "exp-semicircle(w=8",
    ]
    .iter()
    .map(|k| exact(k, 2.0))
    .collect();
    assert!(at2.windows(2).all(|w| w[1] < w[0]), "{at2:?}");
    assert!(at2[4] < 1e-6, "es8 sigma 2 against the direct DFT: {:e}", at2[4]);
    // The planner's error model bounds every measured interpolation error.
    for p in points.iter().filter(|p| p["kernel"].is_string()) {
        let (measured, predicted) = (
            number(&p["relative_rmse_vs_exact_slice"], "measured"),
            number(&p["predicted_error"], "predicted"),
        );
        assert!(
            measured <= predicted,
            "{}: measured {measured:e} > predicted {predicted:e}",
            p["name"]
        );
    }
    assert!(points.iter().any(|p| p["pareto"] == true));
    let ray = points.last().unwrap();
    assert!(ray["kernel"].is_null() && ray["name"].as_str().unwrap().contains("ray caster"));
    // The ray caster integrates the trilinear interpolant: its error
    // against the closed form is the interpolant's bias, Laplacian / 12 of
    // the projection (the bench's prediction, from the closed-form image).
    // Measured on 64^3 blobs: 1.661e-2 against 1.652e-2 predicted (0.5 %);
    // the bound, 10 %, leaves room for the O(h^4) terms and the 0.5-voxel steps.
    let ray_err = number(&ray["relative_rmse_vs_closed_form"], "ray");
    let ray_pred = number(&ray["predicted_error"], "ray predicted");
    println!("ray caster vs closed form: {ray_err:.3e}, predicted {ray_pred:.3e} (bound: within 10 %)");
    assert!((ray_err / ray_pred - 1.0).abs() < 0.1, "{ray_err:e} vs {ray_pred:e}");

    let scaling = doc["scaling"]["rows"].as_array().unwrap();
    let ns: Vec<u64> = scaling.iter().map(|r| r["n"].as_u64().unwrap()).collect();
    assert_eq!(ns, [64, 128, 256]);
    assert!(number(&doc["scaling"]["exponent_fvr_frame"], "exponent").is_finite());

    // Memory: the spectrum grows with the term volumes (SH order 2: 7 of them).
    let memory = doc["memory"].as_array().unwrap();
    let bytes = |model: &str| {
        memory
            .iter()
            .find(|r| r["dataset"] == "spheres" && r["model"] == model)
            .map(|r| r["spectrum_bytes"].as_u64().unwrap())
            .unwrap()
    };
    assert_eq!(bytes("SH order 2"), 7 * bytes("none"));

    // Batches: trilinear and es4, views per second one by one and batched.
    let batches = doc["batches"].as_array().unwrap();
    let kernels: Vec<&str> = batches.iter().map(|r| r["kernel"].as_str().unwrap()).collect();
    assert_eq!(kernels, ["trilinear", "es4"]);
    for r in batches {
        for key in ["one_by_one_one_thread_views_per_s", "batch_views_per_s", "ratio"] {
            let v = number(&r[key], key);
            assert!(v.is_finite() && v > 0.0, "{key} = {v}");
        }
    }

    let png = image::open(&plot).expect("the plot is a PNG");
    assert_eq!((png.width(), png.height()), (1000, 700));
    let _ = std::fs::remove_dir_all(dir);
}

fn gpu_required() -> bool {
    std::env::var("FVR_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

#[test]
fn the_gpu_section_alone_matches_the_cpu_frame() {
    let dir = common::temp_dir("bench", "gpu");
    let json = dir.join("gpu.json");
    let out = ok(&["bench", "--quick", "--section", "gpu", "--json", json.to_str().unwrap()]);
    assert!(out.contains("## 7. The GPU frame"), "{out}");
    for other in ["## 1.", "## 2.", "## 3.", "## 4.", "## 5.", "## 6."] {
        assert!(!out.contains(other), "{other} measured with --section gpu:\n{out}");
    }
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).expect("valid JSON");
    assert_eq!(doc["sections"], serde_json::json!(["gpu"]));
    assert!(doc["paper_table"].as_array().unwrap().is_empty());
    let gpu = &doc["gpu"];
    if gpu["adapter"].is_null() {
        assert!(
            !gpu_required(),
            "FVR_REQUIRE_GPU=1 but no adapter: {}",
            gpu["not_measured"]
        );
        assert!(out.contains("Not measured: no GPU adapter"), "{out}");
        return;
    }
    // Six scenes per case (four with f32 textures, two with f16); the
    // quick sizes of a software adapter: 32^3 -> 64^2.
    let rows = gpu["rows"].as_array().unwrap();
    assert_eq!(rows.len() % 6, 0, "{rows:?}");
    assert!(!rows.is_empty());
    assert_eq!(number(&gpu["bound_relative_rmse"], "bound"), 1e-5);
    // The f16 bound: f16 rounding's 5e-4 plus 2e-3 per 2^-9 of the filter's
    // measured weight error (at least 4 fractional bits on a conforming
    // adapter: at most 3.25e-2), so a bound that follows the measurement.
    let bits = number(&gpu["filter_fractional_bits"], "filter bits");
    let half = number(&gpu["bound_relative_rmse_f16"], "f16 bound");
    let want = 5e-4 + 2e-3 * 2f64.powf(9.0 - bits);
    println!("filter weights: {bits:.1} fractional bits, f16 bound {half:.3e}");
    assert!(
        (half - want).abs() <= 1e-9 * want && bits >= 4.0,
        "{half:e} vs {want:e} at {bits} bits"
    );
    if gpu["software"] == true {
        // lavapipe filters with f32 weights (22 bits): the bound is f16's.
        assert!(bits > 20.0 && half < 5.01e-4, "{bits} bits, bound {half:e}");
    }
    assert!(gpu["limits"]["max_texture_dimension_3d"].as_u64().unwrap() >= 256);
    for r in rows {
        let scene = r["scene"].as_str().unwrap();
        assert!(r["not_measured"].is_null(), "{scene}: {}", r["not_measured"]);
        // The f16 path rounds each spectrum value to 2^-11; f32 differs in
        // the FFTs' rounding only (lavapipe, measured: 1.6e-7 to 2.3e-7 with
        // f32 textures).
        let bound = if scene.contains("f16") { half } else { 1e-5 };
        assert_eq!(number(&r["bound_relative_rmse"], "row bound"), bound, "{scene}");
        let rmse = number(&r["relative_rmse_gpu_vs_cpu"], "rmse");
        let worst = number(&r["max_difference_over_peak"], "max");
        println!(
            "{} {scene}: GPU vs CPU relative RMSE {rmse:.2e}, max/peak {worst:.2e} (bound {bound:e})",
            r["volume"]
        );
        assert!(rmse <= bound, "{scene}: {rmse:e}");
        assert_eq!(r["gpu_equals_cpu"], true);
        for key in ["gpu_frame_ms", "cpu_frame_ms", "upload_s", "preprocess_s"] {
            let v = number(&r[key], key);
            assert!(v.is_finite() && v > 0.0, "{key} = {v}");
        }
        assert!(r["spectrum_bytes"].as_u64().unwrap() > 0);
    }
    // The cued and plain SH order 2 rows share one spectrum, with more
    // term spectra than the density alone.
    let bytes = |scene: &str| {
        rows.iter()
            .find(|r| r["scene"] == scene)
            .and_then(|r| r["spectrum_bytes"].as_u64())
            .unwrap_or_else(|| panic!("{scene} missing"))
    };
    assert_eq!(bytes("SH order 2, es4"), bytes("SH order 2, es4, depth cue 0.25"));
    assert!(bytes("SH order 2, es4") > bytes("unshaded, es4"));
    // The workgroup settings, one sweep per case, on the cued SH order 2
    // spectrum: the default (slice 8x8, FFT 64/1024) first, then the seven
    // other slice shapes with the default FFT and the seven other FFT
    // settings with the default slice shape; every setting within the
    // device's limits measured, each frame within 1e-6 of the default's.
    let sweeps = gpu["workgroups"].as_array().expect("workgroups");
    assert_eq!(sweeps.len(), rows.len() / 6, "{sweeps:?}");
    let limits = &gpu["limits"];
    let limit = |name: &str| limits[name].as_u64().unwrap_or_else(|| panic!("limit {name}"));
    let invocations = limit("max_compute_invocations_per_workgroup");
    let storage = limit("max_compute_workgroup_storage_size");
    let default = serde_json::json!({"slice": [8, 8], "fft": [64, 1024]});
    for sw in sweeps {
        assert_eq!(sw["default"], default);
        assert_eq!(sw["scene"], "SH order 2, es4, depth cue 0.25");
        let settings = sw["settings"].as_array().unwrap();
        assert_eq!(settings.len(), 15, "{settings:?}");
        assert_eq!(settings[0]["slice"], default["slice"]);
        assert_eq!(settings[0]["fft"], default["fft"]);
        let (mut slices, mut ffts) = (0, 0);
        for st in settings {
            let [l, k] = [0, 1].map(|i| st["slice"][i].as_u64().unwrap());
            let [threads, points] = [0, 1].map(|i| st["fft"][i].as_u64().unwrap());
            let slice_default = st["slice"] == default["slice"];
            let fft_default = st["fft"] == default["fft"];
            assert!(slice_default || fft_default, "one varied at a time: {st}");
            slices += usize::from(!slice_default);
            ffts += usize::from(!fft_default);
            let over = if l * k > invocations || threads > invocations {
                Some("max_compute_invocations")
            } else if 16 * points > storage {
                Some("max_compute_workgroup_storage_size")
            } else {
                None
            };
            if let Some(over) = over {
                assert!(st["not_measured"].as_str().unwrap().contains(over), "{st}");
                continue;
            }
            assert!(st["not_measured"].is_null(), "{st}");
            let frame = number(&st["gpu_frame_ms"], "frame");
            if slice_default && fft_default {
                // The reference frame.
                assert!(st["max_difference_from_default_over_peak"].is_null(), "{st}");
                assert!(frame > 0.0, "{st}");
                continue;
            }
            let apart = number(&st["max_difference_from_default_over_peak"], "apart");
            println!(
                "{} slice workgroup {l}x{k}, FFT workgroup {threads}/{points}: frame {frame:.2} ms, {apart:.1e} \
                 of the peak from the default's",
                sw["volume"]
            );
            assert!(apart <= 1e-6 && frame > 0.0, "{st}");
            assert_eq!(st["equals_default"], true);
        }
        assert_eq!((slices, ffts), (7, 7), "{settings:?}");
    }
    assert!(out.contains("| 16x8 | 64/1024 |"), "{out}");
    assert!(out.contains("| 8x8 | 256/1024 |"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_sections_are_refused_before_measuring() {
    let out = fvr(&["bench", "--quick", "--section", "gpus"]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("gpus") && err.contains("tradeoff"), "{err}");
    let dir = common::temp_dir("bench", "section-plot");
    let plot = dir.join("front.png");
    let out = fvr(&["bench", "--quick", "--section", "gpu", "--plot", plot.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("--plot") && err.contains("--section tradeoff"), "{err}");
    assert!(!plot.exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_output_names_are_refused_before_measuring() {
    let dir = common::temp_dir("bench", "bad");
    let txt = dir.join("out.txt");
    let out = fvr(&["bench", "--quick", "--json", txt.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("--json") && err.contains(".json"), "{err}");
    let missing = dir.join("no-such-folder").join("p.png");
    let out = fvr(&["bench", "--quick", "--plot", missing.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains("--plot") && err.contains("no-such-folder"), "{err}");
    let out = fvr(&["bench", "--quick", "--input", "/nonexistent/brain.nii.gz"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("/nonexistent/brain.nii.gz"));
    assert!(!Path::new(&missing).exists() && !txt.exists());
    let _ = std::fs::remove_dir_all(dir);
}
