//! State over iceoryx2 to real monitor processes.

mod ipc;
