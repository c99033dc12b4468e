//! `fvr info`: what a volume file holds and what rendering it costs.

use anyhow::Result;
use fvr_core::io::{self, VolumeFormat};
use fvr_core::kernel::KernelChoice;
use fvr_core::plan::{PlanRequest, RenderPlan};
use fvr_core::shading::{Scene, ShadingModel, TermSet};

use fvr::common::mib;
use fvr::source::{display_path, fmt_spacing};

use crate::args::InfoArgs;
use crate::console::say;
use crate::setup::load_options;

/// `3.5 MB (3510351 bytes)`.
fn human_bytes(n: u64) -> String {
    if n < 1000 {
        return format!("{n} bytes");
    }
    let units = ["kB", "MB", "GB", "TB", "PB"];
    let mut v = n as f64 / 1000.0;
    let mut u = 0;
    while v >= 1000.0 && u + 1 < units.len() {
        v /= 1000.0;
        u += 1;
    }
    format!("{v:.1} {} ({n} bytes)", units[u])
}

pub fn run(args: &InfoArgs) -> Result<()> {
    let opts = load_options(&args.raw);
    let name = display_path(&args.path);
    // The loader's errors start with the path.
    let (volume, info) = io::load_volume_with_info(&args.path, &opts)?;
    let [nx, ny, nz] = info.dims;
    say!("file             {name}");
    say!("format           {}", info.format);
    say!("dimensions       {nx}x{ny}x{nz} ({} voxels)", info.voxels());
    say!(
        "spacing          {}{}",
        fmt_spacing(info.spacing),
        if args.raw.spacing.is_some() { " (--spacing)" } else { "" }
    );
    let endian = if info.dtype.size() > 1 {
        format!(", {}", info.endian)
    } else {
        String::new()
    };
    say!("data type        {}{endian}", info.dtype);
    say!("file size        {}", human_bytes(info.file_size));
    if info.format == VolumeFormat::Raw || info.data_offset > 0 {
        say!("data offset      {} bytes", info.data_offset);
    }
    if let Some((slope, inter)) = info.scaling {
        say!("scaling          value * {slope} + {inter}");
    }
    if info.volumes > 1 {
        say!("volumes          {} (the first is loaded)", info.volumes);
    }
    let (lo, hi) = volume.value_range();
    say!("value range      {lo} .. {hi}");
    say!(
        "background       {:.6} (median of the border voxels)",
        volume.background()
    );
    say!("bounding radius  {:.4}", volume.bounding_radius());
    // The default render: SH order 2 shading, one spectrum per term volume.
    let scene = Scene {
        model: ShadingModel::Sh { order: 2 },
        ..Scene::unshaded(info.spacing.iter().copied().fold(f64::INFINITY, f64::min))
    };
    let terms = TermSet::plan(&scene, false).map_or(1, |t| t.terms().len());
    match RenderPlan::choose(info.dims, terms, &PlanRequest::default()) {
        Ok(p) => say!(
            "spectral memory  {} for the default render ({} term volumes of sh order 2 shading at {} each; \
             {}, oversampling {}, {}, predicted error {:.1e}, grid {}x{}x{})",
            mib(p.spectrum_bytes()),
            terms,
            mib(p.spectrum_bytes() / terms as u64),
            p.kernel.describe(),
            p.sigma,
            p.precision,
            p.predicted_error,
            p.shape.grid[0],
            p.shape.grid[1],
            p.shape.grid[2]
        ),
        Err(e) => say!("spectral memory  default render not possible: {e}"),
    }
    let req = PlanRequest {
        kernel: Some(KernelChoice::Trilinear),
        oversampling: Some(2.0),
        ..PlanRequest::default()
    };
    match RenderPlan::choose(info.dims, 1, &req) {
        Ok(p) => say!(
            "                 {} unshaded (--shading none) with trilinear at oversampling 2 (predicted error {:.1e})",
            mib(p.spectrum_bytes()),
            p.predicted_error
        ),
        Err(e) => say!("                 trilinear at oversampling 2 not possible: {e}"),
    }
    for w in &info.warnings {
        say!("warning          {w}");
    }
    Ok(())
}
