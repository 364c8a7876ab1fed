//! Marching cubes, the mesh type's reports, and the procedural shapes.

mod common;

use proximity3d_geometry::isosurface::{
    extract_dense, extract_refined, extract_sparse, marching_cubes, Grid, RefineOptions,
    SparseOptions,
};
use proximity3d_geometry::procedural::{generate, generate_nth, Family, ProceduralOptions};
use proximity3d_geometry::sdf::Sdf;
use proximity3d_geometry::{sample_surface, DVec3, MeshBvh, TriMesh};

const PI: f64 = std::f64::consts::PI;

#[test]
fn every_marching_cubes_case_is_closed_and_outward() {
    // One cube with each of the 256 sign patterns, padded by outside values, must
    // give a closed mesh of positive volume.
    for case in 1..255usize {
        let g = Grid {
            origin: DVec3::ZERO,
            cell: 1.0,
            dims: [3, 3, 3],
        };
        let mut vals = vec![1.0; 64];
        for c in 0..8 {
            let (i, j, k) = (1 + (c & 1), 1 + ((c >> 1) & 1), 1 + ((c >> 2) & 1));
            vals[i + 4 * (j + 4 * k)] = if (case >> c) & 1 == 1 { -0.7 } else { 0.4 };
        }
        let m = marching_cubes(&g, &vals);
        let r = m.report();
        assert!(r.watertight, "case {case}: {r:?}");
        assert!(
            r.signed_volume > 0.0,
            "case {case}: volume {}",
            r.signed_volume
        );
    }
}

#[test]
fn analytic_sdfs_give_watertight_meshes_of_the_right_volume() {
    let cases: Vec<(Sdf, f64)> = vec![
        (Sdf::Sphere { r: 0.8 }, 4.0 / 3.0 * PI * 0.512),
        (
            Sdf::Cuboid {
                h: DVec3::new(0.5, 0.3, 0.7),
            },
            8.0 * 0.5 * 0.3 * 0.7,
        ),
        (
            Sdf::Torus {
                big: 0.6,
                small: 0.2,
            },
            2.0 * PI * PI * 0.6 * 0.04,
        ),
        (Sdf::Cylinder { r: 0.4, h: 0.6 }, PI * 0.16 * 1.2),
        (
            Sdf::Ring {
                outer: 0.7,
                inner: 0.5,
                h: 0.3,
            },
            PI * (0.49 - 0.25) * 0.6,
        ),
    ];
    for (sdf, vol) in cases {
        let g = Grid::cube(DVec3::ZERO, 1.0, 96);
        let (m, evals) = extract_sparse(&|p: DVec3| sdf.eval(p), &g, &SparseOptions::default());
        let r = m.report();
        assert!(r.watertight && r.components == 1, "{sdf:?}: {r:?}");
        assert!(
            (r.signed_volume - vol).abs() / vol < 0.01,
            "{sdf:?}: {} vs {vol}",
            r.signed_volume
        );
        assert!(
            evals < 97usize.pow(3),
            "sparse extraction evaluated {evals} points"
        );
        // Vertices lie on the zero set (to the accuracy of linear interpolation).
        for v in m.vertices.iter().step_by(17) {
            assert!(
                sdf.eval(*v).abs() < 0.25 * g.cell,
                "{sdf:?}: f(v) = {}",
                sdf.eval(*v)
            );
        }
    }
}

#[test]
fn sparse_and_dense_extraction_agree() {
    let sdf = Sdf::Torus {
        big: 0.5,
        small: 0.15,
    };
    let g = Grid::cube(DVec3::ZERO, 1.0, 48);
    let f = |p: DVec3| sdf.eval(p);
    let (a, _) = extract_sparse(&f, &g, &SparseOptions::default());
    let b = extract_dense(&f, &g);
    assert_eq!(a.faces.len(), b.faces.len());
    assert!((a.signed_volume() - b.signed_volume()).abs() < 1e-12);
}

