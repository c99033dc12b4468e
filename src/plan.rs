//! `fvr plan`: what a render would build and compute, without loading the
//! volume (only its header), preprocessing or rendering.

use anyhow::Result;

use fvr::common::mib;
use fvr::source::fmt_spacing;

use crate::args::PlanCmdArgs;
use crate::console::say;
use crate::setup::Setup;
use fvr::report::{FrameWork, PlanFacts};

pub fn run(args: &PlanCmdArgs) -> Result<()> {
    let setup = Setup::resolve(&args.setup)?;
    let plan = setup.plan(&args.setup.plan)?;
    let terms = setup.terms.terms();
    let n = terms.len();
    let dims = setup.source.dims();
    let spacing = setup.source.spacing();
    let per_term = plan.spectrum_bytes() / n as u64;
    let work = FrameWork::predict(&setup.view, setup.geom, dims, spacing, &plan, n, setup.scene.depth_cue);
    let limit = args
        .setup
        .plan
        .memory
        .unwrap_or(args.setup.plan.memory_limit.saturating_mul(1 << 20));
    let (mu, mv) = (work.grid.mu, work.grid.mv);
    let g = plan.shape.grid;
    let scene = &setup.scene;
    let d = setup.view.direction();

    if args.json {
        let environment = setup.env_map.as_ref().map(|p| p.display().to_string());
        let input = setup.source.describe();
        let out = fvr::report::plan_json(&PlanFacts {
            input: &input,
            dims,
            spacing,
            view: &setup.view,
            geom: setup.geom,
            scene,
            terms: &setup.terms,
            auto_diffuse: setup.auto_diffuse,
            auto_noise_floor: setup.auto_noise_floor,
            environment: environment.as_deref(),
            plan: &plan,
            memory_limit: limit,
        });
        say!("{out}");
        return Ok(());
    }

    let [nx, ny, nz] = dims;
    say!("input        {}", setup.source.describe());
    say!(
        "volume       {nx}x{ny}x{nz}, spacing {}, bounding radius {:.4} (not loaded)",
        fmt_spacing(spacing),
        setup.source.bounding_radius()
    );
    say!(
        "view         rays along ({:.4}, {:.4}, {:.4}); image {}x{} pixels of {:.6} world units",
        d.x,
        d.y,
        d.z,
        setup.geom.width,
        setup.geom.height,
        setup.geom.pixel_size
    );
    say!("shading      {}", setup.describe_scene(None));
    if let Some(floor) = setup.describe_noise_floor(None) {
        say!("noise floor  {floor}");
    }
    for l in setup.describe_lights() {
        say!("light        {l}");
    }
    say!("term set     {}", setup.terms.describe());
    if setup.auto_noise_floor
        && setup
            .terms
            .terms()
            .contains(&fvr_core::shading::Term::GradientMagnitude)
    {
        say!("             (a noise floor measured above 0 adds the floored gradient's 3 components)");
    }
    let width = terms.iter().map(|t| t.to_string().len()).max().unwrap_or(0);
    for (i, t) in terms.iter().enumerate() {
        say!(
            "  {:>2}  {:<width$}  {}  {} ({per_term} bytes)",
            i + 1,
            t.to_string(),
            plan.precision,
            mib(per_term)
        );
    }
    say!(
        "kernel       {}, oversampling {}, {}, predicted error {:.2e}",
        plan.kernel.describe(),
        plan.sigma,
        plan.precision,
        plan.predicted_error
    );
    let e = plan.errors;
    say!(
        "error terms  kernel aliasing {:.2e}, band edge {:.2e} (the frame margin's share), rounding {:.2e}, table fit {:.2e}",
        e.kernel,
        e.band,
        e.float,
        e.table
    );
    say!(
        "spectrum     padded grid {}x{}x{}, {n} term{} interleaved: {} ({} bytes; limit {})",
        g[0],
        g[1],
        g[2],
        if n == 1 { "" } else { "s" },
        mib(plan.spectrum_bytes()),
        plan.spectrum_bytes(),
        mib(limit)
    );
    say!("band         {}", crate::setup::band_text(&plan, setup.source.dims()));
    say!("frame grid   {mu}x{mv} inverse FFT (complex along v, complex-to-real along u)");
    say!(
        "per frame    {} slice samples x {} taps (W^3) x {n} term{} = {} complex multiply-adds{}; inverse FFT {mu}x{mv}",
        work.samples,
        work.taps,
        if n == 1 { "" } else { "s" },
        work.samples * work.taps * work.terms,
        if work.derivative {
            format!(
                " (x2 with the depth cue's kernel derivative: {})",
                work.multiply_adds()
            )
        } else {
            String::new()
        }
    );
    Ok(())
}
