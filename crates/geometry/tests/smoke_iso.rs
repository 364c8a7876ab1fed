use proximity3d_geometry::isosurface::*;
use proximity3d_geometry::*;

#[test]
fn sphere_sparse_is_watertight() {
    let f = |p: DVec3| p.length() - 0.8;
    let g = Grid::cube(DVec3::ZERO, 1.0, 64);
    let (m, evals) = extract_sparse(&f, &g, &SparseOptions::default());
    let r = m.report();
    println!("{r:?} evals {evals}");
    assert!(r.watertight);
    let v = 4.0 / 3.0 * std::f64::consts::PI * 0.8f64.powi(3);
    assert!(
        (r.signed_volume - v).abs() / v < 0.01,
        "{} vs {v}",
        r.signed_volume
    );
    let dense = extract_dense(&f, &g);
    assert_eq!(dense.faces.len(), m.faces.len());
    let bvh = MeshBvh::new(m.clone());
    let w = bvh.winding_number(DVec3::new(0.1, 0.2, 0.1));
    let we = bvh.winding_number_exact(DVec3::new(0.1, 0.2, 0.1));
    println!("w {w} exact {we}");
    let p = DVec3::new(0.5, 0.9, -0.3);
    println!(
        "w {} exact {}",
        bvh.winding_number(p),
        bvh.winding_number_exact(p)
    );
    let h = bvh.ray_cast(Vec3::ZERO, Vec3::X, 10.0).unwrap();
    println!("{h:?}");
}
#[test]
fn winding_orders() {
    let f = |p: DVec3| p.length() - 0.8;
    let g = Grid::cube(DVec3::ZERO, 1.0, 64);
    let (m, _) = extract_sparse(&f, &g, &SparseOptions::default());
    let bvh = MeshBvh::new(m);
    for q in [
        DVec3::new(0.1, 0.2, 0.1),
        DVec3::new(0.5, 0.9, -0.3),
        DVec3::new(0.0, 0.0, 0.79),
    ] {
        for beta in [1.5, 2.0, 3.0, 5.0] {
            println!(
                "{q} beta {beta}: o1 {:.6} o2 {:.6} exact {:.6}",
                bvh.winding_number_with(q, beta, false),
                bvh.winding_number_with(q, beta, true),
                bvh.winding_number_exact(q)
            );
        }
    }
}
#[test]
fn winding_far_halfsphere() {
    let f = |p: DVec3| p.length() - 0.8;
    let g = Grid::cube(DVec3::ZERO, 1.0, 16);
    let (mut m, _) = extract_sparse(&f, &g, &SparseOptions::default());
    m.faces
        .retain(|t| t.iter().all(|&v| m.vertices[v as usize].z > 0.0));
    let bvh = MeshBvh::new(m);
    for q in [
        DVec3::new(3.0, 1.0, 0.5),
        DVec3::new(0.0, 0.0, 2.5),
        DVec3::new(0.0, 0.0, -2.5),
        DVec3::new(0.1, 0.0, -1.2),
    ] {
        println!(
            "{q}: o1 {:.6} o2 {:.6} exact {:.6}",
            bvh.winding_number_with(q, 2.0, false),
            bvh.winding_number_with(q, 2.0, true),
            bvh.winding_number_exact(q)
        );
    }
}
#[test]
fn winding_stats() {
    let fs: Vec<Box<dyn Fn(DVec3) -> f64 + Sync>> = vec![
        Box::new(|p: DVec3| p.length() - 0.8),
        Box::new(|p: DVec3| {
            let q = DVec3::new((p.x * p.x + p.y * p.y).sqrt() - 0.6, p.z, 0.0);
            q.length() - 0.25
        }),
        Box::new(|p: DVec3| {
            let d = p.abs() - DVec3::new(0.7, 0.3, 0.5);
            d.max(DVec3::ZERO).length() + d.max_element().min(0.0)
        }),
    ];
    for f in &fs {
        let g = Grid::cube(DVec3::ZERO, 1.0, 64);
        let (m, _) = extract_sparse(&|p: DVec3| f(p), &g, &SparseOptions::default());
        let bvh = MeshBvh::new(m);
        let pts = sample_surface(bvh.mesh(), 400, 3).points;
        let qs: Vec<DVec3> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| *p * (0.8 + 0.4 * (i as f64 / 400.0)))
            .collect();
        for beta in [2.0, 2.5, 3.0] {
            for o2 in [false, true] {
                let (mut mx, mut mean) = (0.0f64, 0.0);
                let t = std::time::Instant::now();
                for q in &qs {
                    let e = (bvh.winding_number_with(*q, beta, o2) - bvh.winding_number_exact(*q))
                        .abs();
                    mx = mx.max(e);
                    mean += e / qs.len() as f64;
                }
                println!(
                    "beta {beta} o2 {o2}: mean {mean:.5} max {mx:.5} {:?}",
                    t.elapsed()
                );
            }
        }
    }
}
#[test]
fn procedural_all() {
    use proximity3d_geometry::procedural::*;
    for seed in 0..3 {
        for f in Family::ALL {
            let t = std::time::Instant::now();
            let m = generate(f, seed, &ProceduralOptions::default());
            let r = m.report();
            println!(
                "{:14} seed {seed}: faces {:6} wt {} comp {} vol {:.3e} {:?}",
                f.name(),
                r.faces,
                r.watertight,
                r.components,
                r.signed_volume,
                t.elapsed()
            );
            assert!(r.watertight && r.signed_volume > 0.0);
        }
    }
}
