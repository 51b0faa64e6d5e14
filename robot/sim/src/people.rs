//! People in the simulated home: a [`Walker`] crosses a room along
//! waypoints at a walking pace, may stand a while at some of them (swaying a
//! few centimetres, so a standing person is never still), and is a box the
//! cameras render ([`PlacedObject`]) while in the room.
//!
//! Pure: no clocks. Time is seconds on whatever timeline the caller keeps,
//! and a walker is deterministic for its seed.

use crate::render::{PlacedObject, Skin};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

/// A person's body as a box: depth along its local x (the way it faces and
/// walks), shoulder width along its local y, height; metres.
pub const BODY_M: [f64; 3] = [0.30, 0.45, 1.70];

/// Walking speed unless set, m/s.
pub const DEFAULT_SPEED_MPS: f64 = 1.2;

/// Largest sway of a standing person along each horizontal axis, metres.
pub const SWAY_M: f64 = 0.02;

/// Largest turn of a standing person to either side, radians: people
/// standing about turn to whoever they talk to, and gesture.
pub const TURN_RAD: f64 = 0.35;

/// Time a standing person takes to start and to stop swaying, seconds: the
/// sway grows from nothing, so a walker's path is continuous.
const SWAY_RAMP_S: f64 = 0.5;

/// What people wear (before a seeded shade of difference).
const CLOTHES: [[u8; 3]; 12] = [
    [34, 42, 78],    // navy
    [32, 32, 34],    // black
    [112, 112, 118], // grey
    [222, 222, 216], // white
    [62, 84, 122],   // denim
    [86, 92, 52],    // olive
    [112, 34, 44],   // maroon
    [190, 170, 136], // beige
    [42, 82, 54],    // forest green
    [188, 148, 44],  // mustard
    [176, 42, 40],   // red
    [34, 110, 112],  // teal
];

/// Why a walk was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WalkerError {
    /// No waypoints.
    #[error("a walk needs at least one waypoint")]
    NoWaypoints,
    /// A waypoint with a NaN or infinite coordinate.
    #[error("waypoint {0} is not finite")]
    Waypoint(usize),
    /// A speed that is not positive and finite.
    #[error("walking speed must be positive and finite, got {0} m/s")]
    Speed(f64),
    /// A pause at a waypoint the walk does not have.
    #[error("no waypoint {index} to pause at (the walk has {count})")]
    NoSuchWaypoint {
        /// The waypoint asked for.
        index: usize,
        /// How many the walk has.
        count: usize,
    },
    /// A pause that is negative or not finite.
    #[error("pause must be non-negative and finite, got {0} s")]
    Pause(f64),
    /// A start time that is not finite.
    #[error("start time must be finite, got {0} s")]
    Start(f64),
}

/// A person walking through a room: from the first waypoint (at the start
/// time) to the last, at a steady speed, standing for a while at any
/// waypoint given a pause, then gone.
#[derive(Debug, Clone, PartialEq)]
pub struct Walker {
    waypoints_m: Vec<[f64; 2]>,
    pauses_s: Vec<f64>,
    speed_mps: f64,
    start_s: f64,
    rgb: [u8; 3],
    sway_hz: [f64; 2],
    sway_phase: [f64; 2],
    /// Heading of each leg (radians, counter-clockwise from +x); a leg of
    /// no length keeps the heading walked before it (or the next one).
    headings: Vec<f64>,
    /// When the walker reaches each waypoint, seconds after the start.
    arrive_s: Vec<f64>,
}

