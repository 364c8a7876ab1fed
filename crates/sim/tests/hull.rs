//! The proximity hull never carves the true object away, and carves most of the
//! empty workspace.

use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::{sample_surface, DVec3, MeshBvh};
use proximity3d_sensor::SensingManifold;
use proximity3d_sim::hull::{proximity_hull, HullOptions};
use proximity3d_sim::response::{GeometricPrior, GeometricPriorConfig, Scene};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};

#[test]
fn the_hull_contains_the_object_and_carves_the_rest() {
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let gp = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&gp, &sensor, ScanConfig::default());
    for (f, seed) in [(Family::Sphere, 0), (Family::Box, 1), (Family::Torus, 2)] {
        let mesh = generate(
            f,
            seed,
            &ProceduralOptions {
                resolution: 48,
                ..Default::default()
            },
        );
        let scene = Scene::new(mesh.clone());
        let views = scanner.scan(&scene, 0, object_key(&mesh), 64).unwrap();
        let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
        let fields: Vec<_> = views.iter().map(|v| v.field.clone()).collect();
        let opts = HullOptions {
            resolution: 64,
            ..Default::default()
        };
        let hull = proximity_hull(&sensor, &poses, &fields, &opts);
        let r = hull.report();
        assert!(r.watertight, "{f:?}: {r:?}");
        let cell = opts.workspace / opts.resolution as f64;
        // Every point of the object (its surface, pulled one voxel inwards) is
        // inside the hull.
        let s = sample_surface(&mesh, 4000, 7);
        let hb = MeshBvh::new(hull.clone());
        let outside: Vec<DVec3> = s
            .points
            .iter()
            .zip(&s.normals)
            .map(|(p, n)| *p - *n * 1.5 * cell)
            .filter(|p| hb.winding_number(*p) < 0.5)
            .collect();
        assert!(
            outside.is_empty(),
            "{f:?}: {} object points carved away, e.g. {:?}",
            outside.len(),
            outside.first()
        );
        // And the views carved: the hull is a fraction of the workspace, larger
        // than the object.
        let (vh, vo) = (r.signed_volume, mesh.signed_volume());
        assert!(vh >= vo, "{f:?}: hull {vh} < object {vo}");
        assert!(
            vh < 0.3 * opts.workspace.powi(3),
            "{f:?}: hull {vh} of {}",
            opts.workspace.powi(3)
        );
        eprintln!("{f:?}: hull volume {:.2}× the object's", vh / vo);
    }
}
