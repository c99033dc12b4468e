//! `fvr bench`: the flags of [`fvr::bench`], which measures speed against
//! error on this machine.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use fvr::bench::{BenchConfig, Section};

use crate::console::Console;
use crate::setup::flag_error;

/// Options of `fvr bench`.
#[derive(Debug, Clone, Args)]
pub(crate) struct BenchArgs {
    /// Smaller sizes and fewer frames: under a minute on 2 cores (the
    /// brain stand-in at 128^3, scaling up to 256^3, 3 timed frames).
    #[arg(long)]
    pub(crate) quick: bool,
    /// Write every figure, with units and the machine, to this JSON file.
    #[arg(long, value_name = "FILE")]
    pub(crate) json: Option<PathBuf>,
    /// Draw frame time against error (log-log, the Pareto front marked) to this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub(crate) plot: Option<PathBuf>,
    /// The brain of the paper's table [default: the bundled
    /// assets/colin27_t1.nii.gz, resampled to 256^3 (128^3 with --quick)].
    #[arg(long, short, value_name = "PATH")]
    pub(crate) input: Option<PathBuf>,
    /// Also write the peer-comparison cases (blobs and Shepp-Logan 256^3 ->
    /// 256^2, oblique view: volume, closed-form reference, fvr's figures)
    /// into DIR for `benches/peers/peers.py`.
    #[arg(long, value_name = "DIR")]
    pub(crate) peers_case: Option<PathBuf>,
    /// Measure only these sections (repeat the flag, or a comma list):
    /// paper (1 and 4), tradeoff (2), scaling (3), band (5), batch (6),
    /// gpu (7: the GPU frame against the CPU frame) [default: every one].
    #[arg(long = "section", value_name = "NAME", value_delimiter = ',', value_parser = crate::parse::bench_section())]
    pub(crate) sections: Vec<Section>,
}

pub(crate) fn run(args: &BenchArgs) -> Result<()> {
    if args.plot.is_some() && !args.sections.is_empty() && !args.sections.contains(&Section::Tradeoff) {
        bail!("--plot draws section 2, speed against error: it needs --section tradeoff");
    }
    let config = BenchConfig {
        quick: args.quick,
        sections: args.sections.clone(),
        json: args.json.clone(),
        plot: args.plot.clone(),
        brain: args.input.clone(),
        peers_case: args.peers_case.clone(),
    };
    fvr::bench::run(&config, &mut Console).map_err(|e| {
        flag_error(
            e,
            &[
                ("--input", args.input.as_deref()),
                ("--json", args.json.as_deref()),
                ("--plot", args.plot.as_deref()),
                ("--peers-case", args.peers_case.as_deref()),
            ],
        )
    })
}
