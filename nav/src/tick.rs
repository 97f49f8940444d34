//! What one loop tick does with the law's state, given the watchdog's verdict and the newest
//! valid observation ([`LoopLaw::step`]): hold before the first valid frame, step the law (and
//! the speed governor of `[safety]` when enabled), reset on failsafe, latch arrival. The live loop (`onav-loop`), the lockstep sim and `onav-replay
//! resim` all call it, so every figure of the sim and every re-simulation is the robot's code.

use nalgebra::Vector2;
use onav_bus::{DriveCommand, DriveMode, NavState};

use crate::law::{step, Human, LawState, Observation, RobotPose};
use crate::params::NavParams;
use crate::safety::{govern, VelocityFilter};
use crate::watchdog::Health;

/// The newest valid observation as the law sees it: what [`LoopLaw::step`] is fed each tick.
#[derive(Debug, Clone, Copy)]
pub struct HeldInput<'a> {
    /// The robot's pose.
    pub robot: RobotPose,
    /// The humans of the same frame.
    pub humans: &'a [Human],
    /// `frame_number` of the frame.
    pub frame_number: u64,
    /// `seq` of the frame.
    pub seq: u64,
}

/// What one [`LoopLaw::step`] produced: the tick's command and state (stamps and seq unset).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawTick {
    /// The command to publish.
    pub command: DriveCommand,
    /// The navigation state to publish.
    pub nav: NavState,
    /// The goal was reached at this tick (the GoalReached event is due).
    pub arrived_now: bool,
}

/// The pure part of `LiveLoop::tick` (onav-rt-loop): the law's state between ticks and the arrival latch, and
/// what a tick does with them given the watchdog's verdict and the held observation. No clock,
/// no IO, no allocation; the loop and `onav-replay resim` both call [`LoopLaw::step`], so a
/// re-simulation runs exactly the code that ran in the lab.
///
/// - arrived (latched): mode arrived, command zero, the law is not stepped;
/// - health ok with an observation: the law steps (its state starts at the first such tick,
///   from the robot's position then); mode run, or arrived when the goal is reached; with
///   `params.safety.enabled`, the governor ([`crate::safety`]) takes the frame's humans into
///   its velocity filter and scales the forward speed (never the turn rate), and the state
///   records the scale and the least time to collision (1 and infinity otherwise);
/// - failsafe: command zero, and the law's `v` and `omega` reset to 0, so it restarts from rest;
/// - otherwise (no valid frame yet): hold, command zero.
///
/// The command and the state carry the held frame's `frame_number`, `seq` and robot pose
/// whenever there is one.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LoopLaw {
    /// The law's state (None until the first tick that stepped it).
    pub law: Option<LawState>,
    /// The goal was reached (latched).
    pub arrived: bool,
    /// The governor's velocity estimates of the tracked humans (used only when enabled).
    pub velocities: VelocityFilter,
}

