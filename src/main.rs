//! `fvr`: Fourier volume rendering from the command line.
//!
//! * `fvr render` renders a projection of a volume (the bundled Colin27 head
//!   by default, a file, or an analytic phantom) with Fourier volume
//!   rendering or the reference ray caster, and reports the plan and the
//!   time of every stage.
//! * `fvr plan` prints what `render` would build and compute (term volumes,
//!   kernel, memory, per-frame work) without loading the volume.
//! * `fvr info FILE` describes a volume file and what rendering it costs.
//! * `fvr paper --out DIR` reproduces the paper's figures 3 to 7 and frame-rate table.
//! * `fvr view [PATH]` opens the interactive viewer (`fvr_viewer`).
//! * `fvr bench` measures speed against error on this machine.
//! * `fvr cache list|clear|path` shows, empties or locates the spectral cache.
//!
//! `fvr paper` and `fvr bench` are the `fvr` library's ([`fvr::paper`],
//! [`fvr::bench`]); their modules here map the flags to its configuration.

use std::io::Write as _;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod args;
mod bench_cmd;
mod cache;
mod cache_cmd;
mod console;
mod info;
mod paper_cmd;
mod parse;
mod plan;
mod render;
mod setup;
mod view;
mod views;

/// Fourier volume rendering: X-ray-like projections of volumes, computed by
/// slicing their 3D spectrum (the Fourier projection-slice theorem).
#[derive(Debug, Parser)]
#[command(name = "fvr", version, arg_required_else_help = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a projection (by default of the bundled Colin27 head, SH-shaded, to fvr.png).
    Render(Box<args::RenderArgs>),
    /// Print the plan of a render (term volumes, kernel, memory, per-frame
    /// work) without preprocessing or rendering.
    Plan(Box<args::PlanCmdArgs>),
    /// Describe a volume file: format, dimensions, spacing, values, memory needed.
    Info(args::InfoArgs),
    /// Reproduce the paper's figures 3 to 7 (spheres and brain, each shading
    /// model without and with depth cue) and its frame-rate table into DIR.
    Paper(Box<paper_cmd::PaperArgs>),
    /// Open the interactive viewer on a volume (the bundled head by default):
    /// drag to rotate, right-drag to move the light, scroll to zoom.
    View(Box<view::ViewCmdArgs>),
    /// Measure speed against error on this machine: the paper's frame-rate
    /// table, every kernel and oversampling against exact references, the
    /// scaling with N against the ray caster, and memory.
    Bench(Box<bench_cmd::BenchArgs>),
    /// List, clear or locate the spectral cache (`list`, `clear`, `path`):
    /// the spectra `render` and `view` keep so a volume is preprocessed once.
    Cache(cache_cmd::CacheArgs),
}

fn main() -> ExitCode {
    quiet_vulkan_device_select();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => render::run(&args),
        Command::Plan(args) => plan::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Paper(args) => paper_cmd::run(&args),
        Command::View(args) => view::run(&args),
        Command::Bench(args) => bench_cmd::run(&args),
        Command::Cache(args) => cache_cmd::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr().lock(), "fvr: error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// Without a Wayland session (neither `XDG_RUNTIME_DIR` nor
/// `WAYLAND_DISPLAY` set), turns off Mesa's implicit Vulkan layer
/// `VK_LAYER_MESA_device_select` through its `NODEVICE_SELECT=1` switch,
/// unless the user set that variable. The layer asks the display server
/// which GPU drives the screen so it can list that one first; without a
/// session its Wayland connection prints `error: XDG_RUNTIME_DIR is invalid
/// or not set in the environment.` on every adapter probe, on renders that
/// then run on the CPU. Nothing is lost: there is no display to order the
/// devices for, and wgpu ranks the adapters itself.
fn quiet_vulkan_device_select() {
    let unset = |name: &str| std::env::var_os(name).is_none_or(|v| v.is_empty());
    if unset("XDG_RUNTIME_DIR") && unset("WAYLAND_DISPLAY") && std::env::var_os("NODEVICE_SELECT").is_none() {
        // Sound: this runs first in `main`, before any thread is started
        // (none of ours, and no library's), so nothing reads or writes the
        // environment concurrently, in Rust or in C.
        std::env::set_var("NODEVICE_SELECT", "1");
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text
/// the message already holds (the core's errors print their source inline).
fn error_chain(e: &anyhow::Error) -> String {
    let mut msg = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if msg.contains(&text) {
            continue;
        }
        if !msg.is_empty() {
            msg.push_str(": ");
        }
        msg.push_str(&text);
    }
    msg
}
