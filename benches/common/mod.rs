//! What every bench shares: the seeded volume, the view, the sizes.
#![allow(dead_code)] // each bench uses a part

use fvr_core::phantom::Phantom;
use fvr_core::{View, Volume};

/// A seeded blob phantom (12 Gaussian blobs, seed 2002) filling an n^3
/// unit-spacing grid.
pub fn volume(n: usize) -> Volume {
    let h = n as f64 / 2.0;
    Phantom::blobs([h, h, h], 12, 2002).sample([n, n, n], [1.0; 3], 1)
}

/// The oblique default view of `fvr render`.
pub fn view() -> View {
    fvr_core::defaults::view()
}

/// Volume sides: 64, 128, 256, and 512 with `FVR_BENCH_512=1` (4.3 GB of
/// spectrum per kernel at sigma 2).
pub fn sizes() -> Vec<usize> {
    let mut s = vec![64, 128, 256];
    if std::env::var_os("FVR_BENCH_512").is_some() {
        s.push(512);
    }
    s
}

/// Image sides.
pub const IMAGES: [usize; 2] = [256, 512];
