//! The side panel and the status bar, one module per panel. A panel's
//! `ui` draws it from what it is handed and edits only the settings and
//! text fields it is handed; anything else it asks for (open a volume,
//! reset the view, export, ...) it returns as a [`Command`], which
//! [`ViewerApp::apply`](super::ViewerApp::apply) carries out in one place,
//! so no panel needs the whole app.

use std::path::PathBuf;

use crate::worker::VolumeSource;

pub(crate) mod controls;
pub(crate) mod export;
pub(crate) mod lights;
pub(crate) mod status;

/// What a panel asks the app to do.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Command {
    /// Load this volume in the background (the current one stays on
    /// screen until it is ready).
    Open(VolumeSource),
    /// Hide the error message.
    DismissError,
    /// Back to the view and zoom a volume opens with.
    ResetView,
    /// One light, the default one.
    ResetLights,
    /// Set the tone-map window to the percentiles of the frame on screen.
    AutoWindow,
    /// Save the frame on screen to this file (its outcome shows as the
    /// message or the error).
    Export(PathBuf),
}
