//! Human movers: scripted walkers and recorded tracks of real people (ETH/UCY), each giving a position and a
//! heading at any time t.
//!
//! Scripted: straight from start to goal at a constant speed, then standing at the goal. Bearing left or right
//! is what a participant told "bear to the left" does: from the first step (or after an onset) the human walks
//! a fixed angle off the course to its own left or right until a lane cap sideways, then parallel to the
//! course until level with the goal. "Left" is the human's own left (a human walking towards -y bears left
//! towards +x, the robot's right when they face each other). A pause stands still for a while on the way. The
//! heading is the direction of travel. Humans that react to the robot are in [`crate::reactive`].
//!
//! Recorded: the ETH/UCY text format, one observation a line, `frame ped_id x y` (metres), 25 frames/s, frames
//! stepping by 10 (2.5 Hz). A person is present only between their first and last annotation; positions in
//! between are interpolated linearly. The heading is the direction of motion over the last
//! [`HEADING_WINDOW_S`] (0.4 s, one ETH/UCY annotation interval) up to the end of the current segment: at
//! 2.5 Hz that is the segment itself, at 100 Hz the last 40 segments, so the heading does not depend on the
//! sampling rate. A displacement under 2 cm over that window is standing still: the heading is kept from
//! before (a person standing from the start takes the heading of their first move).

use crate::reactive::ReactiveHuman;
use crate::scenario::{Behaviour, HumanConfig, DEFAULT_BEAR_DEG};
use nalgebra::Vector2;
use std::path::{Path, PathBuf};

/// Frames per second of the ETH/UCY videos.
pub const ETH_FPS: f64 = 25.0;

/// A displacement over [`HEADING_WINDOW_S`] shorter than this (m) gives no heading: the person is standing.
const STANDING_STEP_M: f64 = 0.02;

/// The window a recorded person's heading is taken over, s: the motion from this long before the end of the
/// current segment to its end (at least the segment itself).
pub const HEADING_WINDOW_S: f64 = 0.4;

/// Where a mover is at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoverState {
    /// Position, m.
    pub position: Vector2<f64>,
    /// Heading, rad, counter-clockwise from +x.
    pub heading: f64,
    /// The mover is in the scene (recorded people only exist between their first and last annotation).
    pub present: bool,
}

/// How a prompted human bears off its course: from `after_s` of walking, `angle` off the course to
/// its own left (`sign` = 1) or right (`sign` = -1), until `lane_m` sideways, then parallel to the course.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bear {
    /// +1: the human's own left; -1: its right.
    pub sign: f64,
    /// The angle off the course, rad, in (0, pi/2).
    pub angle: f64,
    /// The lane cap: the most sideways drift from the course, m.
    pub lane_m: f64,
    /// Walking time before the bearing starts, s.
    pub after_s: f64,
}

/// A scripted human: from `start` along the course to `goal` at a constant speed, bearing off it
/// as [`Bear`] says if it bears, then standing where it is level with the goal.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedHuman {
    /// Start position.
    pub start: Vector2<f64>,
    /// The end of its course (a bearing human stops level with it, in its lane).
    pub goal: Vector2<f64>,
    /// Walking speed, m/s.
    pub speed: f64,
    /// When it sets off, s.
    pub depart_s: f64,
    /// A pause on the way: (from, length), s.
    pub pause: Option<(f64, f64)>,
    /// How it bears off the course (None: straight).
    pub bear: Option<Bear>,
    heading: f64,
}

impl ScriptedHuman {
    /// A straight walk from `start` to `goal` at `speed`, setting off at t = 0.
    pub fn new(start: Vector2<f64>, goal: Vector2<f64>, speed: f64) -> ScriptedHuman {
        let d = goal - start;
        let heading = if d.norm() > 0.0 {
            libm::atan2(d.y, d.x)
        } else {
            0.0
        };
        ScriptedHuman {
            start,
            goal,
            speed,
            depart_s: 0.0,
            pause: None,
            bear: None,
            heading,
        }
    }

