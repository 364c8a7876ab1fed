use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::read_mesh;
use proximity3d_model::extract::oracle;
use proximity3d_model::prior::RefineOptions;
use proximity3d_model::LatentGrid;
use rayon::prelude::*;
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum PriorCommand {
    /// Encode a mesh with the prior (the encoder, then --refine steps of latent
    /// refinement) and decode it again; OUT is in MESH's own frame and units.
    Roundtrip {
        #[arg(long)]
        mesh: PathBuf,
        /// A prior (model.toml + weights.safetensors); default: the bundled one.
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Voxels per workspace side of the extraction (128, or 64 for speed).
        #[arg(
            long,
            default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION,
            value_parser = super::extraction_resolution
        )]
        resolution: usize,
        #[command(flatten)]
        refine: RefineArg,
        #[arg(long)]
        json: bool,
    },
    /// Encode a mesh (normalised to the model's object size) to a latent file:
    /// the encoder's latent, refined for --refine steps.
    Encode {
        #[arg(long)]
        mesh: PathBuf,
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output latent (.safetensors: cells, features, state).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        refine: RefineArg,
        #[arg(long)]
        json: bool,
    },
    /// Decode a latent file to a mesh (in the object frame, metres).
    Decode {
        #[arg(long)]
        latent: PathBuf,
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(
            long,
            default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION,
            value_parser = super::extraction_resolution
        )]
        resolution: usize,
        #[arg(long)]
        json: bool,
    },
    /// Round-trip quality: each mesh (normalised to the model's object size)
    /// encoded (and refined) and decoded, against itself, beside the oracle at the same
    /// resolution and the sampling floor (docs/metrics.md). Writes roundtrip.csv,
    /// summary.json and gallery.png (originals above their round-trips) to --out.
    Eval(EvalArgs),
    /// The extraction oracle: each mesh's true signed distance through the prior's
    /// mesh extraction (support of the 8³ latent, sparse marching cubes). It is
    /// the best any decoder can do at that resolution; printed with the sampling
    /// floor.
    Oracle {
        /// Mesh files or folders of meshes.
        #[arg(required = true)]
        meshes: Vec<PathBuf>,
        /// Voxels per workspace side (128 by default, 64 as the fast option).
        #[arg(
            long,
            default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION,
            value_parser = super::extraction_resolution
        )]
        resolution: usize,
        /// Object size before extraction (m), as the datasets normalise.
        #[arg(long, default_value_t = 0.10)]
        object_size: f64,
        #[arg(long)]
        json: bool,
    },
}

/// `--refine`, shared by roundtrip, encode and eval.
#[derive(clap::Args)]
pub struct RefineArg {
    /// Steps of latent refinement: the encoder's latent fitted further to the
    /// mesh's own signed distances through the frozen decoder (Adam on the latent
    /// alone, about 50 ms a step on 2 cores; docs/prior.md). 0: the encoder's
    /// latent as it is.
    #[arg(long = "refine", value_name = "STEPS", default_value_t = RefineOptions::default().steps)]
    steps: usize,
}

impl RefineArg {
    /// The refinement of `--refine STEPS`, otherwise the defaults.
    fn options(&self) -> RefineOptions {
        RefineOptions {
            steps: self.steps,
            ..RefineOptions::default()
        }
    }
}

/// The arguments of `prior eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// Mesh files or folders of meshes.
    meshes: Vec<PathBuf>,
    /// Also this many held-out procedural shapes (seeds the training never drew).
    #[arg(long, default_value_t = 0)]
    procedural: usize,
    #[arg(long)]
    model: Option<PathBuf>,
    #[arg(
        long,
        default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION,
        value_parser = super::extraction_resolution
    )]
    resolution: usize,
    /// Objects in the gallery, spread from the best to the worst round-trip.
    #[arg(long, default_value_t = 24)]
    gallery: usize,
    #[command(flatten)]
    refine: RefineArg,
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    json: bool,
}

/// One object of `prior eval`.
#[derive(Serialize)]
struct EvalRow {
    name: String,
    roundtrip: Metrics,
    oracle: Metrics,
    floor: Metrics,
    /// Connected components of the round-trip and of the oracle (a part lost
    /// shows as fewer components in the round-trip).
    components: usize,
    oracle_components: usize,
    /// Parts of the oracle (components with at least 1 % of its area) that the
    /// round-trip misses: under half of their faces within 2 mm of it.
    lost_parts: usize,
    watertight: bool,
    active_cells: usize,
    /// Encoder plus latent refinement.
    encode_seconds: f64,
    decode_seconds: f64,
}

