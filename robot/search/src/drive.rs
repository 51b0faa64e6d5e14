//! Driving a differential base along a path by velocity commands: what a
//! real robot's base is sent (a ROS 2 `cmd_vel` Twist), one command each
//! control tick, from its measured pose. [`Follower`] pursues a point a
//! little ahead on the path, turns in place when that point is well off
//! its heading, slows as it nears the end, and at the end turns to face
//! what it is to look at. Every command is within the base's limits
//! ([`DriveLimits`]: the agent file's top speed and turn rate).
//!
//! Pure: no clock, no I/O. The caller ticks it, and owns every safety
//! stop (an e-stop, silent odometry): the follower never decides to keep
//! going on its own.

use std::f64::consts::PI;

use crate::camera::View;

/// A base's pose in the home frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// Position, metres.
    pub x_m: f64,
    /// Position, metres.
    pub y_m: f64,
    /// Heading, radians from +x, anticlockwise.
    pub yaw_rad: f64,
}

/// One velocity command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Twist2 {
    /// Forward speed, m/s (never backwards).
    pub v_m_s: f64,
    /// Turn rate, rad/s, anticlockwise.
    pub w_rad_s: f64,
}

impl Twist2 {
    /// Standing still.
    pub const ZERO: Twist2 = Twist2 {
        v_m_s: 0.0,
        w_rad_s: 0.0,
    };
}

/// What a base may be commanded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveLimits {
    /// Top forward speed, m/s.
    pub speed_m_s: f64,
    /// Top turn rate, rad/s.
    pub turn_rate_rad_s: f64,
}

/// What to do this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Send this command.
    Drive(Twist2),
    /// At the path's end, facing where it should: stop.
    Arrived,
}

/// Why a follower could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriveError {
    /// A limit is not a positive, finite number.
    #[error("{field} {value}: give a positive, finite number")]
    Limit {
        /// Which limit.
        field: &'static str,
        /// What it was.
        value: f64,
    },
    /// The path has no point, or a point that is not finite.
    #[error("the path {0}")]
    Path(&'static str),
}

/// The end counts as reached within this, metres.
pub const ARRIVE_M: f64 = 0.06;
/// Facing counts as done within this, radians (3°).
pub const FACE_RAD: f64 = 3.0 * PI / 180.0;
/// How far ahead on the path it steers for, metres.
const LOOKAHEAD_M: f64 = 0.3;
/// Off by more than this (35°), it turns in place before driving on.
const TURN_IN_PLACE_RAD: f64 = 35.0 * PI / 180.0;
/// Heading gain, 1/s.
const K_TURN: f64 = 2.5;
/// Approach gain, 1/s: the speed falls to zero over the last
/// `speed / K_APPROACH` metres.
const K_APPROACH: f64 = 1.5;
/// The slowest turn it commands while facing, rad/s (a base's deadband).
const MIN_FACE_RAD_S: f64 = 0.15;

/// Follows one path, then faces one point.
#[derive(Debug, Clone)]
pub struct Follower {
    path: Vec<(f64, f64)>,
    /// The path point it steers for.
    next: usize,
    face: Option<(f64, f64)>,
    limits: DriveLimits,
    reached: bool,
}

/// `a` wrapped into (−π, π].
pub fn wrap(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}

impl DriveLimits {
    /// Refuses a limit that is not positive and finite, naming it.
    pub fn check(&self) -> Result<(), DriveError> {
        for (field, value) in [
            ("speed_m_s", self.speed_m_s),
            ("turn_rate_rad_s", self.turn_rate_rad_s),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DriveError::Limit { field, value });
            }
        }
        Ok(())
    }

    /// `t` within the limits (and never backwards).
    pub fn clamp(&self, t: Twist2) -> Twist2 {
        let v = if t.v_m_s.is_finite() { t.v_m_s } else { 0.0 };
        let w = if t.w_rad_s.is_finite() {
            t.w_rad_s
        } else {
            0.0
        };
        Twist2 {
            v_m_s: v.clamp(0.0, self.speed_m_s),
            w_rad_s: w.clamp(-self.turn_rate_rad_s, self.turn_rate_rad_s),
        }
    }
}

