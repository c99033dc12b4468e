//! `fvr render --views FILE`: the list of views a batch renders, from a CSV
//! file (`x,y,z[,ux,uy,uz]` per line) or an `(N, 3)` / `(N, 6)` `.npy`
//! array, and where the batch writes its images (one `(N, H, W)` `.npy`
//! stack, or numbered PNGs from a `%d` pattern).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use fvr_core::{DVec3, View};

/// One entry of a views file: the direction the rays travel, and an up
/// hint when the entry gives one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewEntry {
    /// Where in the file it is, for messages: `line 7` or `row 3`.
    pub place: Place,
    /// Ray direction.
    pub direction: [f64; 3],
    /// Up hint.
    pub up: Option<[f64; 3]>,
}

/// A line of a CSV file or a row of an array (both 1-based in messages).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Place {
    Line(usize),
    Row(usize),
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Place::Line(n) => write!(f, "line {n}"),
            Place::Row(n) => write!(f, "row {n}"),
        }
    }
}

/// Reads the views of `path`: `.npy` as an array, anything else as CSV.
pub fn read(path: &Path) -> Result<Vec<ViewEntry>> {
    let name = || format!("--views {}", path.display());
    let entries = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy")) {
        read_npy(path).with_context(name)?
    } else {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow!("cannot read it: {e}"))
            .with_context(name)?;
        parse_csv(&text).with_context(name)?
    };
    if entries.is_empty() {
        bail!("{}: holds no views", name());
    }
    Ok(entries)
}

/// The views of a CSV text: 3 or 6 numbers per line, separated by commas
/// (or blanks); blank lines and `#` comments are skipped, and so is a first
/// line of column names (`x,y,z`).
pub fn parse_csv(text: &str) -> Result<Vec<ViewEntry>> {
    let mut out = Vec::new();
    let mut seen_data = false;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        let place = Place::Line(i + 1);
        if !seen_data && fields.iter().all(|f| f.parse::<f64>().is_err()) {
            // A header of column names.
            seen_data = true;
            continue;
        }
        seen_data = true;
        let numbers = fields
            .iter()
            .map(|f| f.parse::<f64>().map_err(|_| anyhow!("{place}: {f:?} is not a number")))
            .collect::<Result<Vec<f64>>>()?;
        out.push(entry(place, &numbers)?);
    }
    Ok(out)
}

/// The views of an `(N, 3)` or `(N, 6)` f64 or f32 array.
fn read_npy(path: &Path) -> Result<Vec<ViewEntry>> {
    use ndarray_npy::ReadNpyExt;
    let open = || std::fs::File::open(path).map_err(|e| anyhow!("cannot open it: {e}"));
    let array: ndarray::Array2<f64> = match ndarray::Array2::<f64>::read_npy(open()?) {
        Ok(a) => a,
        Err(first) => match ndarray::Array2::<f32>::read_npy(open()?) {
            Ok(a) => a.mapv(f64::from),
            Err(_) => bail!("not an (N, 3) or (N, 6) array of f64 or f32: {first}"),
        },
    };
    array
        .rows()
        .into_iter()
        .enumerate()
        .map(|(r, row)| entry(Place::Row(r + 1), &row.to_vec()))
        .collect()
}

/// One entry from its numbers.
fn entry(place: Place, numbers: &[f64]) -> Result<ViewEntry> {
    if numbers.len() != 3 && numbers.len() != 6 {
        bail!("{place}: {} numbers; a view is x,y,z or x,y,z,ux,uy,uz", numbers.len());
    }
    if let Some(v) = numbers.iter().find(|v| !v.is_finite()) {
        bail!("{place}: {v} is not a finite number");
    }
    Ok(ViewEntry {
        place,
        direction: [numbers[0], numbers[1], numbers[2]],
        up: (numbers.len() == 6).then(|| [numbers[3], numbers[4], numbers[5]]),
    })
}

/// The views, each with its own up, else `--up`, else the rule of `--view`
/// alone (+z, or +y when looking along z).
pub fn views(entries: &[ViewEntry], path: &Path, up: Option<[f64; 3]>) -> Result<Vec<View>> {
    entries
        .iter()
        .map(|e| {
            let dir = DVec3::from_array(e.direction);
            match e.up.or(up) {
                Some(u) => View::new(dir, DVec3::from_array(u)),
                None => View::looking(dir),
            }
            .map_err(|err| anyhow!("--views {}: {}: {err}", path.display(), e.place))
        })
        .collect()
}

