//! The GPU FFTs against rustfft in f64, including non-powers of two and
//! lengths too long for one workgroup (two passes through global memory),
//! and the GPU frame's inverse 2D FFT against an f64 one.
//!
//! Bounds (measured values are printed; the f32 rounding floor is about
//! 1e-7 per stage):
//! * relative RMSE (over a line, against the f64 transform of the same f32
//!   input) below 2e-6 for one pass, below 5e-7 for the long lengths
//!   (measured: 1.3e-7 to 1.6e-7 from 2160 to 16200);
//! * max error, relative to the reference's RMS value, below 3e-6 for the
//!   long lengths (measured: below 1e-6, four to six times the RMSE).
//!
//! `frame_fft_timings` (ignored; run with `--ignored --nocapture`) prints
//! the frame FFT's wall times at the frame grids of 256- to 2048-pixel
//! images.
//!
//! The multi-pass paths are also exercised at small sizes on a device
//! created with lower limits (4 KiB of workgroup memory, so one pass holds
//! 256 points; 64 or 256 workgroups per dimension, so dispatches need 2D
//! grids).

use fvr_core::renderer::FrameGrid;
use fvr_core::ImageGeometry;
use fvr_gpu::wgpu;
use fvr_gpu::{test_context, FftWorkgroup, GpuContext, GpuError, GpuFft, GpuFrameFft, Lines};
use num_complex::Complex;
use rustfft::FftPlanner;

use crate::common;

const FFT_BOUND: f64 = 2e-6;
const LONG_RMSE_BOUND: f64 = 5e-7;
const LONG_MAX_BOUND: f64 = 3e-6;

/// Deterministic pseudo-random values in [-1, 1).
fn noise(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            ((s >> 40) as f64 / (1u64 << 23) as f64 - 1.0) as f32
        })
        .collect()
}

fn complex_noise(n: usize, seed: u64) -> Vec<Complex<f32>> {
    let re = noise(n, seed);
    let im = noise(n, seed ^ 0x5555);
    re.iter().zip(&im).map(|(&a, &b)| Complex::new(a, b)).collect()
}

fn upload(ctx: &GpuContext, values: &[Complex<f32>]) -> wgpu::Buffer {
    let flat: Vec<[f32; 2]> = values.iter().map(|c| [c.re, c.im]).collect();
    let buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("fft test data"),
        size: (flat.len() * 8) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    ctx.queue.write_buffer(&buffer, 0, bytemuck::cast_slice(&flat));
    buffer
}

fn real_buffer(ctx: &GpuContext, len: usize) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("c2r test output"),
        size: (len * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// Relative RMSE and max error (relative to the reference's RMS value).
#[derive(Debug, Clone, Copy, Default)]
struct Error {
    rmse: f64,
    max: f64,
}

impl Error {
    fn of(got: impl Iterator<Item = Complex<f64>>, want: impl Iterator<Item = Complex<f64>>) -> Self {
        let (mut num, mut den, mut max, mut count) = (0.0, 0.0, 0.0f64, 0usize);
        for (g, w) in got.zip(want) {
            num += (g - w).norm_sqr();
            den += w.norm_sqr();
            max = max.max((g - w).norm());
            count += 1;
        }
        Self {
            rmse: (num / den).sqrt(),
            max: max / (den / count as f64).sqrt(),
        }
    }

    fn worst(self, other: Self) -> Self {
        Self {
            rmse: self.rmse.max(other.rmse),
            max: self.max.max(other.max),
        }
    }
}

impl std::fmt::Display for Error {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "relative RMSE {:.2e}, max {:.2e}", self.rmse, self.max)
    }
}

fn widen(c: Complex<f32>) -> Complex<f64> {
    Complex::new(c.re as f64, c.im as f64)
}

/// A real GPU output as a complex f64, for [`Error::of`].
fn widen_real(x: f32) -> Complex<f64> {
    Complex::new(x as f64, 0.0)
}

/// A device with `storage` bytes of workgroup memory and `per_dim`
/// workgroups per dispatch dimension, the rest as the adapter has.
fn limited_context(storage: u32, per_dim: u32) -> Option<GpuContext> {
    let base = test_context()?;
    let mut limits = base.adapter.limits();
    limits.max_compute_workgroup_storage_size = storage;
    limits.max_compute_workgroups_per_dimension = per_dim;
    Some(GpuContext::from_adapter(base.instance.clone(), base.adapter.clone(), Some(limits)).expect("limited device"))
}

