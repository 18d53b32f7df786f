//! Vision: the frozen image encoders of the pixel pipeline and their weights.
//!
//! - [`resnet`]: ResNet-10 (HIL-SERL's policy encoder) and ResNet-18 (the paper's progress
//!   model encoder) in torchvision's layout, with BatchNorm folded away for frozen use;
//! - [`weights`]: loading torchvision `.pth` state dicts and safetensors files into them;
//! - [`pooling`]: HIL-SERL's learned spatial-embedding pooling and bottleneck per camera, and
//!   the proprioception projection: the trainable heads over the frozen backbone.

pub mod pooling;
pub mod resnet;
pub mod weights;
