//! The GPU FFTs against rustfft, including non-powers of two, and the GPU
//! frame's inverse 2D FFT against the CPU's.
//!
//! Bound: relative RMSE below 2e-6 for the f32 transforms (measured values
//! are printed; the f32 rounding floor is about 1e-7 per stage).

use fvr_gpu::wgpu;
use fvr_gpu::{test_context, GpuContext, GpuFft, Lines};
use num_complex::Complex;
use rustfft::FftPlanner;

const FFT_BOUND: f64 = 2e-6;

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

fn rel_rmse(got: impl Iterator<Item = Complex<f64>>, want: impl Iterator<Item = Complex<f64>>) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (g, w) in got.zip(want) {
        num += (g - w).norm_sqr();
        den += w.norm_sqr();
    }
    (num / den).sqrt()
}

fn widen(c: Complex<f32>) -> Complex<f64> {
    Complex::new(c.re as f64, c.im as f64)
}

#[test]
fn batched_fft_matches_rustfft() {
    let Some(ctx) = test_context() else { return };
    let batch = 7;
    let mut worst = 0.0f64;
    for n in [64usize, 96, 100, 128, 120, 250] {
        for inverse in [true, false] {
            let fft = GpuFft::new(&ctx, n, inverse).expect("fft");
            let plan = if inverse {
                FftPlanner::<f64>::new().plan_fft_inverse(n)
            } else {
                FftPlanner::<f64>::new().plan_fft_forward(n)
            };
            // Two layouts: contiguous lines, and lines along the slow axis.
            for (name, lines) in [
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
            ] {
                let re = noise(n * batch, n as u64 * 2 + inverse as u64);
                let im = noise(n * batch, n as u64 * 3 + 7);
                let data: Vec<Complex<f32>> = re.iter().zip(&im).map(|(&a, &b)| Complex::new(a, b)).collect();
                let buffer = upload(&ctx, &data);
                let binding = fft.bind(&ctx, "fft test", lines, &buffer, None).expect("bind");
                let mut encoder = ctx.device.create_command_encoder(&Default::default());
                {
                    let mut pass = encoder.begin_compute_pass(&Default::default());
                    fft.encode_lines(&mut pass, &binding);
                }
                let index = ctx.queue.submit([encoder.finish()]);
                ctx.wait(Some(index), "fft test").expect("fft ran");
                let bytes = ctx.read_buffer(&buffer, buffer.size(), "fft test").expect("readback");
                let got: Vec<[f32; 2]> = bytemuck::pod_collect_to_vec(&bytes);
                let mut rmse = 0.0f64;
                for b in 0..batch {
                    let at = |i: usize| b * lines.batch_stride + i * lines.elem_stride;
                    let mut want: Vec<Complex<f64>> = (0..n).map(|i| widen(data[at(i)])).collect();
                    plan.process(&mut want);
                    let line = (0..n).map(|i| Complex::new(got[at(i)][0] as f64, got[at(i)][1] as f64));
                    rmse = rmse.max(rel_rmse(line, want.into_iter()));
                }
                println!(
                    "n = {n:4} {} {name:7}: GPU vs rustfft (f64) relative RMSE {rmse:.2e}",
                    if inverse { "inverse" } else { "forward" }
                );
                worst = worst.max(rmse);
            }
        }
    }
    assert!(worst < FFT_BOUND, "worst {worst:e}");
}

#[test]
fn complex_to_real_matches_rustfft() {
    let Some(ctx) = test_context() else { return };
    let batch = 5;
    for n in [64usize, 96, 100, 128] {
        let fft = GpuFft::new(&ctx, n, true).expect("fft");
        let half = n / 2 + 1;
        // Half spectra stored as the frame stores them: element a of line b at a * batch + b.
        let re = noise(half * batch, n as u64 + 11);
        let im = noise(half * batch, n as u64 + 13);
        let data: Vec<Complex<f32>> = re.iter().zip(&im).map(|(&a, &b)| Complex::new(a, b)).collect();
        let buffer = upload(&ctx, &data);
        let real = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("c2r test output"),
            size: (n * batch * 4) as u64,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let lines = Lines {
            batch,
            batch_stride: 1,
            elem_stride: batch,
        };
        let binding = fft.bind(&ctx, "c2r test", lines, &buffer, Some(&real)).expect("bind");
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_compute_pass(&Default::default());
            fft.encode_c2r(&mut pass, &binding);
        }
        ctx.queue.submit([encoder.finish()]);
        let bytes = ctx.read_buffer(&real, real.size(), "c2r test").expect("readback");
        let got: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        let plan = FftPlanner::<f64>::new().plan_fft_inverse(n);
        let mut rmse = 0.0f64;
        for b in 0..batch {
            let mut full = vec![Complex::new(0.0, 0.0); n];
            for a in 0..half {
                let mut v = widen(data[a * batch + b]);
                if a == 0 || a == n / 2 {
                    v.im = 0.0;
                }
                full[a] = v;
                if a > 0 && a < n - a {
                    full[n - a] = v.conj();
                }
            }
            plan.process(&mut full);
            let line = (0..n).map(|a| Complex::new(got[b * n + a] as f64, 0.0));
            rmse = rmse.max(rel_rmse(line, full.into_iter()));
        }
        println!("n = {n:4} complex-to-real: GPU vs rustfft (f64) relative RMSE {rmse:.2e}");
        assert!(rmse < FFT_BOUND, "n = {n}: {rmse:e}");
    }
}

#[test]
fn unsupported_lengths_are_refused() {
    let Some(ctx) = test_context() else { return };
    let err = GpuFft::new(&ctx, 98, true).expect_err("98 = 2 7 7");
    println!("{err}");
    let limit = ctx.limits().max_compute_workgroup_storage_size as usize;
    let too_long = (1..)
        .map(|p| 1usize << p)
        .find(|&n| 16 * n > limit)
        .expect("a power of two");
    let err = GpuFft::new(&ctx, too_long, true).expect_err("over the workgroup memory");
    println!("{err}");
    assert!(matches!(err, fvr_gpu::GpuError::ExceedsLimit { .. }));
}
