//! The reconstructor (docs/recon.md): posed proximity fields → the sparse latent ẑ of
//! the frozen shape prior → a mesh.

pub mod average;
pub mod batch;
pub mod evidence;
pub mod loss;
pub mod model;
pub mod net;
pub mod refine;
pub mod trainer;

pub use crate::kernels::nbhd::{neighbourhood_attention, Neighbourhood};
pub use average::{average, AverageReport, AveragedMember};
pub use batch::{make_batch, FeatureScale, FieldNoise, InputScale, ReconBatch, ReconObject};
pub use evidence::{cell_evidence, CellEvidence, EvidenceHost, EvidenceOptions};
pub use loss::{FeatureUnits, LossWeights, ReconLoss, ReconTensors};
pub use model::{Prediction, ReconModelFile, Reconstructor};
pub use net::{
    dense_attention, posed_sites, Aggregation, ReconNet, ReconNetConfig, ReconOutput, SensorInputs,
    SensorTerms, SiteFrame,
};
pub use refine::{RefineConfig, RefineReport};
