//! A small STL reader (binary and ASCII) that tells the two apart by file size, not by the
//! `solid` keyword: Unitree's binary meshes start their 80-byte header with "solid".

use std::path::Path;

use crate::{Result, RobotModelError};

/// A triangle soup read from an STL file, in the file's units (metres for the G1 meshes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StlMesh {
    /// Triangles, three vertices each.
    pub triangles: Vec<[[f32; 3]; 3]>,
}

impl StlMesh {
    /// Axis-aligned bounds `(min, max)`, or `None` for an empty mesh.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.triangles.iter().flatten();
        let first = *it.next()?;
        Some(it.fold((first, first), |(mut lo, mut hi), v| {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
            (lo, hi)
        }))
    }
}

/// Reads a binary or ASCII STL file.
pub fn read_stl(path: &Path) -> Result<StlMesh> {
    let bytes =
        std::fs::read(path).map_err(|source| RobotModelError::Io { path: path.to_owned(), source })?;
    parse_stl(&bytes).map_err(|message| RobotModelError::Stl { path: path.to_owned(), message })
}

/// Parses STL bytes. Binary when the size is exactly `84 + 50 n` with `n` the count in the header.
pub fn parse_stl(bytes: &[u8]) -> std::result::Result<StlMesh, String> {
    if let Some(count) = bytes.get(80..84) {
        let n = u32::from_le_bytes([count[0], count[1], count[2], count[3]]) as usize;
        if bytes.len() == 84 + 50 * n {
            let mut triangles = Vec::with_capacity(n);
            for rec in bytes[84..].chunks_exact(50) {
                let f = |i: usize| {
                    let o = 12 + 4 * i;
                    f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]])
                };
                triangles.push([[f(0), f(1), f(2)], [f(3), f(4), f(5)], [f(6), f(7), f(8)]]);
            }
            return Ok(StlMesh { triangles });
        }
    }
    let text =
        std::str::from_utf8(bytes).map_err(|_| "neither binary (size mismatch) nor ASCII".to_owned())?;
    if !text.trim_start().starts_with("solid") {
        return Err("ASCII STL must start with `solid`".into());
    }
    let mut triangles = Vec::new();
    let mut current: Vec<[f32; 3]> = Vec::with_capacity(3);
    for line in text.lines() {
        let mut words = line.split_whitespace();
        if words.next() != Some("vertex") {
            continue;
        }
        let mut v = [0.0; 3];
        for slot in &mut v {
            let w = words.next().ok_or_else(|| format!("short vertex line {line:?}"))?;
            *slot = w.parse().map_err(|_| format!("bad number {w:?}"))?;
        }
        current.push(v);
        if let [a, b, c] = current[..] {
            triangles.push([a, b, c]);
            current.clear();
        }
    }
    if !current.is_empty() {
        return Err("vertex count is not a multiple of three".into());
    }
    Ok(StlMesh { triangles })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_with_solid_header_and_ascii() {
        let mut bin = b"solid looks like ascii but is binary".to_vec();
        bin.resize(80, b' ');
        bin.extend_from_slice(&1u32.to_le_bytes());
        for v in [0.0f32, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0] {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        bin.extend_from_slice(&[0, 0]);
        let m = parse_stl(&bin).unwrap();
        assert_eq!(m.triangles, vec![[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]);
        let ascii = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 2 0 0\nvertex 0 3 0\nendloop\nendfacet\nendsolid t\n";
        let m = parse_stl(ascii.as_bytes()).unwrap();
        assert_eq!(m.bounds(), Some(([0.0, 0.0, 0.0], [2.0, 3.0, 0.0])));
        assert!(parse_stl(b"garbage").is_err());
    }
}
