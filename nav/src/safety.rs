//! The speed governor of `[safety]` (docs/law.md, "The speed governor"), pure: no clock, no IO,
//! no allocation. The law attends to one focal human; in a crowd the others still walk into the
//! robot's path. The governor scales the law's forward speed by the time to collision (TTC)
//! with every tracked human, and never touches the turn rate (omega is the law's).
//!
//! **Velocities.** The mocap gives positions, not velocities, so each human's velocity is
//! estimated from successive frames by a small fixed-size filter per body id
//! ([`VelocityFilter`]): it keeps up to [`SAMPLES`] past positions spaced at least
//! `window_s / (SAMPLES - 1)` apart (so they span about `window_s` at any mocap rate), and the
//! velocity is the displacement from the oldest kept position to the newest, over the time
//! between them (a finite difference over about `window_s`: no noise gain from a fast mocap,
//! a lag of half the window). Time is the loop's tick times the period, so a re-simulation
//! gives the same bits. A body missing from a frame, or seen again after more than `window_s`,
//! starts afresh (tracking loss); until it has two positions its velocity is taken as zero.
//!
//! **Time to collision.** With p = x_h - x_r and w = v_h - v_r (the robot driving on at the
//! law's speed V_r along its heading), the TTC is the least t >= 0 with |p + w t| <= `radius_m`
//! ([`time_to_collision`]): 0 when already that close, infinite when the two never come that
//! close. A human counts only when braking can help against it:
//! - standing still would keep it farther away than driving on: its closest approach over the
//!   next `ttc_slow_s` to the robot standing where it is, min |p + v_h t|, beats that to the
//!   robot driving on, min |p + w t| ([`closest_approach`]). A human crossing ahead counts; one
//!   walking at the robot, who would walk into it standing still too, does not: only the law's
//!   heading can avoid that one, and a robot stopped in a person's way cannot step aside (the
//!   recorded crowds of `onav-sim crowd` showed it: driving along the walking direction, a
//!   governor braking for everyone was passed within the collision radius by more people than
//!   the law alone, most of them walking into the stopped robot);
//! - and the contact point p + w t lies ahead of the robot's centre (in the half plane its
//!   heading points into): a human overtaking from behind does not count.
//!
//! **Scale.** Per counted human, the TTC gives clamp((ttc - ttc_stop_s) / (ttc_slow_s -
//! ttc_stop_s), 0, 1); and any human ahead of the robot (bearing within +-90 degrees, counted
//! or not) at distance d gives clamp((d - stop_distance_m) / (slow_distance_m -
//! stop_distance_m), 0, 1), so that should a contact come at close range the robot is at rest
//! (passive safety). The scale is the least of them all (1 with no human): 1 when every TTC is
//! above `ttc_slow_s` and every human ahead farther than `slow_distance_m`, 0 at `ttc_stop_s` or
//! `stop_distance_m` ([`speed_scale`]). The command is the law's speed times the scale, then limited to the
//! platform's deceleration: it never falls by more than `accel_max * dt` in one tick
//! ([`govern`]); the law's own acceleration limit applies on the way back up.
//!
//! Keys of `[loop.safety]` (a scenario's `[safety]`), [`SafetyConfig`]; every one optional:
//!
//! | key | meaning | default |
//! |---|---|---|
//! | `enabled` | run the governor (off in the paper's presets; on in `configs/lab*.toml`) | false |
//! | `ttc_slow_s` | the scale is 1 when every TTC is at least this, s | 3.0 |
//! | `ttc_stop_s` | the scale is 0 at this TTC or less, s | 1.0 |
//! | `slow_distance_m` | a human ahead nearer than this slows the robot, m | 1.2 |
//! | `stop_distance_m` | a human ahead this near stops it, m | 0.6 |
//! | `radius_m` | the robot-human distance the TTC is computed to, m | 0.6 |
//! | `window_s` | the velocity filter's window, s | 0.4 |

use nalgebra::Vector2;
use onav_bus::{MAX_BODIES, NO_FOCAL};
use serde::{Deserialize, Serialize};

use crate::law::{Human, RobotPose};
use crate::params::NavParams;

