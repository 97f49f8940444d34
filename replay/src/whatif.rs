//! What-if on a logged trial (`onav-replay resim TRIAL --set KEY=VALUE ... --out DIR`,
//! docs/replay.md): what the robot would have done with other parameters on the very same
//! human motion.
//!
//! The logged humans play open loop: at every logged tick, the frame the loop held then (its
//! `input_seq`) with its humans as logged. The robot is closed loop: the loop's own tick
//! ([`LoopLaw::step`]) with the changed parameters drives the Jackal model
//! ([`onav_world::jackal`]) from the robot's logged pose in the first frame the loop used; the
//! frame's robot body is replaced by the model's pose before the loop's [`Observer`] sees it.
//! The watchdog's verdict is the logged one (as in resim: it depends on when frames came, not
//! on what they held). When the log ends before the what-if robot arrives, it drives on for up
//! to `extend_s` with the humans standing where they were last logged.
//!
//! `--set` keys are the `[nav]` and `[safety]` keys ([`onav_nav::params`],
//! [`onav_nav::safety`]): each value is written into the logged `[loop]` table's `nav` or
//! `safety` table and the table is validated by the loop's own parser
//! ([`crate::loop_config::loop_config_of`]), so a bad value is refused naming its field and an
//! unknown key with its name. A value is TOML (`30`, `true`, `"hill"`), or else a bare word
//! taken as a string (`attention=hill`).
//!
//! It writes `DIR/whatif.png` (both paths with the humans', the opinion z and the attention u
//! over time, logged and what-if), `DIR/trajectory.csv` (one row per tick, both runs) and
//! `DIR/metrics.json` (the trial metrics of [`onav_world::metrics`] for both runs: side, least
//! distance, path length, curvature, time to goal, collision, deadlock).

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use onav_bus::{DriveCommand, DriveMode, MocapFrame, NavState, MAX_BODIES};
use onav_logger::{ReadError, Sample, Select, TrialHead, TrialReader};
use onav_nav::law::{Human, RobotPose};
use onav_nav::observe::{quat_of_yaw, Observer, NO_HUMANS};
use onav_nav::params::{NavConfig, NavParams};
use onav_nav::safety::SafetyConfig;
use onav_nav::tick::{HeldInput, LoopLaw};
use onav_nav::watchdog::Health;
use onav_rt_loop::live::{ConfigError, LoopConfig};
use onav_world::jackal::Jackal;
use onav_world::metrics::{Metrics, MetricsRecorder, TickSample};
use serde::Serialize;

use crate::loop_config::{loop_config_of, loop_table, LoopConfigError};
use crate::plot::{whatif_plot, HumanPath, PlotError, WhatIfSeries};
use crate::resim::logged_health;

/// What `--set` and the run take.
#[derive(Clone, Debug, PartialEq)]
pub struct WhatIfOptions {
    /// `KEY=VALUE` settings, in order.
    pub sets: Vec<String>,
    /// How long the what-if robot may drive on after the log ends, s.
    pub extend_s: f64,
    /// A robot-human distance below this is a collision (metrics), m.
    pub collision_radius_m: f64,
    /// A human farther than this at closest approach was not passed (metrics), m.
    pub pass_radius_m: f64,
}

impl WhatIfOptions {
    /// `sets` with the defaults: 10 s of extension, the scenarios' 0.4 m and 3 m radii.
    pub fn new(sets: Vec<String>) -> WhatIfOptions {
        WhatIfOptions {
            sets,
            extend_s: 10.0,
            collision_radius_m: 0.4,
            pass_radius_m: 3.0,
        }
    }
}

