//! The side panel: the volume, the shading model and its weights, the
//! lights ([`super::lights`]), the kernel, the tone map, the backend and
//! resolution, the export ([`super::export`]) and the notes of the
//! spectrum on screen.

use std::path::PathBuf;

use egui::Color32;
use fvr_core::kernel::KernelChoice;
use fvr_core::shading::ShadingModel;
use fvr_core::tonemap::Colormap;

use super::{export, lights, Command};
use crate::app::{DragPreview, Settings};
use crate::worker::{Progress, VolumeSource};
use crate::Backend;

/// Tolerances offered when the kernel is chosen by tolerance (all above
/// the f32 floor, so every plan is f32 and can run on the GPU).
const TOLERANCES: [f64; 6] = [1e-1, 1e-2, 2e-3, 1e-4, 1e-5, 1e-6];

/// Kernels offered besides "by tolerance".
const KERNELS: [KernelChoice; 5] = [
    KernelChoice::Trilinear,
    KernelChoice::KeysCubic,
    KernelChoice::ExpSemicircle(4),
    KernelChoice::ExpSemicircle(6),
    KernelChoice::ExpSemicircle(8),
];

/// Shading models, as the side panel lists them.
const MODELS: [(ShadingModel, &str); 6] = [
    (ShadingModel::None, "none (plain FVR)"),
    (ShadingModel::Hemispherical, "hemispherical"),
    (ShadingModel::Gchs, "GCHS"),
    (ShadingModel::Sh { order: 2 }, "SH order 2"),
    (ShadingModel::Sh { order: 4 }, "SH order 4"),
    (ShadingModel::Diffuse, "diffuse (exact)"),
];

/// The side panel's own state: its text fields and the export's outcome.
#[derive(Default)]
pub(crate) struct State {
    /// The volume file to open.
    pub file_field: String,
    pub lights: lights::State,
    pub export: export::State,
}

/// What the side panel shows besides the settings it edits.
pub(crate) struct Shown<'a> {
    /// The last error (a file that cannot be read, a failed rebuild).
    pub error: Option<&'a str>,
    /// The running preprocessing job's progress, if one runs.
    pub progress: Option<Progress>,
    /// The smoothing the spectrum on screen was built with (shown while
    /// the setting is automatic).
    pub built_smoothing: Option<f64>,
    /// The gradient noise floor the spectrum on screen was built with.
    pub built_noise_floor: Option<f64>,
    pub environment: lights::EnvStatus,
    /// The loader's warnings and the plan's notes.
    pub notes: &'a [String],
}

