//! The ONNX detector on the test models and on a freshly trained one.

mod models;
mod trained;
