//! The export row of the side panel, and saving the frame on screen.

use std::path::{Path, PathBuf};

use fvr_core::io::{save_image, ImageFormat, SaveOptions};
use fvr_core::Image;
use fvr_gpu::GpuContext;

use super::Command;
use crate::app::Settings;
use crate::frames::Frames;

/// The export's file field and the last export's outcome.
pub(crate) struct State {
    pub field: String,
    /// The last completed action (an export), for the side panel.
    pub message: Option<String>,
}

impl Default for State {
    fn default() -> Self {
        Self {
            field: "fvr-view.png".to_string(),
            message: None,
        }
    }
}

/// Saving the frame on screen: the file field and its button.
pub(crate) fn ui(ui: &mut egui::Ui, state: &mut State) -> Vec<Command> {
    let mut commands = Vec::new();
    ui.horizontal(|ui| {
        ui.add(
            egui::TextEdit::singleline(&mut state.field)
                .hint_text("out.png, .exr or .npy")
                .desired_width(150.0),
        );
        if ui
            .button("Export")
            .on_hover_text(".png: the colours on screen; .exr, .npy: the projection's f32 values")
            .clicked()
            && !state.field.trim().is_empty()
        {
            commands.push(Command::Export(PathBuf::from(state.field.trim())));
        }
    });
    if let Some(m) = &state.message {
        ui.small(m);
    }
    commands
}

/// Saves the frame of `frames` (read back from `gpu` for GPU frames):
/// `.png` as shown with `settings`' window, gamma and colormap, `.exr`
/// and `.npy` the projection's values. Returns what was written; errors
/// name the file.
pub(crate) fn save(
    frames: Option<&mut Frames>,
    gpu: Option<&GpuContext>,
    settings: &Settings,
    path: &Path,
) -> Result<String, String> {
    let format = ImageFormat::from_path(path).ok_or_else(|| {
        format!(
            "cannot export to {}: the file name must end in .png (what is on screen), .exr or .npy (the projection's values)",
            path.display()
        )
    })?;
    let frames =
        frames.ok_or_else(|| format!("cannot export to {}: no frame has been rendered yet", path.display()))?;
    let mut image = Image::new(1, 1);
    frames
        .read_image(gpu, &mut image)
        .map_err(|e| format!("cannot export to {}: cannot read the frame back: {e}", path.display()))?;
    let opts = SaveOptions {
        window: settings.window,
        gamma: settings.gamma,
        colormap: settings.colormap,
        ..SaveOptions::default()
    };
    let saved = save_image(&image, path, &opts).map_err(|e| format!("cannot export: {e}"))?;
    let what = match format {
        ImageFormat::Png => "the colours on screen",
        ImageFormat::Exr | ImageFormat::Npy => "the projection's f32 values",
    };
    Ok(format!(
        "wrote {} ({}x{}, {what}, {} bytes)",
        saved.path.display(),
        image.width(),
        image.height(),
        saved.bytes
    ))
}