/// The side panel.
pub(crate) fn ui(ui: &mut egui::Ui, s: &mut Settings, state: &mut State, shown: &Shown<'_>) -> Vec<Command> {
    let mut commands = Vec::new();
    ui.heading("fvr");
    ui.horizontal(|ui| {
        ui.add(
            egui::TextEdit::singleline(&mut state.file_field)
                .hint_text("volume file (or drop one)")
                .desired_width(150.0),
        );
        if ui.button("Open").clicked() && !state.file_field.trim().is_empty() {
            let path = PathBuf::from(state.file_field.trim());
            commands.push(Command::Open(VolumeSource::File(path)));
        }
    });
    if ui.button("Bundled head").clicked() {
        commands.push(Command::Open(VolumeSource::Bundled));
    }
    if let Some(e) = shown.error {
        ui.colored_label(Color32::from_rgb(255, 110, 100), e);
        if ui.small_button("dismiss").clicked() {
            commands.push(Command::DismissError);
        }
    }
    if let Some(p) = &shown.progress {
        ui.add(egui::ProgressBar::new(p.fraction).text(format!(
            "preprocessing: {} {:.0}%",
            p.stage,
            100.0 * p.fraction
        )));
    }
    ui.separator();

    let model_name = MODELS.iter().find(|(m, _)| *m == s.model).map_or("?", |(_, n)| n);
    egui::ComboBox::from_label("shading")
        .selected_text(model_name)
        .show_ui(ui, |ui| {
            for (m, n) in MODELS {
                ui.selectable_value(&mut s.model, m, n);
            }
        });
    if s.model == ShadingModel::Gchs {
        ui.checkbox(&mut s.relightable, "relightable (14 term volumes)");
    }
    if s.baked() {
        ui.small("baked for the light: moving it rebuilds the term volumes");
    }
    let shaded = s.model.is_shaded();
    ui.add_enabled(shaded, egui::Slider::new(&mut s.ambient, 0.0..=2.0).text("ambient ka"));
    let kd = ui.add_enabled(
        shaded,
        egui::Slider::new(&mut s.diffuse, 0.0..=100.0)
            .logarithmic(true)
            .text(if s.diffuse_auto {
                "diffuse kd (auto)"
            } else {
                "diffuse kd"
            }),
    );
    if kd.changed() {
        s.diffuse_auto = false;
    }
    ui.add(egui::Slider::new(&mut s.depth_cue, 0.0..=1.0).text("depth cue"));
    let mut smoothing = s.smoothing.or(shown.built_smoothing).unwrap_or(1.0);
    ui.horizontal(|ui| {
        let label = ui.label("gradient smoothing");
        let r = ui
            .add_enabled(
                shaded,
                egui::DragValue::new(&mut smoothing).speed(0.02).range(0.0..=20.0),
            )
            .labelled_by(label.id);
        // Only on release: every value would be a rebuild.
        if (r.changed() && !r.dragged()) || r.drag_stopped() {
            s.smoothing = Some(smoothing);
        }
    });
    let floor = match shown.built_noise_floor {
        Some(t) if s.noise_floor && t > 0.0 => format!("gradient noise floor (auto: {t:.4})"),
        Some(_) if s.noise_floor => "gradient noise floor (auto: none, no noise)".to_string(),
        _ => "gradient noise floor (auto)".to_string(),
    };
    ui.add_enabled(shaded, egui::Checkbox::new(&mut s.noise_floor, floor))
        .on_hover_text("Soft-threshold |grad f| at the noise measured on the background, so it does not light the air");
    ui.separator();
    commands.extend(lights::ui(ui, s, &mut state.lights, shown.environment, shaded));
    ui.separator();

    let kernel_name = s.kernel.map_or("by tolerance".to_string(), |k| k.to_string());
    egui::ComboBox::from_label("kernel")
        .selected_text(kernel_name)
        .show_ui(ui, |ui| {
            ui.selectable_value(&mut s.kernel, None, "by tolerance");
            for k in KERNELS {
                ui.selectable_value(&mut s.kernel, Some(k), k.to_string());
            }
        });
    if s.kernel.is_none() {
        egui::ComboBox::from_label("tolerance")
            .selected_text(format!("{:e}", s.tolerance))
            .show_ui(ui, |ui| {
                for t in TOLERANCES {
                    ui.selectable_value(&mut s.tolerance, t, format!("{t:e}"));
                }
            });
    }
    ui.separator();

    let (mut lo, mut hi) = s.window.unwrap_or((0.0, 1.0));
    let (mut level, mut width) = (0.5 * (lo + hi), hi - lo);
    let speed = f64::from(width.abs().max(1e-6)) * 0.005;
    let mut changed = false;
    ui.horizontal(|ui| {
        changed |= ui
            .add(egui::DragValue::new(&mut level).speed(speed).prefix("level "))
            .changed();
        changed |= ui
            .add(egui::DragValue::new(&mut width).speed(speed).prefix("width "))
            .changed();
    });
    if changed && width > 0.0 {
        lo = level - 0.5 * width;
        hi = level + 0.5 * width;
        if hi > lo {
            s.window = Some((lo, hi));
        }
    }
    let auto = ui
        .button("Auto window")
        .on_hover_text("the 0.5 and 99.5 percentiles of the frame");
    ui.add(
        egui::Slider::new(&mut s.gamma, 0.2..=5.0)
            .logarithmic(true)
            .text("gamma"),
    );
    egui::ComboBox::from_label("colormap")
        .selected_text(s.colormap.name())
        .show_ui(ui, |ui| {
            for c in Colormap::ALL {
                ui.selectable_value(&mut s.colormap, c, c.name());
            }
        });
    ui.separator();

    ui.horizontal(|ui| {
        ui.label("backend");
        ui.radio_value(&mut s.backend, Backend::Auto, "auto");
        ui.radio_value(&mut s.backend, Backend::Cpu, "CPU");
        ui.radio_value(&mut s.backend, Backend::Gpu, "GPU");
    });
    egui::ComboBox::from_label("render scale")
        .selected_text(format!("{:.0}%", 100.0 * s.render_scale))
        .show_ui(ui, |ui| {
            for r in [1.0, 0.75, 0.5, 0.25] {
                ui.selectable_value(&mut s.render_scale, r, format!("{:.0}%", 100.0 * r));
            }
        });
    let preview_name = |p: DragPreview| match p {
        DragPreview::Auto => "auto (50% below 30 fps)".to_string(),
        DragPreview::Off => "off (full resolution)".to_string(),
        DragPreview::Scale(f) => format!("{:.0}%", 100.0 * f),
    };
    egui::ComboBox::from_label("while dragging")
        .selected_text(preview_name(s.drag_preview))
        .show_ui(ui, |ui| {
            for p in [
                DragPreview::Auto,
                DragPreview::Off,
                DragPreview::Scale(0.5),
                DragPreview::Scale(0.25),
            ] {
                ui.selectable_value(&mut s.drag_preview, p, preview_name(p));
            }
        })
        .response
        .on_hover_text("the resolution of frames while the mouse drags; the frame after the drag refines");
    if ui
        .button("Reset view")
        .on_hover_text("or double-click the image")
        .clicked()
    {
        commands.push(Command::ResetView);
    }
    if auto.clicked() {
        commands.push(Command::AutoWindow);
    }
    ui.separator();
    commands.extend(export::ui(ui, &mut state.export));
    ui.separator();
    ui.small("left-drag: rotate · right- or shift-drag: light · scroll: zoom · double-click: reset");
    for n in shown.notes {
        ui.small(n);
    }
    commands
}
