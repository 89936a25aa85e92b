//! Keypoint detectors: AprilTag, quad, the frozen test set.

mod apriltag;
mod quad;
mod testset;
