//! Beyond the paper: the robot crossing a recorded crowd (`onav-sim crowd`, docs/sim.md, "Crowds").
//!
//! The law attends to one focal human; a real crowd has many. [`run_crowd`] crosses an ETH/UCY
//! scene in N time windows with three robots and counts, for each, the people it passed within
//! the collision radius:
//! - **straight**: a straight line from start to goal at the law's speed V_r, blind;
//! - **law**: the loop's own tick ([`LoopLaw::step`] with the watchdog, on simulated time) driving
//!   the Jackal model, the speed governor off;
//! - **governed**: the same with the speed governor of `[safety]` on (the lab's values unless
//!   given).
//!
//! **The course** ([`busy_course`]): through the busy part of the scene, along its long axis (the
//! principal axis of every annotated position, which in all five scenes is the main walking
//! direction), from the 10th to the 90th percentile of the positions along that axis, at their
//! median across it. Odd windows drive it the other way, so the robot meets both directions of
//! the flow.
//!
//! **The windows**: N start times spread evenly over the recording, from its first annotation to
//! its last less the time limit; each robot gets 2.5 times the straight line's time to reach the
//! goal. The recorded people walk open loop, as recorded (they do not react to the robot).
//!
//! **The mocap**: each tick (the loop period, 10 ms) a frame with the robot and the
//! [`MAX_HUMANS`] people present nearest to it (one mocap frame holds no more), exact poses,
//! headings from motion ([`onav_world::movers`]), body id = pedestrian id + 1. Everything is
//! deterministic: the same scene and options give the same bits.
//!
//! **What is counted**, per robot and window, over every person of the scene (tracked or not),
//! from the start until the robot reaches its goal or the time limit: the people whose distance to
//! the robot's centre fell below the collision radius (`passed within`), the least distance to
//! anyone, and the time to goal (none when not reached in time).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use onav_bus::{Body, DriveMode, MocapFrame};
use onav_nav::law::RobotPose;
use onav_nav::observe::{quat_of_yaw, Observer, NO_HUMANS};
use onav_nav::params::{NavParams, ParamError};
use onav_nav::safety::SafetyParams;
use onav_nav::tick::{HeldInput, LoopLaw};
use onav_nav::watchdog::{FrameCheck, NewFrame, Watchdog, WatchdogConfig};
use onav_world::jackal::Jackal;
use onav_world::movers::{load_eth, Track, TrackError};
use onav_world::scenario::MAX_HUMANS;
use serde::Serialize;

/// The robot's mocap body name.
const ROBOT: &str = "jackal";
/// Height of the humans' hats in the frames, m.
const HAT_Z: f64 = 1.7;
/// How much longer than the straight line a robot may take, as a factor.
pub const TIME_LIMIT_FACTOR: f64 = 2.5;
/// A commanded speed below this (m/s) counts as standing (for `stopped_s`).
const STANDING_MPS: f64 = 0.05;

/// What `onav-sim crowd` runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CrowdOptions {
    /// The ETH/UCY file.
    pub scene: PathBuf,
    /// How many time windows.
    pub windows: usize,
    /// The law's preset.
    pub preset: String,
    /// A robot-human distance below this is a person passed within it, m.
    pub collision_radius_m: f64,
    /// The loop period, s.
    pub period_s: f64,
    /// The governor of the governed robot (enabled).
    pub safety: SafetyParams,
    /// Across or along the main walking direction.
    pub axis: CourseAxis,
}

impl CrowdOptions {
    /// The defaults: the two-human preset (the paper's many-human parameters), 0.4 m, 100 Hz,
    /// the lab's governor.
    pub fn new(scene: PathBuf, windows: usize) -> CrowdOptions {
        CrowdOptions {
            scene,
            windows,
            preset: "two-human".to_string(),
            collision_radius_m: 0.4,
            period_s: 0.01,
            safety: SafetyParams::LAB,
            axis: CourseAxis::Across,
        }
    }
}

