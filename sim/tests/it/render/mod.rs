//! The scene renderer: golden hashes, projection against the camera model,
//! photos, AprilTags, probes, contact sheets and the frozen test set.

mod apriltag;
mod contact_sheet;
#[path = "../../support/frames.rs"]
mod frames;
mod golden;
mod look;
mod photos;
mod probe;
mod projection;
mod testset;
