//! The lockstep sim runs the robot's code: the frames a lockstep trial delivered, tick by tick,
//! fed through `onav-loop`'s own tick (`LiveLoop::tick` on the in-process bus) give the same
//! commands and the same opinion and attention, bit for bit, through dropouts of the robot's body
//! (failsafe and recovery), a reactive second human, gait sway and latency.

use onav_bus::ipc::Bus;
use onav_bus::prefix::OwnedPrefix;
use onav_bus::{DriveMode, MocapFrame};
use onav_rt_loop::live::{LiveLoop, LoopConfig, LoopMode};
use onav_sim::trial::run_trial_observed;
use onav_world::scenario::Scenario;
use std::path::Path;

const SCENARIO: &str = r#"
name = "head-on, hat and dropouts"
period_s = 0.01
duration_s = 20
# Every tick gets one fresh frame, and a stall of the machine between two ticks of the live loop
# (which reads the wall clock) must not look stale: the watchdog's timeout is long in both.
stale_after_s = 10.0
[robot]
start = [0.0, 0.0]
heading_deg = 90
goal = [0.0, 6.1]
[nav]
preset = "deadlock"
bias = 0.5
[mocap]
rate_hz = 100
seed = 4
sway_heading_deg = 3
sway_position_m = 0.03
dropout_per_s = 1.0
dropout_frames = 4
dropout_robot = true
latency_s = 0.02
[[human]]
start = [0.0, 6.1]
goal = [0.0, -1.0]
speed = 1.09
behaviour = "bear-right"
[[human]]
start = [2.5, 3.0]
goal = [-2.5, 3.0]
speed = 1.0
behaviour = "social-force"
"#;

struct Tick {
    fresh: Option<MocapFrame>,
    v: f64,
    omega: f64,
    mode: u32,
    z: f64,
    u: f64,
}

#[test]
fn a_lockstep_trial_and_the_live_loops_tick_fed_its_frames_command_the_same() {
    let scenario = Scenario::from_toml_str(SCENARIO, Path::new(".")).expect("scenario");
    let mut ticks = Vec::new();
    let result = run_trial_observed(&scenario, &mut |r| {
        ticks.push(Tick {
            fresh: r.fresh.copied(),
            v: r.out.command.v,
            omega: r.out.command.omega,
            mode: r.out.command.mode,
            z: r.out.nav.z,
            u: r.out.nav.u,
        })
    })
    .expect("trial");
    assert!(result.metrics.time_to_goal_s.is_some());
    let failsafe = ticks
        .iter()
        .filter(|t| t.mode == DriveMode::Failsafe as u32)
        .count();
    assert!(failsafe > 0, "the robot's dropouts trip the failsafe");
    // 20 ms of latency: the first frame arrives at tick 2, then one every tick.
    assert!(ticks[..2].iter().all(|t| t.fresh.is_none()));
    assert!(
        ticks[2..].iter().all(|t| t.fresh.is_some()),
        "a frame every tick"
    );

    let prefix = OwnedPrefix::unique("sim-equiv");
    let loop_bus = Bus::open_local("loop", prefix.as_str()).expect("bus");
    let lab_bus = Bus::open_local("lab", prefix.as_str()).expect("bus");
    let config = LoopConfig {
        rate_hz: None,
        period_s: Some(scenario.period_s),
        robot: scenario.robot.name.clone(),
        humans: None,
        goal: scenario.robot.goal,
        stale_after_s: scenario.stale_after_s,
        stop_after_arrival_s: None,
        mode: LoopMode::Periodic,
        nav: scenario.nav.clone(),
        safety: scenario.safety.clone(),
        rt: Default::default(),
    };
    let mut live = LiveLoop::open(&config, &loop_bus).expect("loop");
    let mut frames = lab_bus.mocap_publisher().expect("publisher");
    let mut commands = lab_bus.cmd_subscriber().expect("cmd");
    let mut states = lab_bus.state_subscriber().expect("state");
    for (n, t) in ticks.iter().enumerate() {
        if let Some(frame) = t.fresh {
            frames.publish(&mut { frame }).expect("publish");
        }
        live.tick(0, 0, 0).expect("tick");
        let cmd = commands
            .latest()
            .expect("cmd")
            .expect("a command each tick");
        let state = states.latest().expect("state").expect("a state each tick");
        assert_eq!(
            (cmd.v.to_bits(), cmd.omega.to_bits(), cmd.mode),
            (t.v.to_bits(), t.omega.to_bits(), t.mode),
            "tick {n}: live {cmd:?}"
        );
        assert_eq!(
            (state.z.to_bits(), state.u.to_bits()),
            (t.z.to_bits(), t.u.to_bits()),
            "tick {n}"
        );
    }
}

#[test]
fn reactive_humans_repeat_bit_for_bit() {
    let mut text = SCENARIO.replace("behaviour = \"bear-right\"", "behaviour = \"orca\"");
    text.push_str(
        "[[human]]\nstart = [-2.5, 4.0]\ngoal = [2.5, 2.0]\nspeed = 1.2\nbehaviour = \"keep-side\"\nside = \"left\"\n",
    );
    let scenario = Scenario::from_toml_str(&text, Path::new(".")).expect("scenario");
    let a = onav_sim::trial::run_trial(&scenario).expect("trial");
    let b = onav_sim::trial::run_trial(&scenario).expect("trial");
    assert!(a.trajectory_csv().as_bytes() == b.trajectory_csv().as_bytes());
    // And they react: the ORCA human leaves its straight line to get round the robot.
    let off_line = (0..a.rows.len())
        .filter_map(|i| a.human_position(i, 0))
        .map(|p| p.x.abs())
        .fold(0.0, f64::max);
    assert!(off_line > 0.2, "{off_line}");
}