#[test]
fn refined_extraction_matches_dense_on_distance_fields() {
    // With a true distance (L = 1) refinement finds every voxel the surface
    // crosses, so the mesh is the dense one, from a fraction of the evaluations.
    let shapes = [
        Sdf::Torus {
            big: 0.5,
            small: 0.15,
        },
        // A 1.5-voxel wall: thin features must survive the coarse levels.
        Sdf::Cuboid {
            h: DVec3::new(0.6, 0.02, 0.5),
        },
        Sdf::Ring {
            outer: 0.7,
            inner: 0.64,
            h: 0.3,
        },
    ];
    for sdf in shapes {
        let g = Grid::cube(DVec3::ZERO, 1.0, 64);
        let f = |p: DVec3| sdf.eval(p);
        let (a, evals) = extract_refined(&f, &g, &RefineOptions::default(), &|_| true);
        let b = extract_dense(&f, &g);
        assert_eq!(a.faces.len(), b.faces.len(), "{sdf:?}");
        assert!(
            (a.signed_volume() - b.signed_volume()).abs() < 1e-9,
            "{sdf:?}"
        );
        let (r, rb) = (a.report(), b.report());
        assert!(
            r.watertight && r.components == rb.components,
            "{sdf:?}: {r:?}"
        );
        assert!(evals < 65usize.pow(3) / 2, "{sdf:?}: {evals} evaluations");
    }
}

#[test]
fn refined_extraction_closes_a_steeper_field() {
    // The field is 6× steeper than the bound claims: the refinement test misses
    // voxels, and the closing step must bring them back.
    let f = |p: DVec3| 6.0 * (p.length() - 0.5);
    let g = Grid::cube(DVec3::ZERO, 1.0, 64);
    let (a, _) = extract_refined(&f, &g, &RefineOptions::default(), &|_| true);
    let b = extract_dense(&f, &g);
    assert!(a.report().watertight);
    assert_eq!(a.faces.len(), b.faces.len());
    // Refinement starts only inside `keep`, and the closing step follows the
    // surface out of it: a sphere half inside still comes out whole.
    let (h, _) = extract_refined(
        &|p: DVec3| p.length() - 0.5,
        &g,
        &RefineOptions::default(),
        &|b| b.max.x <= 1e-9,
    );
    assert!(h.report().watertight);
    let full = extract_dense(&|p: DVec3| p.length() - 0.5, &g);
    assert_eq!(h.faces.len(), full.faces.len());
    // Far from the surface in the region left out, nothing is evaluated.
    let far = |p: DVec3| {
        assert!(p.x < 0.2 || (p.length() - 0.5).abs() < 0.2, "evaluated {p}");
        p.length() - 0.5
    };
    extract_refined(&far, &g, &RefineOptions::default(), &|b| b.max.x <= 1e-9);
}

#[test]
fn every_family_is_watertight_outward_and_deterministic() {
    let opts = ProceduralOptions {
        resolution: 48,
        ..Default::default()
    };
    for seed in 0..4 {
        for f in Family::ALL {
            let m = generate(f, seed, &opts);
            let r = m.report();
            assert!(r.watertight, "{} seed {seed}: {r:?}", f.name());
            assert!(r.signed_volume > 0.0, "{} seed {seed}", f.name());
            assert_eq!(r.components, 1, "{} seed {seed}", f.name());
            let ext = m.bbox().max_extent();
            assert!(
                (ext - 0.10).abs() < 1e-9,
                "{}: longest side {ext}",
                f.name()
            );
            assert!(m.bbox().center().length() < 1e-9);
        }
    }
    let a = generate(Family::Branched, 7, &opts);
    let b = generate(Family::Branched, 7, &opts);
    let c = generate(Family::Branched, 8, &opts);
    assert_eq!(a, b);
    assert_ne!(a, c);
    let (fam, _) = generate_nth(0, 3, &opts);
    assert_eq!(fam, Family::ALL[3]);
}

