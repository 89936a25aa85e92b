//! Mock Dynamixel Protocol 2.0 servo chain (XM430-W350-T) on a pseudo-terminal.
