//! Typed errors for mesh input and output.

use std::path::PathBuf;

/// Where in a file a problem was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    /// No finer location than the file.
    File,
    /// A 1-based line of a text file.
    Line(usize),
    /// A 0-based element (vertex, face, facet) of a file.
    Element { kind: &'static str, index: usize },
    /// A byte offset of a binary file.
    Byte(u64),
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Location::File => Ok(()),
            Location::Line(l) => write!(f, ", line {l}"),
            Location::Element { kind, index } => write!(f, ", {kind} {index}"),
            Location::Byte(b) => write!(f, ", byte {b}"),
        }
    }
}

/// Why a mesh file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: unsupported mesh format (expected .obj, .stl, .ply, .off{})", if *.writing { "; writing: .ply, .obj, .glb" } else { "" })]
    UnsupportedFormat { path: PathBuf, writing: bool },
    #[error("{path}{location}: {reason}")]
    Malformed {
        path: PathBuf,
        location: Location,
        reason: String,
    },
    #[error("{path}: {what} is {found}, above the limit of {limit} (see ReadLimits)")]
    TooLarge {
        path: PathBuf,
        what: &'static str,
        found: u64,
        limit: u64,
    },
    #[error("{path}: the mesh is empty ({reason})")]
    Empty { path: PathBuf, reason: String },
    #[error("invalid mesh: {0}")]
    Invalid(String),
}

impl MeshError {
    pub(crate) fn malformed(
        path: &std::path::Path,
        location: Location,
        reason: impl Into<String>,
    ) -> Self {
        MeshError::Malformed {
            path: path.to_path_buf(),
            location,
            reason: reason.into(),
        }
    }
}
