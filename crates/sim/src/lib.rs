//! Forward simulation (docs/sensing.md, docs/formats.md): the geometric prior response model, the
//! valid-view scanner, scans files and datasets.

pub mod dataset;
pub mod hull;
pub mod prior;
pub mod scan;
pub mod scans;

pub use prior::{GeometricPrior, PriorConfig, ResponseModel, Scene};
pub use scan::{ScanConfig, Scanner, ViewResult};
pub use scans::{ScanSet, ScansError};
