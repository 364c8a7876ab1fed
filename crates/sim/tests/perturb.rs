//! Perturbed scans: seeded, within their bounds, and the fields stay the true
//! poses' fields up to gain, noise and dead channels.

use glam::{DMat3, DVec3};
use proximity3d_sensor::{Pose, SensingManifold};
use proximity3d_sim::perturb::Perturbation;
use proximity3d_sim::scan_set::ScanSet;

fn scans() -> ScanSet {
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let poses: Vec<Pose> = (0..40)
        .map(|i| {
            Pose::new(
                DMat3::from_rotation_z(i as f64 * 0.1),
                DVec3::new(0.0, 0.0, -0.1 - 0.001 * i as f64),
            )
        })
        .collect();
    let fields = (0..40)
        .map(|i| {
            (0..sensor.len())
                .map(|j| ((i + j) % 7) as f32 / 10.0)
                .collect()
        })
        .collect();
    ScanSet::from_views(&sensor, "prior", poses, fields, Default::default())
}

#[test]
fn perturbed_scans_are_seeded_and_stay_within_their_bounds() {
    let clean = scans();
    let p = Perturbation::default();
    let a = p.apply(&clean, 3);
    assert_eq!(a.fields, p.apply(&clean, 3).fields);
    assert_ne!(a.fields, p.apply(&clean, 4).fields);
    let n = clean.channels;
    // Dead channels read 0 in every view; the rest are within gain and 5σ of noise.
    let dead: Vec<bool> = (0..n)
        .map(|j| a.fields.iter().all(|f| f[j] == 0.0))
        .collect();
    let dead_count = dead.iter().filter(|&&d| d).count();
    assert!(dead_count <= 10, "{dead_count} dead channels of {n}");
    for (fa, fc) in a.fields.iter().zip(&clean.fields) {
        for j in (0..n).filter(|&j| !dead[j]) {
            let (x, c) = (fa[j] as f64, fc[j] as f64);
            assert!((0.0..=1.0).contains(&x));
            assert!(x >= c * 0.9 - 0.05 && x <= c * 1.1 + 0.05, "{c} → {x}");
        }
    }
    // Each pose moves by 1° and 1 mm exactly.
    for (pa, pc) in a.poses.iter().zip(&clean.poses) {
        let d = (pa.translation - pc.translation).length();
        assert!((d - 0.001).abs() < 1e-9, "moved {d}");
        let r = pa.rotation * pc.rotation.transpose();
        let angle = ((r.x_axis.x + r.y_axis.y + r.z_axis.z - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos();
        assert!((angle - 1f64.to_radians()).abs() < 1e-6, "turned {angle}");
    }
    assert!(a.metadata.contains_key("perturbation"));
}