    /// The walker a `[[human]]` table describes (a scripted behaviour; a reactive one walks its
    /// course straight here).
    pub fn from_config(cfg: &HumanConfig) -> ScriptedHuman {
        let start = Vector2::new(cfg.start[0], cfg.start[1]);
        let goal = Vector2::new(cfg.goal[0], cfg.goal[1]);
        let mut human = ScriptedHuman::new(start, goal, cfg.speed);
        let sign = match cfg.behaviour {
            Behaviour::BearLeft => Some(1.0),
            Behaviour::BearRight => Some(-1.0),
            _ => None,
        };
        human.bear = sign.map(|sign| Bear {
            sign,
            angle: cfg.bear_deg.unwrap_or(DEFAULT_BEAR_DEG).to_radians(),
            lane_m: cfg.offset_m,
            after_s: cfg.bear_after_s.unwrap_or(0.0),
        });
        human.depart_s = cfg.start_s;
        if let (Behaviour::Pause, Some(at), Some(len)) =
            (cfg.behaviour, cfg.pause_at_s, cfg.pause_s)
        {
            human.pause = Some((at, len));
        }
        human
    }

    /// The time spent walking by time t (the pause and the wait before departure excluded).
    fn walking_time(&self, t: f64) -> f64 {
        let mut w = (t - self.depart_s).max(0.0);
        if let Some((at, len)) = self.pause {
            let paused_from = (at - self.depart_s).max(0.0);
            if w > paused_from {
                w = paused_from + (w - paused_from - len).max(0.0);
            }
        }
        w
    }

    /// Where the walk ends: level with the goal, in the lane a bearing human reached.
    pub fn end(&self) -> Vector2<f64> {
        self.at(f64::INFINITY).position
    }

    /// Position and heading at time t.
    pub fn at(&self, t: f64) -> MoverState {
        let d = self.goal - self.start;
        let len = d.norm();
        let walked = if t.is_finite() {
            self.speed * self.walking_time(t)
        } else {
            f64::INFINITY
        };
        if len <= 0.0 {
            return MoverState {
                position: self.goal,
                heading: self.heading,
                present: true,
            };
        }
        let course = d / len;
        let left = Vector2::new(-course.y, course.x);
        // Straight along the course before the bearing (or for good).
        let straight = MoverState {
            position: self.start + course * walked.min(len),
            heading: self.heading,
            present: true,
        };
        let Some(bear) = self.bear else {
            return straight;
        };
        let onset = self.speed * bear.after_s;
        if walked <= onset || onset >= len {
            return straight;
        }
        // Bearing: `angle` off the course until the lane cap (or level with the goal).
        let (sin_a, cos_a) = libm::sincos(bear.angle);
        let to_cap = if sin_a > 0.0 {
            bear.lane_m / sin_a
        } else {
            f64::INFINITY
        };
        let to_goal = (len - onset) / cos_a;
        let bear_len = to_cap.min(to_goal);
        let s = walked - onset;
        let bear_dir = course * cos_a + left * (bear.sign * sin_a);
        let bear_heading = libm::atan2(bear_dir.y, bear_dir.x);
        let at_onset = self.start + course * onset;
        if s <= bear_len {
            return MoverState {
                position: at_onset + bear_dir * s,
                heading: bear_heading,
                present: true,
            };
        }
        let capped = at_onset + bear_dir * bear_len;
        if to_goal <= to_cap {
            return MoverState {
                position: capped,
                heading: bear_heading,
                present: true,
            };
        }
        // In the lane, parallel to the course, until level with the goal.
        let along_left = len - onset - bear_len * cos_a;
        MoverState {
            position: capped + course * (s - bear_len).min(along_left),
            heading: self.heading,
            present: true,
        }
    }
}

/// One annotated position of a recorded person.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackPoint {
    /// Time, s (file time until [`Track::transformed`], scenario time after).
    pub t: f64,
    /// Position, m.
    pub position: Vector2<f64>,
}

/// The recorded track of one person.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// The pedestrian id of the file.
    pub ped_id: u32,
    /// The annotations, in increasing time.
    pub points: Vec<TrackPoint>,
    /// The heading over each segment `points[i] -> points[i + 1]` (one fewer than points, or one for a single
    /// point): the direction of motion over the window ending with the segment.
    headings: Vec<f64>,
}

