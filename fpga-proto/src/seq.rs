//! Sequence-number accounting: gaps, duplicates and reordering of the link-wide sequence number,
//! and gaps of the per-camera ones.

/// Sequence numbers remembered behind the highest one seen.
pub const WINDOW: u32 = 1024;
const WORDS: usize = (WINDOW / 64) as usize;

/// What one sequence number means for the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// The next expected one, or a jump forward over `missing` numbers.
    InOrder {
        /// Numbers skipped over (0 when in order).
        missing: u32,
    },
    /// An older number not seen before: it fills an earlier gap.
    Late,
    /// Already seen: the packet is a duplicate.
    Duplicate,
    /// Far behind the window: the sender restarted its numbering.
    Restart,
}

/// Tracks the link-wide sequence number over a sliding window of [`WINDOW`] numbers.
///
/// The window is a ring of bits: number `n` is remembered at bit `n mod WINDOW` (`WINDOW`
/// divides 2^32, so the slots stay put where the numbering wraps). Moving the highest number
/// on by `k` forgets the `k` numbers that fall out of the window, which is one bit for a packet
/// in order: the window is never shifted.
#[derive(Debug, Clone)]
pub struct SeqTracker {
    highest: Option<u32>,
    /// Bit `n mod WINDOW` set: number `n` (within the window below `highest`) was seen.
    seen: [u64; WORDS],
}

impl Default for SeqTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl SeqTracker {
    /// A tracker that has seen nothing.
    pub const fn new() -> Self {
        Self {
            highest: None,
            seen: [0; WORDS],
        }
    }

    fn slot(n: u32) -> (usize, u32) {
        let i = n % WINDOW;
        ((i / 64) as usize, i % 64)
    }

    fn bit(&self, n: u32) -> bool {
        let (w, b) = Self::slot(n);
        self.seen[w] >> b & 1 == 1
    }

    fn set(&mut self, n: u32) {
        let (w, b) = Self::slot(n);
        self.seen[w] |= 1 << b;
    }

    fn clear(&mut self, n: u32) {
        let (w, b) = Self::slot(n);
        self.seen[w] &= !(1 << b);
    }

    /// Move the highest number from `highest` to `highest + by` (`1..=WINDOW`): the slots of
    /// the numbers now in front are cleared (they held numbers that left the window).
    fn advance(&mut self, highest: u32, by: u32) {
        if by >= WINDOW {
            self.seen = [0; WORDS];
            return;
        }
        for k in 1..=by {
            self.clear(highest.wrapping_add(k));
        }
    }

    /// Account for one received number.
    pub fn observe(&mut self, seq: u32) -> SeqVerdict {
        let Some(highest) = self.highest else {
            self.restart(seq);
            return SeqVerdict::InOrder { missing: 0 };
        };
        let ahead = seq.wrapping_sub(highest) as i32;
        if ahead > 0 {
            let ahead = ahead as u32;
            if ahead > WINDOW {
                // A jump forward further than the window: still a gap, counted exactly.
                self.restart(seq);
                return SeqVerdict::InOrder { missing: ahead - 1 };
            }
            self.advance(highest, ahead);
            self.highest = Some(seq);
            self.set(seq);
            return SeqVerdict::InOrder { missing: ahead - 1 };
        }
        let age = ahead.unsigned_abs();
        if age >= WINDOW {
            self.restart(seq);
            return SeqVerdict::Restart;
        }
        if self.bit(seq) {
            SeqVerdict::Duplicate
        } else {
            self.set(seq);
            SeqVerdict::Late
        }
    }