/// Past positions the velocity filter keeps per body.
pub const SAMPLES: usize = 8;

/// The governor's parameters, resolved and validated (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SafetyParams {
    /// Run the governor.
    pub enabled: bool,
    /// The scale is 1 when every TTC is at least this, s.
    pub ttc_slow_s: f64,
    /// The scale is 0 at this TTC or less, s.
    pub ttc_stop_s: f64,
    /// A human ahead nearer than this slows the robot, m.
    pub slow_distance_m: f64,
    /// A human ahead this near stops it, m.
    pub stop_distance_m: f64,
    /// The robot-human distance the TTC is computed to, m.
    pub radius_m: f64,
    /// The velocity filter's window, s.
    pub window_s: f64,
}

impl SafetyParams {
    /// The lab's governor (the defaults), enabled.
    pub const LAB: SafetyParams = SafetyParams {
        enabled: true,
        ttc_slow_s: 3.0,
        ttc_stop_s: 1.0,
        slow_distance_m: 1.2,
        stop_distance_m: 0.6,
        radius_m: 0.6,
        window_s: 0.4,
    };

    /// The governor off (the paper's presets), with the lab's values should it be enabled.
    pub const OFF: SafetyParams = SafetyParams {
        enabled: false,
        ..SafetyParams::LAB
    };

    /// Checks every bound; the error names the `[safety]` key at fault.
    pub fn validate(&self) -> Result<(), SafetyError> {
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        within(
            "ttc_stop_s",
            self.ttc_stop_s,
            nonneg(self.ttc_stop_s),
            ">= 0 and finite",
        )?;
        within(
            "ttc_slow_s",
            self.ttc_slow_s,
            self.ttc_slow_s.is_finite() && self.ttc_slow_s > self.ttc_stop_s,
            "> ttc_stop_s and finite",
        )?;
        within(
            "stop_distance_m",
            self.stop_distance_m,
            nonneg(self.stop_distance_m),
            ">= 0 and finite",
        )?;
        within(
            "slow_distance_m",
            self.slow_distance_m,
            self.slow_distance_m.is_finite() && self.slow_distance_m > self.stop_distance_m,
            "> stop_distance_m and finite",
        )?;
        within(
            "radius_m",
            self.radius_m,
            self.radius_m.is_finite() && self.radius_m > 0.0,
            "> 0 and finite",
        )?;
        within(
            "window_s",
            self.window_s,
            self.window_s.is_finite() && self.window_s > 0.0 && self.window_s <= 5.0,
            "in (0, 5]",
        )?;
        Ok(())
    }
}

impl Default for SafetyParams {
    fn default() -> Self {
        SafetyParams::OFF
    }
}

fn within(
    field: &'static str,
    value: f64,
    ok: bool,
    rule: &'static str,
) -> Result<(), SafetyError> {
    if ok {
        Ok(())
    } else {
        Err(SafetyError::OutOfRange { field, value, rule })
    }
}

/// A `[safety]` table that cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SafetyError {
    /// A value is outside its bound.
    #[error("safety.{field}: {value} is not {rule}")]
    OutOfRange {
        /// The `[safety]` key.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The bound it breaks.
        rule: &'static str,
    },
}

/// The `[safety]` table (`[loop.safety]` in a stack config): any of the keys of the module
/// docs; what is not given is the default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct SafetyConfig {
    pub enabled: Option<bool>,
    pub ttc_slow_s: Option<f64>,
    pub ttc_stop_s: Option<f64>,
    pub slow_distance_m: Option<f64>,
    pub stop_distance_m: Option<f64>,
    pub radius_m: Option<f64>,
    pub window_s: Option<f64>,
}

impl SafetyConfig {
    /// The defaults with the table's values, validated.
    pub fn resolve(&self) -> Result<SafetyParams, SafetyError> {
        let mut p = SafetyParams::OFF;
        if let Some(e) = self.enabled {
            p.enabled = e;
        }
        for (slot, v) in [
            (&mut p.ttc_slow_s, self.ttc_slow_s),
            (&mut p.ttc_stop_s, self.ttc_stop_s),
            (&mut p.slow_distance_m, self.slow_distance_m),
            (&mut p.stop_distance_m, self.stop_distance_m),
            (&mut p.radius_m, self.radius_m),
            (&mut p.window_s, self.window_s),
        ] {
            if let Some(v) = v {
                *slot = v;
            }
        }
        p.validate()?;
        Ok(p)
    }
}

