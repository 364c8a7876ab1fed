use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::read_mesh;
use proximity3d_model::extract::oracle;
use proximity3d_model::LatentGrid;
use rayon::prelude::*;
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum PriorCommand {
    /// Encode a mesh with the prior and decode it again; OUT is in MESH's own
    /// frame and units.
    Roundtrip {
        #[arg(long)]
        mesh: PathBuf,
        /// A prior (model.toml + weights.safetensors); default: the bundled one.
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Voxels per workspace side of the extraction (128, or 64 for speed).
        #[arg(long, default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION)]
        resolution: usize,
        #[arg(long)]
        json: bool,
    },
    /// Encode a mesh (normalised to the model's object size) to a latent file.
    Encode {
        #[arg(long)]
        mesh: PathBuf,
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output latent (.safetensors: cells, features, state).
        #[arg(long)]
        out: PathBuf,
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
        #[arg(long, default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION)]
        resolution: usize,
        #[arg(long)]
        json: bool,
    },
    /// The extraction oracle: each mesh's true signed distance through the prior's
    /// mesh extraction (support of the 8³ latent, sparse marching cubes). It is
    /// the best any decoder can do at that resolution; printed with the sampling
    /// floor.
    Oracle {
        /// Mesh files or folders of meshes.
        #[arg(required = true)]
        meshes: Vec<PathBuf>,
        /// Voxels per workspace side (128 by default, 64 as the fast option).
        #[arg(long, default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION)]
        resolution: usize,
        /// Object size before extraction (m), as the datasets normalise.
        #[arg(long, default_value_t = 0.10)]
        object_size: f64,
        #[arg(long)]
        json: bool,
    },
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
            json,
        } => {
            anyhow::ensure!(
                (16..=512).contains(&resolution),
                "--resolution must be within 16..=512"
            );
            let prior = load_prior(model)?;
            let m = read_mesh(&mesh)?;
            let t = std::time::Instant::now();
            let r = prior
                .roundtrip(&m, resolution)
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
            json,
        } => {
            let prior = load_prior(model)?;
            let mut m = read_mesh(&mesh)?;
            m.normalize(prior.file.object_size)?;
            let z = prior.encode(&m)?;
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
            anyhow::ensure!(
                (16..=512).contains(&resolution),
                "--resolution must be within 16..=512"
            );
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
        PriorCommand::Oracle {
            meshes,
            resolution,
            object_size,
            json,
        } => {
            anyhow::ensure!(
                (16..=512).contains(&resolution),
                "--resolution must be within 16..=512"
            );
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