#[derive(Serialize)]
struct EvalSet {
    set: String,
    objects: usize,
    mean_cd_l2: f64,
    median_cd_l2: f64,
    mean_oracle_cd_l2: f64,
    median_oracle_cd_l2: f64,
    mean_floor_cd_l2: f64,
    mean_emd: f64,
    mean_oracle_emd: f64,
    mean_floor_emd: f64,
    mean_surface_error: f64,
    mean_oracle_surface_error: f64,
    mean_floor_surface_error: f64,
    fewer_parts_than_oracle: Vec<String>,
    /// Objects that miss a part the oracle keeps (see `EvalRow::lost_parts`).
    lost_parts: Vec<String>,
    median_encode_seconds: f64,
    median_decode_seconds: f64,
}

/// The oracle's significant components that `rt` does not cover (`tol` in metres).
fn lost_parts(
    oracle: &proximity3d_geometry::TriMesh,
    rt: &proximity3d_geometry::TriMesh,
    tol: f64,
) -> usize {
    let (labels, n) = oracle.components();
    let total = oracle.area().max(1e-30);
    let mut faces: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (f, &l) in labels.iter().enumerate() {
        faces[l as usize].push(f);
    }
    let bvh = (!rt.faces.is_empty()).then(|| proximity3d_geometry::MeshBvh::new(rt.clone()));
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

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn eval_set(set: &str, rows: &[&EvalRow]) -> EvalSet {
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EvalRow) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
    EvalSet {
        set: set.into(),
        objects: rows.len(),
        mean_cd_l2: mean(&|r| r.roundtrip.cd_l2),
        median_cd_l2: median(rows.iter().map(|r| r.roundtrip.cd_l2).collect()),
        mean_oracle_cd_l2: mean(&|r| r.oracle.cd_l2),
        median_oracle_cd_l2: median(rows.iter().map(|r| r.oracle.cd_l2).collect()),
        mean_floor_cd_l2: mean(&|r| r.floor.cd_l2),
        mean_emd: mean(&|r| r.roundtrip.emd),
        mean_oracle_emd: mean(&|r| r.oracle.emd),
        mean_floor_emd: mean(&|r| r.floor.emd),
        mean_surface_error: mean(&|r| r.roundtrip.surface_error),
        mean_oracle_surface_error: mean(&|r| r.oracle.surface_error),
        mean_floor_surface_error: mean(&|r| r.floor.surface_error),
        fewer_parts_than_oracle: rows
            .iter()
            .filter(|r| r.components < r.oracle_components)
            .map(|r| r.name.clone())
            .collect(),
        lost_parts: rows
            .iter()
            .filter(|r| r.lost_parts > 0)
            .map(|r| r.name.clone())
            .collect(),
        median_encode_seconds: median(rows.iter().map(|r| r.encode_seconds).collect()),
        median_decode_seconds: median(rows.iter().map(|r| r.decode_seconds).collect()),
    }
}

#[derive(Serialize)]
struct Row {
    mesh: PathBuf,
    oracle: Metrics,
    floor: Metrics,
}

#[derive(Serialize)]
struct Summary {
    resolution: usize,
    object_size: f64,
    meshes: usize,
    mean_cd_l2: f64,
    median_cd_l2: f64,
    mean_floor_cd_l2: f64,
    mean_emd: f64,
    mean_surface_error: f64,
    rows: Vec<Row>,
}

fn load_prior(model: Option<PathBuf>) -> Result<proximity3d_model::prior::Prior> {
    let dir = match model {
        Some(d) => d,
        None => super::bundled_model("prior")?,
    };
    Ok(proximity3d_model::prior::Prior::load(&dir)?)
}

