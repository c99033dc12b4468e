//! The pointer on the image: left-drag rotates the view (the arcball of
//! [`crate::arcball`]), right- or shift-drag moves the selected light,
//! the wheel zooms, a double-click resets; and the light gizmo drawn over
//! the image.
//!
//! [`crate::arcball`] is the rotation's mathematics; this is the app's side
//! of it: which input moves what, whether a drag is moving (frames while
//! it moves may be previews at a lower resolution), and the judgement of
//! [`DragPreview::Auto`] whether full-resolution drags keep up.

use std::time::Duration;

use egui::{Align2, Color32, FontId, PointerButton, Pos2, Rect, Sense, Stroke, Vec2};
use fvr_core::shading::Light;
use fvr_core::View;

use crate::arcball::{disc_point, Orientation};
use crate::DragPreview;

/// Below this frame rate during a drag, [`DragPreview::Auto`] renders the
/// rest of the drag (and the next ones, until the spectrum changes) at
/// [`AUTO_PREVIEW_SCALE`].
const AUTO_PREVIEW_FPS: f64 = 30.0;

/// The preview resolution of [`DragPreview::Auto`], relative to the render scale.
const AUTO_PREVIEW_SCALE: f32 = 0.5;

/// Full-resolution frames of a drag before [`DragPreview::Auto`] judges its rate.
const AUTO_PREVIEW_FRAMES: u32 = 4;

/// The view, the zoom and the state of a drag on the image.
pub(crate) struct Interaction {
    pub orientation: Orientation,
    /// The orientation a reset returns to.
    home: Orientation,
    /// 1: the volume's bounding sphere fits the image's smaller side.
    pub zoom: f64,
    pub light_dragging: bool,
    /// A drag on the image (view or light) is moving, or the wheel zooms.
    dragging: bool,
    /// Frames rendered in the current drag at full resolution.
    drag_frames: u32,
    /// A screenshot run's drag (`ViewerOptions::drag`) is moving.
    pub synthetic_drag: bool,
    /// [`DragPreview::Auto`] found full-resolution drags too slow.
    pub auto_preview: bool,
}

impl Interaction {
    /// Looking along `view`, which is also the home a reset returns to.
    pub fn new(view: &View) -> Self {
        let orientation = Orientation::from_view(view);
        Self {
            orientation,
            home: orientation,
            zoom: 1.0,
            light_dragging: false,
            dragging: false,
            drag_frames: 0,
            synthetic_drag: false,
            auto_preview: false,
        }
    }

    /// The view and zoom of a newly opened volume (the lights stay: the
    /// side panel resets them).
    pub fn reset_view(&mut self) {
        self.orientation = self.home;
        self.zoom = 1.0;
    }

    /// Left-drag rotates, right- or shift-drag moves the light
    /// `lights[selected_light]` (kept in range), scroll zooms,
    /// double-click resets.
    pub fn interact(&mut self, ui: &mut egui::Ui, rect: Rect, lights: &mut [Light], selected_light: usize) {
        let response = ui.allocate_rect(rect, Sense::click_and_drag());
        if response.double_clicked() {
            self.reset_view();
        }
        let shift = ui.input(|i| i.modifiers.shift);
        let light_drag =
            response.dragged_by(PointerButton::Secondary) || (shift && response.dragged_by(PointerButton::Primary));
        self.light_dragging = light_drag;
        let scrolling = response.contains_pointer() && ui.input(|i| i.smooth_scroll_delta.y != 0.0);
        let moving = response.dragged() || scrolling || self.synthetic_drag;
        if moving != self.dragging {
            self.drag_frames = 0;
        }
        self.dragging = moving;
        if response.dragged() {
            if let Some(pos) = response.interact_pointer_pos() {
                let prev = pos - response.drag_delta();
                let c = rect.center();
                let radius = 0.5 * rect.width().min(rect.height());
                let from = disc_point([prev.x, prev.y], [c.x, c.y], radius);
                let to = disc_point([pos.x, pos.y], [c.x, c.y], radius);
                if light_drag {
                    let i = selected_light.min(lights.len() - 1);
                    let l = &mut lights[i];
                    l.direction = self.orientation.drag_light(l.direction, from, to);
                } else if response.dragged_by(PointerButton::Primary) {
                    self.orientation.drag(from, to);
                }
            }
        }
        if response.contains_pointer() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.zoom = (self.zoom * (f64::from(scroll) * 0.003).exp()).clamp(0.05, 50.0);
            }
        }
    }

    /// The fraction of the render scale frames take now: below 1 while a
    /// drag moves and `drag_preview` asks for it.
    pub fn preview_scale(&self, drag_preview: DragPreview) -> Option<f32> {
        if !self.dragging {
            return None;
        }
        match drag_preview {
            DragPreview::Off => None,
            DragPreview::Auto => self.auto_preview.then_some(AUTO_PREVIEW_SCALE),
            DragPreview::Scale(f) => (f > 0.0 && f < 1.0).then_some(f),
        }
    }

    /// Counts a frame rendered (at the drag preview's fraction `preview`)
    /// while [`DragPreview::Auto`] has not yet judged drags; true when
    /// this is the full-resolution frame of the drag to time (pass its
    /// cost to [`Interaction::judge_drag`]).
    pub fn count_drag_frame(&mut self, drag_preview: DragPreview, preview: Option<f32>) -> bool {
        let judging = drag_preview == DragPreview::Auto && !self.auto_preview;
        if self.dragging && preview.is_none() && judging {
            self.drag_frames += 1;
            // The first frames of a drag may build passes; a later one is
            // timed to its end (one wait per drag).
            return self.drag_frames == AUTO_PREVIEW_FRAMES;
        }
        false
    }

    /// A full-resolution drag frame took `cost`: too slow, and drags
    /// preview from now on (until the spectrum changes).
    pub fn judge_drag(&mut self, cost: Duration) {
        self.auto_preview = cost.as_secs_f64() > 1.0 / AUTO_PREVIEW_FPS;
    }

    /// The lights as a small gizmo at the image's top-right corner: each
    /// direction's projection on the image, a filled end when the light is
    /// on the viewer's side; the selected light (the one a right-drag
    /// moves) bright, the others dim.
    pub fn light_gizmo(&self, painter: &egui::Painter, rect: Rect, lights: &[Light], selected_light: usize) {
        let r = 26.0;
        let c = Pos2::new(rect.right() - r - 12.0, rect.top() + r + 12.0);
        painter.circle_filled(c, r + 4.0, Color32::from_black_alpha(110));
        painter.circle_stroke(c, r, Stroke::new(1.0, Color32::from_gray(160)));
        let selected = selected_light.min(lights.len() - 1);
        // The selected light last: drawn on top.
        let order = (0..lights.len())
            .filter(|&i| i != selected)
            .chain(std::iter::once(selected));
        for i in order {
            let l = self.orientation.to_camera(lights[i].direction);
            let tip = c + Vec2::new(l.x as f32, -l.y as f32) * r;
            let colour = if i == selected {
                Color32::from_rgb(255, 210, 60)
            } else {
                Color32::from_rgb(150, 130, 70)
            };
            painter.line_segment([c, tip], Stroke::new(2.0, colour));
            if l.z >= 0.0 {
                painter.circle_filled(tip, 4.5, colour);
            } else {
                painter.circle_stroke(tip, 4.5, Stroke::new(1.5, colour));
            }
        }
        painter.text(
            Pos2::new(c.x, c.y + r + 6.0),
            Align2::CENTER_TOP,
            "light",
            FontId::proportional(11.0),
            Color32::from_gray(200),
        );
    }
}
