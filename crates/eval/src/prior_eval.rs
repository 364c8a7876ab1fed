//! The shape prior's round-trip harness: each mesh (normalised to the prior's
//! object size) encoded, refined and decoded, and scored against itself beside
//! the extraction oracle at the same resolution and the sampling floor; and the
//! oracle alone over a set of meshes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::{read_mesh, MeshBvh, TriMesh};
use proximity3d_model::extract::oracle;
use proximity3d_model::prior::{Prior, RefineOptions};
use proximity3d_model::LatentGrid;
use rayon::prelude::*;
use serde::Serialize;

use crate::gallery::spread;
use crate::{ferr, EvalError};

/// One object to round-trip.
pub struct Object {
    /// `meshes` (files) or `procedural` (held-out shapes).
    pub set: String,
    /// The file's stem, or the family and seed.
    pub name: String,
    /// Where it came from, for messages: the file, or `procedural FAMILY_SEED`.
    pub source: String,
    /// As read or generated, before normalisation.
    pub mesh: TriMesh,
}

/// The mesh files named by `paths`: each file itself, and every mesh in a folder.
pub fn mesh_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, EvalError> {
    let mut files = Vec::new();
    for m in paths {
        if m.is_dir() {
            files.extend(proximity3d_sim::dataset::mesh_files(m).map_err(|e| ferr(m, e))?);
        } else {
            files.push(m.clone());
        }
    }
    Ok(files)
}

/// The objects of a round-trip evaluation: the meshes in `paths` (files or
/// folders), then `procedural` held-out procedural shapes of longest side `size`.
/// The held-out seeds start at 1,000,003: prior training draws its procedural
/// seeds from a small range at seed 0.
pub fn objects(paths: &[PathBuf], procedural: usize, size: f64) -> Result<Vec<Object>, EvalError> {
    let mut out = Vec::new();
    for f in mesh_files(paths)? {
        let name = f
            .file_stem()
            .map_or_else(|| f.display().to_string(), |s| s.to_string_lossy().into());
        let mesh = read_mesh(&f).map_err(|e| ferr(&f, e))?;
        out.push(Object {
            set: "meshes".into(),
            name,
            source: f.display().to_string(),
            mesh,
        });
    }
    for i in 0..procedural {
        let f = Family::for_index(i as u64);
        let seed = 1_000_003 + i as u64;
        let mesh = generate(
            f,
            seed,
            &ProceduralOptions {
                resolution: 96,
                size,
                rotate: true,
            },
        );
        out.push(Object {
            set: "procedural".into(),
            name: format!("{}_{seed}", f.name()),
            source: format!("procedural {}_{seed}", f.name()),
            mesh,
        });
    }
    Ok(out)
}

/// How to round-trip.
pub struct Spec {
    /// Voxels per workspace side of the extraction.
    pub resolution: usize,
    /// Latent refinement after the encoder.
    pub refine: RefineOptions,
    /// Objects in the gallery.
    pub gallery: usize,
    /// Point counts and seed of the metrics.
    pub metrics: MetricOptions,
}

/// One object's round-trip.
#[derive(Debug, Clone, Serialize)]
pub struct RoundtripRow {
    /// The object's name.
    pub name: String,
    /// The round-trip against the object.
    pub roundtrip: Metrics,
    /// The oracle (true SDF through the same extraction) against the object.
    pub oracle: Metrics,
    /// The object against an independent resampling of itself.
    pub floor: Metrics,
    /// Connected components of the round-trip and of the oracle (a part lost
    /// shows as fewer components in the round-trip).
    pub components: usize,
    /// Connected components of the oracle.
    pub oracle_components: usize,
    /// Parts of the oracle (components with at least 1 % of its area) that the
    /// round-trip misses: under half of their faces within 2 mm of it.
    pub lost_parts: usize,
    /// Whether the round-trip is closed and consistently wound.
    pub watertight: bool,
    /// Active cells of the latent.
    pub active_cells: usize,
    /// Encoder plus latent refinement.
    pub encode_seconds: f64,
    /// Decoding and extraction.
    pub decode_seconds: f64,
}