    fn restart(&mut self, seq: u32) {
        self.highest = Some(seq);
        self.seen = [0; WORDS];
        self.set(seq);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_order_gap_late_duplicate() {
        let mut t = SeqTracker::new();
        assert_eq!(t.observe(10), SeqVerdict::InOrder { missing: 0 });
        assert_eq!(t.observe(11), SeqVerdict::InOrder { missing: 0 });
        assert_eq!(t.observe(14), SeqVerdict::InOrder { missing: 2 });
        assert_eq!(t.observe(12), SeqVerdict::Late);
        assert_eq!(t.observe(12), SeqVerdict::Duplicate);
        assert_eq!(t.observe(14), SeqVerdict::Duplicate);
        assert_eq!(t.observe(13), SeqVerdict::Late);
        assert_eq!(t.observe(11), SeqVerdict::Duplicate);
    }

    #[test]
    fn wraps_around_u32() {
        let mut t = SeqTracker::new();
        t.observe(u32::MAX - 1);
        assert_eq!(t.observe(u32::MAX), SeqVerdict::InOrder { missing: 0 });
        assert_eq!(t.observe(0), SeqVerdict::InOrder { missing: 0 });
        assert_eq!(t.observe(2), SeqVerdict::InOrder { missing: 1 });
        assert_eq!(t.observe(1), SeqVerdict::Late);
        assert_eq!(t.observe(u32::MAX), SeqVerdict::Duplicate);
    }

    #[test]
    fn window_edges_and_restart() {
        let mut t = SeqTracker::new();
        t.observe(0);
        // Shifts that cross word boundaries keep the history.
        assert_eq!(t.observe(70), SeqVerdict::InOrder { missing: 69 });
        assert_eq!(t.observe(0), SeqVerdict::Duplicate);
        assert_eq!(t.observe(65), SeqVerdict::Late);
        assert_eq!(
            t.observe(WINDOW + 5),
            SeqVerdict::InOrder {
                missing: WINDOW + 5 - 70 - 1
            }
        );
        assert_eq!(
            t.observe(65),
            SeqVerdict::Duplicate,
            "still inside the window"
        );
        assert_eq!(
            t.observe(0),
            SeqVerdict::Restart,
            "1029 behind: outside the window"
        );
        assert_eq!(t.observe(1), SeqVerdict::InOrder { missing: 0 });
    }

    /// The window as a plain list: every number seen, and which is highest; a number more than
    /// `WINDOW - 1` behind the highest is forgotten.
    struct Reference {
        highest: Option<u32>,
        seen: std::collections::BTreeSet<u32>,
    }

    impl Reference {
        fn observe(&mut self, seq: u32) -> SeqVerdict {
            let Some(highest) = self.highest else {
                self.highest = Some(seq);
                self.seen = [seq].into();
                return SeqVerdict::InOrder { missing: 0 };
            };
            let ahead = seq.wrapping_sub(highest) as i32;
            if ahead > 0 {
                self.highest = Some(seq);
                self.seen.retain(|&n| seq.wrapping_sub(n) < WINDOW);
                self.seen.insert(seq);
                return SeqVerdict::InOrder {
                    missing: ahead as u32 - 1,
                };
            }
            if ahead.unsigned_abs() >= WINDOW {
                self.highest = Some(seq);
                self.seen = [seq].into();
                return SeqVerdict::Restart;
            }
            if self.seen.insert(seq) {
                SeqVerdict::Late
            } else {
                SeqVerdict::Duplicate
            }
        }
    }

    proptest::proptest! {
        /// The ring of bits answers as the plain list does, for runs of steps forward (in
        /// order, small and large gaps), back (late, duplicate, far behind), across the wrap
        /// of the numbering.
        #[test]
        fn the_ring_answers_as_a_plain_list(
            start in proptest::prelude::any::<u32>(),
            steps in proptest::collection::vec(
                proptest::prop_oneof![
                    6 => proptest::prelude::Just(1i64),
                    2 => 2i64..70,
                    1 => 900i64..1200,
                    2 => -70i64..=0,
                    1 => -1100i64..-900,
                ],
                1..300,
            ),
        ) {
            let mut ring = SeqTracker::new();
            let mut plain = Reference { highest: None, seen: Default::default() };
            let mut at = start;
            for step in steps {
                at = at.wrapping_add(step as u32);
                proptest::prop_assert_eq!(ring.observe(at), plain.observe(at), "at {}", at);
            }
        }
    }
}
