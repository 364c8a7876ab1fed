use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::procedural::{
    generate, generate_hand, generate_thin_wall, Family, ProceduralOptions, THIN_WALL_RESOLUTION,
};
use proximity3d_geometry::write_mesh;
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum ShapesCommand {
    /// List the shape families.
    List {
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Write seeded procedural meshes: closed, outward-wound, longest side SIZE.
    Generate {
        /// A family name, "all" to cycle through every family, "thin_wall" for
        /// the shape prior's thin-walled training shapes (plates, bowls, trays, bent
        /// sheets with 1–3 mm walls at 0.10 m; not used in datasets), or "hand"
        /// for a hand-like shape (palm, four fingers, a thumb; in no dataset).
        #[arg(long, default_value = "all")]
        family: String,
        /// How many shapes.
        #[arg(long, default_value_t = 15)]
        count: u64,
        /// Seed of the first shape; shape i uses seed + i.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Marching-cubes cells along the longest side (default 96; 224 for
        /// thin_wall, which keeps its thinnest walls over √3 voxels).
        #[arg(long)]
        resolution: Option<usize>,
        /// Longest side in metres.
        #[arg(long, default_value_t = 0.10)]
        size: f64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Mesh format: ply, obj or glb.
        #[arg(long, default_value = "ply")]
        format: String,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Written {
    file: PathBuf,
    family: &'static str,
    seed: u64,
    faces: usize,
    watertight: bool,
    volume_m3: f64,
}

pub fn run(c: ShapesCommand) -> Result<()> {
    match c {
        ShapesCommand::List { json } => {
            let names: Vec<&str> = Family::ALL.iter().map(|f| f.name()).collect();
            if json {
                return super::print_json(&serde_json::json!({ "families": names }));
            }
            for n in names {
                println!("{n}");
            }
            Ok(())
        }
        ShapesCommand::Generate {
            family,
            count,
            seed,
            resolution,
            size,
            out,
            format,
            json,
        } => {
            let thin = family == "thin_wall";
            let resolution = resolution.unwrap_or(if thin { THIN_WALL_RESOLUTION } else { 96 });
            anyhow::ensure!(
                ["ply", "obj", "glb"].contains(&format.as_str()),
                "--format must be ply, obj or glb"
            );
            anyhow::ensure!(
                (8..=1024).contains(&resolution),
                "--resolution must be within 8..=1024"
            );
            anyhow::ensure!(
                size > 0.0 && size.is_finite(),
                "--size must be a positive length in metres"
            );
            let hand = family == "hand";
            let fixed: Option<Family> = if family == "all" || thin || hand {
                None
            } else {
                Some(family.parse().map_err(anyhow::Error::msg)?)
            };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let opts = ProceduralOptions {
                resolution,
                size,
                rotate: true,
            };
            let mut written = Vec::new();
            for i in 0..count {
                let f = fixed.unwrap_or_else(|| Family::for_index(i));
                let s = seed.wrapping_add(i);
                let (name, m) = if thin {
                    ("thin_wall", generate_thin_wall(s, &opts))
                } else if hand {
                    ("hand", generate_hand(s, &opts))
                } else {
                    (f.name(), generate(f, s, &opts))
                };
                let r = m.report();
                let file = out.join(format!("{:04}_{name}_{s}.{format}", i));
                write_mesh(&file, &m)?;
                if !json {
                    println!(
                        "{} ({} faces, watertight {})",
                        file.display(),
                        r.faces,
                        r.watertight
                    );
                }
                written.push(Written {
                    file,
                    family: name,
                    seed: s,
                    faces: r.faces,
                    watertight: r.watertight,
                    volume_m3: r.signed_volume,
                });
            }
            if json {
                return super::print_json(&serde_json::json!({ "shapes": written }));
            }
            Ok(())
        }
    }
}
