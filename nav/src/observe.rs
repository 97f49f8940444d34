//! From a mocap frame to the law's observation: the robot body by name, the humans, planar poses.
//!
//! Headings come from the body's unit quaternion as the yaw `atan2(2 (w z + x y), 1 - 2 (y² + z²))`, computed
//! with `libm` so the observation is bit-identical on every machine (nalgebra's `euler_angles` calls the
//! platform's C library). No allocation per frame: humans are written into a caller's fixed buffer.

use crate::law::{Human, RobotPose};
use nalgebra::Vector2;
use onav_bus::{Body, MocapFrame, MAX_BODIES};

/// Which bodies of a frame are the robot and which are humans.
#[derive(Clone, Debug, PartialEq)]
pub struct Observer {
    robot: String,
    humans: Option<Vec<String>>,
}

/// Why a frame gives no usable robot pose (the watchdog turns each into failsafe).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ObserveError {
    /// The robot body is not in the frame.
    #[error("robot body missing from the frame")]
    RobotMissing,
    /// The robot body is flagged not tracked (occluded).
    #[error("robot body not tracked")]
    RobotNotTracked,
    /// The robot's pose has a NaN or infinite number, or a zero quaternion.
    #[error("robot pose not finite")]
    RobotNotFinite,
}

/// The planar yaw of a `[w, x, y, z]` quaternion (any norm > 0), rad.
pub fn yaw_of(quat: &[f64; 4]) -> f64 {
    let [w, x, y, z] = *quat;
    libm::atan2(
        2.0 * (w * z + x * y),
        1.0 - 2.0 * (y * y + z * z) + (w * w + x * x + y * y + z * z - 1.0),
    )
}

/// The unit quaternion `[w, x, y, z]` of a planar yaw.
pub fn quat_of_yaw(yaw: f64) -> [f64; 4] {
    [libm::cos(yaw / 2.0), 0.0, 0.0, libm::sin(yaw / 2.0)]
}

fn pose_is_finite(body: &Body) -> bool {
    let q = &body.quat;
    body.pos.iter().chain(q.iter()).all(|v| v.is_finite())
        && q.iter().map(|v| v * v).sum::<f64>() > 1e-12
}

impl Observer {
    /// The robot is the body named `robot`; humans are the bodies named in `humans`, or every other body when
    /// `humans` is `None`.
    pub fn new(robot: &str, humans: Option<Vec<String>>) -> Observer {
        Observer {
            robot: robot.to_string(),
            humans,
        }
    }

    /// The robot body's name.
    pub fn robot_name(&self) -> &str {
        &self.robot
    }

    fn is_human(&self, body: &Body) -> bool {
        let name = body.name();
        match &self.humans {
            Some(list) => list.iter().any(|h| h == name),
            None => name != self.robot,
        }
    }

    /// The robot's pose and the tracked humans with finite poses (written into `humans`).
    pub fn observe<'a>(
        &self,
        frame: &MocapFrame,
        humans: &'a mut [Human; MAX_BODIES],
    ) -> Result<(RobotPose, &'a [Human]), ObserveError> {
        let robot = frame
            .body_by_name(&self.robot)
            .ok_or(ObserveError::RobotMissing)?;
        if robot.flags & Body::TRACKED == 0 {
            return Err(ObserveError::RobotNotTracked);
        }
        if !pose_is_finite(robot) {
            return Err(ObserveError::RobotNotFinite);
        }
        let pose = RobotPose {
            position: Vector2::new(robot.pos[0], robot.pos[1]),
            theta: yaw_of(&robot.quat),
        };
        let mut n = 0;
        for body in frame.bodies() {
            if body.flags & Body::TRACKED == 0 || !pose_is_finite(body) || !self.is_human(body) {
                continue;
            }
            humans[n] = Human {
                id: i64::from(body.id),
                position: Vector2::new(body.pos[0], body.pos[1]),
                heading: yaw_of(&body.quat),
            };
            n += 1;
        }
        Ok((pose, &humans[..n]))
    }
}

/// An empty human buffer for [`Observer::observe`].
pub const NO_HUMANS: [Human; MAX_BODIES] = [Human {
    id: 0,
    position: Vector2::new(0.0, 0.0),
    heading: 0.0,
}; MAX_BODIES];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_round_trips_through_the_quaternion() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, core::f64::consts::FRAC_PI_2, 3.1] {
            assert!((yaw_of(&quat_of_yaw(yaw)) - yaw).abs() < 1e-12, "{yaw}");
        }
    }

    #[test]
    fn robot_and_humans_are_picked_by_name_and_untracked_ones_skipped() {
        let mut frame = MocapFrame::EMPTY;
        frame.push(Body::tracked(
            0,
            "jackal",
            [1.0, 2.0, 0.0],
            quat_of_yaw(0.3),
        ));
        frame.push(Body::tracked(
            1,
            "alice",
            [3.0, 4.0, 1.7],
            quat_of_yaw(-1.0),
        ));
        let mut hidden = Body::tracked(2, "bob", [5.0, 5.0, 1.7], quat_of_yaw(0.0));
        hidden.flags = Body::OCCLUDED;
        frame.push(hidden);
        frame.push(Body::tracked(
            3,
            "carol",
            [f64::NAN, 5.0, 1.7],
            quat_of_yaw(0.0),
        ));
        let observer = Observer::new("jackal", None);
        let mut buf = NO_HUMANS;
        let (robot, humans) = observer.observe(&frame, &mut buf).expect("robot");
        assert_eq!(robot.position, Vector2::new(1.0, 2.0));
        assert!((robot.theta - 0.3).abs() < 1e-12);
        assert_eq!(humans.len(), 1);
        assert_eq!(humans[0].id, 1);
        assert!((humans[0].heading + 1.0).abs() < 1e-12);

        let listed = Observer::new("jackal", Some(vec!["bob".into()]));
        assert_eq!(listed.observe(&frame, &mut buf).expect("robot").1.len(), 0);
    }

    #[test]
    fn a_robot_in_doubt_is_an_error() {
        let observer = Observer::new("jackal", None);
        let mut buf = NO_HUMANS;
        let frame = MocapFrame::EMPTY;
        assert_eq!(
            observer.observe(&frame, &mut buf).err(),
            Some(ObserveError::RobotMissing)
        );
        let mut frame = MocapFrame::EMPTY;
        frame.push(Body::tracked(
            0,
            "jackal",
            [0.0, f64::INFINITY, 0.0],
            quat_of_yaw(0.0),
        ));
        assert_eq!(
            observer.observe(&frame, &mut buf).err(),
            Some(ObserveError::RobotNotFinite)
        );
        frame.bodies[0].pos = [0.0; 3];
        frame.bodies[0].flags = Body::OCCLUDED;
        assert_eq!(
            observer.observe(&frame, &mut buf).err(),
            Some(ObserveError::RobotNotTracked)
        );
    }
}
