//! Electrostatics for proximity3d.
//!
//! The paper's training fields come from electrostatic simulation of the woven
//! sensor: site j reads the mutual capacitance between a driven weft and a sensing
//! warp electrode, and an object nearby changes it. This crate computes such
//! capacitances with a boundary-element method (BEM):
//!
//! - [`kernel`]: the exact potential integral of a uniformly charged flat triangle;
//! - [`conductor`]: conductors as panel sets, checked (closed, apart, finite);
//! - [`electrodes`]: the woven sensor's weft and warp strips, from its manifold;
//! - [`response`]: each site's mutual capacitance, with and without an object;
//! - [`solve`]: the Maxwell capacitance matrix by collocation, dense LU (faer), and
//!   floating conductors by elimination;
//! - [`view`]: per-view solves that reuse the sensor's and the object's factorisations;
//! - [`shapes`]: the meshes of the analytic validation cases;
//! - [`check`]: the validation table (`proximity3d physics check`).
//!
//! SI units: metres, farads; ε₀ = 8.8541878128e-12 F/m.

pub mod check;
pub mod conductor;
pub mod electrodes;
pub mod error;
pub mod kernel;
pub mod panelize;
pub mod response;
pub mod shapes;
pub mod solve;
pub mod view;

pub use conductor::Conductor;
pub use error::PhysicsError;
pub use solve::{maxwell, Capacitance};

/// The vacuum permittivity ε₀ (F/m, CODATA 2018).
pub const EPSILON_0: f64 = 8.854_187_812_8e-12;
