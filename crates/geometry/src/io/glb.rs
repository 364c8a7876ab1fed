//! Binary glTF (GLB) for viewers. The JSON comes from `gltf-json`; the GLB
//! container around it (a 12-byte header and two chunks) is written here.

use gltf_json as json;
use json::validation::{Checked::Valid, USize64};

use crate::mesh::TriMesh;

pub(super) fn to_bytes(mesh: &TriMesh) -> Result<Vec<u8>, String> {
    let mut bin: Vec<u8> = Vec::with_capacity(mesh.vertices.len() * 12 + mesh.faces.len() * 12);
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for v in &mesh.vertices {
        let p = [v.x as f32, v.y as f32, v.z as f32];
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
            bin.extend_from_slice(&p[k].to_le_bytes());
        }
    }
    let pos_len = bin.len();
    for f in &mesh.faces {
        for &i in f {
            bin.extend_from_slice(&i.to_le_bytes());
        }
    }
    let idx_len = bin.len() - pos_len;
    let mut root = json::Root::default();
    root.asset.generator = Some("proximity3d".into());
    let buffer = root.push(json::Buffer {
        byte_length: USize64(bin.len() as u64),
        uri: None,
        extensions: None,
        extras: Default::default(),
    });
    let view = |root: &mut json::Root, offset: usize, len: usize, target| {
        root.push(json::buffer::View {
            buffer,
            byte_length: USize64(len as u64),
            byte_offset: Some(USize64(offset as u64)),
            byte_stride: None,
            target: Some(Valid(target)),
            extensions: None,
            extras: Default::default(),
        })
    };
    let pos_view = view(&mut root, 0, pos_len, json::buffer::Target::ArrayBuffer);
    let idx_view = view(
        &mut root,
        pos_len,
        idx_len,
        json::buffer::Target::ElementArrayBuffer,
    );
    let positions = root.push(json::Accessor {
        buffer_view: Some(pos_view),
        byte_offset: None,
        count: USize64(mesh.vertices.len() as u64),
        component_type: Valid(json::accessor::GenericComponentType(
            json::accessor::ComponentType::F32,
        )),
        extensions: None,
        extras: Default::default(),
        type_: Valid(json::accessor::Type::Vec3),
        min: Some(json::Value::from(lo.to_vec())),
        max: Some(json::Value::from(hi.to_vec())),
        normalized: false,
        sparse: None,
    });
    let indices = root.push(json::Accessor {
        buffer_view: Some(idx_view),
        byte_offset: None,
        count: USize64(mesh.faces.len() as u64 * 3),
        component_type: Valid(json::accessor::GenericComponentType(
            json::accessor::ComponentType::U32,
        )),
        extensions: None,
        extras: Default::default(),
        type_: Valid(json::accessor::Type::Scalar),
        min: None,
        max: None,
        normalized: false,
        sparse: None,
    });
    let primitive = json::mesh::Primitive {
        attributes: [(Valid(json::mesh::Semantic::Positions), positions)]
            .into_iter()
            .collect(),
        extensions: None,
        extras: Default::default(),
        indices: Some(indices),
        material: None,
        mode: Valid(json::mesh::Mode::Triangles),
        targets: None,
    };
    let m = root.push(json::Mesh {
        extensions: None,
        extras: Default::default(),
        primitives: vec![primitive],
        weights: None,
    });
    let node = root.push(json::Node {
        mesh: Some(m),
        ..Default::default()
    });
    let scene = root.push(json::Scene {
        extensions: None,
        extras: Default::default(),
        nodes: vec![node],
    });
    root.scene = Some(scene);
    let mut js = json::serialize::to_vec(&root).map_err(|e| e.to_string())?;
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let total = 12 + 8 + js.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(b"BIN\0");
    out.extend_from_slice(&bin);
    Ok(out)
}
