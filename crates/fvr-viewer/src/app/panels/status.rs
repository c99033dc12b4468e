//! The status bar: the frame rate, the drag preview, per-pass times, the
//! backend and adapter, the term set, kernel, spectral memory and
//! predicted error; and the frame statistics it is made of.
//!
//! The status bar only reads: it has no commands.

use std::sync::Arc;
use std::time::{Duration, Instant};

use fvr_core::ImageGeometry;
use fvr_gpu::GpuContext;

use crate::app::jobs::{gpu_choice, Built};
use crate::frames::{Frames, PassTimes};
use crate::Backend;

/// Frame rate over the last second, without allocating: a ring of the
/// last render instants.
pub(crate) struct FrameClock {
    stamps: [Option<Instant>; 64],
    next: usize,
}

impl FrameClock {
    fn new() -> Self {
        Self {
            stamps: [None; 64],
            next: 0,
        }
    }

    pub fn tick(&mut self, now: Instant) {
        self.stamps[self.next] = Some(now);
        self.next = (self.next + 1) % self.stamps.len();
    }

    /// Renders per second over the stamps of the last second (0 with fewer than two).
    fn fps(&self, now: Instant) -> f64 {
        let recent = || {
            self.stamps
                .iter()
                .flatten()
                .filter(|t| now.duration_since(**t) < Duration::from_secs(1))
        };
        let n = recent().count();
        let (Some(first), Some(last)) = (recent().min(), recent().max()) else {
            return 0.0;
        };
        let span = last.duration_since(*first).as_secs_f64();
        if n < 2 || span <= 0.0 {
            0.0
        } else {
            (n - 1) as f64 / span
        }
    }
}

/// What the status bar shows about frames.
pub(crate) struct Stats {
    pub clock: FrameClock,
    pub passes: PassTimes,
    /// The viewer's own part of the last rendering `ui` call (UI, tone map
    /// and upload of the CPU path), without the renderer's.
    pub overhead: Duration,
    /// eframe's CPU time of the previous frame (UI, tessellation, painting).
    pub frame_cpu: Option<f32>,
    pub rendered: u64,
    /// The last frame was a drag preview at this fraction of the render scale.
    pub preview: Option<f32>,
    /// The last frame's geometry.
    pub shown: ImageGeometry,
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            clock: FrameClock::new(),
            passes: PassTimes::None,
            overhead: Duration::ZERO,
            frame_cpu: None,
            rendered: 0,
            preview: None,
            shown: ImageGeometry {
                width: 1,
                height: 1,
                pixel_size: 1.0,
            },
        }
    }
}

/// What the status bar reads.
pub(crate) struct Status<'a> {
    pub stats: &'a Stats,
    pub frames: Option<&'a Frames>,
    /// eframe's device, if it has one.
    pub gpu: Option<&'a Arc<GpuContext>>,
    /// Why the GPU refused the spectrum on screen.
    pub gpu_refused: Option<&'a str>,
    /// The backend setting.
    pub backend: Backend,
    /// The spectrum on screen.
    pub built: Option<&'a Built>,
}

/// The status bar.
pub(crate) fn ui(ui: &mut egui::Ui, status: &Status<'_>) {
    let line = text(status);
    // One line, cut at the window's edge: a status bar whose height
    // changed with its text would resize the image (new passes).
    ui.add(egui::Label::new(egui::RichText::new(line).small()).truncate());
}

/// The status bar's text: frame rate, drag preview, per-pass times,
/// backend and adapter, term set, kernel, spectral memory, predicted error.
pub(crate) fn text(status: &Status<'_>) -> String {
    let stats = status.stats;
    let now = Instant::now();
    let mut line = format!("{:.0} fps", stats.clock.fps(now));
    if let Some(f) = stats.preview {
        line.push_str(&format!(
            " | dragging: {:.0}% resolution preview, refines when the mouse stops",
            100.0 * f
        ));
    }
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    match stats.passes {
        PassTimes::None => {}
        PassTimes::Cpu(t) => line.push_str(&format!(
            " | CPU frame {:.2} ms (slice {:.2}, inverse FFT {:.2}, finish {:.2})",
            ms(t.total()),
            ms(t.slice),
            ms(t.inverse_fft),
            ms(t.finish)
        )),
        PassTimes::Gpu(t) => line.push_str(&format!(
            " | GPU {:.2} ms (slice {:.2}, inverse FFT {:.2}, finish {:.2}, tone map {:.2})",
            ms(t.total()),
            ms(t.slice),
            ms(t.inverse_fft),
            ms(t.finish),
            ms(t.tone_map)
        )),
    }
    line.push_str(&format!(" | viewer {:.2} ms", ms(stats.overhead)));
    if let Some(c) = stats.frame_cpu {
        line.push_str(&format!(" (egui frame {:.2} ms)", c * 1e3));
    }
    let backend = match (status.frames, status.gpu) {
        (Some(Frames::Gpu(_)), Some(g)) => format!("GPU: {}", g.adapter_info().name),
        (Some(Frames::Cpu(_)), _) => {
            let why = match (status.gpu_refused, gpu_choice(status.gpu, status.backend)) {
                (Some(e), _) => format!(" (GPU refused: {e})"),
                (None, Err(e)) if status.backend == Backend::Auto => format!(" (auto: {e})"),
                (None, Err(e)) => format!(" ({e})"),
                _ => String::new(),
            };
            format!("CPU, {} threads{why}", cpu_threads())
        }
        _ => "no frames yet".into(),
    };
    line.push_str(" | ");
    line.push_str(&backend);
    if let Some(b) = status.built {
        let gpu_bytes = match status.frames {
            Some(Frames::Gpu(f)) => format!(", {:.1} MiB on the GPU", f.bytes() as f64 / (1 << 20) as f64),
            _ => String::new(),
        };
        line.push_str(&format!(
            " | {} | {}, sigma {}, spectrum {:.1} MiB{gpu_bytes}, predicted error {:.1e} | built in {:.1} s",
            b.terms.describe(),
            b.plan.kernel.describe(),
            b.plan.sigma,
            b.spectrum.bytes() as f64 / (1 << 20) as f64,
            b.plan.predicted_error,
            b.elapsed.as_secs_f64(),
        ));
    }
    if status.frames.is_some_and(Frames::building) {
        line.push_str(" | building the frame passes for the new image size");
    }
    line
}

fn cpu_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