/// The summary of one set (`meshes` or `procedural`).
#[derive(Debug, Clone, Serialize)]
pub struct SetSummary {
    /// The set's name.
    pub set: String,
    /// Objects in it.
    pub objects: usize,
    /// Mean CD-L2² of the round-trips.
    pub mean_cd_l2: f64,
    /// Median CD-L2² of the round-trips.
    pub median_cd_l2: f64,
    /// Mean CD-L2² of the oracle.
    pub mean_oracle_cd_l2: f64,
    /// Median CD-L2² of the oracle.
    pub median_oracle_cd_l2: f64,
    /// Mean CD-L2² of the sampling floor.
    pub mean_floor_cd_l2: f64,
    /// Mean EMD of the round-trips.
    pub mean_emd: f64,
    /// Mean EMD of the oracle.
    pub mean_oracle_emd: f64,
    /// Mean EMD of the sampling floor.
    pub mean_floor_emd: f64,
    /// Mean surface error of the round-trips.
    pub mean_surface_error: f64,
    /// Mean surface error of the oracle.
    pub mean_oracle_surface_error: f64,
    /// Mean surface error of the sampling floor.
    pub mean_floor_surface_error: f64,
    /// Objects whose round-trip has fewer components than their oracle.
    pub fewer_parts_than_oracle: Vec<String>,
    /// Objects that miss a part the oracle keeps (see [`RoundtripRow::lost_parts`]).
    pub lost_parts: Vec<String>,
    /// Median encode (and refine) time.
    pub median_encode_seconds: f64,
    /// Median decode time.
    pub median_decode_seconds: f64,
}

/// What [`run`] measured.
pub struct Report {
    /// Every object's set and row, in input order.
    pub rows: Vec<(String, RoundtripRow)>,
    /// One summary per non-empty set.
    pub sets: Vec<SetSummary>,
}

/// The oracle's significant components that `rt` does not cover (`tol` in metres).
pub fn lost_parts(oracle: &TriMesh, rt: &TriMesh, tol: f64) -> usize {
    let (labels, n) = oracle.components();
    let total = oracle.area().max(1e-30);
    let mut faces: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (f, &l) in labels.iter().enumerate() {
        faces[l as usize].push(f);
    }
    let bvh = (!rt.faces.is_empty()).then(|| MeshBvh::new(rt.clone()));
    faces
        .iter()
        .filter(|fs| fs.iter().map(|&f| oracle.face_area(f)).sum::<f64>() >= 0.01 * total)
        .filter(|fs| {
            let Some(b) = &bvh else { return true };
            let step = (fs.len() / 400).max(1);
            let probe: Vec<usize> = fs.iter().copied().step_by(step).collect();
            let near = probe
                .iter()
                .filter(|&&f| {
                    let [p, q, r] = oracle.triangle(f);
                    b.closest_point_within((p + q + r) / 3.0, tol).is_some()
                })
                .count();
            2 * near < probe.len()
        })
        .count()
}

/// The middle value (the upper one of an even count); NaN when empty.
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn summarise(set: &str, rows: &[&RoundtripRow]) -> SetSummary {
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&RoundtripRow) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
    let med = |f: &dyn Fn(&RoundtripRow) -> f64| median(rows.iter().map(|r| f(r)).collect());
    let names = |f: &dyn Fn(&RoundtripRow) -> bool| {
        rows.iter()
            .filter(|r| f(r))
            .map(|r| r.name.clone())
            .collect()
    };
    SetSummary {
        set: set.into(),
        objects: rows.len(),
        mean_cd_l2: mean(&|r| r.roundtrip.cd_l2),
        median_cd_l2: med(&|r| r.roundtrip.cd_l2),
        mean_oracle_cd_l2: mean(&|r| r.oracle.cd_l2),
        median_oracle_cd_l2: med(&|r| r.oracle.cd_l2),
        mean_floor_cd_l2: mean(&|r| r.floor.cd_l2),
        mean_emd: mean(&|r| r.roundtrip.emd),
        mean_oracle_emd: mean(&|r| r.oracle.emd),
        mean_floor_emd: mean(&|r| r.floor.emd),
        mean_surface_error: mean(&|r| r.roundtrip.surface_error),
        mean_oracle_surface_error: mean(&|r| r.oracle.surface_error),
        mean_floor_surface_error: mean(&|r| r.floor.surface_error),
        fewer_parts_than_oracle: names(&|r| r.components < r.oracle_components),
        lost_parts: names(&|r| r.lost_parts > 0),
        median_encode_seconds: med(&|r| r.encode_seconds),
        median_decode_seconds: med(&|r| r.decode_seconds),
    }
}

fn input(name: &str, what: &str, e: impl std::fmt::Display) -> EvalError {
    EvalError::Input(format!("{name}: {what}: {e}"))
}

