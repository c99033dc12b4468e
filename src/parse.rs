//! Parsers for the command line's compound values ("X,Y,Z", "WxH", ...).
//!
//! Each returns a message that says what was expected; clap prefixes it with
//! the flag and the value, e.g.
//! `invalid value '1,2' for '--view <X,Y,Z>': expected three comma-separated numbers X,Y,Z`.

use fvr::Diffuse;
use fvr_core::geometry::MAX_IMAGE_SIDE;
use fvr_core::io::BitDepth;
use fvr_core::raycast::RayCaster;
use fvr_core::shading::Light;
use fvr_core::DVec3;

/// Splits on commas and parses every part as a finite number.
fn numbers(s: &str, what: &str) -> Result<Vec<f64>, String> {
    s.split(',')
        .map(|part| {
            let part = part.trim();
            let v: f64 = part
                .parse()
                .map_err(|_| format!("'{part}' is not a number (expected {what})"))?;
            if v.is_finite() {
                Ok(v)
            } else {
                Err(format!("'{part}' is not a finite number (expected {what})"))
            }
        })
        .collect()
}

/// `X,Y,Z`: three finite numbers.
pub fn vec3(s: &str) -> Result<[f64; 3], String> {
    const WHAT: &str = "three comma-separated numbers X,Y,Z";
    if s.split(',').count() != 3 {
        return Err(format!("expected {WHAT}"));
    }
    let v = numbers(s, WHAT)?;
    Ok([v[0], v[1], v[2]])
}

/// `S` or `SX,SY,SZ`: voxel spacing, positive and finite.
pub fn spacing(s: &str) -> Result<[f64; 3], String> {
    const WHAT: &str = "one positive number S or three SX,SY,SZ";
    let v = numbers(s, WHAT)?;
    let v = match *v.as_slice() {
        [s] => [s; 3],
        [x, y, z] => [x, y, z],
        _ => return Err(format!("expected {WHAT}")),
    };
    if v.iter().any(|&x| x <= 0.0) {
        return Err(format!("every spacing must be positive (expected {WHAT})"));
    }
    Ok(v)
}

/// `LO,HI`: a display window, finite with `LO < HI`.
pub fn window(s: &str) -> Result<(f32, f32), String> {
    const WHAT: &str = "two comma-separated numbers LO,HI";
    if s.split(',').count() != 2 {
        return Err(format!("expected {WHAT}"));
    }
    let v = numbers(s, WHAT)?;
    let (lo, hi) = (v[0] as f32, v[1] as f32);
    if !(lo.is_finite() && hi.is_finite()) {
        return Err("the window must fit in 32-bit floats".into());
    }
    if lo >= hi {
        return Err(format!("LO must be below HI (got {lo} and {hi})"));
    }
    Ok((lo, hi))
}

/// Splits `AxBxC` on `x` (or `X`) into positive integers.
fn sides(s: &str, what: &str) -> Result<Vec<usize>, String> {
    s.split(['x', 'X'])
        .map(|part| {
            let part = part.trim();
            match part.parse::<usize>() {
                Ok(0) => Err(format!("sides must be at least 1 (expected {what})")),
                Ok(n) => Ok(n),
                Err(_) => Err(format!("'{part}' is not a positive integer (expected {what})")),
            }
        })
        .collect()
}

/// `W` or `WxH`: an image size, each side 1..=MAX_IMAGE_SIDE.
pub fn image_size(s: &str) -> Result<(usize, usize), String> {
    let what = "W or WxH, e.g. 512 or 640x480";
    let v = sides(s, what)?;
    let (w, h) = match *v.as_slice() {
        [n] => (n, n),
        [w, h] => (w, h),
        _ => return Err(format!("expected {what}")),
    };
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(format!("each side must be at most {MAX_IMAGE_SIDE}"));
    }
    Ok((w, h))
}

/// `N` or `NXxNYxNZ`: volume dimensions.
pub fn dims(s: &str) -> Result<[usize; 3], String> {
    let what = "N or NXxNYxNZ, e.g. 128 or 181x217x181";
    let v = sides(s, what)?;
    match *v.as_slice() {
        [n] => Ok([n; 3]),
        [x, y, z] => Ok([x, y, z]),
        _ => Err(format!("expected {what}")),
    }
}

/// `8` or `16`.
pub fn bit_depth(s: &str) -> Result<BitDepth, String> {
    match s.trim() {
        "8" => Ok(BitDepth::Eight),
        "16" => Ok(BitDepth::Sixteen),
        _ => Err("expected 8 or 16".into()),
    }
}

/// A positive finite number.
pub fn positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err("expected a positive finite number".into()),
        Err(_) => Err("not a number (expected a positive finite number)".into()),
    }
}

/// A ray-caster step in voxels, at least [`RayCaster::MIN_STEP`].
pub fn step(s: &str) -> Result<f64, String> {
    let v = positive(s)?;
    if v < RayCaster::MIN_STEP {
        return Err(format!("the step must be at least {} voxels", RayCaster::MIN_STEP));
    }
    Ok(v)
}

/// A number (range checks are the planner's).
pub fn number(s: &str) -> Result<f64, String> {
    s.trim().parse::<f64>().map_err(|_| "not a number".to_string())
}

/// `X,Y,Z[:I]`: a light towards `(X, Y, Z)` (non-zero, finite) of intensity
/// `I` (finite, >= 0; default 1).
pub fn light(s: &str) -> Result<Light, String> {
    let (dir, intensity) = match s.split_once(':') {
        Some((d, i)) => {
            let i = i.trim();
            let v: f64 = i
                .parse()
                .map_err(|_| format!("intensity '{i}' is not a number (expected X,Y,Z[:INTENSITY])"))?;
            (d, v)
        }
        None => (s, 1.0),
    };
    let d = vec3(dir)?;
    Light::new(DVec3::from_array(d), intensity).map_err(|e| e.to_string())
}

