//! Camera sources: replay, the simulated camera, V4L2 pixel conversions.

mod replay;
mod sim;
mod v4l2_convert;