/// The least t >= 0 at which |p + w t| <= `radius` (p: the human's position relative to the
/// robot, w: its velocity relative to the robot): 0 when already that close, infinite when
/// never.
pub fn time_to_collision(p: Vector2<f64>, w: Vector2<f64>, radius: f64) -> f64 {
    let c = p.x * p.x + p.y * p.y - radius * radius;
    if c <= 0.0 {
        return 0.0;
    }
    let b = p.x * w.x + p.y * w.y;
    if b >= 0.0 {
        // Not closing.
        return f64::INFINITY;
    }
    let a = w.x * w.x + w.y * w.y;
    let disc = b * b - a * c;
    if disc < 0.0 {
        // The relative motion passes farther than `radius`.
        return f64::INFINITY;
    }
    // The smaller root of a t² + 2 b t + c = 0, in the form that does not cancel.
    c / (-b + disc.sqrt())
}

/// The least of |p + w t| over t in [0, horizon].
pub fn closest_approach(p: Vector2<f64>, w: Vector2<f64>, horizon: f64) -> f64 {
    let ww = w.norm_squared();
    let t = if ww > 0.0 {
        (-p.dot(&w) / ww).clamp(0.0, horizon)
    } else {
        0.0
    };
    (p + w * t).norm()
}

/// The scale of one human's TTC and of its distance if it is ahead (see the module docs).
pub fn speed_scale(ttc: f64, distance_ahead: Option<f64>, params: &SafetyParams) -> f64 {
    let ramp = |x: f64, lo: f64, hi: f64| ((x - lo) / (hi - lo)).clamp(0.0, 1.0);
    let by_ttc = if ttc.is_finite() {
        ramp(ttc, params.ttc_stop_s, params.ttc_slow_s)
    } else {
        1.0
    };
    let by_distance = distance_ahead.map_or(1.0, |d| {
        ramp(d, params.stop_distance_m, params.slow_distance_m)
    });
    by_ttc.min(by_distance)
}

/// One body's past positions (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
struct BodyTrack {
    /// The body id, or [`NO_FOCAL`] for a free slot.
    id: i64,
    /// Kept positions, oldest at `head`.
    ticks: [u64; SAMPLES],
    positions: [[f64; 2]; SAMPLES],
    head: usize,
    len: usize,
    /// The newest position and its tick.
    latest_tick: u64,
    latest: [f64; 2],
}

impl BodyTrack {
    const FREE: BodyTrack = BodyTrack {
        id: NO_FOCAL,
        ticks: [0; SAMPLES],
        positions: [[0.0; 2]; SAMPLES],
        head: 0,
        len: 0,
        latest_tick: 0,
        latest: [0.0; 2],
    };

    fn start(id: i64, tick: u64, position: [f64; 2]) -> BodyTrack {
        let mut t = BodyTrack {
            id,
            latest_tick: tick,
            latest: position,
            ..BodyTrack::FREE
        };
        t.ticks[0] = tick;
        t.positions[0] = position;
        t.len = 1;
        t
    }

    fn push(&mut self, tick: u64, position: [f64; 2], spacing_ticks: u64) {
        self.latest_tick = tick;
        self.latest = position;
        let newest = (self.head + self.len - 1) % SAMPLES;
        if tick.saturating_sub(self.ticks[newest]) < spacing_ticks {
            return;
        }
        if self.len == SAMPLES {
            self.head = (self.head + 1) % SAMPLES;
            self.len -= 1;
        }
        let slot = (self.head + self.len) % SAMPLES;
        self.ticks[slot] = tick;
        self.positions[slot] = position;
        self.len += 1;
    }

    /// The velocity over the kept span, m/s (zero until two positions at different ticks).
    fn velocity(&self, dt: f64) -> Vector2<f64> {
        let span = self.latest_tick.saturating_sub(self.ticks[self.head]);
        if self.id == NO_FOCAL || span == 0 {
            return Vector2::zeros();
        }
        let [x0, y0] = self.positions[self.head];
        let t = span as f64 * dt;
        Vector2::new((self.latest[0] - x0) / t, (self.latest[1] - y0) / t)
    }
}

