//! The Jackal as a unicycle: x' = v cos(theta), y' = v sin(theta), theta' = omega, with the platform's limits.
//!
//! A command is clamped to the speed limits and its change since the current velocity to the acceleration limits
//! over the command period (the way the Jackal's controller does), then held. The pose is integrated exactly for
//! a held (v, omega) (a circular arc), so advancing in one step or many gives the same pose up to rounding.

use onav_nav::law::{wrap, RobotPose};
use onav_nav::params::PlatformLimits;

/// The simulated robot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jackal {
    /// The pose.
    pub pose: RobotPose,
    /// Forward speed being driven, m/s.
    pub v: f64,
    /// Turn rate being driven, rad/s.
    pub omega: f64,
    /// The platform's limits.
    pub limits: PlatformLimits,
}

impl Jackal {
    /// A robot at rest at `pose`.
    pub fn new(pose: RobotPose, limits: PlatformLimits) -> Jackal {
        Jackal {
            pose,
            v: 0.0,
            omega: 0.0,
            limits,
        }
    }

    /// Takes a velocity command meant for `period_s`: clamped to the speed limits, and its change to the
    /// acceleration limits over the period. Returns what will be driven.
    pub fn command(&mut self, v: f64, omega: f64, period_s: f64) -> (f64, f64) {
        let l = &self.limits;
        let v = if v.is_finite() {
            v.clamp(-l.v_max, l.v_max)
        } else {
            0.0
        };
        let omega = if omega.is_finite() {
            omega.clamp(-l.omega_max, l.omega_max)
        } else {
            0.0
        };
        let dv = l.accel_max * period_s;
        let dw = l.angular_accel_max * period_s;
        self.v += (v - self.v).clamp(-dv, dv);
        self.omega += (omega - self.omega).clamp(-dw, dw);
        (self.v, self.omega)
    }

    /// Integrates the pose over `dt` seconds with the held (v, omega).
    pub fn advance(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let th = self.pose.theta;
        let dth = self.omega * dt;
        let p = &mut self.pose.position;
        if dth.abs() < 1e-9 {
            // Straight (second order in the tiny turn).
            let mid = th + 0.5 * dth;
            p.x += self.v * dt * libm::cos(mid);
            p.y += self.v * dt * libm::sin(mid);
        } else {
            let r = self.v / self.omega;
            p.x += r * (libm::sin(th + dth) - libm::sin(th));
            p.y -= r * (libm::cos(th + dth) - libm::cos(th));
        }
        self.pose.theta = wrap(th + dth);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;
    use nalgebra::Vector2;

    fn at_origin() -> Jackal {
        Jackal::new(
            RobotPose {
                position: Vector2::zeros(),
                theta: 0.0,
            },
            PlatformLimits::JACKAL,
        )
    }

    #[test]
    fn straight_driving_covers_v_dt() {
        let mut j = at_origin();
        j.v = 0.7;
        j.advance(2.0);
        assert!((j.pose.position - Vector2::new(1.4, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn a_held_turn_drives_a_circle_of_radius_v_over_omega() {
        let mut j = at_origin();
        j.v = 1.0;
        j.omega = 0.5;
        for _ in 0..1000 {
            j.advance(PI / 0.5 / 1000.0);
        }
        // Half a circle of radius 2 to the left.
        assert!(
            (j.pose.position - Vector2::new(0.0, 4.0)).norm() < 1e-9,
            "{:?}",
            j.pose.position
        );
        assert!((j.pose.theta.abs() - PI).abs() < 1e-9);
    }

    #[test]
    fn commands_are_held_within_the_platform_limits() {
        let mut j = at_origin();
        assert_eq!(j.command(5.0, -9.0, 0.01), (0.2, -0.25));
        for _ in 0..100 {
            j.command(5.0, -9.0, 0.01);
        }
        assert_eq!((j.v, j.omega), (2.0, -4.0));
        assert_eq!(j.command(f64::NAN, 0.0, 1.0), (0.0, 0.0));
    }
}
