use std::path::PathBuf;

use anyhow::{Context, Result};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum SensorCommand {
    /// Sites, frames, graph, surface and content hash of a sensor.
    Info {
        /// hemisphere, palm, elbow, or a manifold file (.json or .toml).
        #[arg(default_value = "hemisphere")]
        sensor: String,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Write a sensor as a manifold file (.json or .toml, metres).
    Export {
        /// hemisphere, palm, elbow, or a manifold file (.json or .toml).
        #[arg(default_value = "hemisphere")]
        sensor: String,
        /// Output file (.json or .toml; .json with --reference).
        #[arg(long)]
        out: PathBuf,
        /// Also write the surface mesh (.ply, .obj or .glb).
        #[arg(long)]
        mesh: Option<PathBuf>,
        /// Write the reference code's manifold schema instead (schema_version 1,
        /// unitless positions: the sites divided by --radius).
        #[arg(long)]
        reference: bool,
        /// The radius (m) the positions are divided by, with --reference.
        #[arg(long, default_value_t = proximity3d_sensor::reference::DEFAULT_RADIUS)]
        radius: f64,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Convert a sensor from the reference code's files: its manifold JSON
    /// (schema_version 1) or its sensor TOML (which names the manifold and holds
    /// the response normalisation). Both are checked as the reference's loader
    /// checks them, and the result is written in proximity3d's format.
    Import {
        /// The reference manifold (.json) or sensor config (.toml).
        file: PathBuf,
        /// A sensor config to check against the manifold (when FILE is the JSON).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The positions are unitless: they are scaled by this radius (m). The
        /// files do not say it; 0.05 is the presets' dome.
        #[arg(long, default_value_t = proximity3d_sensor::reference::DEFAULT_RADIUS)]
        radius: f64,
        /// Output manifold file (.json or .toml), in metres.
        #[arg(long)]
        out: PathBuf,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Draw a sensor: surface, sites, frames (t¹ red, t² green, n blue) and graph.
    Render {
        /// hemisphere, palm, elbow, or a manifold file (.json or .toml).
        #[arg(default_value = "hemisphere")]
        sensor: String,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
        /// Image width in pixels.
        #[arg(long, default_value_t = 900)]
        width: usize,
        /// Image height in pixels.
        #[arg(long, default_value_t = 700)]
        height: usize,
        /// Draw the electrodes instead: the weft and warp strips of the physics
        /// model (docs/physics.md), with their default settings.
        #[arg(long)]
        electrodes: bool,
    },
}

#[derive(Serialize)]
struct Info {
    name: String,
    channels: usize,
    edges: usize,
    grid: Option<[usize; 2]>,
    hash: String,
    units: &'static str,
    bbox_min: [f64; 3],
    bbox_max: [f64; 3],
    mean_edge_length: f64,
    min_edge_length: f64,
    max_edge_length: f64,
    surface_faces: Option<usize>,
    surface_watertight: Option<bool>,
}

pub fn run(c: SensorCommand) -> Result<()> {
    match c {
        SensorCommand::Info { sensor, json } => {
            let m = super::load_sensor(&sensor)?;
            let lens: Vec<f64> = m
                .edges
                .iter()
                .map(|&[a, b]| m.sites[a as usize].distance(m.sites[b as usize]))
                .collect();
            let b = proximity3d_geometry::Aabb::from_points(&m.sites);
            let info = Info {
                name: m.name.clone(),
                channels: m.len(),
                edges: m.edges.len(),
                grid: m.grid,
                hash: m.content_hash(),
                units: "m",
                bbox_min: b.min.to_array(),
                bbox_max: b.max.to_array(),
                mean_edge_length: lens.iter().sum::<f64>() / lens.len().max(1) as f64,
                min_edge_length: lens.iter().cloned().fold(f64::INFINITY, f64::min),
                max_edge_length: lens.iter().cloned().fold(0.0, f64::max),
                surface_faces: m.surface.as_ref().map(|s| s.faces.len()),
                surface_watertight: m.surface.as_ref().map(|s| s.report().watertight),
            };
            if json {
                return super::print_json(&info);
            }
            println!(
                "{} ({} channels, {} edges{})",
                info.name,
                info.channels,
                info.edges,
                info.grid
                    .map_or(String::new(), |g| format!(", {} × {} grid", g[0], g[1]))
            );
            println!("  hash {}", info.hash);
            println!(
                "  sites span {:.1} × {:.1} × {:.1} mm; edges {:.1}–{:.1} mm (mean {:.1})",
                (b.max.x - b.min.x) * 1e3,
                (b.max.y - b.min.y) * 1e3,
                (b.max.z - b.min.z) * 1e3,
                info.min_edge_length * 1e3,
                info.max_edge_length * 1e3,
                info.mean_edge_length * 1e3
            );
            if let Some(f) = info.surface_faces {
                println!(
                    "  surface: {f} faces, watertight {}",
                    info.surface_watertight.unwrap_or(false)
                );
            }
            Ok(())
        }
        SensorCommand::Export {
            sensor,
            out,
            mesh,
            reference,
            radius,
            json,
        } => {
            let exts: &'static [&'static str] = if reference {
                &["json"]
            } else {
                &["json", "toml"]
            };
            super::check_output("--out", &out, super::Output::Ext(exts))?;
            if let Some(p) = &mesh {
                super::check_output("--mesh", p, super::Output::Mesh)?;
            }
            anyhow::ensure!(
                radius.is_finite() && radius > 0.0,
                "--radius must be a positive length in metres"
            );
            let m = super::load_sensor(&sensor)?;
            if reference {
                proximity3d_sensor::reference::ReferenceManifold::from_manifold(&m, radius, None)
                    .write(&out)?;
            } else {
                m.write(&out)?;
            }
            if let (Some(p), Some(s)) = (&mesh, &m.surface) {
                proximity3d_geometry::write_mesh(p, s)?;
            }
            if json {
                return super::print_json(
                    &serde_json::json!({"sensor": m.name, "out": out, "mesh": mesh, "hash": m.content_hash()}),
                );
            }
            println!("wrote {}", out.display());
            Ok(())
        }
        SensorCommand::Import {
            file,
            config,
            radius,
            out,
            json,
        } => {
            use proximity3d_sensor::reference::{load, ReferenceSensorConfig};
            super::check_output("--out", &out, super::Output::Ext(&["json", "toml"]))?;
            let (m, reference, mut cfg) = load(&file, radius)?;
            if let Some(c) = &config {
                let c2 = ReferenceSensorConfig::read(c)?;
                c2.validate(&c.display().to_string(), Some(m.len()))?;
                cfg = Some(c2);
            }
            for w in m.validate(&file.display().to_string())? {
                eprintln!("warning: {w}");
            }
            let identity = reference
                .response_channel_indices
                .iter()
                .enumerate()
                .all(|(j, &k)| j == k);
            if !identity {
                eprintln!(
                    "warning: {}: the response channels are not in site order; scans of raw captures must be reordered by response_channel_indices",
                    file.display()
                );
            }
            m.write(&out)?;
            let degree = 2.0 * m.edges.len() as f64 / m.len() as f64;
            if json {
                return super::print_json(&serde_json::json!({
                    "sensor": m.name, "channels": m.len(), "edges": m.edges.len(),
                    "mean_degree": degree, "radius": radius, "hash": m.content_hash(),
                    "response_order_is_site_order": identity,
                    "active_channels": cfg.as_ref().map(|c| c.active_response_indices.len()),
                    "raw_response_shape": cfg.as_ref().map(|c| c.raw_response_shape),
                    "out": out,
                }));
            }
            println!(
                "wrote {} ({}: {} sites at radius {} m, {} edges, mean degree {:.2}{})",
                out.display(),
                m.name,
                m.len(),
                radius,
                m.edges.len(),
                degree,
                cfg.map_or(String::new(), |c| format!(
                    "; config: {} active of a {} × {} raw grid",
                    c.active_response_indices.len(),
                    c.raw_response_shape[0],
                    c.raw_response_shape[1]
                ))
            );
            Ok(())
        }
        SensorCommand::Render {
            sensor,
            out,
            width,
            height,
            electrodes,
        } => {
            super::check_output("--out", &out, super::Output::Png)?;
            let m = super::load_sensor(&sensor)?;
            anyhow::ensure!(
                (64..=8192).contains(&width) && (64..=8192).contains(&height),
                "--width and --height must be within 64..=8192"
            );
            let canvas = if electrodes {
                let e = proximity3d_physics::electrodes::layout(
                    &m,
                    &proximity3d_physics::electrodes::ElectrodeSettings::default(),
                )
                .with_context(|| format!("the electrodes of {}", m.name))?;
                let meshes: Vec<_> = e.conductors.iter().map(|c| c.mesh.clone()).collect();
                let (wefts, warps) = meshes.split_at(e.wefts);
                proximity3d_render::figures::sensor_electrodes(&m, wefts, warps, width, height)
            } else {
                proximity3d_render::figures::sensor(&m, width, height)
            };
            canvas
                .save_png(&out)
                .with_context(|| format!("rendering {}", m.name))?;
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}