impl Follower {
    /// Follows `path` (metres, from near the base to the goal), then turns
    /// to face `face` if given.
    pub fn new(
        path: Vec<(f64, f64)>,
        face: Option<(f64, f64)>,
        limits: DriveLimits,
    ) -> Result<Self, DriveError> {
        limits.check()?;
        if path.is_empty() {
            return Err(DriveError::Path("has no point"));
        }
        let finite = |p: &(f64, f64)| p.0.is_finite() && p.1.is_finite();
        if !path.iter().all(finite) || !face.as_ref().is_none_or(finite) {
            return Err(DriveError::Path("has a point that is not a number"));
        }
        Ok(Self {
            path,
            next: 0,
            face,
            limits,
            reached: false,
        })
    }

    /// The path's end.
    pub fn goal(&self) -> (f64, f64) {
        self.path[self.path.len() - 1]
    }

    /// The command for a base at `pose`.
    pub fn step(&mut self, pose: Pose2) -> Step {
        let dist = |p: (f64, f64)| (p.0 - pose.x_m).hypot(p.1 - pose.y_m);
        let heading_to =
            |p: (f64, f64)| wrap((p.1 - pose.y_m).atan2(p.0 - pose.x_m) - pose.yaw_rad);
        let goal = self.goal();
        if !self.reached && dist(goal) <= ARRIVE_M {
            self.reached = true;
        }
        if !self.reached {
            let last = self.path.len() - 1;
            while self.next < last && dist(self.path[self.next]) < LOOKAHEAD_M {
                self.next += 1;
            }
            let e = heading_to(self.path[self.next]);
            let w = K_TURN * e;
            let t = if e.abs() > TURN_IN_PLACE_RAD {
                Twist2 {
                    v_m_s: 0.0,
                    w_rad_s: w,
                }
            } else {
                Twist2 {
                    v_m_s: (K_APPROACH * dist(goal)).min(self.limits.speed_m_s) * e.cos(),
                    w_rad_s: w,
                }
            };
            return Step::Drive(self.limits.clamp(t));
        }
        let Some(face) = self.face.filter(|f| dist(*f) > 1e-6) else {
            return Step::Arrived;
        };
        let e = heading_to(face);
        if e.abs() <= FACE_RAD {
            return Step::Arrived;
        }
        let w = (K_TURN * e).abs().max(MIN_FACE_RAD_S).copysign(e);
        Step::Drive(self.limits.clamp(Twist2 {
            v_m_s: 0.0,
            w_rad_s: w,
        }))
    }
}

/// A camera fixed on a base: it looks along the base's heading, pitched.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseCamera {
    /// Height of the optical centre, metres.
    pub height_m: f64,
    /// Pitch below the horizon is negative, radians.
    pub pitch_rad: f64,
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
}