#[test]
fn mesh_reports_and_repairs() {
    let cube = common::unit_cube();
    let r = cube.report();
    assert!(r.watertight && r.components == 1);
    assert!((r.signed_volume - 1.0).abs() < 1e-12);
    assert!((r.area - 6.0).abs() < 1e-12);
    let mut flipped = cube.clone();
    flipped.flip();
    assert!((flipped.signed_volume() + 1.0).abs() < 1e-12);
    // One face turned around: watertight by edges, but inconsistently wound.
    let mut bad = cube.clone();
    bad.faces[0].swap(1, 2);
    let rb = bad.report();
    assert!(!rb.watertight && rb.inconsistent_edges == 3, "{rb:?}");
    // A face removed: three boundary edges.
    let mut open = cube.clone();
    open.faces.pop();
    assert_eq!(open.report().boundary_edges, 3);
    // Unwelded triangles (as STL stores them) are merged back into a closed cube.
    let mut soup = TriMesh::default();
    for f in 0..cube.faces.len() {
        let base = soup.vertices.len() as u32;
        soup.vertices
            .extend(cube.triangle(f).map(|v| v + DVec3::splat(1e-13)));
        soup.faces.push([base, base + 1, base + 2]);
    }
    assert!(!soup.report().watertight);
    assert_eq!(soup.merge_coincident(), 36 - 8);
    assert!(soup.report().watertight);
    // Two cubes are two components.
    let mut two = cube.clone();
    let mut other = cube.clone();
    other.transform(&proximity3d_geometry::Similarity {
        scale: 1.0,
        translation: [3.0, 0.0, 0.0],
    });
    two.append(&other);
    assert_eq!(two.report().components, 2);
    // Normalisation: bbox centred, longest side as asked, and invertible.
    let mut n = cube.clone();
    n.vertices[7] = DVec3::new(1.0, 1.0, 3.0);
    let t = n.normalize(0.1).unwrap();
    let b = n.bbox();
    assert!(b.center().length() < 1e-12 && (b.max_extent() - 0.1).abs() < 1e-12);
    let back = t.inverse().apply(n.vertices[7]);
    assert!(back.distance(DVec3::new(1.0, 1.0, 3.0)) < 1e-12);
    assert!(TriMesh::new(vec![DVec3::ZERO; 3], vec![[0, 1, 3]]).is_err());
    assert!(TriMesh::new(vec![DVec3::NAN; 3], vec![[0, 1, 2]]).is_err());
}

#[test]
fn surface_samples_are_seeded_uniform_and_on_the_surface() {
    let m = common::sphere(1.0, 32);
    let a = sample_surface(&m, 20000, 3);
    let b = sample_surface(&m, 20000, 3);
    assert_eq!(a.points, b.points);
    assert_ne!(a.points, sample_surface(&m, 20000, 4).points);
    let bvh = MeshBvh::new(m.clone());
    for p in a.points.iter().step_by(100) {
        assert!(bvh.distance(*p) < 1e-12);
    }
    // Area-uniform: the mean is the centre and each octant holds an eighth.
    let mean = a.points.iter().fold(DVec3::ZERO, |s, p| s + *p) / a.points.len() as f64;
    assert!(mean.length() < 0.02, "{mean}");
    let mut oct = [0usize; 8];
    for p in &a.points {
        oct[(p.x > 0.0) as usize | ((p.y > 0.0) as usize) << 1 | ((p.z > 0.0) as usize) << 2] += 1;
    }
    for c in oct {
        assert!((c as f64 / 2500.0 - 1.0).abs() < 0.08, "{oct:?}");
    }
    for (n, p) in a.normals.iter().zip(&a.points).step_by(50) {
        assert!(n.dot(p.normalize()) > 0.9, "outward normals");
    }
}

#[test]
fn thin_wall_shapes_are_closed_sheets_of_the_stated_thickness() {
    use proximity3d_geometry::procedural::{generate_thin_wall, THIN_WALL, THIN_WALL_RESOLUTION};
    let opts = ProceduralOptions {
        resolution: THIN_WALL_RESOLUTION,
        size: 1.0,
        rotate: true,
    };
    for seed in 0..10 {
        let m = generate_thin_wall(seed, &opts);
        let r = m.report();
        assert!(
            r.boundary_edges == 0 && r.inconsistent_edges == 0,
            "seed {seed}: {r:?}"
        );
        assert_eq!(r.components, 1, "seed {seed}");
        let ext = m.bbox().extent().max_element();
        assert!((ext - 1.0).abs() < 1e-9, "seed {seed}: longest side {ext}");
        // A sheet of thickness t has volume ≈ area · t / 2 (both sides count in the
        // area); rims and folds add a little.
        let half_t = r.signed_volume / r.area;
        assert!(
            half_t > 0.4 * THIN_WALL.0 && half_t < 0.65 * THIN_WALL.1,
            "seed {seed}: volume / area {half_t}"
        );
    }
}

