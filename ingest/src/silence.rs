//! Sources that say nothing are reported (docs/mocap.md): the stream as a whole (no datagram
//! from the accepted source, no VRPN report) and each configured body (a misspelled Tracker
//! subject or VRPN tracker is silent forever), each after [`REPORT_AFTER`] of silence, once
//! per silence, and once again when it ends. Pure: time comes in as an argument; the ingest
//! loops turn the [`Report`]s into a log line and a trial event (`Note`, origin ingest).
//!
//! Bodies are judged only while the stream itself speaks: with nothing arriving at all, one
//! report says so, not one per body; and when the stream comes back every body gets
//! [`REPORT_AFTER`] afresh before it is called silent.
//!
//! ```
//! use onav_ingest::silence::{Report, Silence};
//! let s = 1_000_000_000;
//! let mut silence = Silence::new(2, s, 0);
//! let mut reports = Vec::new();
//! silence.poll(s / 2, |r| reports.push(r));
//! assert!(reports.is_empty());
//! silence.poll(s, |r| reports.push(r));
//! assert_eq!(reports, [Report::StreamSilent { for_ns: s }]);
//! // Datagrams again, holding body 0 only.
//! assert_eq!(silence.stream_seen(3 * s), Some(Report::StreamBack { after_ns: 3 * s }));
//! silence.body_seen(0, 3 * s);
//! silence.stream_seen(4 * s);
//! silence.body_seen(0, 4 * s);
//! reports.clear();
//! silence.poll(4 * s, |r| reports.push(r));
//! assert_eq!(reports, [Report::BodySilent { body: 1, for_ns: s }]);
//! ```

/// How long a stream or a body may say nothing before it is reported: 1 s.
pub const REPORT_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

/// A change worth a warning and a trial event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Report {
    /// Nothing has come for `for_ns`.
    StreamSilent {
        /// How long, ns.
        for_ns: u64,
    },
    /// Something came again after `after_ns` of silence.
    StreamBack {
        /// The silence, ns.
        after_ns: u64,
    },
    /// Configured body `body` (its index) has not been seen for `for_ns` while the stream spoke.
    BodySilent {
        /// The body's index in the configured list.
        body: usize,
        /// How long, ns.
        for_ns: u64,
    },
    /// Body `body`, reported silent, was seen again after `after_ns`.
    BodyBack {
        /// The body's index.
        body: usize,
        /// Since it was last seen (or since the count began), ns.
        after_ns: u64,
    },
}

/// One thing watched: when it was last heard from and whether its silence was reported.
#[derive(Clone, Copy, Debug)]
struct Watch {
    since_ns: u64,
    reported: bool,
}

impl Watch {
    fn new(now_ns: u64) -> Watch {
        Watch {
            since_ns: now_ns,
            reported: false,
        }
    }

    /// Heard from at `now_ns`: the silence it ends, if it was reported.
    fn seen(&mut self, now_ns: u64) -> Option<u64> {
        let after = now_ns.saturating_sub(self.since_ns);
        self.since_ns = self.since_ns.max(now_ns);
        std::mem::take(&mut self.reported).then_some(after)
    }

    /// Silent long enough at `now_ns` and not yet said: how long.
    fn due(&mut self, now_ns: u64, after_ns: u64) -> Option<u64> {
        let silent = now_ns.saturating_sub(self.since_ns);
        (!self.reported && silent >= after_ns).then(|| {
            self.reported = true;
            silent
        })
    }
}

/// The silence watch of one ingest run (see the module doc).
#[derive(Clone, Debug)]
pub struct Silence {
    after_ns: u64,
    stream: Watch,
    bodies: Vec<Watch>,
}

impl Silence {
    /// Watches a stream and `bodies` configured bodies from `now_ns`, reporting each after
    /// `after_ns` of silence.
    pub fn new(bodies: usize, after_ns: u64, now_ns: u64) -> Silence {
        Silence {
            after_ns,
            stream: Watch::new(now_ns),
            bodies: vec![Watch::new(now_ns); bodies],
        }
    }

    /// The stream spoke at `now_ns` (an accepted datagram, a report); the end of a reported
    /// silence, if it was one. Every body not already reported silent starts its count again.
    pub fn stream_seen(&mut self, now_ns: u64) -> Option<Report> {
        let back = self.stream.seen(now_ns)?;
        for body in self.bodies.iter_mut().filter(|b| !b.reported) {
            body.since_ns = body.since_ns.max(now_ns);
        }
        Some(Report::StreamBack { after_ns: back })
    }

