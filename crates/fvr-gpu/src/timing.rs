//! GPU time of each compute pass, from timestamp queries.

use std::time::Duration;

use crate::context::GpuContext;
use crate::error::GpuError;

/// Timestamps at the start and end of each of a fixed number of passes:
/// the query set, the resolve buffer and a staging buffer, built once and
/// reused every frame.
#[derive(Debug)]
pub(crate) struct PassTimer {
    set: wgpu::QuerySet,
    resolve: wgpu::Buffer,
    staging: wgpu::Buffer,
    passes: u32,
    /// Nanoseconds per timestamp tick.
    period: f64,
}

impl PassTimer {
    /// A timer for `passes` passes, or `None` when the device has no
    /// timestamp queries (timings are then not available, not an error).
    pub(crate) fn new(ctx: &GpuContext, passes: u32) -> Result<Option<Self>, GpuError> {
        if !ctx.has_timestamps() {
            return Ok(None);
        }
        let count = 2 * passes;
        let bytes = count as u64 * wgpu::QUERY_SIZE as u64;
        ctx.scoped("creating the pass timer", || {
            let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("fvr pass timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let buffer = |label: &str, usage| {
                ctx.device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size: bytes,
                    usage,
                    mapped_at_creation: false,
                })
            };
            use wgpu::BufferUsages as U;
            Some(Self {
                set,
                resolve: buffer("fvr pass timestamps resolve", U::QUERY_RESOLVE | U::COPY_SRC),
                staging: buffer("fvr pass timestamps staging", U::MAP_READ | U::COPY_DST),
                passes,
                period: ctx.queue.get_timestamp_period() as f64,
            })
        })
    }

    /// The timestamp writes of pass `i` (its start and end).
    pub(crate) fn writes(&self, i: u32) -> wgpu::ComputePassTimestampWrites<'_> {
        debug_assert!(i < self.passes);
        wgpu::ComputePassTimestampWrites {
            query_set: &self.set,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        }
    }

    /// Records the resolve of every timestamp and its copy to the staging buffer.
    pub(crate) fn resolve(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.resolve_query_set(&self.set, 0..2 * self.passes, &self.resolve, 0);
        encoder.copy_buffer_to_buffer(&self.resolve, 0, &self.staging, 0, Some(self.resolve.size()));
    }

    /// The duration of every pass of the frame last resolved, once
    /// submission `index` (the one holding the resolve) has finished.
    pub(crate) fn read(&self, ctx: &GpuContext, index: wgpu::SubmissionIndex) -> Result<Vec<Duration>, GpuError> {
        let bytes = ctx.map_read(&self.staging, index, "reading the pass timestamps")?;
        let ticks: Vec<u64> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(ticks
            .chunks_exact(2)
            .map(|t| Duration::from_nanos((t[1].saturating_sub(t[0]) as f64 * self.period).round() as u64))
            .collect())
    }
}
