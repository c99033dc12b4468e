//! SIMD levels of the frame's inner loops, chosen at run time.
//!
//! The build targets baseline x86-64; the slice's stencil sums run with
//! AVX2 and FMA, or AVX-512, where the CPU has them, and with NEON on
//! aarch64 (which every aarch64 CPU has). [`pulp`] detects the CPU and
//! compiles the loops once per level behind a safe token, so the project
//! has no `unsafe` of its own. Other CPUs (and `f64` spectra) run the
//! portable loops, which LLVM vectorises for the baseline.
//!
//! The levels agree to `f32` rounding: the vector loops add the same
//! products in a different order and fuse multiply and add.

use std::fmt;
use std::str::FromStr;

/// An instruction-set level of the frame's inner loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum SimdLevel {
    /// The portable loops (baseline instructions).
    Portable,
    /// 128-bit NEON with fused multiply-add (aarch64).
    Neon,
    /// 256-bit AVX2 with fused multiply-add (x86-64-v3).
    Avx2,
    /// 512-bit AVX-512 (x86-64-v4).
    Avx512,
}

/// The environment variable that caps the level [`SimdLevel::detect`]
/// picks (`portable`, `neon`, `avx2` or `avx512`), to compare levels or to
/// rule a faulty one out.
pub const SIMD_ENV: &str = "FVR_SIMD";

impl SimdLevel {
    /// Every level, lowest (narrowest) first.
    pub const ALL: [SimdLevel; 4] = [SimdLevel::Portable, SimdLevel::Neon, SimdLevel::Avx2, SimdLevel::Avx512];

    /// Whether this CPU runs the level.
    pub fn is_available(self) -> bool {
        match self {
            SimdLevel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => pulp::x86::V3::is_available(),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => pulp::x86::V4::is_available(),
            #[cfg(target_arch = "aarch64")]
            SimdLevel::Neon => pulp::aarch64::Neon::is_available(),
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }

    /// The levels this CPU runs, lowest first.
    pub fn available() -> Vec<SimdLevel> {
        Self::ALL.into_iter().filter(|l| l.is_available()).collect()
    }

    /// The highest level this CPU runs, capped by [`SIMD_ENV`] when that
    /// names a level: the highest this CPU runs at or below it in
    /// [`SimdLevel::ALL`]'s order (an unknown name is ignored: the frame is
    /// the same at every level, only slower or faster).
    pub fn detect() -> SimdLevel {
        let cap = std::env::var(SIMD_ENV).ok().and_then(|s| s.parse::<SimdLevel>().ok());
        Self::highest(&Self::available(), cap)
    }

    /// The highest of `available` at or below `cap` (all of them without
    /// one), else the portable level.
    fn highest(available: &[SimdLevel], cap: Option<SimdLevel>) -> SimdLevel {
        available
            .iter()
            .copied()
            .filter(|&l| cap.is_none_or(|cap| l <= cap))
            .max()
            .unwrap_or(SimdLevel::Portable)
    }

    /// `f32` lanes per vector.
    pub fn f32_lanes(self) -> usize {
        match self {
            SimdLevel::Portable => 1,
            SimdLevel::Neon => 4,
            SimdLevel::Avx2 => 8,
            SimdLevel::Avx512 => 16,
        }
    }

    /// The name reports and [`SIMD_ENV`] use.
    pub fn name(self) -> &'static str {
        match self {
            SimdLevel::Portable => "portable",
            SimdLevel::Neon => "neon",
            SimdLevel::Avx2 => "avx2",
            SimdLevel::Avx512 => "avx512",
        }
    }
}

impl fmt::Display for SimdLevel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self {
            SimdLevel::Portable => "portable (baseline)",
            SimdLevel::Neon => "neon (NEON + FMA, 4 x f32)",
            SimdLevel::Avx2 => "avx2 (AVX2 + FMA, 8 x f32)",
            SimdLevel::Avx512 => "avx512 (AVX-512, 16 x f32)",
        };
        f.write_str(what)
    }
}

impl FromStr for SimdLevel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "portable" | "scalar" | "baseline" => Ok(SimdLevel::Portable),
            "neon" | "asimd" => Ok(SimdLevel::Neon),
            "avx2" | "v3" => Ok(SimdLevel::Avx2),
            "avx512" | "avx-512" | "v4" => Ok(SimdLevel::Avx512),
            other => Err(format!(
                "unknown SIMD level '{other}': use portable, neon, avx2 or avx512"
            )),
        }
    }
}

