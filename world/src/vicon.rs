//! The world of the virtual lab (the Jackal and the human movers) and the virtual Vicon that films it.
//!
//! [`World`] holds the true state and advances in integer nanoseconds; [`VirtualVicon`] turns it into
//! [`MocapFrame`]s at its rate, as the real Vicon would: body 0 is the robot (named as in the scenario,
//! "jackal" by default), the humans follow with stable ids and names (`h<id>` unless named), each position with
//! seeded Gaussian noise (ChaCha8 seeded by `mocap.seed`, Box-Muller with `libm`, so the same on every machine),
//! orientation from the heading. A recorded person outside their annotated span is in the frame but flagged
//! not tracked. The lockstep trial and a live lab process can both drive these two unchanged.

use crate::jackal::Jackal;
use crate::movers::{load_eth, Mover, MoverState, ScriptedHuman, TrackError};
use crate::reactive::{Agent, ReactiveHuman, STEP_NS};
use crate::scenario::{MocapConfig, Scenario, MAX_HUMANS};
use nalgebra::Vector2;
use onav_bus::{Body, MocapFrame};
use onav_nav::law::RobotPose;
use onav_nav::observe::quat_of_yaw;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Height of the robot's markers, m.
const ROBOT_MARKER_Z: f64 = 0.3;
/// Height of the humans' hat markers, m.
const HAT_Z: f64 = 1.7;

/// One human of the world.
#[derive(Clone, Debug, PartialEq)]
pub struct SimHuman {
    /// Mocap body id (>= 1).
    pub id: u32,
    /// Mocap body name.
    pub name: String,
    /// How it moves.
    pub mover: Mover,
    /// The pedestrian id of the recorded file, for recorded people.
    pub ped_id: Option<u32>,
}

/// A world that cannot be built from its scenario.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// A recorded file is unreadable or malformed (the message names the file and line).
    #[error(transparent)]
    Track(#[from] TrackError),
    /// A recorded selection does not fit.
    #[error("{field}: {message}")]
    Invalid {
        /// The scenario key at fault.
        field: String,
        /// What is wrong.
        message: String,
    },
}

/// The true state of the lab: the robot and the humans, at time `t_ns`.
#[derive(Clone, Debug, PartialEq)]
pub struct World {
    /// The robot.
    pub jackal: Jackal,
    /// The robot's body name.
    pub robot_name: String,
    /// The humans, in body order.
    pub humans: Vec<SimHuman>,
    t_ns: u64,
    /// The next step of the reactive humans (None: there are none).
    next_step_ns: Option<u64>,
}

impl World {
    /// The world of a scenario at t = 0 (loads the recorded files).
    pub fn from_scenario(scenario: &Scenario) -> Result<World, WorldError> {
        let r = &scenario.robot;
        let pose = RobotPose {
            position: Vector2::new(r.start[0], r.start[1]),
            theta: onav_nav::law::wrap(r.heading_deg.to_radians()),
        };
        let mut used: Vec<u32> = scenario.humans.iter().filter_map(|h| h.id).collect();
        let mut next_id = 1u32;
        let mut fresh_id = |used: &mut Vec<u32>| {
            while used.contains(&next_id) {
                next_id += 1;
            }
            used.push(next_id);
            next_id
        };
        let mut humans = Vec::new();
        for h in &scenario.humans {
            let id = h.id.unwrap_or_else(|| fresh_id(&mut used));
            let mover = match ReactiveHuman::from_config(h) {
                Some(reactive) => Mover::Reactive(reactive),
                None => Mover::Scripted(ScriptedHuman::from_config(h)),
            };
            humans.push(SimHuman {
                id,
                name: h.name.clone().unwrap_or_else(|| format!("h{id}")),
                mover,
                ped_id: None,
            });
        }
        for (i, rec) in scenario.recorded.iter().enumerate() {
            let field = |key: &str| format!("recorded[{i}].{key}");
            let tracks = load_eth(&scenario.resolve_path(&rec.file))?;
            let offset = Vector2::new(rec.offset[0], rec.offset[1]);
            let rotate = rec.rotate_deg.to_radians();
            if let Some(ids) = &rec.ids {
                if let Some(missing) = ids
                    .iter()
                    .find(|id| !tracks.iter().any(|t| t.ped_id == **id))
                {
                    return Err(WorldError::Invalid {
                        field: field("ids"),
                        message: format!("pedestrian {missing} is not in the file"),
                    });
                }
            }
            let mut chosen: Vec<_> = tracks
                .iter()
                .filter(|t| rec.ids.as_ref().is_none_or(|ids| ids.contains(&t.ped_id)))
                .map(|t| t.transformed(rec.start_s, offset, rotate))
                .filter(|t| t.last_t() >= 0.0 && t.first_t() <= scenario.duration_s)
                .collect();
            if let Some(n) = rec.max_people {
                chosen.truncate(n);
            }
            if humans.len() + chosen.len() > MAX_HUMANS {
                return Err(WorldError::Invalid {
                    field: field("max_people"),
                    message: format!(
                        "{} people in the time window with {} more humans; a mocap frame holds at most {MAX_HUMANS}",
                        chosen.len(),
                        humans.len()
                    ),
                });
            }
            for track in chosen {
                let id = fresh_id(&mut used);
                humans.push(SimHuman {
                    id,
                    name: format!("h{id}"),
                    ped_id: Some(track.ped_id),
                    mover: Mover::Recorded(track),
                });
            }
        }
        let reactive = humans.iter().any(|h| matches!(h.mover, Mover::Reactive(_)));
        Ok(World {
            jackal: Jackal::new(pose, r.limits()),
            robot_name: r.name.clone(),
            humans,
            t_ns: 0,
            next_step_ns: reactive.then_some(0),
        })
    }

