//! Cell evidence: felt points lie on the surface, free samples stay outside the
//! object, and the pooled feature is the mean over each cell's felt channels.

mod common;

use burn::prelude::*;
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::MeshBvh;
use proximity3d_model::recon::{cell_evidence, CellEvidence, EvidenceOptions};
use proximity3d_model::LatentGrid;
use proximity3d_sim::response::{GeometricPrior, GeometricPriorConfig, Scene};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};

#[test]
fn felt_points_lie_on_the_surface_and_free_space_outside() {
    let s = common::sensor();
    let grid = LatentGrid::default();
    let opts = EvidenceOptions::default();
    let gp = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&gp, &s, ScanConfig::default());
    for family in [Family::Box, Family::Torus] {
        let mesh = generate(
            family,
            3,
            &ProceduralOptions {
                resolution: 48,
                ..Default::default()
            },
        );
        let bvh = MeshBvh::new(mesh.clone());
        let views = scanner
            .scan(&Scene::new(mesh.clone()), 0, object_key(&mesh), 24)
            .unwrap();
        let fields: Vec<f32> = views.iter().flat_map(|v| v.field.clone()).collect();
        let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
        let e = cell_evidence(&s, &grid, &fields, &poses, 1, &opts);
        assert!(
            e.src.len() > 100,
            "{family:?}: only {} felt channels",
            e.src.len()
        );
        // Each felt cell is within a cell's half-diagonal plus the range of the
        // distance estimate of the surface.
        let reach = 0.5 * grid.cell_size() * 3f64.sqrt() + opts.d_max;
        let mut near = 0;
        for &row in &e.dst {
            let d = bvh.distance(grid.centre(row as usize));
            assert!(
                d < reach,
                "{family:?}: a felt cell {d:.4} m from the surface"
            );
            near += (d < 0.5 * grid.cell_size() * 3f64.sqrt()) as usize;
        }
        // Most felt points land in cells that the surface passes through.
        assert!(
            near * 10 >= e.dst.len() * 8,
            "{family:?}: {near} of {} felt cells hold surface",
            e.dst.len()
        );
        // No free sample falls in a cell that lies wholly inside the object.
        for l in 0..grid.cells() {
            let deep = bvh.signed_distance(grid.centre(l)) < -0.5 * grid.cell_size() * 3f64.sqrt();
            if deep {
                assert_eq!(
                    e.counts[2 * l + 1],
                    0.0,
                    "{family:?}: free space inside, cell {l}"
                );
            }
        }
    }
}

#[test]
fn pooled_evidence_is_the_mean_felt_feature() {
    let device = Device::flex();
    let (bv, n, d, cells) = (2, 3, 4, 5);
    let host = proximity3d_model::recon::EvidenceHost {
        src: vec![0, 4, 5],
        dst: vec![1, 1, 7],
        inv: (0..2 * cells)
            .map(|l| match l {
                1 => 0.5,
                _ => 1.0,
            })
            .collect(),
        counts: vec![0.25; 2 * cells * 2],
    };
    let ev = CellEvidence::new(&host, 2, cells, &device);
    let h: Vec<f32> = (0..bv * n * d).map(|x| x as f32).collect();
    let ht = Tensor::<3>::from_data(TensorData::new(h.clone(), [bv, n, d]), &device);
    let out: Vec<f32> = ev
        .pool(ht)
        .into_data()
        .convert::<f32>()
        .try_into_vec()
        .unwrap();
    let row = |b: usize, l: usize| &out[(b * cells + l) * (d + 2)..(b * cells + l + 1) * (d + 2)];
    let feat = |r: usize| &h[r * d..(r + 1) * d];
    for k in 0..d {
        assert_eq!(row(0, 1)[k], 0.5 * (feat(0)[k] + feat(4)[k]));
        assert_eq!(row(1, 2)[k], feat(5)[k]);
        assert_eq!(row(0, 0)[k], 0.0);
    }
    assert_eq!(&row(0, 3)[d..], &[0.25, 0.25]);
}