/// A crowd run that cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum CrowdError {
    /// The scene file is unreadable or malformed.
    #[error(transparent)]
    Scene(#[from] TrackError),
    /// The law's parameters are refused.
    #[error(transparent)]
    Params(#[from] ParamError),
    /// An option is out of its bound.
    #[error("{0}")]
    Invalid(String),
    /// An output file could not be written.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// A robot's start and goal.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Course {
    /// Start `[x, y]`, m.
    pub start: [f64; 2],
    /// Goal `[x, y]`, m.
    pub goal: [f64; 2],
}

impl Course {
    fn start(&self) -> Vector2<f64> {
        Vector2::new(self.start[0], self.start[1])
    }

    fn goal(&self) -> Vector2<f64> {
        Vector2::new(self.goal[0], self.goal[1])
    }

    /// Its length, m.
    pub fn length(&self) -> f64 {
        (self.goal() - self.start()).norm()
    }

    /// The same course the other way.
    pub fn reversed(&self) -> Course {
        Course {
            start: self.goal,
            goal: self.start,
        }
    }
}

/// The value at quantile `q` (0..=1) of `values` (sorted in place; nearest rank).
fn quantile(values: &mut [f64], q: f64) -> f64 {
    values.sort_by(f64::total_cmp);
    let i = ((values.len().saturating_sub(1)) as f64 * q).round() as usize;
    values.get(i).copied().unwrap_or(0.0)
}

/// Which way the course runs through the busy part of the scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CourseAxis {
    /// Across the main walking direction: crossing the stream of people.
    Across,
    /// Along it: with half the people and against the other half.
    Along,
}

/// The course through the busy part of a scene (see the module docs).
pub fn busy_course(tracks: &[Track], axis: CourseAxis) -> Course {
    let points: Vec<Vector2<f64>> = tracks
        .iter()
        .flat_map(|t| t.points.iter().map(|p| p.position))
        .collect();
    // The main walking direction: the principal axis of every step's displacement.
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for t in tracks {
        for w in t.points.windows(2) {
            let d = w[1].position - w[0].position;
            sxx += d.x * d.x;
            syy += d.y * d.y;
            sxy += d.x * d.y;
        }
    }
    let angle = 0.5 * libm::atan2(2.0 * sxy, sxx - syy);
    let flow = Vector2::new(libm::cos(angle), libm::sin(angle));
    let (along, across) = match axis {
        CourseAxis::Along => (flow, Vector2::new(-flow.y, flow.x)),
        CourseAxis::Across => (Vector2::new(-flow.y, flow.x), flow),
    };
    let mut s: Vec<f64> = points.iter().map(|p| p.dot(&along)).collect();
    let mut q: Vec<f64> = points.iter().map(|p| p.dot(&across)).collect();
    let (lo, hi) = match axis {
        CourseAxis::Along => (quantile(&mut s, 0.1), quantile(&mut s, 0.9)),
        CourseAxis::Across => (quantile(&mut s, 0.05), quantile(&mut s, 0.95)),
    };
    let lane = quantile(&mut q, 0.5);
    let at = |s: f64| {
        let p = along * s + across * lane;
        [p.x, p.y]
    };
    Course {
        start: at(lo),
        goal: at(hi),
    }
}

/// A person passed within the collision radius, at the first tick they were that close.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Contact {
    /// The pedestrian id.
    pub id: u32,
    /// When, s from the window's start.
    pub t_s: f64,
    /// The robot's speed then, m/s.
    pub robot_speed: f64,
    /// A robot standing where this one was [`BRAKE_LEAD_S`] before would have been passed
    /// within the radius too (by this person, within [`BRAKE_LEAD_S`] before to twice that
    /// after the contact): braking could not have avoided it; the person walked into the robot.
    pub walked_into: bool,
}

/// How long before a contact a robot that braked would have stood, s (the governor's default
/// `ttc_stop_s`).
pub const BRAKE_LEAD_S: f64 = 1.0;

/// What one robot did in one window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotRun {
    /// The people passed within the collision radius, in the order it happened.
    pub passed_within: Vec<Contact>,
    /// The least distance to anyone, m (none with nobody present).
    pub min_distance_m: Option<f64>,
    /// When the goal was reached, s from the window's start (none: not within the limit).
    pub time_to_goal_s: Option<f64>,
    /// How long the commanded speed was under 0.05 m/s, s.
    pub stopped_s: f64,
    /// The robot's path, one point every 0.1 s.
    #[serde(skip)]
    pub path: Vec<[f64; 2]>,
}

