//! Adapter and device selection, error capture, waiting and readback.

use std::io::Write;
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use wgpu::{
    Adapter, AdapterInfo, DeviceType, DownlevelFlags, ErrorFilter, Instance, InstanceDescriptor, PollType,
    PowerPreference,
};

use crate::error::GpuError;

/// How long [`GpuContext`] waits for the GPU to finish a submission before
/// it reports [`GpuError::Timeout`] (lavapipe on two cores included).
pub const POLL_TIMEOUT: Duration = Duration::from_secs(10);

/// How [`GpuContext::new`] picks an adapter.
///
/// The environment wins over these options, as in wgpu's own tools:
/// `WGPU_BACKEND` (a comma list: `vulkan`, `gl`, `metal`, `dx12`) limits the
/// backends searched (without it every backend but GL is: see
/// [`GpuContext::new`]), `WGPU_ADAPTER_NAME` picks the first adapter whose name
/// contains it (case-insensitive; none matching is an error), and
/// `WGPU_POWER_PREF` (`low`, `high`, `none`) replaces `power_preference`.
#[derive(Debug, Clone)]
pub struct GpuOptions {
    /// Which kind of hardware adapter to prefer.
    pub power_preference: PowerPreference,
    /// Prefer a software adapter (`DeviceType::Cpu`, e.g. Mesa's lavapipe)
    /// over hardware: reproducible results for tests.
    pub prefer_software: bool,
    /// Limits to request instead of the adapter's own (tests of the limit
    /// checks ask for less); `None` requests everything the adapter has.
    pub limits: Option<wgpu::Limits>,
}

impl Default for GpuOptions {
    fn default() -> Self {
        Self {
            power_preference: PowerPreference::HighPerformance,
            prefer_software: false,
            limits: None,
        }
    }
}

/// Errors wgpu reported outside any error scope, and a device loss.
#[derive(Debug, Default)]
struct Captured {
    uncaptured: Vec<String>,
    lost: Option<String>,
}

/// An adapter, its device and queue, with the adapter's full limits.
///
/// wgpu's default uncaptured-error handler panics; this context records
/// such errors instead and reports them from the next wait as
/// [`GpuError::Wgpu`] (or [`GpuError::DeviceLost`]).
pub struct GpuContext {
    /// The instance the adapter came from.
    pub instance: Instance,
    /// The chosen adapter.
    pub adapter: Adapter,
    /// The device, created with the adapter's limits.
    pub device: wgpu::Device,
    /// The device's queue.
    pub queue: wgpu::Queue,
    info: AdapterInfo,
    captured: Arc<Mutex<Captured>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext").field("adapter", &self.describe()).finish()
    }
}

fn describe_info(info: &AdapterInfo) -> String {
    format!(
        "{} ({:?}, {:?}, driver {} {})",
        info.name, info.backend, info.device_type, info.driver, info.driver_info
    )
    .replace(" )", ")")
}

/// Rank of a device type under `pref` (lower is better).
fn rank(ty: DeviceType, pref: PowerPreference, prefer_software: bool) -> u32 {
    if prefer_software {
        return match ty {
            DeviceType::Cpu => 0,
            DeviceType::IntegratedGpu => 1,
            DeviceType::DiscreteGpu => 2,
            DeviceType::VirtualGpu => 3,
            DeviceType::Other => 4,
        };
    }
    match (pref, ty) {
        (PowerPreference::LowPower, DeviceType::IntegratedGpu) => 0,
        (PowerPreference::LowPower, DeviceType::DiscreteGpu) => 1,
        (_, DeviceType::DiscreteGpu) => 0,
        (_, DeviceType::IntegratedGpu) => 1,
        (_, DeviceType::VirtualGpu) => 2,
        (_, DeviceType::Other) => 3,
        (_, DeviceType::Cpu) => 4,
    }
}

impl GpuContext {
    /// Picks an adapter (see [`GpuOptions`] for the environment variables)
    /// that has compute shaders, and creates its device with the adapter's
    /// own limits (wgpu's defaults are lower, e.g. 2048 texels per 3D texture side).
    pub fn new(options: &GpuOptions) -> Result<Self, GpuError> {
        let (instance, adapter) = Self::choose_adapter(options)?;
        Self::from_adapter(instance, adapter, options.limits.clone())
    }