/// The two layouts of the frame: contiguous lines (its v pass), and lines
/// interleaved along the slow axis (its u pass).
fn layouts(n: usize, batch: usize) -> [(&'static str, Lines); 2] {
    [
        (
            "rows",
            Lines {
                batch,
                batch_stride: n,
                elem_stride: 1,
            },
        ),
        (
            "columns",
            Lines {
                batch,
                batch_stride: 1,
                elem_stride: batch,
            },
        ),
    ]
}

/// Runs `fft` in place on `lines` of random data; the error against rustfft.
fn check_complex(ctx: &GpuContext, fft: &GpuFft, inverse: bool, lines: Lines, seed: u64) -> Error {
    let n = fft.len();
    let data = complex_noise(n * lines.batch, seed);
    let buffer = upload(ctx, &data);
    let binding = fft.bind(ctx, "fft test", lines, &buffer, None).expect("bind");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        fft.encode_lines(&mut pass, &binding);
    }
    let index = ctx.queue.submit([encoder.finish()]);
    ctx.wait(Some(index), "fft test").expect("fft ran");
    let bytes = ctx.read_buffer(&buffer, buffer.size(), "fft test").expect("readback");
    let got: Vec<[f32; 2]> = bytemuck::pod_collect_to_vec(&bytes);
    let plan = if inverse {
        FftPlanner::<f64>::new().plan_fft_inverse(n)
    } else {
        FftPlanner::<f64>::new().plan_fft_forward(n)
    };
    let mut err = Error::default();
    for b in 0..lines.batch {
        let at = |i: usize| b * lines.batch_stride + i * lines.elem_stride;
        let mut want: Vec<Complex<f64>> = (0..n).map(|i| widen(data[at(i)])).collect();
        plan.process(&mut want);
        let line = (0..n).map(|i| Complex::new(got[at(i)][0] as f64, got[at(i)][1] as f64));
        err = err.worst(Error::of(line, want.into_iter()));
    }
    err
}

/// The Hermitian extension of half line `b` (element `a` at `a * batch + b`),
/// imaginary parts dropped at `a = 0` and `a = n/2`.
fn hermitian(data: &[Complex<f32>], n: usize, batch: usize, b: usize) -> Vec<Complex<f64>> {
    let mut full = vec![Complex::new(0.0, 0.0); n];
    for a in 0..=n / 2 {
        let mut v = widen(data[a * batch + b]);
        if a == 0 || a == n / 2 {
            v.im = 0.0;
        }
        full[a] = v;
        if a > 0 && a < n - a {
            full[n - a] = v.conj();
        }
    }
    full
}

/// Runs `fft`'s complex-to-real transform on `batch` random half lines
/// stored as the frame stores them; the error against rustfft.
fn check_c2r(ctx: &GpuContext, fft: &GpuFft, inverse: bool, batch: usize, seed: u64) -> Error {
    let n = fft.len();
    let half = n / 2 + 1;
    let data = complex_noise(half * batch, seed);
    let buffer = upload(ctx, &data);
    let real = real_buffer(ctx, n * batch);
    let lines = Lines {
        batch,
        batch_stride: 1,
        elem_stride: batch,
    };
    let binding = fft.bind(ctx, "c2r test", lines, &buffer, Some(&real)).expect("bind");
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_compute_pass(&Default::default());
        fft.encode_c2r(&mut pass, &binding);
    }
    ctx.queue.submit([encoder.finish()]);
    let bytes = ctx.read_buffer(&real, real.size(), "c2r test").expect("readback");
    let got: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
    let plan = if inverse {
        FftPlanner::<f64>::new().plan_fft_inverse(n)
    } else {
        FftPlanner::<f64>::new().plan_fft_forward(n)
    };
    let mut err = Error::default();
    for b in 0..batch {
        let mut full = hermitian(&data, n, batch, b);
        plan.process(&mut full);
        let line = got[b * n..(b + 1) * n].iter().copied().map(widen_real);
        err = err.worst(Error::of(line, full.into_iter()));
    }
    err
}

fn direction(inverse: bool) -> &'static str {
    if inverse {
        "inverse"
    } else {
        "forward"
    }
}