/// Round-trips every object through `prior` and writes `roundtrip.csv`,
/// `summary.json` and `gallery.png` (originals above their round-trips, spread
/// from the best CD-L2² to the worst) into `out`. `tick` is called after each
/// object.
pub fn run(
    prior: &Prior,
    objects: &[Object],
    spec: &Spec,
    out: &Path,
    tick: &dyn Fn(),
) -> Result<Report, EvalError> {
    if objects.is_empty() {
        return Err(EvalError::Input("no meshes to evaluate".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let size = prior.file.object_size;
    let grid = prior.file.grid;
    let opts = &spec.metrics;
    let mut rows = Vec::new();
    let mut pictures = Vec::new();
    for Object {
        set,
        name,
        source,
        mesh,
    } in objects
    {
        let mut gt = mesh.clone();
        gt.normalize(size)
            .map_err(|e| input(source, "normalising", e))?;
        let t = Instant::now();
        let z = prior
            .encode_refined(&gt, &spec.refine)
            .map_err(|e| input(source, "encoding", e))?;
        let encode_seconds = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let rt = prior.decode(&z, spec.resolution);
        let decode_seconds = t.elapsed().as_secs_f64();
        let o = oracle(&gt, &grid, spec.resolution);
        let (rr, orep) = (rt.report(), o.report());
        let row = RoundtripRow {
            name: name.clone(),
            roundtrip: evaluate(&rt, &gt, opts).map_err(|e| input(source, "round-trip", e))?,
            oracle: evaluate(&o, &gt, opts).map_err(|e| input(source, "oracle", e))?,
            floor: sampling_floor(&gt, opts).map_err(|e| input(source, "sampling floor", e))?,
            components: rr.components,
            oracle_components: orep.components,
            lost_parts: lost_parts(&o, &rt, 0.002 * size / 0.1),
            watertight: rr.watertight,
            active_cells: z.cells.len(),
            encode_seconds,
            decode_seconds,
        };
        rows.push((set.clone(), row));
        pictures.push((gt, rt));
        tick();
    }
    let mut sets = Vec::new();
    for set in ["meshes", "procedural"] {
        let rs: Vec<&RoundtripRow> = rows
            .iter()
            .filter(|(s, _)| s == set)
            .map(|(_, r)| r)
            .collect();
        if !rs.is_empty() {
            sets.push(summarise(set, &rs));
        }
    }
    let report = Report { rows, sets };
    let csv = roundtrip_csv(&report.rows).map_err(|e| ferr(out, e))?;
    write(&out.join("roundtrip.csv"), &csv)?;
    roundtrip_gallery(
        &report.rows,
        &pictures,
        spec.gallery,
        &out.join("gallery.png"),
    )?;
    let summary = serde_json::json!({
        "resolution": spec.resolution,
        "refine": spec.refine,
        "object_size": size,
        "points": opts.points,
        "emd_points": opts.emd_points,
        "sets": report.sets,
        "rows": report.rows.iter().map(|(s, r)| serde_json::json!({"set": s, "row": r})).collect::<Vec<_>>(),
    });
    let text = serde_json::to_string_pretty(&summary).map_err(|e| ferr(out, e))?;
    write(&out.join("summary.json"), text.as_bytes())?;
    Ok(report)
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), EvalError> {
    proximity3d_geometry::io::atomic_write(path, bytes).map_err(|e| ferr(path, e))
}

/// `roundtrip.csv`: one line per object.
fn roundtrip_csv(rows: &[(String, RoundtripRow)]) -> Result<Vec<u8>, csv::Error> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "set",
        "name",
        "cd_l2",
        "oracle_cd_l2",
        "floor_cd_l2",
        "emd",
        "oracle_emd",
        "floor_emd",
        "surface_error",
        "oracle_surface_error",
        "components",
        "oracle_components",
        "lost_parts",
        "watertight",
        "active_cells",
        "encode_s",
        "decode_s",
    ])?;
    for (set, r) in rows {
        w.write_record([
            set.clone(),
            r.name.clone(),
            format!("{:.6}", r.roundtrip.cd_l2),
            format!("{:.6}", r.oracle.cd_l2),
            format!("{:.6}", r.floor.cd_l2),
            format!("{:.5}", r.roundtrip.emd),
            format!("{:.5}", r.oracle.emd),
            format!("{:.5}", r.floor.emd),
            format!("{:.6}", r.roundtrip.surface_error),
            format!("{:.6}", r.oracle.surface_error),
            r.components.to_string(),
            r.oracle_components.to_string(),
            r.lost_parts.to_string(),
            r.watertight.to_string(),
            r.active_cells.to_string(),
            format!("{:.3}", r.encode_seconds),
            format!("{:.3}", r.decode_seconds),
        ])?;
    }
    w.into_inner().map_err(|e| e.into_error().into())
}

