//! Re-simulation of a logged trial: every tick's command and state recomputed in-process from the
//! frame the loop used, compared with the log bit for bit (docs/loop.md, determinism).
//!
//! For each tick of the log (a DriveCommand and the NavState of the same `tick`), the frame the
//! loop used is the logged MocapFrame whose `seq` is the command's `input_seq` (the newest valid
//! frame the loop held). It goes through the loop's own [`Observer`] and the loop's own pure
//! tick, [`LoopLaw::step`], with the parameters the trial ran with: the stack config attached to
//! the file, its `[loop]` table as a [`LoopConfig`] (`nav` and `safety` resolved by
//! [`LoopConfig::nav_params`], the period from `rate_hz`/`period_s`). The law
//! state carries over from tick to tick exactly as in the loop (hold, failsafe reset of v and
//! omega, the arrival latch).
//!
//! The watchdog's verdict is the one input of a tick that depends on wall-clock time (when
//! frames arrived, not what they held); it is taken from the log: a tick logged in failsafe
//! is fed `Health::Failsafe`, one logged in hold before any frame `WaitingForFirstFrame`, every
//! other `Ok`. Everything the law computes from there is checked: the command's `v`, `omega`,
//! `mode`, `input_seq`, `input_frame_number`, and the state's `z`, `u`, `focal_id`, `eta_h`,
//! `chi`, `kappa`, `phi`, `robot_x`, `robot_y`, `robot_theta`, `mode`, `candidates`, and the
//! speed governor's `speed_scale`, `ttc`, `ttc_id` (a file written before the governor existed
//! decodes them as 1, infinity and none, what a tick with the governor off gives); floats by
//! `to_bits`. The first difference ends the run: [`Verdict::Diverged`] names the tick, the field
//! and both values.
//!
//! The file is streamed ([`TrialReader`]): frames wait in a window until the tick that uses
//! them, so memory does not grow with the trial. The final hold command the loop sends when it
//! stops (a tick number with no NavState) is not a tick and is skipped; ticks cut off by the end
//! of an unfinished file are reported, not failed.

use std::collections::VecDeque;
use std::path::Path;
use std::time::Instant;

use nalgebra::Vector2;
use onav_bus::{monotonic_ns, DriveCommand, DriveMode, MocapFrame, NavState, MAX_BODIES};
use onav_logger::{ReadError, Recovery, Sample, Select, TrialReader};
use onav_nav::law::{Human, RobotPose};
use onav_nav::observe::{Observer, NO_HUMANS};
use onav_nav::params::NavParams;
use onav_nav::tick::{HeldInput, LoopLaw};
use onav_nav::watchdog::{FailsafeCause, Health};
use onav_rt_loop::live::LoopConfig;

use crate::loop_config::{loop_config_of_file, LoopConfigError};

/// Pending ticks or frames beyond which a missing one is declared lost (about 10 s at 1 kHz).
const WINDOW: usize = 10_000;

/// A logged value and the re-simulated one, printable exactly.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Value {
    /// A float (compared by bits).
    F64(f64),
    /// An integer or code.
    U64(u64),
    /// A signed integer.
    I64(i64),
}

impl Value {
    fn same(&self, other: &Value) -> bool {
        match (self, other) {
            (Value::F64(a), Value::F64(b)) => a.to_bits() == b.to_bits(),
            (a, b) => a == b,
        }
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::F64(v) => write!(f, "{v:?} (bits {:#018x})", v.to_bits()),
            Value::U64(v) => write!(f, "{v}"),
            Value::I64(v) => write!(f, "{v}"),
        }
    }
}

/// The first field where the re-simulation differs from the log.
#[derive(Clone, Debug, PartialEq)]
pub struct Divergence {
    /// The loop tick.
    pub tick: u64,
    /// `cmd.<field>` or `state.<field>`.
    pub field: &'static str,
    /// What the log holds.
    pub logged: Value,
    /// What the re-simulation computed.
    pub resim: Value,
    /// `seq` of the frame the tick used (`u64::MAX`: none).
    pub input_seq: u64,
}

impl std::fmt::Display for Divergence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "diverged at tick {}: {} logged {} but resim gives {} (input frame seq {})",
            self.tick, self.field, self.logged, self.resim, self.input_seq
        )
    }
}

/// How a re-simulation ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Every tick matched.
    Identical,
    /// The first difference.
    Diverged(Divergence),
}