    /// The world's time, ns.
    pub fn t_ns(&self) -> u64 {
        self.t_ns
    }

    /// The world's time, s.
    pub fn t(&self) -> f64 {
        ns_to_s(self.t_ns)
    }

    /// Advances to `t_ns` (no-op if not later): the robot drives its held command, the humans follow their script,
    /// and the reactive humans take a step at every multiple of [`STEP_NS`] up to `t_ns` (the first at 0).
    pub fn advance_to(&mut self, t_ns: u64) {
        while let Some(step_ns) = self.next_step_ns.filter(|s| *s <= t_ns) {
            self.drive_to(step_ns);
            self.step_reactive();
            self.next_step_ns = Some(step_ns + STEP_NS);
        }
        self.drive_to(t_ns);
    }

    fn drive_to(&mut self, t_ns: u64) {
        if t_ns > self.t_ns {
            self.jackal.advance(ns_to_s(t_ns - self.t_ns));
            self.t_ns = t_ns;
        }
    }

    /// Every agent as it is now (the robot first, then the humans present, in body order, with
    /// their index), for the reactive humans' step.
    fn agents_now(&self) -> Vec<(Option<usize>, Agent)> {
        let t = self.t();
        let h = STEP_NS as f64 * 1e-9;
        let pose = self.jackal.pose;
        let mut out = Vec::with_capacity(self.humans.len() + 1);
        out.push((
            None,
            Agent {
                position: pose.position,
                velocity: nalgebra::Vector2::new(libm::cos(pose.theta), libm::sin(pose.theta))
                    * self.jackal.v,
                robot: true,
                orca: false,
            },
        ));
        for (k, human) in self.humans.iter().enumerate() {
            let (position, velocity, orca) = match &human.mover {
                Mover::Reactive(r) => (
                    r.position_at(t),
                    r.velocity,
                    r.model == crate::reactive::Model::Orca,
                ),
                other => {
                    let now = other.at(t);
                    if !now.present {
                        continue;
                    }
                    let before = other.at(t - h);
                    let velocity = if before.present {
                        (now.position - before.position) / h
                    } else {
                        nalgebra::Vector2::zeros()
                    };
                    (now.position, velocity, false)
                }
            };
            out.push((
                Some(k),
                Agent {
                    position,
                    velocity,
                    robot: false,
                    orca,
                },
            ));
        }
        out
    }

    /// One step of every reactive human, all seeing the same instant.
    fn step_reactive(&mut self) {
        let t = self.t();
        let agents = self.agents_now();
        let mut others = Vec::with_capacity(agents.len());
        for k in 0..self.humans.len() {
            if !matches!(self.humans[k].mover, Mover::Reactive(_)) {
                continue;
            }
            others.clear();
            others.extend(
                agents
                    .iter()
                    .filter(|(i, _)| *i != Some(k))
                    .map(|(_, a)| *a),
            );
            if let Mover::Reactive(r) = &mut self.humans[k].mover {
                r.step(t, &others);
            }
        }
    }

    /// Where human `index` (in body order) is now.
    pub fn human_state(&self, index: usize) -> MoverState {
        self.humans[index].mover.at(self.t())
    }
}

/// Nanoseconds to seconds.
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 / 1e9
}