/// A what-if that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum WhatIfError {
    /// The file cannot be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// Its head holds no usable loop config.
    #[error(transparent)]
    Head(#[from] LoopConfigError),
    /// A `--set` is not `KEY=VALUE`.
    #[error("--set {0:?}: expected KEY=VALUE")]
    NotKeyValue(String),
    /// A `--set` key is neither a `[nav]` nor a `[safety]` key.
    #[error("--set {key}: unknown key, neither a [nav] key ({nav}) nor a [safety] key ({safety})")]
    UnknownKey {
        /// The key.
        key: String,
        /// What `[nav]` expects.
        nav: String,
        /// What `[safety]` expects.
        safety: String,
    },
    /// The value does not fit its key.
    #[error("--set {key}: {message}")]
    BadValue {
        /// `nav.KEY` or `safety.KEY`.
        key: String,
        /// The parser's message.
        message: String,
    },
    /// The changed `[loop]` table is refused by the loop's validation (the message names the
    /// field).
    #[error("--set: {0}")]
    Refused(ConfigError),
    /// An option is out of bounds.
    #[error("{0}")]
    Invalid(String),
    /// The log holds no tick.
    #[error("no tick (DriveCommand with its NavState) in the log")]
    NoTicks,
    /// An output could not be written.
    #[error("{path}: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// One tick of a run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RunRow {
    /// Robot x, m.
    pub x: f64,
    /// Robot y, m.
    pub y: f64,
    /// Robot heading, rad.
    pub theta: f64,
    /// Forward speed, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub omega: f64,
    /// Opinion.
    pub z: f64,
    /// Attention.
    pub u: f64,
    /// The governor's speed scale.
    pub speed_scale: f64,
    /// A [`DriveMode`] code.
    pub mode: u32,
}

/// One tick of both runs (the logged one is absent after the log's end).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WhatIfRow {
    /// Time since tick 0, s.
    pub t: f64,
    /// The logged run.
    pub logged: Option<RunRow>,
    /// The what-if run (absent before the first frame the loop used).
    pub whatif: Option<RunRow>,
}

/// What a what-if found (`metrics.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WhatIfReport {
    /// The trial file.
    pub trial: PathBuf,
    /// The settings, as given.
    pub set: Vec<String>,
    /// The parameters the trial ran with.
    pub logged_params: NavParams,
    /// The what-if's parameters.
    pub whatif_params: NavParams,
    /// The logged run's metrics.
    pub logged: Metrics,
    /// The what-if run's metrics.
    pub whatif: Metrics,
    /// Ticks logged.
    pub logged_ticks: u64,
    /// Ticks the what-if ran past the log's end.
    pub extended_ticks: u64,
    /// Every tick.
    #[serde(skip)]
    pub rows: Vec<WhatIfRow>,
    /// Each human's logged path `(body id, [(t, x, y)])`, one point every 0.1 s.
    #[serde(skip)]
    pub humans: Vec<HumanPath>,
    /// The goal.
    pub goal: [f64; 2],
}

/// Whether `table` parses as a `T` (the parser's message if not).
fn parses<T: serde::de::DeserializeOwned>(table: &toml::Table) -> Result<(), String> {
    toml::Value::Table(table.clone())
        .try_into::<T>()
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// The table (`nav` or `safety`) a key belongs to, found by each table's own parser.
fn table_of(key: &str, value: &toml::Value) -> Result<&'static str, WhatIfError> {
    let mut one = toml::Table::new();
    one.insert(key.to_string(), value.clone());
    let as_nav = parses::<NavConfig>(&one);
    let as_safety = parses::<SafetyConfig>(&one);
    let unknown = |e: &str| e.contains("unknown field");
    let expected = |e: &str| {
        e.find("expected")
            .map_or(String::new(), |i| e[i..].trim().to_string())
    };
    match (as_nav, as_safety) {
        (Ok(()), _) => Ok("nav"),
        (_, Ok(())) => Ok("safety"),
        (Err(n), Err(s)) if unknown(&n) && unknown(&s) => Err(WhatIfError::UnknownKey {
            key: key.to_string(),
            nav: expected(&n),
            safety: expected(&s),
        }),
        (Err(n), Err(s)) => {
            let (table, message) = if unknown(&n) {
                ("safety", s)
            } else {
                ("nav", n)
            };
            Err(WhatIfError::BadValue {
                key: format!("{table}.{key}"),
                message: message.lines().next().unwrap_or_default().to_string(),
            })
        }
    }
}

