//! One lockstep trial: the world, the virtual Vicon and the loop's own tick, advanced together at the loop
//! period, and its data in the forms of its files (`summary.json`, `trajectory.csv`; [`crate::files`] writes
//! them with the plot).
//!
//! Each tick n at t = n * period_s, as `onav-loop` ticks (`rt-loop`'s `LiveLoop::tick`) but on simulated
//! time: the Vicon frames due by t are filmed (the world advanced to each frame's time) and delivered after
//! the `[mocap]` latency; the newest frame delivered since the last tick is the fresh one; it goes through
//! [`Observer::observe`], the watchdog ([`Watchdog::update`], fed the tick's simulated time) gives its
//! verdict, and [`LoopLaw::step`] (hold, law step, failsafe, arrival latch) gives the command with dt =
//! period_s; the Jackal takes the command and drives it until the next event. So every figure of the sim is
//! the robot's code. Row n of the trajectory is the true state at t with the tick's output; row 0 is the
//! start. The trial ends after `duration_s`, or at the tick the
//! robot arrives when `stop_at_goal` is set. Nothing reads a clock: the same scenario and seed give the same
//! bits, and [`TrialResult::trajectory_csv`] formats every number exactly (shortest round-trip form).

use nalgebra::Vector2;
use onav_bus::{DriveMode, MocapFrame, NO_FOCAL};
use onav_nav::law::RobotPose;
use onav_nav::observe::{ObserveError, Observer, NO_HUMANS};
use onav_nav::params::NavParams;
use onav_nav::tick::{HeldInput, LawTick, LoopLaw};
use onav_nav::watchdog::{FrameCheck, Health, NewFrame, Watchdog, WatchdogConfig};
use onav_world::metrics::{HumanPass, Metrics, MetricsRecorder, TickSample};
use onav_world::scenario::{Scenario, ScenarioError};
use onav_world::vicon::{ns_to_s, s_to_ns, VirtualVicon, World, WorldError};
use serde::Serialize;
use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::PathBuf;

/// A trial that cannot run or cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    /// The scenario is invalid.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The world cannot be built (recorded files).
    #[error(transparent)]
    World(#[from] WorldError),
    /// An output file could not be written.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// One tick of the trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialRow {
    /// Time, s.
    pub t: f64,
    /// Robot x, m (true).
    pub x: f64,
    /// Robot y, m (true).
    pub y: f64,
    /// Robot heading, rad (true).
    pub theta: f64,
    /// Forward speed driven from t, m/s.
    pub v: f64,
    /// Turn rate driven from t, rad/s.
    pub omega: f64,
    /// Opinion after the tick.
    pub z: f64,
    /// Attention after the tick.
    pub u: f64,
    /// The focal human's body id, or [`NO_FOCAL`].
    pub focal_id: i64,
    /// eta_h of the focal human, rad.
    pub eta_h: f64,
    /// chi of the focal human, m.
    pub chi: f64,
}

/// Everything a trial produced.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialResult {
    /// The scenario's name.
    pub scenario: String,
    /// The noise seed.
    pub seed: u64,
    /// The law's parameters used.
    pub params: NavParams,
    /// The trial's metrics.
    pub metrics: Metrics,
    /// How each human was passed.
    pub passes: Vec<HumanPass>,
    /// The humans' body ids, in body order.
    pub human_ids: Vec<u32>,
    /// The robot's start.
    pub start: Vector2<f64>,
    /// The robot's goal.
    pub goal: Vector2<f64>,
    /// One row per tick.
    pub rows: Vec<TrialRow>,
    /// Human positions, row-major: `[row][human] -> (x, y)`, NaN when not present.
    human_xy: Vec<[f64; 2]>,
}

/// The `summary.json` of a trial.
#[derive(Clone, Debug, Serialize)]
pub struct Summary<'a> {
    /// The scenario's name.
    pub scenario: &'a str,
    /// The law's parameters.
    pub params: &'a NavParams,
    /// The metrics.
    pub metrics: &'a Metrics,
    /// The noise seed.
    pub seed: u64,
    /// How many ticks ran.
    pub ticks: usize,
    /// How each human was passed.
    pub humans: &'a [HumanPass],
}

impl TrialResult {
    /// Where human `k` (body order) was at row `row`, if present.
    pub fn human_position(&self, row: usize, k: usize) -> Option<Vector2<f64>> {
        let [x, y] = self.human_xy[row * self.human_ids.len() + k];
        (!x.is_nan()).then(|| Vector2::new(x, y))
    }

