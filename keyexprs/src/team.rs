//! Team search messages (Tier 3, chapter 6, section 6.1), on the search
//! session's keys `search/<search_id>/…`: an agent's intent before it moves
//! (TeamIntent, the POIM), the look itself after it observes (TeamLook, the
//! ORM), its withdrawal (TeamLeave), where it is (AgentPose), a coarse
//! picture of its belief (BeliefSnapshot), and the session's log of looks
//! (TeamLooks). A look travels as its geometry and sensor: every receiver
//! recomputes its field from the shared map, so messages stay small.

use serde::{Deserialize, Serialize};

use crate::codec::{at_most, bad, messages, position, range, short, Checks, Wire};
use crate::error::WireError;
use crate::ids::Id;

messages!(
    TeamIntent,
    TeamLook,
    TeamLeave,
    TeamLooks,
    AgentPose,
    BeliefSnapshot
);

/// Most looks one TeamLooks reply carries (a session's log).
pub const MAX_TEAM_LOOKS: usize = 4096;
/// Widest observation field, in cells either side of the centre.
pub const MAX_HALF_CELLS: u32 = 500;
/// Longest look an intent may claim, seconds.
pub const MAX_INTENT_S: f64 = 120.0;
/// Largest belief snapshot, bytes of `mass`.
pub const MAX_SNAPSHOT_CELLS: usize = 64 * 1024;

/// Where a look is taken from and what it covers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct View {
    /// The camera's optical centre, metres in the map's frame.
    pub eye_m: [f64; 3],
    /// The grid cell the look is centred on (the shared map's grid at the
    /// session's resolution; receivers check it against their grid).
    pub centre: u64,
    /// Half the side of the square field, cells.
    pub half_cells: u32,
    /// Zoom, 0 (widest) to 1 (tightest).
    pub zoom01: f64,
    /// Highest surface the camera sees, metres; absent: no limit.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub max_height_m: Option<f64>,
}

/// A sensor's detection model (as in the agent files).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Detection probability at close range, in full light (0 to 0.95).
    pub pd_max: f64,
    /// Up to this range the range factor is 1, metres.
    pub full_range_m: f64,
    /// At this range it reaches 0, metres.
    pub zero_range_m: f64,
    /// Fraction of `pd_max` lost at the tightest zoom.
    pub zoom_penalty: f64,
    /// What is left of it with no light, 0 to 1.
    pub dark_factor: f64,
    /// Probability of a report where the target is not.
    pub false_alarm: f64,
}

/// An RFID antenna as one inventory round used it: a report carrying one
/// is that round's evidence (its `outcome` whether the target's tag was
/// read), its field the antenna's range and beam, not the look's view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RfidAntenna {
    /// The antenna, metres.
    pub at_m: [f64; 3],
    /// A point on its axis, metres.
    pub toward_m: [f64; 3],
    /// Read range, metres (0 to 20).
    pub range_m: f64,
    /// Half the beam's width around the axis, degrees (0 to 180).
    pub half_beam_deg: f64,
    /// Chance a tag in the field is read in one round (0 to 0.99).
    pub p_read: f64,
    /// Chance of a read from outside the field (above 0, below `p_read`).
    pub false_read: f64,
}

fn check_rfid(r: &RfidAntenna) -> Result<(), WireError> {
    position("rfid.at_m", Some(&r.at_m))?;
    position("rfid.toward_m", Some(&r.toward_m))?;
    if r.at_m.iter().chain(&r.toward_m).any(|x| !x.is_finite()) {
        return Err(bad("rfid.at_m", "every coordinate must be finite"));
    }
    range("rfid.range_m", r.range_m, 1e-9, 20.0)?;
    range("rfid.half_beam_deg", r.half_beam_deg, 1e-9, 180.0)?;
    range("rfid.p_read", r.p_read, 1e-9, 0.99)?;
    range("rfid.false_read", r.false_read, 1e-9, 0.99)?;
    if r.false_read >= r.p_read {
        return Err(bad("rfid.false_read", "must be below p_read"));
    }
    Ok(())
}

