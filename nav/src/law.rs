//! The opinion-navigation law of the paper (section II), pure: no clock, no IO, no allocation.
//!
//! One function per equation, each with its equation:
//! - geometry of a human seen from the robot: [`human_geometry`] (chi, eta_h, kappa, bearing);
//! - focal human: [`select_focal`] (minimises chi / kappa among the candidates);
//! - opinion: [`opinion_rate`], dz/dt = -d z + u tanh(alpha z + gamma tan(eta_h) + b);
//! - attention: [`hill_attention`] and [`first_order_drive`] / [`attention_rate`];
//! - heading: [`turn_rate`], omega = k sin(beta tanh(z) + phi);
//! - the platform's limits: [`limit_command`];
//! - arrival: [`has_arrived`];
//! - the whole tick: [`step`], RK4 on (z, u) with the period as the step and the inputs held.
//!
//! Every transcendental function is the pure-Rust `libm` one, so the same inputs give the same bits on every
//! machine (glibc's last bits differ between versions and architectures).
//!
//! Conventions (docs/law.md): lab frame x, y in metres, headings counter-clockwise from +x,
//! [`wrap`] into (-pi, pi]. eta_h > 0 means the human heads to the robot's right, so the proxy opinion
//! tan(eta_h) > 0 pushes z > 0 and the robot passes on the left.
//!
//! Arrival rule: the robot has arrived when it is within `goal_radius_m` of the goal, or when it crosses the
//! goal line (the line through the goal perpendicular to the start-to-goal direction) within
//! `goal_line_half_width_m` of the goal. Arrival latches: the command is zero from then on. With constant
//! speed the law would otherwise orbit a goal closer than V_r / k.
//!
//! ```
//! use nalgebra::Vector2;
//! use onav_nav::law::{step, Human, LawState, Observation, RobotPose};
//! use onav_nav::params::NavParams;
//! let params = NavParams::deadlock();
//! let state = LawState::new(Vector2::new(0.0, 0.0));
//! let humans = [Human { id: 1, position: Vector2::new(0.0, 6.1), heading: -core::f64::consts::FRAC_PI_2 }];
//! let obs = Observation {
//!     robot: RobotPose { position: Vector2::new(0.0, 0.0), theta: core::f64::consts::FRAC_PI_2 },
//!     goal: Vector2::new(0.0, 6.1),
//!     humans: &humans,
//! };
//! let out = step(&state, &obs, &params, 0.01);
//! assert_eq!(out.nav.focal_id, 1);
//! assert!(out.state.u > 0.0);
//! ```

use crate::params::{Attention, NavParams, PlatformLimits};
use core::f64::consts::PI;
use nalgebra::Vector2;
use onav_bus::{DriveMode, NO_FOCAL};

/// Wraps an angle into (-pi, pi].
pub fn wrap(angle: f64) -> f64 {
    let two_pi = 2.0 * PI;
    // The common cases without a call to fmod; fmod (exact, so the same bits everywhere) for the rest.
    let mut a = if angle.abs() <= 3.0 * PI {
        angle
    } else {
        angle % two_pi
    };
    if a <= -PI {
        a += two_pi;
    } else if a > PI {
        a -= two_pi;
    }
    if a <= -PI {
        a += two_pi;
    } else if a > PI {
        a -= two_pi;
    }
    a
}

/// The robot's planar pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotPose {
    /// Position x_r, m.
    pub position: Vector2<f64>,
    /// Heading theta_r, rad, counter-clockwise from +x.
    pub theta: f64,
}

/// One human mover as observed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Human {
    /// The body id (reported as the focal id).
    pub id: i64,
    /// Position x_h, m.
    pub position: Vector2<f64>,
    /// Heading theta_h, rad (from the orientation, or from the velocity).
    pub heading: f64,
}

/// Everything the law sees at one tick.
#[derive(Clone, Copy, Debug)]
pub struct Observation<'a> {
    /// The robot's pose.
    pub robot: RobotPose,
    /// The goal x_g.
    pub goal: Vector2<f64>,
    /// The humans in view of the mocap (not yet filtered).
    pub humans: &'a [Human],
}

