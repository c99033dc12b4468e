//! The NIfTI-1 reader on arbitrary bytes, plain and gzip-named (the reader
//! sniffs the gzip magic itself).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let dir = common::scratch("nifti");
    for name in ["input.nii", "input.nii.gz"] {
        let path = dir.join(name);
        std::fs::write(&path, data).expect("write the input");
        let _ = fvr_core::io::load_volume(&path, &common::options());
        let _ = fvr_core::io::probe(&path, &common::options());
    }
});