/// One window of the scene.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WindowResult {
    /// The window's number, from 0.
    pub index: usize,
    /// The file time of the robots' start, s.
    pub start_s: f64,
    /// The course driven.
    pub course: Course,
    /// People of the scene present at some time of the window.
    pub people: usize,
    /// The blind straight line.
    pub straight: RobotRun,
    /// The law alone.
    pub law: RobotRun,
    /// The law with the speed governor.
    pub governed: RobotRun,
}

/// Totals of one robot over every window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Totals {
    /// People passed within the collision radius, summed over the windows.
    pub passed_within: usize,
    /// Of which the person walked into the robot (see [`Contact::walked_into`]).
    pub walked_into: usize,
    /// Of which the robot stood (commanded under 0.05 m/s).
    pub while_standing: usize,
    /// The least distance over the windows, m.
    pub min_distance_m: Option<f64>,
    /// Windows in which the goal was reached in time.
    pub arrived: usize,
    /// The mean time to goal over those windows, s.
    pub mean_time_to_goal_s: Option<f64>,
    /// The time stopped, summed, s.
    pub stopped_s: f64,
}

impl Totals {
    fn of<'a>(runs: impl Iterator<Item = &'a RobotRun>) -> Totals {
        let runs: Vec<&RobotRun> = runs.collect();
        let times: Vec<f64> = runs.iter().filter_map(|r| r.time_to_goal_s).collect();
        Totals {
            passed_within: runs.iter().map(|r| r.passed_within.len()).sum(),
            walked_into: runs
                .iter()
                .flat_map(|r| &r.passed_within)
                .filter(|c| c.walked_into)
                .count(),
            while_standing: runs
                .iter()
                .flat_map(|r| &r.passed_within)
                .filter(|c| c.robot_speed < STANDING_MPS)
                .count(),
            min_distance_m: runs
                .iter()
                .filter_map(|r| r.min_distance_m)
                .min_by(f64::total_cmp),
            arrived: times.len(),
            mean_time_to_goal_s: (!times.is_empty())
                .then(|| times.iter().sum::<f64>() / times.len() as f64),
            stopped_s: runs.iter().map(|r| r.stopped_s).sum(),
        }
    }
}

/// Everything a crowd run found (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CrowdReport {
    /// The options.
    pub options: CrowdOptions,
    /// The law's parameters of the law robot (the governed one differs only in `safety`).
    pub params: NavParams,
    /// People in the scene.
    pub people: usize,
    /// The course of even windows (odd ones drive it back).
    pub course: Course,
    /// The time limit of each window, s.
    pub time_limit_s: f64,
    /// Per window.
    pub windows: Vec<WindowResult>,
    /// Totals of the straight line.
    pub straight: Totals,
    /// Totals of the law.
    pub law: Totals,
    /// Totals of the law with the governor.
    pub governed: Totals,
}

/// Where the present people of `tracks` are at time `t`: (pedestrian id, position, heading).
fn people_at(tracks: &[&Track], t: f64, out: &mut Vec<(u32, Vector2<f64>, f64)>) {
    out.clear();
    for track in tracks {
        let s = track.at(t);
        if s.present {
            out.push((track.ped_id, s.position, s.heading));
        }
    }
}

/// Tracks the least distance to each person and who came within the radius.
struct Contacts {
    radius: f64,
    dt: f64,
    min_distance: Option<f64>,
    within: Vec<Contact>,
    /// The robot's position at every tick so far.
    history: Vec<Vector2<f64>>,
}

impl Contacts {
    fn new(radius: f64, dt: f64) -> Contacts {
        Contacts {
            radius,
            dt,
            min_distance: None,
            within: Vec::new(),
            history: Vec::new(),
        }
    }

    /// One tick at window time `t` (file time `t0 + t`): the robot at `robot` driving at
    /// `speed`.
    fn record(
        &mut self,
        (t0, t): (f64, f64),
        robot: Vector2<f64>,
        speed: f64,
        people: &[(u32, Vector2<f64>, f64)],
        tracks: &[&Track],
    ) {
        self.history.push(robot);
        for &(id, p, _) in people {
            let d = (p - robot).norm();
            if self.min_distance.is_none_or(|m| d < m) {
                self.min_distance = Some(d);
            }
            if d < self.radius && !self.within.iter().any(|c| c.id == id) {
                let walked_into = tracks
                    .iter()
                    .find(|tr| tr.ped_id == id)
                    .is_some_and(|tr| self.reaches_where_it_stood(tr, t0, t));
                self.within.push(Contact {
                    id,
                    t_s: t,
                    robot_speed: speed,
                    walked_into,
                });
            }
        }
    }

