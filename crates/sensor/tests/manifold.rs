use proptest::prelude::*;
use proximity3d_geometry::{DVec3, MeshBvh};
use proximity3d_sensor::manifold::ManifoldFile;
use proximity3d_sensor::pose::{orthonormality_error, read_poses_json};
use proximity3d_sensor::{rho, rho_inverse, Pose, Preset, SensingManifold};

#[test]
fn presets_are_valid_grids_with_right_handed_frames() {
    for p in Preset::ALL {
        let m = p.build();
        assert_eq!(m.len(), 100, "{}", p.name());
        assert!(m.validate(p.name()).unwrap().is_empty());
        for (j, r) in m.frames.iter().enumerate() {
            assert!(orthonormality_error(r) < 1e-12, "{} frame {j}", p.name());
            assert!(
                (r.determinant() - 1.0).abs() < 1e-12,
                "{} frame {j}",
                p.name()
            );
            // Sensing side towards +z.
            assert!(
                r.z_axis.z > 0.0 || p == Preset::Elbow,
                "{} frame {j}",
                p.name()
            );
        }
        // The adjacency is symmetric and, on the grid, the woven 4-neighbourhood
        // for the hardware dome and the 8-neighbourhood for the others.
        let nb = m.neighbours();
        for (j, l) in nb.iter().enumerate() {
            for &k in l {
                assert!(nb[k as usize].contains(&(j as u32)));
            }
        }
        let degrees: Vec<usize> = nb.iter().map(|l| l.len()).collect();
        if p == Preset::Hemisphere {
            assert_eq!(degrees.iter().filter(|&&d| d == 2).count(), 4);
            assert_eq!(degrees.iter().filter(|&&d| d == 4).count(), 64);
            assert_eq!(m.edges.len(), 2 * 9 * 10);
        } else {
            assert_eq!(degrees.iter().filter(|&&d| d == 3).count(), 4);
            assert_eq!(degrees.iter().filter(|&&d| d == 8).count(), 64);
            assert_eq!(m.edges.len(), 2 * 9 * 10 + 2 * 9 * 9);
        }
        // The surface is a closed, outward body with the sites on it.
        let s = m.surface.clone().unwrap();
        let r = s.report();
        assert!(r.watertight && r.signed_volume > 0.0, "{}: {r:?}", p.name());
        let bvh = MeshBvh::new(s);
        for (j, x) in m.sites.iter().enumerate() {
            assert!(
                bvh.distance(*x) < 6e-4,
                "{} site {j} is {} m off its surface",
                p.name(),
                bvh.distance(*x)
            );
            // A point just outside along n is outside the body; just behind, inside.
            assert!(
                !bvh.contains(*x + m.normal(j) * 1e-3),
                "{} site {j}",
                p.name()
            );
            assert!(
                bvh.contains(*x - m.normal(j) * 2e-3),
                "{} site {j}",
                p.name()
            );
        }
    }
}

#[test]
fn hemisphere_gnomonic_is_the_gnomonic_grid() {
    let m = Preset::HemisphereGnomonic.build();
    let a = |i: usize| (-65.0 + 130.0 * i as f64 / 9.0f64).to_radians();
    for i in 0..10 {
        for k in 0..10 {
            let want = DVec3::new(a(i).tan(), a(k).tan(), 1.0).normalize() * 0.05;
            let j = i * 10 + k;
            assert!(m.sites[j].distance(want) < 1e-15);
            // On a sphere the normal is radial; t¹ runs along the warp (increasing α).
            assert!(m.normal(j).distance(want.normalize()) < 1e-12);
            if i < 9 {
                assert!(m.frames[j].x_axis.dot(m.sites[j + 10] - m.sites[j]) > 0.0);
            }
            if k < 9 {
                assert!(m.frames[j].y_axis.dot(m.sites[j + 1] - m.sites[j]) > 0.0);
            }
        }
    }
    // Non-uniform spacing, as on the real fabric.
    let d_centre = m.sites[4 * 10 + 4].distance(m.sites[5 * 10 + 4]);
    let d_rim = m.sites[0].distance(m.sites[10]);
    assert!(
        (d_rim / d_centre - 1.0).abs() > 0.02,
        "{d_rim} vs {d_centre}"
    );
}

