//! Reading and writing mesh files: OBJ, STL (ASCII and binary), PLY (ASCII and
//! binary) and OFF in; PLY, OBJ and GLB out.
//!
//! Every reader returns a typed [`MeshError`] that names the file, the line or
//! element, and the reason. Third-party parsers run behind `catch_unwind`, so a
//! panic in one of them on hostile input still comes back as an error.

mod glb;
mod obj;
mod off;
mod ply;
mod stl;

use std::io::Write;
use std::path::Path;

use crate::error::{Location, MeshError};
use crate::mesh::TriMesh;

/// Guards against memory exhaustion on hostile or huge files.
#[derive(Debug, Clone, Copy)]
pub struct ReadLimits {
    /// The largest file read, in bytes.
    pub max_file_bytes: u64,
    /// The most vertices read.
    pub max_vertices: u64,
    /// The most faces read.
    pub max_faces: u64,
}

impl Default for ReadLimits {
    fn default() -> Self {
        ReadLimits {
            max_file_bytes: 2 << 30,
            max_vertices: 50_000_000,
            max_faces: 50_000_000,
        }
    }
}

/// How [`read_mesh_with`] treats what it reads.
#[derive(Debug, Clone, Copy)]
pub struct ReadOptions {
    /// Size limits, checked before anything is allocated for the file.
    pub limits: ReadLimits,
    /// Merge coincident vertices (within 1e-9 of the bounding-box diagonal).
    pub merge: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions {
            limits: ReadLimits::default(),
            merge: true,
        }
    }
}

/// A mesh file format, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeshFormat {
    /// Wavefront OBJ (read and written).
    Obj,
    /// STL, ASCII or binary (read).
    Stl,
    /// PLY, ASCII or binary (read and written).
    Ply,
    /// OFF (read).
    Off,
    /// Binary glTF (written, for viewers).
    Glb,
}

impl MeshFormat {
    /// The format of a path's extension, if it is one of these.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        Some(match ext.as_str() {
            "obj" => MeshFormat::Obj,
            "stl" => MeshFormat::Stl,
            "ply" => MeshFormat::Ply,
            "off" => MeshFormat::Off,
            "glb" => MeshFormat::Glb,
            _ => return None,
        })
    }
}

/// Reads a mesh with the default options (coincident vertices merged).
pub fn read_mesh(path: impl AsRef<Path>) -> Result<TriMesh, MeshError> {
    read_mesh_with(path, &ReadOptions::default())
}

/// Reads a mesh file, choosing the format by its extension.
pub fn read_mesh_with(path: impl AsRef<Path>, opts: &ReadOptions) -> Result<TriMesh, MeshError> {
    let path = path.as_ref();
    let format = MeshFormat::from_path(path)
        .filter(|f| *f != MeshFormat::Glb)
        .ok_or_else(|| MeshError::UnsupportedFormat {
            path: path.to_path_buf(),
            writing: false,
        })?;
    let io_err = |source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    };
    let len = std::fs::metadata(path).map_err(io_err)?.len();
    if len > opts.limits.max_file_bytes {
        return Err(MeshError::TooLarge {
            path: path.to_path_buf(),
            what: "the file size in bytes",
            found: len,
            limit: opts.limits.max_file_bytes,
        });
    }
    let bytes = std::fs::read(path).map_err(io_err)?;
    let mut mesh = parse_mesh(path, format, &bytes, &opts.limits)?;
    if opts.merge {
        mesh.merge_coincident();
        if mesh.faces.is_empty() {
            // Only on this error path: parse again for the vertices before merging.
            let before = parse_mesh(path, format, &bytes, &opts.limits)?;
            return Err(merge_emptied(path, &before));
        }
    }
    if mesh.faces.is_empty() {
        return Err(MeshError::Empty {
            path: path.to_path_buf(),
            reason: "no non-degenerate triangles".into(),
        });
    }
    Ok(mesh)
}

/// The error for a mesh whose triangles all collapsed when coincident vertices
/// were merged. The tolerance follows the bounding box, so one vertex far from
/// the rest makes it swallow the whole mesh: then that vertex is named.
fn merge_emptied(path: &Path, mesh: &TriMesh) -> MeshError {
    let diag = mesh.bbox().extent().length();
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let coord = |k: usize| median(&mut mesh.vertices.iter().map(|v| v[k]).collect());
    let m = glam::DVec3::new(coord(0), coord(1), coord(2));
    let d: Vec<f64> = mesh.vertices.iter().map(|v| v.distance(m)).collect();
    let typical = median(&mut d.clone());
    let far = (0..d.len())
        .max_by(|&a, &b| d[a].total_cmp(&d[b]))
        .unwrap_or(0);
    if diag > 0.0 && d[far] > 1e6 * typical.max(f64::MIN_POSITIVE) {
        return MeshError::malformed(
            path,
            Location::Element {
                kind: "vertex",
                index: far,
            },
            format!(
                "merging coincident vertices (within 1e-9 of the bounding box's diagonal, {diag:.3e}) left no triangle: the vertex at {} lies far from the rest of the mesh",
                mesh.vertices[far]
            ),
        );
    }
    MeshError::Empty {
        path: path.to_path_buf(),
        reason: "no non-degenerate triangles".into(),
    }
}