impl BaseCamera {
    /// The view of a frame taken with the base at `pose` (home frame).
    pub fn view(&self, pose: Pose2, width: u32, height: u32) -> View {
        let eye = [pose.x_m, pose.y_m, self.height_m];
        let (c, s) = (self.pitch_rad.cos(), self.pitch_rad.sin());
        let target = [
            eye[0] + c * pose.yaw_rad.cos(),
            eye[1] + c * pose.yaw_rad.sin(),
            eye[2] + s,
        ];
        View::looking_at(eye, target, self.hfov_rad, width, height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const LIMITS: DriveLimits = DriveLimits {
        speed_m_s: 0.4,
        turn_rate_rad_s: 1.5,
    };

    /// Drives a unicycle from `start` with the follower's commands at 20 Hz
    /// until it arrives; the pose it ended at, and every command.
    fn drive(mut f: Follower, start: Pose2, ticks: usize) -> (Pose2, Vec<Twist2>, bool) {
        let (mut p, dt, mut sent) = (start, 0.05, Vec::new());
        for _ in 0..ticks {
            match f.step(p) {
                Step::Arrived => return (p, sent, true),
                Step::Drive(t) => {
                    sent.push(t);
                    p.x_m += t.v_m_s * p.yaw_rad.cos() * dt;
                    p.y_m += t.v_m_s * p.yaw_rad.sin() * dt;
                    p.yaw_rad = wrap(p.yaw_rad + t.w_rad_s * dt);
                }
            }
        }
        (p, sent, false)
    }

    #[test]
    fn it_follows_a_bent_path_to_its_end_and_turns_to_face_the_look() {
        let path: Vec<(f64, f64)> = (0..=20)
            .map(|i| (f64::from(i) * 0.05, 0.0))
            .chain((1..=20).map(|i| (1.0, f64::from(i) * 0.05)))
            .collect();
        let f = Follower::new(path, Some((2.0, 1.0)), LIMITS).unwrap();
        let start = Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: PI / 2.0,
        };
        let (end, sent, arrived) = drive(f, start, 2000);
        assert!(arrived, "did not arrive: at {end:?}");
        assert!((end.x_m - 1.0).hypot(end.y_m - 1.0) <= ARRIVE_M, "{end:?}");
        let to_face = (1.0 - end.y_m).atan2(2.0 - end.x_m);
        assert!(
            wrap(end.yaw_rad - to_face).abs() <= FACE_RAD,
            "facing {end:?}"
        );
        assert!(sent.iter().any(|t| t.v_m_s > 0.3), "never went fast");
    }

    #[test]
    fn limits_that_are_not_positive_are_refused_by_name() {
        let bad = DriveLimits {
            speed_m_s: 0.0,
            ..LIMITS
        };
        let e = Follower::new(vec![(0.0, 0.0)], None, bad).unwrap_err();
        assert!(e.to_string().contains("speed_m_s"), "{e}");
        let bad = DriveLimits {
            turn_rate_rad_s: f64::NAN,
            ..LIMITS
        };
        let e = Follower::new(vec![(0.0, 0.0)], None, bad).unwrap_err();
        assert!(e.to_string().contains("turn_rate_rad_s"), "{e}");
        assert!(Follower::new(vec![], None, LIMITS).is_err());
        assert!(Follower::new(vec![(f64::INFINITY, 0.0)], None, LIMITS).is_err());
    }

    #[test]
    fn wrap_keeps_angles_in_the_half_open_circle() {
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!(wrap(0.1) - 0.1 < 1e-12);
        assert!((wrap(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    proptest! {
        /// From anywhere, any heading, to anywhere: it arrives, and no
        /// command exceeds the limits or drives backwards.
        #[test]
        fn every_command_is_within_limits_and_it_arrives(
            x0 in -3.0f64..3.0, y0 in -3.0f64..3.0, yaw0 in -3.2f64..3.2,
            gx in -3.0f64..3.0, gy in -3.0f64..3.0,
            fx in -3.0f64..3.0, fy in -3.0f64..3.0,
        ) {
            let n = 40;
            let path: Vec<(f64, f64)> = (0..=n)
                .map(|i| {
                    let s = f64::from(i) / f64::from(n);
                    (x0 + (gx - x0) * s, y0 + (gy - y0) * s)
                })
                .collect();
            let face = Some((fx, fy)).filter(|f| (f.0 - gx).hypot(f.1 - gy) > 0.3);
            let f = Follower::new(path, face, LIMITS).unwrap();
            let (end, sent, arrived) =
                drive(f, Pose2 { x_m: x0, y_m: y0, yaw_rad: yaw0 }, 4000);
            prop_assert!(arrived, "at {end:?}, goal ({gx}, {gy})");
            for t in &sent {
                prop_assert!(t.v_m_s >= 0.0 && t.v_m_s <= LIMITS.speed_m_s + 1e-12);
                prop_assert!(t.w_rad_s.abs() <= LIMITS.turn_rate_rad_s + 1e-12);
            }
        }
    }

    #[test]
    fn the_cameras_view_looks_along_the_heading_at_its_pitch() {
        let cam = BaseCamera {
            height_m: 0.8,
            pitch_rad: -0.3,
            hfov_rad: 1.0,
        };
        let v = cam.view(
            Pose2 {
                x_m: 1.0,
                y_m: 2.0,
                yaw_rad: std::f64::consts::FRAC_PI_2,
            },
            320,
            240,
        );
        let r = v.ray(160.0, 120.0);
        assert!(
            r[0].abs() < 1e-9 && r[1] > 0.9 && (r[2] - (-0.3f64).sin()).abs() < 1e-9,
            "{r:?}"
        );
        assert_eq!(v.eye_m, [1.0, 2.0, 0.8]);
    }
}
