//! Parallel-jaw grasps for proximity3d (the paper's application study).
//!
//! This first part is the grasp quality: the contact model and the Ferrari–Canny ε
//! ([`quality`]), with the gripper's parameters ([`Gripper`]). Sampling, collision,
//! execution on the true object and the proxies are to build on it.

pub mod quality;

pub use quality::{ferrari_canny, wrenches, Contact, GraspError, Wrench};

/// A parallel-jaw gripper (defaults: a Robotiq 2F-85, and Dex-Net's friction).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gripper {
    /// Largest jaw opening (m).
    pub max_opening: f64,
    /// Coulomb friction coefficient μ at the pads.
    pub friction: f64,
    /// Edges of each linearised friction cone.
    pub cone_edges: usize,
    /// Radius of a pad's contact patch (m): the soft-finger torsion about the
    /// contact normal is at most μ · radius · f_n.
    pub patch_radius: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Gripper {
            max_opening: 0.085,
            friction: 0.5,
            cone_edges: 8,
            patch_radius: 0.005,
        }
    }
}