/// What a look saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LookOutcome {
    /// Not the target.
    Miss,
    /// Something like it (a hit whose confirming look failed comes as this
    /// look, then a `miss` with the next sequence number).
    Hit,
    /// Confirmed by a second look: the session ends for every agent.
    Found,
}

fn check_view(v: &View) -> Result<(), WireError> {
    position("view.eye_m", Some(&v.eye_m))?;
    if v.eye_m.iter().any(|x| !x.is_finite()) {
        return Err(bad("view.eye_m", "every coordinate must be finite"));
    }
    if v.centre > u64::from(u32::MAX) {
        return Err(bad(
            "view.centre",
            format!("{} is not a grid cell", v.centre),
        ));
    }
    if v.half_cells > MAX_HALF_CELLS {
        return Err(bad(
            "view.half_cells",
            format!("{} is more than {MAX_HALF_CELLS}", v.half_cells),
        ));
    }
    range("view.zoom01", v.zoom01, 0.0, 1.0)?;
    if let Some(h) = v.max_height_m {
        range("view.max_height_m", h, 0.0, 100.0)?;
    }
    Ok(())
}

fn check_detection(d: &Detection) -> Result<(), WireError> {
    range("detection.pd_max", d.pd_max, 1e-9, 0.95)?;
    range("detection.full_range_m", d.full_range_m, 0.0, 1e3)?;
    range("detection.zero_range_m", d.zero_range_m, 0.0, 1e3)?;
    if d.zero_range_m <= d.full_range_m {
        return Err(bad(
            "detection.zero_range_m",
            "must be more than full_range_m",
        ));
    }
    range("detection.zoom_penalty", d.zoom_penalty, 0.0, 1.0)?;
    range("detection.dark_factor", d.dark_factor, 0.0, 1.0)?;
    range("detection.false_alarm", d.false_alarm, 0.0, 1.0)?;
    if d.false_alarm >= d.pd_max {
        return Err(bad("detection.false_alarm", "must be below pd_max"));
    }
    Ok(())
}

fn check_seq(seq: u64) -> Result<(), WireError> {
    if seq == 0 {
        return Err(bad("seq", "sequence numbers start at 1"));
    }
    Ok(())
}

/// `put homeseek/<home>/search/<search_id>/poim/<agent>`: the look an
/// agent has committed to, sent after PLAN and before it moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamIntent {
    /// The session (equals the key's).
    pub search_id: u64,
    /// The agent (equals the key's).
    pub agent: Id,
    /// The sequence number the look's TeamLook will carry (from 1).
    pub seq: u64,
    /// When it committed (the sender's HLC, UNIX ns).
    pub stamp_ns: u64,
    /// The look.
    pub view: View,
    /// Its sensor.
    pub detection: Detection,
    /// How long the sender expects the move and the look to take, real
    /// seconds: receivers hold the intent this long plus 2 s.
    pub for_s: f64,
}

impl Wire for TeamIntent {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        check_seq(self.seq)?;
        c.stamp("stamp_ns", self.stamp_ns)?;
        check_view(&self.view)?;
        check_detection(&self.detection)?;
        range("for_s", self.for_s, 0.0, MAX_INTENT_S)
    }
}

/// `put homeseek/<home>/search/<search_id>/orm/<agent>`: a look taken,
/// sent after OBSERVE; every teammate fuses it once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamLook {
    /// The session (equals the key's).
    pub search_id: u64,
    /// The agent (equals the key's).
    pub agent: Id,
    /// Its sequence number of the look (from 1; one per look).
    pub seq: u64,
    /// When it looked (the sender's HLC, UNIX ns).
    pub stamp_ns: u64,
    /// Where from and what it covered.
    pub view: View,
    /// The sensor.
    pub detection: Detection,
    /// What it saw.
    pub outcome: LookOutcome,
    /// For `found`: where the object is, metres.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub position_m: Option<[f64; 3]>,
    /// For an RFID round taken with the look: its antenna (the report's
    /// field is the antenna's; `outcome` is `hit` for a read of the
    /// target's tag, `miss` for none, never `found`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub rfid: Option<RfidAntenna>,
}

