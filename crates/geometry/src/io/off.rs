//! Object File Format (OFF). Hand-written: no maintained crate reads it, and the
//! format is a header, two counts and two lists.

use std::path::Path;

use glam::DVec3;

use super::{check_count, check_parsed, fan, ReadLimits};
use crate::error::{Location, MeshError};
use crate::mesh::TriMesh;

pub(super) fn parse(path: &Path, bytes: &[u8], limits: &ReadLimits) -> Result<TriMesh, MeshError> {
    let text = std::str::from_utf8(bytes).map_err(|_| {
        MeshError::malformed(
            path,
            Location::File,
            "the file is not UTF-8 text (binary OFF is not supported)",
        )
    })?;
    // Lines without comments and blank lines, with their 1-based numbers.
    let mut lines = text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.split('#').next().unwrap_or("").trim();
        (!l.is_empty()).then_some((i + 1, l))
    });
    let err =
        |line: usize, reason: String| MeshError::malformed(path, Location::Line(line), reason);
    let (mut ln, mut first) = lines.next().ok_or_else(|| MeshError::Empty {
        path: path.to_path_buf(),
        reason: "no content".into(),
    })?;
    let mut header_tokens: Vec<&str> = first.split_whitespace().collect();
    if let Some(h) = header_tokens.first() {
        if h.ends_with("OFF") {
            if h.contains('4') || h.starts_with("ST") || h.contains('n') {
                return Err(err(ln, format!("the OFF variant '{h}' is not supported")));
            }
            header_tokens.remove(0);
            if header_tokens.is_empty() {
                (ln, first) = lines
                    .next()
                    .ok_or_else(|| err(ln, "the counts line is missing".into()))?;
                header_tokens = first.split_whitespace().collect();
            }
        }
    }
    if header_tokens.len() < 2 {
        return Err(err(ln, "expected the counts 'vertices faces edges'".into()));
    }
    let parse_count = |t: &str| {
        t.parse::<u64>()
            .map_err(|_| err(ln, format!("'{t}' is not a count")))
    };
    let nv = parse_count(header_tokens[0])?;
    let nf = parse_count(header_tokens[1])?;
    check_count(path, "the vertex count", nv, limits.max_vertices)?;
    check_count(path, "the face count", nf, limits.max_faces)?;
    // Each vertex needs a line of at least 6 bytes ("0 0 0\n"): refuse impossible counts.
    if nv.saturating_mul(6) + nf.saturating_mul(8) > bytes.len() as u64 {
        return Err(err(ln, format!("the header promises {nv} vertices and {nf} faces, more than the file can hold (truncated?)")));
    }
    let mut mesh = TriMesh::default();
    mesh.vertices.reserve(nv as usize);
    let mut vline = Vec::with_capacity(nv as usize);
    for i in 0..nv as usize {
        let (l, s) = lines.next().ok_or_else(|| {
            MeshError::malformed(
                path,
                Location::Element {
                    kind: "vertex",
                    index: i,
                },
                format!("the file ends after {i} of {nv} vertices"),
            )
        })?;
        let c: Vec<f64> = s
            .split_whitespace()
            .take(3)
            .map(|t| t.parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                err(
                    l,
                    format!("vertex {i}: expected three numbers, found '{s}'"),
                )
            })?;
        if c.len() < 3 {
            return Err(err(
                l,
                format!("vertex {i}: expected three numbers, found '{s}'"),
            ));
        }
        mesh.vertices.push(DVec3::new(c[0], c[1], c[2]));
        vline.push(l);
    }
    let mut fline = Vec::with_capacity(nf as usize);
    let mut poly = Vec::new();
    for i in 0..nf as usize {
        let (l, s) = lines.next().ok_or_else(|| {
            MeshError::malformed(
                path,
                Location::Element {
                    kind: "face",
                    index: i,
                },
                format!("the file ends after {i} of {nf} faces"),
            )
        })?;
        let mut tok = s.split_whitespace();
        let k: usize = tok
            .next()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| err(l, format!("face {i}: expected a corner count")))?;
        poly.clear();
        for _ in 0..k {
            let t = tok
                .next()
                .ok_or_else(|| err(l, format!("face {i}: expected {k} vertex indices")))?;
            let v: u64 = t
                .parse()
                .map_err(|_| err(l, format!("face {i}: '{t}' is not a vertex index")))?;
            if v >= nv {
                return Err(err(
                    l,
                    format!("face {i} refers to vertex {v}, but the file has {nv} vertices"),
                ));
            }
            poly.push(v as u32);
        }
        let before = mesh.faces.len();
        fan(&poly, &mut mesh.faces).ok_or_else(|| {
            err(
                l,
                format!("face {i} has {k} corners and can't be triangulated"),
            )
        })?;
        fline.extend(std::iter::repeat_n(l, mesh.faces.len() - before));
    }
    check_parsed(
        path,
        &mesh,
        |i| Location::Line(vline[i]),
        |i| Location::Line(fline[i]),
    )?;
    Ok(mesh)
}
