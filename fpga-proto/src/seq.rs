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
#[derive(Debug, Clone)]
pub struct SeqTracker {
    highest: Option<u32>,
    /// Bit `i` set: number `highest - i` was seen.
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

    fn bit(&self, age: u32) -> bool {
        self.seen[(age / 64) as usize] >> (age % 64) & 1 == 1
    }

    fn set(&mut self, age: u32) {
        self.seen[(age / 64) as usize] |= 1 << (age % 64);
    }

    fn shift(&mut self, by: u32) {
        if by >= WINDOW {
            self.seen = [0; WORDS];
            return;
        }
        let words = (by / 64) as usize;
        let bits = by % 64;
        for i in (0..WORDS).rev() {
            let src = i.checked_sub(words);
            let hi = src.map_or(0, |s| self.seen[s] << bits);
            let lo = match (src.and_then(|s| s.checked_sub(1)), bits) {
                (Some(s), b) if b > 0 => self.seen[s] >> (64 - b),
                _ => 0,
            };
            self.seen[i] = hi | lo;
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
            self.shift(ahead);
            self.highest = Some(seq);
            self.set(0);
            return SeqVerdict::InOrder { missing: ahead - 1 };
        }
        let age = ahead.unsigned_abs();
        if age >= WINDOW {
            self.restart(seq);
            return SeqVerdict::Restart;
        }
        if self.bit(age) {
            SeqVerdict::Duplicate
        } else {
            self.set(age);
            SeqVerdict::Late
        }
    }

    fn restart(&mut self, seq: u32) {
        self.highest = Some(seq);
        self.seen = [0; WORDS];
        self.set(0);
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
}