    /// Whether `track` comes within the radius of where the robot was [`BRAKE_LEAD_S`] before
    /// window time `t`, from then to twice that after `t` (see [`Contact::walked_into`]).
    fn reaches_where_it_stood(&self, track: &Track, t0: f64, t: f64) -> bool {
        let lead = (BRAKE_LEAD_S / self.dt).round() as usize;
        let now = self.history.len() - 1;
        let stood = self.history[now.saturating_sub(lead)];
        let from = t - (now - now.saturating_sub(lead)) as f64 * self.dt;
        let steps = ((t + 2.0 * BRAKE_LEAD_S - from) / self.dt).ceil() as usize;
        (0..=steps).any(|k| {
            let s = track.at(t0 + from + k as f64 * self.dt);
            s.present && (s.position - stood).norm() < self.radius
        })
    }

    fn finish(self, time_to_goal_s: Option<f64>, stopped_s: f64, path: Vec<[f64; 2]>) -> RobotRun {
        RobotRun {
            passed_within: self.within,
            min_distance_m: self.min_distance,
            time_to_goal_s,
            stopped_s,
            path,
        }
    }
}

/// Every this many ticks a path point is kept.
fn path_stride(dt: f64) -> u64 {
    ((0.1 / dt).round() as u64).max(1)
}

/// The blind straight line at `speed` along `course`, from file time `t0`, for at most `limit_s`.
pub fn run_straight(
    tracks: &[&Track],
    t0: f64,
    course: &Course,
    speed: f64,
    radius: f64,
    dt: f64,
    limit_s: f64,
) -> RobotRun {
    let (start, goal) = (course.start(), course.goal());
    let length = course.length();
    let dir = (goal - start) / length;
    let mut contacts = Contacts::new(radius, dt);
    let mut people = Vec::new();
    let mut path = Vec::new();
    let ticks = (limit_s / dt).ceil() as u64;
    let mut arrived = None;
    for n in 0..=ticks {
        let t = n as f64 * dt;
        let along = (speed * t).min(length);
        let robot = start + dir * along;
        people_at(tracks, t0 + t, &mut people);
        let v = if along < length { speed } else { 0.0 };
        contacts.record((t0, t), robot, v, &people, tracks);
        if n % path_stride(dt) == 0 {
            path.push([robot.x, robot.y]);
        }
        if along >= length {
            arrived = Some(t);
            path.push([robot.x, robot.y]);
            break;
        }
    }
    contacts.finish(arrived, 0.0, path)
}

/// A mocap frame of the robot and the [`MAX_HUMANS`] present people nearest to it.
fn film(
    frame: &mut MocapFrame,
    n: u64,
    robot: &RobotPose,
    people: &[(u32, Vector2<f64>, f64)],
    order: &mut Vec<(f64, usize)>,
) {
    frame.clear();
    frame.seq = n;
    frame.frame_number = n;
    frame.push(Body::tracked(
        0,
        ROBOT,
        [robot.position.x, robot.position.y, 0.3],
        quat_of_yaw(robot.theta),
    ));
    order.clear();
    order.extend(
        people
            .iter()
            .enumerate()
            .map(|(i, (_, p, _))| ((p - robot.position).norm_squared(), i)),
    );
    if order.len() > MAX_HUMANS {
        order.select_nth_unstable_by(MAX_HUMANS - 1, |a, b| a.0.total_cmp(&b.0));
        order.truncate(MAX_HUMANS);
    }
    // Body order by pedestrian, as a Vicon lists its subjects.
    order.sort_by_key(|&(_, i)| people[i].0);
    for &(_, i) in order.iter() {
        let (id, p, heading) = people[i];
        frame.push(Body::tracked(
            id + 1,
            "h",
            [p.x, p.y, HAT_Z],
            quat_of_yaw(heading),
        ));
    }
}