/// A byte count: an integer with an optional binary suffix `K`, `M`, `G`,
/// `T` (also `KiB`, `MB`, ...: all powers of 1024).
pub fn bytes(s: &str) -> Result<u64, String> {
    const WHAT: &str = "expected a byte count such as 1000000, 512M or 2G";
    let t = s.trim();
    let digits = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (num, suffix) = t.split_at(digits);
    let n: u64 = num.parse().map_err(|_| WHAT.to_string())?;
    let unit = match suffix.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1u64,
        "k" | "kb" | "kib" => 1 << 10,
        "m" | "mb" | "mib" => 1 << 20,
        "g" | "gb" | "gib" => 1 << 30,
        "t" | "tb" | "tib" => 1 << 40,
        _ => return Err(WHAT.to_string()),
    };
    n.checked_mul(unit)
        .ok_or_else(|| "the byte count overflows 64 bits".to_string())
}

/// `--backend`: auto, cpu or gpu (`fvr_gpu::Backend`), listed in `--help`.
pub fn backend() -> impl clap::builder::TypedValueParser<Value = fvr_gpu::Backend> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(fvr_gpu::Backend::ALL.map(|b| b.name()))
        // The possible values were checked: the parse cannot fail.
        .map(|s| s.parse().unwrap_or_default())
}

/// `fvr bench --section`: one of `fvr::bench::Section`'s names, listed in `--help`.
pub fn bench_section() -> impl clap::builder::TypedValueParser<Value = fvr::bench::Section> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(fvr::bench::Section::ALL.map(|s| s.name()))
        // The possible values were checked: the parse cannot fail.
        .map(|s| s.parse().unwrap_or(fvr::bench::Section::Paper))
}

pub use fvr::scene::NoiseFloor;

/// `--noise-floor`: `auto`, `off` or a finite number >= 0.
pub fn noise_floor(s: &str) -> Result<NoiseFloor, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "auto" => return Ok(NoiseFloor::Auto),
        "off" | "none" => return Ok(NoiseFloor::Off),
        _ => {}
    }
    let v = number(s)?;
    if v.is_finite() && v >= 0.0 {
        Ok(NoiseFloor::Fixed(v))
    } else {
        Err(format!(
            "{s}: the noise floor must be auto, off or a finite number >= 0"
        ))
    }
}

/// `--diffuse`: `auto` or a finite number >= 0.
pub fn diffuse(s: &str) -> Result<Diffuse, String> {
    if s.trim().eq_ignore_ascii_case("auto") {
        return Ok(Diffuse::Auto);
    }
    let v = number(s)?;
    if v.is_finite() && v >= 0.0 {
        Ok(Diffuse::Fixed(v))
    } else {
        Err(format!("{s}: the diffuse weight must be auto or a finite number >= 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_floors() {
        assert_eq!(noise_floor("auto"), Ok(NoiseFloor::Auto));
        assert_eq!(noise_floor("Off"), Ok(NoiseFloor::Off));
        assert_eq!(noise_floor("2.5"), Ok(NoiseFloor::Fixed(2.5)));
        assert!(noise_floor("-1")
            .unwrap_err()
            .contains("auto, off or a finite number >= 0"));
        assert!(noise_floor("x").is_err());
    }

    #[test]
    fn vectors_and_sizes() {
        assert_eq!(vec3("1, -2,3e0"), Ok([1.0, -2.0, 3.0]));
        assert!(vec3("1,2").unwrap_err().contains("three comma-separated numbers X,Y,Z"));
        assert!(vec3("1,a,2").unwrap_err().contains("'a' is not a number"));
        assert!(vec3("nan,0,1").is_err());
        assert_eq!(image_size("512"), Ok((512, 512)));
        assert_eq!(image_size("640x480"), Ok((640, 480)));
        assert!(image_size("0x4").is_err());
        assert!(image_size("4x4x4").is_err());
        assert!(image_size("100000").is_err());
        assert_eq!(dims("32"), Ok([32; 3]));
        assert_eq!(dims("3x4x5"), Ok([3, 4, 5]));
        assert!(dims("3x4").is_err());
        assert_eq!(spacing("2"), Ok([2.0; 3]));
        assert!(spacing("1,0,1").is_err());
        assert_eq!(window("0,1"), Ok((0.0, 1.0)));
        assert!(window("1,0").is_err());
        assert!(step("0").is_err());
        assert!(bit_depth("12").is_err());
    }

    #[test]
    fn lights_and_byte_counts() {
        let l = light("0,0,2").unwrap();
        assert_eq!((l.direction, l.intensity), (DVec3::Z, 1.0));
        let l = light("-1, 0, 0:0.5").unwrap();
        assert_eq!((l.direction, l.intensity), (-DVec3::X, 0.5));
        assert!(light("0,0,0").unwrap_err().contains("non-zero"));
        assert!(light("1,0,0:-1").unwrap_err().contains("intensity"));
        assert!(light("1,0,0:nan").unwrap_err().contains("intensity"));
        assert!(light("1,0,0:x").unwrap_err().contains("not a number"));
        assert!(light("1,inf,0").is_err());
        assert!(light("1,0").is_err());
        assert_eq!(bytes("1000"), Ok(1000));
        assert_eq!(bytes("512M"), Ok(512 << 20));
        assert_eq!(bytes("2GiB"), Ok(2 << 30));
        assert!(bytes("-1").is_err());
        assert!(bytes("1.5G").is_err());
        assert!(bytes("99999999999T").is_err());
    }
}
