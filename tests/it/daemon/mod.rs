//! The whole daemon: lockstep, real perception, as a process, in real time.

mod detectors;
mod lockstep;
mod main_job;
mod process;
mod realtime;
