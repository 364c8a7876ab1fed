//! Datasets: every object's files are recorded by content hash, `verify` and a
//! resumed `build` check them, and `build` and `verify` agree on what a valid
//! object is.

use std::path::{Path, PathBuf};

use proximity3d_geometry::{read_mesh, write_mesh, DVec3, TriMesh};
use proximity3d_sensor::Preset;
use proximity3d_sim::dataset::{build, verify_object, Augment, BuildSpec, DatasetManifest};
use proximity3d_sim::{GeometricPriorConfig, ScanConfig};

fn spec(mesh_dirs: Vec<(PathBuf, String)>, procedural: usize) -> BuildSpec {
    BuildSpec {
        mesh_dirs,
        procedural,
        procedural_train: vec![],
        procedural_val: 0.0,
        procedural_test: 0.0,
        procedural_resolution: 24,
        seed: 5,
        views: 4,
        prior: GeometricPriorConfig {
            k: 64,
            ..Default::default()
        },
        scan: ScanConfig::default(),
        augment: Augment {
            size_min: 0.08,
            size_max: 0.1,
            rotate: true,
        },
        physics: None,
        learned: None,
    }
}

fn problems(dir: &Path) -> Vec<(String, String)> {
    let m = DatasetManifest::read(dir).unwrap();
    m.objects
        .iter()
        .filter_map(|o| verify_object(&m, dir, o).err().map(|e| (o.id.clone(), e)))
        .collect()
}