/// Parses mesh bytes; `path` only names the source in errors.
pub fn parse_mesh(
    path: &Path,
    format: MeshFormat,
    bytes: &[u8],
    limits: &ReadLimits,
) -> Result<TriMesh, MeshError> {
    let result = std::panic::catch_unwind(|| match format {
        MeshFormat::Obj => obj::parse(path, bytes, limits),
        MeshFormat::Stl => stl::parse(path, bytes, limits),
        MeshFormat::Ply => ply::parse(path, bytes, limits),
        MeshFormat::Off => off::parse(path, bytes, limits),
        MeshFormat::Glb => Err(MeshError::UnsupportedFormat {
            path: path.to_path_buf(),
            writing: false,
        }),
    });
    let mesh = match result {
        Ok(r) => r?,
        Err(_) => {
            return Err(MeshError::malformed(
                path,
                Location::File,
                "the parser failed on this input (malformed file)",
            ))
        }
    };
    if mesh.faces.is_empty() {
        return Err(MeshError::Empty {
            path: path.to_path_buf(),
            reason: "no faces".into(),
        });
    }
    Ok(mesh)
}

/// Checks what every reader produces: finite coordinates and in-range indices,
/// naming the element that is wrong.
pub(crate) fn check_parsed(
    path: &Path,
    mesh: &TriMesh,
    vertex_location: impl Fn(usize) -> Location,
    face_location: impl Fn(usize) -> Location,
) -> Result<(), MeshError> {
    if let Some(i) = mesh.vertices.iter().position(|v| !v.is_finite()) {
        return Err(MeshError::malformed(
            path,
            vertex_location(i),
            format!(
                "vertex {i} has a non-finite coordinate ({}, {}, {})",
                mesh.vertices[i].x, mesh.vertices[i].y, mesh.vertices[i].z
            ),
        ));
    }
    let n = mesh.vertices.len();
    for (i, f) in mesh.faces.iter().enumerate() {
        if let Some(&bad) = f.iter().find(|&&v| v as usize >= n) {
            return Err(MeshError::malformed(
                path,
                face_location(i),
                format!("face {i} refers to vertex {bad}, but the file has {n} vertices"),
            ));
        }
    }
    Ok(())
}

pub(crate) fn check_count(
    path: &Path,
    what: &'static str,
    found: u64,
    limit: u64,
) -> Result<(), MeshError> {
    if found > limit {
        return Err(MeshError::TooLarge {
            path: path.to_path_buf(),
            what,
            found,
            limit,
        });
    }
    Ok(())
}

/// Fan-triangulates a polygon; `None` if it has fewer than three corners.
pub(crate) fn fan(poly: &[u32], out: &mut Vec<[u32; 3]>) -> Option<()> {
    if poly.len() < 3 {
        return None;
    }
    for k in 1..poly.len() - 1 {
        out.push([poly[0], poly[k], poly[k + 1]]);
    }
    Some(())
}

/// Writes a mesh, choosing the format by extension (.ply binary, .obj, .glb).
/// The write is atomic: a temporary file in the same folder, then a rename.
pub fn write_mesh(path: impl AsRef<Path>, mesh: &TriMesh) -> Result<(), MeshError> {
    let path = path.as_ref();
    let bytes = match MeshFormat::from_path(path) {
        Some(MeshFormat::Ply) => ply::to_bytes(mesh),
        Some(MeshFormat::Obj) => obj::to_bytes(mesh),
        Some(MeshFormat::Glb) => glb::to_bytes(mesh),
        _ => {
            return Err(MeshError::UnsupportedFormat {
                path: path.to_path_buf(),
                writing: true,
            })
        }
    }
    .map_err(|reason| MeshError::Invalid(format!("{}: {reason}", path.display())))?;
    atomic_write(path, &bytes).map_err(|source| MeshError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `bytes` to `path` atomically: nothing half-written is ever visible there.
/// A temporary that an earlier, killed write of `path` left is removed first.
pub fn atomic_write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = parent_dir(path);
    remove_stale_temporaries(path);
    let mut tmp = tempfile_in(dir, path)?;
    let result = (|| {
        tmp.1.write_all(bytes)?;
        tmp.1.sync_all()?;
        std::fs::rename(&tmp.0, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp.0);
    }
    result
}

fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    }
}

/// The temporary name a write of `target` by process `pid` uses (attempt `n`).
pub fn temporary_path(target: &Path, pid: u32, n: u32) -> std::path::PathBuf {
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    parent_dir(target).join(format!(".{name}.tmp{pid}-{n}"))
}

/// Removes the temporaries (`.NAME.tmpPID-N` beside `path`) that writes of
/// `path` by processes no longer running left behind: a kill during a write
/// leaves one, which could be hundreds of megabytes.
pub fn remove_stale_temporaries(path: &Path) {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    let Ok(rd) = std::fs::read_dir(parent_dir(path)) else {
        return;
    };
    let prefix = format!(".{name}.tmp");
    for e in rd.flatten() {
        let file = e.file_name().to_string_lossy().into_owned();
        let Some((pid, n)) = file.strip_prefix(&prefix).and_then(|r| r.split_once('-')) else {
            continue;
        };
        let (Ok(pid), Ok(_)) = (pid.parse::<u32>(), n.parse::<u32>()) else {
            continue;
        };
        if pid != std::process::id() && !process_alive(pid, &e) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Whether process `pid` may still be writing `entry`: on Linux, whether it
/// runs; elsewhere, whether the file changed in the last day.
fn process_alive(pid: u32, entry: &std::fs::DirEntry) -> bool {
    if cfg!(target_os = "linux") {
        return Path::new("/proc").join(pid.to_string()).exists();
    }
    entry
        .metadata()
        .and_then(|m| m.modified())
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_none_or(|age| age.as_secs() < 86_400)
}

fn tempfile_in(dir: &Path, target: &Path) -> std::io::Result<(std::path::PathBuf, std::fs::File)> {
    debug_assert_eq!(parent_dir(target), dir);
    for attempt in 0..100u32 {
        let p = temporary_path(target, std::process::id(), attempt);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&p)
        {
            Ok(f) => return Ok((p, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::other("could not create a temporary file"))
}