pub fn run(c: PriorCommand) -> Result<()> {
    match c {
        PriorCommand::Roundtrip {
            mesh,
            model,
            out,
            resolution,
            refine,
            json,
        } => {
            let prior = load_prior(model)?;
            let m = read_mesh(&mesh)?;
            let t = std::time::Instant::now();
            let r = prior
                .roundtrip(&m, resolution, &refine.options())
                .with_context(|| format!("round-tripping {}", mesh.display()))?;
            let secs = t.elapsed().as_secs_f64();
            proximity3d_geometry::write_mesh(&out, &r)?;
            let rep = r.report();
            if json {
                return super::print_json(
                    &serde_json::json!({"mesh": mesh, "out": out, "faces": rep.faces, "watertight": rep.watertight, "seconds": secs}),
                );
            }
            println!(
                "wrote {} ({} faces, watertight {}) in {:.2} s",
                out.display(),
                rep.faces,
                rep.watertight,
                secs
            );
            Ok(())
        }
        PriorCommand::Encode {
            mesh,
            model,
            out,
            refine,
            json,
        } => {
            let prior = load_prior(model)?;
            let mut m = read_mesh(&mesh)?;
            m.normalize(prior.file.object_size)?;
            let z = prior
                .encode_refined(&m, &refine.options())
                .with_context(|| format!("encoding {}", mesh.display()))?;
            z.save(&out)?;
            if json {
                return super::print_json(
                    &serde_json::json!({"mesh": mesh, "out": out, "active_cells": z.cells.len(), "width": z.width}),
                );
            }
            println!(
                "wrote {} ({} active cells × {} features)",
                out.display(),
                z.cells.len(),
                z.width
            );
            Ok(())
        }
        PriorCommand::Decode {
            latent,
            model,
            out,
            resolution,
            json,
        } => {
            let prior = load_prior(model)?;
            let z = proximity3d_model::prior::Latent::load(&latent)?;
            anyhow::ensure!(
                z.grid == prior.file.grid && z.width == prior.file.net.latent,
                "{}: the latent's grid or width does not match the model",
                latent.display()
            );
            let m = prior.decode(&z, resolution);
            proximity3d_geometry::write_mesh(&out, &m)?;
            if json {
                return super::print_json(
                    &serde_json::json!({"latent": latent, "out": out, "faces": m.faces.len()}),
                );
            }
            println!("wrote {} ({} faces)", out.display(), m.faces.len());
            Ok(())
        }
        PriorCommand::Eval(a) => prior_eval(a),
        PriorCommand::Oracle {
            meshes,
            resolution,
            object_size,
            json,
        } => {
            let mut files = Vec::new();
            for m in &meshes {
                if m.is_dir() {
                    files.extend(proximity3d_sim::dataset::mesh_files(m)?);
                } else {
                    files.push(m.clone());
                }
            }
            let grid = LatentGrid::default();
            let opts = MetricOptions::default();
            let pb = super::progress(files.len() as u64, "oracle");
            let rows: Vec<Row> = files
                .par_iter()
                .map(|f| -> Result<Row> {
                    let mut gt = read_mesh(f)?;
                    gt.normalize(object_size)
                        .with_context(|| format!("normalising {}", f.display()))?;
                    let o = oracle(&gt, &grid, resolution);
                    let row = Row {
                        mesh: f.clone(),
                        oracle: evaluate(&o, &gt, &opts)?,
                        floor: sampling_floor(&gt, &opts)?,
                    };
                    pb.inc(1);
                    Ok(row)
                })
                .collect::<Result<_>>()?;
            pb.finish_and_clear();
            let n = rows.len().max(1) as f64;
            let mut cds: Vec<f64> = rows.iter().map(|r| r.oracle.cd_l2).collect();
            cds.sort_by(f64::total_cmp);
            let s = Summary {
                resolution,
                object_size,
                meshes: rows.len(),
                mean_cd_l2: cds.iter().sum::<f64>() / n,
                median_cd_l2: cds.get(cds.len() / 2).copied().unwrap_or(0.0),
                mean_floor_cd_l2: rows.iter().map(|r| r.floor.cd_l2).sum::<f64>() / n,
                mean_emd: rows.iter().map(|r| r.oracle.emd).sum::<f64>() / n,
                mean_surface_error: rows.iter().map(|r| r.oracle.surface_error).sum::<f64>() / n,
                rows,
            };
            if json {
                return super::print_json(&s);
            }
            for r in &s.rows {
                println!(
                    "{:<60} CD-L2² {:.5} (floor {:.5})  EMD {:.4}  surface {:.5}",
                    r.mesh.display(),
                    r.oracle.cd_l2,
                    r.floor.cd_l2,
                    r.oracle.emd,
                    r.oracle.surface_error
                );
            }
            println!(
                "oracle at {}³ over {} meshes: CD-L2² mean {:.5}, median {:.5} (sampling floor {:.5}); EMD {:.4}; surface error {:.5}",
                s.resolution, s.meshes, s.mean_cd_l2, s.median_cd_l2, s.mean_floor_cd_l2, s.mean_emd, s.mean_surface_error
            );
            Ok(())
        }
    }
}

