use std::collections::BTreeMap;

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
    ScanSet::from_views(
        &s,
        "geometric_prior",
        poses,
        fields,
        BTreeMap::from([("seed".to_string(), "3".to_string())]),
    )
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

/// A safetensors scans file of `set()` with its metadata edited by `edit`.
fn with_metadata(edit: impl Fn(&mut BTreeMap<String, String>)) -> Vec<u8> {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("s.safetensors");
    set().write_safetensors(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let mut meta: BTreeMap<String, String> =
        header.metadata().clone().unwrap().into_iter().collect();
    edit(&mut meta);
    let t = |name: &str| {
        let t = st.tensor(name).unwrap();
        (t.shape().to_vec(), t.data().to_vec())
    };
    let (fs, fd) = t("fields");
    let (ps, pd) = t("poses");
    proximity3d_sim::scan_set::encode_safetensors(&[("fields", fs, &fd), ("poses", ps, &pd)], &meta)
        .unwrap()
}

#[test]
fn safetensors_metadata_is_checked_like_the_json_reader_does() {
    let p = std::path::Path::new("edited.safetensors");
    let read = |bytes: Vec<u8>| ScanSet::from_safetensors(p, &bytes);
    assert!(read(with_metadata(|_| {})).is_ok());
    let cases: [(&str, &str, &str); 5] = [
        ("version", "2", "reads scans files of version 1"),
        ("version", "abc", "not a version number"),
        ("units", "mm", "metres"),
        ("format", "other-tool", "'format' is 'other-tool'"),
        ("channels", "x", "'channels' is not a number"),
    ];
    for (key, value, want) in cases {
        let e = read(with_metadata(|m| {
            m.insert(key.into(), value.into());
        }))
        .unwrap_err()
        .to_string();
        assert!(
            e.contains(want) && e.contains("edited.safetensors"),
            "{key}={value}: {e}"
        );
    }
    for key in ["format", "version", "units"] {
        let e = read(with_metadata(|m| {
            m.remove(key);
        }))
        .unwrap_err()
        .to_string();
        assert!(e.contains(&format!("'{key}' is missing")), "{key}: {e}");
    }
}

#[test]
fn fields_outside_the_normalised_range_and_far_poses_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("x.safetensors");
    for bad in [-0.1f32, 1.5, 1e6] {
        let mut a = set();
        a.fields[3][9] = bad;
        let e = a.write_safetensors(&p).unwrap_err().to_string();
        assert!(
            e.contains("view 3") && e.contains("channel 9") && e.contains("[0, 1]"),
            "{bad}: {e}"
        );
    }
    let mut a = set();
    a.poses[4].translation = DVec3::new(1e6, 0.0, 0.0);
    let e = a
        .write_json(&d.path().join("x.json"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("view 4") && e.contains("wrong units"), "{e}");
}

#[test]
fn suspect_fields_are_warned_about() {
    let mut a = set();
    assert!(a.field_warnings().is_empty());
    for f in &mut a.fields {
        f.iter_mut().for_each(|v| *v = 0.0);
    }
    let w = a.field_warnings();
    assert!(w.len() == 1 && w[0].contains("nothing was sensed"), "{w:?}");
    a.fields[2].iter_mut().for_each(|v| *v = 1.0);
    let w = a.field_warnings();
    assert!(
        w.len() == 1 && w[0].contains("1 of 5 views") && w[0].contains("view 2"),
        "{w:?}"
    );
}

#[test]
fn json_scans_are_the_same_bytes_every_time() {
    let d = tempfile::tempdir().unwrap();
    let mut a = set();
    for k in 0..40 {
        a.metadata.insert(format!("key{k}"), k.to_string());
    }
    let (p, q) = (d.path().join("a.json"), d.path().join("b.json"));
    a.write_json(&p).unwrap();
    // A second set built from scratch (a fresh map) writes the same file.
    let mut b = set();
    for k in (0..40).rev() {
        b.metadata.insert(format!("key{k}"), k.to_string());
    }
    b.write_json(&q).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
}

#[test]
fn scans_of_a_renamed_preset_are_told_apart_and_found_by_their_hash() {
    // Scans made with the gnomonic dome when it was still called `hemisphere`.
    let old = Preset::HemisphereGnomonic.build();
    let mut a = set();
    a.sensor_name = "hemisphere".into();
    a.sensor_hash = old.content_hash();
    let e = a
        .check_sensor(&Preset::Hemisphere.build())
        .unwrap_err()
        .to_string();
    assert!(e.contains("now called 'hemisphere-gnomonic'"), "{e}");
    let (m, note) =
        proximity3d_sensor::SensingManifold::load_recorded(&a.sensor_name, &a.sensor_hash).unwrap();
    assert_eq!(m.content_hash(), old.content_hash());
    assert!(note.unwrap().contains("hemisphere-gnomonic"));
    // A hash no preset has is an error that names both.
    let e = proximity3d_sensor::SensingManifold::load_recorded("hemisphere", "0123456789abcdef")
        .unwrap_err()
        .to_string();
    assert!(e.contains("0123456789ab") && e.contains("no preset"), "{e}");
}

/// A reference sensor made from the hemisphere preset: its manifold file with
/// the channel order reversed, and a config over a 10 × 10 readout with
/// per-channel means and one standard deviation.
fn reference() -> (
    proximity3d_sensor::SensingManifold,
    proximity3d_sensor::reference::ReferenceManifold,
    proximity3d_sensor::reference::ReferenceSensorConfig,
) {
    use proximity3d_sensor::reference::{OneOrMany, ReferenceManifold, ReferenceSensorConfig};
    let r = ReferenceManifold::from_manifold(
        &Preset::Hemisphere.build(),
        0.05,
        Some((0..100).rev().collect()),
    );
    let c = ReferenceSensorConfig {
        manifold: "Hemisphere.json".into(),
        raw_response_shape: [10, 10],
        active_response_indices: (0..100).collect(),
        response_multiplier: -0.5,
        response_bias: 0.25,
        response_mean: OneOrMany::Many((0..100).map(|k| 0.001 * k as f64).collect()),
        response_std: OneOrMany::One(0.01),
    };
    (r.to_manifold(0.05).unwrap(), r, c)
}

fn readout_json(sensor: Option<serde_json::Value>, readout: &[Vec<f64>]) -> serde_json::Value {
    let pose = serde_json::json!({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,0.1]});
    let mut j = serde_json::json!({
        "format": "proximity3d-scans", "version": 1,
        "response_model": "measured", "units": "m",
        "poses": vec![pose; readout.len()],
        "readout": readout,
    });
    if let Some(s) = sensor {
        j["sensor"] = s;
    }
    j
}

