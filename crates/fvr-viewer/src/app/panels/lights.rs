//! The lights of the side panel: select the one a right-drag moves, set
//! intensities, add, remove, reset; and the environment map.

use std::path::PathBuf;

use fvr_core::shading::{Light, ShadingModel};

use super::Command;
use crate::app::{Settings, MAX_LIGHTS};

/// The environment map's file field.
#[derive(Default)]
pub(crate) struct State {
    pub env_field: String,
}

/// Where the environment map's loading is, for its status line.
#[derive(Debug, Clone, Copy)]
pub(crate) struct EnvStatus {
    /// A map is being read.
    pub busy: bool,
    /// A map is in use.
    pub loaded: bool,
}

/// The lights (enabled when the model is `shaded`) and the environment map.
pub(crate) fn ui(ui: &mut egui::Ui, s: &mut Settings, state: &mut State, env: EnvStatus, shaded: bool) -> Vec<Command> {
    let mut commands = Vec::new();
    ui.add_enabled_ui(shaded, |ui| {
        ui.label("lights (right-drag moves the selected one)");
        let mut remove = None;
        let n = s.lights.len();
        for (i, l) in s.lights.iter_mut().enumerate() {
            ui.horizontal(|ui| {
                // Narrow enough for the panel's default width with the "x".
                ui.spacing_mut().slider_width = 90.0;
                ui.radio_value(&mut s.selected_light, i, format!("{}", i + 1));
                ui.add(egui::Slider::new(&mut l.intensity, 0.0..=4.0).text("intensity"));
                if n > 1 && ui.small_button("x").on_hover_text("remove this light").clicked() {
                    remove = Some(i);
                }
            });
        }
        if let Some(i) = remove {
            s.lights.remove(i);
            s.selected_light = s.selected_light.min(s.lights.len() - 1);
        }
        ui.horizontal(|ui| {
            if s.lights.len() < MAX_LIGHTS && ui.button("Add light").clicked() {
                // Opposite the selected one, dimmer: a fill light.
                let from = *s.selected();
                s.lights.push(Light {
                    direction: -from.direction,
                    intensity: 0.5 * from.intensity,
                });
                s.selected_light = s.lights.len() - 1;
            }
            if ui.button("Reset lights").clicked() {
                commands.push(Command::ResetLights);
            }
        });
    });
    let sh = matches!(s.model, ShadingModel::Sh { .. });
    ui.horizontal(|ui| {
        ui.add(
            egui::TextEdit::singleline(&mut state.env_field)
                .hint_text("environment map (.exr)")
                .desired_width(150.0),
        );
        if ui.button("Load").clicked() && !state.env_field.trim().is_empty() {
            s.environment = Some(PathBuf::from(state.env_field.trim()));
        }
        if s.environment.is_some() && ui.small_button("x").on_hover_text("no environment map").clicked() {
            s.environment = None;
        }
    });
    if s.environment.is_some() {
        ui.add_enabled(
            sh,
            egui::Slider::new(&mut s.environment_strength, 0.0..=4.0).text("environment"),
        );
        let status = if env.busy {
            "reading the environment map..."
        } else if !env.loaded {
            "no environment map in use"
        } else if sh {
            "the environment map lights the SH bands"
        } else {
            "the environment map lights SH shading only"
        };
        ui.small(status);
    }
    commands
}
