//! The crate's error type.

use fvr_core::renderer::RenderError;
use thiserror::Error;

/// Errors of the GPU path.
#[derive(Debug, Error)]
pub enum GpuError {
    /// No adapter with compute shaders was found.
    #[error("no GPU adapter with compute shaders found (backends {backends}); adapters seen: {seen}")]
    NoAdapter {
        /// The backends searched (after `WGPU_BACKEND`).
        backends: String,
        /// The adapters enumerated, with why each was passed over.
        seen: String,
    },
    /// `WGPU_ADAPTER_NAME` names no adapter.
    #[error("WGPU_ADAPTER_NAME={name:?} matches no adapter; adapters seen: {seen}")]
    AdapterNotFound {
        /// The requested (lower-cased) name fragment.
        name: String,
        /// The adapters enumerated.
        seen: String,
    },
    /// The device could not be created.
    #[error("requesting a device from {adapter}: {source}")]
    RequestDevice {
        /// Adapter name.
        adapter: String,
        /// wgpu's error.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// The spectrum or a frame buffer exceeds a device limit.
    #[error("{what} needs {need}, more than the device limit {limit_name} = {limit}")]
    ExceedsLimit {
        /// What was to be created.
        what: String,
        /// How much it needs (texels per side, or bytes).
        need: u64,
        /// The wgpu limit's name.
        limit_name: &'static str,
        /// The limit's value on this device.
        limit: u64,
    },
    /// The device ran out of memory creating or filling a resource.
    #[error("out of GPU memory while {0}")]
    OutOfMemory(String),
    /// wgpu reported a validation or internal error (a bug in this crate).
    #[error("wgpu error while {what}: {message}")]
    Wgpu {
        /// What was being done.
        what: String,
        /// wgpu's message.
        message: String,
    },
    /// The GPU did not finish within [`crate::POLL_TIMEOUT`].
    #[error("the GPU did not finish {0} within the poll timeout")]
    Timeout(String),
    /// The device was lost (driver reset, or an earlier error).
    #[error("the GPU device was lost: {0}")]
    DeviceLost(String),
    /// Mapping a readback buffer failed.
    #[error("mapping a readback buffer failed: {0}")]
    Map(String),
    /// The frame's parameters are invalid (the same checks as the CPU renderer).
    #[error(transparent)]
    Render(#[from] RenderError),
    /// Preparing the scene or a CPU frame ([`fvr_core::Error`]).
    #[error(transparent)]
    Core(#[from] fvr_core::Error),
    /// A setting (an environment variable) has a value it cannot take.
    #[error("{name}={value:?}: {problem}")]
    Setting {
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The spectrum has a kernel or term count the GPU path does not handle.
    #[error("unsupported on the GPU: {0}")]
    Unsupported(String),
}

/// Environment variable `name` parsed as `T` (`None` when unset): the
/// settings' one reading of the environment, so that every setting's error
/// names its variable and value alike.
pub(crate) fn env_setting<T: std::str::FromStr<Err = String>>(name: &'static str) -> Result<Option<T>, GpuError> {
    match std::env::var(name) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(v)) => Err(GpuError::Setting {
            name,
            value: v.to_string_lossy().into_owned(),
            problem: "is not UTF-8".into(),
        }),
        Ok(v) => v.parse().map(Some).map_err(|problem| GpuError::Setting {
            name,
            value: v,
            problem,
        }),
    }
}

/// `v` as a whole number from 1 to `max`, else an error naming it as
/// `what`: the settings' one reading of their numbers.
pub(crate) fn whole_number(v: &str, what: &str, max: u32) -> Result<u32, String> {
    match v.trim().parse::<u32>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!("{what} {v:?} is not a whole number from 1 to {max}")),
    }
}

/// The first of `checks` (need, limit name, limit) whose need is over its
/// limit, as [`GpuError::ExceedsLimit`] for `what` (built only then).
pub(crate) fn within_limits(
    what: impl FnOnce() -> String,
    checks: &[(u64, &'static str, u32)],
) -> Result<(), GpuError> {
    match checks.iter().find(|&&(need, _, limit)| need > u64::from(limit)) {
        Some(&(need, limit_name, limit)) => Err(GpuError::ExceedsLimit {
            what: what(),
            need,
            limit_name,
            limit: limit.into(),
        }),
        None => Ok(()),
    }
}
