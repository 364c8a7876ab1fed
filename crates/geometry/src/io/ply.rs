//! PLY (ASCII and binary) through `ply-rs-bw`. The header is read and checked
//! against the file size before any element is parsed.

use std::io::BufRead;
use std::path::Path;

use glam::DVec3;
use ply_rs_bw::parser::Parser;
use ply_rs_bw::ply::{
    DefaultElement, ElementDef, Encoding, Property, PropertyAccess, PropertyType, ScalarType,
};

use super::{check_count, check_parsed, fan, ReadLimits};
use crate::error::{Location, MeshError};
use crate::mesh::TriMesh;

#[derive(Default)]
struct Vertex([f64; 3]);

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex([f64::NAN; 3])
    }
    fn set_property(&mut self, name: String, p: Property) {
        let k = match name.as_str() {
            "x" => 0,
            "y" => 1,
            "z" => 2,
            _ => return,
        };
        self.0[k] = match p {
            Property::Float(v) => v as f64,
            Property::Double(v) => v,
            Property::Char(v) => v as f64,
            Property::UChar(v) => v as f64,
            Property::Short(v) => v as f64,
            Property::UShort(v) => v as f64,
            Property::Int(v) => v as f64,
            Property::UInt(v) => v as f64,
            _ => f64::NAN,
        };
    }
}

/// Corner indices; `None` if an index was negative or of a non-integer type.
#[derive(Default)]
struct Face(Option<Vec<u32>>);

