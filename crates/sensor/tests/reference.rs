//! The reference code's file formats: read, checked with the element named,
//! converted, and written back.

use proximity3d_sensor::reference::{
    load, ReferenceManifold, ReferenceSensorConfig, DEFAULT_RADIUS,
};
use proximity3d_sensor::{FieldUnits, SensingManifold};
use serde_json::{json, Value};

/// A 10 × 10 latitude–longitude grid on the unit sphere whose poles lie on the
/// rim (site 10 i + j at (x_i, r_i cos φ_j, r_i sin φ_j)), with the woven
/// 4-neighbourhood, written in the reference's schema; the channel order is
/// reversed, so that it is not the identity.
fn dome() -> Value {
    let (mut positions, mut frames, mut neighbors) = (vec![], vec![], vec![]);
    for i in 0..10 {
        let x = (i as f64 - 4.5) * 0.1951447;
        let r = (1.0 - x * x).sqrt();
        for j in 0..10 {
            let phi = (9.0 + 18.0 * j as f64).to_radians();
            let n = [x, r * phi.cos(), r * phi.sin()];
            // Column 0 along +x (made orthogonal to n), column 2 the normal.
            let t1 = {
                let d = [1.0 - n[0] * n[0], -n[0] * n[1], -n[0] * n[2]];
                let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                [d[0] / l, d[1] / l, d[2] / l]
            };
            let t2 = [
                n[1] * t1[2] - n[2] * t1[1],
                n[2] * t1[0] - n[0] * t1[2],
                n[0] * t1[1] - n[1] * t1[0],
            ];
            positions.push(json!(n));
            frames.push(json!([
                [t1[0], t2[0], n[0]],
                [t1[1], t2[1], n[1]],
                [t1[2], t2[2], n[2]]
            ]));
            let mut nb = vec![];
            if j > 0 {
                nb.push(10 * i + j - 1);
            }
            if j < 9 {
                nb.push(10 * i + j + 1);
            }
            if i > 0 {
                nb.push(10 * (i - 1) + j);
            }
            if i < 9 {
                nb.push(10 * (i + 1) + j);
            }
            neighbors.push(json!(nb));
        }
    }
    json!({
        "schema_version": 1,
        "name": "Hemisphere",
        "positions": positions,
        "frames": frames,
        "neighbors": neighbors,
        "response_channel_indices": (0..100).rev().collect::<Vec<_>>(),
    })
}

fn write(dir: &std::path::Path, name: &str, v: &Value) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_string_pretty(v).unwrap()).unwrap();
    p
}

#[test]
fn a_reference_manifold_loads_converts_and_round_trips() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "Hemisphere.json", &dome());
    let r = ReferenceManifold::read(&p).unwrap();
    let m = r.to_manifold(DEFAULT_RADIUS).unwrap();
    assert_eq!(m.len(), 100);
    assert_eq!(
        m.edges.len(),
        2 * 10 * 9,
        "the 4-neighbourhood, no wraparound"
    );
    // Site 10 i + j = (x_i, r_i cos φ_j, r_i sin φ_j) · 50 mm.
    for (i, j) in [(0usize, 0usize), (4, 7), (9, 9)] {
        let x = (i as f64 - 4.5) * 0.1951447;
        let r = (1.0 - x * x).sqrt();
        let phi = (9.0 + 18.0 * j as f64).to_radians();
        let s = m.sites[10 * i + j] / 0.05;
        assert!(
            (s.x - x).abs() < 1e-12
                && (s.y - r * phi.cos()).abs() < 1e-12
                && (s.z - r * phi.sin()).abs() < 1e-12
        );
        // The normal points out, column 0 has no component against +x.
        let f = m.frames[10 * i + j];
        assert!((f.z_axis - s.normalize()).length() < 1e-12);
        assert!(f.x_axis.x > 0.0);
    }
    // Back to the reference's schema: the same file.
    let back = ReferenceManifold::from_manifold(
        &m,
        DEFAULT_RADIUS,
        Some(r.response_channel_indices.clone()),
    );
    assert_eq!(
        back.neighbors,
        r.neighbors
            .iter()
            .map(|row| {
                let mut row = row.clone();
                row.sort();
                row
            })
            .collect::<Vec<_>>()
    );
    assert_eq!(back.response_channel_indices, r.response_channel_indices);
    for (a, b) in back.positions.iter().zip(&r.positions) {
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12));
    }
    let q = d.path().join("again.json");
    back.write(&q).unwrap();
    assert_eq!(ReferenceManifold::read(&q).unwrap(), back);
    // Anywhere a sensor is taken, the file is one.
    let (loaded, _) = SensingManifold::load(p.to_str().unwrap()).unwrap();
    assert_eq!(loaded.content_hash(), m.content_hash());
}

