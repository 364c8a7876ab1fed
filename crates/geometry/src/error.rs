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
    Element {
        /// What kind of element (`vertex`, `face`, `facet`).
        kind: &'static str,
        /// Its index.
        index: usize,
    },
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
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file's extension is not a mesh format (for reading, or for writing).
    #[error("{path}: unsupported mesh format (expected .obj, .stl, .ply, .off{})", if *.writing { "; writing: .ply, .obj, .glb" } else { "" })]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// Whether it was to be written (the write formats differ).
        writing: bool,
    },
    /// The file is not a valid mesh of its format.
    #[error("{path}{location}: {reason}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Where in it.
        location: Location,
        /// What is wrong.
        reason: String,
    },
    /// The file asks for more than the read limits allow.
    #[error("{path}: {what} is {found}, above the limit of {limit} (see ReadLimits)")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What is counted (the file size, the vertex count, ...).
        what: &'static str,
        /// How much the file asks for.
        found: u64,
        /// The limit.
        limit: u64,
    },
    /// The file holds no usable triangle.
    #[error("{path}: the mesh is empty ({reason})")]
    Empty {
        /// The file.
        path: PathBuf,
        /// What is missing.
        reason: String,
    },
    /// A mesh built in code breaks an invariant (an index out of range, a non-finite coordinate).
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