/// An ETH/UCY file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The IO error.
        source: std::io::Error,
    },
    /// A line is not `frame ped_id x y`.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The line number, from 1.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl Track {
    /// A track from its annotations (sorted by time; the same time twice keeps the first).
    pub fn new(ped_id: u32, mut points: Vec<TrackPoint>) -> Track {
        points.sort_by(|a, b| a.t.total_cmp(&b.t));
        points.dedup_by(|b, a| a.t == b.t);
        let mut headings = Vec::with_capacity(points.len());
        let mut last: Option<f64> = None;
        // `from`: the first point within the window before the end of segment i (never after i).
        let mut from = 0;
        for i in 0..points.len().saturating_sub(1) {
            let end = &points[i + 1];
            // A little slack so samples exactly one window apart count as inside it.
            while from < i && points[from].t < end.t - HEADING_WINDOW_S - 1e-9 {
                from += 1;
            }
            let d = end.position - points[from].position;
            let h = if d.norm() >= STANDING_STEP_M {
                Some(libm::atan2(d.y, d.x))
            } else {
                last
            };
            headings.push(h);
            if h.is_some() {
                last = h;
            }
        }
        // Standing before the first move: take the first move's heading.
        let first_move = headings.iter().flatten().next().copied().unwrap_or(0.0);
        let headings: Vec<f64> = if headings.is_empty() {
            vec![0.0]
        } else {
            headings
                .into_iter()
                .map(|h| h.unwrap_or(first_move))
                .collect()
        };
        Track {
            ped_id,
            points,
            headings,
        }
    }

    /// The time of the first annotation.
    pub fn first_t(&self) -> f64 {
        self.points.first().map_or(0.0, |p| p.t)
    }

    /// The time of the last annotation.
    pub fn last_t(&self) -> f64 {
        self.points.last().map_or(0.0, |p| p.t)
    }

    /// The track in scenario coordinates: time `t - start_s`; position shifted by `offset`, then rotated by
    /// `rotate` (rad) about the origin.
    pub fn transformed(&self, start_s: f64, offset: Vector2<f64>, rotate: f64) -> Track {
        let (s, c) = (libm::sin(rotate), libm::cos(rotate));
        let points = self
            .points
            .iter()
            .map(|p| {
                let q = p.position + offset;
                TrackPoint {
                    t: p.t - start_s,
                    position: Vector2::new(c * q.x - s * q.y, s * q.x + c * q.y),
                }
            })
            .collect();
        Track::new(self.ped_id, points)
    }

    /// Position and heading at time t: linear interpolation between annotations; not present outside them.
    pub fn at(&self, t: f64) -> MoverState {
        let (Some(first), Some(last)) = (self.points.first(), self.points.last()) else {
            return MoverState {
                position: Vector2::zeros(),
                heading: 0.0,
                present: false,
            };
        };
        if t < first.t || t > last.t {
            let (p, h) = if t < first.t {
                (first, self.headings[0])
            } else {
                (last, self.headings[self.headings.len() - 1])
            };
            return MoverState {
                position: p.position,
                heading: h,
                present: false,
            };
        }
        // The segment [i, i + 1] holding t.
        let i = self.points.partition_point(|p| p.t <= t).saturating_sub(1);
        if i + 1 >= self.points.len() {
            return MoverState {
                position: last.position,
                heading: self.headings[self.headings.len() - 1],
                present: true,
            };
        }
        let (a, b) = (&self.points[i], &self.points[i + 1]);
        let s = (t - a.t) / (b.t - a.t);
        MoverState {
            position: a.position + (b.position - a.position) * s,
            heading: self.headings[i],
            present: true,
        }
    }
}

/// Parses the ETH/UCY text format into one track per pedestrian, in order of first appearance (then id).
/// `path` only names the source in errors.
pub fn parse_eth(text: &str, path: &Path) -> Result<Vec<Track>, TrackError> {
    let mut by_id: std::collections::BTreeMap<u32, Vec<TrackPoint>> = Default::default();
    for (n, line) in text.lines().enumerate() {
        let fail = |message: String| TrackError::Parse {
            path: path.to_path_buf(),
            line: n + 1,
            message,
        };
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() || fields[0].starts_with('#') {
            continue;
        }
        if fields.len() != 4 {
            return Err(fail(format!(
                "expected `frame ped_id x y`, found {} fields",
                fields.len()
            )));
        }
        let num = |i: usize, what: &str| -> Result<f64, TrackError> {
            fields[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| fail(format!("{what} {:?} is not a finite number", fields[i])))
        };
        let frame = num(0, "frame")?;
        let ped = num(1, "ped_id")?;
        let (x, y) = (num(2, "x")?, num(3, "y")?);
        if ped < 0.0 || ped.fract() != 0.0 || ped > f64::from(u32::MAX) {
            return Err(fail(format!(
                "ped_id {:?} is not a whole number",
                fields[1]
            )));
        }
        by_id.entry(ped as u32).or_default().push(TrackPoint {
            t: frame / ETH_FPS,
            position: Vector2::new(x, y),
        });
    }
    let mut tracks: Vec<Track> = by_id
        .into_iter()
        .map(|(id, pts)| Track::new(id, pts))
        .collect();
    tracks.sort_by(|a, b| {
        a.first_t()
            .total_cmp(&b.first_t())
            .then(a.ped_id.cmp(&b.ped_id))
    });
    Ok(tracks)
}