impl Walker {
    /// A walk through `waypoints_m` (x, y on the floor, metres) at
    /// [`DEFAULT_SPEED_MPS`] from time 0, with no pauses; `seed` draws the
    /// clothing colour and the sway.
    pub fn new(waypoints_m: Vec<[f64; 2]>, seed: u64) -> Result<Self, WalkerError> {
        if waypoints_m.is_empty() {
            return Err(WalkerError::NoWaypoints);
        }
        if let Some(i) = waypoints_m
            .iter()
            .position(|w| !(w[0].is_finite() && w[1].is_finite()))
        {
            return Err(WalkerError::Waypoint(i));
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let base = CLOTHES[(rng.next_u64() % CLOTHES.len() as u64) as usize];
        let rgb = base
            .map(|c| (f64::from(c) + (rng.random::<f64>() - 0.5) * 20.0).clamp(0.0, 255.0) as u8);
        let sway_hz = [
            0.25 + 0.15 * rng.random::<f64>(),
            0.41 + 0.15 * rng.random::<f64>(),
        ];
        let sway_phase = [
            std::f64::consts::TAU * rng.random::<f64>(),
            std::f64::consts::TAU * rng.random::<f64>(),
        ];
        let n = waypoints_m.len();
        let mut walker = Self {
            pauses_s: vec![0.0; n],
            speed_mps: DEFAULT_SPEED_MPS,
            start_s: 0.0,
            rgb,
            sway_hz,
            sway_phase,
            headings: headings(&waypoints_m),
            arrive_s: Vec::new(),
            waypoints_m,
        };
        walker.schedule();
        Ok(walker)
    }

    /// The same walk at `speed_mps`.
    pub fn with_speed(mut self, speed_mps: f64) -> Result<Self, WalkerError> {
        if !(speed_mps.is_finite() && speed_mps > 0.0) {
            return Err(WalkerError::Speed(speed_mps));
        }
        self.speed_mps = speed_mps;
        self.schedule();
        Ok(self)
    }

    /// The same walk standing `pause_s` at waypoint `waypoint` (swaying).
    pub fn with_pause(mut self, waypoint: usize, pause_s: f64) -> Result<Self, WalkerError> {
        if !(pause_s.is_finite() && pause_s >= 0.0) {
            return Err(WalkerError::Pause(pause_s));
        }
        let count = self.waypoints_m.len();
        let Some(p) = self.pauses_s.get_mut(waypoint) else {
            return Err(WalkerError::NoSuchWaypoint {
                index: waypoint,
                count,
            });
        };
        *p = pause_s;
        self.schedule();
        Ok(self)
    }

    /// The same walk starting at `start_s`.
    pub fn with_start(mut self, start_s: f64) -> Result<Self, WalkerError> {
        if !start_s.is_finite() {
            return Err(WalkerError::Start(start_s));
        }
        self.start_s = start_s;
        Ok(self)
    }

    fn schedule(&mut self) {
        let w = &self.waypoints_m;
        let mut t = 0.0;
        self.arrive_s.clear();
        for i in 0..w.len() {
            if i > 0 {
                let leg = (w[i][0] - w[i - 1][0]).hypot(w[i][1] - w[i - 1][1]);
                t += self.pauses_s[i - 1] + leg / self.speed_mps;
            }
            self.arrive_s.push(t);
        }
    }

    /// The waypoints, metres.
    pub fn waypoints_m(&self) -> &[[f64; 2]] {
        &self.waypoints_m
    }

    /// Walking speed, m/s.
    pub fn speed_mps(&self) -> f64 {
        self.speed_mps
    }

    /// When the walker appears at the first waypoint, seconds.
    pub fn start_s(&self) -> f64 {
        self.start_s
    }

    /// When the walker leaves from the last waypoint (after any pause there), seconds.
    pub fn end_s(&self) -> f64 {
        self.start_s
            + self.arrive_s[self.arrive_s.len() - 1]
            + self.pauses_s[self.pauses_s.len() - 1]
    }

    /// The clothing colour.
    pub fn rgb(&self) -> [u8; 3] {
        self.rgb
    }

    /// The person's body at time `t_s`: a [`BODY_M`] box on the floor
    /// (z = 0) facing the way they walk (or last walked, while standing);
    /// `None` before the start and after [`Walker::end_s`].
    pub fn at(&self, t_s: f64) -> Option<PlacedObject> {
        // Also refuses NaN.
        if !(t_s >= self.start_s && t_s <= self.end_s()) {
            return None;
        }
        let t = t_s - self.start_s;
        let w = &self.waypoints_m;
        let last = w.len() - 1;
        for i in 0..=last {
            let stand = t - self.arrive_s[i];
            if stand <= self.pauses_s[i] || i == last {
                let heading = if i == 0 {
                    self.headings.first().copied().unwrap_or(0.0)
                } else {
                    self.headings[i - 1]
                };
                let sway = self.sway(stand.max(0.0), self.pauses_s[i]);
                return Some(body(
                    [w[i][0] + sway[0], w[i][1] + sway[1]],
                    heading + sway[2],
                    self.rgb,
                ));
            }
            let leg_s = self.arrive_s[i + 1] - self.arrive_s[i] - self.pauses_s[i];
            let walked = stand - self.pauses_s[i];
            if walked < leg_s {
                let f = (walked / leg_s).clamp(0.0, 1.0);
                let p = [
                    w[i][0] + (w[i + 1][0] - w[i][0]) * f,
                    w[i][1] + (w[i + 1][1] - w[i][1]) * f,
                ];
                return Some(body(p, self.headings[i], self.rgb));
            }
        }
        None
    }

    /// Sway `stand_s` into a pause of `pause_s`: metres along x and y, and
    /// the turn, radians.
    fn sway(&self, stand_s: f64, pause_s: f64) -> [f64; 3] {
        if pause_s <= 0.0 {
            return [0.0, 0.0, 0.0];
        }
        let envelope = (stand_s / SWAY_RAMP_S)
            .min((pause_s - stand_s) / SWAY_RAMP_S)
            .clamp(0.0, 1.0);
        let [x, y] = [0, 1].map(|k| {
            SWAY_M
                * envelope
                * (std::f64::consts::TAU * self.sway_hz[k] * stand_s + self.sway_phase[k]).sin()
        });
        let turn = TURN_RAD
            * envelope
            * (std::f64::consts::TAU * self.sway_hz[0] * 0.4 * stand_s + self.sway_phase[1]).sin();
        [x, y, turn]
    }
}

fn headings(w: &[[f64; 2]]) -> Vec<f64> {
    let legs: Vec<Option<f64>> = w
        .windows(2)
        .map(|p| {
            let (dx, dy) = (p[1][0] - p[0][0], p[1][1] - p[0][1]);
            (dx.hypot(dy) > 1e-9).then(|| dy.atan2(dx))
        })
        .collect();
    let first = legs.iter().flatten().next().copied().unwrap_or(0.0);
    let mut heading = first;
    legs.iter()
        .map(|l| {
            heading = l.unwrap_or(heading);
            heading
        })
        .collect()
}

fn body(xy: [f64; 2], heading: f64, rgb: [u8; 3]) -> PlacedObject {
    PlacedObject {
        class: "person".into(),
        base_m: [xy[0], xy[1], 0.0],
        size_m: BODY_M,
        yaw_rad: heading,
        rgb,
        skin: Skin::none(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Scene;
    use homeseek_search::camera::View;
    use homeseek_search::map::HomeMap;
    use std::f64::consts::FRAC_PI_2;

    /// Across the room along x, then up along y.
    fn walk() -> Walker {
        Walker::new(vec![[0.5, 1.0], [3.5, 1.0], [3.5, 3.0]], 7).unwrap()
    }

    fn xy(p: &PlacedObject) -> [f64; 2] {
        [p.base_m[0], p.base_m[1]]
    }

    fn near(a: [f64; 2], b: [f64; 2], tol: f64) -> bool {
        (a[0] - b[0]).hypot(a[1] - b[1]) <= tol
    }

    #[test]
    fn walks_the_path_at_its_speed_facing_the_way_it_goes() {
        let w = walk();
        assert_eq!(w.speed_mps(), DEFAULT_SPEED_MPS);
        let at = |t: f64| w.at(t).unwrap();
        assert!(near(xy(&at(0.0)), [0.5, 1.0], 1e-12));
        // 3 m along x takes 2.5 s.
        assert!(near(xy(&at(1.25)), [2.0, 1.0], 1e-9));
        assert!(near(xy(&at(2.5)), [3.5, 1.0], 1e-9));
        assert!(near(xy(&at(3.5)), [3.5, 2.2], 1e-9));
        assert!((at(1.0).yaw_rad - 0.0).abs() < 1e-12);
        assert!((at(3.0).yaw_rad - FRAC_PI_2).abs() < 1e-12);
        let b = at(1.0);
        assert_eq!(
            (b.class.as_str(), b.size_m, b.base_m[2]),
            ("person", BODY_M, 0.0)
        );
        assert!((w.end_s() - (2.5 + 2.0 / 1.2)).abs() < 1e-12);
        // Slower, and later.
        let w = walk().with_speed(0.6).unwrap().with_start(10.0).unwrap();
        assert!(w.at(9.99).is_none());
        assert!(near(xy(&w.at(12.5).unwrap()), [2.0, 1.0], 1e-9));
        assert!((w.end_s() - (10.0 + 5.0 + 2.0 / 0.6)).abs() < 1e-9);
    }

    #[test]
    fn stands_at_a_waypoint_for_its_pause() {
        let w = walk().with_pause(1, 3.0).unwrap();
        // Arrives at 2.5 s, stands until 5.5 s, facing the way it came.
        for t in [2.5, 3.0, 4.0, 5.0, 5.5] {
            let b = w.at(t).unwrap();
            assert!(near(xy(&b), [3.5, 1.0], 0.03), "{t}: {:?}", b.base_m);
            // Facing the way it came, turning a little to either side.
            assert!(b.yaw_rad.abs() <= TURN_RAD + 1e-12, "{t}: {}", b.yaw_rad);
        }
        assert!(near(xy(&w.at(6.5).unwrap()), [3.5, 2.2], 1e-9));
        assert!((w.end_s() - (5.5 + 2.0 / 1.2)).abs() < 1e-12);
        // A pause at the start: stands there before setting off.
        let w = walk().with_pause(0, 2.0).unwrap();
        assert!(near(xy(&w.at(1.0).unwrap()), [0.5, 1.0], 0.03));
        assert!(near(xy(&w.at(3.25).unwrap()), [2.0, 1.0], 1e-9));
    }

    #[test]
    fn a_standing_person_sways_a_little_and_never_stands_still() {
        let w = walk().with_pause(1, 6.0).unwrap();
        let mut largest: f64 = 0.0;
        let mut previous: Option<[f64; 2]> = None;
        // Every frame at 30 fps strictly inside the pause.
        for k in 1..180 {
            let t = 2.5 + f64::from(k) / 30.0;
            let p = xy(&w.at(t).unwrap());
            let off = (p[0] - 3.5).hypot(p[1] - 1.0);
            assert!(
                off <= SWAY_M * std::f64::consts::SQRT_2 + 1e-12,
                "{t}: {off}"
            );
            largest = largest.max(off);
            if let Some(q) = previous {
                assert_ne!(p, q, "{t}: the same pose two frames running");
            }
            previous = Some(p);
        }
        assert!(largest > 0.01, "{largest}");
        // The path stays continuous into and out of the pause.
        assert!(near(xy(&w.at(2.5 + 1e-6).unwrap()), [3.5, 1.0], 1e-4));
        assert!(near(xy(&w.at(8.5 - 1e-6).unwrap()), [3.5, 1.0], 1e-4));
        // And a camera sees it: two frames with the same noise still differ.
        let map = HomeMap::parse(
            "name = \"r\"\n[room]\nwidth_m = 4.0\ndepth_m = 4.0\nheight_m = 2.5\n\
             [[light]]\nname = \"l\"\nx_m = 2.0\ny_m = 2.0\nz_m = 2.4\n",
            "t",
        )
        .unwrap();
        let view = View::looking_at([0.3, 0.3, 1.6], [3.5, 1.0, 0.9], 0.8, 160, 120);
        let frame = |t: f64| {
            let mut s = Scene::new(&map);
            s.place(w.at(t).unwrap());
            s.render(&view, &mut Xoshiro256PlusPlus::seed_from_u64(1))
        };
        assert_ne!(frame(4.0), frame(4.5));
    }

    #[test]
    fn leaves_at_the_end_and_is_not_there_before_the_start() {
        let w = walk().with_pause(2, 1.0).unwrap().with_start(5.0).unwrap();
        assert!(w.at(4.999).is_none());
        assert!(w.at(5.0).is_some());
        let end = w.end_s();
        assert!((end - (5.0 + 2.5 + 2.0 / 1.2 + 1.0)).abs() < 1e-9);
        assert!(near(xy(&w.at(end).unwrap()), [3.5, 3.0], 1e-9));
        assert!(near(xy(&w.at(end - 0.5).unwrap()), [3.5, 3.0], 0.03));
        assert!(w.at(end + 1e-6).is_none());
        assert!(w.at(f64::NAN).is_none());
        assert!(w.at(f64::INFINITY).is_none());
    }

    #[test]
    fn the_same_seed_walks_the_same_walk() {
        let a = walk().with_pause(1, 2.0).unwrap();
        let b = walk().with_pause(1, 2.0).unwrap();
        for k in 0..60 {
            let t = f64::from(k) * 0.1;
            assert_eq!(a.at(t), b.at(t));
        }
        let colours: std::collections::HashSet<[u8; 3]> = (0..20)
            .map(|s| Walker::new(vec![[0.0, 0.0]], s).unwrap().rgb())
            .collect();
        assert!(colours.len() > 5, "{colours:?}");
        let sways: Vec<Option<PlacedObject>> = (0..2)
            .map(|s| {
                Walker::new(vec![[3.5, 1.0]], s)
                    .unwrap()
                    .with_pause(0, 6.0)
                    .unwrap()
                    .at(3.0)
            })
            .collect();
        assert_ne!(sways[0].as_ref().map(xy), sways[1].as_ref().map(xy));
    }

    #[test]
    fn a_leg_of_no_length_keeps_the_heading() {
        let w = Walker::new(vec![[0.0, 0.0], [0.0, 2.0], [0.0, 2.0], [1.0, 2.0]], 1).unwrap();
        assert!((w.at(0.5).unwrap().yaw_rad - FRAC_PI_2).abs() < 1e-12);
        let t_turn = 2.0 / 1.2;
        assert!((w.at(t_turn).unwrap().yaw_rad - FRAC_PI_2).abs() < 1e-12);
        assert!(w.at(t_turn + 0.4).unwrap().yaw_rad.abs() < 1e-12);
        // One waypoint: there for its pause, facing +x.
        let w = Walker::new(vec![[1.0, 1.0]], 1)
            .unwrap()
            .with_pause(0, 2.0)
            .unwrap();
        assert!(w.at(1.0).unwrap().yaw_rad.abs() <= TURN_RAD);
        assert_eq!(w.at(0.0).unwrap().yaw_rad, 0.0);
        assert!(w.at(2.1).is_none());
    }

    #[test]
    fn refuses_walks_that_cannot_be_walked() {
        assert_eq!(Walker::new(vec![], 0), Err(WalkerError::NoWaypoints));
        assert_eq!(
            Walker::new(vec![[0.0, 0.0], [f64::NAN, 1.0]], 0),
            Err(WalkerError::Waypoint(1))
        );
        assert_eq!(walk().with_speed(0.0), Err(WalkerError::Speed(0.0)));
        assert!(walk().with_speed(f64::INFINITY).is_err());
        assert_eq!(walk().with_pause(1, -1.0), Err(WalkerError::Pause(-1.0)));
        assert_eq!(
            walk().with_pause(3, 1.0),
            Err(WalkerError::NoSuchWaypoint { index: 3, count: 3 })
        );
        assert!(walk().with_start(f64::NAN).is_err());
    }
}