/// The law's state between ticks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawState {
    /// Opinion z (> 0: pass left).
    pub z: f64,
    /// Attention u.
    pub u: f64,
    /// The last commanded forward speed (for the acceleration limit).
    pub v: f64,
    /// The last commanded turn rate (for the acceleration limit).
    pub omega: f64,
    /// Where the trial started (defines the goal line).
    pub start: Vector2<f64>,
    /// The goal was reached (latched).
    pub arrived: bool,
}

impl LawState {
    /// The state at the start of a trial: neutral opinion, no attention, at rest.
    pub fn new(start: Vector2<f64>) -> LawState {
        LawState {
            z: 0.0,
            u: 0.0,
            v: 0.0,
            omega: 0.0,
            start,
            arrived: false,
        }
    }
}

/// A velocity command with its mode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Forward speed, m/s.
    pub v: f64,
    /// Turn rate, rad/s.
    pub omega: f64,
    /// Run, or Arrived (zero).
    pub mode: DriveMode,
}

/// What the law used and produced at one tick, for NavState.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavReport {
    /// Opinion after the step.
    pub z: f64,
    /// Attention after the step.
    pub u: f64,
    /// The focal human's id, or [`NO_FOCAL`].
    pub focal_id: i64,
    /// eta_h of the focal human (unclamped), rad; 0 with none.
    pub eta_h: f64,
    /// chi of the focal human, m; 0 with none.
    pub chi: f64,
    /// kappa of the focal human; 0 with none.
    pub kappa: f64,
    /// Bearing to the goal relative to the heading, rad.
    pub phi: f64,
    /// How many humans were candidates.
    pub candidates: u32,
}

/// The result of one [`step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// The state for the next tick.
    pub state: LawState,
    /// The command, within the platform's limits.
    pub command: Command,
    /// What the law used.
    pub nav: NavReport,
}

/// A human as seen from the robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HumanGeometry {
    /// chi = |x_r - x_h|, m.
    pub chi: f64,
    /// eta_h = wrap(theta_h - atan2(y_r - y_h, x_r - x_h)): the human's heading relative to the human-to-robot line.
    pub eta_h: f64,
    /// kappa = cos(eta_h).
    pub kappa: f64,
    /// Bearing of the human from the robot's heading: wrap(atan2(y_h - y_r, x_h - x_r) - theta_r).
    pub bearing: f64,
}

/// chi, eta_h, kappa and the bearing of one human (paper section II-B).
pub fn human_geometry(robot: &RobotPose, human: &Human) -> HumanGeometry {
    let to_robot = robot.position - human.position;
    let chi = (to_robot.x * to_robot.x + to_robot.y * to_robot.y).sqrt();
    let eta_h = wrap(human.heading - libm::atan2(to_robot.y, to_robot.x));
    let kappa = libm::cos(eta_h);
    let bearing = wrap(libm::atan2(-to_robot.y, -to_robot.x) - robot.theta);
    HumanGeometry {
        chi,
        eta_h,
        kappa,
        bearing,
    }
}

/// A candidate: kappa > 0 (approaching), chi <= range, bearing inside (-fov_half, fov_half) (any
/// bearing when fov_half is pi: no field of view).
pub fn is_candidate(g: &HumanGeometry, params: &NavParams) -> bool {
    g.kappa > 0.0
        && g.chi <= params.range_m
        && (params.fov_half >= PI || g.bearing.abs() < params.fov_half)
}

