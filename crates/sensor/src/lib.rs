//! Sensing manifolds (docs/sensing.md): channel sites x_j with orthonormal frames
//! R_j = [t¹_j, t²_j, n_j], the textile adjacency graph, the sensor's surface
//! mesh, the presets `hemisphere`, `palm` and `elbow`, manifold files, and the
//! rotations and poses that place a sensor around an object (ARCHITECTURE.md §2).

#![warn(missing_docs)]

pub mod field_units;
pub mod manifold;
pub mod pose;
pub mod presets;
pub mod reference;

pub use field_units::FieldUnits;
pub use manifold::{ElectrodeLayout, ManifoldError, SensingManifold};
pub use pose::{rho, rho_inverse, Pose, PoseError};
pub use presets::Preset;
