//! Wavefront OBJ through `tobj`, with line numbers recovered for its errors.

use std::io::Write;
use std::path::Path;

use glam::DVec3;

use super::{check_count, check_parsed, ReadLimits};
use crate::error::{Location, MeshError};
use crate::mesh::TriMesh;

pub(super) fn parse(path: &Path, bytes: &[u8], limits: &ReadLimits) -> Result<TriMesh, MeshError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let line = bytes[..e.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        MeshError::malformed(path, Location::Line(line), "the file is not UTF-8 text")
    })?;
    // Count first, so that a huge file is refused before tobj allocates for it.
    // tobj drops faces of one or two corners silently, so catch those here too.
    let (mut nv, mut nf) = (0u64, 0u64);
    for (i, l) in text.lines().enumerate() {
        let mut tok = l.split_whitespace();
        match tok.next() {
            Some("v") => nv += 1,
            Some("f") => {
                nf += 1;
                let corners = tok.take_while(|t| !t.starts_with('#')).count();
                if corners < 3 {
                    return Err(MeshError::malformed(
                        path,
                        Location::Line(i + 1),
                        format!("a face with {corners} corners can't be triangulated"),
                    ));
                }
            }
            _ => {}
        }
    }
    check_count(path, "the vertex count", nv, limits.max_vertices)?;
    check_count(path, "the face count", nf, limits.max_faces)?;
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    // Materials are not read, and tobj refuses some material lines (an empty
    // `usemtl`) that other readers take: blank them, keeping the line numbers.
    let cleaned: std::borrow::Cow<[u8]> = if text.lines().any(is_material_line) {
        let mut t = String::with_capacity(text.len());
        for l in text.split_inclusive('\n') {
            if is_material_line(l) {
                t.push_str(if l.ends_with('\n') { "#\n" } else { "#" });
            } else {
                t.push_str(l);
            }
        }
        t.into_bytes().into()
    } else {
        bytes.into()
    };
    let (models, _materials) =
        tobj::load_obj_buf(&mut std::io::Cursor::new(&cleaned[..]), &opts, |_| {
            Err(tobj::LoadError::OpenFileFailed)
        })
        .map_err(|e| MeshError::malformed(path, locate(text, &e), describe(&e)))?;
    let mut mesh = TriMesh::default();
    for m in &models {
        let off = mesh.vertices.len() as u32;
        let pos = &m.mesh.positions;
        mesh.vertices
            .extend(pos.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])));
        mesh.faces.extend(
            m.mesh
                .indices
                .chunks_exact(3)
                .map(|c| [c[0] + off, c[1] + off, c[2] + off]),
        );
    }
    check_parsed(
        path,
        &mesh,
        |i| {
            nth_line(text, "v", i).map_or(
                Location::Element {
                    kind: "vertex",
                    index: i,
                },
                Location::Line,
            )
        },
        |i| Location::Element {
            kind: "triangle",
            index: i,
        },
    )?;
    Ok(mesh)
}

fn is_material_line(l: &str) -> bool {
    matches!(l.split_whitespace().next(), Some("usemtl" | "mtllib"))
}

fn describe(e: &tobj::LoadError) -> String {
    use tobj::LoadError::*;
    match e {
        PositionParseError => "a vertex position ('v') is not three numbers".into(),
        FaceParseError => "a face ('f') could not be parsed".into(),
        InvalidPolygon => "a face has fewer than three vertices and can't be triangulated".into(),
        FaceVertexOutOfBounds => "a face refers to a vertex index that does not exist".into(),
        other => format!("OBJ parse error: {other}"),
    }
}

/// tobj's errors carry no position, so find the first line that shows the problem.
fn locate(text: &str, e: &tobj::LoadError) -> Location {
    use tobj::LoadError::*;
    let mut nv = 0i64;
    let total_v = text
        .lines()
        .filter(|l| l.trim_start().starts_with("v "))
        .count() as i64;
    for (i, line) in text.lines().enumerate() {
        let mut tok = line.split_whitespace();
        let head = tok.next();
        let rest: Vec<&str> = tok.collect();
        let bad = match (e, head) {
            (PositionParseError, Some("v")) => {
                rest.len() < 3 || rest.iter().take(3).any(|t| t.parse::<f64>().is_err())
            }
            (FaceParseError | InvalidPolygon | FaceVertexOutOfBounds, Some("f")) => {
                rest.len() < 3
                    || rest
                        .iter()
                        .any(|t| match t.split('/').next().unwrap_or("").parse::<i64>() {
                            Err(_) => true,
                            Ok(k) => k == 0 || k > total_v || (k < 0 && -k > nv),
                        })
            }
            _ => false,
        };
        if head == Some("v") {
            nv += 1;
        }
        if bad {
            return Location::Line(i + 1);
        }
    }
    Location::File
}

fn nth_line(text: &str, head: &str, n: usize) -> Option<usize> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| l.split_whitespace().next() == Some(head))
        .nth(n)
        .map(|(i, _)| i + 1)
}

pub(super) fn to_bytes(mesh: &TriMesh) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(mesh.vertices.len() * 40 + mesh.faces.len() * 24);
    let _ = writeln!(out, "# proximity3d mesh; units: metres unless stated");
    for v in &mesh.vertices {
        let _ = writeln!(out, "v {} {} {}", v.x, v.y, v.z);
    }
    for f in &mesh.faces {
        let _ = writeln!(out, "f {} {} {}", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    Ok(out)
}