    /// The adapter [`GpuContext::new`] would open, not opened yet (a
    /// caller that would refuse a software adapter need not create its
    /// device).
    pub(crate) fn choose_adapter(options: &GpuOptions) -> Result<(Instance, Adapter), GpuError> {
        let desc = InstanceDescriptor::new_without_display_handle_from_env();
        // wgpu's GL backend (compiled in through eframe's features) is left
        // out unless WGPU_BACKEND names it. Its frames equal the CPU frame
        // (2e-7 on Mesa's llvmpipe, tested in CI), but every GPU with a GL
        // 4.3 compute driver has Vulkan (or Metal, DX12) too, which is
        // what the suite runs in full, and opening EGL on every
        // `--backend auto` is a cost and a risk on headless machines.
        let backends = if std::env::var_os("WGPU_BACKEND").is_some() {
            desc.backends
        } else {
            desc.backends.difference(wgpu::Backends::GL)
        };
        let instance = Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let mut seen = Vec::new();
        let mut usable = Vec::new();
        for adapter in adapters {
            let info = adapter.get_info();
            let down = adapter.get_downlevel_capabilities();
            if down.flags.contains(DownlevelFlags::COMPUTE_SHADERS) {
                seen.push(describe_info(&info));
                usable.push(adapter);
            } else {
                seen.push(format!("{} [no compute shaders]", describe_info(&info)));
            }
        }
        let seen_list = if seen.is_empty() {
            "none".to_string()
        } else {
            seen.join("; ")
        };
        let chosen = if let Ok(name) = std::env::var("WGPU_ADAPTER_NAME") {
            let want = name.to_lowercase();
            let found = usable
                .into_iter()
                .find(|a| a.get_info().name.to_lowercase().contains(&want));
            found.ok_or(GpuError::AdapterNotFound {
                name: want,
                seen: seen_list.clone(),
            })?
        } else {
            let pref = PowerPreference::from_env().unwrap_or(options.power_preference);
            // Stable: the enumeration order breaks ties (Vulkan before GL).
            usable.sort_by_key(|a| {
                let info = a.get_info();
                (
                    rank(info.device_type, pref, options.prefer_software),
                    u32::from(info.backend != wgpu::Backend::Vulkan),
                )
            });
            usable.into_iter().next().ok_or_else(|| GpuError::NoAdapter {
                backends: format!("{backends:?}"),
                seen: seen_list.clone(),
            })?
        };
        Ok((instance, chosen))
    }

    /// Wraps a device someone else created (a GUI toolkit's, such as
    /// eframe's `egui_wgpu::RenderState`), so the frame passes share it and
    /// render into textures the toolkit draws without a copy. Errors wgpu
    /// raises outside this crate's scopes are captured here too (wgpu's
    /// default handler would panic), and reported by the next wait.
    ///
    /// The device's own limits and features apply: request the adapter's
    /// limits when creating it (wgpu's defaults allow 3D textures of 2048
    /// texels a side and 128 MiB storage bindings), and `TIMESTAMP_QUERY`
    /// for per-pass timings.
    pub fn from_shared(instance: Instance, adapter: Adapter, device: wgpu::Device, queue: wgpu::Queue) -> Self {
        let info = adapter.get_info();
        let captured = Self::capture_errors(&device);
        Self {
            instance,
            adapter,
            device,
            queue,
            info,
            captured,
        }
    }

