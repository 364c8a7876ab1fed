//! Galleries: each ground truth above its reconstruction with its numbers,
//! for objects spread from the best result to the worst.

use std::path::Path;

use proximity3d_geometry::read_mesh;
use proximity3d_model::prior::Prior;
use proximity3d_sim::dataset::DatasetManifest;

use crate::harness::{
    open_dataset, reconstruct, scans_of, view_subset, EvalReport, EvalSpec, Method, ObjectResult,
};
use crate::{ferr, EvalError};

/// Up to `k` items of `sorted` (best first), evenly spread from the first to the
/// last, so a gallery shows the whole range and not only the best.
pub fn spread<T>(sorted: &[T], k: usize) -> Vec<&T> {
    let k = k.min(sorted.len());
    (0..k)
        .map(|i| {
            &sorted[if k > 1 {
                i * (sorted.len() - 1) / (k - 1)
            } else {
                0
            }]
        })
        .collect()
}

/// An object's name for a caption: the part after its last `__` (dataset names
/// are `split__collection__object`), at most `max` characters (its end kept).
pub fn short_name(name: &str, max: usize) -> String {
    let tail = name.rsplit("__").next().unwrap_or(name);
    let n = tail.chars().count();
    tail.chars().skip(n.saturating_sub(max)).collect()
}

/// The gallery: up to `count` objects spread from the best to the worst CD-L2² of
/// `method` at `views`, each ground truth above its reconstruction with its three
/// numbers underneath.
#[allow(clippy::too_many_arguments)]
pub fn gallery(
    r: &EvalReport,
    spec: &EvalSpec,
    methods: &[Method],
    prior: &Prior,
    method: &str,
    views: usize,
    count: usize,
    path: &Path,
) -> Result<(), EvalError> {
    let mut ok: Vec<&ObjectResult> = r
        .results
        .iter()
        .filter(|x| x.method == method && x.views == views && x.metrics.is_some())
        .collect();
    ok.sort_by(|a, b| {
        let (x, y) = (a.metrics.as_ref(), b.metrics.as_ref());
        x.map(|m| m.cd_l2)
            .unwrap_or(0.0)
            .total_cmp(&y.map(|m| m.cd_l2).unwrap_or(0.0))
    });
    let pick: Vec<&ObjectResult> = spread(&ok, count).into_iter().copied().collect();
    if pick.is_empty() {
        return Ok(());
    }
    let m = methods
        .iter()
        .find(|m| m.name() == method)
        .ok_or_else(|| EvalError::Input(format!("no method {method}")))?;
    let (manifest, sensor) = open_dataset(&spec.data)?;
    let mut meshes = Vec::new();
    for x in &pick {
        let (scans, sp) = scans_of(spec, &x.object)?;
        let mp = DatasetManifest::mesh_path(&spec.data, &x.object);
        let gt = read_mesh(&mp).map_err(|e| ferr(&mp, e))?;
        let idx = view_subset(spec.seed, &x.object, scans.fields.len(), views);
        let rec = reconstruct(m, spec, prior, &sensor, manifest.prior.d_max, &scans, &idx)
            .map_err(|e| ferr(&sp, e))?;
        meshes.push((gt, rec));
    }
    let pairs: Vec<proximity3d_render::figures::GalleryPair> = pick
        .iter()
        .zip(&meshes)
        .map(|(x, (gt, rec))| {
            let mt = x.metrics.as_ref();
            proximity3d_render::figures::GalleryPair {
                truth: gt,
                result: rec,
                truth_caption: short_name(&x.object, 26),
                result_caption: mt.map_or(String::new(), |m| {
                    format!("{:.4} {:.3} {:.4}", m.cd_l2, m.emd, m.surface_error)
                }),
            }
        })
        .collect();
    proximity3d_render::figures::gallery(&pairs, 6, 240, [0.35, 0.55, 0.85])
        .save_png(path)
        .map_err(|e| ferr(path, e))
}

#[cfg(test)]
mod tests {
    use super::{short_name, spread};

    #[test]
    fn captions_keep_the_object_part_of_a_name() {
        assert_eq!(
            short_name("val__ocrtoc_urdf_models__black_marker", 26),
            "black_marker"
        );
        assert_eq!(short_name("sphere_03", 26), "sphere_03");
        assert_eq!(short_name("a__abcdefghij", 4), "ghij");
    }

    #[test]
    fn a_spread_runs_from_the_best_to_the_worst() {
        let v: Vec<usize> = (0..10).collect();
        assert_eq!(spread(&v, 4), [&0, &3, &6, &9]);
        assert_eq!(spread(&v, 1), [&0]);
        assert_eq!(spread(&v, 20).len(), 10);
        assert!(spread(&v[..0], 3).is_empty());
    }
}
