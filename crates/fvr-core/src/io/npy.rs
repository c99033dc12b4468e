//! numpy `.npy` files: a 3D array of shape `(nz, ny, nx)`, C or Fortran order.
//!
//! The header is parsed here rather than by `ndarray-npy` so the shape can be
//! checked against the file size and the voxel limit before any allocation,
//! and so one loader handles every dtype.

use super::{
    check_count, dims_text, fill, open_file, read_samples, DType, Endian, LoadError, LoadOptions, Samples,
    VolumeFormat, VolumeInfo,
};
use std::io::{BufReader, Read};
use std::path::Path;

/// Headers longer than this are refused (numpy itself refuses past 10 000 bytes by default).
const MAX_HEADER_LEN: usize = 1 << 20;

struct Header {
    dtype: DType,
    endian: Endian,
    fortran: bool,
    /// `[nx, ny, nz]`, from the shape `(nz, ny, nx)`.
    dims: [u64; 3],
    data_offset: u64,
}

pub(crate) fn probe(path: &Path, opts: &LoadOptions) -> Result<VolumeInfo, LoadError> {
    let (file, file_size) = open_file(path)?;
    let mut r = BufReader::new(file);
    let h = read_header(path, &mut r, file_size)?;
    info(path, opts, &h, file_size).map(|(i, _)| i)
}

pub(crate) fn load(path: &Path, opts: &LoadOptions) -> Result<(VolumeInfo, Samples), LoadError> {
    let (file, file_size) = open_file(path)?;
    let mut r = BufReader::with_capacity(1 << 16, file);
    let h = read_header(path, &mut r, file_size)?;
    let (info, n) = info(path, opts, &h, file_size)?;
    let what = format!("{} {} array", shape_text(&h.dims), h.dtype);
    let v = read_samples(path, &mut r, n, h.dtype, h.endian, None, true, &what)?;
    Ok((info, if h.fortran { Samples::Fortran(v) } else { Samples::C(v) }))
}

fn shape_text(dims: &[u64; 3]) -> String {
    format!("({}, {}, {})", dims[2], dims[1], dims[0])
}

fn info(path: &Path, opts: &LoadOptions, h: &Header, file_size: u64) -> Result<(VolumeInfo, usize), LoadError> {
    let (n, bytes) = check_count(path, h.dims, h.dtype, opts, file_size)?;
    let need = h.data_offset.saturating_add(bytes);
    let mut warnings = Vec::new();
    if need > file_size {
        return Err(LoadError::SizeMismatch {
            path: path.to_path_buf(),
            what: format!(
                "a {}-byte header and a {} {} array (shape (nz, ny, nx) = {})",
                h.data_offset,
                dims_text(&h.dims),
                h.dtype,
                shape_text(&h.dims)
            ),
            expected: need,
            found: file_size,
        });
    }
    if need < file_size {
        warnings.push(format!("{} bytes after the array are ignored", file_size - need));
    }
    let info = VolumeInfo {
        format: VolumeFormat::Npy,
        dims: h.dims.map(|d| d as usize),
        spacing: opts.spacing.unwrap_or([1.0; 3]),
        dtype: h.dtype,
        endian: h.endian,
        file_size,
        data_offset: h.data_offset,
        scaling: None,
        volumes: 1,
        warnings,
    };
    Ok((info, n))
}

