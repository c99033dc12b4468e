//! The `.npy` reader and the raw reader (a layout taken from the first
//! bytes) on arbitrary bytes.
#![no_main]

use fvr_core::io::{DType, Endian, LoadOptions, RawLayout};
use libfuzzer_sys::fuzz_target;

#[path = "common.rs"]
mod common;

const TYPES: [DType; 10] = DType::ALL;

fuzz_target!(|data: &[u8]| {
    let dir = common::scratch("npy_raw");
    let npy = dir.join("input.npy");
    std::fs::write(&npy, data).expect("write the input");
    let _ = fvr_core::io::load_volume(&npy, &common::options());
    if data.len() >= 4 {
        let layout = RawLayout {
            dims: [1 + data[0] as usize % 16, 1 + data[1] as usize % 16, 1 + data[2] as usize % 16],
            dtype: TYPES[data[3] as usize % TYPES.len()],
            endian: if data[3] & 0x80 != 0 { Endian::Big } else { Endian::Little },
        };
        let raw = dir.join("input.raw");
        std::fs::write(&raw, &data[4..]).expect("write the input");
        let opts = LoadOptions {
            raw: Some(layout),
            ..common::options()
        };
        let _ = fvr_core::io::load_volume(&raw, &opts);
    }
});
