//! The ROS 2 messages a robot agent speaks, laid out field for field as
//! their `.msg` definitions and CDR-encoded as ROS 2 sends them (OMG CDR,
//! little-endian, with its 4-byte encapsulation header; the `cdr` crate):
//! `geometry_msgs/msg/Twist` (what it commands), `nav_msgs/msg/Odometry`
//! (where the base is), `sensor_msgs/msg/Image` and
//! `sensor_msgs/msg/CompressedImage` (what its camera sees). Decoding
//! validates: a pose that is not a number, a quaternion of no length, an
//! image whose rows do not fit its data or whose encoding is not one this
//! agent reads, are refused naming the field.

use cdr::{CdrLe, Infinite};
use homeseek_search::camera::Frame;
use homeseek_search::drive::Pose2;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Why a ROS 2 message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {detail}")]
pub struct RosMsgError {
    /// The message type, and the field at fault where one is.
    pub what: String,
    /// Why.
    pub detail: String,
}

fn refused(what: impl Into<String>, detail: impl Into<String>) -> RosMsgError {
    RosMsgError {
        what: what.into(),
        detail: detail.into(),
    }
}

/// CDR strings read as the sequence of bytes they are on the wire (a
/// u32 length counting the NUL, the bytes, the NUL), so that a length
/// prefix larger than the message is refused when the bytes run out
/// instead of being allocated first (the `cdr` crate's own string reader
/// allocates the length it is given before it checks it).
mod ros_string {
    use serde::de::{Deserializer, Error, SeqAccess, Visitor};
    use serde::Serializer;

    pub fn serialize<S: Serializer>(v: &str, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(v)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<String, D::Error> {
        struct Bytes;
        impl<'de> Visitor<'de> for Bytes {
            type Value = String;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a CDR string")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut a: A) -> Result<String, A::Error> {
                // At most what serde's own cautious preallocation allows.
                let mut b = Vec::with_capacity(a.size_hint().unwrap_or(0).min(4096));
                while let Some(c) = a.next_element::<u8>()? {
                    b.push(c);
                }
                if b.pop() != Some(0) {
                    return Err(A::Error::custom("a string without its NUL"));
                }
                String::from_utf8(b)
                    .map_err(|e| A::Error::custom(format!("a string that is not UTF-8: {e}")))
            }
        }
        d.deserialize_seq(Bytes)
    }
}

/// The largest message it decodes, bytes (a 4K RGB frame fits).
pub const MAX_MSG_BYTES: usize = 64 << 20;

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds.
    pub nanosec: u32,
}

