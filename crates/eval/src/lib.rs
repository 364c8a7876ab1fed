//! The evaluation harnesses of proximity3d and what they write.
//!
//! - [`harness`]: every object of a dataset split is reconstructed by each method
//!   (trained reconstructors, the proximity hull) from random V-subsets of its
//!   views, the same subsets for every method, and compared with its ground
//!   truth. Results are cached per (method, V, object), so a rerun reuses what it
//!   has; the summary follows the layout of the paper's Table 1 (docs/eval.md).
//! - [`prior_eval`]: the shape prior's round-trips (encode, refine, decode) beside
//!   the extraction oracle and the sampling floor (docs/prior.md).
//! - [`grasp_eval`]: grasps planned on proxies built from V scans (the
//!   reconstruction, the hull of the felt points, their boxes, the truth) and
//!   executed on the true mesh; the paper's application table (docs/grasp.md).
//! - [`report`]: tables, CSV and markdown; [`gallery`](mod@gallery): pictures of truth beside
//!   result, spread from the best object to the worst.
//!
//! Metrics are those of docs/metrics.md.

#![warn(missing_docs)]

use std::path::{Path, PathBuf};

pub mod field_eval;
pub mod gallery;
pub mod grasp_eval;
pub mod harness;
pub mod prior_eval;
pub mod report;

pub use gallery::{gallery, short_name, spread};
pub use harness::{
    run, source_of, view_subset, EvalReport, EvalSpec, Method, ObjectResult, Row, SourceRows,
};
pub use report::{results_csv, sweep_markdown, table_markdown, write_report};

/// An evaluation's error, with the file it concerns where there is one.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// The request itself is wrong (no such split, no objects, ...).
    #[error("{0}")]
    Input(String),
}

pub(crate) fn ferr(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}
