//! The mock XM430 chain: its arm-state service, its binary, its protocol
//! parser, the pty transport, and two independent clients (dynamixel2 and
//! ROBOTIS's Python SDK).

mod arm_service;
mod binary_faults;
mod dynamixel2_client;
mod parser_prop;
mod pty_chain;
mod sdk_conformance;
