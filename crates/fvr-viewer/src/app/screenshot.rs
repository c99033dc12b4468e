//! `fvr view --screenshot`: render a number of frames (turning the view
//! as a drag does with `--drag`), save the window's content as a PNG,
//! report the frame rate to [`crate::run`] and close the window.
//!
//! Only screenshot runs use any of this; the app calls it once a frame.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use egui::Rect;

use super::ViewerApp;
use crate::{ViewerError, ViewerOptions};

/// Screenshot runs with [`ViewerOptions::drag`]: the view turns by this
/// arc of the arcball disc per frame (about 3 degrees).
const ORBIT_STEP: f64 = 0.05;

/// `fvr view --screenshot`: render some frames, save the window, close.
pub(crate) struct Screenshot {
    path: PathBuf,
    frames: u32,
    rendered: u32,
    requested: bool,
    image: Arc<Mutex<Option<Arc<egui::ColorImage>>>>,
    first: Option<Instant>,
    render_total: Duration,
    overhead_total: Duration,
    /// Turn the view every frame as a left-drag does (the frame rate while dragging).
    drag: bool,
    /// With `drag`: the drag has ended and the refined frame is due.
    released: bool,
    /// With `drag`: the first and last drag frame, the drag's frames and
    /// those at the drag preview's resolution.
    drag_first: Option<Instant>,
    drag_last: Option<Instant>,
    drag_frames: u32,
    preview_frames: u32,
}

/// What a screenshot run reports back to [`crate::run`].
pub(crate) type Outcome = Arc<Mutex<Option<Result<String, ViewerError>>>>;

impl Screenshot {
    /// The screenshot run `options` ask for, if any.
    pub fn new(options: &ViewerOptions) -> Option<Self> {
        options.screenshot.clone().map(|path| Self {
            path,
            frames: options.frames.max(1),
            rendered: 0,
            requested: false,
            image: Arc::default(),
            first: None,
            render_total: Duration::ZERO,
            overhead_total: Duration::ZERO,
            drag: options.drag,
            released: false,
            drag_first: None,
            drag_last: None,
            drag_frames: 0,
            preview_frames: 0,
        })
    }
}

impl ViewerApp {
    /// `fvr view --screenshot --drag`: every frame until the last turns the
    /// view as a left-drag does (so the drag preview applies); then the
    /// drag ends and the refined frame is the one saved.
    pub(super) fn screenshot_drag(&mut self) {
        let ready = !self.jobs.busy() && self.jobs.built.is_some() && self.has_image();
        let Some(shot) = &mut self.shot else { return };
        if !shot.drag || shot.released || !ready {
            return;
        }
        if shot.rendered + 1 >= shot.frames {
            shot.released = true;
            self.interaction.synthetic_drag = false;
            return;
        }
        self.interaction.synthetic_drag = true;
        self.interaction
            .orientation
            .drag(glam::DVec2::ZERO, glam::DVec2::new(ORBIT_STEP, 0.0));
    }

