//! Failures made on purpose, for the whole-process tests of the loop's exits (compiled only
//! with the `fault-injection` feature, which the root package's tests enable and no release
//! build of the binaries has).
//!
//! `ONAV_LOOP_FAULT=KIND@TICK[xCOUNT]` in the environment of `onav-loop` makes the next `COUNT`
//! (default 1) operations of that kind fail from tick `TICK` on: one a tick for all but `event`
//! (the TrialEvents published from that tick on, whenever they come):
//!
//! | kind | what fails |
//! |---|---|
//! | `panic` | the tick panics (the loop's exit guard commands zero while unwinding) |
//! | `command` | the DriveCommand publish (the loop ends with the error, commanding zero) |
//! | `state`, `timing`, `event` | the NavState, TickTiming or TrialEvent publish (counted) |
//! | `input` | the receive of the newest mocap frame (counted; no fresh frame) |
//! | `wait` | the wait on the frames' event, frame-triggered mode (counted; the loop sleeps) |
//!
//! Why an environment variable and a feature rather than a config key: a stack file can set
//! no environment variable of the loop (the launcher passes only the bus prefix), and a binary
//! built without the feature (every `cargo build`, the robot's) has no such code at all. The
//! variable is read once, when the loop opens; a malformed value refuses the start.

use std::cell::Cell;

use onav_bus::BusError;

/// The variable that holds the fault plan.
pub const FAULT_ENV: &str = "ONAV_LOOP_FAULT";

/// Where in a tick a failure is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Point {
    /// The receive of the newest mocap frame.
    Input,
    /// The DriveCommand publish.
    Command,
    /// The NavState publish.
    State,
    /// The TickTiming publish.
    Timing,
    /// A TrialEvent publish.
    Event,
    /// The wait on the frames' event.
    Wait,
}

/// What fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Panic,
    At(Point),
}

/// A fault plan: what fails, from which tick, how many times.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fault {
    kind: Kind,
    from_tick: u64,
    /// Failures still to make.
    left: Cell<u64>,
}

impl Fault {
    /// The plan in [`FAULT_ENV`], if set; a malformed value is an error naming the variable.
    pub fn from_env() -> Result<Option<Fault>, String> {
        match std::env::var(FAULT_ENV) {
            Ok(text) if !text.is_empty() => Fault::parse(&text).map(Some),
            _ => Ok(None),
        }
    }

    /// Parses `KIND@TICK[xCOUNT]`.
    pub fn parse(text: &str) -> Result<Fault, String> {
        let bad = || format!("{FAULT_ENV}: expected KIND@TICK[xCOUNT], got {text:?}");
        let (kind, at) = text.split_once('@').ok_or_else(bad)?;
        let (from, count) = match at.split_once('x') {
            Some((from, count)) => (from, count.parse::<u64>().map_err(|_| bad())?),
            None => (at, 1),
        };
        let from_tick = from.parse::<u64>().map_err(|_| bad())?;
        let kind = match kind {
            "panic" => Kind::Panic,
            "command" => Kind::At(Point::Command),
            "state" => Kind::At(Point::State),
            "timing" => Kind::At(Point::Timing),
            "event" => Kind::At(Point::Event),
            "input" => Kind::At(Point::Input),
            "wait" => Kind::At(Point::Wait),
            _ => return Err(bad()),
        };
        Ok(Fault {
            kind,
            from_tick,
            left: Cell::new(count.max(1)),
        })
    }

    /// Whether a failure of `kind` is due at `tick` (and takes it from the plan).
    fn due(&self, kind: Kind, tick: u64) -> bool {
        let due = self.kind == kind && tick >= self.from_tick && self.left.get() > 0;
        if due {
            self.left.set(self.left.get() - 1);
        }
        due
    }

    /// Panics when the plan is a panic due at `tick`.
    pub fn panic_at(&self, tick: u64) {
        if self.due(Kind::Panic, tick) {
            panic!("{FAULT_ENV}: injected panic at tick {tick}");
        }
    }

    /// The error to report instead of doing `point` at `tick`, when the plan says so.
    pub fn at(&self, point: Point, tick: u64) -> Option<BusError> {
        self.due(Kind::At(point), tick).then(|| {
            let detail = format!("{FAULT_ENV}: injected failure at tick {tick}");
            match point {
                Point::Input => BusError::Receive {
                    service: onav_bus::service::MOCAP_FRAMES,
                    detail,
                },
                Point::Wait => BusError::Wait {
                    service: onav_bus::service::MOCAP_FRAMES,
                    detail,
                },
                Point::Command => BusError::Send {
                    service: onav_bus::service::ROBOT_CMD,
                    detail,
                },
                Point::State => BusError::Send {
                    service: onav_bus::service::CONTROL_STATE,
                    detail,
                },
                Point::Timing => BusError::Send {
                    service: onav_bus::service::CONTROL_TIMING,
                    detail,
                },
                Point::Event => BusError::Send {
                    service: onav_bus::service::TRIAL_EVENTS,
                    detail,
                },
            }
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn plans_parse_and_cover_their_ticks() {
        let f = Fault::parse("state@5x3").unwrap();
        assert!(f.at(Point::State, 4).is_none());
        assert!(f.at(Point::Timing, 5).is_none());
        assert!(f.at(Point::State, 5).is_some());
        assert!(f.at(Point::State, 6).is_some());
        assert!(f.at(Point::State, 7).is_some());
        assert!(f.at(Point::State, 8).is_none());
        // Events come when they come: the next ones from the tick on fail.
        let f = Fault::parse("event@2").unwrap();
        assert!(f.at(Point::Event, 1).is_none());
        assert!(f.at(Point::Event, 9).is_some());
        assert!(f.at(Point::Event, 9).is_none());
        assert!(Fault::parse("command@0")
            .unwrap()
            .at(Point::Command, 0)
            .is_some());
        for bad in ["", "panic", "panic@", "oops@1", "state@1x", "state@-1"] {
            assert!(Fault::parse(bad).is_err(), "{bad}");
        }
    }
}
