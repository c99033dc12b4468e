//! Environment maps for SH shading, read and projected off the UI thread
//! (a large equirectangular EXR takes a while to decode and integrate).
//!
//! The map is projected once onto the SH bands of order 4, the highest the
//! viewer's SH models use; an order-2 frame keeps the first bands
//! (`Scene::sh_lighting`). A newer request supersedes one still running.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver};

use fvr_core::sh::{project_environment, ShLighting};

/// The SH order the map is projected to.
pub(crate) const ENVIRONMENT_ORDER: usize = 4;

/// A finished load: the file and its projection, or why it failed.
pub(crate) type EnvResult = (PathBuf, Result<ShLighting, String>);

/// Reads and projects one environment map at a time.
#[derive(Default)]
pub(crate) struct EnvLoader {
    running: Option<(PathBuf, Receiver<EnvResult>)>,
}

impl EnvLoader {
    /// Starts reading `path` (a running load's result will be dropped).
    pub fn start(&mut self, path: &Path, repaint: &egui::Context) {
        let (tx, rx) = mpsc::channel();
        let file = path.to_path_buf();
        let repaint = repaint.clone();
        let spawned = std::thread::Builder::new()
            .name("fvr-viewer environment map".into())
            .spawn(move || {
                let result = load(&file);
                let _ = tx.send((file, result));
                repaint.request_repaint();
            });
        match spawned {
            Ok(_) => self.running = Some((path.to_path_buf(), rx)),
            Err(e) => {
                let (tx, rx) = mpsc::channel();
                let _ = tx.send((path.to_path_buf(), Err(format!("cannot start the loading thread: {e}"))));
                self.running = Some((path.to_path_buf(), rx));
            }
        }
    }

    /// Whether a map is being read.
    pub fn busy(&self) -> bool {
        self.running.is_some()
    }

    /// The finished load of the newest request, if it is done.
    pub fn poll(&mut self) -> Option<EnvResult> {
        let (_, rx) = self.running.as_ref()?;
        match rx.try_recv() {
            Ok(done) => {
                self.running = None;
                Some(done)
            }
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => {
                let (path, _) = self.running.take()?;
                Some((path, Err("the loading thread stopped without a result".into())))
            }
        }
    }
}

/// Reads `path` and projects it; errors name the file.
fn load(path: &Path) -> Result<ShLighting, String> {
    // The reader's errors start with the path.
    let map = fvr_core::io::load_env_map(path).map_err(|e| e.to_string())?;
    project_environment(&map, ENVIRONMENT_ORDER)
        .map_err(|e| format!("{}: cannot project onto the SH bands: {e}", path.display()))
}
