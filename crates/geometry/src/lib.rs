//! Geometry core of proximity3d: triangle meshes and their files, BVH queries
//! (rays, closest points, generalized winding numbers, signed distance),
//! surface sampling, iso-surfaces, procedural shapes and the metrics of docs/metrics.md.

#![warn(missing_docs)]

pub mod aabb;
pub mod error;
pub mod io;
pub mod mesh;

pub use aabb::Aabb;
pub use error::{Location, MeshError};
pub use glam::{DVec3, Vec3};
pub use io::{read_mesh, write_mesh};
pub use mesh::{MeshReport, Similarity, TriMesh};
pub mod bvh;
pub use bvh::{ClosestPoint, MeshBvh, RayHit};
pub mod isosurface;
pub mod sampling;
pub use sampling::{sample_surface, SurfaceSamples};
mod bvh4;
pub mod metrics;
pub mod procedural;
pub mod sdf;
pub mod smooth;
pub use smooth::Taubin;