    /// Routes the device's uncaptured errors and its loss into a sink the
    /// waits read.
    fn capture_errors(device: &wgpu::Device) -> Arc<Mutex<Captured>> {
        let captured = Arc::new(Mutex::new(Captured::default()));
        let sink = Arc::clone(&captured);
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut c) = sink.lock() {
                c.uncaptured.push(e.to_string());
            }
        }));
        let sink = Arc::clone(&captured);
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut c) = sink.lock() {
                c.lost = Some(format!("{reason:?}: {message}"));
            }
        });
        captured
    }

    /// Creates the device of `adapter` with `limits`, or the adapter's own.
    pub fn from_adapter(instance: Instance, adapter: Adapter, limits: Option<wgpu::Limits>) -> Result<Self, GpuError> {
        let info = adapter.get_info();
        // Timestamp queries where the adapter has them (per-pass GPU timings).
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let desc = wgpu::DeviceDescriptor {
            label: Some("fvr device"),
            required_features: features,
            required_limits: limits.unwrap_or_else(|| adapter.limits()),
            ..Default::default()
        };
        let (device, queue) =
            pollster::block_on(adapter.request_device(&desc)).map_err(|source| GpuError::RequestDevice {
                adapter: describe_info(&info),
                source,
            })?;
        let captured = Self::capture_errors(&device);
        Ok(Self {
            instance,
            adapter,
            device,
            queue,
            info,
            captured,
        })
    }

    /// The adapter's name, backend and type.
    pub fn adapter_info(&self) -> &AdapterInfo {
        &self.info
    }

    /// One line naming the adapter, for reports beside every figure.
    pub fn describe(&self) -> String {
        describe_info(&self.info)
    }

    /// [`GpuContext::describe`] of an adapter not opened.
    pub(crate) fn describe_adapter(adapter: &Adapter) -> String {
        describe_info(&adapter.get_info())
    }

    /// Whether the device can time compute passes (`TIMESTAMP_QUERY`).
    pub fn has_timestamps(&self) -> bool {
        self.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Whether the adapter is a software rasterizer (lavapipe, llvmpipe, WARP).
    pub fn is_software(&self) -> bool {
        self.info.device_type == DeviceType::Cpu
    }

    /// The device's limits (the adapter's, see [`GpuContext::new`]).
    pub fn limits(&self) -> wgpu::Limits {
        self.device.limits()
    }

    /// Runs `f` inside out-of-memory and validation error scopes, so a
    /// failed creation is an error of this call rather than an uncaptured
    /// error (or a device loss) later.
    pub(crate) fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T, GpuError> {
        let oom = self.device.push_error_scope(ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(validation.pop());
        let o = pollster::block_on(oom.pop());
        if o.is_some() {
            return Err(GpuError::OutOfMemory(what.to_string()));
        }
        if let Some(e) = v {
            return Err(GpuError::Wgpu {
                what: what.to_string(),
                message: e.to_string(),
            });
        }
        self.check(what)?;
        Ok(out)
    }

    /// Reports a device loss or an error wgpu raised outside a scope.
    pub(crate) fn check(&self, what: &str) -> Result<(), GpuError> {
        let mut c = self
            .captured
            .lock()
            .map_err(|_| GpuError::DeviceLost("error sink poisoned".into()))?;
        if let Some(lost) = &c.lost {
            return Err(GpuError::DeviceLost(lost.clone()));
        }
        if !c.uncaptured.is_empty() {
            let message = c.uncaptured.join("; ");
            c.uncaptured.clear();
            return Err(GpuError::Wgpu {
                what: what.to_string(),
                message,
            });
        }
        Ok(())
    }

    /// Blocks until submission `index` (or, with `None`, everything
    /// submitted so far) has finished, at most [`POLL_TIMEOUT`].
    pub fn wait(&self, index: Option<wgpu::SubmissionIndex>, what: &str) -> Result<(), GpuError> {
        let r = self.device.poll(PollType::Wait {
            submission_index: index,
            timeout: Some(POLL_TIMEOUT),
        });
        match r {
            Ok(_) => self.check(what),
            Err(wgpu::PollError::Timeout) => Err(GpuError::Timeout(what.to_string())),
            Err(e) => Err(GpuError::Wgpu {
                what: what.to_string(),
                message: e.to_string(),
            }),
        }
    }

    /// Copies the first `size` bytes of `source` (which needs `COPY_SRC`)
    /// back to the CPU. For tests and file output only: frames stay on the GPU.
    pub fn read_buffer(&self, source: &wgpu::Buffer, size: u64, what: &str) -> Result<Vec<u8>, GpuError> {
        self.read_back(size, what, |encoder, staging| {
            encoder.copy_buffer_to_buffer(source, 0, staging, 0, Some(size));
        })
    }

    /// Reads a 2D `rgba8unorm` texture (which needs `COPY_SRC`) back as
    /// tightly packed rows of `4 * width` bytes. For tests and file output.
    pub fn read_texture_rgba8(&self, texture: &wgpu::Texture, what: &str) -> Result<Vec<u8>, GpuError> {
        let (w, h) = (texture.width(), texture.height());
        let row = 4 * w;
        let padded = row.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let bytes = self.read_back(padded as u64 * h as u64, what, |encoder, staging| {
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: staging,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(padded),
                        rows_per_image: Some(h),
                    },
                },
                texture.size(),
            );
        })?;
        Ok(bytes
            .chunks_exact(padded as usize)
            .flat_map(|r| &r[..row as usize])
            .copied()
            .collect())
    }

    /// Records `copy` into a staging buffer of `size` bytes, submits it,
    /// waits and returns the staging buffer's bytes.
    fn read_back(
        &self,
        size: u64,
        what: &str,
        copy: impl FnOnce(&mut wgpu::CommandEncoder, &wgpu::Buffer),
    ) -> Result<Vec<u8>, GpuError> {
        let staging = self.scoped(what, || {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("fvr readback staging"),
                size,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        })?;
        let mut encoder = self.device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("fvr readback copy"),
        });
        copy(&mut encoder, &staging);
        let index = self.queue.submit([encoder.finish()]);
        self.map_read(&staging, index, what)
    }

    /// Maps `buffer` (`MAP_READ`) once submission `index` is done and
    /// returns its bytes, leaving it unmapped again.
    pub(crate) fn map_read(
        &self,
        buffer: &wgpu::Buffer,
        index: wgpu::SubmissionIndex,
        what: &str,
    ) -> Result<Vec<u8>, GpuError> {
        let (tx, rx) = mpsc::channel();
        buffer.slice(..).map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.wait(Some(index), what)?;
        // The map callback runs from a poll after the copy finished.
        let mapped = match rx.try_recv() {
            Ok(r) => r,
            Err(_) => {
                self.wait(None, what)?;
                rx.recv_timeout(POLL_TIMEOUT)
                    .map_err(|_| GpuError::Timeout(format!("{what} (buffer map)")))?
            }
        };
        mapped.map_err(|e| GpuError::Map(e.to_string()))?;
        let bytes = buffer
            .slice(..)
            .get_mapped_range()
            .map_err(|e| GpuError::Map(e.to_string()))?
            .to_vec();
        buffer.unmap();
        Ok(bytes)
    }
}

