//! What every target shares: a per-process scratch folder, and the readers'
//! contract that any input is an `Ok` or an `Err`, never a panic (the
//! fuzzer reports a panic or a sanitizer error as a crash).

use std::path::PathBuf;

use fvr_core::io::LoadOptions;

/// A scratch folder for this fuzzing process.
pub fn scratch(target: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fvr-fuzz-{target}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}

/// Loader options with a small voxel limit: a header may claim any size,
/// and the readers must refuse it before allocating, not run out of memory.
pub fn options() -> LoadOptions {
    LoadOptions {
        max_voxels: 1 << 20,
        ..LoadOptions::default()
    }
}
