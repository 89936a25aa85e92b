//! The integration tests of `ibvs-sim`, one module per area, in one crate
//! (one link instead of one per file): the mock Dynamixel chain (`servos`)
//! and the scene renderer (`render`). Run one area with a filter:
//! `cargo test -p ibvs-sim --test it render::`.

mod render;
mod servos;