/// The context for GPU tests: prefers a software adapter (lavapipe), and
/// when none exists prints a loud notice to stderr and returns `None` so
/// the test can skip (written to the stderr stream itself, so it shows
/// even when the test harness captures output); with `FVR_REQUIRE_GPU=1` a missing adapter panics
/// instead (CI, where lavapipe is installed).
#[doc(hidden)]
pub fn test_context() -> Option<GpuContext> {
    let require = std::env::var("FVR_REQUIRE_GPU").is_ok_and(|v| v == "1");
    let options = GpuOptions {
        prefer_software: true,
        ..Default::default()
    };
    match GpuContext::new(&options) {
        Ok(ctx) => {
            // Straight to stderr: libtest captures eprintln!, not the stream.
            let _ = writeln!(std::io::stderr(), "fvr-gpu test adapter: {}", ctx.describe());
            Some(ctx)
        }
        Err(e) if require => panic!("FVR_REQUIRE_GPU=1 but no usable GPU adapter: {e}"),
        Err(e) => {
            let _ = writeln!(
                std::io::stderr(),
                "\n********************************************************************\n\
                 ** fvr-gpu: GPU TEST SKIPPED, no usable adapter: {e}\n\
                 ** (install Mesa's lavapipe: apt-get install mesa-vulkan-drivers;\n\
                 **  set FVR_REQUIRE_GPU=1 to make this a failure)\n\
                 ********************************************************************\n"
            );
            None
        }
    }
}
