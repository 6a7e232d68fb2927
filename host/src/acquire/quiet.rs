//! How long the stream has been quiet, counted on the instrument's own clock where it reports
//! one, and when a quiet stream is given up on.
//!
//! A board's clock runs in real time, so for hardware the two counts agree. A simulator's
//! clock runs as fast as it can render: at the full 9x6 array with scene pixels one step of
//! simulated time can take longer than the whole idle timeout here, while its clock stands
//! still and its control link answers. Counted here, such a stream was given up on after the
//! first long step, and the acquisition ended short of its count with no word. Counted on the
//! instrument's clock it is waited for (with a warning every idle timeout of wall time), and a
//! board whose clock runs while it sends nothing is given up on, by name, after the timeout.
//!
//! A clock reading 0 is no clock (a firmware that does not keep one reports 0, and its
//! silence is counted on the host's clock), and however still an instrument's clock stands,
//! [`STILL_CLOCK_LIMIT`] idle timeouts of the host's time end the wait.

use std::time::Duration;

/// How many idle timeouts of the host's time a quiet stream is waited for while the
/// instrument's clock stands still (5 minutes at the 30 s timeout: one simulator step takes
/// seconds even at the full array).
pub const STILL_CLOCK_LIMIT: u32 = 10;

/// The quiet stream's account since data last arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Quiet {
    /// Host time since data last arrived.
    pub wall: Duration,
    /// Instrument time since data last arrived (the host's time until the instrument was first
    /// asked, then what its clock moved; the host's alone where it reports no clock).
    pub instrument: Duration,
    /// How far the instrument's clock moved since it was first asked (`None`: no clock).
    pub clock_moved: Option<Duration>,
}

/// What to do after an answered status request on a quiet stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Keep waiting.
    Wait,
    /// Keep waiting, and say so: the host has waited another idle timeout.
    Warn(Quiet),
    /// The instrument's clock has run the idle timeout with no data, or the host's has run
    /// [`STILL_CLOCK_LIMIT`] of them: give up.
    GiveUp(Quiet),
}

/// Watches the stream's quiet (see the module docs). Times are the pipeline clock's.
#[derive(Debug, Clone)]
pub struct QuietWatch {
    idle: Option<Duration>,
    last_data: Duration,
    /// The instrument's clock at the first status answer of this quiet, and the host's time
    /// then.
    first: Option<(Duration, Option<Duration>)>,
    warnings: u32,
}

impl QuietWatch {
    /// A watch giving up after `idle` of instrument time (`None`: never), started at `now`.
    pub fn new(idle: Option<Duration>, now: Duration) -> Self {
        Self {
            idle,
            last_data: now,
            first: None,
            warnings: 0,
        }
    }

    /// Data arrived at `now`.
    pub fn data(&mut self, now: Duration) {
        self.last_data = now;
        self.first = None;
        self.warnings = 0;
    }

    /// Host time since data last arrived, at `now`.
    pub fn quiet_for(&self, now: Duration) -> Duration {
        now.saturating_sub(self.last_data)
    }

    /// The instrument answered a status request at `now`, its clock reading `uptime` (`None`,
    /// or 0: it keeps none).
    pub fn answered(&mut self, now: Duration, uptime: Option<Duration>) -> Verdict {
        let uptime = uptime.filter(|u| !u.is_zero());
        let wall = self.quiet_for(now);
        let (asked_at, first_uptime) = *self.first.get_or_insert((now, uptime));
        let before_asking = asked_at.saturating_sub(self.last_data);
        let clock_moved = match (first_uptime, uptime) {
            // A clock that went back (the board restarted) is not one to count on.
            (Some(u0), Some(u)) if u >= u0 => Some(u - u0),
            _ => None,
        };
        let instrument = clock_moved.map_or(wall, |moved| before_asking + moved);
        let quiet = Quiet {
            wall,
            instrument,
            clock_moved,
        };
        let Some(idle) = self.idle else {
            return Verdict::Wait;
        };
        if instrument >= idle || wall >= idle * STILL_CLOCK_LIMIT {
            return Verdict::GiveUp(quiet);
        }
        if wall >= idle * (self.warnings + 1) {
            self.warnings += 1;
            return Verdict::Warn(quiet);
        }
        Verdict::Wait
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }

    #[test]
    fn a_board_whose_clock_runs_is_given_up_on_after_the_timeout() {
        let mut w = QuietWatch::new(Some(s(30.0)), s(100.0));
        // Asked every 2 s; its clock keeps time with ours.
        let mut verdicts = Vec::new();
        for k in 1..=20 {
            let t = 100.0 + 2.0 * f64::from(k);
            verdicts.push(w.answered(s(t), Some(s(5000.0 + t))));
        }
        let gave_up = verdicts
            .iter()
            .position(|v| matches!(v, Verdict::GiveUp(_)));
        // At 130 s: 2 s before the first question, then 28 s on its clock.
        assert_eq!(gave_up, Some(14), "{verdicts:?}");
        assert_eq!(
            verdicts[14],
            Verdict::GiveUp(Quiet {
                wall: s(30.0),
                instrument: s(30.0),
                clock_moved: Some(s(28.0)),
            })
        );
    }

    #[test]
    fn a_simulator_whose_clock_stands_still_is_waited_for_with_warnings() {
        let mut w = QuietWatch::new(Some(s(30.0)), s(0.0));
        let mut warned = Vec::new();
        for k in 1..=50 {
            let t = 2.0 * f64::from(k);
            match w.answered(s(t), Some(s(7.0))) {
                Verdict::Wait => {}
                Verdict::Warn(q) => warned.push(q.wall.as_secs_f64()),
                Verdict::GiveUp(q) => panic!("gave up at {q:?}"),
            }
        }
        assert_eq!(warned, [30.0, 60.0, 90.0]);
        // Then its step ends: a little of its time passes, and data comes.
        assert_eq!(w.answered(s(102.0), Some(s(7.0005))), Verdict::Wait);
        w.data(s(103.0));
        // A new quiet is counted from the data, warnings again from the first.
        assert_eq!(w.answered(s(105.0), Some(s(7.001))), Verdict::Wait);
        assert!(matches!(
            w.answered(s(133.0), Some(s(7.001))),
            Verdict::Warn(_)
        ));
    }

    #[test]
    fn a_clock_standing_still_is_waited_for_ten_timeouts_at_most() {
        let mut w = QuietWatch::new(Some(s(30.0)), s(0.0));
        let mut t = 2.0;
        let gave_up = loop {
            if let Verdict::GiveUp(q) = w.answered(s(t), Some(s(7.0))) {
                break q;
            }
            t += 2.0;
            assert!(t < 1000.0);
        };
        assert_eq!(gave_up.wall, s(300.0));
        assert_eq!(gave_up.clock_moved, Some(s(0.0)));
    }

    #[test]
    fn a_clock_reading_zero_is_no_clock() {
        // A firmware that keeps no clock reports 0: its silence counts on the host's clock.
        let mut w = QuietWatch::new(Some(s(30.0)), s(0.0));
        assert_eq!(w.answered(s(2.0), Some(s(0.0))), Verdict::Wait);
        let Verdict::GiveUp(q) = w.answered(s(30.0), Some(s(0.0))) else {
            panic!("a zero clock was waited for");
        };
        assert_eq!(q.clock_moved, None);
    }

    #[test]
    fn without_a_clock_the_host_time_counts() {
        let mut w = QuietWatch::new(Some(s(10.0)), s(0.0));
        assert_eq!(w.answered(s(9.0), None), Verdict::Wait);
        assert!(matches!(w.answered(s(10.0), None), Verdict::GiveUp(_)));
        // A clock that went back (a restarted board) counts as none.
        let mut w = QuietWatch::new(Some(s(10.0)), s(0.0));
        assert_eq!(w.answered(s(2.0), Some(s(500.0))), Verdict::Wait);
        assert!(matches!(
            w.answered(s(11.0), Some(s(1.0))),
            Verdict::GiveUp(_)
        ));
    }

    #[test]
    fn no_timeout_never_gives_up() {
        let mut w = QuietWatch::new(None, s(0.0));
        assert_eq!(w.answered(s(1e6), Some(s(1e6))), Verdict::Wait);
    }
}