/// Reads an ETH/UCY file (see [`parse_eth`]).
pub fn load_eth(path: &Path) -> Result<Vec<Track>, TrackError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrackError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_eth(&text, path)
}

/// Anything that moves through the lab.
#[derive(Clone, Debug, PartialEq)]
pub enum Mover {
    /// A scripted walker.
    Scripted(ScriptedHuman),
    /// A recorded person.
    Recorded(Track),
    /// A human that reacts to the robot and the others (stepped by the world).
    Reactive(ReactiveHuman),
}

impl Mover {
    /// Position and heading at time t (a reactive human: moving on from its last step).
    pub fn at(&self, t: f64) -> MoverState {
        match self {
            Mover::Scripted(h) => h.at(t),
            Mover::Recorded(track) => track.at(t),
            Mover::Reactive(h) => MoverState {
                position: h.position_at(t),
                heading: h.heading,
                present: true,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    fn bearing(sign: f64, deg: f64, lane_m: f64, after_s: f64) -> ScriptedHuman {
        let mut h = ScriptedHuman::new(v(0.0, 6.1), v(0.0, -1.0), 1.0);
        h.bear = Some(Bear {
            sign,
            angle: deg.to_radians(),
            lane_m,
            after_s,
        });
        h
    }

    #[test]
    fn a_human_walking_down_bears_left_towards_plus_x_from_the_first_step() {
        let h = bearing(1.0, 15.0, 1.0, 0.0);
        let s = h.at(1.0);
        let a = 15f64.to_radians();
        assert!((s.position - v(libm::sin(a), 6.1 - libm::cos(a))).norm() < 1e-12);
        assert!((s.heading - (-FRAC_PI_2 + a)).abs() < 1e-12);
        // Right: towards -x.
        assert!(bearing(-1.0, 15.0, 1.0, 0.0).at(1.0).position.x < 0.0);
    }

    #[test]
    fn the_lane_cap_stops_the_drift_and_the_walk_ends_level_with_the_goal() {
        let h = bearing(1.0, 30.0, 1.0, 0.0);
        // 1 m sideways after 2 m of walking at 30 degrees; then straight down.
        let s = h.at(3.0);
        assert!((s.position.x - 1.0).abs() < 1e-12, "{:?}", s.position);
        assert!((s.heading + FRAC_PI_2).abs() < 1e-12);
        let end = h.at(100.0).position;
        assert!((end - v(1.0, -1.0)).norm() < 1e-12, "{end:?}");
        assert_eq!(h.end(), end);
    }

    #[test]
    fn an_onset_walks_straight_first() {
        let h = bearing(1.0, 15.0, 1.0, 0.5);
        assert_eq!(h.at(0.5).position, v(0.0, 5.6));
        assert!((h.at(0.5).heading + FRAC_PI_2).abs() < 1e-12);
        assert!(h.at(0.6).position.x > 0.0);
    }

    #[test]
    fn a_straight_walker_keeps_its_speed_and_stops_at_the_goal() {
        let h = ScriptedHuman::new(v(0.0, 6.1), v(0.0, -1.0), 1.09);
        let s = h.at(2.0);
        assert!((s.position - v(0.0, 6.1 - 2.18)).norm() < 1e-12);
        assert!((s.heading + FRAC_PI_2).abs() < 1e-12);
        assert_eq!(h.at(100.0).position, v(0.0, -1.0));
    }

    #[test]
    fn a_pause_stands_still_then_walks_on() {
        let mut h = ScriptedHuman::new(v(0.0, 0.0), v(10.0, 0.0), 1.0);
        h.pause = Some((2.0, 3.0));
        assert!((h.at(2.0).position.x - 2.0).abs() < 1e-12);
        assert!((h.at(4.5).position.x - 2.0).abs() < 1e-12);
        assert!((h.at(6.0).position.x - 3.0).abs() < 1e-12);
    }

    #[test]
    fn recorded_tracks_interpolate_and_exist_only_between_annotations() {
        let text =
            "780\t1.0\t8.46\t3.59\n790\t1.0\t9.57\t3.79\n800 1.0 10.67 3.99\n800 2.0 13.64 5.8\n";
        let tracks = parse_eth(text, Path::new("x.txt")).expect("parses");
        assert_eq!(tracks.len(), 2);
        let t = &tracks[0];
        assert_eq!(t.ped_id, 1);
        assert!((t.first_t() - 31.2).abs() < 1e-12);
        let mid = t.at(31.4);
        assert!(mid.present);
        assert!((mid.position - v(9.015, 3.69)).norm() < 1e-9);
        assert!((mid.heading - libm::atan2(0.2, 1.11)).abs() < 1e-12);
        assert!(!t.at(31.0).present);
        assert!(!t.at(32.1).present);
        let moved = t.transformed(31.2, v(-8.46, -3.59), FRAC_PI_2);
        let s = moved.at(0.0);
        assert!(s.present && s.position.norm() < 1e-9);
        assert!((moved.at(0.1).heading - (libm::atan2(0.2, 1.11) + FRAC_PI_2)).abs() < 1e-9);
    }

    /// A person walking a gentle curve at 1.2 m/s for 8 s, standing 3 s, then walking off at an angle, sampled
    /// every `dt` s.
    fn curving_walk(dt: f64) -> Track {
        let at = |t: f64| -> Vector2<f64> {
            if t <= 8.0 {
                v(1.2 * t, 0.8 * libm::sin(0.25 * t))
            } else if t <= 11.0 {
                v(9.6, 0.8 * libm::sin(2.0))
            } else {
                v(9.6, 0.8 * libm::sin(2.0)) + v(-0.6, 0.9) * (t - 11.0)
            }
        };
        let n = (16.0 / dt).round() as usize;
        let points = (0..=n)
            .map(|k| {
                let t = k as f64 * dt;
                TrackPoint { t, position: at(t) }
            })
            .collect();
        Track::new(7, points)
    }

    #[test]
    fn headings_from_motion_do_not_depend_on_the_sampling_rate() {
        // 2.5 Hz as ETH/UCY annotates, and 100 Hz (1.2 cm a sample, under the 2 cm a step needs).
        let slow = curving_walk(0.4);
        let fast = curving_walk(0.01);
        let mut worst = 0.0f64;
        for k in 0..1600 {
            let t = k as f64 * 0.01 + 0.005;
            if (t - 11.0).abs() < 0.4 {
                // The 2.5 Hz annotation interval holding the setting off: its chord already points the
                // new way at 10.8 s, which no rate-independent rule can match.
                continue;
            }
            let (a, b) = (slow.at(t), fast.at(t));
            assert!(a.present && b.present, "t {t}");
            let diff = angle_between(a.heading, b.heading);
            worst = worst.max(diff);
            assert!(
                diff < 3f64.to_radians(),
                "t {t}: 2.5 Hz {} vs 100 Hz {}",
                a.heading,
                b.heading
            );
        }
        // Standing (8 to 11 s) keeps the heading of the curve's end, at both rates.
        let end = libm::atan2(0.8 * 0.25 * libm::cos(2.0), 1.2);
        assert!(angle_between(fast.at(10.0).heading, end) < 2f64.to_radians());
        assert!(angle_between(slow.at(10.0).heading, end) < 2f64.to_radians());
        // Walking off: the new direction.
        let off = libm::atan2(0.9, -0.6);
        assert!(angle_between(fast.at(13.0).heading, off) < 1e-6);
        assert!(angle_between(slow.at(13.0).heading, off) < 1e-6);
        assert!(worst > 0.0, "the curve makes the rates differ a little");
    }

    fn angle_between(a: f64, b: f64) -> f64 {
        onav_nav::law::wrap(a - b).abs()
    }

    #[test]
    fn a_malformed_line_is_refused_naming_file_and_line() {
        let err = parse_eth(
            "780 1.0 8.46 3.59\n790 1.0 abc 3.79\n",
            Path::new("data/eth.txt"),
        )
        .expect_err("refused")
        .to_string();
        assert!(err.starts_with("data/eth.txt:2:"), "{err}");
        assert!(err.contains("abc"), "{err}");
        let err = parse_eth("780 1.0 8.46\n", Path::new("e.txt"))
            .expect_err("refused")
            .to_string();
        assert!(err.starts_with("e.txt:1:"), "{err}");
    }
}