/// A level's token: proof that the CPU runs it, which the vector loops
/// are compiled against (public only for [`crate::Real::slice_simd`]).
#[doc(hidden)]
#[derive(Debug, Clone, Copy)]
pub enum Token {
    /// The portable loops.
    Portable,
    /// AVX2 + FMA.
    #[cfg(target_arch = "x86_64")]
    Avx2(pulp::x86::V3),
    /// AVX-512.
    #[cfg(target_arch = "x86_64")]
    Avx512(pulp::x86::V4),
    /// NEON.
    #[cfg(target_arch = "aarch64")]
    Neon(pulp::aarch64::Neon),
}

impl Token {
    /// The token of `level`, or `None` where the CPU lacks it.
    pub(crate) fn new(level: SimdLevel) -> Option<Token> {
        match level {
            SimdLevel::Portable => Some(Token::Portable),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2 => pulp::x86::V3::try_new().map(Token::Avx2),
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => pulp::x86::V4::try_new().map(Token::Avx512),
            #[cfg(target_arch = "aarch64")]
            SimdLevel::Neon => pulp::aarch64::Neon::try_new().map(Token::Neon),
            #[allow(unreachable_patterns)]
            _ => None,
        }
    }

    pub(crate) fn level(self) -> SimdLevel {
        match self {
            Token::Portable => SimdLevel::Portable,
            #[cfg(target_arch = "x86_64")]
            Token::Avx2(_) => SimdLevel::Avx2,
            #[cfg(target_arch = "x86_64")]
            Token::Avx512(_) => SimdLevel::Avx512,
            #[cfg(target_arch = "aarch64")]
            Token::Neon(_) => SimdLevel::Neon,
        }
    }
}

/// A hint to start loading a cache line before it is read: x86's
/// `prefetcht0`, through pulp's safe SSE token, so the project needs no
/// `unsafe` for it (pulp has no NEON prefetch: on aarch64 the hint is
/// nothing). It never faults and changes no value, so any address may be
/// hinted.
#[derive(Clone, Copy, Debug)]
pub(crate) struct CacheHint {
    #[cfg(target_arch = "x86_64")]
    sse: pulp::core_arch::x86::Sse,
}

impl CacheHint {
    /// Whether the hint does anything on this target.
    pub(crate) const HINTS: bool = cfg!(target_arch = "x86_64");

    /// The hint of this CPU (SSE is part of baseline x86-64).
    pub(crate) fn new() -> Self {
        Self {
            #[cfg(target_arch = "x86_64")]
            sse: pulp::core_arch::x86::Sse::try_new().expect("SSE is baseline x86-64"),
        }
    }

    /// Starts loading the line that holds `data[at]` into every cache level.
    #[inline(always)]
    pub(crate) fn touch(self, data: &[f32], at: usize) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::_MM_HINT_T0;
            self.sse
                ._mm_prefetch::<_MM_HINT_T0>(data.as_ptr().wrapping_add(at).cast());
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (data, at);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_portable_is_always_there() {
        for l in SimdLevel::ALL {
            assert_eq!(l.name().parse::<SimdLevel>().unwrap(), l);
        }
        assert!(SimdLevel::available().contains(&SimdLevel::Portable));
        assert!("sse9".parse::<SimdLevel>().unwrap_err().contains("sse9"));
        for l in SimdLevel::available() {
            assert_eq!(Token::new(l).map(Token::level), Some(l));
        }
    }

    #[test]
    fn a_cap_picks_the_highest_level_at_or_below_it() {
        use SimdLevel::*;
        let x86 = [Portable, Avx2, Avx512];
        let arm = [Portable, Neon];
        assert_eq!(SimdLevel::highest(&x86, None), Avx512);
        assert_eq!(SimdLevel::highest(&x86, Some(Avx2)), Avx2);
        assert_eq!(SimdLevel::highest(&x86, Some(Portable)), Portable);
        // A level of the other architecture caps at what lies below it.
        assert_eq!(SimdLevel::highest(&x86, Some(Neon)), Portable);
        assert_eq!(SimdLevel::highest(&arm, None), Neon);
        assert_eq!(SimdLevel::highest(&arm, Some(Avx512)), Neon);
        assert_eq!(SimdLevel::highest(&arm, Some(Portable)), Portable);
        assert_eq!(SimdLevel::highest(&[Portable, Avx2], Some(Avx512)), Avx2);
    }
}