/// The robot driven by the loop's own tick through the Jackal model along `course`, from file
/// time `t0`, for at most `limit_s` (the governor as `params.safety` says).
pub fn run_law(
    tracks: &[&Track],
    t0: f64,
    course: &Course,
    params: &NavParams,
    radius: f64,
    dt: f64,
    limit_s: f64,
) -> RobotRun {
    let (start, goal) = (course.start(), course.goal());
    let to_goal = goal - start;
    let mut jackal = Jackal::new(
        RobotPose {
            position: start,
            theta: libm::atan2(to_goal.y, to_goal.x),
        },
        params.limits,
    );
    let observer = Observer::new(ROBOT, None);
    let period_ns = (dt * 1e9).round() as u64;
    let mut watchdog = Watchdog::new(WatchdogConfig::for_period(period_ns, None));
    let mut core = LoopLaw::default();
    let mut contacts = Contacts::new(radius, dt);
    let (mut people, mut order) = (Vec::new(), Vec::new());
    let mut frame = MocapFrame::EMPTY;
    let mut buf = NO_HUMANS;
    let mut path = Vec::new();
    let mut stopped_ticks = 0u64;
    let mut arrived = None;
    let ticks = (limit_s / dt).ceil() as u64;
    for n in 0..=ticks {
        let t = n as f64 * dt;
        people_at(tracks, t0 + t, &mut people);
        let pose = jackal.pose;
        contacts.record((t0, t), pose.position, jackal.v, &people, tracks);
        if n % path_stride(dt) == 0 {
            path.push([pose.position.x, pose.position.y]);
        }
        film(&mut frame, n, &pose, &people, &mut order);
        let seen = observer.observe(&frame, &mut buf);
        let check = if seen.is_ok() {
            FrameCheck::Valid
        } else {
            FrameCheck::RobotNotTracked
        };
        watchdog.update(n * period_ns, Some(NewFrame::new(check, n * period_ns)));
        let held = seen.ok().map(|(robot, humans)| HeldInput {
            robot,
            humans,
            frame_number: n,
            seq: n,
        });
        let out = core.step(n, watchdog.health(), held, goal, params, dt);
        if out.command.mode == DriveMode::Arrived as u32 {
            arrived = Some(t);
            path.push([pose.position.x, pose.position.y]);
            break;
        }
        if out.command.v < STANDING_MPS {
            stopped_ticks += 1;
        }
        jackal.command(out.command.v, out.command.omega, dt);
        jackal.advance(dt);
    }
    contacts.finish(arrived, stopped_ticks as f64 * dt, path)
}

/// Runs every window of the scene (see the module docs).
pub fn run_crowd(options: &CrowdOptions) -> Result<CrowdReport, CrowdError> {
    if options.windows == 0 || options.windows > 1000 {
        return Err(CrowdError::Invalid(format!(
            "--windows {} is not in 1..=1000",
            options.windows
        )));
    }
    if !(options.collision_radius_m.is_finite() && options.collision_radius_m > 0.0) {
        return Err(CrowdError::Invalid(format!(
            "--collision-radius {} is not > 0",
            options.collision_radius_m
        )));
    }
    let law = NavParams::preset(&options.preset)?;
    law.validate()?;
    let mut governed = law;
    governed.safety = SafetyParams {
        enabled: true,
        ..options.safety
    };
    governed.validate()?;
    let tracks = load_eth(&options.scene)?;
    if tracks.is_empty() {
        return Err(CrowdError::Invalid(format!(
            "{}: no people in the file",
            options.scene.display()
        )));
    }
    let course = busy_course(&tracks, options.axis);
    let dt = options.period_s;
    let limit_s = TIME_LIMIT_FACTOR * course.length() / law.speed;
    let first = tracks
        .iter()
        .map(Track::first_t)
        .fold(f64::INFINITY, f64::min);
    let last = tracks
        .iter()
        .map(Track::last_t)
        .fold(f64::NEG_INFINITY, f64::max);
    let span = (last - limit_s - first).max(0.0);
    let mut windows = Vec::with_capacity(options.windows);
    for k in 0..options.windows {
        let t0 = if options.windows == 1 {
            first + span / 2.0
        } else {
            first + span * k as f64 / (options.windows - 1) as f64
        };
        let c = if k % 2 == 0 {
            course
        } else {
            course.reversed()
        };
        let present: Vec<&Track> = tracks
            .iter()
            .filter(|t| t.last_t() >= t0 && t.first_t() <= t0 + limit_s)
            .collect();
        let r = options.collision_radius_m;
        windows.push(WindowResult {
            index: k,
            start_s: t0,
            course: c,
            people: present.len(),
            straight: run_straight(&present, t0, &c, law.speed, r, dt, limit_s),
            law: run_law(&present, t0, &c, &law, r, dt, limit_s),
            governed: run_law(&present, t0, &c, &governed, r, dt, limit_s),
        });
    }
    Ok(CrowdReport {
        options: options.clone(),
        params: law,
        people: tracks.len(),
        course,
        time_limit_s: limit_s,
        straight: Totals::of(windows.iter().map(|w| &w.straight)),
        law: Totals::of(windows.iter().map(|w| &w.law)),
        governed: Totals::of(windows.iter().map(|w| &w.governed)),
        windows,
    })
}