#[test]
fn marching_cubes_on_random_fields_is_manifold() {
    // Random signs make every ambiguous face and every loop shape; each mesh edge
    // must have exactly two triangles (the field is padded by outside values).
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for trial in 0..200 {
        let n = 6;
        let g = Grid {
            origin: DVec3::ZERO,
            cell: 1.0,
            dims: [n; 3],
        };
        let p = rng.random_range(0.2..0.8);
        let vals: Vec<f64> = (0..(n + 1).pow(3))
            .map(|l| {
                let (i, j, k) = (l % (n + 1), (l / (n + 1)) % (n + 1), l / (n + 1).pow(2));
                let border = [i, j, k].iter().any(|&x| x == 0 || x == n);
                if border || !rng.random_bool(p) {
                    rng.random_range(0.1..1.0)
                } else {
                    -rng.random_range(0.1..1.0)
                }
            })
            .collect();
        let r = marching_cubes(&g, &vals).report();
        assert!(r.watertight, "trial {trial}: {r:?}");
    }
}

#[test]
fn thin_wall_shapes_take_a_thickness_range() {
    use proximity3d_geometry::procedural::{generate_thin_wall_with, thin_wall_resolution};
    let t = (0.005, 0.008);
    let opts = ProceduralOptions {
        resolution: thin_wall_resolution(t.0),
        size: 1.0,
        rotate: true,
    };
    assert!(opts.resolution as f64 * t.0 >= 3f64.sqrt());
    for seed in [0, 4] {
        let m = generate_thin_wall_with(seed, t, &opts);
        let r = m.report();
        assert!(
            r.boundary_edges == 0 && r.components == 1,
            "seed {seed}: {r:?}"
        );
        let half_t = r.signed_volume / r.area;
        assert!(
            half_t > 0.4 * t.0 && half_t < 0.65 * t.1,
            "seed {seed}: volume / area {half_t}"
        );
    }
}

#[test]
fn hand_shapes_are_closed_and_hand_like() {
    use proximity3d_geometry::procedural::{generate_hand, hand_sdf};
    let opts = ProceduralOptions {
        resolution: 64,
        size: 1.0,
        rotate: false,
    };
    for seed in 0..4 {
        let m = generate_hand(seed, &opts);
        let r = m.report();
        assert!(r.watertight && r.components == 1, "seed {seed}: {r:?}");
        assert!(r.signed_volume > 0.0, "seed {seed}: outward");
        // Fingers up (+z) make it taller than wide, and it is flat (thin in y).
        let e = m.bbox().extent();
        assert!(e.z > e.x && e.y < 0.35 * e.z, "seed {seed}: extent {e}");
        // Five digits: a slice across the fingers meets four, one across the
        // thumb's height meets the palm and the thumb.
        let sdf = hand_sdf(seed);
        let b = sdf.bounds();
        let runs = |z: f64| {
            let mut n = 0;
            let mut inside = false;
            for i in 0..=400 {
                let x = b.min.x + (b.max.x - b.min.x) * i as f64 / 400.0;
                let now = sdf.eval(DVec3::new(x, 0.0, z)) < 0.0;
                n += usize::from(now && !inside);
                inside = now;
            }
            n
        };
        assert_eq!(runs(0.42), 4, "seed {seed}: fingers");
    }
    assert_eq!(generate_hand(3, &opts), generate_hand(3, &opts));
    assert_ne!(generate_hand(3, &opts), generate_hand(4, &opts));
}

#[test]
fn volume_centroid_of_boxes_and_an_l_shape() {
    let lo = DVec3::new(-1.0, 2.0, 0.5);
    let hi = DVec3::new(3.0, 2.5, 4.5);
    let c = TriMesh::cuboid(lo, hi).volume_centroid().unwrap();
    assert!((c - (lo + hi) / 2.0).length() < 1e-12, "{c}");
    // An L of two unit-width boxes, volumes 2 and 1: centroid by hand.
    let mut l = TriMesh::cuboid(DVec3::ZERO, DVec3::new(2.0, 1.0, 1.0));
    l.append(&TriMesh::cuboid(
        DVec3::new(0.0, 1.0, 0.0),
        DVec3::new(1.0, 2.0, 1.0),
    ));
    let want = (DVec3::new(1.0, 0.5, 0.5) * 2.0 + DVec3::new(0.5, 1.5, 0.5)) / 3.0;
    let got = l.volume_centroid().unwrap();
    assert!((got - want).length() < 1e-12, "{got} against {want}");
    // No volume, no centroid.
    let flat = TriMesh {
        vertices: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
        faces: vec![[0, 1, 2], [0, 2, 1]],
    };
    assert_eq!(flat.volume_centroid(), None);
}