impl LoopLaw {
    /// One tick (see the type's docs).
    pub fn step(
        &mut self,
        tick: u64,
        health: Health,
        held: Option<HeldInput<'_>>,
        goal: Vector2<f64>,
        params: &NavParams,
        dt: f64,
    ) -> LawTick {
        let mut nav = NavState {
            tick,
            ..NavState::default()
        };
        let mut command = DriveCommand::zero(DriveMode::Hold);
        command.tick = tick;
        let mut arrived_now = false;
        match (self.arrived, health, held) {
            (true, _, _) => command.mode = DriveMode::Arrived as u32,
            (false, Health::Ok, Some(held)) => {
                let state = *self
                    .law
                    .get_or_insert_with(|| LawState::new(held.robot.position));
                let obs = Observation {
                    robot: held.robot,
                    goal,
                    humans: held.humans,
                };
                let out = step(&state, &obs, params, dt);
                let mut law = out.state;
                command.v = out.command.v;
                command.omega = out.command.omega;
                command.mode = out.command.mode as u32;
                nav.z = out.nav.z;
                nav.u = out.nav.u;
                nav.focal_id = out.nav.focal_id;
                nav.eta_h = out.nav.eta_h;
                nav.chi = out.nav.chi;
                nav.kappa = out.nav.kappa;
                nav.phi = out.nav.phi;
                nav.candidates = out.nav.candidates;
                if params.safety.enabled && out.command.mode == DriveMode::Run {
                    let s = &params.safety;
                    self.velocities
                        .observe(held.seq, tick, held.humans, dt, s.window_s);
                    let g = govern(
                        &held.robot,
                        held.humans,
                        &self.velocities,
                        out.command.v,
                        state.v,
                        params,
                        dt,
                    );
                    command.v = g.v;
                    law.v = g.v;
                    nav.speed_scale = g.scale;
                    nav.ttc = g.ttc;
                    nav.ttc_id = g.ttc_id;
                }
                self.law = Some(law);
                if out.command.mode == DriveMode::Arrived {
                    self.arrived = true;
                    arrived_now = true;
                }
            }
            (false, Health::Failsafe(_), _) => {
                command.mode = DriveMode::Failsafe as u32;
                // Restart from rest once the failsafe ends (the acceleration limit applies).
                if let Some(law) = self.law.as_mut() {
                    law.v = 0.0;
                    law.omega = 0.0;
                }
            }
            _ => {}
        }
        if let Some(held) = held {
            command.input_frame_number = held.frame_number;
            command.input_seq = held.seq;
            nav.robot_x = held.robot.position.x;
            nav.robot_y = held.robot.position.y;
            nav.robot_theta = held.robot.theta;
        }
        nav.mode = command.mode;
        nav.tanh_z = libm::tanh(nav.z);
        nav.u_star = params.critical_attention();
        nav.goal_x = goal.x;
        nav.goal_y = goal.y;
        LawTick {
            command,
            nav,
            arrived_now,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;

    #[test]
    fn the_pure_tick_holds_resets_on_failsafe_and_latches_arrival() {
        use crate::watchdog::FailsafeCause;
        let params = NavParams::deadlock();
        let goal = Vector2::new(0.0, 1.0);
        let robot = RobotPose {
            position: Vector2::new(0.0, 0.0),
            theta: core::f64::consts::FRAC_PI_2,
        };
        let held = |robot| HeldInput {
            robot,
            humans: &[],
            frame_number: 7,
            seq: 3,
        };
        let mut core = LoopLaw::default();
        let out = core.step(0, Health::WaitingForFirstFrame, None, goal, &params, 0.01);
        assert_eq!(out.command.mode, DriveMode::Hold as u32);
        assert_eq!(out.command.input_seq, u64::MAX);
        let out = core.step(1, Health::Ok, Some(held(robot)), goal, &params, 0.01);
        assert_eq!(out.command.mode, DriveMode::Run as u32);
        assert!(out.command.v > 0.0);
        assert_eq!((out.command.input_seq, out.nav.tick), (3, 1));
        let out = core.step(
            2,
            Health::Failsafe(FailsafeCause::Stale),
            Some(held(robot)),
            goal,
            &params,
            0.01,
        );
        assert_eq!(
            (out.command.mode, out.command.v),
            (DriveMode::Failsafe as u32, 0.0)
        );
        assert_eq!(core.law.map(|l| (l.v, l.omega)), Some((0.0, 0.0)));
        let at_goal = RobotPose {
            position: goal,
            ..robot
        };
        let out = core.step(3, Health::Ok, Some(held(at_goal)), goal, &params, 0.01);
        assert!(out.arrived_now && core.arrived);
        let out = core.step(4, Health::Ok, Some(held(robot)), goal, &params, 0.01);
        assert!(!out.arrived_now);
        assert_eq!(out.command.mode, DriveMode::Arrived as u32);
        assert_eq!(out.nav.mode, DriveMode::Arrived as u32);
    }

    #[test]
    fn the_governor_scales_only_the_speed_and_is_recorded_and_off_by_default() {
        use crate::safety::SafetyParams;
        let goal = Vector2::new(0.0, 6.0);
        let robot = RobotPose {
            position: Vector2::new(0.0, 0.0),
            theta: core::f64::consts::FRAC_PI_2,
        };
        // A human crossing from the left, on a collision course (both at (0, 1.4) after 2 s)
        // and outside the law's field of view: the law alone drives on at full speed.
        let run = |params: &NavParams| {
            let mut core = LoopLaw::default();
            let mut out = None;
            for tick in 0..50u64 {
                let human = Human {
                    id: 3,
                    position: Vector2::new(-3.0 + 0.015 * tick as f64, 1.4),
                    heading: 0.0,
                };
                let humans = [human];
                let held = HeldInput {
                    robot,
                    humans: &humans,
                    frame_number: tick,
                    seq: tick,
                };
                out = Some(core.step(tick, Health::Ok, Some(held), goal, params, 0.01));
            }
            out.unwrap()
        };
        let off = run(&NavParams::two_human());
        assert_eq!(off.nav.speed_scale, 1.0);
        assert_eq!(off.nav.ttc, f64::INFINITY);
        assert_eq!(off.nav.ttc_id, onav_bus::NO_FOCAL);
        let mut params = NavParams::two_human();
        params.safety = SafetyParams::LAB;
        let on = run(&params);
        assert!(on.nav.speed_scale < 1.0, "{:?}", on.nav);
        assert!(on.nav.ttc.is_finite() && on.nav.ttc_id == 3, "{:?}", on.nav);
        assert!(
            on.command.v < off.command.v,
            "{} vs {}",
            on.command.v,
            off.command.v
        );
        // The heading law is untouched: same opinion and turn rate.
        assert_eq!(on.command.omega.to_bits(), off.command.omega.to_bits());
        assert_eq!(on.nav.z.to_bits(), off.nav.z.to_bits());
    }
}
