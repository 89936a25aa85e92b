//! `ibvs-sim`: the simulator as its own process (mock servo chain on a pty).
fn main() {}