/// The focal human: the candidate minimising chi / kappa (the first on ties), and how many candidates there were.
///
/// The same test as [`is_candidate`] on every human, done without trigonometry per human: with h the human's
/// heading direction, l = x_r - x_h and r the robot's heading direction, kappa = (h . l) / chi, so kappa > 0 iff
/// h . l > 0, chi / kappa = chi² / (h . l), and abs(bearing) < fov_half iff -(r . l) > chi cos(fov_half). Only
/// the focal human's angles are computed. A human exactly at the robot's position is no candidate.
pub fn select_focal(
    robot: &RobotPose,
    humans: &[Human],
    params: &NavParams,
) -> (Option<(Human, HumanGeometry)>, u32) {
    let (r_sin, r_cos) = libm::sincos(robot.theta);
    let cos_fov = libm::cos(params.fov_half);
    let any_bearing = params.fov_half >= PI;
    let range_sq = params.range_m * params.range_m;
    let mut best: Option<(usize, f64)> = None;
    let mut candidates = 0u32;
    for (i, human) in humans.iter().enumerate() {
        let l = robot.position - human.position;
        let chi_sq = l.x * l.x + l.y * l.y;
        if chi_sq > range_sq || chi_sq == 0.0 {
            continue;
        }
        let (h_sin, h_cos) = libm::sincos(human.heading);
        let approach = h_cos * l.x + h_sin * l.y; // chi * kappa
        if approach <= 0.0 {
            continue;
        }
        let ahead = -(r_cos * l.x + r_sin * l.y); // chi * cos(bearing)
        if !any_bearing && ahead <= chi_sq.sqrt() * cos_fov {
            continue;
        }
        candidates += 1;
        let score = chi_sq / approach; // chi / kappa
        if best.is_none_or(|(_, s)| score < s) {
            best = Some((i, score));
        }
    }
    (
        best.map(|(i, _)| (humans[i], human_geometry(robot, &humans[i]))),
        candidates,
    )
}

/// The proxy opinion of the human, z_h = tan(eta_h), with abs(eta_h) clamped to eta_max so it stays bounded.
pub fn proxy_opinion(eta_h: f64, eta_max: f64) -> f64 {
    libm::tan(eta_h.clamp(-eta_max, eta_max))
}

/// Opinion dynamics: dz/dt = -d z + u tanh(alpha z + gamma z_h + b).
pub fn opinion_rate(z: f64, u: f64, z_h: f64, params: &NavParams) -> f64 {
    -params.d * z + u * libm::tanh(params.alpha * z + params.gamma * z_h + params.bias)
}

/// Hill attention (tau_u -> 0): u = u_lo + (u_hi - u_lo) (R kappa)^n / ((R kappa)^n + chi^n).
pub fn hill_attention(kappa: f64, chi: f64, u_lo: f64, u_hi: f64, r: f64, n: f64) -> f64 {
    let rk = libm::pow(r * kappa, n);
    let cn = libm::pow(chi, n);
    let denom = rk + cn;
    if denom > 0.0 {
        u_lo + (u_hi - u_lo) * rk / denom
    } else {
        u_lo
    }
}

/// The drive of first-order attention: g = exp(min(kappa (R - chi), e_max)).
pub fn first_order_drive(kappa: f64, chi: f64, r: f64, e_max: f64) -> f64 {
    libm::exp((kappa * (r - chi)).min(e_max))
}

/// First-order attention dynamics: du/dt = (-u + g) / tau_u.
pub fn attention_rate(u: f64, g: f64, tau_u: f64) -> f64 {
    (-u + g) / tau_u
}

/// Heading law: omega = k sin(beta tanh(z) + phi).
pub fn turn_rate(z: f64, phi: f64, params: &NavParams) -> f64 {
    params.k * libm::sin(params.beta * libm::tanh(z) + phi)
}

/// Bearing to the goal relative to the heading: phi = wrap(atan2(y_g - y_r, x_g - x_r) - theta_r).
pub fn goal_bearing(robot: &RobotPose, goal: &Vector2<f64>) -> f64 {
    let to_goal = goal - robot.position;
    wrap(libm::atan2(to_goal.y, to_goal.x) - robot.theta)
}

/// Clamps a desired command to the platform's speed limits, then its change since the previous command to the
/// acceleration limits over one period.
pub fn limit_command(
    v: f64,
    omega: f64,
    prev_v: f64,
    prev_omega: f64,
    limits: &PlatformLimits,
    dt: f64,
) -> (f64, f64) {
    let v = v.clamp(-limits.v_max, limits.v_max);
    let omega = omega.clamp(-limits.omega_max, limits.omega_max);
    let dv = limits.accel_max * dt;
    let dw = limits.angular_accel_max * dt;
    (
        prev_v + (v - prev_v).clamp(-dv, dv),
        prev_omega + (omega - prev_omega).clamp(-dw, dw),
    )
}