#[test]
fn reference_files_are_checked_as_its_loader_checks_them() {
    let d = tempfile::tempdir().unwrap();
    let edit = |f: &dyn Fn(&mut Value)| {
        let mut v = dome();
        f(&mut v);
        v
    };
    let cases: Vec<(Value, &str)> = vec![
        (edit(&|v| v["schema_version"] = json!(2)), "schema_version"),
        (edit(&|v| v["name"] = json!("")), "name"),
        (
            edit(&|v| v["positions"][5] = v["positions"][3].clone()),
            "positions[5]: duplicates positions[3]",
        ),
        (
            edit(&|v| v["positions"][3] = json!([0.1, 0.2])),
            "positions[3]",
        ),
        (
            edit(&|v| v["frames"][4][0][0] = json!(2.0)),
            "frames[4]: not orthonormal",
        ),
        (
            edit(&|v| {
                for r in 0..3 {
                    let x = v["frames"][6][r][0].clone();
                    v["frames"][6][r][0] = json!(-x.as_f64().unwrap());
                }
            }),
            "frames[6]: left-handed",
        ),
        (
            edit(&|v| v["neighbors"][0] = json!([1, 10, 0])),
            "neighbors[0]: a self-loop",
        ),
        (
            edit(&|v| v["neighbors"][0] = json!([1, 10, 55])),
            "no reverse edge",
        ),
        (
            edit(&|v| v["neighbors"][2] = json!([])),
            "neighbors[2]: no neighbours",
        ),
        (
            edit(&|v| v["response_channel_indices"][0] = json!(1)),
            "not a permutation",
        ),
        (
            edit(&|v| v["response_channel_indices"][0] = json!(-1)),
            "response_channel_indices[0]",
        ),
    ];
    for (k, (v, want)) in cases.into_iter().enumerate() {
        let p = write(d.path(), &format!("bad{k}.json"), &v);
        let e = ReferenceManifold::read(&p).unwrap_err().to_string();
        assert!(
            e.contains(want) && e.contains(&format!("bad{k}.json")),
            "case {k}: {e}"
        );
    }
    // Two halves without a bridge: not connected.
    let mut v = dome();
    for j in 0..10 {
        let keep: Vec<Value> = v["neighbors"][40 + j]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x.as_u64() != Some(50 + j as u64))
            .cloned()
            .collect();
        v["neighbors"][40 + j] = json!(keep);
        let keep: Vec<Value> = v["neighbors"][50 + j]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x.as_u64() != Some(40 + j as u64))
            .cloned()
            .collect();
        v["neighbors"][50 + j] = json!(keep);
    }
    let p = write(d.path(), "split.json", &v);
    let e = ReferenceManifold::read(&p).unwrap_err().to_string();
    assert!(e.contains("not connected"), "{e}");
}

fn config(manifold: &str) -> String {
    let mean: Vec<String> = (0..100).map(|k| format!("{}", 0.001 * k as f64)).collect();
    format!(
        "manifold = \"{manifold}\"\nraw_response_shape = [10, 10]\nactive_response_indices = [{}]\nresponse_multiplier = -0.5\nresponse_bias = 0.25\nresponse_mean = [{}]\nresponse_std = 0.01\n",
        (0..100).map(|k| k.to_string()).collect::<Vec<_>>().join(", "),
        mean.join(", ")
    )
}

