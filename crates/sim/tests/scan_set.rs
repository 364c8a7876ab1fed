use std::collections::HashMap;

use glam::{DMat3, DVec3};
use proximity3d_sensor::{Pose, Preset};
use proximity3d_sim::ScanSet;

fn set() -> ScanSet {
    let s = Preset::Hemisphere.build();
    let poses = (0..5)
        .map(|i| {
            Pose::new(
                DMat3::from_rotation_z(i as f64) * DMat3::from_rotation_x(0.3),
                DVec3::new(0.01 * i as f64, 0.0, 0.1),
            )
        })
        .collect();
    let fields = (0..5)
        .map(|i| {
            (0..100)
                .map(|j| ((i * 100 + j) as f32 * 0.001).fract())
                .collect()
        })
        .collect();
    ScanSet {
        sensor_name: s.name.clone(),
        sensor_hash: s.content_hash(),
        channels: 100,
        response_model: "geometric_prior".into(),
        poses,
        fields,
        metadata: HashMap::from([("seed".to_string(), "3".to_string())]),
    }
}

#[test]
fn safetensors_and_json_round_trip() {
    let d = tempfile::tempdir().unwrap();
    let a = set();
    for name in ["s.safetensors", "s.json"] {
        let p = d.path().join(name);
        if name.ends_with("json") {
            a.write_json(&p).unwrap();
        } else {
            a.write_safetensors(&p).unwrap();
        }
        let b = ScanSet::read(&p).unwrap();
        assert_eq!(b.fields, a.fields, "{name}");
        assert_eq!(b.metadata.get("seed").map(String::as_str), Some("3"));
        for (x, y) in a.poses.iter().zip(&b.poses) {
            assert!(
                (x.rotation - y.rotation)
                    .to_cols_array()
                    .iter()
                    .all(|e| e.abs() < 1e-6),
                "{name}"
            );
            assert!(x.translation.distance(y.translation) < 1e-7);
            assert!(y.validate(0).is_ok());
        }
        b.check_sensor(&Preset::Hemisphere.build()).unwrap();
        let e = b
            .check_sensor(&Preset::Palm.build())
            .unwrap_err()
            .to_string();
        assert!(e.contains("hemisphere") && e.contains("palm"), "{e}");
    }
}

#[test]
fn raw_capacitance_with_baseline_is_normalised() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("hw.json");
    let s = Preset::Hemisphere.build();
    let raw: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            (0..100)
                .map(|j| 10.0 + if j == 7 { 4.0 * (i + 1) as f64 } else { 0.0 })
                .collect()
        })
        .collect();
    let j = serde_json::json!({
        "format": "proximity3d-scans", "version": 1,
        "sensor": {"name": "hemisphere", "hash": s.content_hash(), "channels": 100},
        "response_model": "measured", "units": "m",
        "poses": [{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,0.1]}, {"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,0.09]}],
        "raw": raw, "baseline": vec![10.0; 100],
    });
    std::fs::write(&p, j.to_string()).unwrap();
    let set = ScanSet::read(&p).unwrap();
    // |C̃ − C₀| divided by the largest difference of the scan.
    assert_eq!(set.fields[0][7], 0.5);
    assert_eq!(set.fields[1][7], 1.0);
    assert_eq!(set.fields[0][8], 0.0);
}

#[test]
fn malformed_scans_are_rejected_with_the_view() {
    let d = tempfile::tempdir().unwrap();
    let mut a = set();
    a.fields[2][5] = f32::NAN;
    let e = a
        .write_safetensors(&d.path().join("x.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("view 2") && e.contains("channel 5"), "{e}");
    let mut a = set();
    a.fields[1].pop();
    assert!(a
        .write_json(&d.path().join("x.json"))
        .unwrap_err()
        .to_string()
        .contains("view 1"));
    let p = d.path().join("junk.safetensors");
    std::fs::write(&p, b"not a file at all").unwrap();
    let e = ScanSet::read(&p).unwrap_err().to_string();
    assert!(e.contains("junk.safetensors"), "{e}");
    let p = d.path().join("bad.json");
    std::fs::write(&p, r#"{"format": "proximity3d-scans", "version": 1, "sensor": {"name": "h", "hash": "x", "channels": 2}, "response_model": "m", "units": "mm", "poses": [], "fields": []}"#).unwrap();
    assert!(ScanSet::read(&p)
        .unwrap_err()
        .to_string()
        .contains("metres"));
}
