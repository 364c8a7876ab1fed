//! Every reader on good, corrupted and truncated files: errors that name the
//! file and element, never panics.

mod common;

use std::path::Path;

use proptest::prelude::*;
use proximity3d_geometry::io::{parse_mesh, MeshFormat, ReadLimits};
use proximity3d_geometry::{read_mesh, write_mesh, MeshError};

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn err_text(r: Result<proximity3d_geometry::TriMesh, MeshError>) -> String {
    match r {
        Ok(m) => panic!("expected an error, read {} faces", m.faces.len()),
        Err(e) => e.to_string(),
    }
}

const CUBE_OBJ: &str =
    "# cube\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nv 0 0 1\nv 1 0 1\nv 0 1 1\nv 1 1 1\n\
f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n";

fn cube_off() -> String {
    "OFF\n# a cube\n8 6 12\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 0 1\n1 0 1\n0 1 1\n1 1 1\n\
4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n"
        .into()
}

fn ascii_stl(m: &proximity3d_geometry::TriMesh) -> String {
    let mut s = String::from("solid cube\n");
    for f in 0..m.faces.len() {
        let t = m.triangle(f);
        s += "facet normal 0 0 0\nouter loop\n";
        for v in t {
            s += &format!("vertex {} {} {}\n", v.x, v.y, v.z);
        }
        s += "endloop\nendfacet\n";
    }
    s + "endsolid cube\n"
}

fn binary_stl(m: &proximity3d_geometry::TriMesh) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(m.faces.len() as u32).to_le_bytes());
    for f in 0..m.faces.len() {
        b.extend_from_slice(&[0u8; 12]);
        for v in m.triangle(f) {
            for c in [v.x as f32, v.y as f32, v.z as f32] {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

fn ascii_ply(m: &proximity3d_geometry::TriMesh) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        m.vertices.len(),
        m.faces.len()
    );
    for v in &m.vertices {
        s += &format!("{} {} {}\n", v.x, v.y, v.z);
    }
    for f in &m.faces {
        s += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
    }
    s
}

fn check_cube(m: &proximity3d_geometry::TriMesh) {
    let r = m.report();
    assert_eq!(r.vertices, 8);
    assert_eq!(r.faces, 12);
    assert!(r.watertight, "{r:?}");
    assert!((r.signed_volume - 1.0).abs() < 1e-6, "{r:?}");
}

#[test]
fn every_reader_reads_a_cube() {
    let d = tempfile::tempdir().unwrap();
    let cube = common::unit_cube();
    check_cube(&read_mesh(write(d.path(), "c.obj", CUBE_OBJ.as_bytes())).unwrap());
    check_cube(&read_mesh(write(d.path(), "c.off", cube_off().as_bytes())).unwrap());
    // STL stores every triangle's corners: merging makes it watertight again.
    check_cube(&read_mesh(write(d.path(), "a.stl", ascii_stl(&cube).as_bytes())).unwrap());
    check_cube(&read_mesh(write(d.path(), "b.stl", &binary_stl(&cube))).unwrap());
    check_cube(&read_mesh(write(d.path(), "a.ply", ascii_ply(&cube).as_bytes())).unwrap());
}

#[test]
fn writers_round_trip() {
    let d = tempfile::tempdir().unwrap();
    let m = common::sphere(0.05, 24);
    for ext in ["ply", "obj"] {
        let p = d.path().join(format!("s.{ext}"));
        write_mesh(&p, &m).unwrap();
        let back = read_mesh(&p).unwrap();
        assert_eq!(back.faces.len(), m.faces.len(), "{ext}");
        assert_eq!(back.vertices.len(), m.vertices.len(), "{ext}");
        for (a, b) in back.vertices.iter().zip(&m.vertices) {
            assert!(a.distance(*b) < 1e-7, "{ext}: {a} vs {b}");
        }
        assert!(back.report().watertight);
    }
    // GLB: a valid container whose JSON names the counts.
    let p = d.path().join("s.glb");
    write_mesh(&p, &m).unwrap();
    let b = std::fs::read(&p).unwrap();
    assert_eq!(&b[0..4], b"glTF");
    assert_eq!(
        u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
        b.len()
    );
    let jlen = u32::from_le_bytes(b[12..16].try_into().unwrap()) as usize;
    assert_eq!(&b[16..20], b"JSON");
    let json: serde_json::Value = serde_json::from_slice(&b[20..20 + jlen]).unwrap();
    assert_eq!(json["accessors"][0]["count"], m.vertices.len());
    assert_eq!(json["accessors"][1]["count"], m.faces.len() * 3);
    let bin_len = u32::from_le_bytes(b[20 + jlen..24 + jlen].try_into().unwrap()) as usize;
    assert!(bin_len >= m.vertices.len() * 12 + m.faces.len() * 12);
    assert!(
        write_mesh(d.path().join("x.stl"), &m).is_err(),
        "STL is not a write format"
    );
}

#[test]
fn writes_are_atomic_and_leave_no_temporaries() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("m.ply");
    write_mesh(&p, &common::unit_cube()).unwrap();
    write_mesh(&p, &common::sphere(1.0, 8)).unwrap();
    let names: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
}

