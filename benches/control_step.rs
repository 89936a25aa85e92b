//! Benchmark of one full control step (placeholder until the IBVS module lands).
fn main() {}
