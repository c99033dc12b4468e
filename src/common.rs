//! Small helpers the library and every command of the binary share: sizes
//! and durations in words, the median, the progress bar on stderr, the
//! machine in words, and writing a file whole or not at all.

use std::io::Write as _;
use std::path::Path;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

use crate::{Error, Result};

/// A duration in the unit that reads best (`us`, `ms`, `s`).
pub fn ms(d: Duration) -> String {
    let s = d.as_secs_f64();
    if s >= 10.0 {
        format!("{s:.1} s")
    } else if s >= 1.0 {
        format!("{s:.2} s")
    } else if s >= 1e-3 {
        format!("{:.1} ms", s * 1e3)
    } else {
        format!("{:.0} us", s * 1e6)
    }
}

/// Bytes in MiB, one decimal.
pub fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}

/// Bytes in the largest binary unit that keeps a whole number in front
/// (`1.9 GiB`, `512 bytes`), for sizes a person reads.
pub fn size(bytes: u64) -> String {
    const UNITS: [(&str, u32); 4] = [("TiB", 40), ("GiB", 30), ("MiB", 20), ("KiB", 10)];
    for (unit, shift) in UNITS {
        if bytes >= 1 << shift {
            return format!("{:.1} {unit}", bytes as f64 / (1u64 << shift) as f64);
        }
    }
    format!("{bytes} byte{}", if bytes == 1 { "" } else { "s" })
}

/// The median of `times` (the mean of the middle two for even counts;
/// zero for none).
pub fn median(times: &[Duration]) -> Duration {
    let mut v = times.to_vec();
    v.sort();
    let mid = v.len() / 2;
    match v.len() {
        0 => Duration::ZERO,
        n if n % 2 == 0 => (v[mid - 1] + v[mid]) / 2,
        _ => v[mid],
    }
}

/// A progress bar on stderr whose line starts with `label`, drawn only
/// when stderr is a terminal; positions are fractions via [`set_fraction`].
pub fn progress_bar(label: &str) -> ProgressBar {
    let bar = ProgressBar::new(1000);
    let style = ProgressStyle::with_template("{prefix} {bar:40} {percent:>3}% {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    bar
}

/// Moves `bar` to `fraction` of its length.
pub fn set_fraction(bar: &ProgressBar, fraction: f64) {
    bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
}

/// A [`fvr_core::pipeline::Fvr::prepare`] progress callback that drives `bar`.
pub fn prepare_progress(bar: &ProgressBar) -> impl FnMut(fvr_core::pipeline::Progress) + '_ {
    let mut last = None;
    move |p| {
        if last != Some(p.step) {
            bar.set_message(p.step.to_string());
            last = Some(p.step);
        }
        set_fraction(bar, p.fraction);
    }
}

/// Writes `bytes` to `path` through a hidden temporary file in the same
/// directory, synced and renamed over it: a reader sees the old file or
/// the new one, never half of it, and a failed write leaves no debris.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| Error::io(path, "cannot write", e))
}

/// The memory the kernel says is available for new allocations without
/// swapping (`MemAvailable` of `/proc/meminfo`), in bytes; `None` where it
/// cannot be read.
pub fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib = info.lines().find_map(|l| l.strip_prefix("MemAvailable:"))?;
    kib.trim()
        .trim_end_matches("kB")
        .trim()
        .parse::<u64>()
        .ok()
        .map(|k| k * 1024)
}

/// Half of [`available_memory`], 8 GiB where it cannot be read: the
/// benchmarks' budget for one spectrum, which leaves room for the rest of
/// the process and no swapping.
pub fn half_available_memory() -> u64 {
    available_memory().map_or(8 << 30, |b| b / 2)
}

/// The machine measurements were taken on.
#[derive(Debug, Clone, PartialEq)]
pub struct Machine {
    /// The CPU model (`/proc/cpuinfo`'s model name).
    pub cpu: String,
    /// Logical cores.
    pub logical_cores: usize,
    /// The CPU renderer's threads.
    pub rayon_threads: usize,
    /// The SIMD level the CPU frames run at.
    pub simd: fvr_core::simd::SimdLevel,
}

impl Machine {
    /// This machine.
    pub fn here() -> Self {
        let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
        let cpu = info
            .lines()
            .find_map(|l| {
                let (k, v) = l.split_once(':')?;
                (k.trim() == "model name").then(|| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown CPU".to_string());
        let logical = info.lines().filter(|l| l.starts_with("processor")).count();
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self {
            cpu,
            logical_cores: if logical > 0 { logical } else { threads },
            rayon_threads: rayon::current_num_threads(),
            simd: fvr_core::simd::SimdLevel::detect(),
        }
    }

    /// One line: model, cores, threads.
    pub fn describe(&self) -> String {
        let s = |n: usize| if n == 1 { "" } else { "s" };
        format!(
            "{}, {} logical core{} ({} rayon thread{}, SIMD {})",
            self.cpu,
            self.logical_cores,
            s(self.logical_cores),
            self.rayon_threads,
            s(self.rayon_threads),
            self.simd.name()
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_even_and_odd_counts() {
        let d = Duration::from_millis;
        assert_eq!(median(&[d(3), d(1), d(2)]), d(2));
        assert_eq!(median(&[d(4), d(1), d(2), d(3)]), Duration::from_micros(2500));
        assert_eq!(median(&[]), Duration::ZERO);
    }

    #[test]
    fn an_atomic_write_replaces_the_file_whole_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("fvr-common-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("out.txt");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no temporary left");
        let missing = dir.join("no-such-dir").join("x.txt");
        let e = write_atomic(&missing, b"x").unwrap_err().to_string();
        assert!(e.contains("x.txt") && e.contains("cannot write"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn durations_read_in_their_unit() {
        assert_eq!(ms(Duration::from_micros(250)), "250 us");
        assert_eq!(ms(Duration::from_millis(12)), "12.0 ms");
        assert_eq!(ms(Duration::from_millis(2500)), "2.50 s");
        assert_eq!(ms(Duration::from_secs(12)), "12.0 s");
        assert_eq!(mib(3 << 19), "1.5 MiB");
    }
}