#[test]
fn errors_name_the_file_line_and_reason() {
    let d = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<u8>, &[&str])> = vec![
        ("idx.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n".to_vec(), &["idx.obj", "line 4", "vertex index"]),
        ("nan.obj", b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), &["nan.obj", "line 2", "non-finite"]),
        ("bad.obj", b"v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n".to_vec(), &["bad.obj", "line 2"]),
        ("two.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n".to_vec(), &["two.obj", "line 4"]),
        ("empty.obj", b"# nothing\n".to_vec(), &["empty.obj", "empty"]),
        ("idx.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n".to_vec(), &["idx.off", "line 6", "vertex 5"]),
        ("inf.off", b"OFF\n3 1 0\n0 0 0\ninf 0 0\n0 1 0\n3 0 1 2\n".to_vec(), &["inf.off", "line 4", "non-finite"]),
        ("short.off", b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n".to_vec(), &["short.off", "line 6", "triangulated"]),
        ("trunc.off", b"OFF\n300 100 0\n0 0 0\n".to_vec(), &["trunc.off", "truncated"]),
        ("idx.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n".to_vec(), &["idx.ply", "face 0", "vertex 9"]),
        ("neg.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 -1\n".to_vec(), &["neg.ply", "face 0", "negative"]),
        ("nan.ply", b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n".to_vec(), &["nan.ply", "'vertex' elements", "line 11", "'nan'"]),
        ("points.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n0 0 0\n".to_vec(), &["points.ply", "face"]),
        ("trunc.ply", b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty float x\nproperty float y\nproperty float z\nelement face 10\nproperty list uchar int vertex_indices\nend_header\n\x00\x00".to_vec(), &["trunc.ply", "truncated"]),
        ("notply.ply", b"hello\n".to_vec(), &["notply.ply", "PLY header"]),
        ("tiny.stl", b"xyz".to_vec(), &["tiny.stl", "too short"]),
        ("x.step", b"ISO-10303".to_vec(), &["x.step", "unsupported"]),
    ];
    for (name, bytes, needles) in cases {
        let e = err_text(read_mesh(write(d.path(), name, &bytes)));
        for n in needles {
            assert!(e.contains(n), "{name}: '{e}' does not mention '{n}'");
        }
    }
    // A binary STL cut short.
    let b = binary_stl(&common::unit_cube());
    let e = err_text(read_mesh(write(d.path(), "cut.stl", &b[..b.len() - 7])));
    assert!(
        e.contains("cut.stl") && e.contains("12 triangles") && e.contains("truncated"),
        "{e}"
    );
    // A binary PLY with a NaN coordinate names the vertex.
    let mut m = common::unit_cube();
    m.vertices[5].y = f64::NAN;
    let bytes = {
        let mut h = b"ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\nelement face 12\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
        for v in &m.vertices {
            for c in [v.x as f32, v.y as f32, v.z as f32] {
                h.extend_from_slice(&c.to_le_bytes());
            }
        }
        for f in &m.faces {
            h.push(3);
            for &i in f {
                h.extend_from_slice(&(i as i32).to_le_bytes());
            }
        }
        h
    };
    let e = err_text(read_mesh(write(d.path(), "nanb.ply", &bytes)));
    assert!(
        e.contains("nanb.ply") && e.contains("vertex 5") && e.contains("non-finite"),
        "{e}"
    );
    // A missing file.
    let e = err_text(read_mesh(d.path().join("missing.obj")));
    assert!(e.contains("missing.obj"), "{e}");
}

#[test]
fn size_limits_refuse_huge_inputs() {
    let lim = ReadLimits {
        max_file_bytes: 1 << 20,
        max_vertices: 4,
        max_faces: 100,
    };
    let e = parse_mesh(
        Path::new("big.obj"),
        MeshFormat::Obj,
        CUBE_OBJ.as_bytes(),
        &lim,
    )
    .unwrap_err();
    assert!(matches!(e, MeshError::TooLarge { .. }), "{e}");
    let mut b = vec![0u8; 84];
    b[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
    let e = parse_mesh(
        Path::new("huge.stl"),
        MeshFormat::Stl,
        &b,
        &ReadLimits::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    let ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    assert!(parse_mesh(
        Path::new("huge.ply"),
        MeshFormat::Ply,
        ply,
        &ReadLimits::default()
    )
    .is_err());
}

fn samples() -> Vec<(MeshFormat, Vec<u8>)> {
    let cube = common::unit_cube();
    let mut bin_ply = Vec::new();
    {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("b.ply");
        write_mesh(&p, &cube).unwrap();
        bin_ply.extend(std::fs::read(p).unwrap());
    }
    vec![
        (MeshFormat::Obj, CUBE_OBJ.as_bytes().to_vec()),
        (MeshFormat::Off, cube_off().into_bytes()),
        (MeshFormat::Stl, ascii_stl(&cube).into_bytes()),
        (MeshFormat::Stl, binary_stl(&cube)),
        (MeshFormat::Ply, ascii_ply(&cube).into_bytes()),
        (MeshFormat::Ply, bin_ply),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// Truncation at any byte: an error or a smaller valid mesh, never a panic.
    #[test]
    fn truncated_files_never_panic(which in 0usize..6, frac in 0.0f64..1.0) {
        let (fmt, bytes) = &samples()[which];
        let cut = (bytes.len() as f64 * frac) as usize;
        if let Ok(m) = parse_mesh(Path::new("t"), *fmt, &bytes[..cut], &ReadLimits::default()) {
            prop_assert!(m.validate().is_ok());
        }
    }

    /// Random byte corruption: never a panic, and what is read is valid.
    #[test]
    fn corrupted_files_never_panic(which in 0usize..6, flips in proptest::collection::vec((0.0f64..1.0, any::<u8>()), 1..8)) {
        let (fmt, bytes) = &samples()[which];
        let mut b = bytes.clone();
        for (pos, val) in flips {
            let i = ((b.len() - 1) as f64 * pos) as usize;
            b[i] = val;
        }
        if let Ok(m) = parse_mesh(Path::new("t"), *fmt, &b, &ReadLimits::default()) {
            prop_assert!(m.validate().is_ok());
        }
    }
}

#[test]
fn an_ascii_stl_with_several_solids_reads_them_all() {
    let d = tempfile::tempdir().unwrap();
    let cube = common::unit_cube();
    let mut far = cube.clone();
    far.vertices.iter_mut().for_each(|v| v.x += 3.0);
    let text = ascii_stl(&cube) + &ascii_stl(&far).replace("solid cube", "solid second");
    let m = read_mesh(write(d.path(), "two.stl", text.as_bytes())).unwrap();
    let r = m.report();
    assert_eq!((r.vertices, r.faces, r.components), (16, 24, 2), "{r:?}");
    assert!(
        r.watertight && (r.signed_volume - 2.0).abs() < 1e-6,
        "{r:?}"
    );
}

#[test]
fn unclear_inputs_get_located_reasons() {
    let d = tempfile::tempdir().unwrap();
    let cube = common::unit_cube();
    // NaN in an ASCII PLY: the line in the file, not in the block.
    let ply = ascii_ply(&cube).replacen("1 0 0\n", "1 nan 0\n", 1);
    let e = err_text(read_mesh(write(d.path(), "nan.ply", ply.as_bytes())));
    assert!(
        e.contains("line 11") && e.contains("'nan' is not a finite number"),
        "{e}"
    );
    // A binary PLY cut inside its faces.
    let p = d.path().join("whole.ply");
    write_mesh(&p, &common::sphere(1.0, 24)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let e = err_text(read_mesh(write(
        d.path(),
        "cut.ply",
        &bytes[..bytes.len() - 30],
    )));
    assert!(e.contains("truncated") && e.contains("cut.ply"), "{e}");
    // An empty `usemtl` (materials are not read) is no reason to refuse a mesh.
    let obj = CUBE_OBJ.replacen("f 1 3 4 2", "usemtl \nf 1 3 4 2", 1);
    check_cube(&read_mesh(write(d.path(), "mtl.obj", obj.as_bytes())).unwrap());
    // One vertex at 1e30: the merge tolerance follows the bounding box; the error
    // says so and names the vertex, rather than "empty".
    let obj = format!("{CUBE_OBJ}v 1e30 0 0\nf 1 2 9\n");
    let e = err_text(read_mesh(write(d.path(), "far.obj", obj.as_bytes())));
    assert!(
        e.contains("vertex 8") && e.contains("far from the rest"),
        "{e}"
    );
}

#[test]
fn a_killed_write_leaves_a_temporary_that_the_next_write_removes() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("m.ply");
    // What a write killed mid-way by process 999999 (not running) leaves.
    let stale = proximity3d_geometry::io::temporary_path(&p, 999_999, 0);
    std::fs::write(&stale, vec![0u8; 1000]).unwrap();
    // Another file's temporary is left alone.
    let other = proximity3d_geometry::io::temporary_path(&d.path().join("n.ply"), 999_999, 0);
    std::fs::write(&other, b"x").unwrap();
    write_mesh(&p, &common::unit_cube()).unwrap();
    assert!(!stale.exists());
    assert!(other.exists());
}