#[test]
fn batched_fft_matches_rustfft() {
    let Some(ctx) = test_context() else { return };
    let batch = 7;
    let mut worst = 0.0f64;
    for n in [64usize, 96, 100, 128, 120, 250, 270, 1080] {
        for inverse in [true, false] {
            let fft = GpuFft::new(&ctx, n, inverse).expect("fft");
            assert_eq!(fft.describe(), "one pass");
            for (name, lines) in layouts(n, batch) {
                let err = check_complex(&ctx, &fft, inverse, lines, n as u64 * 2 + inverse as u64);
                println!("n = {n:4} {} {name:7}: GPU vs rustfft (f64) {err}", direction(inverse));
                worst = worst.max(err.rmse);
            }
        }
    }
    assert!(worst < FFT_BOUND, "worst {worst:e}");
}

#[test]
fn complex_to_real_matches_rustfft() {
    let Some(ctx) = test_context() else { return };
    for n in [64usize, 96, 100, 128] {
        let fft = GpuFft::new(&ctx, n, true).expect("fft");
        let err = check_c2r(&ctx, &fft, true, 5, n as u64 + 11);
        println!("n = {n:4} complex-to-real: GPU vs rustfft (f64) {err}");
        assert!(err.rmse < FFT_BOUND, "n = {n}: {err}");
    }
}

/// Lengths past one workgroup (32 KiB holds 2048 points) on the adapter's
/// own limits: the frame grids of 2048-pixel images and beyond, with 2048
/// (one pass) as the baseline of the f32 error growth.
#[test]
fn long_lengths_match_rustfft() {
    let Some(ctx) = test_context() else { return };
    let max_single = ctx.limits().max_compute_workgroup_storage_size as usize / 16;
    let batch = 3;
    let mut table = Vec::new();
    for n in [2048usize, 2160, 2250, 4096, 4320, 6000, 8192, 16200] {
        let mut complex = Error::default();
        let mut c2r = Error::default();
        let mut paths = (String::new(), String::new());
        for inverse in [true, false] {
            let fft = GpuFft::new(&ctx, n, inverse).expect("fft");
            assert_eq!(
                fft.describe().starts_with("two passes"),
                n > max_single,
                "{n}: {}",
                fft.describe()
            );
            paths = (fft.describe().to_string(), fft.describe_c2r().to_string());
            for (name, lines) in layouts(n, batch) {
                let err = check_complex(&ctx, &fft, inverse, lines, n as u64 + inverse as u64);
                println!("n = {n:5} {} {name:7} ({}): {err}", direction(inverse), fft.describe());
                complex = complex.worst(err);
            }
            let err = check_c2r(&ctx, &fft, inverse, batch, n as u64 * 5 + inverse as u64);
            println!(
                "n = {n:5} {} c2r     ({}): {err}",
                direction(inverse),
                fft.describe_c2r()
            );
            c2r = c2r.worst(err);
        }
        table.push((n, paths, complex, c2r));
    }
    println!("f32 error growth with n (worst over direction and layout, vs rustfft f64):");
    for (n, (path, path_c2r), complex, c2r) in &table {
        println!("  n = {n:5}: complex {complex} [{path}]; c2r {c2r} [{path_c2r}]");
    }
    for (n, _, complex, c2r) in table {
        for err in [complex, c2r] {
            assert!(err.rmse < LONG_RMSE_BOUND && err.max < LONG_MAX_BOUND, "n = {n}: {err}");
        }
    }
}