impl Wire for TeamLook {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        check_seq(self.seq)?;
        c.stamp("stamp_ns", self.stamp_ns)?;
        check_view(&self.view)?;
        check_detection(&self.detection)?;
        if let Some(r) = &self.rfid {
            check_rfid(r)?;
            if self.outcome == LookOutcome::Found {
                return Err(bad(
                    "outcome",
                    "an RFID round is a hit or a miss, never found",
                ));
            }
        }
        position("position_m", self.position_m.as_ref())
    }
}

/// `put homeseek/<home>/search/<search_id>/leave/<agent>`: the agent
/// withdraws from the session; its intents go at once.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamLeave {
    /// The session (equals the key's).
    pub search_id: u64,
    /// The agent (equals the key's).
    pub agent: Id,
    /// When (UNIX ns; informational, no future-stamp rule).
    pub stamp_ns: u64,
    /// Why, for people.
    pub reason: String,
}

impl Wire for TeamLeave {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        short("reason", &self.reason, 256)
    }
}

/// The reply on `search/<search_id>/looks`: every look of the session so
/// far, in the order the log heard them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TeamLooks {
    /// The session.
    pub search_id: u64,
    /// Its looks (at most [`MAX_TEAM_LOOKS`]; the oldest go first).
    pub looks: Vec<TeamLook>,
}

impl Wire for TeamLooks {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        at_most("looks", self.looks.len(), MAX_TEAM_LOOKS)?;
        for l in &mut self.looks {
            l.validate(c)?;
        }
        Ok(())
    }
}

/// `put homeseek/<home>/search/<search_id>/pose/<agent>`: where the agent
/// is (a robot drives; a PTZ head stands on its mount).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentPose {
    /// The session.
    pub search_id: u64,
    /// The agent.
    pub agent: Id,
    /// When (UNIX ns).
    pub stamp_ns: u64,
    /// Its position (a robot's base centre, a head's eye), metres.
    pub position_m: [f64; 3],
    /// Its footprint's radius, metres (0 for a fixed head): teammates keep
    /// off this disc.
    pub radius_m: f64,
}

impl Wire for AgentPose {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        position("position_m", Some(&self.position_m))?;
        range("radius_m", self.radius_m, 0.0, 2.0)
    }
}

/// `put homeseek/<home>/search/<search_id>/belief/<agent>`: a coarse
/// picture of the agent's belief, at most once a second: the probability
/// in each of `nx × ny` columns of side `cell_m`, as a byte per column
/// (0 nothing, 255 the most of any column, which is `max`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeliefSnapshot {
    /// The session.
    pub search_id: u64,
    /// The agent.
    pub agent: Id,
    /// When (UNIX ns).
    pub stamp_ns: u64,
    /// Columns along x.
    pub nx: u32,
    /// Columns along y.
    pub ny: u32,
    /// Column side, metres.
    pub cell_m: f64,
    /// Probability of the fullest column.
    pub max: f64,
    /// Its residual (the probability the object is still unfound where it sees).
    pub residual: f64,
    /// One byte per column, rows of `nx` from y = 0 (at most 64 KiB).
    #[serde(with = "serde_bytes_compat")]
    pub mass: Vec<u8>,
}

impl Wire for BeliefSnapshot {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        at_most("mass", self.mass.len(), MAX_SNAPSHOT_CELLS)?;
        if u64::from(self.nx) * u64::from(self.ny) != self.mass.len() as u64 {
            return Err(bad(
                "mass",
                format!(
                    "has {} bytes, not nx × ny = {}",
                    self.mass.len(),
                    u64::from(self.nx) * u64::from(self.ny)
                ),
            ));
        }
        range("cell_m", self.cell_m, 1e-3, 10.0)?;
        range("max", self.max, 0.0, 1.0)?;
        range("residual", self.residual, 0.0, 1.0)
    }
}

