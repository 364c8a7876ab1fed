//! Forward simulation (docs/sensing.md, docs/formats.md): the geometric prior response model, the
//! valid-view scanner, scans files and datasets.

#![warn(missing_docs)]

pub mod dataset;
pub mod felt;
pub mod hull;
pub mod import;
pub mod perturb;
pub mod physics;
pub mod readout;
pub mod response;
pub mod scan_set;
pub mod scanner;
pub mod subset;

pub use response::{GeometricPrior, GeometricPriorConfig, ResponseModel, Scene};
pub use scan_set::{RawCapacitance, ReferenceSensor, ScanSet, ScansError};
pub use scanner::{ScanConfig, Scanner, ViewResult};