/// Every path at small sizes, on a device that holds only 256 points per
/// workgroup and dispatches at most 64 workgroups per dimension.
#[test]
fn multi_pass_at_lowered_limits() {
    let Some(ctx) = limited_context(4096, 64) else { return };
    let batch = 7;
    for (n, complex_path, c2r_path) in [
        (256usize, "one pass", "one pass, packed to length 128"),
        (300, "two passes, 15 x 20", "one pass, packed to length 150"),
        (512, "two passes, 8 x 64", "one pass, packed to length 256"),
        (600, "two passes, 15 x 40", "two passes, 15 x 20 (packed)"),
        (1000, "two passes, 25 x 40", "two passes, 20 x 25 (packed)"),
        (4050, "two passes, 30 x 135", "two passes, 15 x 135 (packed)"),
    ] {
        for inverse in [true, false] {
            let fft = GpuFft::new(&ctx, n, inverse).expect("fft");
            assert_eq!(
                (fft.describe(), fft.describe_c2r()),
                (complex_path, c2r_path),
                "n = {n}"
            );
            for (name, lines) in layouts(n, batch) {
                let err = check_complex(&ctx, &fft, inverse, lines, n as u64 * 7 + inverse as u64);
                println!("n = {n:4} {} {name:7} ({complex_path}): {err}", direction(inverse));
                assert!(err.rmse < LONG_RMSE_BOUND && err.max < LONG_MAX_BOUND, "n = {n}: {err}");
            }
            let err = check_c2r(&ctx, &fft, inverse, batch, n as u64 * 3 + inverse as u64);
            println!("n = {n:4} {} c2r     ({c2r_path}): {err}", direction(inverse));
            assert!(err.rmse < LONG_RMSE_BOUND && err.max < LONG_MAX_BOUND, "n = {n}: {err}");
        }
    }
}

/// The frame's inverse 2D FFT of a random slice `[k][l]` against rustfft
/// in f64 (v inverse per column, then complex-to-real along u).
fn check_frame(ctx: &GpuContext, mu: usize, mv: usize) -> (Error, String) {
    let (err, path, _) = check_frame_with(ctx, mu, mv, FftWorkgroup::default_for(&ctx.limits())).expect("frame fft");
    (err, path)
}

/// [`check_frame`] with the FFT's workgroups given; also the real grid.
fn check_frame_with(
    ctx: &GpuContext,
    mu: usize,
    mv: usize,
    workgroup: FftWorkgroup,
) -> Result<(Error, String, Vec<f32>), GpuError> {
    let grid = FrameGrid {
        image: ImageGeometry::new(mu.min(64), mv.min(64), 1.0).expect("geometry"),
        mu,
        mv,
    };
    let ku = mu / 2 + 1;
    let slice = complex_noise(ku * mv, (mu * 31 + mv) as u64);
    let buffer = upload(ctx, &slice);
    let fft = GpuFrameFft::with_workgroup(ctx, grid, &buffer, workgroup)?;
    assert_eq!(fft.workgroup(), workgroup);
    let mut encoder = ctx.device.create_command_encoder(&Default::default());
    fft.encode(&mut encoder, None);
    ctx.queue.submit([encoder.finish()]);
    let got = fft.read_real(ctx).expect("readback");
    let wide: Vec<Complex<f64>> = slice.iter().map(|&c| widen(c)).collect();
    let want = common::inverse_2d(&wide, mu, mv)
        .into_iter()
        .map(|v| Complex::new(v, 0.0));
    let err = Error::of(got.iter().copied().map(widen_real), want);
    Ok((err, fft.describe(), got))
}

