//! End-to-end tests of the spectral cache (`--cache`, `--no-cache`) and of
//! the spectrum band (`--band`, cropping under `--memory`).

use std::path::{Path, PathBuf};

use fvr_core::image::relative_rmse;
use ndarray::Array2;
use ndarray_npy::ReadNpyExt;

use crate::common;

use common::{fvr, ok, text};

fn dir(name: &str) -> PathBuf {
    common::temp_dir("cache", name)
}

fn read_npy(path: &Path) -> Array2<f32> {
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("open {}: {e}", path.display()));
    Array2::<f32>::read_npy(file).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// A shaded render (three term volumes) of a small phantom into `out`, with `extra` flags.
fn render(out: &Path, extra: &[&str]) -> (String, String) {
    let out_s = out.to_str().unwrap();
    let mut args = vec![
        "render",
        "--phantom",
        "blobs",
        "--phantom-size",
        "40x36x32",
        "--shading",
        "hemispherical",
        "--size",
        "48x40",
        "--backend",
        "cpu",
        "--out",
        out_s,
    ];
    args.extend_from_slice(extra);
    let o = fvr(&args);
    assert!(
        o.status.success(),
        "fvr {args:?} failed:\n{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    (text(&o.stdout), text(&o.stderr))
}

fn entries(cache: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(cache)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn a_second_render_reads_the_spectrum_and_draws_the_same_image() {
    let d = dir("hit");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    let (first, _) = render(&d.join("a.npy"), &["--cache", c]);
    assert!(first.contains("spectrum written to"), "{first}");
    let files = entries(&cache);
    assert_eq!(files.len(), 1, "one entry, no temporary file: {files:?}");
    assert!(files[0].extension().is_some_and(|e| e == "fvrspec"));
    let (second, _) = render(&d.join("b.npy"), &["--cache", c]);
    assert!(second.contains("spectrum read from"), "{second}");
    assert!(second.contains("spectral cache read"), "{second}");
    assert!(!second.contains("preprocess (FFT)"), "{second}");
    // The same spectrum, bit for bit: the same image.
    assert_eq!(
        std::fs::read(d.join("a.npy")).unwrap(),
        std::fs::read(d.join("b.npy")).unwrap()
    );
    // A parameter that changes the spectrum is another entry.
    let (other, _) = render(&d.join("c.npy"), &["--cache", c, "--kernel", "es6"]);
    assert!(other.contains("spectrum written to"), "{other}");
    assert_eq!(entries(&cache).len(), 2);
    // --no-cache neither reads nor writes.
    let (none, _) = render(&d.join("d.npy"), &["--no-cache"]);
    assert!(!none.contains("cache "), "{none}");
}

#[test]
fn a_damaged_entry_is_reported_and_rebuilt_never_used() {
    let d = dir("damaged");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    render(&d.join("good.npy"), &["--cache", c]);
    let entry = entries(&cache).pop().expect("an entry");
    let valid = std::fs::read(&entry).unwrap();
    let good = std::fs::read(d.join("good.npy")).unwrap();
    let mut flipped = valid.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let damages: [(&str, Vec<u8>, &str); 4] = [
        ("one flipped bit", flipped, "corrupt"),
        ("truncated", valid[..valid.len() / 3].to_vec(), "truncated"),
        ("empty", Vec::new(), "truncated"),
        (
            "other format version",
            {
                let mut v = valid.clone();
                v[8] = v[8].wrapping_add(1);
                v
            },
            "stale",
        ),
    ];
    for (what, bytes, reason) in damages {
        std::fs::write(&entry, &bytes).unwrap();
        let out = d.join(format!("{}.npy", what.replace(' ', "-")));
        let (stdout, stderr) = render(&out, &["--cache", c]);
        assert!(
            stderr.contains("is invalid") && stderr.contains(reason) && stderr.contains("rebuilding"),
            "{what}: {stderr}"
        );
        assert!(stdout.contains("spectrum written to"), "{what}: {stdout}");
        assert_eq!(std::fs::read(&out).unwrap(), good, "{what}: the rebuilt image");
        assert_eq!(
            std::fs::read(&entry).unwrap(),
            valid,
            "{what}: the entry is rewritten whole"
        );
    }
}

#[test]
fn a_cache_that_is_not_a_directory_is_refused_by_name() {
    let d = dir("not-a-dir");
    let file = d.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let o = fvr(&[
        "render",
        "--phantom",
        "spheres",
        "--phantom-size",
        "16x16x16",
        "--out",
        d.join("x.png").to_str().unwrap(),
        "--cache",
        file.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("--cache") && err.contains("plain-file") && err.contains("not a directory"),
        "{err}"
    );
    assert!(!d.join("x.png").exists());
    // A cache directory that cannot be created is a note, not a failure.
    let (stdout, stderr) = render(&d.join("y.npy"), &["--cache", file.join("below").to_str().unwrap()]);
    assert!(stderr.contains("cannot write the spectral cache"), "{stderr}");
    assert!(stdout.contains("not stored"), "{stdout}");
    // A cache too small for the entry: not stored, said so.
    let (stdout, stderr) = render(
        &d.join("z.npy"),
        &["--cache", d.join("small").to_str().unwrap(), "--cache-size", "1K"],
    );
    assert!(stderr.contains("exceeds --cache-size"), "{stderr}");
    assert!(stdout.contains("not stored"), "{stdout}");
}

#[test]
fn the_image_band_gives_the_same_image_with_a_fraction_of_the_spectrum() {
    let d = dir("band");
    let full = d.join("full.npy");
    let image = d.join("image.npy");
    // 64^3 into 32x32: the image shows about half the volume's band per axis.
    let args = |out: &Path, band: &str| {
        vec![
            "render".to_string(),
            "--phantom".into(),
            "blobs".into(),
            "--phantom-size".into(),
            "64x64x64".into(),
            "--size".into(),
            "32x32".into(),
            "--view".into(),
            "1,-0.5,-0.3".into(),
            "--backend".into(),
            "cpu".into(),
            "--no-cache".into(),
            "--band".into(),
            band.into(),
            "--out".into(),
            out.to_str().unwrap().into(),
        ]
    };
    let run = |out: &Path, band: &str| {
        let a = args(out, band);
        ok(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    let f = run(&full, "full");
    let i = run(&image, "image");
    assert!(f.contains("band        the whole Nyquist box"), "{f}");
    assert!(i.contains("band        |q| <="), "{i}");
    let e = relative_rmse(
        read_npy(&image).as_slice().unwrap(),
        read_npy(&full).as_slice().unwrap(),
    );
    println!("--band image vs --band full: relative RMSE {e:e} (bound 1e-6)");
    assert!(e <= 1e-6, "{e:e}");
    // `fvr plan` says the same.
    let plan = ok(&[
        "plan",
        "--phantom",
        "blobs",
        "--phantom-size",
        "64x64x64",
        "--size",
        "32x32",
        "--band",
        "image",
    ]);
    assert!(plan.contains("band         |q| <="), "{plan}");
}

#[test]
fn a_memory_limit_below_the_whole_spectrum_crops_to_the_image_band() {
    // 128^3 at sigma 2: the whole spectrum is about 75 MiB; a 24 MiB limit
    // forbids it, and a 64x64 image needs only its band.
    let d = dir("memory");
    let out = d.join("small.npy");
    let common_args = [
        "--phantom",
        "blobs",
        "--phantom-size",
        "128x128x128",
        "--shading",
        "none",
        "--size",
        "64x64",
        "--oversampling",
        "2",
        "--backend",
        "cpu",
        "--no-cache",
    ];
    let mut args = vec!["render"];
    args.extend_from_slice(&common_args);
    args.extend_from_slice(&["--memory", "24M", "--out", out.to_str().unwrap()]);
    let s = ok(&args);
    assert!(s.contains("band        |q| <="), "{s}");
    let mut full_args = vec!["render"];
    full_args.extend_from_slice(&common_args);
    let full = d.join("full.npy");
    full_args.extend_from_slice(&["--out", full.to_str().unwrap()]);
    ok(&full_args);
    let e = relative_rmse(read_npy(&out).as_slice().unwrap(), read_npy(&full).as_slice().unwrap());
    println!("cropped under --memory 24M vs the whole spectrum: relative RMSE {e:e} (bound 1e-6)");
    assert!(e <= 1e-6, "{e:e}");
    // --band full under the same limit is refused, naming the flag.
    let no = d.join("no.npy");
    let mut refused = vec!["render"];
    refused.extend_from_slice(&common_args);
    refused.extend_from_slice(&["--memory", "24M", "--band", "full", "--out", no.to_str().unwrap()]);
    let o = fvr(&refused);
    assert!(!o.status.success());
    let err = text(&o.stderr);
    assert!(
        err.contains("--memory") && err.contains("--band auto or image"),
        "{err}"
    );
}

/// `fvr cache ...` with `envs` set and `FVR_NO_CACHE` removed unless named
/// in `envs` (every other test runs with the cache off).
fn cache_cmd(args: &[&str], envs: &[(&str, &Path)]) -> std::process::Output {
    let mut c = common::command();
    c.arg("cache")
        .args(args)
        .env_remove("FVR_NO_CACHE")
        .env_remove("FVR_CACHE_DIR");
    for (k, v) in envs {
        c.env(k, v);
    }
    c.output().expect("run the fvr binary")
}

/// `fvr cache ...`, asserted to succeed: its stdout.
fn cache_ok(args: &[&str], envs: &[(&str, &Path)]) -> String {
    let o = cache_cmd(args, envs);
    assert!(
        o.status.success(),
        "fvr cache {args:?} failed:\n{}\n{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    text(&o.stdout)
}

/// Sizes as `fvr cache` prints them (binary units, one decimal).
fn human(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 30 => format!("{:.1} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        1 => "1 byte".to_string(),
        b => format!("{b} bytes"),
    }
}

fn total_bytes(files: &[PathBuf]) -> u64 {
    files.iter().map(|f| std::fs::metadata(f).unwrap().len()).sum()
}

#[test]
fn cache_list_shows_an_empty_and_a_filled_directory() {
    let d = dir("list");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    let bound = format!("bound {} (--cache-size)", human(fvr_core::cache::DEFAULT_MAX_BYTES));
    let missing = cache_ok(&["list", "--cache", c], &[]);
    println!("{missing}");
    assert!(
        missing.contains(c) && missing.contains("no entries") && missing.contains("does not exist yet"),
        "{missing}"
    );
    assert!(missing.contains(&bound), "{missing}");
    std::fs::create_dir(&cache).unwrap();
    let empty = cache_ok(&["list", "--cache", c], &[]);
    assert!(
        empty.contains("no entries") && !empty.contains("does not exist"),
        "{empty}"
    );

    render(&d.join("a.npy"), &["--cache", c]);
    render(
        &d.join("b.npy"),
        &["--cache", c, "--kernel", "es6", "--precision", "f64"],
    );
    let files = entries(&cache);
    assert_eq!(files.len(), 2);
    // Not the cache's: never listed. Unusable: listed with why.
    std::fs::write(cache.join("notes.txt"), b"mine").unwrap();
    let junk = cache.join(format!("{}.fvrspec", "ab".repeat(16)));
    std::fs::write(&junk, b"junk").unwrap();
    let total = total_bytes(&files) + 4;

    let list = cache_ok(&["list", "--cache", c], &[]);
    println!("{list}");
    let lines: Vec<&str> = list.lines().collect();
    assert_eq!(lines[0], format!("spectral cache {c}"));
    assert!(
        lines[1].starts_with("entry")
            && lines[1].contains("size")
            && lines[1].contains("last used")
            && lines[1].ends_with("what"),
        "{list}"
    );
    assert_eq!(lines.len(), 2 + 3 + 1, "{list}");
    for f in &files {
        let stem = &f.file_stem().unwrap().to_str().unwrap()[..12];
        let row = lines
            .iter()
            .find(|l| l.starts_with(stem))
            .unwrap_or_else(|| panic!("{stem}: {list}"));
        assert!(row.contains(&human(std::fs::metadata(f).unwrap().len())), "{row}");
        assert!(row.contains("just now"), "{row}");
        assert!(
            row.contains("hemispherical") && row.contains("2 terms of 40x36x32"),
            "{row}"
        );
    }
    assert!(
        lines.iter().any(|l| l.contains("es6 sigma") && l.contains("f64")),
        "{list}"
    );
    assert!(
        lines.iter().any(|l| l.contains("es4 sigma") && l.contains("f32")),
        "{list}"
    );
    let bad = lines
        .iter()
        .find(|l| l.starts_with("abababababab"))
        .expect("the unusable entry is listed");
    assert!(bad.contains("unusable") && bad.contains("bad magic"), "{bad}");
    assert!(!list.contains("notes.txt"));
    assert_eq!(
        *lines.last().unwrap(),
        format!("3 entries, {} in all; {bound}", human(total))
    );
    // Another bound, exceeded.
    let small = cache_ok(&["list", "--cache", c, "--cache-size", "1K"], &[]);
    assert!(
        small.contains("bound 1.0 KiB") && small.contains("the next store removes the least recently used"),
        "{small}"
    );
}

#[test]
fn cache_clear_removes_every_entry_and_says_what() {
    let d = dir("clear");
    let cache = d.join("spectra");
    let c = cache.to_str().unwrap();
    render(&d.join("a.npy"), &["--cache", c]);
    render(&d.join("b.npy"), &["--cache", c, "--kernel", "es6"]);
    let files = entries(&cache);
    assert_eq!(files.len(), 2);
    let freed = total_bytes(&files);
    std::fs::write(cache.join("notes.txt"), b"mine").unwrap();

    let out = cache_ok(&["clear", "--cache", c], &[]);
    println!("{out}");
    assert_eq!(out.trim_end(), format!("removed 2 entries ({}) from {c}", human(freed)));
    assert_eq!(
        entries(&cache),
        vec![cache.join("notes.txt")],
        "only the cache's files go"
    );
    assert!(cache_ok(&["list", "--cache", c], &[]).contains("no entries"));
    let again = cache_ok(&["clear", "--cache", c], &[]);
    assert!(again.contains("no entries to remove"), "{again}");
    // The cache fills again.
    let (stdout, _) = render(&d.join("c.npy"), &["--cache", c]);
    assert!(stdout.contains("spectrum written to"), "{stdout}");
    // A directory that does not exist is already clear.
    let none = cache_ok(&["clear", "--cache", d.join("none").to_str().unwrap()], &[]);
    assert!(none.contains("no entries to remove"), "{none}");
    assert!(!d.join("none").exists());
}

/// `fvr cache path` names the directory `fvr render` uses, however it is
/// named: `--cache`, `$FVR_CACHE_DIR`, the user's cache directory; and says
/// when `$FVR_NO_CACHE` turns it off.
#[test]
fn cache_path_is_the_directory_render_uses() {
    let d = dir("path");
    let flag = d.join("flag");
    let env = d.join("env");
    let home = d.join("home");
    let path =
        |args: &[&str], envs: &[(&str, &Path)]| cache_ok(&[&["path"], args].concat(), envs).trim_end().to_string();

    // --cache: over $FVR_CACHE_DIR and $FVR_NO_CACHE.
    let f = flag.to_str().unwrap();
    assert_eq!(path(&["--cache", f], &[("FVR_CACHE_DIR", &env)]), f);
    assert_eq!(path(&["--cache", f], &[("FVR_NO_CACHE", Path::new("1"))]), f);
    // $FVR_CACHE_DIR, and a render without --cache writes there.
    assert_eq!(path(&[], &[("FVR_CACHE_DIR", &env)]), env.to_str().unwrap());
    let o = common::command()
        .env_remove("FVR_NO_CACHE")
        .env("FVR_CACHE_DIR", &env)
        .args([
            "render",
            "--phantom",
            "spheres",
            "--phantom-size",
            "16",
            "--size",
            "16",
            "--backend",
            "cpu",
        ])
        .arg("--out")
        .arg(d.join("env.npy"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(entries(&env).len(), 1, "render wrote where `fvr cache path` says");
    // The user's cache directory (on Linux, $XDG_CACHE_HOME/fvr).
    #[cfg(target_os = "linux")]
    assert_eq!(
        path(&[], &[("XDG_CACHE_HOME", &home), ("HOME", &home)]),
        home.join("fvr").to_str().unwrap()
    );
    #[cfg(not(target_os = "linux"))]
    let _ = home;
    // $FVR_NO_CACHE: no directory; an error, naming the variable.
    for v in ["1", "yes"] {
        let o = cache_cmd(&["path"], &[("FVR_NO_CACHE", Path::new(v)), ("FVR_CACHE_DIR", &env)]);
        assert!(!o.status.success());
        assert!(text(&o.stdout).is_empty());
        let err = text(&o.stderr);
        assert!(
            err.contains("off") && err.contains("FVR_NO_CACHE") && err.contains("--cache DIR"),
            "{err}"
        );
        // list and clear say so, and touch nothing.
        let list = cache_ok(&["list"], &[("FVR_NO_CACHE", Path::new(v)), ("FVR_CACHE_DIR", &env)]);
        assert!(list.contains("off") && list.contains("nothing to list"), "{list}");
        let clear = cache_ok(&["clear"], &[("FVR_NO_CACHE", Path::new(v)), ("FVR_CACHE_DIR", &env)]);
        assert!(clear.contains("nothing to clear"), "{clear}");
        assert_eq!(entries(&env).len(), 1);
    }
    // FVR_NO_CACHE=0 or empty leaves it on.
    assert_eq!(
        path(&[], &[("FVR_NO_CACHE", Path::new("0")), ("FVR_CACHE_DIR", &env)]),
        env.to_str().unwrap()
    );
}

#[test]
fn cache_commands_refuse_a_cache_that_is_not_a_directory() {
    let d = dir("cmd-not-a-dir");
    let file = d.join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let f = file.to_str().unwrap();
    for cmd in ["list", "clear", "path"] {
        let o = cache_cmd(&[cmd, "--cache", f], &[]);
        assert!(!o.status.success(), "{cmd}");
        let err = text(&o.stderr);
        assert!(
            err.contains("--cache") && err.contains("plain-file") && err.contains("not a directory"),
            "{cmd}: {err}"
        );
        assert!(text(&o.stdout).is_empty(), "{cmd}");
        let o = cache_cmd(&[cmd], &[("FVR_CACHE_DIR", &file)]);
        assert!(!o.status.success(), "{cmd}");
        let err = text(&o.stderr);
        assert!(
            err.contains("FVR_CACHE_DIR") && err.contains("not a directory"),
            "{cmd}: {err}"
        );
    }
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}
