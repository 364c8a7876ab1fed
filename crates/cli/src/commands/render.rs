use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_render::figures;

#[derive(clap::Subcommand)]
pub enum RenderCommand {
    /// A scans file: the sensor poses around the object and the strongest fields
    /// (or one view's field with --view).
    Scans {
        /// The scans file (.safetensors or .json).
        scans: PathBuf,
        /// The object mesh in the frame of the poses (simulate --save-mesh, or a
        /// dataset's objects/ID.ply).
        #[arg(long)]
        mesh: PathBuf,
        /// hemisphere, palm, elbow, or a manifold file; must match the scans.
        #[arg(long, default_value = "hemisphere")]
        sensor: String,
        /// Draw only this view's field.
        #[arg(long)]
        view: Option<usize>,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
    /// A shaded mesh.
    Mesh {
        /// The mesh (OBJ, STL, PLY or OFF).
        mesh: PathBuf,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Image width in pixels.
        #[arg(long, default_value_t = 800)]
        width: usize,
        /// Image height in pixels.
        #[arg(long, default_value_t = 640)]
        height: usize,
    },
    /// Meshes in rows, for comparison figures: each row is drawn from one camera
    /// framed on its first mesh (the ground truth, in grey), so the others show
    /// at its scale; e.g. `--row truth.ply=object,a.ply=palm,b.ply=elbow`.
    Grid {
        /// One row: comma-separated MESH or MESH=CAPTION (repeatable, one row each;
        /// captions cannot hold commas).
        #[arg(long = "row", required = true)]
        rows: Vec<String>,
        /// Panel size in pixels (square).
        #[arg(long, default_value_t = 360)]
        size: usize,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
}

pub fn run(c: RenderCommand) -> Result<()> {
    match c {
        RenderCommand::Scans {
            scans,
            mesh,
            sensor,
            view,
            out,
        } => {
            super::check_output("--out", &out, super::Output::Png)?;
            let set = proximity3d_sim::ScanSet::read(&scans)?;
            let sensor = super::load_sensor(&sensor)?;
            set.check_sensor(&sensor)
                .with_context(|| format!("drawing {}", scans.display()))?;
            let m = proximity3d_geometry::read_mesh(&mesh)?;
            let canvas = match view {
                Some(i) => {
                    let f = set.fields.get(i).with_context(|| {
                        format!("--view {i}: the scans have {} views", set.views())
                    })?;
                    let vmax = f.iter().fold(1e-6f32, |a, &b| a.max(b)) as f64;
                    figures::field(
                        &sensor,
                        f,
                        vmax,
                        &format!("{} view {i}", scans.display()),
                        800,
                        640,
                    )
                }
                None => super::simulate::picture(&set, &sensor, &m),
            };
            canvas.save_png(&out)?;
            println!("wrote {}", out.display());
            Ok(())
        }
        RenderCommand::Mesh {
            mesh,
            out,
            width,
            height,
        } => {
            super::check_output("--out", &out, super::Output::Png)?;
            anyhow::ensure!(
                (64..=8192).contains(&width) && (64..=8192).contains(&height),
                "--width and --height must be within 64..=8192"
            );
            let m = proximity3d_geometry::read_mesh(&mesh)?;
            let title = format!("{} ({} faces)", mesh.display(), m.faces.len());
            figures::mesh(&m, [0.85, 0.55, 0.35], &title, width, height).save_png(&out)?;
            println!("wrote {}", out.display());
            Ok(())
        }
        RenderCommand::Grid { rows, size, out } => {
            super::check_output("--out", &out, super::Output::Png)?;
            anyhow::ensure!(
                (64..=4096).contains(&size),
                "--size must be within 64..=4096"
            );
            let mut meshes = Vec::new();
            for (r, row) in rows.iter().enumerate() {
                let mut cells = Vec::new();
                for cell in row.split(',').map(str::trim).filter(|c| !c.is_empty()) {
                    let (path, caption) = cell.split_once('=').unwrap_or((cell, cell));
                    let m = proximity3d_geometry::read_mesh(std::path::Path::new(path))
                        .with_context(|| format!("--row {}", r + 1))?;
                    cells.push((m, caption.to_string()));
                }
                anyhow::ensure!(!cells.is_empty(), "--row {}: no mesh", r + 1);
                meshes.push(cells);
            }
            let refs: Vec<Vec<(&proximity3d_geometry::TriMesh, String)>> = meshes
                .iter()
                .map(|row| row.iter().map(|(m, c)| (m, c.clone())).collect())
                .collect();
            figures::mesh_rows(&refs, size, [0.35, 0.55, 0.85]).save_png(&out)?;
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}
