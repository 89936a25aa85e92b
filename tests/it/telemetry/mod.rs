//! State over iceoryx2 to real monitor processes, and the figures the
//! monitor (and `ibvsd run --plot`) draws from a recorded run.

mod ipc;
mod plot;
