//! The control thread's view of the features: the newest keypoints from
//! the mailbox, checked (finite, in the image, no implausible jump), aged,
//! and optionally propagated to "now" with ṡ = L·V.
//!
//! Vision is slower than the loop (a CNN at ~7 Hz against 200 Hz), so the
//! features used in a cycle are usually older than one period. With
//! `propagate`, the measured corners are moved along the image motion the
//! camera's measured twist causes over their age, s(now) ≈ s + L(s, Z)·V·age
//! (first order; V from the measured joint rates, Z from the last step's
//! depths), instead of servoing on where the corners *were*.

use std::time::Duration;

use crate::ibvs::{Intrinsics, interaction::interaction_px4};
use crate::keypoints::{Keypoints, N_CORNERS};
use crate::mailbox::MailboxReader;
use nalgebra::SVector;

/// The features one cycle may use.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Features {
    /// (u1, v1, …, u4, v4) in the controller's pixels (propagated if enabled).
    pub s: [f64; 8],
    /// Age of the underlying measurement (now − capture stamp).
    pub age: Duration,
    /// Usable this cycle: present and younger than the timeout.
    pub valid: bool,
    /// A new detection arrived this cycle.
    pub fresh: bool,
    /// A new detection was rejected this cycle as an implausible jump (or
    /// as outside the image / not finite).
    pub rejected: bool,
    /// Detector latency of the measurement in use.
    pub inference: Duration,
}

/// Tracks the accepted measurement across cycles.
#[derive(Debug)]
pub struct FeatureTracker {
    reader: MailboxReader<Option<Keypoints>>,
    intrinsics: Intrinsics,
    timeout: Duration,
    propagate: bool,
    max_jump_px: f64,
    last: Option<Keypoints>,
    rejected_total: u64,
}

impl FeatureTracker {
    /// `intrinsics`: the controller's (pixels of the features it servoes
    /// on); `max_jump_px` in those pixels.
    pub fn new(
        reader: MailboxReader<Option<Keypoints>>,
        intrinsics: Intrinsics,
        timeout: Duration,
        propagate: bool,
        max_jump_px: f64,
    ) -> Self {
        Self {
            reader,
            intrinsics,
            timeout,
            propagate,
            max_jump_px,
            last: None,
            rejected_total: 0,
        }
    }

    /// Detections rejected so far.
    pub fn rejected_total(&self) -> u64 {
        self.rejected_total
    }

    /// Forget the accepted measurement (e.g. after a new goal far away):
    /// the next detection is accepted without the jump test.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// The latest accepted measurement, unpropagated.
    pub fn last_measurement(&self) -> Option<&Keypoints> {
        self.last.as_ref()
    }

    /// Take the newest keypoints and decide what this cycle uses.
    /// `motion`: the camera twist (camera axes) and the depths of the last
    /// step, for propagation.
    pub fn update(&mut self, now: Duration, motion: Option<(&[f64; 6], &[f64; 4])>) -> Features {
        let mut out = Features::default();
        let (incoming, fresh) = self.reader.latest();
        if fresh && let Some(kp) = incoming {
            out.fresh = true;
            match self.accept(kp, now) {
                Some(k) => self.last = Some(k),
                None => {
                    out.rejected = true;
                    self.rejected_total += 1;
                }
            }
        }
        let Some(last) = &self.last else {
            return out;
        };
        out.age = now.saturating_sub(last.stamp);
        out.inference = last.inference;
        out.s = last.feature_vector();
        out.valid = out.age <= self.timeout;
        if out.valid
            && self.propagate
            && !out.age.is_zero()
            && let Some((v, z)) = motion
            && z.iter().all(|z| z.is_finite() && *z > 0.0)
        {
            let l = interaction_px4(&self.intrinsics, &out.s, z);
            let ds = l * SVector::<f64, 6>::from_column_slice(v) * out.age.as_secs_f64();
            for (si, d) in out.s.iter_mut().zip(ds.iter()) {
                *si += d;
            }
        }
        out
    }

    /// Scale to the controller's resolution and check plausibility and the
    /// jump against a still-fresh previous measurement.
    fn accept(&self, mut kp: Keypoints, now: Duration) -> Option<Keypoints> {
        if !kp.is_plausible() {
            return None;
        }
        let k = &self.intrinsics;
        if kp.image_size != [k.width, k.height] {
            let sx = f64::from(k.width) / f64::from(kp.image_size[0].max(1));
            let sy = f64::from(k.height) / f64::from(kp.image_size[1].max(1));
            for c in &mut kp.corners {
                c[0] *= sx;
                c[1] *= sy;
            }
            kp.image_size = [k.width, k.height];
        }
        if let Some(prev) = &self.last
            && now.saturating_sub(prev.stamp) <= self.timeout
        {
            let jump = (0..N_CORNERS)
                .map(|i| {
                    let (a, b) = (kp.corners[i], prev.corners[i]);
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(0.0, f64::max);
            if jump > self.max_jump_px {
                return None;
            }
        }
        Some(kp)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mailbox::mailbox;

    fn kp(stamp_ms: u64, dx: f64) -> Keypoints {
        Keypoints {
            frame_seq: stamp_ms,
            stamp: Duration::from_millis(stamp_ms),
            image_size: [320, 180],
            corners: [
                [100.0 + dx, 50.0],
                [200.0 + dx, 50.0],
                [200.0 + dx, 120.0],
                [100.0 + dx, 120.0],
            ],
            scores: [1.0; 4],
            inference: Duration::from_millis(3),
        }
    }

    #[test]
    fn ages_times_out_and_rejects_jumps() {
        let (mut w, r) = mailbox(None);
        let mut t = FeatureTracker::new(
            r,
            Intrinsics::zed_mini_320x180(),
            Duration::from_millis(500),
            false,
            30.0,
        );
        assert!(!t.update(Duration::ZERO, None).valid, "nothing yet");
        w.publish(Some(kp(0, 0.0)));
        let f = t.update(Duration::from_millis(10), None);
        assert!(f.valid && f.fresh && f.age == Duration::from_millis(10));
        w.publish(Some(kp(20, 50.0)));
        let f = t.update(Duration::from_millis(20), None);
        assert!(f.rejected && f.valid, "jump rejected, old one still used");
        assert_eq!(f.s[0], 100.0);
        assert!(!t.update(Duration::from_millis(501), None).valid, "stale");
        // After the old one went stale a far detection re-acquires.
        w.publish(Some(kp(600, 50.0)));
        let f = t.update(Duration::from_millis(600), None);
        assert!(f.valid && !f.rejected && f.s[0] == 150.0);
    }

    #[test]
    fn propagates_along_the_twist() {
        let (mut w, r) = mailbox(None);
        let mut t = FeatureTracker::new(
            r,
            Intrinsics::zed_mini_320x180(),
            Duration::from_millis(500),
            true,
            30.0,
        );
        w.publish(Some(kp(0, 0.0)));
        // Camera moving along +x: points move to -u.
        let v = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0];
        let f = t.update(Duration::from_millis(100), Some((&v, &[0.3; 4])));
        // du = -fx/Z * vx * age = -(171.5/0.3)*0.1*0.1 ≈ -5.7 px
        assert!(
            (f.s[0] - (100.0 - 171.50375 / 0.3 * 0.01)).abs() < 1e-6,
            "{}",
            f.s[0]
        );
    }
}