/// The velocity filter of every tracked body: one [`BodyTrack`] per human of the newest frame,
/// in the frame's order (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VelocityFilter {
    tracks: [BodyTrack; MAX_BODIES],
    /// `seq` of the last frame taken in.
    last_seq: Option<u64>,
}

impl Default for VelocityFilter {
    fn default() -> Self {
        VelocityFilter {
            tracks: [BodyTrack::FREE; MAX_BODIES],
            last_seq: None,
        }
    }
}

impl VelocityFilter {
    /// Takes in the humans of frame `seq`, held at loop tick `tick` (a frame already taken in
    /// is ignored). Bodies not in it are forgotten; one seen again after more than `window_s`
    /// starts afresh.
    pub fn observe(&mut self, seq: u64, tick: u64, humans: &[Human], dt: f64, window_s: f64) {
        if self.last_seq == Some(seq) {
            return;
        }
        self.last_seq = Some(seq);
        let window_ticks = (window_s / dt).ceil().max(1.0) as u64;
        let spacing_ticks = (window_s / ((SAMPLES - 1) as f64 * dt)).floor().max(1.0) as u64;
        let old = self.tracks;
        self.tracks = [BodyTrack::FREE; MAX_BODIES];
        for (i, human) in humans.iter().take(MAX_BODIES).enumerate() {
            let position = [human.position.x, human.position.y];
            // The same order as the last frame is the common case.
            let found = if old[i].id == human.id {
                Some(old[i])
            } else {
                old.iter().find(|t| t.id == human.id).copied()
            };
            self.tracks[i] = match found {
                Some(mut t) if tick.saturating_sub(t.latest_tick) <= window_ticks => {
                    t.push(tick, position, spacing_ticks);
                    t
                }
                _ => BodyTrack::start(human.id, tick, position),
            };
        }
    }

    /// The estimated velocity of `human` (index `i` of the frame taken in), m/s.
    pub fn velocity(&self, i: usize, human: &Human, dt: f64) -> Vector2<f64> {
        match self.tracks.get(i) {
            Some(t) if t.id == human.id => t.velocity(dt),
            _ => self
                .tracks
                .iter()
                .find(|t| t.id == human.id)
                .map_or(Vector2::zeros(), |t| t.velocity(dt)),
        }
    }
}

/// What the governor decided at one tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Governed {
    /// The forward speed to command, m/s.
    pub v: f64,
    /// The scale of the law's speed, in [0, 1].
    pub scale: f64,
    /// The least TTC over the counted humans, s (infinite with none on a collision course).
    pub ttc: f64,
    /// The body id of that human, or [`NO_FOCAL`].
    pub ttc_id: i64,
}