#[test]
fn files_round_trip_with_the_same_hash() {
    let d = tempfile::tempdir().unwrap();
    for p in Preset::ALL {
        let m = p.build();
        for ext in ["json", "toml"] {
            let path = d.path().join(format!("{}.{ext}", p.name()));
            m.write(&path).unwrap();
            let (back, warnings) = SensingManifold::read(&path).unwrap();
            assert!(warnings.is_empty());
            assert_eq!(back.content_hash(), m.content_hash(), "{} {ext}", p.name());
            let (loaded, _) = SensingManifold::load(path.to_str().unwrap()).unwrap();
            assert_eq!(loaded, m);
        }
    }
    let hashes: Vec<String> = Preset::ALL
        .iter()
        .map(|p| p.build().content_hash())
        .collect();
    assert_ne!(hashes[0], hashes[1]);
    assert_eq!(
        hashes[0],
        Preset::Hemisphere.build().content_hash(),
        "stable"
    );
}

fn base_file() -> ManifoldFile {
    ManifoldFile {
        name: "t".into(),
        units: "mm".into(),
        sites: vec![[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]],
        frames: None,
        normals: Some(vec![[0.0, 0.0, 1.0]; 3]),
        warp: Some(vec![[1.0, 0.0, 0.3]; 3]),
        edges: vec![[0, 1], [2, 1]],
        grid: None,
        surface: None,
        electrodes: None,
        surface_mesh: None,
    }
}

#[test]
fn normals_and_warp_are_orthonormalised_and_units_converted() {
    let (m, w) = base_file().into_manifold("t", None).unwrap();
    assert!(w.is_empty());
    assert!((m.sites[1].x - 0.01).abs() < 1e-15, "mm → m");
    assert!(orthonormality_error(&m.frames[0]) < 1e-12 && m.frames[0].determinant() > 0.0);
    assert_eq!(m.frames[0].x_axis, DVec3::X);
    assert_eq!(m.edges, vec![[0, 1], [1, 2]]);
}

