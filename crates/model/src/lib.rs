//! The shape prior and, later, the reconstructor (docs/prior.md, docs/recon.md).
//!
//! This part holds what the networks stand on and what needs no framework: the
//! latent grid over the workspace (8³ cells), active cells and the inside /
//! outside flood fill, the SDF training samples, and mesh extraction restricted
//! to the latent's support, with the "oracle" (the true SDF through the same
//! extraction) that bounds what any decoder can reach.

pub mod alloc;
pub mod extract;
pub mod grid;
pub mod prior;
pub mod recon;
pub mod samples;

pub use grid::{CellState, LatentGrid};
