//! The object a grasp is planned on or executed on: its mesh with a ray tree, a
//! collision shape, its centre of mass and its radius.

use glam::DVec3;
use proximity3d_geometry::{MeshBvh, TriMesh};

use crate::GraspError;

/// A closed, outward-wound mesh ready for grasping (metres).
pub struct GraspObject {
    bvh: MeshBvh,
    collider: parry3d::shape::TriMesh,
    /// Centre of mass at uniform density.
    pub center_of_mass: DVec3,
    /// The largest distance from the centre of mass to the surface: the torque
    /// scale ρ of the wrenches.
    pub radius: f64,
}

impl GraspObject {
    /// Checks `mesh` (named `name` in errors) and builds the queries. A mesh wound
    /// inward is flipped. Refused: no faces, a non-finite vertex, an open or
    /// non-manifold surface, zero volume.
    pub fn new(name: &str, mut mesh: TriMesh) -> Result<Self, GraspError> {
        let bad = |reason: String| GraspError::Mesh {
            name: name.to_string(),
            reason,
        };
        if let Err(e) = mesh.validate() {
            return Err(bad(e.to_string()));
        }
        let r = mesh.report();
        if r.boundary_edges > 0 || r.non_manifold_edges > 0 {
            return Err(bad(format!(
                "is not a closed surface ({} boundary edges, {} non-manifold): a grasp \
                 is judged on a solid",
                r.boundary_edges, r.non_manifold_edges
            )));
        }
        if r.signed_volume < 0.0 {
            mesh.flip();
        }
        let center_of_mass = mesh
            .volume_centroid()
            .ok_or_else(|| bad("encloses no volume".into()))?;
        let radius = mesh
            .vertices
            .iter()
            .map(|v| v.distance(center_of_mass))
            .fold(0.0, f64::max);
        let points = mesh
            .vertices
            .iter()
            .map(|v| parry3d::math::Point::new(v.x as f32, v.y as f32, v.z as f32))
            .collect();
        let collider = parry3d::shape::TriMesh::new(points, mesh.faces.clone())
            .map_err(|e| bad(format!("cannot build its collision shape: {e}")))?;
        Ok(GraspObject {
            bvh: MeshBvh::new(mesh),
            collider,
            center_of_mass,
            radius,
        })
    }

    /// The mesh.
    pub fn mesh(&self) -> &TriMesh {
        self.bvh.mesh()
    }

    /// The ray tree.
    pub fn bvh(&self) -> &MeshBvh {
        &self.bvh
    }

    /// The collision shape (parry3d's, with its own tree).
    pub fn collider(&self) -> &parry3d::shape::TriMesh {
        &self.collider
    }

    /// The first surface hit from `origin` along the unit `dir` within `t_max`: the
    /// distance, the point and the face's outward unit normal.
    pub fn ray(&self, origin: DVec3, dir: DVec3, t_max: f64) -> Option<(f64, DVec3, DVec3)> {
        let hit = self
            .bvh
            .ray_cast(origin.as_vec3(), dir.as_vec3(), t_max as f32)?;
        let t = hit.t as f64;
        let normal = self
            .mesh()
            .face_area_normal(hit.face as usize)
            .try_normalize()?;
        Some((t, origin + t * dir, normal))
    }
}
