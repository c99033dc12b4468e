//! The DICOM series reader on a folder holding the input as one file, and
//! as two files (the input split in two: two slices).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

fuzz_target!(|data: &[u8]| {
    let dir = common::scratch("dicom");
    let one = dir.join("one");
    let two = dir.join("two");
    for d in [&one, &two] {
        std::fs::create_dir_all(d).expect("a series folder");
    }
    std::fs::write(one.join("slice.dcm"), data).expect("write the input");
    let _ = fvr_core::io::load_volume(&one, &common::options());
    let (a, b) = data.split_at(data.len() / 2);
    std::fs::write(two.join("a.dcm"), a).expect("write the input");
    std::fs::write(two.join("b.dcm"), b).expect("write the input");
    let _ = fvr_core::io::load_volume(&two, &common::options());
});