/// The governed forward speed (see the module docs): `v_law` is the law's command this tick,
/// `v_prev` the speed commanded at the last tick, `humans` the held frame's with their
/// velocities from `filter`; from `nav`, the governor's parameters (`nav.safety`, used whether
/// or not enabled), the law's V_r (the robot's velocity in the TTC) and the platform's
/// acceleration limit.
pub fn govern(
    robot: &RobotPose,
    humans: &[Human],
    filter: &VelocityFilter,
    v_law: f64,
    v_prev: f64,
    nav: &NavParams,
    dt: f64,
) -> Governed {
    let params = &nav.safety;
    let accel_max = nav.limits.accel_max;
    let (sin, cos) = libm::sincos(robot.theta);
    let heading = Vector2::new(cos, sin);
    let v_robot = heading * nav.speed;
    let mut scale = 1.0f64;
    let mut ttc_min = f64::INFINITY;
    let mut ttc_id = NO_FOCAL;
    for (i, human) in humans.iter().enumerate() {
        let p = human.position - robot.position;
        let v_h = filter.velocity(i, human, dt);
        let w = v_h - v_robot;
        // Braking helps only against a human who would stay farther from the robot standing
        // where it is than from the robot driving on.
        let horizon = params.ttc_slow_s;
        let brakeable = closest_approach(p, v_h, horizon) > closest_approach(p, w, horizon);
        let ttc = time_to_collision(p, w, params.radius_m);
        // And only a contact at the robot's front.
        let counted = brakeable && ttc.is_finite() && (p + w * ttc).dot(&heading) > 0.0;
        let ttc = if counted { ttc } else { f64::INFINITY };
        if ttc < ttc_min {
            ttc_min = ttc;
            ttc_id = human.id;
        }
        // Near, anyone ahead: should a contact come, the robot is at rest (passive safety).
        let ahead = (p.dot(&heading) > 0.0).then(|| p.norm());
        scale = scale.min(speed_scale(ttc, ahead, params));
    }
    // The law's speed scaled, never falling faster than the platform decelerates.
    let v = (v_law * scale).max(v_prev - accel_max * dt).min(v_law);
    Governed {
        v,
        scale,
        ttc: ttc_min,
        ttc_id,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    /// The deadlock preset (V_r 0.7 m/s) with the lab's governor and `accel_max`.
    fn nav(accel_max: f64) -> NavParams {
        let mut p = NavParams::deadlock();
        p.safety = SafetyParams::LAB;
        p.limits.accel_max = accel_max;
        p
    }

    fn human(id: i64, x: f64, y: f64) -> Human {
        Human {
            id,
            position: v(x, y),
            heading: 0.0,
        }
    }

    #[test]
    fn ttc_is_when_the_relative_motion_first_comes_within_the_radius() {
        // Head-on, 5 m apart, closing at 2 m/s, radius 0.5: contact after 4.5 m, 2.25 s.
        let t = time_to_collision(v(0.0, 5.0), v(0.0, -2.0), 0.5);
        assert!((t - 2.25).abs() < 1e-12, "{t}");
        // Already within the radius.
        assert_eq!(time_to_collision(v(0.3, 0.0), v(1.0, 0.0), 0.5), 0.0);
        // Moving apart, standing relative to each other, passing 1 m to the side.
        assert_eq!(
            time_to_collision(v(0.0, 5.0), v(0.0, 1.0), 0.5),
            f64::INFINITY
        );
        assert_eq!(
            time_to_collision(v(0.0, 5.0), v(0.0, 0.0), 0.5),
            f64::INFINITY
        );
        assert_eq!(
            time_to_collision(v(1.0, 5.0), v(0.0, -2.0), 0.5),
            f64::INFINITY
        );
        // Passing 0.3 m to the side with radius 0.5: contact at y = sqrt(0.25 - 0.09) = 0.4.
        let t = time_to_collision(v(0.3, 5.0), v(0.0, -2.0), 0.5);
        assert!((t - (5.0 - 0.4) / 2.0).abs() < 1e-12, "{t}");
    }

    #[test]
    fn the_scale_is_one_above_the_threshold_and_zero_at_the_minimum_ttc_or_distance() {
        let p = SafetyParams::LAB;
        assert_eq!(speed_scale(f64::INFINITY, None, &p), 1.0);
        assert_eq!(speed_scale(p.ttc_slow_s, None, &p), 1.0);
        assert_eq!(speed_scale(10.0, Some(5.0), &p), 1.0);
        assert_eq!(speed_scale(p.ttc_stop_s, None, &p), 0.0);
        assert_eq!(speed_scale(0.0, None, &p), 0.0);
        assert_eq!(speed_scale(f64::INFINITY, Some(p.stop_distance_m), &p), 0.0);
        let mid_ttc = 0.5 * (p.ttc_slow_s + p.ttc_stop_s);
        assert!((speed_scale(mid_ttc, None, &p) - 0.5).abs() < 1e-12);
        let mid_d = 0.5 * (p.slow_distance_m + p.stop_distance_m);
        assert!((speed_scale(f64::INFINITY, Some(mid_d), &p) - 0.5).abs() < 1e-12);
        // The least of the two.
        assert!((speed_scale(mid_ttc, Some(p.stop_distance_m), &p)).abs() < 1e-12);
    }

    /// A filter fed a body walking at `vel` for `ticks` ticks of `dt`.
    fn walked(vel: Vector2<f64>, ticks: u64, dt: f64) -> (VelocityFilter, Human) {
        let mut filter = VelocityFilter::default();
        let mut h = human(4, 0.0, 3.0);
        for k in 0..ticks {
            h.position = v(0.0, 3.0) + vel * (k as f64 * dt);
            filter.observe(k, k, &[h], dt, SafetyParams::LAB.window_s);
        }
        (filter, h)
    }

    #[test]
    fn the_filter_estimates_velocity_at_any_mocap_rate_and_forgets_a_lost_body() {
        for dt in [0.001, 0.01, 0.1] {
            let (filter, h) = walked(v(1.2, -0.5), (2.0 / dt) as u64, dt);
            let est = filter.velocity(0, &h, dt);
            assert!((est - v(1.2, -0.5)).norm() < 1e-9, "dt {dt}: {est}");
        }
        // A new body: zero until it has moved.
        let mut filter = VelocityFilter::default();
        let h = human(9, 1.0, 1.0);
        filter.observe(0, 0, &[h], 0.01, 0.4);
        assert_eq!(filter.velocity(0, &h, 0.01), Vector2::zeros());
        // The same frame twice is taken in once; a frame without the body forgets it.
        let (mut filter, h) = walked(v(1.0, 0.0), 100, 0.01);
        filter.observe(99, 100, &[], 0.01, 0.4);
        assert!(
            filter.velocity(0, &h, 0.01).norm() > 0.9,
            "the repeated frame was ignored"
        );
        filter.observe(200, 101, &[], 0.01, 0.4);
        filter.observe(201, 102, &[h], 0.01, 0.4);
        assert_eq!(
            filter.velocity(0, &h, 0.01),
            Vector2::zeros(),
            "reset after loss"
        );
    }

    #[test]
    fn a_human_crossing_the_robots_path_slows_it_and_one_braking_cannot_avoid_does_not() {
        let p = SafetyParams::LAB;
        let dt = 0.01;
        let robot = RobotPose {
            position: v(0.0, 0.0),
            theta: FRAC_PI_2,
        };
        // From the left at 1.5 m/s, on a collision course with the robot at V_r 0.7 (both at
        // (0, 1.4) after 2 s): TTC (|p| - 0.6) / |w|, between the stop and slow thresholds.
        // Standing still, the robot would see the human pass 1.4 m in front: braking helps.
        let (filter, h) = walked(v(1.5, 0.0), 100, dt);
        let crossing = Human {
            position: v(-3.0, 1.4),
            ..h
        };
        let g = govern(&robot, &[crossing], &filter, 0.7, 0.7, &nav(20.0), dt);
        let want_ttc = (v(-3.0, 1.4).norm() - 0.6) / v(1.5, -0.7).norm();
        assert!((g.ttc - want_ttc).abs() < 1e-6, "{g:?}");
        assert_eq!(g.ttc_id, 4);
        let want = (g.ttc - p.ttc_stop_s) / (p.ttc_slow_s - p.ttc_stop_s);
        assert!((g.scale - want).abs() < 1e-6, "{g:?}");
        // 0.7 x 0.32 is a drop the platform's 20 m/s² allow only down to 0.5 in one tick.
        assert!((g.v - 0.5).abs() < 1e-12, "{g:?}");
        let slow = govern(&robot, &[crossing], &filter, 0.7, 0.1, &nav(20.0), dt);
        assert!((slow.v - 0.7 * want).abs() < 1e-6, "{slow:?}");
        // Head-on, walking at the robot: it would walk into the robot standing still too, so
        // braking does not avoid it (the law's heading must): no slowing.
        let (filter, h) = walked(v(0.0, -1.2), 100, dt);
        let head_on = Human {
            position: v(0.0, 3.0),
            ..h
        };
        let g = govern(&robot, &[head_on], &filter, 0.7, 0.7, &nav(20.0), dt);
        assert_eq!((g.scale, g.ttc, g.ttc_id), (1.0, f64::INFINITY, NO_FOCAL));
        // Behind the robot, walking the same way faster (overtaking): braking would only help
        // it to hit the robot, so it does not count.
        let (filter, h) = walked(v(0.0, 1.5), 100, dt);
        let behind = Human {
            position: v(0.0, -2.0),
            ..h
        };
        let g = govern(&robot, &[behind], &filter, 0.7, 0.7, &nav(20.0), dt);
        assert_eq!((g.scale, g.ttc, g.ttc_id), (1.0, f64::INFINITY, NO_FOCAL));
        // A human standing just ahead stops the robot; one standing just behind does not.
        let filter = VelocityFilter::default();
        let ahead = human(1, 0.1, 0.5);
        let g = govern(&robot, &[ahead], &filter, 0.7, 0.7, &nav(20.0), dt);
        assert_eq!(g.scale, 0.0);
        let behind = human(1, 0.1, -0.5);
        let g = govern(&robot, &[behind], &filter, 0.7, 0.7, &nav(20.0), dt);
        assert_eq!(g.scale, 1.0);
    }

    #[test]
    fn closest_approach_is_within_the_horizon() {
        assert!((closest_approach(v(-3.0, 1.4), v(1.5, 0.0), 3.0) - 1.4).abs() < 1e-12);
        // Reached only after the horizon: the distance at its end.
        assert!(
            (closest_approach(v(-3.0, 1.4), v(1.5, 0.0), 1.0) - v(-1.5, 1.4).norm()).abs() < 1e-12
        );
        // Moving away: now.
        assert_eq!(closest_approach(v(0.0, 2.0), v(0.0, 1.0), 3.0), 2.0);
        assert_eq!(closest_approach(v(0.0, 2.0), v(0.0, 0.0), 3.0), 2.0);
    }

    #[test]
    fn braking_respects_the_platforms_deceleration_limit() {
        let robot = RobotPose {
            position: v(0.0, 0.0),
            theta: 0.0,
        };
        let filter = VelocityFilter::default();
        let close = human(1, 0.3, 0.0); // scale 0
        let (accel_max, dt) = (2.0, 0.01);
        let mut v_prev = 0.7;
        let mut ticks = 0;
        while v_prev > 1e-9 {
            let g = govern(&robot, &[close], &filter, 0.7, v_prev, &nav(accel_max), dt);
            assert_eq!(g.scale, 0.0);
            assert!(
                v_prev - g.v <= accel_max * dt + 1e-12,
                "{v_prev} -> {}",
                g.v
            );
            v_prev = g.v;
            ticks += 1;
        }
        // 0.7 m/s at 2 m/s² takes 0.35 s: 35 ticks.
        assert_eq!(ticks, 35);
        // The governor never asks for more than the law does.
        let g = govern(&robot, &[], &filter, 0.4, 0.9, &nav(accel_max), dt);
        assert_eq!((g.v, g.scale), (0.4, 1.0));
    }

    #[test]
    fn off_by_default_and_bad_values_are_named() {
        assert!(!SafetyParams::default().enabled);
        assert!(!SafetyConfig::default().resolve().expect("ok").enabled);
        let on: SafetyConfig = toml::from_str("enabled = true\nttc_slow_s = 4").expect("toml");
        let on = on.resolve().expect("ok");
        assert!(on.enabled && on.ttc_slow_s == 4.0 && on.ttc_stop_s == 1.0);
        for (text, field) in [
            ("ttc_stop_s = -1", "safety.ttc_stop_s"),
            ("ttc_slow_s = 0.5", "safety.ttc_slow_s"),
            ("ttc_slow_s = inf", "safety.ttc_slow_s"),
            ("stop_distance_m = nan", "safety.stop_distance_m"),
            ("slow_distance_m = 0.1", "safety.slow_distance_m"),
            ("radius_m = 0", "safety.radius_m"),
            ("window_s = 0", "safety.window_s"),
            ("window_s = 60", "safety.window_s"),
        ] {
            let cfg: SafetyConfig = toml::from_str(text).expect("toml");
            let err = cfg.resolve().expect_err(text).to_string();
            assert!(err.starts_with(field), "{text}: {err}");
        }
        let unknown: Result<SafetyConfig, _> = toml::from_str("ttc_slwo_s = 3");
        assert!(unknown
            .expect_err("unknown")
            .to_string()
            .contains("ttc_slwo_s"));
    }
}