/// Objects spread from the best to the worst CD-L2², each original (grey) above
/// its round-trip (orange).
fn roundtrip_gallery(
    rows: &[(String, RoundtripRow)],
    pictures: &[(TriMesh, TriMesh)],
    count: usize,
    path: &Path,
) -> Result<(), EvalError> {
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| {
        rows[a]
            .1
            .roundtrip
            .cd_l2
            .total_cmp(&rows[b].1.roundtrip.cd_l2)
    });
    let pairs: Vec<proximity3d_render::figures::GalleryPair> = spread(&order, count)
        .into_iter()
        .map(|&i| {
            let r = &rows[i].1;
            proximity3d_render::figures::GalleryPair {
                truth: &pictures[i].0,
                result: &pictures[i].1,
                truth_caption: r.name.chars().take(24).collect(),
                result_caption: format!(
                    "CD {:.4} (oracle {:.4})",
                    r.roundtrip.cd_l2, r.oracle.cd_l2
                ),
            }
        })
        .collect();
    proximity3d_render::figures::gallery(&pairs, 8, 220, [0.9, 0.55, 0.3])
        .save_png(path)
        .map_err(|e| ferr(path, e))
}

/// One mesh through the oracle.
#[derive(Debug, Clone, Serialize)]
pub struct OracleRow {
    /// The mesh file.
    pub mesh: PathBuf,
    /// The oracle against the mesh.
    pub oracle: Metrics,
    /// The mesh against an independent resampling of itself.
    pub floor: Metrics,
}

/// The oracle over a set of meshes.
#[derive(Debug, Clone, Serialize)]
pub struct OracleSummary {
    /// Voxels per workspace side.
    pub resolution: usize,
    /// Longest side of each mesh after normalisation (m).
    pub object_size: f64,
    /// Meshes measured.
    pub meshes: usize,
    /// Mean CD-L2² of the oracle.
    pub mean_cd_l2: f64,
    /// Median CD-L2² of the oracle.
    pub median_cd_l2: f64,
    /// Mean CD-L2² of the sampling floor.
    pub mean_floor_cd_l2: f64,
    /// Mean EMD of the oracle.
    pub mean_emd: f64,
    /// Mean surface error of the oracle.
    pub mean_surface_error: f64,
    /// Every mesh's figures.
    pub rows: Vec<OracleRow>,
}

/// Each mesh file's true signed distance through the prior's extraction (the
/// support of the default 8³ latent, sparse marching cubes) at `resolution`,
/// after normalising it to `object_size`: the best any decoder can do there.
/// Runs in parallel; `tick` is called after each mesh.
pub fn oracle_eval(
    files: &[PathBuf],
    resolution: usize,
    object_size: f64,
    tick: &(dyn Fn() + Sync),
) -> Result<OracleSummary, EvalError> {
    let grid = LatentGrid::default();
    let opts = MetricOptions::default();
    let rows: Vec<OracleRow> = files
        .par_iter()
        .map(|f| -> Result<OracleRow, EvalError> {
            let mut gt = read_mesh(f).map_err(|e| ferr(f, e))?;
            gt.normalize(object_size)
                .map_err(|e| ferr(f, format!("normalising: {e}")))?;
            let o = oracle(&gt, &grid, resolution);
            let row = OracleRow {
                mesh: f.clone(),
                oracle: evaluate(&o, &gt, &opts).map_err(|e| ferr(f, e))?,
                floor: sampling_floor(&gt, &opts).map_err(|e| ferr(f, e))?,
            };
            tick();
            Ok(row)
        })
        .collect::<Result<_, _>>()?;
    let n = rows.len().max(1) as f64;
    let mut cds: Vec<f64> = rows.iter().map(|r| r.oracle.cd_l2).collect();
    cds.sort_by(f64::total_cmp);
    Ok(OracleSummary {
        resolution,
        object_size,
        meshes: rows.len(),
        mean_cd_l2: cds.iter().sum::<f64>() / n,
        median_cd_l2: cds.get(cds.len() / 2).copied().unwrap_or(0.0),
        mean_floor_cd_l2: rows.iter().map(|r| r.floor.cd_l2).sum::<f64>() / n,
        mean_emd: rows.iter().map(|r| r.oracle.emd).sum::<f64>() / n,
        mean_surface_error: rows.iter().map(|r| r.oracle.surface_error).sum::<f64>() / n,
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::median;

    #[test]
    fn the_median_takes_the_middle_or_the_upper_middle() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(Vec::new()).is_nan());
    }
}