/// Seconds to whole nanoseconds (rounded).
pub fn s_to_ns(s: f64) -> u64 {
    (s * 1e9).round().max(0.0) as u64
}

/// The virtual Vicon: frames of a [`World`] at its rate, with seeded noise, and, when the
/// `[mocap]` table asks, a tracked hat's gait sway, occlusion dropouts and latency
/// ([`MocapConfig`]).
#[derive(Clone, Debug)]
pub struct VirtualVicon {
    frame_period_ns: u64,
    noise_m: f64,
    heading_noise: f64,
    rng: ChaCha8Rng,
    frame_number: u64,
    template: MocapFrame,
    sway_heading: f64,
    sway_position_m: f64,
    /// Per human: (step frequency Hz, phase rad).
    gait: Vec<(f64, f64)>,
    /// Per human: the true position at the previous frame (for the walking speed).
    last_truth: Vec<Option<Vector2<f64>>>,
    dropout_p: f64,
    dropout_frames: u32,
    dropout_robot: bool,
    /// Per body (robot first): frames of occlusion left.
    occluded_left: Vec<u32>,
    dropout_rng: ChaCha8Rng,
    latency_ns: u64,
    jitter_s: f64,
    latency_rng: ChaCha8Rng,
}

/// A human slower than this (m/s) stands: no gait sway.
const WALKING_SPEED: f64 = 0.2;