impl Time {
    /// From UNIX ns.
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: (ns / 1_000_000_000) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// The frame it is in.
    #[serde(with = "ros_string")]
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`: `linear` m/s, `angular` rad/s, in the base's frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// m/s.
    pub linear: Vector3,
    /// rad/s.
    pub angular: Vector3,
}

impl Twist {
    /// A differential base's command: forward `v_m_s`, turning `w_rad_s`.
    pub fn planar(v_m_s: f64, w_rad_s: f64) -> Self {
        Self {
            linear: Vector3 {
                x: v_m_s,
                ..Vector3::default()
            },
            angular: Vector3 {
                z: w_rad_s,
                ..Vector3::default()
            },
        }
    }
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// z, m.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation by `yaw_rad` about +z.
    pub fn yaw(yaw_rad: f64) -> Self {
        Self {
            z: (yaw_rad / 2.0).sin(),
            w: (yaw_rad / 2.0).cos(),
            ..Self::default()
        }
    }

    /// Its rotation about +z, radians (a base's heading); the same for
    /// any length of the quaternion.
    pub fn to_yaw(self) -> f64 {
        let Self { x, y, z, w } = self;
        (2.0 * (w * z + x * y)).atan2(w * w + x * x - y * y - z * z)
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// A 6×6 row-major covariance, `float64[36]` (a fixed array: no length on the wire).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Self([0.0; 36])
    }
}

impl Serialize for Covariance {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 float64")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = a
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, V)
    }
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The velocity.
    pub twist: Twist,
    /// Its covariance.
    pub covariance: Covariance,
}

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the pose's frame (`odom`, or `map` where the robot localises).
    pub header: Header,
    /// The base's frame.
    #[serde(with = "ros_string")]
    pub child_frame_id: String,
    /// Where the base is.
    pub pose: PoseWithCovariance,
    /// How it moves.
    pub twist: TwistWithCovariance,
}

impl Odometry {
    /// The base's planar pose in the odometry's frame, refused where it is
    /// not a number or its orientation has no length.
    pub fn planar(&self) -> Result<Pose2, RosMsgError> {
        let p = self.pose.pose.position;
        let q = self.pose.pose.orientation;
        if ![p.x, p.y, p.z].iter().all(|v| v.is_finite()) {
            return Err(refused(
                "nav_msgs/msg/Odometry pose.pose.position",
                format!("({}, {}, {}) is not a position", p.x, p.y, p.z),
            ));
        }
        let n = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
        if !(n.is_finite() && (0.5..2.0).contains(&n)) {
            return Err(refused(
                "nav_msgs/msg/Odometry pose.pose.orientation",
                format!("its length is {n}, not 1"),
            ));
        }
        Ok(Pose2 {
            x_m: p.x,
            y_m: p.y,
            yaw_rad: q.to_yaw(),
        })
    }
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    /// Stamp and the camera's frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`rgb8`, `bgr8`, `mono8`, … of `sensor_msgs/image_encodings`).
    #[serde(with = "ros_string")]
    pub encoding: String,
    /// Whether multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes a row.
    pub step: u32,
    /// The pixels, `step × height` bytes.
    pub data: Vec<u8>,
}

/// The largest frame side it takes, pixels.
pub const MAX_SIDE_PX: u32 = 8192;

impl Image {
    /// As an RGB frame: `rgb8`, `bgr8` and `mono8` are read; any other
    /// encoding, or rows that do not fit the data, are refused by field.
    pub fn to_frame(&self) -> Result<Frame, RosMsgError> {
        let what = |f: &str| format!("sensor_msgs/msg/Image {f}");
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 || w > MAX_SIDE_PX || h > MAX_SIDE_PX {
            return Err(refused(
                what("width/height"),
                format!("{w} × {h} px: give 1 to {MAX_SIDE_PX} each"),
            ));
        }
        let channels: u32 = match self.encoding.as_str() {
            "rgb8" | "bgr8" => 3,
            "mono8" => 1,
            other => {
                return Err(refused(
                    what("encoding"),
                    format!("`{other}` is not read (send rgb8, bgr8 or mono8)"),
                ))
            }
        };
        if self.step < w * channels {
            return Err(refused(
                what("step"),
                format!(
                    "{} bytes is less than a row of {w} {} pixels",
                    self.step, self.encoding
                ),
            ));
        }
        let need = self.step as usize * h as usize;
        if self.data.len() < need {
            return Err(refused(
                what("data"),
                format!(
                    "{} bytes, and {h} rows of {} need {need}",
                    self.data.len(),
                    self.step
                ),
            ));
        }
        let mut rgb = Vec::with_capacity(w as usize * h as usize * 3);
        for row in self.data.chunks(self.step as usize).take(h as usize) {
            let row = &row[..(w * channels) as usize];
            match self.encoding.as_str() {
                "rgb8" => rgb.extend_from_slice(row),
                "bgr8" => row
                    .chunks_exact(3)
                    .for_each(|p| rgb.extend_from_slice(&[p[2], p[1], p[0]])),
                _ => row
                    .iter()
                    .for_each(|g| rgb.extend_from_slice(&[*g, *g, *g])),
            }
        }
        Ok(Frame {
            width: w,
            height: h,
            rgb,
            depth_m: Vec::new(),
        })
    }
}

/// `sensor_msgs/msg/CompressedImage`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and the camera's frame.
    pub header: Header,
    /// `jpeg` or `png` (image_transport may add what it compressed).
    #[serde(with = "ros_string")]
    pub format: String,
    /// The compressed bytes.
    pub data: Vec<u8>,
}

/// The CDR bytes of `msg`, with the little-endian encapsulation header.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    // Only a size limit could fail, and there is none.
    cdr::serialize::<_, _, CdrLe>(msg, Infinite).unwrap_or_default()
}

/// `msg` of type `what` from its CDR bytes (either endianness), refused
/// when it does not decode or is larger than [`MAX_MSG_BYTES`].
pub fn decode<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, RosMsgError> {
    if bytes.len() > MAX_MSG_BYTES {
        return Err(refused(
            what,
            format!("{} bytes is more than {MAX_MSG_BYTES}", bytes.len()),
        ));
    }
    cdr::deserialize_from::<_, T, _>(bytes, cdr::size::Bounded(bytes.len() as u64))
        .map_err(|e| refused(what, format!("not its CDR: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_twist_is_the_header_and_six_little_endian_doubles() {
        let b = encode(&Twist::planar(0.25, -0.5));
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(b.len(), 4 + 48);
        assert_eq!(f64::from_le_bytes(b[4..12].try_into().unwrap()), 0.25);
        assert_eq!(f64::from_le_bytes(b[44..52].try_into().unwrap()), -0.5);
        let t: Twist = decode(&b, "geometry_msgs/msg/Twist").unwrap();
        assert_eq!(t, Twist::planar(0.25, -0.5));
    }

    /// The bytes rosbags (a pure-Python ROS 2 library) gives the same
    /// message: strings with their NUL and alignment counted from after
    /// the encapsulation header.
    #[test]
    fn odometry_is_laid_out_as_ros2s_cdr() {
        let o = Odometry {
            header: Header {
                stamp: Time { sec: 1, nanosec: 2 },
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            ..Odometry::default()
        };
        let b = encode(&o);
        assert_eq!(b.len(), 724);
        let want: [u8; 48] = [
            0x00, 0x01, 0x00, 0x00, 0x01, 0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x05, 0x00,
            0x00, 0x00, 0x6f, 0x64, 0x6f, 0x6d, 0x00, 0x00, 0x00, 0x00, 0x0a, 0x00, 0x00, 0x00,
            0x62, 0x61, 0x73, 0x65, 0x5f, 0x6c, 0x69, 0x6e, 0x6b, 0x00, 0x00, 0x00, 0x00, 0x00,
            0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
        ];
        assert_eq!(&b[..48], &want);
    }

    #[test]
    fn odometry_roundtrips_and_gives_the_planar_pose() {
        let o = Odometry {
            header: Header {
                stamp: Time::from_ns(1_700_000_000_123_000_000),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            pose: PoseWithCovariance {
                pose: Pose {
                    position: Point {
                        x: 1.5,
                        y: -0.25,
                        z: 0.0,
                    },
                    orientation: Quaternion::yaw(2.0),
                },
                covariance: Covariance([0.5; 36]),
            },
            twist: TwistWithCovariance::default(),
        };
        let back: Odometry = decode(&encode(&o), "nav_msgs/msg/Odometry").unwrap();
        assert_eq!(back, o);
        let p = back.planar().unwrap();
        assert_eq!((p.x_m, p.y_m), (1.5, -0.25));
        assert!((p.yaw_rad - 2.0).abs() < 1e-12);
        // A quaternion a little long still gives its heading.
        let q = Quaternion::yaw(1.2);
        let long = Quaternion {
            z: q.z * 1.2,
            w: q.w * 1.2,
            ..q
        };
        assert!((long.to_yaw() - 1.2).abs() < 1e-9);
        let mut bad = o.clone();
        bad.pose.pose.orientation = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert!(bad.planar().unwrap_err().what.contains("orientation"));
        bad.pose.pose.position.x = f64::NAN;
        assert!(bad.planar().unwrap_err().what.contains("position"));
    }

    #[test]
    fn images_are_read_by_encoding_and_bad_ones_refused_by_field() {
        let img = Image {
            height: 1,
            width: 2,
            encoding: "bgr8".into(),
            step: 8,
            data: vec![1, 2, 3, 4, 5, 6, 0, 0],
            ..Image::default()
        };
        let back: Image = decode(&encode(&img), "sensor_msgs/msg/Image").unwrap();
        assert_eq!(back.to_frame().unwrap().rgb, vec![3, 2, 1, 6, 5, 4]);
        let e = Image {
            encoding: "yuv422".into(),
            ..img.clone()
        };
        assert!(e.to_frame().unwrap_err().what.contains("encoding"));
        let e = Image {
            data: vec![0; 5],
            ..img.clone()
        };
        assert!(e.to_frame().unwrap_err().what.contains("data"));
        let e = Image { step: 4, ..img };
        assert!(e.to_frame().unwrap_err().what.contains("step"));
    }

    #[test]
    fn a_big_endian_message_is_read_too() {
        let b = cdr::serialize::<_, _, cdr::CdrBe>(&Twist::planar(0.1, 0.2), Infinite).unwrap();
        assert_eq!(&b[..2], &[0, 0]);
        let t: Twist = decode(&b, "geometry_msgs/msg/Twist").unwrap();
        assert_eq!(t, Twist::planar(0.1, 0.2));
    }

    /// A string's length prefix says 4 GiB in a 30-byte message: refused
    /// when the bytes run out (`tests/ros2_alloc.rs` checks nothing large
    /// was allocated).
    #[test]
    fn regression_a_string_longer_than_its_message_is_refused() {
        let mut b = vec![0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, 0xff, 0xff, 0xff, 0xff];
        b.extend_from_slice(b"odom\0\0\0\0\0\0\0\0\0\0");
        let e = decode::<Odometry>(&b, "nav_msgs/msg/Odometry").unwrap_err();
        assert!(e.to_string().starts_with("nav_msgs/msg/Odometry"), "{e}");
        // A string without its NUL, or not UTF-8, is refused too.
        let h = |s: &[u8]| {
            let mut b = vec![0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
            b.extend_from_slice(&(s.len() as u32).to_le_bytes());
            b.extend_from_slice(s);
            b
        };
        assert!(decode::<Header>(&h(b"odom"), "std_msgs/msg/Header").is_err());
        assert!(decode::<Header>(&h(b"\xff\0"), "std_msgs/msg/Header").is_err());
        assert_eq!(
            decode::<Header>(&h(b"odom\0"), "std_msgs/msg/Header")
                .unwrap()
                .frame_id,
            "odom"
        );
    }

    #[test]
    fn garbage_is_refused_naming_the_type() {
        let e = decode::<Odometry>(&[0, 1, 0, 0, 7], "nav_msgs/msg/Odometry").unwrap_err();
        assert!(e.to_string().starts_with("nav_msgs/msg/Odometry"), "{e}");
    }
}
