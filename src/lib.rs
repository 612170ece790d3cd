//! mfos: model-free, one-shot 6D object pose estimation on wgpu.
//!
//! Layers (arrows point one way): `estimator` -> (`model`, `geometry`, `data`);
//! `model` -> `gpu`; `geometry` and `data` never import `gpu` or `model`.
pub mod data;
pub mod estimator;
pub mod geometry;
pub mod gpu;
pub mod model;
pub mod viz;