/// The ChaCha8 stream of each seeded feature (the noise keeps stream 0).
const SWAY_STREAM: u64 = 1;
const DROPOUT_STREAM: u64 = 2;
const LATENCY_STREAM: u64 = 3;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl VirtualVicon {
    /// A Vicon filming `world` as `mocap` describes (rate, noise, seed).
    pub fn new(mocap: &MocapConfig, world: &World) -> VirtualVicon {
        let mut template = MocapFrame::EMPTY;
        template.push(Body::tracked(
            0,
            &world.robot_name,
            [0.0; 3],
            [1.0, 0.0, 0.0, 0.0],
        ));
        for h in &world.humans {
            template.push(Body::tracked(h.id, &h.name, [0.0; 3], [1.0, 0.0, 0.0, 0.0]));
        }
        let mut sway_rng = stream(mocap.seed, SWAY_STREAM);
        let gait = world
            .humans
            .iter()
            .map(|_| {
                let df: f64 = sway_rng.gen_range(-0.1..=0.1);
                let phase: f64 = sway_rng.gen_range(0.0..core::f64::consts::TAU);
                (mocap.step_hz + df, phase)
            })
            .collect();
        VirtualVicon {
            frame_period_ns: s_to_ns(1.0 / mocap.rate_hz).max(1),
            noise_m: mocap.noise_m,
            heading_noise: mocap.heading_noise_deg.to_radians(),
            rng: ChaCha8Rng::seed_from_u64(mocap.seed),
            frame_number: 0,
            template,
            sway_heading: mocap.sway_heading_deg.to_radians(),
            sway_position_m: mocap.sway_position_m,
            gait,
            last_truth: vec![None; world.humans.len()],
            dropout_p: mocap.dropout_per_s / mocap.rate_hz,
            dropout_frames: mocap.dropout_frames,
            dropout_robot: mocap.dropout_robot,
            occluded_left: vec![0; world.humans.len() + 1],
            dropout_rng: stream(mocap.seed, DROPOUT_STREAM),
            latency_ns: s_to_ns(mocap.latency_s),
            jitter_s: mocap.latency_jitter_s,
            latency_rng: stream(mocap.seed, LATENCY_STREAM),
        }
    }

    /// How late the frame just filmed is delivered, ns: `latency_s` plus a seeded uniform share of
    /// `latency_jitter_s` (0 with neither). Call once per frame.
    pub fn delay_ns(&mut self) -> u64 {
        if self.jitter_s > 0.0 {
            let extra: f64 = self.latency_rng.gen_range(0.0..=self.jitter_s);
            self.latency_ns + s_to_ns(extra)
        } else {
            self.latency_ns
        }
    }

    /// Whether body `k` (0 the robot) is occluded in this frame (draws for every body every frame
    /// while dropouts are on, so one body's occlusion never shifts another's).
    fn occluded(&mut self, k: usize) -> bool {
        if self.dropout_p <= 0.0 {
            return false;
        }
        let draw: f64 = self.dropout_rng.gen();
        let left = &mut self.occluded_left[k];
        if *left == 0 && draw < self.dropout_p {
            *left = self.dropout_frames;
        }
        if *left > 0 {
            *left -= 1;
            k > 0 || self.dropout_robot
        } else {
            false
        }
    }

    /// The time between frames, ns.
    pub fn frame_period_ns(&self) -> u64 {
        self.frame_period_ns
    }

    /// When the next frame is due, ns.
    pub fn next_frame_ns(&self) -> u64 {
        self.frame_number * self.frame_period_ns
    }

    /// Two independent standard normal numbers (Box-Muller, `libm`).
    fn normal_pair(&mut self) -> (f64, f64) {
        let u1: f64 = 1.0 - self.rng.gen::<f64>(); // (0, 1]
        let u2: f64 = self.rng.gen::<f64>();
        let r = libm::sqrt(-2.0 * libm::log(u1));
        let a = 2.0 * core::f64::consts::PI * u2;
        (r * libm::cos(a), r * libm::sin(a))
    }

    fn measure(&mut self, position: Vector2<f64>, z: f64, heading: f64) -> ([f64; 3], [f64; 4]) {
        let (nx, ny) = self.normal_pair();
        let (nz, nh) = self.normal_pair();
        let pos = [
            position.x + self.noise_m * nx,
            position.y + self.noise_m * ny,
            z + self.noise_m * nz,
        ];
        (pos, quat_of_yaw(heading + self.heading_noise * nh))
    }

    /// Films the world now: one frame (frame number and source time advance; bus stamps are left 0).
    pub fn capture(&mut self, world: &World) -> MocapFrame {
        let mut frame = self.template;
        frame.seq = self.frame_number;
        frame.frame_number = self.frame_number;
        frame.source_time_ns = world.t_ns();
        let pose = world.jackal.pose;
        let (pos, quat) = self.measure(pose.position, ROBOT_MARKER_Z, pose.theta);
        frame.bodies[0].pos = pos;
        frame.bodies[0].quat = quat;
        if self.occluded(0) {
            frame.bodies[0].flags = Body::OCCLUDED;
        }
        let t = world.t();
        let dt_frame = self.frame_period_ns as f64 * 1e-9;
        for i in 0..world.humans.len() {
            let s = world.human_state(i);
            // The hat sways while its wearer walks.
            let walking = s.present
                && self.last_truth[i]
                    .is_some_and(|p| (s.position - p).norm() > WALKING_SPEED * dt_frame);
            self.last_truth[i] = s.present.then_some(s.position);
            let (mut position, mut heading) = (s.position, s.heading);
            if walking && (self.sway_heading > 0.0 || self.sway_position_m > 0.0) {
                let (f, phase) = self.gait[i];
                let step = core::f64::consts::TAU * f * t + phase;
                heading += self.sway_heading * libm::sin(step);
                let side = libm::sin(0.5 * step) * self.sway_position_m;
                position += Vector2::new(-libm::sin(s.heading), libm::cos(s.heading)) * side;
            }
            // Noise is drawn for every body of every frame, so presence never shifts the others' noise.
            let (pos, quat) = self.measure(position, HAT_Z, heading);
            let hidden = self.occluded(i + 1);
            let body = &mut frame.bodies[i + 1];
            if s.present && !hidden {
                body.pos = pos;
                body.quat = quat;
                body.flags = Body::TRACKED;
            } else {
                body.pos = [0.0; 3];
                body.quat = [1.0, 0.0, 0.0, 0.0];
                body.flags = Body::OCCLUDED;
            }
        }
        self.frame_number += 1;
        frame
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use onav_nav::observe::{yaw_of, Observer, NO_HUMANS};
    use std::path::Path;

    fn head_on(noise: f64, seed: u64) -> Scenario {
        let text = format!(
            "name = \"t\"\nperiod_s = 0.01\nduration_s = 10\n[robot]\nstart = [0.0, 0.0]\nheading_deg = 90\n\
             goal = [0.0, 6.1]\n[mocap]\nnoise_m = {noise}\nseed = {seed}\n[[human]]\nstart = [0.0, 6.1]\n\
             goal = [0.0, -1.0]\nspeed = 1.09\n[[human]]\nid = 1\nstart = [3.0, 3.0]\ngoal = [3.0, 0.0]\nspeed = 1\n"
        );
        Scenario::from_toml_str(&text, Path::new(".")).expect("scenario")
    }

    #[test]
    fn frames_name_the_robot_first_and_humans_with_stable_ids() {
        let s = head_on(0.0, 1);
        let world = World::from_scenario(&s).expect("world");
        let mut vicon = VirtualVicon::new(&s.mocap, &world);
        let frame = vicon.capture(&world);
        assert_eq!(frame.body_count, 3);
        assert_eq!(frame.bodies[0].name(), "jackal");
        assert_eq!((frame.bodies[1].id, frame.bodies[1].name()), (2, "h2"));
        assert_eq!((frame.bodies[2].id, frame.bodies[2].name()), (1, "h1"));
        assert_eq!(frame.bodies[1].pos, [0.0, 6.1, HAT_Z]);
        assert!((yaw_of(&frame.bodies[1].quat) + core::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let mut buf = NO_HUMANS;
        let (robot, humans) = Observer::new("jackal", None)
            .observe(&frame, &mut buf)
            .expect("robot");
        assert_eq!(robot.position, Vector2::zeros());
        assert_eq!(humans.len(), 2);
        assert_eq!(vicon.next_frame_ns(), 10_000_000);
    }

    #[test]
    fn a_tracked_hat_sways_drops_out_and_arrives_late_as_configured() {
        let mut s = head_on(0.0, 3);
        s.mocap.sway_heading_deg = 3.0;
        s.mocap.sway_position_m = 0.03;
        s.mocap.dropout_per_s = 2.0;
        s.mocap.dropout_frames = 4;
        s.mocap.latency_s = 0.02;
        s.mocap.latency_jitter_s = 0.01;
        let mut world = World::from_scenario(&s).expect("world");
        let mut vicon = VirtualVicon::new(&s.mocap, &world);
        let (mut max_dh, mut max_dx, mut occluded, mut runs) = (0.0f64, 0.0f64, 0, 0);
        let mut was_occluded = false;
        for n in 0..1000u64 {
            world.advance_to(n * 10_000_000);
            let frame = vicon.capture(&world);
            let delay = vicon.delay_ns();
            assert!((20_000_000..=30_000_000).contains(&delay), "{delay}");
            assert_eq!(
                frame.bodies[0].flags,
                Body::TRACKED,
                "the robot is not occluded"
            );
            let truth = world.human_state(0);
            let body = &frame.bodies[1];
            let hidden = body.flags & Body::TRACKED == 0;
            if hidden {
                occluded += 1;
                if !was_occluded {
                    runs += 1;
                }
            } else if truth.position.y > -0.9 {
                // Walking (until the goal at y = -1): heading and sideways position sway.
                max_dh = max_dh.max((yaw_of(&body.quat) - truth.heading).abs());
                max_dx = max_dx.max((body.pos[0] - truth.position.x).abs());
            }
            was_occluded = hidden;
        }
        assert!(
            (max_dh.to_degrees() - 3.0).abs() < 0.3,
            "{}",
            max_dh.to_degrees()
        );
        assert!((max_dx - 0.03).abs() < 0.005, "{max_dx}");
        // About 2 a second for 10 s, 4 frames each.
        assert!((8..=40).contains(&runs), "{runs}");
        assert_eq!(occluded % 4, 0, "whole runs of 4 frames: {occluded}");
        // Off by default: the same frames as before the options existed.
        let plain = head_on(0.0005, 3);
        let world = World::from_scenario(&plain).expect("world");
        let mut vicon = VirtualVicon::new(&plain.mocap, &world);
        assert_eq!(vicon.delay_ns(), 0);
        assert!(vicon.capture(&world).bodies()[1..]
            .iter()
            .all(|b| b.flags == Body::TRACKED));
    }

    #[test]
    fn noise_has_the_configured_spread_and_repeats_with_the_seed() {
        let s = head_on(0.0005, 7);
        let world = World::from_scenario(&s).expect("world");
        let mut a = VirtualVicon::new(&s.mocap, &world);
        let mut b = VirtualVicon::new(&s.mocap, &world);
        let (mut sum, mut sum2, n) = (0.0, 0.0, 4000);
        for _ in 0..n {
            let fa = a.capture(&world);
            let fb = b.capture(&world);
            assert_eq!(fa, fb);
            let dx = fa.bodies[0].pos[0];
            sum += dx;
            sum2 += dx * dx;
        }
        let mean = sum / n as f64;
        let std = (sum2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 5e-5, "mean {mean}");
        assert!((std - 0.0005).abs() < 5e-5, "std {std}");
        let other = head_on(0.0005, 8);
        let mut c = VirtualVicon::new(&other.mocap, &world);
        assert_ne!(
            c.capture(&world).bodies[0].pos,
            VirtualVicon::new(&s.mocap, &world).capture(&world).bodies[0].pos
        );
    }
}