#[test]
fn raw_readouts_are_standardised_on_import_and_the_units_are_recorded() {
    use proximity3d_sensor::FieldUnits;
    use proximity3d_sim::ReferenceSensor;
    let d = tempfile::tempdir().unwrap();
    let (m, r, c) = reference();
    let refs = ReferenceSensor {
        sensor: &m,
        manifold: &r,
        config: &c,
    };
    let readout: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..100).map(|k| 1.0 + 0.01 * (k + i) as f64).collect())
        .collect();
    let p = d.path().join("raw.json");
    std::fs::write(&p, readout_json(None, &readout).to_string()).unwrap();

    // Without the config the readout cannot be read, and the error says how.
    let e = ScanSet::read(&p).unwrap_err().to_string();
    assert!(e.contains("raw.json") && e.contains("scans import"), "{e}");

    let set = ScanSet::import(&p, refs).unwrap();
    assert_eq!(set.sensor_hash, m.content_hash());
    assert_eq!(set.field_units, c.field_units(&r));
    for (view, raw) in readout.iter().enumerate() {
        // Site j reads raw channel 99 − j: (raw · m + b − mean) / std.
        for j in [0usize, 7, 99] {
            let k = 99 - j;
            let want = (raw[k] * -0.5 + 0.25 - 0.001 * k as f64) / 0.01;
            let got = set.fields[view][j] as f64;
            assert!(
                (got - want).abs() < 1e-3 * want.abs().max(1.0),
                "view {view} site {j}: {got} vs {want}"
            );
        }
    }
    // Far outside [0, 1], which is legal in these units.
    assert!(set.fields[0][0] < -50.0);

    // The record survives both file forms.
    for name in ["s.safetensors", "s.json"] {
        let q = d.path().join(name);
        set.write(&q).unwrap();
        let back = ScanSet::read(&q).unwrap();
        assert_eq!(back.field_units, set.field_units, "{name}");
        assert_eq!(back.fields, set.fields, "{name}");
    }
    // Proximity consumers refuse these units, naming both.
    let e = set.check_field_units(&FieldUnits::Proximity).unwrap_err();
    assert!(e.contains("standardised") && e.contains("[0, 1]"), "{e}");
    let e =
        proximity3d_sim::hull::hull_of_scans(&m, &set, &[0, 1], &Default::default()).unwrap_err();
    assert!(e.contains("carves"), "{e}");
    // Files that record nothing are proximity fields, as before.
    assert_eq!(field_units_of_old_file(), FieldUnits::Proximity);
}

