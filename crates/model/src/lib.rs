//! The networks of proximity3d, on burn: the shape prior (docs/prior.md) and the
//! reconstructor (docs/recon.md).
//!
//! Beside them: the latent grid over the workspace (8³ cells) with its active
//! cells and inside/outside flood fill, the SDF training samples, mesh
//! extraction restricted to the latent's support (with the "oracle", the true
//! SDF through the same extraction, which bounds what any decoder can reach),
//! what both trainers share (`train`, `store`), and the fused CPU kernels.

#![warn(missing_docs)]

pub mod alloc;
pub mod extract;
pub mod grid;
pub mod host;
pub mod kernels;
pub mod prior;
pub mod recon;
pub mod samples;
pub mod store;
pub mod surrogate;
pub mod train;

pub use grid::{CellState, LatentGrid};