/// Every FFT workgroup setting of the sweep (`FftWorkgroup::SWEEP`: 32 to
/// 256 invocations, 512 to 2048 points) gives the frame's inverse 2D FFT:
/// against rustfft in f64 (the long-length bounds), and against the
/// default setting's grid, largest difference over its RMS value at most
/// 1e-6 (the same butterflies on the same values, only shared out among
/// other invocations and workgroups; a compiler that contracted
/// differently per pipeline could move the last bit). The grids take each
/// entry point: one pass with several lines per workgroup (120 x 100: 5
/// lines of 100 per workgroup at 512 points, 20 at 2048, and at 256
/// invocations more than a radix-5 stage's 200 items), and the two-pass
/// path on the adapter's limits (v of 2160, packed u of 4320). A setting
/// over the device's limits is refused naming the limit.
#[test]
fn every_fft_workgroup_gives_the_same_transform() {
    let Some(ctx) = test_context() else { return };
    let limits = ctx.limits();
    for (mu, mv) in [(120usize, 100usize), (40, 2160), (4320, 24)] {
        // The default first, and it must run: the others are held to its
        // grid.
        let settings = std::iter::once(FftWorkgroup::DEFAULT)
            .chain(FftWorkgroup::SWEEP.into_iter().filter(|&w| w != FftWorkgroup::DEFAULT));
        let mut default: Option<Vec<f32>> = None;
        for workgroup in settings {
            let (err, path, got) = match check_frame_with(&ctx, mu, mv, workgroup) {
                Ok(r) => r,
                Err(e) => {
                    assert!(
                        workgroup != FftWorkgroup::DEFAULT,
                        "{mu}x{mv}: the default {workgroup} was refused: {e}"
                    );
                    assert!(workgroup.check(&limits).is_err(), "{workgroup}: {e}");
                    println!("{mu}x{mv}, workgroup {workgroup}: over this device's limits ({e})");
                    continue;
                }
            };
            let reference = default.get_or_insert_with(|| got.clone());
            // Largest difference over the reference's RMS value.
            let apart = Error::of(
                got.iter().copied().map(widen_real),
                reference.iter().copied().map(widen_real),
            )
            .max;
            println!(
                "{mu}x{mv}, workgroup {workgroup} ({path}): GPU vs rustfft (f64) {err}; {apart:.1e} of the RMS \
                 from {} (bound 1e-6)",
                FftWorkgroup::DEFAULT
            );
            assert!(
                err.rmse < LONG_RMSE_BOUND && err.max < LONG_MAX_BOUND,
                "{mu}x{mv}, {workgroup}: {err}"
            );
            assert!(apart <= 1e-6, "{mu}x{mv}, {workgroup}: {apart:e} from the default");
        }
    }
    let slice = upload(&ctx, &vec![Complex::new(0.0, 0.0); 61 * 96]);
    let grid = FrameGrid {
        image: ImageGeometry::new(64, 64, 1.0).expect("geometry"),
        mu: 120,
        mv: 96,
    };
    for (over, limit) in [
        (
            FftWorkgroup {
                threads: limits.max_compute_invocations_per_workgroup + 1,
                points: 1024,
            },
            "max_compute_invocations_per_workgroup",
        ),
        (
            FftWorkgroup {
                threads: 64,
                points: limits.max_compute_workgroup_storage_size / 16 + 1,
            },
            "max_compute_workgroup_storage_size",
        ),
    ] {
        let err = GpuFrameFft::with_workgroup(&ctx, grid, &slice, over).expect_err("over a limit");
        println!("refused: {err}");
        assert!(
            matches!(err, GpuError::ExceedsLimit { limit_name, .. } if limit_name == limit || limit_name == "max_compute_workgroup_size_x"),
            "{err}"
        );
    }
}

/// Frame grids with sides past one workgroup: at lowered limits (both
/// sides in two passes, 2D dispatch grids), and on the adapter's own
/// limits with one side of a 2048-pixel image's grid (2160, 2250) or a
/// 4096-pixel one's (4320).
#[test]
fn frame_fft_with_long_sides() {
    let Some(small) = limited_context(4096, 256) else {
        return;
    };
    let Some(ctx) = test_context() else { return };
    for (name, ctx, mu, mv) in [
        ("4 KiB, 256 per dim", &small, 600, 540),
        ("4 KiB, 256 per dim", &small, 500, 256),
        ("adapter", &ctx, 2250, 40),
        ("adapter", &ctx, 40, 2160),
        ("adapter", &ctx, 4320, 24),
    ] {
        let (err, path) = check_frame(ctx, mu, mv);
        println!("frame {mu}x{mv} ({name} limits; {path}): GPU vs rustfft (f64) {err}");
        assert!(
            err.rmse < LONG_RMSE_BOUND && err.max < LONG_MAX_BOUND,
            "{mu}x{mv}: {err}"
        );
    }
}

#[test]
fn unsupported_lengths_are_refused() {
    let Some(ctx) = test_context() else { return };
    let err = GpuFft::new(&ctx, 98, true).expect_err("98 = 2 7 7");
    println!("{err}");
    for ctx in [ctx, limited_context(4096, 64).expect("limited")] {
        // Past two passes: the smallest power of two over (one workgroup)^2.
        let max = ctx.limits().max_compute_workgroup_storage_size as usize / 16;
        let too_long = (1..)
            .map(|p| 1usize << p)
            .find(|&n| n > max * max)
            .expect("a power of two");
        let err = GpuFft::new(&ctx, too_long, true).expect_err("over two passes");
        println!("{err}");
        assert!(matches!(err, GpuError::ExceedsLimit { .. }));
        assert!(GpuFft::new(&ctx, too_long / 2, true).is_ok());
    }
    // 100 lines of 300 (15 x 20, 10 and 5 subsequences per workgroup) need
    // 100 x 2 and 100 x 3 workgroups, over 16 x 16.
    let ctx = limited_context(4096, 16).expect("limited");
    let fft = GpuFft::new(&ctx, 300, true).expect("fft");
    let buffer = upload(&ctx, &vec![Complex::new(0.0, 0.0); 100 * 300]);
    let lines = Lines {
        batch: 100,
        batch_stride: 300,
        elem_stride: 1,
    };
    let err = fft
        .bind(&ctx, "too many lines", lines, &buffer, None)
        .expect_err("grid");
    println!("{err}");
    assert!(matches!(err, GpuError::ExceedsLimit { .. }));
}

