//! The surrogate forward model p(C | g) (docs/surrogate.md): a conditional
//! Diffusion Transformer over the channel tokens with the reconstructor's
//! Manifold Sensing Attention, pre-trained on physics fields and fine-tuned on
//! measured ones, that draws realistic fields from the geometric prior's.
//!
//! In data-flow order: the training pairs (`data`), the schedule and samplers
//! (`schedule`), the network (`net`), drawing fields (`sample`), training
//! (`trainer`), one-step distillation of a trained one (`distill`), and the
//! model on disk (`model`).

pub mod data;
pub mod distill;
pub mod model;
pub mod net;
pub mod sample;
pub mod schedule;
pub mod trainer;

pub use model::{Surrogate, SurrogateDraw, SurrogateModelFile};
pub use net::{SurrogateNet, SurrogateNetConfig};
pub use schedule::{Sampler, Schedule};
pub use trainer::{train_surrogate, TrainSurrogateConfig};
