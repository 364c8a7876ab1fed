//! Typed errors of the electrostatic solver.

/// Why a capacitance could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum PhysicsError {
    /// A conductor has no panels.
    #[error("conductor {conductor} ({name}): no panels")]
    Empty {
        /// Index of the conductor.
        conductor: usize,
        /// Its name (a file, or a role such as `weft 3`).
        name: String,
    },
    /// A panel has (near-)zero area or a non-finite corner.
    #[error("conductor {conductor} ({name}), panel {panel}: {reason}")]
    BadPanel {
        /// Index of the conductor.
        conductor: usize,
        /// Its name.
        name: String,
        /// Index of the panel in that conductor.
        panel: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A conductor mesh is not a closed surface, and sheets were not allowed.
    #[error("conductor {conductor} ({name}): not a closed surface ({boundary} boundary edges, {non_manifold} shared by an odd number of panels); a zero-thickness sheet must be asked for as one")]
    NotClosed {
        /// Index of the conductor.
        conductor: usize,
        /// Its name.
        name: String,
        /// Edges with one face.
        boundary: usize,
        /// Edges with an odd number of faces above two.
        non_manifold: usize,
    },
    /// Two conductors touch or intersect: their capacitance is undefined.
    #[error("conductors {a} ({name_a}) and {b} ({name_b}) touch or intersect: {reason}")]
    Touching {
        /// First conductor.
        a: usize,
        /// Its name.
        name_a: String,
        /// Second conductor.
        b: usize,
        /// Its name.
        name_b: String,
        /// How (a vertex inside the other, or the gap).
        reason: String,
    },
    /// The panel budget cannot represent a conductor.
    #[error("panel budget {budget}: {reason}")]
    Budget {
        /// The budget asked for.
        budget: usize,
        /// Why it is too small.
        reason: String,
    },
    /// The boundary-element system has no reliable solution.
    #[error("the boundary-element system is singular or ill-conditioned: {reason}")]
    Singular {
        /// The residual or the non-finite value found.
        reason: String,
    },
    /// A setting is out of its range.
    #[error("{name} = {value}: {reason}")]
    Setting {
        /// The setting.
        name: &'static str,
        /// Its value, as written.
        value: String,
        /// The range it must lie in.
        reason: String,
    },
}