fn field_units_of_old_file() -> proximity3d_sensor::FieldUnits {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("old.safetensors");
    set().write_safetensors(&p).unwrap();
    ScanSet::read(&p).unwrap().field_units
}

#[test]
fn bad_readouts_name_the_view_and_the_sensor() {
    use proximity3d_sim::ReferenceSensor;
    let d = tempfile::tempdir().unwrap();
    let (m, r, c) = reference();
    let refs = ReferenceSensor {
        sensor: &m,
        manifold: &r,
        config: &c,
    };
    let good: Vec<f64> = vec![1.0; 100];
    let cases: Vec<(serde_json::Value, &str)> = vec![
        (
            readout_json(None, &[good.clone(), vec![1.0; 80]]),
            "view 1: 80 raw values for a 100-channel readout",
        ),
        (
            readout_json(None, &[good.clone(), good.clone()]).tap(|j| {
                j["poses"].as_array_mut().unwrap().pop();
            }),
            "1 poses but 2 fields",
        ),
        (
            readout_json(
                Some(
                    serde_json::json!({"name": "palm", "hash": Preset::Palm.build().content_hash(), "channels": 100}),
                ),
                std::slice::from_ref(&good),
            ),
            "'palm'",
        ),
        (
            readout_json(None, std::slice::from_ref(&good)).tap(|j| {
                j["field_units"] = serde_json::json!({"kind": "proximity"});
            }),
            "leave 'field_units' out",
        ),
        (
            readout_json(None, std::slice::from_ref(&good)).tap(|j| {
                j["fields"] = serde_json::json!([vec![0.0; 100]]);
            }),
            "give one of",
        ),
    ];
    for (k, (j, want)) in cases.into_iter().enumerate() {
        let p = d.path().join(format!("bad{k}.json"));
        std::fs::write(&p, j.to_string()).unwrap();
        let e = ScanSet::import(&p, refs).unwrap_err().to_string();
        assert!(e.contains(want), "case {k}: {e}");
    }
}

/// Edits a JSON value in place and hands it back.
trait Tap {
    fn tap(self, f: impl FnOnce(&mut Self)) -> Self;
}

impl Tap for serde_json::Value {
    fn tap(mut self, f: impl FnOnce(&mut Self)) -> Self {
        f(&mut self);
        self
    }
}

#[test]
fn a_carving_margin_past_d_max_is_refused_naming_both() {
    use proximity3d_sim::hull::{hull_of_scans, HullOptions};
    let m = Preset::Hemisphere.build();
    let a = set();
    // The set records no d_max, so the hull's own (30 mm) is the range.
    for margin in [0.03, 0.5, -0.001, f64::NAN] {
        let opts = HullOptions {
            resolution: 8,
            margin,
            ..Default::default()
        };
        let e = hull_of_scans(&m, &a, &[0, 1], &opts).unwrap_err();
        assert!(
            e.contains("margin") && e.contains("0.03 m"),
            "{margin}: {e}"
        );
    }
    let opts = HullOptions {
        resolution: 8,
        ..Default::default()
    };
    assert!(hull_of_scans(&m, &a, &[0, 1], &opts).is_ok());
}
