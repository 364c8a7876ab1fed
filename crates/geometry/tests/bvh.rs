//! BVH queries against brute force and analytic cases.

mod common;

use proptest::prelude::*;
use proximity3d_geometry::bvh::{closest_on_triangle, solid_angle};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::{DVec3, MeshBvh, TriMesh, Vec3};

fn soup(coords: &[f64]) -> TriMesh {
    let vertices: Vec<DVec3> = coords
        .chunks_exact(3)
        .map(|c| DVec3::new(c[0], c[1], c[2]))
        .collect();
    let faces = (0..vertices.len() as u32 / 3)
        .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
        .collect();
    TriMesh { vertices, faces }
}

/// Brute-force first hit with the same Möller–Trumbore test in f64.
fn brute_ray(m: &TriMesh, o: DVec3, d: DVec3, tmax: f64) -> Option<(f64, usize)> {
    let mut best: Option<(f64, usize)> = None;
    for f in 0..m.faces.len() {
        let [a, b, c] = m.triangle(f);
        let (e1, e2) = (b - a, c - a);
        let p = d.cross(e2);
        let det = e1.dot(p);
        if det.abs() < 1e-14 {
            continue;
        }
        let s = o - a;
        let u = s.dot(p) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let t = e2.dot(q) / det;
        if u >= 0.0
            && v >= 0.0
            && u + v <= 1.0
            && t > 0.0
            && t < tmax
            && best.is_none_or(|b| t < b.0)
        {
            best = Some((t, f));
        }
    }
    best
}

fn coords(n: usize) -> impl Strategy<Value = Vec<f64>> {
    proptest::collection::vec(-1.0f64..1.0, 9 * n)
}

fn vec3() -> impl Strategy<Value = DVec3> {
    (-1.5f64..1.5, -1.5f64..1.5, -1.5f64..1.5).prop_map(|(x, y, z)| DVec3::new(x, y, z))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn rays_match_brute_force(c in coords(60), origins in proptest::collection::vec((vec3(), vec3()), 20), tmax in 0.1f64..4.0) {
        let m = soup(&c);
        let bvh = MeshBvh::new(m.clone());
        for (o, d) in origins {
            let Some(d) = d.try_normalize() else { continue };
            let got = bvh.ray_cast(o.as_vec3(), d.as_vec3(), tmax as f32);
            let want = brute_ray(&m, o, d, tmax);
            match (got, want) {
                (Some(h), Some((t, _))) => prop_assert!((h.t as f64 - t).abs() < 1e-4, "t {} vs {t}", h.t),
                (None, None) => {}
                // Grazing hits on an edge may go either way in f32.
                (Some(h), None) => prop_assert!(brute_ray(&m, o, d, tmax + 1e-3).is_some() || near_edge(&m, h.face as usize, o + d * h.t as f64)),
                (None, Some((t, f))) => prop_assert!(near_edge(&m, f, o + d * t) || (t - tmax).abs() < 1e-4),
            }
        }
    }

    #[test]
    fn closest_points_match_brute_force(c in coords(40), qs in proptest::collection::vec(vec3(), 30)) {
        let m = soup(&c);
        let bvh = MeshBvh::new(m.clone());
        for q in qs {
            let got = bvh.closest_point(q);
            let want = (0..m.faces.len()).map(|f| { let [a, b, cc] = m.triangle(f); closest_on_triangle(q, a, b, cc).distance(q) }).fold(f64::INFINITY, f64::min);
            prop_assert!((got.distance - want).abs() < 1e-12, "{} vs {want}", got.distance);
            prop_assert!((got.point.distance(q) - got.distance).abs() < 1e-12);
            let limited = bvh.closest_point_within(q, want * 0.999);
            prop_assert!(limited.is_none() || want == 0.0);
            prop_assert!(bvh.is_within(q, want * 1.001 + 1e-12));
        }
    }

    #[test]
    fn closest_on_triangle_is_the_minimum(c in coords(1), q in vec3(), s in 0.0f64..1.0, t in 0.0f64..1.0) {
        let m = soup(&c);
        let [a, b, cc] = m.triangle(0);
        let p = closest_on_triangle(q, a, b, cc);
        // Any point of the triangle is at least as far.
        let (s, t) = if s + t > 1.0 { (1.0 - s, 1.0 - t) } else { (s, t) };
        let other = a + (b - a) * s + (cc - a) * t;
        prop_assert!(p.distance(q) <= other.distance(q) + 1e-12);
    }

    /// The fast winding number agrees with the exact sum on open triangle soups.
    #[test]
    fn winding_number_matches_exact_on_soups(c in coords(80), qs in proptest::collection::vec(vec3(), 20)) {
        let bvh = MeshBvh::new(soup(&c));
        for q in qs {
            let fast = bvh.winding_number(q);
            let exact = bvh.winding_number_exact(q);
            prop_assert!((fast - exact).abs() < 0.05, "{fast} vs {exact} at {q}");
        }
    }
}