fn cell_distance(d: Option<f64>) -> String {
    d.map_or("-".into(), |d| format!("{d:.2}"))
}

fn cell_time(t: Option<f64>) -> String {
    t.map_or("-".into(), |t| format!("{t:.1}"))
}

impl CrowdReport {
    /// The per-window table and the totals, as markdown.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "| window | start s | people | straight: within {r} m (of which walked into it) / min m / to goal s | law | law + governor |",
            r = self.options.collision_radius_m
        );
        out.push_str("|---:|---:|---:|---|---|---|\n");
        let run = |r: &RobotRun| {
            format!(
                "{} ({}) / {} / {}",
                r.passed_within.len(),
                r.passed_within.iter().filter(|c| c.walked_into).count(),
                cell_distance(r.min_distance_m),
                cell_time(r.time_to_goal_s)
            )
        };
        for w in &self.windows {
            let _ = writeln!(
                out,
                "| {} | {:.1} | {} | {} | {} | {} |",
                w.index,
                w.start_s,
                w.people,
                run(&w.straight),
                run(&w.law),
                run(&w.governed)
            );
        }
        let total = |t: &Totals| {
            format!(
                "**{}** ({}) / {} / {} ({} of {} arrived)",
                t.passed_within,
                t.walked_into,
                cell_distance(t.min_distance_m),
                cell_time(t.mean_time_to_goal_s),
                t.arrived,
                self.windows.len()
            )
        };
        let _ = writeln!(
            out,
            "| all | | {} | {} | {} | {} |",
            self.people,
            total(&self.straight),
            total(&self.law),
            total(&self.governed)
        );
        out
    }

    /// One line per window and robot: `window,start_s,robot,passed_within,min_distance_m,time_to_goal_s,stopped_s,ids`.
    pub fn windows_csv(&self) -> String {
        let mut out = String::from(
            "window,start_s,robot,passed_within,min_distance_m,time_to_goal_s,stopped_s,ids\n",
        );
        for w in &self.windows {
            for (name, r) in [
                ("straight", &w.straight),
                ("law", &w.law),
                ("governed", &w.governed),
            ] {
                let ids: Vec<String> = r.passed_within.iter().map(|c| c.id.to_string()).collect();
                let _ = writeln!(
                    out,
                    "{},{},{},{},{},{},{},{}",
                    w.index,
                    w.start_s,
                    name,
                    r.passed_within.len(),
                    r.min_distance_m.map_or(String::new(), |d| d.to_string()),
                    r.time_to_goal_s.map_or(String::new(), |t| t.to_string()),
                    r.stopped_s,
                    ids.join(" ")
                );
            }
        }
        out
    }
}

/// Writes `DIR/summary.json`, `DIR/windows.csv`, `DIR/table.md` and `DIR/crowd.png` (the window
/// where the straight line passed the most people within the radius).
pub fn write_crowd(report: &CrowdReport, dir: &Path) -> Result<(), CrowdError> {
    let fail = |path: PathBuf, e: &dyn std::fmt::Display| CrowdError::Write {
        message: e.to_string(),
        path,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir.to_path_buf(), &e))?;
    let json =
        serde_json::to_string_pretty(report).map_err(|e| fail(dir.join("summary.json"), &e))?;
    for (name, text) in [
        ("summary.json", json + "\n"),
        ("windows.csv", report.windows_csv()),
        ("table.md", report.table()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| fail(path.clone(), &e))?;
    }
    let png = dir.join("crowd.png");
    plot::crowd_plot(report, &png).map_err(|e| fail(png.clone(), &e))?;
    Ok(())
}

