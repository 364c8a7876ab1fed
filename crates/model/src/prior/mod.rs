//! The shape prior (docs/prior.md): an encoder from surface samples to a structured
//! latent (32 features per active cell of the 8³ grid) and a decoder from that
//! latent to a truncated signed distance, decoded from each query's 8
//! neighbouring cells in their local coordinates and blended trilinearly.

pub mod batch;
pub mod infer;
pub mod model;
pub mod net;
pub mod query_mlp;
pub mod refine;
pub mod trainer;

pub use batch::{PriorBatch, QueryGeometry};
pub use infer::DecodedShape;
pub use model::{Latent, Prior, PriorModelFile, Provenance};
pub use net::{BatchTensors, PriorNetConfig, ShapePrior};
pub use refine::RefineOptions;