    /// The summary (serialise it for `summary.json`).
    pub fn summary(&self) -> Summary<'_> {
        Summary {
            scenario: &self.scenario,
            params: &self.params,
            metrics: &self.metrics,
            seed: self.seed,
            ticks: self.rows.len(),
            humans: &self.passes,
        }
    }

    /// The summary as pretty JSON.
    pub fn summary_json(&self) -> String {
        serde_json::to_string_pretty(&self.summary()).unwrap_or_default()
    }

    /// The trajectory as CSV: `t,x,y,theta,v,omega,z,u,focal_id,eta_h,chi`, then `h<id>_x,h<id>_y` per human
    /// (empty when not present).
    pub fn trajectory_csv(&self) -> String {
        let mut out = String::with_capacity(self.rows.len() * (120 + 24 * self.human_ids.len()));
        out.push_str("t,x,y,theta,v,omega,z,u,focal_id,eta_h,chi");
        for id in &self.human_ids {
            let _ = write!(out, ",h{id}_x,h{id}_y");
        }
        out.push('\n');
        for (i, r) in self.rows.iter().enumerate() {
            for (j, v) in [r.t, r.x, r.y, r.theta, r.v, r.omega, r.z, r.u]
                .into_iter()
                .enumerate()
            {
                if j > 0 {
                    out.push(',');
                }
                push_num(&mut out, v);
            }
            let _ = write!(out, ",{}", r.focal_id);
            for v in [r.eta_h, r.chi] {
                out.push(',');
                push_num(&mut out, v);
            }
            for k in 0..self.human_ids.len() {
                match self.human_position(i, k) {
                    Some(p) => {
                        out.push(',');
                        push_num(&mut out, p.x);
                        out.push(',');
                        push_num(&mut out, p.y);
                    }
                    None => out.push_str(",,"),
                }
            }
            out.push('\n');
        }
        out
    }
}

/// Appends a number in its shortest exact (round-trip) form; exponent form outside [1e-5, 1e16).
pub fn push_num(out: &mut String, v: f64) {
    let a = v.abs();
    let _ = if v == 0.0 {
        write!(out, "0")
    } else if !v.is_finite() || (1e-5..1e16).contains(&a) {
        write!(out, "{v}")
    } else {
        write!(out, "{v:e}")
    };
}

/// What one tick of a lockstep trial saw and did, for [`run_trial_observed`].
#[derive(Clone, Copy, Debug)]
pub struct TickRecord<'a> {
    /// The tick number (from 0).
    pub tick: u64,
    /// The tick's time, ns of simulated time.
    pub t_ns: u64,
    /// The frame delivered since the previous tick (the newest, if several), as the loop would
    /// read it from `onav/mocap/frames`.
    pub fresh: Option<&'a MocapFrame>,
    /// The watchdog's verdict at this tick.
    pub health: Health,
    /// What the loop's tick produced.
    pub out: &'a LawTick,
}

/// Runs a scenario in lockstep (see the module docs).
pub fn run_trial(scenario: &Scenario) -> Result<TrialResult, TrialError> {
    run_trial_observed(scenario, &mut |_| {})
}

