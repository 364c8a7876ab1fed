//! The proximity hull never carves the true object away, and carves most of the
//! empty workspace.

use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::TriMesh;
use proximity3d_geometry::{sample_surface, DVec3, MeshBvh};
use proximity3d_sensor::Pose;
use proximity3d_sensor::SensingManifold;
use proximity3d_sim::hull::{proximity_hull, HullOptions};
use proximity3d_sim::response::{GeometricPrior, GeometricPriorConfig, Scene};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};

/// A procedural shape scanned in 64 views by a preset: (sensor, mesh, poses, fields).
fn scanned(
    sensor: &str,
    f: Family,
    seed: u64,
) -> (SensingManifold, TriMesh, Vec<Pose>, Vec<Vec<f32>>) {
    let sensor = SensingManifold::load(sensor).unwrap().0;
    let gp = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&gp, &sensor, ScanConfig::default());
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
    let poses = views.iter().map(|v| v.pose).collect();
    let fields = views.iter().map(|v| v.field.clone()).collect();
    (sensor, mesh, poses, fields)
}

#[test]
fn the_hull_contains_the_object_and_carves_the_rest() {
    for (name, f, seed) in [
        ("hemisphere", Family::Sphere, 0),
        ("hemisphere", Family::Box, 1),
        ("hemisphere", Family::Torus, 2),
        ("palm", Family::Box, 1),
        ("elbow", Family::Torus, 2),
    ] {
        let (sensor, mesh, poses, fields) = scanned(name, f, seed);
        let opts = HullOptions {
            resolution: 64,
            ..Default::default()
        };
        let hull = proximity_hull(&sensor, &poses, &fields, &opts);
        let r = hull.report();
        assert!(r.watertight, "{name} {f:?}: {r:?}");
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
            "{name} {f:?}: {} object points carved away, e.g. {:?}",
            outside.len(),
            outside.first()
        );
        // And the views carved: the hull is a fraction of the workspace, larger
        // than the object.
        let (vh, vo) = (r.signed_volume, mesh.signed_volume());
        assert!(vh >= vo, "{name} {f:?}: hull {vh} < object {vo}");
        assert!(
            vh < 0.3 * opts.workspace.powi(3),
            "{name} {f:?}: hull {vh} of {}",
            opts.workspace.powi(3)
        );
        eprintln!("{name} {f:?}: hull volume {:.2}× the object's", vh / vo);
    }
}

/// A flat palm standing 45–63 mm from the centre leaves the workspace's
/// corners out of every half-ball's reach. Without the enclosure they stay
/// uncarved and join the object; with it the hull is the object's size.
#[test]
fn the_enclosure_cuts_off_the_corners_no_view_reached() {
    let (sensor, mesh, poses, fields) = scanned("palm", Family::Sphere, 0);
    let opts = HullOptions {
        resolution: 64,
        ..Default::default()
    };
    let hull =
        |enclosure| proximity_hull(&sensor, &poses, &fields, &HullOptions { enclosure, ..opts });
    let (cut, whole) = (hull(opts.enclosure), hull(None));
    let box_volume = opts.workspace.powi(3);
    let (vc, vw, vo) = (
        cut.signed_volume(),
        whole.signed_volume(),
        mesh.signed_volume(),
    );
    eprintln!(
        "palm: hull {:.2}× the object with the enclosure, {:.2}× without",
        vc / vo,
        vw / vo
    );
    assert!(cut.report().watertight);
    assert!(vc >= vo && vc < 0.3 * box_volume, "{vc} of {box_volume}");
    // The fault it fixes: the corners reach the workspace's faces.
    let b = whole.bbox();
    assert!(
        b.max.max_element() > 0.45 * opts.workspace,
        "without the enclosure the hull {b:?} stayed inside"
    );
    let b = cut.bbox();
    let o = mesh.bbox();
    assert!(
        (b.max - o.max).max_element() < 0.03 && (o.min - b.min).max_element() < 0.03,
        "hull {b:?} against object {o:?}"
    );
}

/// Object points (the surface pulled 1.5 voxels inwards) that `hull` leaves out.
fn carved_away(mesh: &TriMesh, hull: &TriMesh, cell: f64) -> usize {
    let s = sample_surface(mesh, 4000, 7);
    let hb = MeshBvh::new(hull.clone());
    s.points
        .iter()
        .zip(&s.normals)
        .filter(|(p, n)| hb.winding_number(**p - **n * 1.5 * cell) < 0.5)
        .count()
}

/// A dead channel reads zero in front of the object, and a zero carves the
/// half-ball over its site: the object loses a bite in every view that has one.
/// With the dead-channel rule a zero among felt neighbours carves nothing, and
/// the hull holds the object again; on clean fields the rule keeps it too.
#[test]
fn the_dead_channel_rule_keeps_dead_channels_from_carving_the_object() {
    let (sensor, mesh, poses, fields) = scanned("hemisphere", Family::Box, 1);
    let nb = sensor.neighbours();
    let mut dead = fields.clone();
    let mut killed = 0;
    for f in &mut dead {
        // One channel per view that felt something, as all its neighbours did.
        let inside =
            (0..f.len()).find(|&j| f[j] > 0.0 && nb[j].iter().all(|&k| f[k as usize] > 0.0));
        if let Some(j) = inside {
            f[j] = 0.0;
            killed += 1;
        }
    }
    assert!(
        killed > 10,
        "only {killed} views have a channel inside the object's footprint"
    );
    let opts = HullOptions {
        resolution: 64,
        ..Default::default()
    };
    let rule = HullOptions {
        dead_channels: true,
        ..opts
    };
    let cell = opts.workspace / opts.resolution as f64;
    let plain = carved_away(&mesh, &proximity_hull(&sensor, &poses, &dead, &opts), cell);
    let kept = carved_away(&mesh, &proximity_hull(&sensor, &poses, &dead, &rule), cell);
    let clean = carved_away(
        &mesh,
        &proximity_hull(&sensor, &poses, &fields, &rule),
        cell,
    );
    eprintln!("{killed} dead channels: {plain} of 4000 object points carved away without the rule, {kept} with it");
    assert!(
        plain > 40,
        "the dead channels carved only {plain} object points"
    );
    assert_eq!(kept, 0, "with the rule, {kept} object points carved away");
    assert_eq!(
        clean, 0,
        "on clean fields, {clean} object points carved away"
    );
}
