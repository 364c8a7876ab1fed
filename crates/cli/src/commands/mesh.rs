use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::{read_mesh, write_mesh};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum MeshCommand {
    /// Topology and orientation: watertightness, components, signed volume.
    Info {
        /// A mesh file (.obj, .stl, .ply, .off).
        file: PathBuf,
        /// Print one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Convert between formats (the output format follows the extension:
    /// .ply binary, .obj, .glb). Coincident vertices are merged.
    Convert {
        /// The mesh to read (OBJ, STL, PLY or OFF).
        input: PathBuf,
        /// The mesh to write (.ply, .obj or .glb).
        output: PathBuf,
        /// Centre the bounding box and scale the longest side to SIZE metres (ARCHITECTURE.md §2).
        #[arg(long, value_name = "SIZE")]
        normalize: Option<f64>,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Info {
    file: PathBuf,
    #[serde(flatten)]
    report: proximity3d_geometry::MeshReport,
}

pub fn run(c: MeshCommand) -> Result<()> {
    match c {
        MeshCommand::Info { file, json } => {
            let m = read_mesh(&file)?;
            let r = m.report();
            if json {
                return super::print_json(&Info { file, report: r });
            }
            let ext: Vec<String> = (0..3)
                .map(|k| format!("{:.4}", r.bbox_max[k] - r.bbox_min[k]))
                .collect();
            println!("{}", file.display());
            println!(
                "  vertices {}, faces {}, components {}",
                r.vertices, r.faces, r.components
            );
            println!(
                "  watertight {} (boundary edges {}, non-manifold {}, inconsistently wound {})",
                r.watertight, r.boundary_edges, r.non_manifold_edges, r.inconsistent_edges
            );
            println!(
                "  signed volume {:.6e} ({}), area {:.6e}, bbox size {} (file units)",
                r.signed_volume,
                if r.signed_volume > 0.0 {
                    "outward"
                } else {
                    "inward or open"
                },
                r.area,
                ext.join(" × ")
            );
            Ok(())
        }
        MeshCommand::Convert {
            input,
            output,
            normalize,
            json,
        } => {
            super::check_output("OUT", &output, super::Output::Mesh)?;
            let mut m = read_mesh(&input)?;
            if let Some(s) = normalize {
                anyhow::ensure!(
                    s > 0.0 && s.is_finite(),
                    "--normalize needs a positive size in metres"
                );
                m.normalize(s)
                    .with_context(|| format!("normalising {}", input.display()))?;
            }
            write_mesh(&output, &m)?;
            if json {
                return super::print_json(&serde_json::json!({
                    "input": input, "output": output, "vertices": m.vertices.len(), "faces": m.faces.len()
                }));
            }
            println!(
                "wrote {} ({} vertices, {} faces)",
                output.display(),
                m.vertices.len(),
                m.faces.len()
            );
            Ok(())
        }
    }
}