#[test]
fn a_reference_sensor_config_is_checked_against_its_manifold_and_normalises() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "Hemisphere.json", &dome());
    let cp = d.path().join("Hemisphere.toml");
    std::fs::write(&cp, config("Hemisphere.json")).unwrap();
    let (m, _, c) = load(&cp, DEFAULT_RADIUS).unwrap();
    assert_eq!(m.len(), 100);
    let c = c.unwrap();
    // (raw · m + b − mean) / std: channel 7 of a raw 2.0 → (−1 + 0.25 − 0.007) / 0.01.
    let f = c.normalize(&vec![2.0; 100]).unwrap();
    assert!((f[7] - (-0.757 / 0.01)).abs() < 1e-9, "{}", f[7]);
    assert!(c.normalize(&[1.0; 3]).is_err());
    // Round trip of the config.
    let again = d.path().join("again.toml");
    c.write(&again).unwrap();
    assert_eq!(ReferenceSensorConfig::read(&again).unwrap(), c);
    // Loaded as a sensor anywhere.
    let (s, _) = SensingManifold::load(cp.to_str().unwrap()).unwrap();
    assert_eq!(s.content_hash(), m.content_hash());
    // Wrong configs name what is wrong.
    let bad = [
        (
            config("Hemisphere.json").replace("response_std = 0.01", "response_std = 0.0"),
            "response_std[0]",
        ),
        (
            config("Hemisphere.json").replace("[0, 1, 2,", "[0, 1, 200,"),
            "active_response_indices[2]",
        ),
        (
            config("Hemisphere.json").replace("[10, 10]", "[0, 10]"),
            "raw_response_shape",
        ),
        (
            config("Hemisphere.json").replace("= [0, 1, 2,", "= [1, 2,"),
            "99 active channels for a manifold of 100 sites",
        ),
    ];
    for (k, (text, want)) in bad.iter().enumerate() {
        let p = d.path().join(format!("bad{k}.toml"));
        std::fs::write(&p, text).unwrap();
        let e = load(&p, DEFAULT_RADIUS).unwrap_err().to_string();
        assert!(e.contains(want), "case {k}: {e}");
    }
}

#[test]
fn a_readout_becomes_site_fields_in_the_manifolds_channel_order() {
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "Hemisphere.json", &dome());
    let cp = d.path().join("Hemisphere.toml");
    std::fs::write(&cp, config("Hemisphere.json")).unwrap();
    let (_, manifold, c) = load(&cp, DEFAULT_RADIUS).unwrap();
    let c = c.unwrap();
    // A readout that differs on every channel.
    let raw: Vec<f64> = (0..100).map(|k| 1.0 + 0.01 * k as f64).collect();
    let active = c.normalize(&raw).unwrap();
    let sites = c.site_fields(&manifold, &raw).unwrap();
    // The dome's channel order is reversed: site j reads response 99 − j.
    for j in 0..100 {
        assert_eq!(sites[j], active[99 - j], "site {j}");
    }
    // The record holds the same numbers per site, so it reproduces the fields.
    let FieldUnits::Standardised {
        multiplier,
        bias,
        mean,
        std,
    } = c.field_units(&manifold)
    else {
        panic!("a reference config standardises");
    };
    for j in 0..100 {
        let r = raw[99 - j];
        let f = (r * multiplier + bias - mean[j]) / std[j];
        assert!((f - sites[j]).abs() < 1e-9, "site {j}: {f} vs {}", sites[j]);
        assert!((mean[j] - 0.001 * (99 - j) as f64).abs() < 1e-12);
    }
    assert!(c.field_units(&manifold).validate(100).is_ok());
    assert!(c.site_fields(&manifold, &raw[..80]).is_err());
}
