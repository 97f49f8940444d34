//! The `onav-loop` process's body: the loop's configuration ([`live::LoopConfig`], the `[loop]`
//! table) and the live loop ([`live::LiveLoop`]) that runs the law of `onav-nav` on the bus, on
//! absolute deadlines (`onav-rt`), with the watchdog between the mocap and the robot.

pub mod live;
