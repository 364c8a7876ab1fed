//! STL (ASCII and binary) through `stl_io`, with the binary size checked first.

use std::path::Path;

use glam::DVec3;

use super::{check_count, check_parsed, ReadLimits};
use crate::error::{Location, MeshError};
use crate::mesh::TriMesh;

pub(super) fn parse(path: &Path, bytes: &[u8], limits: &ReadLimits) -> Result<TriMesh, MeshError> {
    // A binary STL is 80 header bytes, a u32 count and 50 bytes per facet. Some
    // binary files start with "solid" too, so trust the size before the keyword.
    let binary_count = (bytes.len() >= 84)
        .then(|| u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64);
    let is_binary = match binary_count {
        Some(n) if 84 + 50 * n == bytes.len() as u64 => true,
        _ => {
            let head = String::from_utf8_lossy(&bytes[..bytes.len().min(512)]);
            let ascii = head.trim_start().starts_with("solid");
            if !ascii {
                return Err(match binary_count {
                    None => MeshError::malformed(path, Location::File, format!("the file has {} bytes, too short for a binary STL (84 bytes at least) and not ASCII STL", bytes.len())),
                    Some(n) => MeshError::malformed(path, Location::Byte(80), format!("binary STL: the header promises {n} triangles ({} bytes), but the file has {} bytes (truncated or corrupt)", 84 + 50 * n, bytes.len())),
                });
            }
            false
        }
    };
    if let (true, Some(n)) = (is_binary, binary_count) {
        check_count(path, "the triangle count", n, limits.max_faces)?;
    }
    let mut mesh = TriMesh::default();
    let mut facets = 0usize;
    // An ASCII file may hold several `solid` blocks (one per part); stl_io reads
    // one, so each block is read in turn.
    let blocks = if is_binary {
        vec![bytes]
    } else {
        ascii_blocks(bytes)
    };
    for block in blocks {
        let mut cursor = std::io::Cursor::new(block);
        let reader = stl_io::create_stl_reader(&mut cursor)
            .map_err(|e| MeshError::malformed(path, Location::File, format!("STL: {e}")))?;
        for tri in reader {
            let i = facets;
            facets += 1;
            let tri = tri.map_err(|e| {
                MeshError::malformed(
                    path,
                    Location::Element {
                        kind: "facet",
                        index: i,
                    },
                    format!("STL: {e}"),
                )
            })?;
            if i as u64 >= limits.max_faces {
                check_count(path, "the triangle count", i as u64 + 1, limits.max_faces)?;
            }
            let base = mesh.vertices.len() as u32;
            for v in tri.vertices {
                mesh.vertices
                    .push(DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64));
            }
            mesh.faces.push([base, base + 1, base + 2]);
        }
    }
    check_parsed(
        path,
        &mesh,
        |i| Location::Element {
            kind: "facet",
            index: i / 3,
        },
        |i| Location::Element {
            kind: "facet",
            index: i,
        },
    )?;
    Ok(mesh)
}

/// The `solid … endsolid` blocks of an ASCII STL, each starting at a line that
/// begins with `solid` (whatever follows the last block's `endsolid` is ignored,
/// as readers do).
fn ascii_blocks(bytes: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut line_start = 0;
    for (i, &b) in bytes.iter().enumerate() {
        if i == line_start {
            let rest = &bytes[i..];
            let trimmed = rest
                .iter()
                .position(|&c| c != b' ' && c != b'\t')
                .map_or(&rest[..0], |k| &rest[k..]);
            if trimmed.starts_with(b"solid") {
                starts.push(i);
            }
        }
        if b == b'\n' {
            line_start = i + 1;
        }
    }
    if starts.is_empty() {
        return vec![bytes];
    }
    starts
        .iter()
        .enumerate()
        .map(|(k, &a)| &bytes[a..starts.get(k + 1).copied().unwrap_or(bytes.len())])
        .collect()
}
