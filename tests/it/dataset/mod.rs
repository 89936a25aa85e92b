//! Dataset tools: generate, label, augment, split, eval.

mod augment;
mod eval;
mod generate;
mod label;
mod split;
