//! `dataset subset`: a dataset made of some of another's built objects, chosen
//! by their ids, without simulating anything again. The objects' files are
//! hard-linked where the file system allows it (copied otherwise), so a
//! training mixture that leaves out part of a large dataset costs no disk and no
//! compute. The new `dataset.toml` is the source's with the other objects left
//! out and the selection added to its `sources`.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;
use std::sync::atomic::Ordering;

use crate::dataset::{DatasetError, DatasetManifest};

/// Which objects a subset keeps: those whose id matches one of `keep` (every
/// object when `keep` is empty) and none of `drop`. Patterns are shell globs
/// (`*`, `?`, `[0-4]`) on the object id, such as `proc_00[5-6]*`.
#[derive(Debug, Clone, Default)]
pub struct Selection {
    keep: Vec<glob::Pattern>,
    drop: Vec<glob::Pattern>,
}

impl Selection {
    /// Parses the patterns; a malformed one is an error that names it.
    pub fn parse(keep: &[String], drop: &[String]) -> Result<Self, DatasetError> {
        let parse = |flag: &str, ps: &[String]| {
            ps.iter()
                .map(|p| {
                    glob::Pattern::new(p).map_err(|e| DatasetError::Manifest {
                        path: PathBuf::from(format!("--{flag} {p}")),
                        reason: format!("not a glob pattern: {e}"),
                    })
                })
                .collect::<Result<Vec<_>, _>>()
        };
        Ok(Selection {
            keep: parse("keep", keep)?,
            drop: parse("drop", drop)?,
        })
    }

    /// Whether the object `id` is kept.
    pub fn admits(&self, id: &str) -> bool {
        (self.keep.is_empty() || self.keep.iter().any(|p| p.matches(id)))
            && !self.drop.iter().any(|p| p.matches(id))
    }

    /// The selection as recorded in the new manifest's `sources`.
    fn describe(&self) -> String {
        let list = |ps: &[glob::Pattern]| {
            ps.iter()
                .map(|p| p.as_str().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        match (self.keep.is_empty(), self.drop.is_empty()) {
            (true, true) => "every object".into(),
            (false, true) => format!("keep {}", list(&self.keep)),
            (true, false) => format!("drop {}", list(&self.drop)),
            (false, false) => format!("keep {}; drop {}", list(&self.keep), list(&self.drop)),
        }
    }
}

/// One split's size, as `dataset info --json` gives it.
#[derive(Debug, Clone, Serialize)]
pub struct SplitCount {
    /// The split.
    pub name: String,
    /// Its objects.
    pub objects: usize,
}

/// What [`subset`] did.
#[derive(Debug, Clone, Serialize)]
pub struct SubsetReport {
    /// Objects in the subset.
    pub objects: usize,
    /// Objects of the source left out.
    pub left_out: usize,
    /// Objects per split in the subset, in the manifest's order.
    pub splits: Vec<SplitCount>,
    /// Objects whose files were hard-linked.
    pub linked: usize,
    /// Objects whose files were copied (the file system refused a link).
    pub copied: usize,
    /// Objects already in the folder from an earlier run.
    pub existing: usize,
}

/// Writes the objects of the dataset `src` that `sel` keeps as a dataset in
/// `dst`. Every kept object must be built in `src` (its files are checked
/// against their records first, on every thread). Resumable: objects already
/// in `dst` (with matching files) are kept, and a `dst` that holds another
/// selection or another dataset is refused. `tick(done, total)` follows the
/// checks and the writes, one step per object each.
pub fn subset(
    src: &Path,
    dst: &Path,
    sel: &Selection,
    tick: &(dyn Fn(usize, usize) + Sync),
) -> Result<SubsetReport, DatasetError> {
    let m = DatasetManifest::read(src)?;
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    if same(src, dst) {
        return Err(DatasetError::Manifest {
            path: dst.into(),
            reason: "is the source dataset itself: give another folder".into(),
        });
    }
    let mut out = m.clone();
    out.objects.retain(|o| sel.admits(&o.id));
    if out.objects.is_empty() {
        return Err(DatasetError::Manifest {
            path: src.into(),
            reason: format!(
                "the selection ({}) keeps none of its {} objects",
                sel.describe(),
                m.objects.len()
            ),
        });
    }
    let total = 2 * out.objects.len();
    let checked = std::sync::atomic::AtomicUsize::new(0);
    let unbuilt = out.objects.par_iter().find_first(|o| {
        let built = DatasetManifest::is_built(src, &o.id);
        tick(checked.fetch_add(1, Ordering::Relaxed) + 1, total);
        !built
    });
    if let Some(o) = unbuilt {
        return Err(DatasetError::Object {
            id: o.id.clone(),
            source_path: o.source.clone(),
            reason: format!(
                "not built in {}: finish its build first, or drop it",
                src.display()
            ),
        });
    }
    out.sources.push(format!(
        "subset of {}: {} of {} objects ({})",
        src.display(),
        out.objects.len(),
        m.objects.len(),
        sel.describe()
    ));
    let sensor = m.load_sensor(src)?;
    out.open(
        dst,
        &sensor,
        "made from another source or selection; write the subset",
    )?;
    let mut report = SubsetReport {
        objects: out.objects.len(),
        left_out: m.objects.len() - out.objects.len(),
        splits: out
            .split_counts()
            .into_iter()
            .map(|(name, objects)| SplitCount { name, objects })
            .collect(),
        linked: 0,
        copied: 0,
        existing: 0,
    };
    for (i, o) in out.objects.iter().enumerate() {
        tick(out.objects.len() + i + 1, total);
        if DatasetManifest::is_built(dst, &o.id) {
            report.existing += 1;
            continue;
        }
        // The record last: an object counts as there only once its files are.
        let mut copied = false;
        for path in [
            DatasetManifest::scans_path,
            DatasetManifest::mesh_path,
            DatasetManifest::record_path,
        ] {
            copied |= link_or_copy(&path(src, &o.id), &path(dst, &o.id))?;
        }
        if copied {
            report.copied += 1;
        } else {
            report.linked += 1;
        }
    }
    Ok(report)
}

/// Hard-links `from` to `to`, replacing any file there; copies it (atomically)
/// where the file system cannot link. Returns whether it copied.
fn link_or_copy(from: &Path, to: &Path) -> Result<bool, DatasetError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| DatasetError::Io { path, source }
    };
    if to.symlink_metadata().is_ok() {
        std::fs::remove_file(to).map_err(io(to))?;
    }
    if std::fs::hard_link(from, to).is_ok() {
        return Ok(false);
    }
    let bytes = std::fs::read(from).map_err(io(from))?;
    proximity3d_geometry::io::atomic_write(to, &bytes).map_err(io(to))?;
    Ok(true)
}