impl PropertyAccess for Face {
    fn new() -> Self {
        Face(None)
    }
    fn set_property(&mut self, name: String, p: Property) {
        if name != "vertex_indices" && name != "vertex_index" {
            return;
        }
        fn conv<T: Copy + TryInto<u32>>(v: &[T]) -> Option<Vec<u32>> {
            v.iter().map(|&x| x.try_into().ok()).collect()
        }
        self.0 = match p {
            Property::ListInt(v) => conv(&v),
            Property::ListUInt(v) => Some(v),
            Property::ListShort(v) => conv(&v),
            Property::ListUShort(v) => conv(&v),
            Property::ListChar(v) => conv(&v),
            Property::ListUChar(v) => conv(&v),
            _ => None,
        };
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// The fewest bytes one element can take in a binary file (a list of length 0).
fn min_element_bytes(e: &ElementDef) -> u64 {
    e.properties
        .values()
        .map(|p| match &p.data_type {
            PropertyType::Scalar(s) => scalar_size(s),
            PropertyType::List(idx, _) => scalar_size(idx),
        })
        .sum()
}

pub(super) fn parse(path: &Path, bytes: &[u8], limits: &ReadLimits) -> Result<TriMesh, MeshError> {
    let mut reader = std::io::Cursor::new(bytes);
    let vparser = Parser::<Vertex>::new();
    let header = vparser
        .read_header(&mut reader)
        .map_err(|e| MeshError::malformed(path, Location::File, format!("PLY header: {e}")))?;
    let vdef = header.elements.get("vertex").ok_or_else(|| {
        MeshError::malformed(path, Location::File, "PLY header: no 'vertex' element")
    })?;
    for c in ["x", "y", "z"] {
        if !vdef.properties.contains_key(c) {
            return Err(MeshError::malformed(
                path,
                Location::File,
                format!("PLY header: the vertex element has no '{c}' property"),
            ));
        }
    }
    let fdef = header.elements.get("face").ok_or_else(|| {
        MeshError::malformed(
            path,
            Location::File,
            "PLY header: no 'face' element (a point cloud is not a mesh)",
        )
    })?;
    if !fdef.properties.contains_key("vertex_indices")
        && !fdef.properties.contains_key("vertex_index")
    {
        return Err(MeshError::malformed(
            path,
            Location::File,
            "PLY header: the face element has no 'vertex_indices' list",
        ));
    }
    check_count(
        path,
        "the vertex count",
        vdef.count as u64,
        limits.max_vertices,
    )?;
    check_count(path, "the face count", fdef.count as u64, limits.max_faces)?;
    let body = bytes.len() as u64 - reader.position();
    let need: u64 = header
        .elements
        .values()
        .map(|e| {
            let per = match header.encoding {
                Encoding::Ascii => 2, // one value and a separator
                _ => min_element_bytes(e).max(1),
            };
            (e.count as u64).saturating_mul(per)
        })
        .fold(0u64, |a, b| a.saturating_add(b));
    if need > body {
        return Err(MeshError::malformed(path, Location::File, format!(
            "the PLY header promises {} vertices and {} faces ({need} bytes at least), but only {body} bytes follow it (truncated?)",
            vdef.count, fdef.count
        )));
    }
    let fparser = Parser::<Face>::new();
    let other = Parser::<DefaultElement>::new();
    let mut vertices: Vec<Vertex> = Vec::new();
    let mut faces: Vec<Face> = Vec::new();
    let body_start = reader.position() as usize;
    for (name, def) in &header.elements {
        let r: &mut dyn BufRead = &mut reader;
        let what =
            |e: std::io::Error| element_error(path, bytes, body_start, &header.encoding, name, e);
        match name.as_str() {
            "vertex" => {
                vertices = vparser
                    .read_payload_for_element(&mut &mut *r, def, &header)
                    .map_err(what)?
            }
            "face" => {
                faces = fparser
                    .read_payload_for_element(&mut &mut *r, def, &header)
                    .map_err(what)?
            }
            _ => {
                other
                    .read_payload_for_element(&mut &mut *r, def, &header)
                    .map_err(what)?;
            }
        }
    }
    let mut mesh = TriMesh {
        vertices: vertices.iter().map(|v| DVec3::from(v.0)).collect(),
        faces: Vec::new(),
    };
    let mut origin = Vec::with_capacity(faces.len());
    for (i, f) in faces.iter().enumerate() {
        let poly = f.0.as_ref().ok_or_else(|| {
            MeshError::malformed(
                path,
                Location::Element {
                    kind: "face",
                    index: i,
                },
                "negative or non-integer vertex index",
            )
        })?;
        let before = mesh.faces.len();
        fan(poly, &mut mesh.faces).ok_or_else(|| {
            MeshError::malformed(
                path,
                Location::Element {
                    kind: "face",
                    index: i,
                },
                format!("a face with {} corners can't be triangulated", poly.len()),
            )
        })?;
        origin.extend(std::iter::repeat_n(i, mesh.faces.len() - before));
    }
    check_parsed(
        path,
        &mesh,
        |i| Location::Element {
            kind: "vertex",
            index: i,
        },
        |i| Location::Element {
            kind: "face",
            index: origin[i],
        },
    )?;
    Ok(mesh)
}

/// A readable error for a failed element block: ply-rs-bw's messages count lines
/// from the start of the block and do not say when a binary file ends early.
fn element_error(
    path: &Path,
    bytes: &[u8],
    body_start: usize,
    encoding: &Encoding,
    name: &str,
    e: std::io::Error,
) -> MeshError {
    // ply-rs-bw wraps the reader's end-of-file error in its own.
    let eof =
        e.kind() == std::io::ErrorKind::UnexpectedEof || format!("{e:?}").contains("UnexpectedEof");
    if !matches!(encoding, Encoding::Ascii) {
        if eof {
            return MeshError::malformed(
                path,
                Location::File,
                format!("the file ends inside the '{name}' elements (truncated)"),
            );
        }
        return MeshError::malformed(path, Location::File, format!("PLY '{name}' elements: {e}"));
    }
    // ASCII: find the first body line with a value that is not a finite number.
    let header_lines = bytes[..body_start].iter().filter(|&&b| b == b'\n').count();
    let body = String::from_utf8_lossy(&bytes[body_start..]);
    for (k, line) in body.lines().enumerate() {
        if let Some(bad) = line
            .split_whitespace()
            .find(|t| !t.parse::<f64>().is_ok_and(f64::is_finite))
        {
            return MeshError::malformed(
                path,
                Location::Line(header_lines + k + 1),
                format!("'{bad}' is not a finite number (in the '{name}' elements)"),
            );
        }
    }
    if eof {
        return MeshError::malformed(
            path,
            Location::File,
            format!("the file ends inside the '{name}' elements (truncated)"),
        );
    }
    MeshError::malformed(path, Location::File, format!("PLY '{name}' elements: {e}"))
}

/// Binary little-endian PLY: float x, y, z and a uchar/int list of vertex
/// indices. Written by hand: ply-rs-bw 1.0's writer stores the element count in
/// place of each binary list's length, which corrupts every face.
pub(super) fn to_bytes(mesh: &TriMesh) -> Result<Vec<u8>, String> {
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment proximity3d mesh; units: metres unless stated\n\
         element vertex {}\nproperty float x\nproperty float y\nproperty float z\n\
         element face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.faces.len()
    );
    let mut out =
        Vec::with_capacity(header.len() + mesh.vertices.len() * 12 + mesh.faces.len() * 13);
    out.extend_from_slice(header.as_bytes());
    for v in &mesh.vertices {
        for c in [v.x as f32, v.y as f32, v.z as f32] {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    for f in &mesh.faces {
        out.push(3);
        for &i in f {
            let i =
                i32::try_from(i).map_err(|_| format!("vertex index {i} does not fit a PLY int"))?;
            out.extend_from_slice(&i.to_le_bytes());
        }
    }
    Ok(out)
}