/// Runs a scenario in lockstep, showing `on_tick` every tick's input and output.
pub fn run_trial_observed(
    scenario: &Scenario,
    on_tick: &mut dyn FnMut(&TickRecord<'_>),
) -> Result<TrialResult, TrialError> {
    scenario.validate()?;
    let params = scenario.nav_params()?;
    let mut world = World::from_scenario(scenario)?;
    let mut vicon = VirtualVicon::new(&scenario.mocap, &world);
    let observer = Observer::new(&world.robot_name, None);
    let start = Vector2::new(scenario.robot.start[0], scenario.robot.start[1]);
    let goal = Vector2::new(scenario.robot.goal[0], scenario.robot.goal[1]);
    let dt = scenario.period_s;
    let period_ns = s_to_ns(dt).max(1);
    let ticks = (scenario.duration_s / dt + 1e-9).floor() as u64;
    let human_ids: Vec<u32> = world.humans.iter().map(|h| h.id).collect();
    let n_h = human_ids.len();

    let mut recorder = MetricsRecorder::new(
        start,
        goal,
        scenario.collision_radius_m,
        scenario.pass_radius_m,
    );
    // The loop's own tick and watchdog, on simulated time.
    let mut core = LoopLaw::default();
    let mut watchdog = Watchdog::new(WatchdogConfig::for_period(
        period_ns,
        scenario.stale_after_s.map(s_to_ns),
    ));
    // Frames filmed and not yet delivered (latency), in delivery order.
    let mut in_flight: VecDeque<(u64, MocapFrame)> = VecDeque::new();
    let mut last_delivery_ns = 0u64;
    let mut fresh_frame = MocapFrame::EMPTY;
    let mut humans = NO_HUMANS;
    let mut held: Option<(RobotPose, usize, u64, u64)> = None;
    let mut rows = Vec::with_capacity(ticks as usize + 1);
    let mut human_xy = Vec::with_capacity((ticks as usize + 1) * n_h);
    let mut truth: Vec<(u32, Option<Vector2<f64>>)> = Vec::with_capacity(n_h);

    for n in 0..=ticks {
        let t_ns = n * period_ns;
        let mut fresh = false;
        while vicon.next_frame_ns() <= t_ns {
            let filmed_ns = vicon.next_frame_ns();
            world.advance_to(filmed_ns);
            // Delivered in the order filmed, never before the one before it.
            let delivery_ns = (filmed_ns + vicon.delay_ns()).max(last_delivery_ns);
            last_delivery_ns = delivery_ns;
            if delivery_ns <= t_ns && in_flight.is_empty() {
                // Already there (no latency): it is the newest delivered frame.
                fresh_frame = vicon.capture(&world);
                fresh_frame.publish_time_ns = delivery_ns;
                fresh = true;
            } else {
                let mut frame = vicon.capture(&world);
                frame.publish_time_ns = delivery_ns;
                in_flight.push_back((delivery_ns, frame));
            }
        }
        world.advance_to(t_ns);
        // What the loop's `latest_into` would give now: the newest frame delivered since the last tick.
        while in_flight.front().is_some_and(|(d, _)| *d <= t_ns) {
            if let Some((_, frame)) = in_flight.pop_front() {
                fresh_frame = frame;
                fresh = true;
            }
        }
        let check = fresh.then(|| match observer.observe(&fresh_frame, &mut humans) {
            Ok((robot, seen)) => {
                held = Some((robot, seen.len(), fresh_frame.frame_number, fresh_frame.seq));
                FrameCheck::Valid
            }
            Err(ObserveError::RobotNotFinite) => FrameCheck::NonFinitePose,
            Err(ObserveError::RobotMissing | ObserveError::RobotNotTracked) => {
                FrameCheck::RobotNotTracked
            }
        });
        // Lockstep frames carry no receive stamp (0): the watchdog judges them on arrival, at
        // their delivery after the mocap latency, as the live loop does an unstamped frame.
        let new = check.map(|check| NewFrame::new(check, fresh_frame.receive_time_ns));
        watchdog.update(t_ns, new);
        let health = watchdog.health();
        let input = held.map(|(robot, k, frame_number, seq)| HeldInput {
            robot,
            humans: &humans[..k],
            frame_number,
            seq,
        });
        let out = core.step(n, health, input, goal, &params, dt);
        on_tick(&TickRecord {
            tick: n,
            t_ns,
            fresh: fresh.then_some(&fresh_frame),
            health,
            out: &out,
        });
        let arrived = out.command.mode == DriveMode::Arrived as u32;
        let pose = world.jackal.pose;
        let (v, omega) = world.jackal.command(out.command.v, out.command.omega, dt);
        let t = ns_to_s(t_ns);

        truth.clear();
        for (k, h) in world.humans.iter().enumerate() {
            let s = world.human_state(k);
            let p = s.present.then_some(s.position);
            truth.push((h.id, p));
            human_xy.push(p.map_or([f64::NAN; 2], |p| [p.x, p.y]));
        }
        let focal_id = out.nav.focal_id;
        let (z, u) = core.law.map_or((0.0, 0.0), |l| (l.z, l.u));
        recorder.record(&TickSample {
            t,
            position: pose.position,
            v,
            omega,
            z,
            focal_id: u32::try_from(focal_id).ok(),
            arrived,
            humans: &truth,
        });
        let stepped = focal_id != NO_FOCAL;
        rows.push(TrialRow {
            t,
            x: pose.position.x,
            y: pose.position.y,
            theta: pose.theta,
            v,
            omega,
            z,
            u,
            focal_id,
            eta_h: if stepped { out.nav.eta_h } else { 0.0 },
            chi: if stepped { out.nav.chi } else { 0.0 },
        });
        if arrived && scenario.stop_at_goal {
            break;
        }
    }

    Ok(TrialResult {
        scenario: scenario.name.clone(),
        seed: scenario.mocap.seed,
        params,
        metrics: recorder.metrics(),
        passes: recorder.passes(),
        human_ids,
        start,
        goal,
        rows,
        human_xy,
    })
}
