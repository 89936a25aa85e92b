//! The Dynamixel driver against the mock chain on a pty.

mod cycle;
mod faults;
mod startup;
mod watchdog;