fn prior_eval(a: EvalArgs) -> Result<()> {
    let EvalArgs {
        meshes,
        procedural,
        model,
        resolution,
        gallery,
        refine,
        out,
        json,
    } = a;
    let refine = &refine.options();
    use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
    let prior = load_prior(model)?;
    let size = prior.file.object_size;
    let mut objects: Vec<(String, String, proximity3d_geometry::TriMesh)> = Vec::new();
    for m in &meshes {
        let files = if m.is_dir() {
            proximity3d_sim::dataset::mesh_files(m)?
        } else {
            vec![m.clone()]
        };
        for f in files {
            let name = f
                .file_stem()
                .map_or_else(|| f.display().to_string(), |s| s.to_string_lossy().into());
            objects.push(("meshes".into(), name, read_mesh(&f)?));
        }
    }
    // Held out: the training draws procedural seeds from a small range at seed 0.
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
        objects.push(("procedural".into(), format!("{}_{seed}", f.name()), mesh));
    }
    anyhow::ensure!(!objects.is_empty(), "no meshes to evaluate");
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let grid = prior.file.grid;
    let opts = MetricOptions::default();
    let pb = super::progress(objects.len() as u64, "round-trip");
    let mut rows = Vec::new();
    let mut pictures = Vec::new();
    for (set, name, mesh) in &objects {
        let mut gt = mesh.clone();
        gt.normalize(size)
            .with_context(|| format!("normalising {name}"))?;
        let t = std::time::Instant::now();
        let z = prior
            .encode_refined(&gt, refine)
            .with_context(|| format!("encoding {name}"))?;
        let encode_seconds = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let rt = prior.decode(&z, resolution);
        let decode_seconds = t.elapsed().as_secs_f64();
        let o = oracle(&gt, &grid, resolution);
        let (rr, orep) = (rt.report(), o.report());
        let row = EvalRow {
            name: name.clone(),
            roundtrip: evaluate(&rt, &gt, &opts).with_context(|| format!("{name}: round-trip"))?,
            oracle: evaluate(&o, &gt, &opts).with_context(|| format!("{name}: oracle"))?,
            floor: sampling_floor(&gt, &opts)?,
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
        pb.inc(1);
    }
    pb.finish_and_clear();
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
    for (set, r) in &rows {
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
    let csv = w.into_inner()?;
    proximity3d_geometry::io::atomic_write(&out.join("roundtrip.csv"), &csv)?;
    let mut sets = Vec::new();
    for set in ["meshes", "procedural"] {
        let rs: Vec<&EvalRow> = rows
            .iter()
            .filter(|(s, _)| s == set)
            .map(|(_, r)| r)
            .collect();
        if !rs.is_empty() {
            sets.push(eval_set(set, &rs));
        }
    }
    // Gallery: objects spread from the best to the worst CD-L2², each original
    // (grey) above its round-trip (orange).
    let mut order: Vec<usize> = (0..rows.len()).collect();
    order.sort_by(|&a, &b| {
        rows[a]
            .1
            .roundtrip
            .cd_l2
            .total_cmp(&rows[b].1.roundtrip.cd_l2)
    });
    let k = gallery.min(order.len());
    let pick: Vec<usize> = (0..k)
        .map(|i| {
            order[if k > 1 {
                i * (order.len() - 1) / (k - 1)
            } else {
                0
            }]
        })
        .collect();
    let pairs: Vec<proximity3d_render::figures::GalleryPair> = pick
        .iter()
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
        .save_png(&out.join("gallery.png"))?;
    let summary = serde_json::json!({
        "resolution": resolution,
        "refine": refine,
        "object_size": size,
        "points": opts.points,
        "emd_points": opts.emd_points,
        "sets": sets,
        "rows": rows.iter().map(|(s, r)| serde_json::json!({"set": s, "row": r})).collect::<Vec<_>>(),
    });
    proximity3d_geometry::io::atomic_write(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    if json {
        return super::print_json(
            &serde_json::json!({"resolution": resolution, "refine": refine, "sets": sets, "out": out}),
        );
    }
    for s in &sets {
        println!(
            "{} ({} objects) at {}³: CD-L2² mean {:.5} median {:.5} (oracle {:.5} / {:.5}, floor {:.5}); EMD {:.4} (oracle {:.4}, floor {:.4}); surface error {:.5} (oracle {:.5}, floor {:.5}); parts the oracle keeps but the round-trip misses: {:?}; encode {:.2} s, decode {:.2} s median",
            s.set, s.objects, resolution, s.mean_cd_l2, s.median_cd_l2, s.mean_oracle_cd_l2, s.median_oracle_cd_l2,
            s.mean_floor_cd_l2, s.mean_emd, s.mean_oracle_emd, s.mean_floor_emd, s.mean_surface_error,
            s.mean_oracle_surface_error, s.mean_floor_surface_error, s.lost_parts, s.median_encode_seconds, s.median_decode_seconds
        );
    }
    println!(
        "wrote {}/roundtrip.csv, summary.json, gallery.png",
        out.display()
    );
    Ok(())
}