/// The crowd's figure (its own module: the sim's `plot` modules belong to the paper's figures).
pub mod plot {
    use super::*;
    use onav_world::movers::load_eth;
    use plotters::prelude::*;
    use std::sync::Once;

    const FONT: &str = "sans-serif";
    static REGISTER: Once = Once::new();

    fn register_font() {
        REGISTER.call_once(|| {
            let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
            for style in [FontStyle::Normal, FontStyle::Bold] {
                // A bad font would only leave labels out; the plot itself still draws.
                let _ = plotters::style::register_font(FONT, style, bytes);
            }
        });
    }

    const STRAIGHT: RGBColor = RGBColor(90, 90, 90);
    const LAW: RGBColor = RGBColor(230, 120, 20);
    const GOVERNED: RGBColor = RGBColor(200, 30, 30);
    const PEOPLE: RGBColor = RGBColor(150, 170, 215);

    /// The window where the straight line passed the most people within the radius: every
    /// person's path over the window, the three robots' paths, and where each came within the
    /// radius of someone.
    pub fn crowd_plot(report: &CrowdReport, path: &Path) -> Result<(), String> {
        register_font();
        let Some(w) = report
            .windows
            .iter()
            .max_by_key(|w| (w.straight.passed_within.len(), usize::MAX - w.index))
        else {
            return Ok(());
        };
        let tracks = load_eth(&report.options.scene).map_err(|e| e.to_string())?;
        let t0 = w.start_s;
        let t1 = t0 + report.time_limit_s;
        let people: Vec<Vec<(f64, f64)>> = tracks
            .iter()
            .filter(|t| t.last_t() >= t0 && t.first_t() <= t1)
            .map(|t| {
                t.points
                    .iter()
                    .filter(|p| p.t >= t0 && p.t <= t1)
                    .map(|p| (p.position.x, p.position.y))
                    .collect()
            })
            .collect();
        let robots = [&w.straight, &w.law, &w.governed];
        let all = people.iter().flatten().copied().chain(
            robots
                .iter()
                .flat_map(|r| r.path.iter().map(|p| (p[0], p[1]))),
        );
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (x, y) in all {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        // Equal aspect: the larger span sets both.
        let span = (x1 - x0).max(y1 - y0).max(1.0) + 1.0;
        let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        let (xr, yr) = (
            cx - span / 2.0..cx + span / 2.0,
            cy - span / 2.0..cy + span / 2.0,
        );
        let root = BitMapBackend::new(path, (900, 960)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let scene = report
            .options
            .scene
            .file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned());
        let caption = format!(
            "{scene}, window {} (file time {:.0} s): within {} m: straight {}, law {}, law + governor {}",
            w.index,
            t0,
            report.options.collision_radius_m,
            w.straight.passed_within.len(),
            w.law.passed_within.len(),
            w.governed.passed_within.len()
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(caption, (FONT, 17))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(xr, yr)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FONT, 14))
            .draw()
            .map_err(|e| e.to_string())?;
        for p in &people {
            chart
                .draw_series(LineSeries::new(p.iter().copied(), PEOPLE.stroke_width(1)))
                .map_err(|e| e.to_string())?;
        }
        for (name, run, colour) in [
            ("straight line", &w.straight, STRAIGHT),
            ("law", &w.law, LAW),
            ("law + governor", &w.governed, GOVERNED),
        ] {
            chart
                .draw_series(LineSeries::new(
                    run.path.iter().map(|p| (p[0], p[1])),
                    colour.stroke_width(3),
                ))
                .map_err(|e| e.to_string())?
                .label(format!("{name}: {} within", run.passed_within.len()))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
                });
        }
        let c = w.course;
        chart
            .draw_series([
                Circle::new((c.start[0], c.start[1]), 6, BLACK.filled()),
                Circle::new((c.goal[0], c.goal[1]), 6, BLACK.stroke_width(2)),
            ])
            .map_err(|e| e.to_string())?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 14))
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
        Ok(())
    }
}