#[test]
fn verify_and_resume_check_every_file_against_its_recorded_hash() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("ds");
    let sensor = Preset::Hemisphere.build();
    let r = build(&spec(vec![], 2), &sensor, &out, (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!((r.built, r.failed.len()), (2, 0), "{r:?}");
    assert!(problems(&out).is_empty(), "{:?}", problems(&out));
    let m = DatasetManifest::read(&out).unwrap();
    let (a, b) = (&m.objects[0].id, &m.objects[1].id);
    let scans_b = DatasetManifest::scans_path(&out, b);
    let original = std::fs::read(&scans_b).unwrap();

    // One object's scans copied over another's.
    std::fs::copy(DatasetManifest::scans_path(&out, a), &scans_b).unwrap();
    let p = problems(&out);
    assert!(
        p.len() == 1 && p[0].0 == *b && p[0].1.contains("content hash"),
        "{p:?}"
    );
    // Even with a record made to match the copy, the scans say whose they are.
    let record = DatasetManifest::record_path(&out, b);
    let text = std::fs::read_to_string(&record).unwrap();
    let sha = |p: &Path| {
        use sha2::Digest;
        let d = sha2::Sha256::digest(std::fs::read(p).unwrap());
        d.iter().map(|x| format!("{x:02x}")).collect::<String>()
    };
    let forged = format!(
        "{}  {b}.safetensors\n{}",
        sha(&scans_b),
        text.lines().nth(1).unwrap()
    ) + "\n";
    std::fs::write(&record, forged).unwrap();
    let p = problems(&out);
    assert!(
        p.len() == 1 && p[0].1.contains(&format!("object {a}'s")),
        "{p:?}"
    );

    // With the true record back, a resumed build makes the object again, byte
    // for byte.
    std::fs::write(&record, &text).unwrap();
    let r = build(&spec(vec![], 2), &sensor, &out, (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!((r.built, r.skipped_existing), (1, 1), "{r:?}");
    assert_eq!(std::fs::read(&scans_b).unwrap(), original);

    // A ground-truth mesh with one vertex moved.
    let mp = DatasetManifest::mesh_path(&out, a);
    let mut mesh = read_mesh(&mp).unwrap();
    mesh.vertices[0] += DVec3::splat(1e-4);
    write_mesh(&mp, &mesh).unwrap();
    let p = problems(&out);
    assert!(
        p.len() == 1 && p[0].0 == *a && p[0].1.contains("content hash"),
        "{p:?}"
    );

    // A truncated scans file is not kept as built.
    let sa = DatasetManifest::scans_path(&out, a);
    let bytes = std::fs::read(&sa).unwrap();
    std::fs::write(&sa, &bytes[..bytes.len() / 2]).unwrap();
    assert!(!DatasetManifest::is_built(&out, a));
    let r = build(&spec(vec![], 2), &sensor, &out, (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!(r.built, 1, "{r:?}");
    assert!(problems(&out).is_empty(), "{:?}", problems(&out));
}

#[test]
fn build_refuses_the_open_mesh_that_verify_would_refuse() {
    let d = tempfile::tempdir().unwrap();
    let meshes = d.path().join("meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    // A cube with its top face missing.
    let v: Vec<DVec3> = (0..8)
        .map(|i| DVec3::new((i & 1) as f64, ((i >> 1) & 1) as f64, ((i >> 2) & 1) as f64))
        .collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3],
        [0, 1, 5],
        [0, 5, 4],
        [1, 3, 7],
        [1, 7, 5],
        [3, 2, 6],
        [3, 6, 7],
        [2, 0, 4],
        [2, 4, 6],
    ];
    write_mesh(meshes.join("open_box.ply"), &TriMesh::new(v, f).unwrap()).unwrap();
    let out = d.path().join("ds");
    let r = build(
        &spec(vec![(meshes, "train".into())], 0),
        &Preset::Hemisphere.build(),
        &out,
        (0, 1),
        &|_, _, _| {},
    )
    .unwrap();
    assert_eq!(r.built, 0);
    assert!(
        r.failed.len() == 1 && r.failed[0].reason.contains("not watertight"),
        "{r:?}"
    );
}

#[test]
fn a_split_alone_builds_the_same_objects_as_the_whole_build() {
    use proximity3d_sim::dataset::build_splits;
    let d = tempfile::tempdir().unwrap();
    let sensor = Preset::Hemisphere.build();
    let s = BuildSpec {
        procedural_test: 0.5,
        ..spec(vec![], 4)
    };
    let (whole, part) = (d.path().join("whole"), d.path().join("part"));
    build(&s, &sensor, &whole, (0, 1), &|_, _, _| {}).unwrap();
    let test = vec!["test".to_string()];
    let r = build_splits(&s, &sensor, &part, (0, 1), Some(&test), &|_, _, _| {}).unwrap();
    let m = DatasetManifest::read(&part).unwrap();
    let tests: Vec<_> = m.objects.iter().filter(|o| o.split == "test").collect();
    assert!(!tests.is_empty() && tests.len() < m.objects.len());
    assert_eq!(
        (r.objects, r.built),
        (m.objects.len(), tests.len()),
        "{r:?}"
    );
    for o in &m.objects {
        let p = DatasetManifest::scans_path(&part, &o.id);
        if o.split == "test" {
            let w = DatasetManifest::scans_path(&whole, &o.id);
            assert_eq!(
                std::fs::read(&p).unwrap(),
                std::fs::read(&w).unwrap(),
                "{}",
                o.id
            );
        } else {
            assert!(!p.exists(), "{} is not in the asked split", o.id);
        }
    }
    // The rest builds into the same folder later.
    let r = build(&s, &sensor, &part, (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!(
        (r.built, r.skipped_existing),
        (m.objects.len() - tests.len(), tests.len())
    );
    let e = build_splits(
        &s,
        &sensor,
        &part,
        (0, 1),
        Some(&["tset".to_string()]),
        &|_, _, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("no object in split 'tset'"), "{e}");
}

#[test]
fn a_physics_dataset_keeps_the_prior_fields_and_raw_capacitances_and_verifies() {
    use proximity3d_physics::electrodes::ElectrodeSettings;
    use proximity3d_sim::physics::PhysicsConfig;
    let d = tempfile::tempdir().unwrap();
    let sensor = Preset::Hemisphere.build();
    let physics = PhysicsConfig {
        electrodes: ElectrodeSettings {
            along: 2,
            ..ElectrodeSettings::default()
        },
        object_panels: 200,
        ..PhysicsConfig::default()
    };
    let s = BuildSpec {
        views: 2,
        physics: Some(physics),
        ..spec(vec![], 2)
    };
    let r = build(&s, &sensor, d.path(), (0, 1), &|_, _, _| {}).unwrap();
    assert!(r.failed.is_empty(), "{:?}", r.failed);
    assert_eq!(r.built, 2);
    let m = DatasetManifest::read(d.path()).unwrap();
    assert_eq!(m.response_model, "physics");
    assert_eq!(m.physics, Some(physics));
    assert!(m.physics_solver.as_deref().unwrap().contains("collocation"));
    assert!(problems(d.path()).is_empty(), "{:?}", problems(d.path()));
    for o in &m.objects {
        let set =
            proximity3d_sim::ScanSet::read(&DatasetManifest::scans_path(d.path(), &o.id)).unwrap();
        assert_eq!(set.response_model, "physics");
        let g = set.prior_fields.as_ref().unwrap();
        let raw = set.raw.as_ref().unwrap();
        // The prior's band holds for g; the physics fields differ from it.
        for (gf, cf) in g.iter().zip(&set.fields) {
            let peak = gf.iter().cloned().fold(0.0f32, f32::max) as f64;
            assert!((s.scan.band[0]..=s.scan.band[1]).contains(&peak));
            assert!(gf != cf);
        }
        assert_eq!(raw.capacitance.len(), 2);
    }
    // Resuming builds nothing; another physics setting is another plan.
    let again = build(&s, &sensor, d.path(), (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!((again.built, again.skipped_existing), (0, 2));
    let other = BuildSpec {
        physics: Some(PhysicsConfig {
            object_panels: 300,
            ..physics
        }),
        ..s.clone()
    };
    assert!(build(&other, &sensor, d.path(), (0, 1), &|_, _, _| {}).is_err());
}

#[test]
fn a_bench_stand_in_dataset_is_named_so_and_departs_from_physics_at_the_same_poses() {
    use proximity3d_physics::electrodes::ElectrodeSettings;
    use proximity3d_sim::physics::{PhysicsConfig, STAND_IN};
    let sensor = Preset::Hemisphere.build();
    let coarse = ElectrodeSettings {
        along: 2,
        ..ElectrodeSettings::default()
    };
    let physics = PhysicsConfig {
        electrodes: coarse,
        object_panels: 200,
        ..PhysicsConfig::default()
    };
    let stand_in = PhysicsConfig {
        electrodes: ElectrodeSettings {
            along: 2,
            ..PhysicsConfig::bench_stand_in().electrodes
        },
        object_panels: 200,
        ..PhysicsConfig::bench_stand_in()
    };
    assert_eq!(physics.response_name(), "physics");
    assert_eq!(stand_in.response_name(), STAND_IN);
    let mut sets = Vec::new();
    for cfg in [physics, stand_in] {
        let d = tempfile::tempdir().unwrap();
        let s = BuildSpec {
            views: 2,
            physics: Some(cfg),
            ..spec(vec![], 1)
        };
        let r = build(&s, &sensor, d.path(), (0, 1), &|_, _, _| {}).unwrap();
        assert!(r.failed.is_empty(), "{:?}", r.failed);
        let m = DatasetManifest::read(d.path()).unwrap();
        assert_eq!(m.response_model, cfg.response_name());
        assert!(problems(d.path()).is_empty(), "{:?}", problems(d.path()));
        let o = &m.objects[0];
        let set =
            proximity3d_sim::ScanSet::read(&DatasetManifest::scans_path(d.path(), &o.id)).unwrap();
        assert_eq!(set.response_model, cfg.response_name());
        sets.push(set);
    }
    let (p, s) = (&sets[0], &sets[1]);
    // The same poses and prior fields; other fields and other raw readings.
    assert_eq!(p.prior_fields, s.prior_fields);
    assert_eq!(p.poses.len(), s.poses.len());
    for (a, b) in p.fields.iter().zip(&s.fields) {
        assert!(a != b);
        // The floating object's fields are weaker than the grounded one's.
        let (ma, mb) = (
            a.iter().sum::<f32>() / a.len() as f32,
            b.iter().sum::<f32>() / b.len() as f32,
        );
        assert!(mb < ma, "stand-in mean {mb} against physics {ma}");
    }
    let (rp, rs) = (p.raw.as_ref().unwrap(), s.raw.as_ref().unwrap());
    assert_ne!(rp.baseline, rs.baseline);
}

#[test]
fn procedural_train_shapes_come_after_the_others_and_leave_them_as_they_were() {
    use proximity3d_geometry::procedural::Family;
    let sensor = Preset::Hemisphere.build();
    let base = BuildSpec {
        procedural_val: 0.3,
        procedural_test: 0.3,
        ..spec(vec![], 6)
    };
    let more = BuildSpec {
        procedural_train: vec![(Family::ThinPart, 2), (Family::Concave, 1)],
        ..base.clone()
    };
    let (a, b) = (
        DatasetManifest::plan(&base, &sensor).unwrap(),
        DatasetManifest::plan(&more, &sensor).unwrap(),
    );
    assert_eq!(b.objects.len(), 9);
    assert_eq!(
        &b.objects[..6],
        &a.objects[..],
        "the first six must not move"
    );
    let extra: Vec<_> = b.objects[6..]
        .iter()
        .map(|o| (o.id.as_str(), o.split.as_str()))
        .collect();
    assert_eq!(
        extra,
        [
            ("proc_00006_thin_part", "train"),
            ("proc_00007_thin_part", "train"),
            ("proc_00008_concave", "train"),
        ]
    );
    assert!(b.objects[6].source.starts_with("procedural:thin_part:"));
    assert_ne!(b.objects[6].source, b.objects[7].source);
    assert!(b
        .sources
        .contains(&"procedural-train:thin_part:2".to_string()));

    // They build like any other procedural shape.
    let d = tempfile::tempdir().unwrap();
    let only = BuildSpec {
        procedural_train: vec![(Family::ThinPart, 1)],
        ..spec(vec![], 0)
    };
    let r = build(&only, &sensor, d.path(), (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!((r.built, r.failed.len()), (1, 0), "{r:?}");
    assert!(problems(d.path()).is_empty());
}

#[test]
fn a_subset_keeps_the_selected_objects_files_verifies_and_resumes() {
    use proximity3d_sim::subset::{subset, Selection};
    let d = tempfile::tempdir().unwrap();
    let src = d.path().join("ds");
    let sensor = Preset::Hemisphere.build();
    let r = build(&spec(vec![], 4), &sensor, &src, (0, 1), &|_, _, _| {}).unwrap();
    assert_eq!(r.built, 4, "{r:?}");
    let m = DatasetManifest::read(&src).unwrap();
    let left_out = m.objects[1].id.clone();

    let sub = d.path().join("sub");
    let sel = Selection::parse(&[], std::slice::from_ref(&left_out)).unwrap();
    let ticks = std::sync::Mutex::new(vec![]);
    let r = subset(&src, &sub, &sel, &|done, total| {
        ticks.lock().unwrap().push((done, total))
    })
    .unwrap();
    assert_eq!((r.objects, r.left_out, r.existing), (3, 1, 0), "{r:?}");
    // One tick per object for the checks and one for the writes.
    let mut ticks = ticks.into_inner().unwrap();
    ticks.sort();
    assert_eq!(ticks, (1..=6).map(|i| (i, 6)).collect::<Vec<_>>());
    assert_eq!(r.linked + r.copied, 3, "{r:?}");
    let s = DatasetManifest::read(&sub).unwrap();
    let ids = |m: &DatasetManifest| m.objects.iter().map(|o| o.id.clone()).collect::<Vec<_>>();
    let mut want = ids(&m);
    want.retain(|id| *id != left_out);
    assert_eq!(ids(&s), want);
    assert!(s
        .sources
        .last()
        .unwrap()
        .contains(&format!("drop {left_out}")));
    // Everything else is the source's, object plans included.
    let mut same = m.clone();
    same.objects.retain(|o| o.id != left_out);
    same.sources = s.sources.clone();
    assert_eq!(s, same);
    assert!(problems(&sub).is_empty(), "{:?}", problems(&sub));
    for id in &want {
        for path in [DatasetManifest::scans_path, DatasetManifest::mesh_path] {
            assert_eq!(
                std::fs::read(path(&src, id)).unwrap(),
                std::fs::read(path(&sub, id)).unwrap()
            );
        }
    }
    assert!(!DatasetManifest::scans_path(&sub, &left_out).exists());

    // Run again: nothing to do. Another selection into the same folder: refused.
    let r = subset(&src, &sub, &sel, &|_, _| {}).unwrap();
    assert_eq!((r.existing, r.linked + r.copied), (3, 0), "{r:?}");
    let other = Selection::parse(std::slice::from_ref(&m.objects[0].id), &[]).unwrap();
    let e = subset(&src, &sub, &other, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("another source or selection"), "{e}");
    // Into the source itself: refused.
    let e = subset(&src, &src, &other, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("source dataset itself"), "{e}");

    // A selection of nothing, an object not built, a malformed glob.
    let none = Selection::parse(&["no_such_*".into()], &[]).unwrap();
    let e = subset(&src, &d.path().join("none"), &none, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("keeps none of its 4 objects"), "{e}");
    std::fs::remove_file(DatasetManifest::record_path(&src, &m.objects[2].id)).unwrap();
    let e = subset(
        &src,
        &d.path().join("unbuilt"),
        &Selection::default(),
        &|_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(&m.objects[2].id) && e.contains("not built"),
        "{e}"
    );
    let e = Selection::parse(&["proc_[".into()], &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--keep proc_[") && e.contains("not a glob"),
        "{e}"
    );
}

#[test]
fn a_selection_keeps_what_matches_a_keep_glob_and_no_drop_glob() {
    use proximity3d_sim::subset::Selection;
    let s = Selection::parse(&["proc_*".into()], &["proc_00[5-6]*".into()]).unwrap();
    assert!(s.admits("proc_00499_thin_part"));
    assert!(!s.admits("proc_00500_thin_part"));
    assert!(!s.admits("proc_00699_concave"));
    assert!(s.admits("proc_00700_concave"));
    assert!(!s.admits("train__cgal_data__anchor"));
    let all = Selection::parse(&[], &[]).unwrap();
    assert!(all.admits("train__cgal_data__anchor"));
}
