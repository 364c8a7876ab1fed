//! Probe (docs/recon.md, "Test-time turns"): does averaging the decoded
//! distance over the scene turned by k·360°/TURNS about z help the network
//! alone? Each turn rotates every pose of the scans, runs the network, and
//! decodes the latent in the turned frame; the ensemble's distance at a point
//! is the mean of the turns' distances at the point turned likewise, meshed
//! inside the union of their supports. The views and metrics are `eval`'s
//! (V-subsets of seed 0, the default metric options), so the first column
//! reproduces `eval --refine 0`. Prints CSV: per object, CD-L2² of the first
//! turn alone (the network as `eval` runs it), the mean over the turns alone,
//! the ensemble, and the surface error of the ensemble and of the first turn.
//!
//! With `LEVEL=δ` in the environment the ensemble is meshed at the level set
//! δ (m) of the mean distance instead of its zero set.
//!
//! cargo run --release -p proximity3d-eval --example tta_probe -- MODEL PRIOR DATA SPLIT V TURNS [LIMIT]

use glam::{DMat3, DVec3};
use proximity3d_eval::view_subset;
use proximity3d_geometry::io::read_mesh;
use proximity3d_geometry::isosurface::ScalarField;
use proximity3d_geometry::metrics::{evaluate, MetricOptions};
use proximity3d_model::extract::extract_in_support;
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::model::Reconstructor;
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::ScanSet;

struct Mean<'a> {
    shapes: Vec<(proximity3d_model::prior::DecodedShape<'a>, DMat3)>,
    /// The level meshed (m): the zero set of the mean minus this.
    level: f64,
}

impl ScalarField for Mean<'_> {
    fn eval(&self, points: &[DVec3], out: &mut [f64]) {
        out.iter_mut().for_each(|x| *x = -self.level);
        for (s, r) in &self.shapes {
            let q: Vec<DVec3> = points.iter().map(|p| *r * *p).collect();
            for (o, d) in out.iter_mut().zip(s.distances(&q)) {
                *o += d / self.shapes.len() as f64;
            }
        }
    }
}

type Error = Box<dyn std::error::Error>;

fn main() -> Result<(), Error> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 7 {
        return Err("usage: tta_probe MODEL PRIOR DATA SPLIT V TURNS [LIMIT]".into());
    }
    let model = Reconstructor::load(a[1].as_ref())?;
    let prior = Prior::load(a[2].as_ref())?;
    let data = std::path::Path::new(&a[3]);
    let v: usize = a[5].parse()?;
    let turns: usize = a[6].parse()?;
    if turns == 0 {
        return Err("TURNS must be at least 1".into());
    }
    let limit: usize = a
        .get(7)
        .map(|x| x.parse())
        .transpose()?
        .unwrap_or(usize::MAX);
    // `LEVEL` (m, default 0): mesh the ensemble's level set at this distance
    // instead of its zero set (positive: outwards).
    let level: f64 = std::env::var("LEVEL").map_or(Ok(0.0), |s| s.parse())?;
    let m = DatasetManifest::read(data)?;
    let opts = MetricOptions::default();
    let g = model.file.grid;
    println!("object,single0,single_mean,ensemble,ens_surf,single0_surf");
    for o in m.split(&a[4]).into_iter().take(limit) {
        let scans = ScanSet::read(&DatasetManifest::scans_path(data, &o.id))?;
        let gt = read_mesh(DatasetManifest::mesh_path(data, &o.id))?;
        model.check(&scans, &prior)?;
        let views = view_subset(0, &o.id, scans.fields.len(), v);
        let mut preds = Vec::new();
        let mut singles = Vec::new();
        for k in 0..turns {
            let r = DMat3::from_rotation_z(k as f64 * std::f64::consts::TAU / turns as f64);
            let mut s = scans.clone();
            for p in &mut s.poses {
                p.rotation = r * p.rotation;
                p.translation = r * p.translation;
            }
            let p = model.predict(&s, &views);
            if p.latent.cells.is_empty() {
                break;
            }
            let mut mesh = prior.decode(&p.latent, 128);
            mesh.transform_affine(r.transpose(), DVec3::ZERO);
            let e = evaluate(&mesh, &gt, &opts).map(|x| (x.cd_l2, x.surface_error));
            singles.push(e.unwrap_or((f64::NAN, f64::NAN)));
            preds.push((p, r));
        }
        if preds.len() < turns {
            println!("{},,,,,", o.id);
            continue;
        }
        let shapes: Vec<_> = preds
            .iter()
            .map(|(p, r)| (prior.decoded(&p.latent), *r))
            .collect();
        let support: Vec<bool> = (0..g.cells())
            .map(|l| {
                shapes.iter().any(|(s, r)| {
                    g.cell_of(*r * g.centre(l))
                        .map(|c| s.support[c])
                        .unwrap_or(false)
                })
            })
            .collect();
        let field = Mean { shapes, level };
        let (mesh, _) = extract_in_support(&field, &g, &support, 128, 1.5);
        let e = evaluate(&mesh, &gt, &opts)
            .map(|x| (x.cd_l2, x.surface_error))
            .unwrap_or((f64::NAN, f64::NAN));
        let mean = singles.iter().map(|x| x.0).sum::<f64>() / turns as f64;
        println!(
            "{},{:.5},{:.5},{:.5},{:.4},{:.4}",
            o.id, singles[0].0, mean, e.0, e.1, singles[0].1
        );
    }
    Ok(())
}