    /// `fvr view --screenshot`: counts frames, asks for the screenshot,
    /// saves it and closes the window.
    pub(super) fn screenshot_step(
        &mut self,
        ctx: &egui::Context,
        rendered: bool,
        render: Duration,
        overhead: Duration,
    ) {
        let failed = self
            .error
            .clone()
            .filter(|_| self.jobs.built.is_none() || self.jobs.loading.is_none() && !self.has_image());
        let preview = self.stats.preview;
        let backend = self.backend_in_use().unwrap_or("no backend");
        let (image_rect, ppp) = (self.frame.image_rect, ctx.pixels_per_point());
        let Some(shot) = &mut self.shot else { return };
        ctx.request_repaint();
        if let Some(e) = failed {
            if let Ok(mut o) = self.outcome.lock() {
                o.get_or_insert(Err(ViewerError::NoImage(e)));
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
            return;
        }
        if rendered && !self.jobs.busy() && !shot.requested {
            let now = Instant::now();
            // The first frame builds the renderer and windows the image:
            // setup, not a frame; the figures start after it.
            if shot.first.is_some() {
                shot.render_total += render;
                shot.overhead_total += overhead;
            }
            if shot.drag && !shot.released && shot.first.is_some() {
                shot.drag_first.get_or_insert(now);
                shot.drag_last = Some(now);
                shot.drag_frames += 1;
                if preview.is_some() {
                    shot.preview_frames += 1;
                }
            }
            shot.first.get_or_insert(now);
            shot.rendered += 1;
            if shot.rendered >= shot.frames {
                shot.requested = true;
                let slot = Arc::clone(&shot.image);
                let repaint = ctx.clone();
                ctx.request_screenshot(move |image| {
                    if let Ok(mut s) = slot.lock() {
                        *s = Some(image);
                    }
                    repaint.request_repaint();
                });
            }
        }
        let image = shot.image.lock().ok().and_then(|mut s| s.take());
        if let Some(image) = image {
            let elapsed = shot.first.map_or(Duration::ZERO, |t| t.elapsed());
            let n = shot.rendered.max(2) - 1;
            let drag = match (shot.drag_first, shot.drag_last) {
                (Some(a), Some(b)) if shot.drag_frames > 1 && b > a => format!(
                    "; dragging: {} frames at {:.1} fps ({} at the drag preview's resolution), then 1 refined",
                    shot.drag_frames,
                    f64::from(shot.drag_frames - 1) / b.duration_since(a).as_secs_f64(),
                    shot.preview_frames,
                ),
                _ => String::new(),
            };
            // A screenshot of a blank image area is a failure, not a picture.
            let spread = luminance_spread(&image, image_rect, ppp);
            let blank = (spread < MIN_SCREENSHOT_SPREAD).then(|| {
                ViewerError::NoImage(format!(
                    "the image area of the window is blank (luminance std {spread:.2} levels, below {MIN_SCREENSHOT_SPREAD})"
                ))
            });
            let result = save_png(&shot.path, &image).and_then(|()| blank.map_or(Ok(()), Err)).map(|()| {
                format!(
                    "fvr view: wrote {} ({}x{}, {backend} frames, image area luminance std {spread:.1} levels): {} frames in {:.2} s, {:.1} fps{drag}; renderer {:.2} ms/frame (wall time of its CPU side), viewer {:.3} ms/frame (UI without the renderer)",
                    shot.path.display(),
                    image.size[0],
                    image.size[1],
                    shot.rendered,
                    elapsed.as_secs_f64(),
                    if elapsed.is_zero() { 0.0 } else { f64::from(n) / elapsed.as_secs_f64() },
                    shot.render_total.as_secs_f64() * 1e3 / f64::from(n),
                    shot.overhead_total.as_secs_f64() * 1e3 / f64::from(n),
                )
            });
            if let Ok(mut o) = self.outcome.lock() {
                *o = Some(result);
            }
            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
        }
    }
}

/// A screenshot whose image area varies less than this (luminance std in
/// 8-bit levels) shows no rendering.
const MIN_SCREENSHOT_SPREAD: f64 = 2.0;

/// Standard deviation of the luminance (8-bit levels) of `image`'s pixels
/// inside `rect` (points, `ppp` pixels per point).
fn luminance_spread(image: &egui::ColorImage, rect: Rect, ppp: f32) -> f64 {
    let [w, h] = image.size;
    let x0 = ((rect.min.x * ppp).max(0.0) as usize).min(w);
    let x1 = ((rect.max.x * ppp).max(0.0) as usize).min(w);
    let y0 = ((rect.min.y * ppp).max(0.0) as usize).min(h);
    let y1 = ((rect.max.y * ppp).max(0.0) as usize).min(h);
    let (mut n, mut sum, mut sum2) = (0.0f64, 0.0f64, 0.0f64);
    for y in y0..y1 {
        for p in &image.pixels[y * w + x0..y * w + x1] {
            let [r, g, b, _] = p.to_srgba_unmultiplied();
            let l = 0.2126 * f64::from(r) + 0.7152 * f64::from(g) + 0.0722 * f64::from(b);
            n += 1.0;
            sum += l;
            sum2 += l * l;
        }
    }
    if n < 2.0 {
        return 0.0;
    }
    let mean = sum / n;
    (sum2 / n - mean * mean).max(0.0).sqrt()
}

/// Writes the window's pixels as an 8-bit RGBA PNG.
fn save_png(path: &std::path::Path, image: &egui::ColorImage) -> Result<(), ViewerError> {
    let bytes: Vec<u8> = image.pixels.iter().flat_map(|p| p.to_srgba_unmultiplied()).collect();
    let err = |message: String| ViewerError::Screenshot {
        path: path.to_path_buf(),
        message,
    };
    let buffer = image::RgbaImage::from_raw(image.size[0] as u32, image.size[1] as u32, bytes)
        .ok_or_else(|| err("the screenshot's size does not match its pixels".into()))?;
    buffer.save(path).map_err(|e| err(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use egui::{Color32, Pos2};

    #[test]
    fn a_uniform_image_area_is_blank_and_a_ramp_is_not() {
        let (w, h) = (40, 30);
        let uniform = egui::ColorImage::new([w, h], vec![Color32::from_gray(90); w * h]);
        let ramp_pixels = (0..w * h).map(|i| Color32::from_gray((i % w * 6) as u8)).collect();
        let ramp = egui::ColorImage::new([w, h], ramp_pixels);
        // The area: columns 10.. (points at 2 pixels per point), every row.
        let rect = Rect::from_min_max(Pos2::new(5.0, 0.0), Pos2::new(20.0, 15.0));
        assert!(luminance_spread(&uniform, rect, 2.0) < 1e-9);
        // Grey levels 60..234 in steps of 6 across 30 columns: std 6 * sqrt((30^2 - 1)/12).
        let want = 6.0 * ((30.0f64 * 30.0 - 1.0) / 12.0).sqrt();
        let got = luminance_spread(&ramp, rect, 2.0);
        assert!((got - want).abs() < 0.2, "{got} vs {want}");
        assert!(got > MIN_SCREENSHOT_SPREAD);
        // An empty area is blank, not a panic.
        assert_eq!(luminance_spread(&ramp, Rect::NOTHING, 2.0), 0.0);
    }
}
