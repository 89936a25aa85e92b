//! Latest-value mailbox between the vision thread and the control thread.
//!
//! A wait-free single-producer single-consumer *triple buffer*: the writer
//! always has a private back buffer, the reader a private front buffer, and
//! the two exchange through a shared middle slot with one atomic swap. The
//! control thread therefore never blocks on vision (no lock, no priority
//! inversion, no allocation after construction), and always sees the newest
//! complete value, never a torn one.

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

/// Bit in the shared state meaning "the middle slot holds an unread value".
const FRESH: u8 = 0b100;
/// Mask of the slot index in the shared state.
const INDEX: u8 = 0b011;

struct Shared<T> {
    slots: [UnsafeCell<T>; 3],
    /// Index of the middle slot, plus the FRESH bit.
    middle: AtomicU8,
}

// SAFETY: each slot is accessed by at most one side at a time: the writer
// owns `back`, the reader owns `front`, and ownership of a slot only changes
// hands through the AcqRel swap of `middle`, which orders the accesses.
unsafe impl<T: Send> Sync for Shared<T> {}

/// Creates a mailbox holding `initial`; returns its two ends.
pub fn mailbox<T: Copy + Send>(initial: T) -> (MailboxWriter<T>, MailboxReader<T>) {
    let shared = Arc::new(Shared {
        slots: [
            UnsafeCell::new(initial),
            UnsafeCell::new(initial),
            UnsafeCell::new(initial),
        ],
        middle: AtomicU8::new(1),
    });
    (
        MailboxWriter {
            shared: shared.clone(),
            back: 0,
        },
        MailboxReader {
            shared,
            front: 2,
            initial,
        },
    )
}

/// The producing end (vision thread).
pub struct MailboxWriter<T> {
    shared: Arc<Shared<T>>,
    back: u8,
}

/// The consuming end (control thread).
pub struct MailboxReader<T> {
    shared: Arc<Shared<T>>,
    front: u8,
    initial: T,
}

impl<T> std::fmt::Debug for MailboxWriter<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MailboxWriter").finish_non_exhaustive()
    }
}

impl<T> std::fmt::Debug for MailboxReader<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MailboxReader").finish_non_exhaustive()
    }
}

impl<T: Copy + Send> MailboxWriter<T> {
    /// Publish `value`, replacing any value the reader has not taken yet.
    pub fn publish(&mut self, value: T) {
        // SAFETY: the writer exclusively owns the back slot.
        unsafe { *self.shared.slots[self.back as usize].get() = value };
        let old = self
            .shared
            .middle
            .swap(self.back | FRESH, Ordering::AcqRel);
        self.back = old & INDEX;
    }
}

impl<T: Copy + Send> MailboxReader<T> {
    /// The newest value, and whether it is new since the last call.
    pub fn latest(&mut self) -> (T, bool) {
        let fresh = self.shared.middle.load(Ordering::Acquire) & FRESH != 0;
        if fresh {
            let old = self.shared.middle.swap(self.front, Ordering::AcqRel);
            self.front = old & INDEX;
        }
        // SAFETY: the reader exclusively owns the front slot.
        (unsafe { *self.shared.slots[self.front as usize].get() }, fresh)
    }

    /// The value the mailbox was created with (e.g. "no keypoints yet").
    pub fn initial(&self) -> T {
        self.initial
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reader_sees_latest_only() {
        let (mut w, mut r) = mailbox(0u64);
        assert_eq!(r.latest(), (0, false));
        w.publish(1);
        w.publish(2);
        assert_eq!(r.latest(), (2, true));
        assert_eq!(r.latest(), (2, false));
        w.publish(3);
        assert_eq!(r.latest(), (3, true));
    }

    #[test]
    fn never_torn_under_contention() {
        // Each value is an array whose elements must all be equal.
        let (mut w, mut r) = mailbox([0u64; 16]);
        let writer = std::thread::spawn(move || {
            for i in 1..=200_000u64 {
                w.publish([i; 16]);
            }
        });
        let mut last = 0;
        while !writer.is_finished() {
            let (v, _) = r.latest();
            assert!(v.iter().all(|&x| x == v[0]), "torn read: {v:?}");
            assert!(v[0] >= last, "went backwards");
            last = v[0];
        }
        writer.join().unwrap();
        assert_eq!(r.latest().0, [200_000; 16], "the last value is delivered");
    }
}