/// Median, min and max wall time in ms of `runs` runs of `encode` (encode,
/// submit, wait) after a warm-up, with `data` restored to `values` (untimed)
/// before each run.
fn time_runs(
    ctx: &GpuContext,
    runs: usize,
    data: &wgpu::Buffer,
    values: &[Complex<f32>],
    encode: impl Fn(&mut wgpu::CommandEncoder),
) -> [f64; 3] {
    let flat: Vec<[f32; 2]> = values.iter().map(|c| [c.re, c.im]).collect();
    let mut times = Vec::with_capacity(runs);
    for run in 0..=runs {
        ctx.queue.write_buffer(data, 0, bytemuck::cast_slice(&flat));
        let index = ctx.queue.submit([]);
        ctx.wait(Some(index), "timing upload").expect("uploaded");
        let start = std::time::Instant::now();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        encode(&mut encoder);
        let index = ctx.queue.submit([encoder.finish()]);
        ctx.wait(Some(index), "timing").expect("ran");
        if run > 0 {
            times.push(start.elapsed().as_secs_f64() * 1e3);
        }
    }
    times.sort_by(f64::total_cmp);
    [times[runs / 2], times[0], times[runs - 1]]
}

/// Wall time of the frame's inverse 2D FFT (encode, submit, wait; median of
/// several runs after a warm-up) at the frame grids of 256- to 2048-pixel
/// images, and of its v and u passes alone. Prints, asserts nothing
/// (software adapters are slow and noisy); `FVR_FFT_RUNS` sets the runs.
#[test]
#[ignore = "timing only: cargo test -p fvr-gpu --test fft -- --ignored --nocapture"]
fn frame_fft_timings() {
    let Some(ctx) = test_context() else { return };
    let runs: usize = std::env::var("FVR_FFT_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(7);
    let ms = |[median, min, max]: [f64; 3]| format!("{median:7.2} ms ({min:.2} to {max:.2})");
    for side in [270usize, 540, 1080, 2160] {
        let grid = FrameGrid {
            image: ImageGeometry::new(side.min(64), side.min(64), 1.0).expect("geometry"),
            mu: side,
            mv: side,
        };
        let ku = side / 2 + 1;
        let slice = complex_noise(ku * side, side as u64);
        let buffer = upload(&ctx, &slice);
        let frame = GpuFrameFft::new(&ctx, grid, &buffer).expect("frame fft");
        let both = time_runs(&ctx, runs, &buffer, &slice, |encoder| frame.encode(encoder, None));
        let fft = GpuFft::new(&ctx, side, true).expect("fft");
        let v_lines = Lines {
            batch: ku,
            batch_stride: side,
            elem_stride: 1,
        };
        let bind_v = fft.bind(&ctx, "timing v", v_lines, &buffer, None).expect("bind v");
        let real = real_buffer(&ctx, side * side);
        let u_lines = Lines {
            batch: side,
            batch_stride: 1,
            elem_stride: side,
        };
        let bind_u = fft
            .bind(&ctx, "timing u", u_lines, &buffer, Some(&real))
            .expect("bind u");
        let pass = |encoder: &mut wgpu::CommandEncoder, c2r: bool| {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            if c2r {
                fft.encode_c2r(&mut pass, &bind_u);
            } else {
                fft.encode_lines(&mut pass, &bind_v);
            }
        };
        let v = time_runs(&ctx, runs, &buffer, &slice, |encoder| pass(encoder, false));
        let u = time_runs(&ctx, runs, &buffer, &slice, |encoder| pass(encoder, true));
        println!(
            "frame {side:4}x{side:<4}: {} | v {} | u {} [{}]",
            ms(both),
            ms(v),
            ms(u),
            frame.describe()
        );
    }
}
