use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_eval::prior_eval;
use proximity3d_geometry::metrics::MetricOptions;
use proximity3d_geometry::read_mesh;
use proximity3d_model::prior::RefineOptions;

#[derive(clap::Subcommand)]
pub enum PriorCommand {
    /// Encode a mesh with the prior (the encoder, then --refine steps of latent
    /// refinement) and decode it again; OUT is in MESH's own frame and units.
    Roundtrip {
        /// The mesh to round-trip.
        #[arg(long)]
        mesh: PathBuf,
        /// A prior (model.toml + weights.safetensors); default: the bundled one.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output mesh (.ply, .obj or .glb).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        resolution: super::ResolutionArg,
        #[command(flatten)]
        refine: RefineArg,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Encode a mesh (normalised to the model's object size) to a latent file:
    /// the encoder's latent, refined for --refine steps.
    Encode {
        /// The mesh to encode.
        #[arg(long)]
        mesh: PathBuf,
        /// A prior (model.toml + weights.safetensors); default: the bundled one.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output latent (.safetensors: cells, features, state).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        refine: RefineArg,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Decode a latent file to a mesh (in the object frame, metres).
    Decode {
        /// A latent file (`prior encode`).
        #[arg(long)]
        latent: PathBuf,
        /// A prior (model.toml + weights.safetensors); default: the bundled one.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output mesh (.ply, .obj or .glb).
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        resolution: super::ResolutionArg,
        /// Print the result as one JSON object on stdout.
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
        #[command(flatten)]
        resolution: super::ResolutionArg,
        /// Object size before extraction (m), as the datasets normalise.
        #[arg(long, default_value_t = 0.10)]
        object_size: f64,
        /// Print the result as one JSON object on stdout.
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
    /// A prior (model.toml + weights.safetensors); default: the bundled one.
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    resolution: super::ResolutionArg,
    /// Objects in the gallery, spread from the best to the worst round-trip.
    #[arg(long, default_value_t = 24)]
    gallery: usize,
    #[command(flatten)]
    refine: RefineArg,
    /// Output folder: roundtrip.csv, summary.json, gallery.png.
    #[arg(long)]
    out: PathBuf,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// The prior of `--model`, or the bundled one.
fn load_prior(model: Option<PathBuf>) -> Result<proximity3d_model::prior::Prior> {
    super::PriorArg { dir: model }.load()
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
            super::check_output("--out", &out, super::Output::Mesh)?;
            let prior = load_prior(model)?;
            let m = read_mesh(&mesh)?;
            let t = std::time::Instant::now();
            let r = prior
                .roundtrip(&m, resolution.voxels, &refine.options())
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
            super::check_output("--out", &out, super::Output::Ext(&["safetensors"]))?;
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
            super::check_output("--out", &out, super::Output::Mesh)?;
            let prior = load_prior(model)?;
            let z = proximity3d_model::prior::Latent::load(&latent)?;
            anyhow::ensure!(
                z.grid == prior.file.grid && z.width == prior.file.net.latent,
                "{}: the latent's grid or width does not match the model",
                latent.display()
            );
            let m = prior.decode(&z, resolution.voxels);
            anyhow::ensure!(
                !m.faces.is_empty(),
                "{}: the latent decodes to no surface ({} active cells)",
                latent.display(),
                z.cells.len()
            );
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
            let files = prior_eval::mesh_files(&meshes)?;
            let pb = super::progress(files.len() as u64, "oracle");
            let s = prior_eval::oracle_eval(&files, resolution.voxels, object_size, &|| pb.inc(1))?;
            pb.finish_and_clear();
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
    let prior = load_prior(model)?;
    let objects = prior_eval::objects(&meshes, procedural, prior.file.object_size)?;
    let spec = prior_eval::Spec {
        resolution: resolution.voxels,
        refine: refine.options(),
        gallery,
        metrics: MetricOptions::default(),
    };
    let pb = super::progress(objects.len() as u64, "round-trip");
    let report = prior_eval::run(&prior, &objects, &spec, &out, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let (sets, refine) = (&report.sets, &spec.refine);
    if json {
        return super::print_json(
            &serde_json::json!({"resolution": resolution.voxels, "refine": refine, "sets": sets, "out": out}),
        );
    }
    for s in sets {
        println!(
            "{} ({} objects) at {}³: CD-L2² mean {:.5} median {:.5} (oracle {:.5} / {:.5}, floor {:.5}); EMD {:.4} (oracle {:.4}, floor {:.4}); surface error {:.5} (oracle {:.5}, floor {:.5}); parts the oracle keeps but the round-trip misses: {:?}; encode {:.2} s, decode {:.2} s median",
            s.set, s.objects, resolution.voxels, s.mean_cd_l2, s.median_cd_l2, s.mean_oracle_cd_l2, s.median_oracle_cd_l2,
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