/// What [`resim`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct ResimReport {
    /// Ticks compared (and identical, up to a divergence).
    pub ticks: u64,
    /// Identical or the first divergence.
    pub verdict: Verdict,
    /// Ticks at the end of an unfinished file with their command or state cut off.
    pub cut_off: u64,
    /// Stop commands (a tick number with no state) skipped.
    pub stop_commands: u64,
    /// Trial time the compared ticks cover (ticks x period), ns.
    pub trial_ns: u64,
    /// Wall time of the re-simulation, reading included, ns.
    pub wall_ns: u64,
    /// Of which in the ticks themselves (observation, law, comparison; no reading or
    /// decoding), ns.
    pub compute_ns: u64,
    /// How much of the file was read.
    pub recovery: Recovery,
}

impl ResimReport {
    /// Trial time over wall time.
    pub fn speed_factor(&self) -> f64 {
        self.trial_ns as f64 / self.wall_ns.max(1) as f64
    }

    /// Trial time over the time spent in the ticks alone (reading and decoding excluded).
    pub fn compute_factor(&self) -> f64 {
        self.trial_ns as f64 / self.compute_ns.max(1) as f64
    }
}

/// The log cannot be re-simulated (as opposed to a divergence, which is a result).
#[derive(Debug, thiserror::Error)]
pub enum ResimError {
    /// The file cannot be opened.
    #[error(transparent)]
    Open(#[from] ReadError),
    /// Its head holds no usable loop config.
    #[error(transparent)]
    Head(#[from] LoopConfigError),
    /// The log does not start at tick 0, so the law's state at its first tick is unknown.
    #[error("the log's first tick is {0}, not 0: the law's state before it is unknown (a file the logger started mid-trial?)")]
    StartsLate(u64),
    /// A tick is missing although later ones are logged.
    #[error("tick {tick} is missing from the log (later ticks up to {last} are there): the law's state after it is unknown")]
    MissingTick {
        /// The missing tick.
        tick: u64,
        /// The last tick logged.
        last: u64,
    },
    /// The frame a tick used is not in the log.
    #[error("tick {tick} used mocap frame seq {seq}, which is not in the log")]
    MissingFrame {
        /// The tick.
        tick: u64,
        /// The frame's seq.
        seq: u64,
    },
    /// No tick at all in the file.
    #[error("no tick (DriveCommand with its NavState) in the log")]
    NoTicks,
}

/// The held observation (the newest valid frame) as resim keeps it.
struct Held {
    seq: u64,
    frame_number: u64,
    robot: RobotPose,
    humans: [Human; MAX_BODIES],
    count: usize,
}

/// The re-simulation state machine, fed payloads in file order.
struct Resim {
    observer: Observer,
    params: NavParams,
    goal: Vector2<f64>,
    dt: f64,
    core: LoopLaw,
    held: Option<Held>,
    frames: VecDeque<MocapFrame>,
    cmds: VecDeque<DriveCommand>,
    states: VecDeque<NavState>,
    next_tick: Option<u64>,
    ticks: u64,
}

/// The health a logged tick was in (see the module docs); the what-if takes it too.
pub(crate) fn logged_health(cmd: &DriveCommand) -> Health {
    match DriveMode::try_from(cmd.mode) {
        Ok(DriveMode::Failsafe) => Health::Failsafe(FailsafeCause::Stale),
        Ok(DriveMode::Hold) if cmd.input_seq == u64::MAX => Health::WaitingForFirstFrame,
        _ => Health::Ok,
    }
}

/// Compares the re-simulated tick with the logged one, field by field.
fn compare(
    tick: u64,
    logged: (&DriveCommand, &NavState),
    resim: (&DriveCommand, &NavState),
) -> Option<Divergence> {
    let (lc, ls) = logged;
    let (rc, rs) = resim;
    let fields: [(&'static str, Value, Value); 20] = [
        ("cmd.v", Value::F64(lc.v), Value::F64(rc.v)),
        ("cmd.omega", Value::F64(lc.omega), Value::F64(rc.omega)),
        (
            "cmd.mode",
            Value::U64(lc.mode.into()),
            Value::U64(rc.mode.into()),
        ),
        (
            "cmd.input_seq",
            Value::U64(lc.input_seq),
            Value::U64(rc.input_seq),
        ),
        (
            "cmd.input_frame_number",
            Value::U64(lc.input_frame_number),
            Value::U64(rc.input_frame_number),
        ),
        ("state.z", Value::F64(ls.z), Value::F64(rs.z)),
        ("state.u", Value::F64(ls.u), Value::F64(rs.u)),
        (
            "state.focal_id",
            Value::I64(ls.focal_id),
            Value::I64(rs.focal_id),
        ),
        ("state.eta_h", Value::F64(ls.eta_h), Value::F64(rs.eta_h)),
        ("state.chi", Value::F64(ls.chi), Value::F64(rs.chi)),
        ("state.kappa", Value::F64(ls.kappa), Value::F64(rs.kappa)),
        ("state.phi", Value::F64(ls.phi), Value::F64(rs.phi)),
        (
            "state.robot_x",
            Value::F64(ls.robot_x),
            Value::F64(rs.robot_x),
        ),
        (
            "state.robot_y",
            Value::F64(ls.robot_y),
            Value::F64(rs.robot_y),
        ),
        (
            "state.robot_theta",
            Value::F64(ls.robot_theta),
            Value::F64(rs.robot_theta),
        ),
        (
            "state.mode",
            Value::U64(ls.mode.into()),
            Value::U64(rs.mode.into()),
        ),
        (
            "state.candidates",
            Value::U64(ls.candidates.into()),
            Value::U64(rs.candidates.into()),
        ),
        (
            "state.speed_scale",
            Value::F64(ls.speed_scale),
            Value::F64(rs.speed_scale),
        ),
        ("state.ttc", Value::F64(ls.ttc), Value::F64(rs.ttc)),
        ("state.ttc_id", Value::I64(ls.ttc_id), Value::I64(rs.ttc_id)),
    ];
    fields
        .into_iter()
        .find(|(_, a, b)| !a.same(b))
        .map(|(field, logged, resim)| Divergence {
            tick,
            field,
            logged,
            resim,
            input_seq: lc.input_seq,
        })
}

impl Resim {
    fn new(config: &LoopConfig, path: &Path) -> Result<Resim, LoopConfigError> {
        Ok(Resim {
            observer: Observer::new(&config.robot, config.humans.clone()),
            params: config
                .nav_params()
                .map_err(|e| LoopConfigError::LoopConfig {
                    path: path.to_owned(),
                    error: e.into(),
                })?,
            goal: Vector2::new(config.goal[0], config.goal[1]),
            dt: config.period_ns() as f64 * 1e-9,
            core: LoopLaw::default(),
            held: None,
            frames: VecDeque::new(),
            cmds: VecDeque::new(),
            states: VecDeque::new(),
            next_tick: None,
            ticks: 0,
        })
    }

    fn feed(&mut self, sample: Sample) {
        match sample {
            Sample::Mocap(f) => self.frames.push_back(f),
            Sample::Cmd(c) => self.cmds.push_back(c),
            Sample::State(s) => self.states.push_back(s),
            Sample::Timing(_) | Sample::Event(_) | Sample::Sent(_) => {}
        }
    }

    /// Runs every tick that is complete; `at_end`: no more input will come. Each channel is
    /// logged in publish order, so the fronts of the queues are the next tick's.
    fn advance(&mut self, at_end: bool) -> Result<Option<Divergence>, ResimError> {
        loop {
            let tick = match self.next_tick {
                Some(t) => t,
                None => match (self.cmds.front(), self.states.front()) {
                    (Some(c), Some(s)) if c.tick.min(s.tick) != 0 => {
                        return Err(ResimError::StartsLate(c.tick.min(s.tick)))
                    }
                    (Some(_), Some(_)) => 0,
                    _ => return Ok(None),
                },
            };
            self.next_tick = Some(tick);
            // Entries of ticks already run (a repeated tick number) are dropped.
            while self.cmds.front().is_some_and(|c| c.tick < tick) {
                self.cmds.pop_front();
            }
            while self.states.front().is_some_and(|s| s.tick < tick) {
                self.states.pop_front();
            }
            let (Some(&cmd), Some(&state)) = (self.cmds.front(), self.states.front()) else {
                // Not come yet, or the loop's final stop command (a command with no state).
                return Ok(None);
            };
            if cmd.tick != tick || state.tick != tick {
                let last = self
                    .cmds
                    .back()
                    .map_or(0, |c| c.tick)
                    .max(self.states.back().map_or(0, |s| s.tick));
                return Err(ResimError::MissingTick { tick, last });
            }
            if cmd.input_seq != u64::MAX && self.held.as_ref().map(|h| h.seq) != Some(cmd.input_seq)
            {
                let Some(i) = self.frames.iter().position(|f| f.seq >= cmd.input_seq) else {
                    if at_end || self.frames.len() > WINDOW {
                        return Err(ResimError::MissingFrame {
                            tick,
                            seq: cmd.input_seq,
                        });
                    }
                    return Ok(None);
                };
                // Frames older than the one in use are never needed again.
                self.frames.drain(..i);
                let frame = &self.frames[0];
                if frame.seq != cmd.input_seq {
                    return Err(ResimError::MissingFrame {
                        tick,
                        seq: cmd.input_seq,
                    });
                }
                let mut humans = NO_HUMANS;
                self.held = match self.observer.observe(frame, &mut humans) {
                    Ok((robot, list)) => {
                        let count = list.len();
                        Some(Held {
                            seq: frame.seq,
                            frame_number: frame.frame_number,
                            robot,
                            humans,
                            count,
                        })
                    }
                    // The loop held this frame, so it gave a robot pose then; now it does not:
                    // the frame in the log is not the frame the loop saw (resim says where).
                    Err(_) => None,
                };
            }
            self.cmds.pop_front();
            self.states.pop_front();
            let held = self.held.as_ref().map(|h| HeldInput {
                robot: h.robot,
                humans: &h.humans[..h.count],
                frame_number: h.frame_number,
                seq: h.seq,
            });
            let out = self.core.step(
                tick,
                logged_health(&cmd),
                held,
                self.goal,
                &self.params,
                self.dt,
            );
            self.next_tick = Some(tick + 1);
            if let Some(d) = compare(tick, (&cmd, &state), (&out.command, &out.nav)) {
                return Ok(Some(d));
            }
            self.ticks += 1;
        }
    }
}

/// Re-simulates the trial file at `path` (see the module docs).
pub fn resim(path: &Path) -> Result<ResimReport, ResimError> {
    let started = Instant::now();
    let config = loop_config_of_file(path)?;
    let mut sim = Resim::new(&config, path)?;
    // Read ahead by a thread of its own: the file's chunks decompressed while the ticks run.
    let mut stream = TrialReader::open(path, Select::RESIM)?.read_ahead();
    let mut verdict = Verdict::Identical;
    let mut fed = 0u32;
    let mut compute_ns = 0u64;
    for sample in stream.samples() {
        sim.feed(sample);
        fed += 1;
        // Ticks are run in batches: the window then holds a tick's frame, command and state.
        if fed.is_multiple_of(64) {
            let t = monotonic_ns();
            let step = sim.advance(false);
            compute_ns += monotonic_ns() - t;
            if let Some(d) = step? {
                verdict = Verdict::Diverged(d);
                break;
            }
        }
    }
    if verdict == Verdict::Identical {
        let t = monotonic_ns();
        let last = sim.advance(true);
        compute_ns += monotonic_ns() - t;
        match last {
            Ok(Some(d)) => verdict = Verdict::Diverged(d),
            Ok(None) => {}
            // An unfinished file ends mid-tick: what is cut off is reported, not failed.
            Err(ResimError::MissingTick { .. } | ResimError::MissingFrame { .. })
                if !stream.recovery().complete => {}
            Err(e) => return Err(e),
        }
    }
    if sim.ticks == 0 && verdict == Verdict::Identical {
        return Err(ResimError::NoTicks);
    }
    // Left over: the loop's stop command (the tick after the last, hold, no state), and ticks
    // an unfinished file cut off.
    let next = sim.next_tick.unwrap_or(0);
    let stop_commands = u64::from(
        sim.states.is_empty()
            && sim.cmds.len() == 1
            && sim
                .cmds
                .front()
                .filter(|c| c.tick == next)
                .is_some_and(|c| c.mode == DriveMode::Hold as u32),
    );
    let cut_off = match verdict {
        Verdict::Identical => {
            (sim.cmds.len().max(sim.states.len()) as u64).saturating_sub(stop_commands)
        }
        Verdict::Diverged(_) => 0,
    };
    Ok(ResimReport {
        ticks: sim.ticks,
        verdict,
        cut_off,
        stop_commands,
        trial_ns: sim.ticks * config.period_ns(),
        wall_ns: started.elapsed().as_nanos() as u64,
        compute_ns,
        recovery: stream.recovery().clone(),
    })
}