/// The arrival rule (see the module docs).
pub fn has_arrived(
    position: &Vector2<f64>,
    start: &Vector2<f64>,
    goal: &Vector2<f64>,
    params: &NavParams,
) -> bool {
    let offset = position - goal;
    if (offset.x * offset.x + offset.y * offset.y).sqrt() <= params.goal_radius_m {
        return true;
    }
    let course = goal - start;
    let len = (course.x * course.x + course.y * course.y).sqrt();
    if len <= 0.0 {
        return false;
    }
    let along = (offset.x * course.x + offset.y * course.y) / len;
    let lateral = (offset.x * course.y - offset.y * course.x).abs() / len;
    along >= 0.0 && lateral <= params.goal_line_half_width_m
}

/// One classical RK4 step of dx/dt = f(x) with step h (the inputs held over the step).
fn rk4<const N: usize>(x: [f64; N], h: f64, f: impl Fn([f64; N]) -> [f64; N]) -> [f64; N] {
    let add = |a: [f64; N], b: [f64; N], s: f64| -> [f64; N] {
        let mut out = a;
        for i in 0..N {
            out[i] = a[i] + s * b[i];
        }
        out
    };
    let k1 = f(x);
    let k2 = f(add(x, k1, h / 2.0));
    let k3 = f(add(x, k2, h / 2.0));
    let k4 = f(add(x, k3, h));
    let mut out = x;
    for i in 0..N {
        out[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

/// One tick of the law with period `dt` (s): focal human, opinion and attention by RK4 over the period with the
/// observation held, heading command from the new opinion, the platform's limits, and the arrival rule.
///
/// With no candidate human, z = u = 0 (reset) and the robot goes to its goal. After arrival the command is zero
/// and the mode is [`DriveMode::Arrived`]; zeros bypass the acceleration limit (a stop is always allowed).
pub fn step(state: &LawState, obs: &Observation<'_>, params: &NavParams, dt: f64) -> StepOutput {
    let phi = goal_bearing(&obs.robot, &obs.goal);
    let arrived =
        state.arrived || has_arrived(&obs.robot.position, &state.start, &obs.goal, params);
    let (focal, candidates) = select_focal(&obs.robot, obs.humans, params);

    let (z, u, report_focal) = match focal {
        None if params.reset_without_focal => (0.0, 0.0, None),
        None => {
            let (z, u) = match params.attention {
                Attention::Hill { u_lo, .. } => {
                    let [z] = rk4([state.z], dt, |[z]| [opinion_rate(z, u_lo, 0.0, params)]);
                    (z, u_lo)
                }
                Attention::FirstOrder { tau_u, .. } => {
                    let [z, u] = rk4([state.z, state.u], dt, |[z, u]| {
                        [
                            opinion_rate(z, u, 0.0, params),
                            attention_rate(u, 0.0, tau_u),
                        ]
                    });
                    (z, u)
                }
            };
            (z, u, None)
        }
        Some((human, g)) => {
            let z_h = proxy_opinion(g.eta_h, params.eta_max);
            let (z, u) = match params.attention {
                Attention::Hill { u_lo, u_hi, r, n } => {
                    let u = hill_attention(g.kappa, g.chi, u_lo, u_hi, r, n);
                    let [z] = rk4([state.z], dt, |[z]| [opinion_rate(z, u, z_h, params)]);
                    (z, u)
                }
                Attention::FirstOrder { tau_u, r, e_max } => {
                    let drive = first_order_drive(g.kappa, g.chi, r, e_max);
                    let [z, u] = rk4([state.z, state.u], dt, |[z, u]| {
                        [
                            opinion_rate(z, u, z_h, params),
                            attention_rate(u, drive, tau_u),
                        ]
                    });
                    (z, u)
                }
            };
            (z, u, Some((human.id, g)))
        }
    };

    let (v, omega, mode) = if arrived {
        (0.0, 0.0, DriveMode::Arrived)
    } else {
        let (v, omega) = limit_command(
            params.speed,
            turn_rate(z, phi, params),
            state.v,
            state.omega,
            &params.limits,
            dt,
        );
        (v, omega, DriveMode::Run)
    };

    let (focal_id, eta_h, chi, kappa) = match report_focal {
        Some((id, g)) => (id, g.eta_h, g.chi, g.kappa),
        None => (NO_FOCAL, 0.0, 0.0, 0.0),
    };
    StepOutput {
        state: LawState {
            z,
            u,
            v,
            omega,
            start: state.start,
            arrived,
        },
        command: Command { v, omega, mode },
        nav: NavReport {
            z,
            u,
            focal_id,
            eta_h,
            chi,
            kappa,
            phi,
            candidates,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn robot_at(x: f64, y: f64, theta: f64) -> RobotPose {
        RobotPose {
            position: Vector2::new(x, y),
            theta,
        }
    }

    fn human(id: i64, x: f64, y: f64, heading: f64) -> Human {
        Human {
            id,
            position: Vector2::new(x, y),
            heading,
        }
    }

    #[test]
    fn wrap_maps_into_half_open_interval() {
        assert_eq!(wrap(PI), PI);
        assert_eq!(wrap(-PI), PI);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(0.5 - 4.0 * PI) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn human_heading_to_the_robots_right_has_positive_eta_and_pushes_the_robot_left() {
        // Robot at the origin facing +y; the human ahead walks down, drifting towards +x (the robot's right).
        let robot = robot_at(0.0, 0.0, FRAC_PI_2);
        let h = human(7, 0.0, 5.0, -FRAC_PI_2 + 0.2);
        let g = human_geometry(&robot, &h);
        assert!(g.eta_h > 0.0, "eta_h = {}", g.eta_h);
        assert!((g.eta_h - 0.2).abs() < 1e-12);
        assert!((g.chi - 5.0).abs() < 1e-12);
        let params = NavParams::deadlock();
        let mut state = LawState::new(robot.position);
        let humans = [h];
        let obs = Observation {
            robot,
            goal: Vector2::new(0.0, 6.1),
            humans: &humans,
        };
        for _ in 0..100 {
            state = step(&state, &obs, &params, 0.01).state;
        }
        assert!(state.z > 0.1, "z = {}", state.z);
        let out = step(&state, &obs, &params, 0.01);
        assert!(out.command.omega > 0.0, "turns left (counter-clockwise)");
    }

    #[test]
    fn focal_is_the_candidate_with_least_chi_over_kappa() {
        let robot = robot_at(0.0, 0.0, FRAC_PI_2);
        let params = NavParams::two_human(); // +-60 degrees, 20 m
        let humans = [
            human(1, 0.0, 8.0, -FRAC_PI_2), // ahead, approaching: chi/kappa = 8
            human(2, 0.5, 4.0, -FRAC_PI_2 + 1.2), // nearer but oblique: kappa small
            human(3, 0.0, 3.0, FRAC_PI_2),  // walking away: kappa < 0
            human(4, 0.0, -2.0, FRAC_PI_2), // behind the robot: out of view
            human(5, 0.0, 25.0, -FRAC_PI_2), // out of range
        ];
        let (focal, candidates) = select_focal(&robot, &humans, &params);
        let (h, g) = focal.expect("a focal human");
        assert_eq!(candidates, 2);
        assert_eq!(h.id, 1, "chi/kappa of 2 = {}", {
            let g2 = human_geometry(&robot, &humans[1]);
            g2.chi / g2.kappa
        });
        assert!((g.kappa - 1.0).abs() < 1e-12);
    }

    #[test]
    fn no_candidate_resets_opinion_and_attention_and_goes_to_goal() {
        let params = NavParams::two_human();
        let robot = robot_at(0.0, 0.0, 0.0);
        let state = LawState {
            z: 2.0,
            u: 3.0,
            ..LawState::new(robot.position)
        };
        let obs = Observation {
            robot,
            goal: Vector2::new(0.0, 5.0),
            humans: &[],
        };
        let out = step(&state, &obs, &params, 0.01);
        assert_eq!((out.state.z, out.state.u), (0.0, 0.0));
        assert_eq!(out.nav.focal_id, NO_FOCAL);
        assert!((out.nav.phi - FRAC_PI_2).abs() < 1e-12);
        assert!(out.command.omega > 0.0);
    }

    #[test]
    fn without_the_reset_opinion_and_attention_decay_with_no_human() {
        let params = NavParams::deadlock();
        assert!(!params.reset_without_focal);
        let robot = robot_at(0.0, 0.0, 0.0);
        let state = LawState {
            z: 2.0,
            u: 30.0,
            ..LawState::new(robot.position)
        };
        let obs = Observation {
            robot,
            goal: Vector2::new(0.0, 5.0),
            humans: &[],
        };
        let out = step(&state, &obs, &params, 0.01);
        assert_eq!(out.nav.focal_id, NO_FOCAL);
        // tau_u du/dt = -u with tau_u = 1: u decays by exp(-0.01).
        assert!((out.state.u - 30.0 * libm::exp(-0.01)).abs() < 1e-9);
        // dz/dt = -d z + u tanh(alpha z) > 0 here (u alpha > d): the opinion holds its side.
        assert!(out.state.z > 2.0);
    }

    #[test]
    fn no_field_of_view_sees_a_human_beside_the_robot() {
        // A human abreast of the robot (bearing 90 degrees), still approaching.
        let robot = robot_at(0.0, 0.0, FRAC_PI_2);
        let humans = [human(1, -1.0, 0.5, -0.3)];
        let (focal, _) = select_focal(&robot, &humans, &NavParams::deadlock());
        assert!(focal.is_some(), "deadlock preset: no field of view");
        let g = human_geometry(&robot, &humans[0]);
        assert!(is_candidate(&g, &NavParams::deadlock()));
        let (focal, _) = select_focal(&robot, &humans, &NavParams::two_human());
        assert!(focal.is_none(), "two-human preset: +-60 degrees");
        assert!(!is_candidate(&g, &NavParams::two_human()));
    }

    #[test]
    fn commands_respect_the_platform_limits() {
        let mut params = NavParams::deadlock();
        params.k = 100.0;
        let robot = robot_at(0.0, 0.0, 0.0);
        let obs = Observation {
            robot,
            goal: Vector2::new(0.0, 5.0),
            humans: &[],
        };
        let mut state = LawState::new(robot.position);
        let first = step(&state, &obs, &params, 0.01);
        assert!(
            (first.command.v - 0.2).abs() < 1e-12,
            "accel limit 20 m/s² over 10 ms"
        );
        assert!(
            (first.command.omega - 0.25).abs() < 1e-12,
            "angular accel limit 25 rad/s² over 10 ms"
        );
        for _ in 0..100 {
            state = step(&state, &obs, &params, 0.01).state;
        }
        assert_eq!(state.omega, params.limits.omega_max);
        assert_eq!(state.v, params.speed);
    }

    #[test]
    fn arrival_within_radius_or_across_the_goal_line_latches_zero() {
        let params = NavParams::deadlock();
        let start = Vector2::new(0.0, 0.0);
        let goal = Vector2::new(0.0, 6.1);
        assert!(has_arrived(&Vector2::new(0.1, 6.0), &start, &goal, &params));
        assert!(has_arrived(
            &Vector2::new(0.8, 6.15),
            &start,
            &goal,
            &params
        ));
        assert!(!has_arrived(
            &Vector2::new(0.8, 6.0),
            &start,
            &goal,
            &params
        ));
        assert!(!has_arrived(
            &Vector2::new(3.0, 6.5),
            &start,
            &goal,
            &params
        ));
        let robot = robot_at(0.0, 6.0, FRAC_PI_2);
        let obs = Observation {
            robot,
            goal,
            humans: &[],
        };
        let out = step(&LawState::new(start), &obs, &params, 0.01);
        assert_eq!(
            out.command,
            Command {
                v: 0.0,
                omega: 0.0,
                mode: DriveMode::Arrived
            }
        );
        let far = Observation {
            robot: robot_at(0.0, 0.0, 0.0),
            ..obs
        };
        assert_eq!(
            step(&out.state, &far, &params, 0.01).command.mode,
            DriveMode::Arrived
        );
    }

    #[test]
    fn hill_attention_rises_from_floor_to_ceiling() {
        assert!((hill_attention(1.0, 1000.0, 0.0, 1.5, 7.0, 7.0)).abs() < 1e-9);
        assert!((hill_attention(1.0, 7.0, 0.0, 1.5, 7.0, 7.0) - 0.75).abs() < 1e-12);
        assert!((hill_attention(1.0, 0.0, 0.0, 1.5, 7.0, 7.0) - 1.5).abs() < 1e-12);
    }

    #[test]
    fn first_order_drive_is_clipped() {
        assert_eq!(first_order_drive(1.0, 11.0, 11.0, 10.0), 1.0);
        assert_eq!(first_order_drive(1.0, 0.0, 11.0, 10.0), libm::exp(10.0));
        // The deadlock preset's guard never binds: exp(kappa R) at chi = 0.
        let e_max = crate::params::E_MAX_NONE;
        assert_eq!(first_order_drive(1.0, 0.0, 11.0, e_max), libm::exp(11.0));
    }

    #[test]
    fn rk4_matches_the_exact_solution_of_first_order_attention() {
        // du/dt = (g - u) / tau with g held: u(t) = g + (u0 - g) exp(-t / tau).
        let (g, tau, h) = (3.0, 1.0, 0.01);
        let [u] = rk4([0.0], h, |[u]| [attention_rate(u, g, tau)]);
        let exact = g * (1.0 - libm::exp(-h / tau));
        assert!(
            (u - exact).abs() < 1e-10,
            "fifth-order local error: {}",
            (u - exact).abs()
        );
    }

    #[test]
    fn step_is_bit_for_bit_repeatable() {
        let params = NavParams::two_human();
        let humans = [human(1, 0.3, 5.0, -1.5), human(2, -1.0, 4.0, -1.2)];
        let obs = Observation {
            robot: robot_at(0.01, 0.02, 1.5),
            goal: Vector2::new(0.0, 6.0),
            humans: &humans,
        };
        let a = step(&LawState::new(Vector2::zeros()), &obs, &params, 0.001);
        let b = step(&LawState::new(Vector2::zeros()), &obs, &params, 0.001);
        assert_eq!(a.state.z.to_bits(), b.state.z.to_bits());
        assert_eq!(a.command.omega.to_bits(), b.command.omega.to_bits());
    }

    /// A tiny lockstep world for the symmetry tests: a unicycle robot and a human walking straight down.
    fn head_on_max_opinion(noise_m: f64) -> f64 {
        let params = NavParams::deadlock();
        let dt = 0.01;
        let goal = Vector2::new(0.0, 6.1);
        let mut robot = robot_at(0.0, 0.0, FRAC_PI_2);
        let mut state = LawState::new(robot.position);
        let mut lcg: u64 = 12345;
        let mut noise = || {
            // Deterministic uniform noise in [-noise_m, noise_m].
            lcg = lcg
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((lcg >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * noise_m
        };
        let mut max_z: f64 = 0.0;
        for i in 0..600 {
            let t = i as f64 * dt;
            let hy = 6.1 - 1.09 * t;
            let humans = [human(1, noise(), hy + noise(), -FRAC_PI_2)];
            let obs = Observation {
                robot,
                goal,
                humans: &humans,
            };
            let out = step(&state, &obs, &params, dt);
            state = out.state;
            max_z = max_z.max(state.z.abs());
            robot.position +=
                Vector2::new(libm::cos(robot.theta), libm::sin(robot.theta)) * out.command.v * dt;
            robot.theta = wrap(robot.theta + out.command.omega * dt);
            if hy - robot.position.y < 1.0 {
                break;
            }
        }
        max_z
    }

    #[test]
    fn exact_symmetry_keeps_the_opinion_at_zero() {
        assert_eq!(head_on_max_opinion(0.0), 0.0);
    }

    #[test]
    fn measurement_noise_breaks_the_symmetry() {
        assert!(head_on_max_opinion(0.0005) > 0.1);
    }
}