fn bad(path: &Path, reason: impl Into<String>) -> LoadError {
    LoadError::BadHeader {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn read_header<R: Read>(path: &Path, r: &mut R, file_size: u64) -> Result<Header, LoadError> {
    let io_err = |e| LoadError::Io {
        path: path.to_path_buf(),
        op: "reading the npy header".into(),
        source: e,
    };
    let mut pre = [0u8; 8];
    let got = fill(r, &mut pre).map_err(io_err)?;
    if got < 8 || &pre[..6] != b"\x93NUMPY" {
        return Err(bad(
            path,
            "not a .npy file: it does not start with the \\x93NUMPY magic",
        ));
    }
    let (major, minor) = (pre[6], pre[7]);
    let (len_bytes, utf8) = match major {
        1 => (2usize, false),
        2 => (4, false),
        3 => (4, true),
        _ => {
            return Err(bad(
                path,
                format!("npy format version {major}.{minor} is not supported (1.0, 2.0, 3.0 are)"),
            ))
        }
    };
    let mut len = [0u8; 4];
    let got = fill(r, &mut len[..len_bytes]).map_err(io_err)?;
    if got < len_bytes {
        return Err(bad(path, "the npy header is truncated"));
    }
    let hlen = u32::from_le_bytes(len) as usize;
    let prefix = 8 + len_bytes;
    if hlen > MAX_HEADER_LEN || (prefix + hlen) as u64 > file_size {
        return Err(bad(
            path,
            format!(
                "npy header length {hlen} is impossible for a file of {file_size} bytes (or above {MAX_HEADER_LEN})"
            ),
        ));
    }
    let mut text = vec![0u8; hlen];
    let got = fill(r, &mut text).map_err(io_err)?;
    if got < hlen {
        return Err(bad(path, "the npy header is truncated"));
    }
    if !utf8 && !text.is_ascii() {
        return Err(bad(path, "the npy header is not ASCII"));
    }
    let text = String::from_utf8(text).map_err(|_| bad(path, "the npy header is not valid UTF-8"))?;
    let dict = Parser::new(&text)
        .dict()
        .map_err(|e| bad(path, format!("cannot parse the npy header {:?}: {e}", text.trim_end())))?;

    let get = |key: &str| dict.iter().find(|(k, _)| k == key).map(|(_, v)| v);
    let descr = match get("descr") {
        Some(Py::Str(s)) => s.clone(),
        Some(Py::List(fields)) => {
            return Err(LoadError::UnsupportedType {
                path: path.to_path_buf(),
                dtype: format!("npy structured dtype with {} fields", fields.len()),
            })
        }
        Some(other) => return Err(bad(path, format!("the npy 'descr' is {other:?}, not a type string"))),
        None => return Err(bad(path, "the npy header has no 'descr'")),
    };
    let (dtype, endian) = parse_descr(&descr).ok_or_else(|| LoadError::UnsupportedType {
        path: path.to_path_buf(),
        dtype: format!("npy dtype {descr:?}"),
    })?;
    let fortran = match get("fortran_order") {
        Some(Py::Bool(b)) => *b,
        _ => return Err(bad(path, "the npy header has no boolean 'fortran_order'")),
    };
    let shape = match get("shape") {
        Some(Py::Tuple(items)) => items
            .iter()
            .map(|v| match v {
                Py::Int(i) => Ok(*i),
                _ => Err(bad(path, "the npy 'shape' holds something other than integers")),
            })
            .collect::<Result<Vec<u64>, _>>()?,
        _ => return Err(bad(path, "the npy header has no tuple 'shape'")),
    };
    if shape.len() != 3 {
        return Err(bad(
            path,
            format!(
                "npy array has shape {shape:?} ({} dimensions); a volume needs 3, (nz, ny, nx)",
                shape.len()
            ),
        ));
    }
    if shape.contains(&0) {
        return Err(bad(path, format!("npy array shape {shape:?} has a zero dimension")));
    }
    Ok(Header {
        dtype,
        endian,
        fortran,
        dims: [shape[2], shape[1], shape[0]],
        data_offset: (prefix + hlen) as u64,
    })
}

/// `"<f4"` and the like; `None` for what we do not convert.
fn parse_descr(d: &str) -> Option<(DType, Endian)> {
    let native = if cfg!(target_endian = "big") {
        Endian::Big
    } else {
        Endian::Little
    };
    let (endian, rest) = match d.as_bytes().first()? {
        b'<' => (Endian::Little, &d[1..]),
        b'>' => (Endian::Big, &d[1..]),
        b'|' | b'=' => (native, &d[1..]),
        _ => (native, d),
    };
    let dtype = match rest {
        "u1" | "B" => DType::U8,
        "i1" | "b" => DType::I8,
        "u2" => DType::U16,
        "i2" => DType::I16,
        "u4" => DType::U32,
        "i4" => DType::I32,
        "u8" => DType::U64,
        "i8" => DType::I64,
        "f4" => DType::F32,
        "f8" => DType::F64,
        _ => return None,
    };
    Some((dtype, endian))
}

/// The Python literals an npy header uses.
#[derive(Debug)]
enum Py {
    Str(String),
    Bool(bool),
    Int(u64),
    None,
    Tuple(Vec<Py>),
    List(Vec<Py>),
    Dict(Vec<(String, Py)>),
}

/// A small recursive-descent parser for the header's dict literal, with a
/// depth limit so hostile nesting cannot overflow the stack.
struct Parser<'a> {
    s: &'a [u8],
    pos: usize,
    depth: usize,
}

impl<'a> Parser<'a> {
    fn new(s: &'a str) -> Self {
        Self {
            s: s.as_bytes(),
            pos: 0,
            depth: 0,
        }
    }

    fn dict(&mut self) -> Result<Vec<(String, Py)>, String> {
        match self.value()? {
            Py::Dict(d) => {
                self.ws();
                if self.pos != self.s.len() {
                    return Err(format!("unexpected text after the dict at byte {}", self.pos));
                }
                Ok(d)
            }
            _ => Err("the header is not a dict".into()),
        }
    }

    fn ws(&mut self) {
        while self.pos < self.s.len() && self.s[self.pos].is_ascii_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.get(self.pos).copied()
    }

    fn expect(&mut self, c: u8) -> Result<(), String> {
        if self.peek() == Some(c) {
            self.pos += 1;
            Ok(())
        } else {
            Err(format!("expected '{}' at byte {}", c as char, self.pos))
        }
    }

    /// Items up to `close`, comma-separated, trailing comma allowed.
    fn seq<T>(&mut self, close: u8, mut item: impl FnMut(&mut Self) -> Result<T, String>) -> Result<Vec<T>, String> {
        let mut out = Vec::new();
        loop {
            if self.peek() == Some(close) {
                self.pos += 1;
                return Ok(out);
            }
            out.push(item(self)?);
            match self.peek() {
                Some(b',') => self.pos += 1,
                Some(c) if c == close => {}
                _ => return Err(format!("expected ',' or '{}' at byte {}", close as char, self.pos)),
            }
        }
    }

    fn value(&mut self) -> Result<Py, String> {
        self.depth += 1;
        if self.depth > 32 {
            return Err("nesting too deep".into());
        }
        let v = match self.peek() {
            Some(b'{') => {
                self.pos += 1;
                Py::Dict(self.seq(b'}', |p| {
                    let k = match p.value()? {
                        Py::Str(s) => s,
                        _ => return Err("dict keys must be strings".to_string()),
                    };
                    p.expect(b':')?;
                    Ok((k, p.value()?))
                })?)
            }
            Some(b'(') => {
                self.pos += 1;
                Py::Tuple(self.seq(b')', |p| p.value())?)
            }
            Some(b'[') => {
                self.pos += 1;
                Py::List(self.seq(b']', |p| p.value())?)
            }
            Some(q @ (b'\'' | b'"')) => {
                self.pos += 1;
                let start = self.pos;
                while self.pos < self.s.len() && self.s[self.pos] != q {
                    if self.s[self.pos] == b'\\' {
                        return Err("escapes in strings are not supported".into());
                    }
                    self.pos += 1;
                }
                if self.pos >= self.s.len() {
                    return Err("unterminated string".into());
                }
                let s = String::from_utf8_lossy(&self.s[start..self.pos]).into_owned();
                self.pos += 1;
                Py::Str(s)
            }
            Some(c) if c.is_ascii_digit() => {
                let mut v: u64 = 0;
                while self.pos < self.s.len() && self.s[self.pos].is_ascii_digit() {
                    let d = (self.s[self.pos] - b'0') as u64;
                    v = v
                        .checked_mul(10)
                        .and_then(|v| v.checked_add(d))
                        .ok_or("integer too large")?;
                    self.pos += 1;
                }
                // Python 2 wrote longs as `3L`.
                if self.pos < self.s.len() && self.s[self.pos] == b'L' {
                    self.pos += 1;
                }
                Py::Int(v)
            }
            Some(c) if c.is_ascii_alphabetic() => {
                let start = self.pos;
                while self.pos < self.s.len() && self.s[self.pos].is_ascii_alphanumeric() {
                    self.pos += 1;
                }
                match &self.s[start..self.pos] {
                    b"True" => Py::Bool(true),
                    b"False" => Py::Bool(false),
                    b"None" => Py::None,
                    w => return Err(format!("unexpected word {:?}", String::from_utf8_lossy(w))),
                }
            }
            Some(b'-') => return Err("negative numbers are not valid here".into()),
            Some(c) => return Err(format!("unexpected '{}' at byte {}", c as char, self.pos)),
            None => return Err("unexpected end of header".into()),
        };
        self.depth -= 1;
        Ok(v)
    }
}