fn near_edge(m: &TriMesh, f: usize, p: DVec3) -> bool {
    let [a, b, c] = m.triangle(f);
    let seg = |a: DVec3, b: DVec3| {
        let t = ((p - a).dot(b - a) / (b - a).length_squared()).clamp(0.0, 1.0);
        (a + (b - a) * t).distance(p)
    };
    seg(a, b).min(seg(b, c)).min(seg(c, a)) < 1e-4
}

#[test]
fn solid_angle_of_an_octant_is_an_eighth_sphere() {
    let w = solid_angle(DVec3::X, DVec3::Y, DVec3::Z);
    assert!((w - std::f64::consts::PI / 2.0).abs() < 1e-12);
    assert!((solid_angle(DVec3::X, DVec3::Z, DVec3::Y) + std::f64::consts::PI / 2.0).abs() < 1e-12);
}

#[test]
fn winding_numbers_on_closed_and_open_meshes() {
    let sphere = common::sphere(1.0, 32);
    let bvh = MeshBvh::new(sphere.clone());
    let pts: Vec<DVec3> = (0..400)
        .map(|i| {
            let t = i as f64 * 0.37;
            DVec3::new(t.sin(), (1.7 * t).cos(), (2.3 * t).sin()) * (0.2 + 1.6 * (i as f64 / 400.0))
        })
        .collect();
    for p in &pts {
        let r = p.length();
        if (r - 1.0).abs() < 0.05 {
            continue; // the tessellation is within 0.01 of the sphere
        }
        let w = bvh.winding_number(*p);
        let want = if r < 1.0 { 1.0 } else { 0.0 };
        assert!((w - want).abs() < 0.05, "w({p}) = {w}");
        assert_eq!(bvh.contains(*p), r < 1.0);
        let sd = bvh.signed_distance(*p);
        assert!(
            (sd - (r - 1.0)).abs() < 0.01,
            "sd({p}) = {sd} vs {}",
            r - 1.0
        );
    }
    // Punch holes: the winding number degrades smoothly and stays near the exact value.
    let mut open = sphere.clone();
    open.faces
        .retain(|f| open.vertices[f[0] as usize].z < 0.8 && open.vertices[f[0] as usize].x < 0.85);
    assert!(!open.report().watertight);
    let ob = MeshBvh::new(open);
    for p in &pts {
        let (fast, exact) = (ob.winding_number(*p), ob.winding_number_exact(*p));
        assert!((fast - exact).abs() < 0.05, "{fast} vs {exact}");
        // Deep inside and far outside, the inside test is still right.
        if p.length() < 0.5 {
            assert!(ob.contains(*p), "{p}: w = {fast}");
        }
        if p.length() > 1.5 {
            assert!(!ob.contains(*p));
        }
    }
}

#[test]
fn procedural_winding_matches_exact() {
    let m = generate(
        Family::Torus,
        3,
        &ProceduralOptions {
            resolution: 40,
            ..Default::default()
        },
    );
    let bvh = MeshBvh::new(m);
    let b = bvh.bbox();
    for i in 0..200 {
        let f = DVec3::new(
            (i as f64 * 0.618).fract(),
            (i as f64 * 0.414).fract(),
            (i as f64 * 0.732).fract(),
        );
        let p = b.min + (b.max - b.min) * f;
        let (fast, exact) = (bvh.winding_number(p), bvh.winding_number_exact(p));
        assert!((fast - exact).abs() < 0.05, "{fast} vs {exact}");
        assert!(
            exact.abs() < 1e-6 || (exact - 1.0).abs() < 1e-6,
            "closed mesh: {exact}"
        );
    }
}

#[test]
fn batch_queries_are_thread_count_independent() {
    let m = common::sphere(0.05, 24);
    let bvh = MeshBvh::new(m);
    let o: Vec<Vec3> = (0..1000)
        .map(|i| Vec3::new(0.0, 0.0, 0.0) + Vec3::splat(i as f32 * 1e-8))
        .collect();
    let d: Vec<Vec3> = (0..1000)
        .map(|i| Vec3::new((i as f32).sin(), (i as f32).cos(), 0.3).normalize())
        .collect();
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| bvh.ray_distances(&o, &d, 0.1));
    let two = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| bvh.ray_distances(&o, &d, 0.1));
    assert_eq!(one, two);
    assert!(
        one.iter().all(|&t| (t - 0.05).abs() < 1.5e-3),
        "rays from the centre hit the sphere at its radius"
    );
}