    /// Configured body `body` was seen at `now_ns`; the end of its reported silence, if it was
    /// one. Out-of-range indices are ignored.
    pub fn body_seen(&mut self, body: usize, now_ns: u64) -> Option<Report> {
        let after_ns = self.bodies.get_mut(body)?.seen(now_ns)?;
        Some(Report::BodyBack { body, after_ns })
    }

    /// Whether the stream's silence has been reported and not yet ended.
    pub fn stream_silent(&self) -> bool {
        self.stream.reported
    }

    /// Hands `report` every silence that is due at `now_ns` (each once).
    pub fn poll(&mut self, now_ns: u64, mut report: impl FnMut(Report)) {
        if let Some(for_ns) = self.stream.due(now_ns, self.after_ns) {
            report(Report::StreamSilent { for_ns });
        }
        if self.stream.reported {
            return;
        }
        for (i, body) in self.bodies.iter_mut().enumerate() {
            if let Some(for_ns) = body.due(now_ns, self.after_ns) {
                report(Report::BodySilent { body: i, for_ns });
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;
    const MS: u64 = 1_000_000;

    fn polled(s: &mut Silence, now: u64) -> Vec<Report> {
        let mut v = Vec::new();
        s.poll(now, |r| v.push(r));
        v
    }

    #[test]
    fn a_stream_that_never_speaks_is_reported_once_and_no_body_with_it() {
        let mut s = Silence::new(3, S, 100 * MS);
        assert!(polled(&mut s, 100 * MS + S - 1).is_empty());
        assert_eq!(
            polled(&mut s, 100 * MS + S),
            [Report::StreamSilent { for_ns: S }]
        );
        assert!(polled(&mut s, 100 * MS + 10 * S).is_empty(), "once");
        assert!(s.stream_silent());
    }

    #[test]
    fn a_stream_that_speaks_keeps_quiet_and_its_return_is_said_once() {
        let mut s = Silence::new(1, S, 0);
        for k in 0..30 {
            assert_eq!(s.stream_seen(k * 100 * MS), None);
            s.body_seen(0, k * 100 * MS);
            assert!(polled(&mut s, k * 100 * MS + 50 * MS).is_empty());
        }
        // Last heard at 2.9 s: silent from 3.9 s.
        assert!(polled(&mut s, 3_899 * MS).is_empty());
        assert_eq!(
            polled(&mut s, 3_900 * MS),
            [Report::StreamSilent { for_ns: S }]
        );
        assert_eq!(
            s.stream_seen(5_000 * MS),
            Some(Report::StreamBack {
                after_ns: 2_100 * MS
            })
        );
        assert_eq!(s.stream_seen(5_010 * MS), None);
        assert!(!s.stream_silent());
    }

    #[test]
    fn a_body_never_seen_while_the_stream_speaks_is_reported_and_so_is_its_return() {
        let mut s = Silence::new(2, S, 0);
        let mut reports = Vec::new();
        for k in 0..=20 {
            let t = k * 100 * MS;
            s.stream_seen(t);
            s.body_seen(0, t);
            reports.extend(polled(&mut s, t));
        }
        assert_eq!(reports, [Report::BodySilent { body: 1, for_ns: S }]);
        assert_eq!(
            s.body_seen(1, 2_500 * MS),
            Some(Report::BodyBack {
                body: 1,
                after_ns: 2_500 * MS
            })
        );
        assert_eq!(s.body_seen(1, 2_600 * MS), None);
        assert_eq!(s.body_seen(7, 2_600 * MS), None, "no such body");
    }

    #[test]
    fn bodies_get_a_fresh_second_when_the_stream_comes_back() {
        let mut s = Silence::new(2, S, 0);
        s.stream_seen(0);
        s.body_seen(0, 0);
        s.body_seen(1, 0);
        // The whole stream stops for 5 s: one report, not three.
        assert_eq!(
            polled(&mut s, 5 * S),
            [Report::StreamSilent { for_ns: 5 * S }]
        );
        s.stream_seen(5 * S);
        s.body_seen(0, 5 * S);
        s.stream_seen(5 * S + 900 * MS);
        s.body_seen(0, 5 * S + 900 * MS);
        // Body 1 is not in the stream now: reported a second after the stream came back.
        assert!(polled(&mut s, 5 * S + 999 * MS).is_empty());
        assert_eq!(
            polled(&mut s, 6 * S),
            [Report::BodySilent { body: 1, for_ns: S },]
        );
    }
}
