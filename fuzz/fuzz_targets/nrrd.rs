//! The NRRD reader on arbitrary bytes (attached data, and a detached header
//! whose data file is the same bytes).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let dir = common::scratch("nrrd");
    let attached = dir.join("input.nrrd");
    std::fs::write(&attached, data).expect("write the input");
    let _ = fvr_core::io::load_volume(&attached, &common::options());
    // A detached header pointing at a data file holding the input.
    std::fs::write(dir.join("input.raw"), data).expect("write the data file");
    let mut header = data.to_vec();
    header.extend_from_slice(b"\ndata file: input.raw\n");
    let detached = dir.join("input.nhdr");
    std::fs::write(&detached, header).expect("write the header");
    let _ = fvr_core::io::load_volume(&detached, &common::options());
});