/// A byte string on the wire (CBOR major type 2) rather than an array.
mod serde_bytes_compat {
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a byte string")
            }
            fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
                Ok(v.to_vec())
            }
            fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(v)
            }
        }
        d.deserialize_bytes(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DecodeCtx, Message};

    fn look() -> TeamLook {
        TeamLook {
            search_id: 7,
            agent: "robot-1".parse().unwrap(),
            seq: 3,
            stamp_ns: 1_700_000_000_000_000_000,
            view: View {
                eye_m: [6.0, 3.0, 0.8],
                centre: 12_345,
                half_cells: 25,
                zoom01: 0.0,
                max_height_m: Some(1.3),
            },
            detection: Detection {
                pd_max: 0.9,
                full_range_m: 1.0,
                zero_range_m: 3.0,
                zoom_penalty: 0.0,
                dark_factor: 0.5,
                false_alarm: 0.01,
            },
            outcome: LookOutcome::Miss,
            position_m: None,
            rfid: None,
        }
    }

    #[test]
    fn an_rfid_round_is_a_hit_or_a_miss_with_a_sane_antenna() {
        let mut l = look();
        l.rfid = Some(RfidAntenna {
            at_m: [1.0, 1.0, 0.5],
            toward_m: [1.0, 2.0, 0.5],
            range_m: 1.2,
            half_beam_deg: 35.0,
            p_read: 0.7,
            false_read: 0.02,
        });
        let back = TeamLook::decode(&l.encode(), &DecodeCtx::trusting())
            .unwrap()
            .msg;
        assert_eq!(back, l);
        let refused = |l: &TeamLook| {
            TeamLook::decode(&l.encode(), &DecodeCtx::trusting())
                .unwrap_err()
                .to_string()
        };
        let mut found = l.clone();
        found.outcome = LookOutcome::Found;
        assert!(refused(&found).contains("outcome"));
        let mut wide = l.clone();
        wide.rfid.as_mut().unwrap().p_read = 1.0;
        assert!(refused(&wide).contains("rfid.p_read"));
        let mut sure = l;
        sure.rfid.as_mut().unwrap().false_read = 0.8;
        assert!(refused(&sure).contains("rfid.false_read"));
    }

    #[test]
    fn a_look_round_trips_in_a_few_hundred_bytes() {
        let l = look();
        let bytes = l.encode();
        assert!(bytes.len() < 400, "{} bytes", bytes.len());
        let back = TeamLook::decode(&bytes, &DecodeCtx::trusting())
            .unwrap()
            .msg;
        assert_eq!(back, l);
    }

    #[test]
    fn bad_looks_are_refused_by_field() {
        type Breaks = Box<dyn Fn(&mut TeamLook)>;
        let cases: Vec<(&str, Breaks)> = vec![
            ("seq", Box::new(|l| l.seq = 0)),
            ("view.zoom01", Box::new(|l| l.view.zoom01 = 1.5)),
            ("view.half_cells", Box::new(|l| l.view.half_cells = 10_000)),
            ("view.eye_m[0]", Box::new(|l| l.view.eye_m[0] = 1e9)),
            ("detection.pd_max", Box::new(|l| l.detection.pd_max = 0.99)),
            (
                "detection.zero_range_m",
                Box::new(|l| l.detection.zero_range_m = 0.5),
            ),
            (
                "detection.false_alarm",
                Box::new(|l| l.detection.false_alarm = 0.95),
            ),
        ];
        for (field, break_it) in cases {
            let mut l = look();
            break_it(&mut l);
            let e = TeamLook::decode(&l.encode(), &DecodeCtx::trusting()).unwrap_err();
            assert_eq!(e.field.as_deref(), Some(field), "{e}");
        }
    }

    #[test]
    fn a_snapshot_must_hold_nx_by_ny_bytes() {
        let s = BeliefSnapshot {
            search_id: 1,
            agent: "ptz-1".parse().unwrap(),
            stamp_ns: 1,
            nx: 4,
            ny: 2,
            cell_m: 0.1,
            max: 0.5,
            residual: 0.9,
            mass: vec![0; 7],
        };
        let e = BeliefSnapshot::decode(&s.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert_eq!(e.field.as_deref(), Some("mass"));
        let ok = BeliefSnapshot {
            mass: vec![9; 8],
            ..s
        };
        let back = BeliefSnapshot::decode(&ok.encode(), &DecodeCtx::trusting())
            .unwrap()
            .msg;
        assert_eq!(back, ok);
    }
}
