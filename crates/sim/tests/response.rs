use glam::DMat3;
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::{DVec3, TriMesh};
use proximity3d_sensor::{Pose, Preset};
use proximity3d_sim::response::hemisphere_directions;
use proximity3d_sim::scanner::object_key;
use proximity3d_sim::{
    GeometricPrior, GeometricPriorConfig, ResponseModel, ScanConfig, Scanner, Scene,
};

/// A 1 m × 1 m slab whose top face is the plane z = 0.
fn plane() -> Scene {
    Scene::new(TriMesh::cuboid(
        DVec3::new(-0.5, -0.5, -0.1),
        DVec3::new(0.5, 0.5, 0.0),
    ))
}

/// A frame whose normal (third column) points down, at the plane.
fn facing_down() -> DMat3 {
    DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z)
}

#[test]
fn directions_are_stratified_unit_and_in_the_upper_hemisphere() {
    let d = hemisphere_directions(512, 0);
    assert_eq!(d.len(), 512);
    assert!(d
        .iter()
        .all(|v| (v.length() - 1.0).abs() < 1e-12 && v.z > 0.0));
    // Uniform over solid angle: the mean direction is (0, 0, 1/2).
    let m = d.iter().fold(DVec3::ZERO, |a, b| a + *b) / 512.0;
    assert!(
        m.truncate().length() < 0.01 && (m.z - 0.5).abs() < 1e-3,
        "{m}"
    );
    assert_ne!(hemisphere_directions(512, 1), d, "seeded");
    assert_eq!(hemisphere_directions(512, 0), d, "reproducible");
}

#[test]
fn plane_response_is_one_minus_h_over_dmax_squared() {
    let scene = plane();
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    for h_mm in [1.0, 3.0, 5.0, 10.0, 15.0, 20.0, 25.0, 28.0] {
        let h = h_mm * 1e-3;
        let g = prior.site_response(&scene, DVec3::new(0.01, -0.02, h), &facing_down()) as f64;
        let want = (1.0 - h / 0.03).powi(2);
        assert!(
            (g - want).abs() <= 0.01 * want,
            "h = {h_mm} mm: g = {g}, want {want}"
        );
    }
    // Beyond d_max the response is exactly zero, and facing away it is zero too.
    assert_eq!(
        prior.site_response(&scene, DVec3::new(0.0, 0.0, 0.0301), &facing_down()),
        0.0
    );
    assert_eq!(
        prior.site_response(&scene, DVec3::new(0.0, 0.0, 0.005), &DMat3::IDENTITY),
        0.0
    );
}

#[test]
fn responses_are_the_same_at_one_and_two_threads() {
    let m = generate(
        Family::Torus,
        1,
        &ProceduralOptions {
            resolution: 40,
            ..Default::default()
        },
    );
    let scene = Scene::new(m);
    let sensor = Preset::Hemisphere.build();
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&prior, &sensor, ScanConfig::default());
    let key = object_key(scene.mesh());
    let run = |t: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| scanner.scan(&scene, 7, key, 12).unwrap())
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
    // respond() (parallel over sites) agrees with the serial path.
    let p = a[3].pose;
    let par = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap()
        .install(|| prior.respond(&scene, &sensor, &p));
    assert_eq!(par, prior.respond_serial(&scene, &sensor, &p));
    assert_eq!(par, a[3].field);
}

#[test]
fn scanned_views_lie_in_the_band_and_clear_of_the_object() {
    let cfg = ScanConfig::default();
    for (family, preset) in [
        (Family::Box, Preset::Hemisphere),
        (Family::Branched, Preset::Palm),
        (Family::Cone, Preset::Elbow),
    ] {
        let scene = Scene::new(generate(
            family,
            2,
            &ProceduralOptions {
                resolution: 40,
                ..Default::default()
            },
        ));
        let sensor = preset.build();
        let prior = GeometricPrior::new(GeometricPriorConfig::default());
        let scanner = Scanner::new(&prior, &sensor, cfg);
        let views = scanner
            .scan(&scene, 3, object_key(scene.mesh()), 24)
            .unwrap();
        let body = proximity3d_geometry::MeshBvh::new(sensor.surface.clone().unwrap());
        for (i, v) in views.iter().enumerate() {
            let gmax = v.field.iter().cloned().fold(0.0f32, f32::max) as f64;
            assert!(
                gmax >= cfg.band[0] && gmax <= cfg.band[1],
                "{family:?}/{preset:?} view {i}: max {gmax}"
            );
            assert!(
                v.clearance >= cfg.clearance,
                "view {i}: clearance {}",
                v.clearance
            );
            // Independently: every object vertex is outside the sensor body and at
            // least the clearance from it (to the vertex sampling of the check).
            let inv = v.pose.inverse();
            for p in &scene.mesh().vertices {
                let q = inv.apply(*p);
                assert!(
                    body.distance(q) >= cfg.clearance - 1e-9 && !body.contains(q),
                    "view {i}"
                );
            }
            // The field matches a fresh evaluation at the pose.
            assert_eq!(v.field, prior.respond_serial(&scene, &sensor, &v.pose));
            assert!(v.pose.validate(i).is_ok());
        }
        // Views differ from each other.
        assert_ne!(views[0].pose, views[1].pose);
    }
}

#[test]
fn sites_far_away_respond_exactly_zero() {
    let scene = plane();
    let sensor = Preset::Hemisphere.build();
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    let far = Pose::new(DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.2));
    assert!(prior
        .respond(&scene, &sensor, &far)
        .iter()
        .all(|&g| g == 0.0));
}
