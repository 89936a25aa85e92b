//! Kinematics, the IBVS laws, closed-loop kinematic servoing, the reference vectors.

mod kinematics;
mod laws;
mod servo;
mod vectors;
