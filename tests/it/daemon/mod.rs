//! The whole daemon: lockstep, real perception, as a process, in real time,
//! under systemd's notify protocol.

mod detectors;
mod lockstep;
mod main_job;
mod notify;
mod process;
mod realtime;