/// Where a batch writes: one stack, or one PNG per view.
#[derive(Debug, Clone, PartialEq)]
pub enum BatchOut {
    /// One `(N, H, W)` f32 `.npy` array.
    Stack(PathBuf),
    /// Numbered PNGs: the text before and after the `%d` or `%0Nd`, and N.
    Pngs {
        before: String,
        after: String,
        width: usize,
    },
}

impl BatchOut {
    /// The output `--out` names for a batch: a `.npy` file, or a `.png`
    /// pattern with one `%d` or `%0Nd` for the view's number (from 0).
    pub fn parse(out: &Path) -> Result<Self> {
        let text = out.to_string_lossy();
        let lower = text.to_lowercase();
        if lower.ends_with(".npy") {
            if text.contains('%') {
                bail!("--out {text}: a .npy stack holds every view in one file; leave out the %d");
            }
            return Ok(BatchOut::Stack(out.to_path_buf()));
        }
        if !lower.ends_with(".png") {
            bail!("--out {text}: with --views the output is a .npy stack or numbered PNGs (frame_%04d.png)");
        }
        let Some(at) = text.find('%') else {
            bail!("--out {text}: numbered PNGs need a %d or %0Nd in the name for the view's number (frame_%04d.png)");
        };
        let rest = &text[at + 1..];
        let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
        if !rest[digits.len()..].starts_with('d') {
            bail!("--out {text}: the % must be followed by d or 0Nd (frame_%04d.png)");
        }
        let after = &rest[digits.len() + 1..];
        if after.contains('%') {
            bail!("--out {text}: only one %d is allowed");
        }
        let width = if digits.is_empty() {
            0
        } else {
            digits
                .parse()
                .map_err(|_| anyhow!("--out {text}: bad width {digits}"))?
        };
        Ok(BatchOut::Pngs {
            before: text[..at].to_string(),
            after: after.to_string(),
            width,
        })
    }

    /// The file of view `i` (the stack's file for a stack).
    pub fn path(&self, i: usize) -> PathBuf {
        match self {
            BatchOut::Stack(p) => p.clone(),
            BatchOut::Pngs { before, after, width } => PathBuf::from(format!("{before}{i:0width$}{after}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_lines_with_a_header_comments_and_ups() {
        let text = "x,y,z,ux,uy,uz\n# a comment\n\n1, 0, 0\n0 1 0.5 0 0 1 # trailing\n";
        let v = parse_csv(text).unwrap();
        assert_eq!(v.len(), 2);
        assert_eq!(v[0].direction, [1.0, 0.0, 0.0]);
        assert_eq!(v[0].up, None);
        assert_eq!(v[1].up, Some([0.0, 0.0, 1.0]));
        assert_eq!(v[1].place, Place::Line(5));
    }

    #[test]
    fn bad_csv_lines_are_named() {
        let e = parse_csv("1,0,0\n1,0\n").unwrap_err().to_string();
        assert!(e.contains("line 2: 2 numbers"), "{e}");
        let e = parse_csv("1,0,0\n1,zero,0\n").unwrap_err().to_string();
        assert!(e.contains("line 2: \"zero\" is not a number"), "{e}");
        let e = parse_csv("1,0,inf\n").unwrap_err().to_string();
        assert!(e.contains("line 1: inf is not a finite number"), "{e}");
    }

    #[test]
    fn outputs_are_a_stack_or_a_png_pattern() {
        assert_eq!(
            BatchOut::parse(Path::new("s.npy")).unwrap(),
            BatchOut::Stack("s.npy".into())
        );
        let p = BatchOut::parse(Path::new("out/frame_%04d.png")).unwrap();
        assert_eq!(p.path(7), PathBuf::from("out/frame_0007.png"));
        assert_eq!(
            BatchOut::parse(Path::new("v%d.png")).unwrap().path(12),
            PathBuf::from("v12.png")
        );
        for bad in ["a.png", "a.exr", "a_%04d.npy", "a_%x.png", "%d_%d.png"] {
            assert!(BatchOut::parse(Path::new(bad)).is_err(), "{bad}");
        }
    }
}
