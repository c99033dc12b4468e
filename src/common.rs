//! Small helpers every command shares: sizes and durations in words, the
//! median, and the progress bar on stderr.

use std::time::Duration;

use indicatif::{ProgressBar, ProgressStyle};

/// A duration in the unit that reads best (`us`, `ms`, `s`).
pub(crate) fn ms(d: Duration) -> String {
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
pub(crate) fn mib(bytes: u64) -> String {
    format!("{:.1} MiB", bytes as f64 / (1u64 << 20) as f64)
}

/// The median of `values` (the lower one for even counts; the default for none).
pub(crate) fn median<T: Ord + Copy + Default>(values: &[T]) -> T {
    let mut v = values.to_vec();
    v.sort();
    v.get(v.len().saturating_sub(1) / 2).copied().unwrap_or_default()
}

/// A progress bar on stderr whose line starts with `label`, drawn only
/// when stderr is a terminal; positions are fractions via [`set_fraction`].
pub(crate) fn progress_bar(label: &str) -> ProgressBar {
    let bar = ProgressBar::new(1000);
    let style = ProgressStyle::with_template("{prefix} {bar:40} {percent:>3}% {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_prefix(label.to_string());
    bar
}

/// Moves `bar` to `fraction` of its length.
pub(crate) fn set_fraction(bar: &ProgressBar, fraction: f64) {
    bar.set_position((fraction.clamp(0.0, 1.0) * 1000.0) as u64);
}

/// A [`fvr_core::pipeline::Fvr::prepare`] progress callback that drives `bar`.
pub(crate) fn prepare_progress(bar: &ProgressBar) -> impl FnMut(fvr_core::pipeline::Progress) + '_ {
    let mut last = None;
    move |p| {
        if last != Some(p.step) {
            bar.set_message(p.step.to_string());
            last = Some(p.step);
        }
        set_fraction(bar, p.fraction);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_even_and_odd_counts() {
        assert_eq!(median(&[3, 1, 2]), 2);
        assert_eq!(median(&[4, 1, 3, 2]), 2);
        assert_eq!(median::<u32>(&[]), 0);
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