#[test]
fn malformed_manifolds_are_rejected_by_element() {
    let rows = |r: [[f64; 3]; 3]| Some(vec![r; 3]);
    type Edit<'a> = Box<dyn Fn(&mut ManifoldFile) + 'a>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|f| f.sites[1][0] = f64::NAN),
            "sites[1]",
            "non-finite",
        ),
        (
            Box::new(|f| f.sites[2] = [10.0, 0.0, 0.0]),
            "sites[2]",
            "duplicates sites[1]",
        ),
        (
            Box::new(|f| f.edges.push([0, 7])),
            "edges[2]",
            "out of range",
        ),
        (Box::new(|f| f.edges.push([2, 2])), "edges[2]", "self-loop"),
        (
            Box::new(|f| f.edges.push([1, 0])),
            "edges[2]",
            "duplicate edge",
        ),
        (
            Box::new(move |f| {
                f.normals = None;
                f.warp = None;
                f.frames = rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]);
            }),
            "frames[0]",
            "left-handed",
        ),
        (
            Box::new(move |f| {
                f.normals = None;
                f.warp = None;
                f.frames = rows([[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
            }),
            "frames[0]",
            "not orthonormal",
        ),
        (
            Box::new(|f| f.warp = Some(vec![[0.0, 0.0, 2.0]; 3])),
            "warp[0]",
            "parallel",
        ),
        (
            Box::new(|f| f.normals = Some(vec![[0.0, 0.0, 0.0]; 3])),
            "normals[0]",
            "zero",
        ),
        (
            Box::new(|f| f.frames = rows([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),
            "frames",
            "either",
        ),
        (Box::new(|f| f.units = "inch".into()), "units", "inch"),
        (Box::new(|f| f.grid = Some([2, 2])), "grid", "2 × 2"),
    ];
    for (edit, element, reason) in cases {
        let mut f = base_file();
        edit(&mut f);
        let e = f.into_manifold("my.json", None).unwrap_err().to_string();
        assert!(
            e.contains("my.json") && e.contains(element) && e.contains(reason),
            "'{e}' should name {element}: {reason}"
        );
    }
    let mut f = base_file();
    f.edges = vec![[0, 1]];
    let (_, w) = f.into_manifold("my.json", None).unwrap();
    assert!(w[0].contains("disconnected"), "{w:?}");
    // Unknown fields and broken syntax name the file.
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("x.json");
    std::fs::write(&p, r#"{"name": "x", "sites": [[0,0,0]], "colour": 3}"#).unwrap();
    let e = SensingManifold::read(&p).unwrap_err().to_string();
    assert!(e.contains("x.json") && e.contains("colour"), "{e}");
    // A site with four values is an error in either format, naming the element
    // (toml's own deserializer would keep the first three).
    let m = Preset::Hemisphere.build();
    for ext in ["json", "toml"] {
        let p = d.path().join(format!("four.{ext}"));
        m.write(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let at = text.find("sites").unwrap();
        let close = at + text[at..].find(']').unwrap();
        std::fs::write(&p, format!("{}, 0.5{}", &text[..close], &text[close..])).unwrap();
        let e = SensingManifold::read(&p).unwrap_err().to_string();
        assert!(
            e.contains(&format!("four.{ext}")) && e.contains("sites[0]") && e.contains("length"),
            "{e}"
        );
    }
    assert!(SensingManifold::load("nonsense").is_err());
}

#[test]
fn poses_files_are_checked() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("poses.json");
    std::fs::write(
        &p,
        r#"[{"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0, 0, 0.1]},
                          {"rotation": [[0,-1,0],[1,0,0],[0,0,1]], "translation": [0.01, 0, 0]}]"#,
    )
    .unwrap();
    let poses = read_poses_json(&p).unwrap();
    assert_eq!(poses.len(), 2);
    assert!(
        poses[1]
            .apply(DVec3::X)
            .distance(DVec3::new(0.01, 1.0, 0.0))
            < 1e-15
    );
    std::fs::write(
        &p,
        r#"[{"rotation": [[1,0,0],[0,1,0],[0,0,-1]], "translation": [0, 0, 0]}]"#,
    )
    .unwrap();
    assert!(read_poses_json(&p)
        .unwrap_err()
        .to_string()
        .contains("pose 0"));
    std::fs::write(
        &p,
        r#"[{"rotation": [[2,0,0],[0,1,0],[0,0,1]], "translation": [0, 0, 0]}]"#,
    )
    .unwrap();
    assert!(read_poses_json(&p)
        .unwrap_err()
        .to_string()
        .contains("orthonormal"));
    std::fs::write(&p, "[]").unwrap();
    assert!(read_poses_json(&p).is_err());
}

proptest! {
    #[test]
    fn rho_round_trips(a in -3.0f64..3.0, b in -3.0f64..3.0, c in -3.0f64..3.0) {
        let r = glam::DMat3::from_euler(glam::EulerRot::ZYX, a, b, c);
        let back = rho_inverse(&rho(&r)).unwrap();
        prop_assert!((back - r).to_cols_array().iter().all(|x| x.abs() < 1e-12));
        let pose = Pose::new(r, DVec3::new(a, b, c));
        let rows = Pose::from_rows(&pose.to_rows());
        prop_assert!((rows.rotation - r).to_cols_array().iter().all(|x| x.abs() < 1e-15));
        let json = Pose::from_json(&pose.to_json());
        prop_assert_eq!(json, pose);
        let id = pose.compose(&pose.inverse());
        prop_assert!(id.translation.length() < 1e-12);
    }

    #[test]
    fn rho_inverse_orthonormalises_any_pair(v in proptest::array::uniform6(-2.0f64..2.0)) {
        if let Some(r) = rho_inverse(&v) {
            prop_assert!(orthonormality_error(&r) < 1e-9);
            prop_assert!(r.determinant() > 0.0);
        }
    }
}

/// The hemisphere preset is the hardware's layout: these positions (on the unit
/// sphere) and frames are copied from the reference code's Hemisphere.json.
#[test]
fn the_hemisphere_preset_is_the_hardware_layout() {
    let m = Preset::Hemisphere.build();
    let r = proximity3d_sensor::presets::HEMISPHERE_RADIUS;
    let positions: [(usize, [f64; 3]); 5] = [
        (0, [-0.87815115, 0.472493583, 0.0748356317]),
        (12, [-0.68300645, 0.51647952, 0.51647952]),
        (31, [-0.29271705, 0.8519796411, 0.4341053096]),
        (57, [0.09757235, -0.7037327748, 0.7037327748]),
        (99, [0.87815115, -0.472493583, 0.0748356317]),
    ];
    for (k, p) in positions {
        let s = m.sites[k] / r;
        for a in 0..3 {
            assert!((s[a] - p[a]).abs() < 1e-8, "site {k}: {s} vs {p:?}");
        }
    }
    // Frames, row by row: column 0 along +x, column 2 the outward normal.
    let frames: [(usize, [[f64; 3]; 3]); 2] = [
        (
            0,
            [
                [0.478383275, 0.0, -0.87815115],
                [0.8673396521, 0.156434465, 0.472493583],
                [0.1373731054, -0.9876883406, 0.0748356317],
            ],
        ),
        (
            11,
            [
                [0.7304123419, 0.0, -0.68300645],
                [0.608563203, 0.4539904997, 0.650802162],
                [0.3100784396, -0.8910065242, 0.3316002641],
            ],
        ),
    ];
    for (k, f) in frames {
        for (row, want) in f.iter().enumerate() {
            let got = m.frames[k].row(row);
            for a in 0..3 {
                assert!(
                    (got[a] - want[a]).abs() < 1e-8,
                    "frame {k} row {row}: {got} vs {want:?}"
                );
            }
        }
    }
    // The woven 4-neighbourhood: ±1 in j, ±10 in i, no wraparound.
    assert_eq!(m.edges.len(), 180);
    assert!(m.edges.contains(&[0, 1]) && m.edges.contains(&[0, 10]));
    assert!(!m.edges.contains(&[0, 11]) && !m.edges.contains(&[0, 9]));
    // It reaches lower than the gnomonic grid: about 86° from the apex.
    let lowest = m.sites.iter().map(|s| s.z / r).fold(1.0f64, f64::min);
    let g = Preset::HemisphereGnomonic.build();
    let g_lowest = g.sites.iter().map(|s| s.z / r).fold(1.0f64, f64::min);
    assert!(
        lowest.acos().to_degrees() > 85.0 && lowest < g_lowest,
        "{lowest} {g_lowest}"
    );
}

/// A 2 × 2 patch with its electrodes: wefts {0, 1} and {2, 3}, warps {0, 2} and {1, 3}.
fn electrode_file() -> ManifoldFile {
    ManifoldFile {
        sites: vec![
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [0.0, 10.0, 0.0],
            [10.0, 10.0, 0.0],
        ],
        normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
        warp: Some(vec![[1.0, 0.0, 0.0]; 4]),
        edges: vec![[0, 1], [2, 3], [0, 2], [1, 3]],
        electrodes: Some(proximity3d_sensor::ElectrodeLayout {
            weft: vec![0, 0, 1, 1],
            warp: vec![0, 1, 0, 1],
            width: Some(2.0),
            separation: Some(0.4),
            lead: None,
        }),
        ..base_file()
    }
}

#[test]
fn electrode_sections_are_read_in_metres_and_round_trip() {
    let (m, w) = electrode_file().into_manifold("t", None).unwrap();
    assert!(w.is_empty(), "{w:?}");
    let e = m.electrodes.as_ref().unwrap();
    assert!(
        (e.width.unwrap() - 0.002).abs() < 1e-15 && (e.separation.unwrap() - 0.0004).abs() < 1e-15
    );
    assert_eq!(
        e.lines(),
        (vec![vec![0, 1], vec![2, 3]], vec![vec![0, 2], vec![1, 3]])
    );
    let d = tempfile::tempdir().unwrap();
    for ext in ["json", "toml"] {
        let path = d.path().join(format!("e.{ext}"));
        m.write(&path).unwrap();
        let (back, _) = SensingManifold::read(&path).unwrap();
        assert_eq!(back, m, "{ext}");
    }
    // The electrodes are not part of the content hash.
    let mut plain = m.clone();
    plain.electrodes = None;
    assert_eq!(plain.content_hash(), m.content_hash());
}

#[test]
fn malformed_electrode_sections_are_refused_by_element() {
    type Edit = Box<dyn Fn(&mut proximity3d_sensor::ElectrodeLayout)>;
    let cases: Vec<(Edit, &str, &str)> = vec![
        (
            Box::new(|e| e.weft.pop().map(drop).unwrap_or(())),
            "electrodes.weft",
            "3 entries for 4 sites",
        ),
        (
            Box::new(|e| e.warp = vec![0, 0, 0, 1]),
            "electrodes.weft[1]",
            "both the crossing",
        ),
        (
            Box::new(|e| e.weft = vec![0, 0, 2, 2]),
            "electrodes.weft",
            "line 1 has no site",
        ),
        (
            Box::new(|e| {
                e.weft = vec![0, 0, 0, 1];
                e.warp = vec![0, 1, 2, 0]
            }),
            "electrodes.weft",
            "single site",
        ),
        (
            Box::new(|e| e.width = Some(-1.0)),
            "electrodes.width",
            "positive length",
        ),
        (
            Box::new(|e| e.lead = Some(f64::INFINITY)),
            "electrodes.lead",
            "site pitches",
        ),
    ];
    for (edit, element, reason) in cases {
        let mut f = electrode_file();
        edit(f.electrodes.as_mut().unwrap());
        let e = f.into_manifold("t.json", None).unwrap_err().to_string();
        assert!(e.contains(element) && e.contains(reason), "{element}: {e}");
        assert!(e.starts_with("t.json"), "{e}");
    }
    // A line that the graph does not join is read, with a warning.
    let mut f = electrode_file();
    f.edges = vec![[0, 1], [2, 3], [0, 2]];
    let (_, w) = f.into_manifold("t", None).unwrap();
    assert!(
        w.iter()
            .any(|w| w.contains("warp 1 runs from site 1 to site 3")),
        "{w:?}"
    );
}