/// A `--set` value: TOML, or a bare word as a string.
fn value_of(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

/// The logged `[loop]` table with every `--set` applied, validated by the loop's parser.
pub fn apply_sets(table: &toml::Table, sets: &[String]) -> Result<LoopConfig, WhatIfError> {
    let mut table = table.clone();
    for set in sets {
        let (key, text) = set
            .split_once('=')
            .map(|(k, v)| (k.trim(), v.trim()))
            .filter(|(k, v)| !k.is_empty() && !v.is_empty())
            .ok_or_else(|| WhatIfError::NotKeyValue(set.clone()))?;
        let value = value_of(text);
        let name = table_of(key, &value)?;
        let sub = table
            .entry(name)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        match sub {
            toml::Value::Table(t) => {
                t.insert(key.to_string(), value);
            }
            _ => {
                return Err(WhatIfError::BadValue {
                    key: name.to_string(),
                    message: "the logged [loop] table's entry is not a table".into(),
                })
            }
        }
    }
    loop_config_of(&table).map_err(WhatIfError::Refused)
}

/// The robot body of `frame` moved to `pose` (tracked), as the model drives it.
fn with_robot(frame: &MocapFrame, robot: &str, pose: &RobotPose) -> MocapFrame {
    let mut frame = *frame;
    let n = frame.body_count as usize;
    if let Some(body) = frame.bodies[..n.min(MAX_BODIES)]
        .iter_mut()
        .find(|b| b.name() == robot)
    {
        body.pos[0] = pose.position.x;
        body.pos[1] = pose.position.y;
        body.quat = quat_of_yaw(pose.theta);
        body.flags = onav_bus::Body::TRACKED;
    }
    frame
}

/// The humans of a frame as the metrics see them: (body id, position).
fn humans_of(observer: &Observer, frame: &MocapFrame) -> Vec<(u32, Option<Vector2<f64>>)> {
    let mut buf = NO_HUMANS;
    match observer.observe(frame, &mut buf) {
        Ok((_, humans)) => humans
            .iter()
            .map(|h| (h.id as u32, Some(h.position)))
            .collect(),
        Err(_) => Vec::new(),
    }
}

/// The what-if's side of the run: the law, the model, the metrics.
struct Closed {
    params: NavParams,
    observer: Observer,
    robot: String,
    goal: Vector2<f64>,
    dt: f64,
    core: LoopLaw,
    jackal: Option<Jackal>,
    recorder: Option<MetricsRecorder>,
    collision_radius_m: f64,
    pass_radius_m: f64,
}

impl Closed {
    /// One tick with the held frame (if any) and the logged health; returns the row.
    fn tick(
        &mut self,
        tick: u64,
        health: Health,
        held: Option<&MocapFrame>,
        humans: &[(u32, Option<Vector2<f64>>)],
    ) -> Option<RunRow> {
        if self.jackal.is_none() {
            // The logged start pose: the robot in the first frame the loop used.
            let mut buf = NO_HUMANS;
            if let Some(Ok((pose, _))) = held.map(|f| self.observer.observe(f, &mut buf)) {
                self.jackal = Some(Jackal::new(pose, self.params.limits));
                let start = pose.position;
                self.recorder = Some(MetricsRecorder::new(
                    start,
                    self.goal,
                    self.collision_radius_m,
                    self.pass_radius_m,
                ));
            }
        }
        let jackal = self.jackal.as_mut()?;
        let pose = jackal.pose;
        let frame = held.map(|f| with_robot(f, &self.robot, &pose));
        let mut buf: [Human; MAX_BODIES] = NO_HUMANS;
        let seen = frame
            .as_ref()
            .and_then(|f| self.observer.observe(f, &mut buf).ok());
        let input = seen.map(|(robot, list)| HeldInput {
            robot,
            humans: list,
            frame_number: frame.map_or(0, |f| f.frame_number),
            seq: frame.map_or(0, |f| f.seq),
        });
        let out = self
            .core
            .step(tick, health, input, self.goal, &self.params, self.dt);
        let (v, omega) = jackal.command(out.command.v, out.command.omega, self.dt);
        jackal.advance(self.dt);
        let arrived = out.command.mode == DriveMode::Arrived as u32;
        if let Some(rec) = self.recorder.as_mut() {
            rec.record(&TickSample {
                t: tick as f64 * self.dt,
                position: pose.position,
                v,
                omega,
                z: out.nav.z,
                focal_id: u32::try_from(out.nav.focal_id).ok(),
                arrived,
                humans,
            });
        }
        Some(RunRow {
            x: pose.position.x,
            y: pose.position.y,
            theta: pose.theta,
            v,
            omega,
            z: out.nav.z,
            u: out.nav.u,
            speed_scale: out.nav.speed_scale,
            mode: out.command.mode,
        })
    }
}

/// The logged side of the run: rows and metrics from the log.
struct Logged {
    recorder: Option<MetricsRecorder>,
    goal: Vector2<f64>,
    collision_radius_m: f64,
    pass_radius_m: f64,
}

impl Logged {
    fn tick(
        &mut self,
        t: f64,
        cmd: &DriveCommand,
        state: &NavState,
        humans: &[(u32, Option<Vector2<f64>>)],
    ) -> RunRow {
        let position = Vector2::new(state.robot_x, state.robot_y);
        if cmd.input_seq != u64::MAX {
            let rec = self.recorder.get_or_insert_with(|| {
                MetricsRecorder::new(
                    position,
                    self.goal,
                    self.collision_radius_m,
                    self.pass_radius_m,
                )
            });
            rec.record(&TickSample {
                t,
                position,
                v: cmd.v,
                omega: cmd.omega,
                z: state.z,
                focal_id: u32::try_from(state.focal_id).ok(),
                arrived: state.mode == DriveMode::Arrived as u32,
                humans,
            });
        }
        RunRow {
            x: state.robot_x,
            y: state.robot_y,
            theta: state.robot_theta,
            v: cmd.v,
            omega: cmd.omega,
            z: state.z,
            u: state.u,
            speed_scale: state.speed_scale,
            mode: state.mode,
        }
    }
}

fn empty_metrics() -> Metrics {
    MetricsRecorder::new(Vector2::zeros(), Vector2::new(1.0, 0.0), 0.4, 3.0).metrics()
}

/// Runs the what-if on the trial at `path` (see the module docs); `write_whatif` writes it.
pub fn whatif(path: &Path, options: &WhatIfOptions) -> Result<WhatIfReport, WhatIfError> {
    if options.sets.is_empty() {
        return Err(WhatIfError::Invalid(
            "a what-if needs at least one --set KEY=VALUE".into(),
        ));
    }
    if !(options.extend_s.is_finite() && options.extend_s >= 0.0 && options.extend_s <= 600.0) {
        return Err(WhatIfError::Invalid(format!(
            "--extend {} is not in [0, 600] s",
            options.extend_s
        )));
    }
    let head = TrialHead::read(path)?;
    let table = loop_table(&head)?;
    let logged_config = loop_config_of(&table).map_err(|error| LoopConfigError::LoopConfig {
        path: path.to_owned(),
        error,
    })?;
    let config = apply_sets(&table, &options.sets)?;
    let logged_params = logged_config
        .nav_params()
        .map_err(|e| WhatIfError::Refused(ConfigError::Nav(e)))?;
    let params = config
        .nav_params()
        .map_err(|e| WhatIfError::Refused(ConfigError::Nav(e)))?;
    let observer = Observer::new(&config.robot, config.humans.clone());
    let goal = Vector2::new(config.goal[0], config.goal[1]);
    let dt = config.period_ns() as f64 * 1e-9;
    let mut closed = Closed {
        params,
        observer: observer.clone(),
        robot: config.robot.clone(),
        goal,
        dt,
        core: LoopLaw::default(),
        jackal: None,
        recorder: None,
        collision_radius_m: options.collision_radius_m,
        pass_radius_m: options.pass_radius_m,
    };
    let mut logged = Logged {
        recorder: None,
        goal,
        collision_radius_m: options.collision_radius_m,
        pass_radius_m: options.pass_radius_m,
    };

    let mut rows = Vec::new();
    let mut paths: Vec<HumanPath> = Vec::new();
    let stride = ((0.1 / dt).round() as u64).max(1);
    let mut keep_path = |tick: u64, humans: &[(u32, Option<Vector2<f64>>)]| {
        if !tick.is_multiple_of(stride) {
            return;
        }
        let t = tick as f64 * dt;
        for &(id, p) in humans {
            let Some(p) = p else { continue };
            match paths.iter_mut().find(|(i, _)| *i == id) {
                Some((_, path)) => path.push((t, p.x, p.y)),
                None => paths.push((id, vec![(t, p.x, p.y)])),
            }
        }
    };

    let mut frames: VecDeque<MocapFrame> = VecDeque::new();
    let mut cmds: VecDeque<DriveCommand> = VecDeque::new();
    let mut states: VecDeque<NavState> = VecDeque::new();
    let mut held: Option<MocapFrame> = None;
    let mut last_tick: Option<u64> = None;
    let mut stream = TrialReader::open(path, Select::RESIM)?;
    let mut samples = stream.samples();
    let mut at_end = false;
    loop {
        // Take in samples until the front tick has its command, state and frame.
        let ready = |cmds: &VecDeque<DriveCommand>,
                     states: &VecDeque<NavState>,
                     frames: &VecDeque<MocapFrame>,
                     held: &Option<MocapFrame>| {
            match (cmds.front(), states.front()) {
                (Some(c), Some(_)) => {
                    c.input_seq == u64::MAX
                        || held.as_ref().is_some_and(|h| h.seq == c.input_seq)
                        || frames.iter().any(|f| f.seq >= c.input_seq)
                }
                _ => false,
            }
        };
        while !at_end && !ready(&cmds, &states, &frames, &held) {
            match samples.next() {
                Some(Sample::Mocap(f)) => frames.push_back(f),
                Some(Sample::Cmd(c)) => cmds.push_back(c),
                Some(Sample::State(s)) => states.push_back(s),
                Some(_) => {}
                None => at_end = true,
            }
        }
        let (Some(&cmd), Some(&state)) = (cmds.front(), states.front()) else {
            break;
        };
        // Pair the command and state of one tick (a command with no state, the loop's final
        // stop, is dropped).
        if cmd.tick != state.tick {
            if cmd.tick < state.tick {
                cmds.pop_front();
            } else {
                states.pop_front();
            }
            continue;
        }
        cmds.pop_front();
        states.pop_front();
        if cmd.input_seq != u64::MAX && held.as_ref().map(|h| h.seq) != Some(cmd.input_seq) {
            while frames.front().is_some_and(|f| f.seq < cmd.input_seq) {
                frames.pop_front();
            }
            held = frames
                .front()
                .filter(|f| f.seq == cmd.input_seq)
                .copied()
                .or(held);
        }
        let tick = cmd.tick;
        let t = tick as f64 * dt;
        let humans = held
            .as_ref()
            .map_or_else(Vec::new, |f| humans_of(&observer, f));
        keep_path(tick, &humans);
        let held_now = (cmd.input_seq != u64::MAX)
            .then_some(held.as_ref())
            .flatten();
        let row = WhatIfRow {
            t,
            logged: Some(logged.tick(t, &cmd, &state, &humans)),
            whatif: closed.tick(tick, logged_health(&cmd), held_now, &humans),
        };
        rows.push(row);
        last_tick = Some(tick);
    }
    let Some(last_tick) = last_tick else {
        return Err(WhatIfError::NoTicks);
    };

    // The log ended: drive on, the humans standing where last logged.
    let mut extended = 0u64;
    let extra = (options.extend_s / dt).round() as u64;
    let arrived = |rows: &Vec<WhatIfRow>| {
        rows.last()
            .and_then(|r| r.whatif)
            .is_some_and(|w| w.mode == DriveMode::Arrived as u32)
    };
    while extended < extra && !arrived(&rows) && closed.jackal.is_some() {
        extended += 1;
        let tick = last_tick + extended;
        let humans = held
            .as_ref()
            .map_or_else(Vec::new, |f| humans_of(&observer, f));
        keep_path(tick, &humans);
        rows.push(WhatIfRow {
            t: tick as f64 * dt,
            logged: None,
            whatif: closed.tick(tick, Health::Ok, held.as_ref(), &humans),
        });
    }

    Ok(WhatIfReport {
        trial: path.to_owned(),
        set: options.sets.clone(),
        logged_params,
        whatif_params: params,
        logged: logged.recorder.map_or_else(empty_metrics, |r| r.metrics()),
        whatif: closed.recorder.map_or_else(empty_metrics, |r| r.metrics()),
        logged_ticks: last_tick + 1,
        extended_ticks: extended,
        rows,
        humans: paths,
        goal: config.goal,
    })
}

fn num(out: &mut String, v: f64) {
    let _ = write!(out, "{v}");
}

impl WhatIfReport {
    /// `trajectory.csv`: `t`, then `logged_` and `whatif_` x, y, theta, v, omega, z, u,
    /// speed_scale, mode (empty where a run has no row).
    pub fn trajectory_csv(&self) -> String {
        let fields = [
            "x",
            "y",
            "theta",
            "v",
            "omega",
            "z",
            "u",
            "speed_scale",
            "mode",
        ];
        let mut out = String::from("t");
        for run in ["logged", "whatif"] {
            for f in fields {
                let _ = write!(out, ",{run}_{f}");
            }
        }
        out.push('\n');
        for row in &self.rows {
            num(&mut out, row.t);
            for run in [row.logged, row.whatif] {
                match run {
                    Some(r) => {
                        for v in [r.x, r.y, r.theta, r.v, r.omega, r.z, r.u, r.speed_scale] {
                            out.push(',');
                            num(&mut out, v);
                        }
                        let _ = write!(out, ",{}", r.mode);
                    }
                    None => out.push_str(&",".repeat(fields.len())),
                }
            }
            out.push('\n');
        }
        out
    }

    /// The two runs' metrics side by side, as markdown.
    pub fn table(&self) -> String {
        let (a, b) = (&self.logged, &self.whatif);
        let m = |v: Option<f64>, unit: &str| v.map_or("-".into(), |v| format!("{v:.2}{unit}"));
        let rows = [
            (
                "passing side",
                a.side.as_str().to_string(),
                b.side.as_str().to_string(),
            ),
            (
                "least distance",
                m(a.min_distance_m, " m"),
                m(b.min_distance_m, " m"),
            ),
            (
                "path length",
                format!("{:.2} m", a.path_length_m),
                format!("{:.2} m", b.path_length_m),
            ),
            (
                "max curvature",
                format!("{:.2} 1/m", a.max_curvature),
                format!("{:.2} 1/m", b.max_curvature),
            ),
            (
                "time to goal",
                m(a.time_to_goal_s, " s"),
                m(b.time_to_goal_s, " s"),
            ),
            ("collided", a.collided.to_string(), b.collided.to_string()),
            ("deadlock", a.deadlock.to_string(), b.deadlock.to_string()),
        ];
        let mut out = format!(
            "| metric | logged | what-if ({}) |\n|---|---|---|\n",
            self.set.join(", ")
        );
        for (name, x, y) in rows {
            let _ = writeln!(out, "| {name} | {x} | {y} |");
        }
        out
    }
}

/// Writes `DIR/whatif.png`, `DIR/trajectory.csv` and `DIR/metrics.json` (creating DIR).
pub fn write_whatif(report: &WhatIfReport, dir: &Path) -> Result<(), WhatIfError> {
    let fail = |path: PathBuf, e: &dyn std::fmt::Display| WhatIfError::Write {
        message: e.to_string(),
        path,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir.to_path_buf(), &e))?;
    let json =
        serde_json::to_string_pretty(report).map_err(|e| fail(dir.join("metrics.json"), &e))?;
    for (name, text) in [
        ("metrics.json", json + "\n"),
        ("trajectory.csv", report.trajectory_csv()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(|e| fail(path.clone(), &e))?;
    }
    let series = |pick: fn(&WhatIfRow) -> Option<RunRow>| -> Vec<(f64, RunRow)> {
        report
            .rows
            .iter()
            .filter_map(|r| pick(r).map(|x| (r.t, x)))
            .collect()
    };
    let logged = series(|r| r.logged);
    let whatif = series(|r| r.whatif);
    let title = format!(
        "what-if on {}: {}",
        report
            .trial
            .file_name()
            .map_or(String::new(), |n| n.to_string_lossy().into_owned()),
        report.set.join(", ")
    );
    whatif_plot(
        &title,
        &WhatIfSeries {
            logged: &logged
                .iter()
                .map(|(t, r)| (*t, r.x, r.y, r.z, r.u))
                .collect::<Vec<_>>(),
            whatif: &whatif
                .iter()
                .map(|(t, r)| (*t, r.x, r.y, r.z, r.u))
                .collect::<Vec<_>>(),
            humans: &report.humans,
            goal: report.goal,
        },
        &dir.join("whatif.png"),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn logged_table() -> toml::Table {
        toml::from_str(
            "rate_hz = 100\nrobot = \"jackal\"\ngoal = [0.0, 6.1]\n[nav]\npreset = \"deadlock\"\nbeta_deg = 45\n",
        )
        .expect("toml")
    }

    fn sets(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn nav_and_safety_keys_land_in_their_tables_and_are_validated() {
        let config = apply_sets(
            &logged_table(),
            &sets(&[
                "beta_deg=30",
                "bias=0",
                "enabled=true",
                "ttc_slow_s=4",
                "attention=hill",
            ]),
        )
        .expect("applies");
        let p = config.nav_params().expect("valid");
        assert!((p.beta - 30f64.to_radians()).abs() < 1e-12);
        assert_eq!(p.bias, 0.0);
        assert!(p.safety.enabled && p.safety.ttc_slow_s == 4.0);
        assert!(matches!(
            p.attention,
            onav_nav::params::Attention::Hill { .. }
        ));
        // Untouched: the logged goal and rate.
        assert_eq!(config.goal, [0.0, 6.1]);
        assert_eq!(config.period_ns(), 10_000_000);
    }

    #[test]
    fn an_unknown_key_a_bad_value_and_an_out_of_range_one_are_named() {
        let err = |s: &[&str]| {
            apply_sets(&logged_table(), &sets(s))
                .expect_err("refused")
                .to_string()
        };
        let unknown = err(&["betta_deg=30"]);
        assert!(
            unknown.starts_with("--set betta_deg: unknown key"),
            "{unknown}"
        );
        assert!(
            unknown.contains("beta_deg") && unknown.contains("ttc_slow_s"),
            "{unknown}"
        );
        let typed = err(&["beta_deg=abc"]);
        assert!(typed.starts_with("--set nav.beta_deg"), "{typed}");
        let typed = err(&["enabled=3"]);
        assert!(typed.starts_with("--set safety.enabled"), "{typed}");
        let range = err(&["beta_deg=120"]);
        assert!(range.contains("nav.beta_deg"), "{range}");
        let range = err(&["ttc_stop_s=-1"]);
        assert!(range.contains("safety.ttc_stop_s"), "{range}");
        assert!(err(&["beta_deg"]).contains("KEY=VALUE"));
        assert!(err(&["=3"]).contains("KEY=VALUE"));
    }
}
