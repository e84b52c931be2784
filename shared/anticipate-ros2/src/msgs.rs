//! The stock ROS 2 messages our topics become (docs/ros2.md), as serde
//! types in the field order of their `.msg` definitions, which is what
//! CDR encodes: `std_msgs`, `sensor_msgs` and `geometry_msgs` of Jazzy, no
//! interface package of our own. Pure: what a sample becomes is a function
//! of the sample and its stamp, tested without DDS.

use anticipate_contract::samples::{
    AdaptiveSample, ControlSample, DetectionSample, DriveSample, ENCODING_MONO8, ENCODING_RGB8,
    EventSample, FrameHeader, Header as OurHeader, MeasuredSample, PerceptSample, TruthSample,
};
use anticipate_model::camera::Encoding;
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// `ns` since the time base's zero (saturating at i32's seconds).
    pub fn from_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    /// Back to ns (a negative time is 0).
    pub fn ns(&self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3Stamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct Vector3Stamped {
    pub header: Header,
    pub vector: Vector3,
}

/// `sensor_msgs/msg/Image`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

/// `sensor_msgs/msg/Image` as it is read (a rosbag2's): the pixels
/// borrowed from the message's bytes, not copied.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[allow(missing_docs)] // the fields of the .msg, by their names
pub struct ImageView<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(borrow)]
    pub data: &'a [u8],
}

impl Image {
    /// The image as it is read, its pixels borrowed.
    pub fn view(&self) -> ImageView<'_> {
        ImageView {
            header: self.header.clone(),
            height: self.height,
            width: self.width,
            encoding: self.encoding.clone(),
            is_bigendian: self.is_bigendian,
            step: self.step,
            data: &self.data,
        }
    }
}

impl ImageView<'_> {
    /// The image's layout, checked as a reader of ours checks a `frame`
    /// (mono8, rgb8 or bgr8; `step` and the bytes agreeing with the size):
    /// its header as sent (`stride` its `step`, `u_applied` given) and
    /// whether it is bgr8; else what is wrong, naming it.
    pub fn layout(&self, u_applied: [f64; 2]) -> Result<(FrameHeader, bool), String> {
        let (enc, bgr) = match self.encoding.as_str() {
            "mono8" => (ENCODING_MONO8, false),
            "rgb8" => (ENCODING_RGB8, false),
            "bgr8" => (ENCODING_RGB8, true),
            other => {
                return Err(format!(
                    "encoding {other:?} is not one we read (mono8, rgb8, bgr8)"
                ));
            }
        };
        if self.is_bigendian > 1 {
            return Err(format!("is_bigendian is {}", self.is_bigendian));
        }
        let as_sent = FrameHeader {
            width: self.width,
            height: self.height,
            stride: self.step,
            encoding: enc,
            u_applied,
            ..Default::default()
        };
        as_sent.check(self.data.len()).map_err(|e| format!("{e}"))?;
        Ok((as_sent, bgr))
    }
}

/// The bytes of one packed row of a frame `as_sent` (width times the
/// encoding's bytes a pixel).
fn row_bytes(as_sent: &FrameHeader) -> usize {
    as_sent.width as usize * as_sent.encoding().map_or(1, Encoding::channels)
}

/// Whether the pixels of an image `ImageView::layout` made `as_sent` (and
/// found bgr8 or not) can go out as they are: rows packed, not bgr8.
pub fn is_packed(as_sent: &FrameHeader, bgr: bool) -> bool {
    !bgr && as_sent.stride as usize == row_bytes(as_sent)
}

/// The pixels `data` of an image `ImageView::layout` passed as `as_sent`,
/// rows packed into `out` (cleared first; one copy), bgr8 as rgb8, and its
/// header so packed.
pub fn pack(data: &[u8], as_sent: &FrameHeader, bgr: bool, out: &mut Vec<u8>) -> FrameHeader {
    let row = row_bytes(as_sent);
    out.clear();
    out.reserve(row * as_sent.height as usize);
    for r in data
        .chunks_exact(as_sent.stride as usize)
        .take(as_sent.height as usize)
    {
        out.extend_from_slice(&r[..row]);
    }
    if bgr {
        for p in out.chunks_exact_mut(3) {
            p.swap(0, 2);
        }
    }
    FrameHeader {
        stride: row as u32,
        ..*as_sent
    }
}

/// The frame of every state, control and parameter: the image plane.
pub const PLANE_FRAME: &str = "anticipate_image_plane";
/// The frame of the camera's images.
pub const CAMERA_FRAME: &str = "anticipate_camera";
/// The two axes of the image plane, as `JointState` names them.
pub const AXES: [&str; 2] = ["axis1", "axis2"];

/// A ROS 2 message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// `sensor_msgs/msg/JointState`.
    JointState,
    /// `geometry_msgs/msg/Vector3Stamped`.
    Vector3Stamped,
    /// `sensor_msgs/msg/Image`.
    Image,
}

impl Kind {
    /// Package and name, as DDS's type name is made of them.
    pub fn type_name(self) -> (&'static str, &'static str) {
        match self {
            Kind::JointState => ("sensor_msgs", "JointState"),
            Kind::Vector3Stamped => ("geometry_msgs", "Vector3Stamped"),
            Kind::Image => ("sensor_msgs", "Image"),
        }
    }
}

/// How a ROS 2 topic is delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// The sensor-data profile: best effort, keep last 5 (states, frames).
    SensorData,
    /// Reliable, keep last 100 (events: none may be lost).
    Reliable,
}

/// One ROS 2 topic of ours: its name under the prefix, type and QoS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosTopic {
    /// The name under `--prefix`, e.g. `drive` or `adaptive/alpha`.
    pub name: &'static str,
    /// Its message type.
    pub kind: Kind,
    /// Its delivery.
    pub qos: Qos,
}

const fn topic(name: &'static str, kind: Kind) -> RosTopic {
    RosTopic {
        name,
        kind,
        qos: Qos::SensorData,
    }
}

/// A message of one of our ROS 2 topics.
#[derive(Debug, Clone, PartialEq)]
pub enum Msg {
    /// A state.
    Joint(JointState),
    /// A vector or scalars.
    Vector(Vector3Stamped),
    /// A frame.
    Image(Image),
}

/// What each of our samples becomes on ROS 2: its topics (`TOPICS`, in the
/// order `to_ros` returns their messages).
pub trait ToRos {
    /// The ROS 2 topics of this sample type.
    const TOPICS: &'static [RosTopic];
    /// One message for each of `TOPICS`, stamped `stamp`.
    fn to_ros(&self, stamp: Time) -> Vec<Msg>;
}

fn header(stamp: Time, frame: &str) -> Header {
    Header {
        stamp,
        frame_id: frame.to_owned(),
    }
}

/// A state `[vel1, vel2, pos1, pos2]` with a per-axis `effort` (a control
/// or the learned parameters; empty for none).
fn joint(stamp: Time, x: &[f64; 4], effort: &[f64]) -> Msg {
    Msg::Joint(JointState {
        header: header(stamp, PLANE_FRAME),
        name: AXES.iter().map(|a| (*a).to_owned()).collect(),
        position: vec![x[2], x[3]],
        velocity: vec![x[0], x[1]],
        effort: effort.to_vec(),
    })
}

fn vector(stamp: Time, x: f64, y: f64, z: f64) -> Msg {
    Msg::Vector(Vector3Stamped {
        header: header(stamp, PLANE_FRAME),
        vector: Vector3 { x, y, z },
    })
}

/// The command a pan-tilt on ROS 2 takes from a live run: u's two
/// components in the image plane's units as x and y (z 0), stamped with
/// the image it answers (docs/ros2.md, "A live camera").
pub fn pan_tilt(stamp: Time, u: [f64; 2]) -> Vector3Stamped {
    Vector3Stamped {
        header: header(stamp, PLANE_FRAME),
        vector: Vector3 {
            x: u[0],
            y: u[1],
            z: 0.0,
        },
    }
}

impl ToRos for DriveSample {
    const TOPICS: &'static [RosTopic] = &[topic("drive", Kind::JointState)];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![joint(stamp, &self.x, &self.u_applied)]
    }
}

impl ToRos for TruthSample {
    const TOPICS: &'static [RosTopic] = &[
        topic("truth/ball", Kind::JointState),
        topic("truth/camera", Kind::JointState),
        topic("truth/theta", Kind::Vector3Stamped),
    ];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![
            joint(stamp, &self.ball, &[]),
            joint(stamp, &self.camera, &[]),
            vector(stamp, self.theta[0], self.theta[1], f64::from(self.segment)),
        ]
    }
}

impl ToRos for MeasuredSample {
    const TOPICS: &'static [RosTopic] = &[topic("measured", Kind::JointState)];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![joint(stamp, &self.x, &self.u_applied)]
    }
}

impl ToRos for PerceptSample {
    const TOPICS: &'static [RosTopic] = &[topic("percept", Kind::JointState)];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![joint(stamp, &self.x_tau, &self.u_tau)]
    }
}

impl ToRos for AdaptiveSample {
    const TOPICS: &'static [RosTopic] = &[
        topic("adaptive", Kind::JointState),
        topic("adaptive/alpha", Kind::Vector3Stamped),
    ];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![
            joint(stamp, &self.ystar, &self.alpha),
            vector(stamp, self.alpha[0], self.alpha[1], self.v),
        ]
    }
}

impl ToRos for ControlSample {
    const TOPICS: &'static [RosTopic] = &[
        topic("anticipated", Kind::JointState),
        topic("control", Kind::Vector3Stamped),
    ];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![
            joint(stamp, &self.y, &self.u),
            vector(stamp, self.u[0], self.u[1], 0.0),
        ]
    }
}

impl ToRos for DetectionSample {
    const TOPICS: &'static [RosTopic] = &[topic("detection", Kind::Vector3Stamped)];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![vector(stamp, self.b, f64::from(self.event), 0.0)]
    }
}

impl ToRos for EventSample {
    const TOPICS: &'static [RosTopic] = &[RosTopic {
        name: "events",
        kind: Kind::Vector3Stamped,
        qos: Qos::Reliable,
    }];
    fn to_ros(&self, stamp: Time) -> Vec<Msg> {
        vec![vector(stamp, self.b, self.v, self.count as f64)]
    }
}

/// The ROS 2 topic of the camera's frames.
pub const FRAME_TOPIC: RosTopic = topic("frame", Kind::Image);

/// A frame as `sensor_msgs/msg/Image` (mono8 or rgb8, `step` the stride),
/// its pixels copied.
pub fn image(h: &FrameHeader, pixels: &[u8], stamp: Time) -> Image {
    let encoding = match h.encoding() {
        Some(Encoding::Rgb8) => "rgb8",
        _ => "mono8",
    };
    Image {
        header: header(stamp, CAMERA_FRAME),
        height: h.height,
        width: h.width,
        encoding: encoding.to_owned(),
        is_bigendian: 0,
        step: h.stride,
        data: pixels.to_vec(),
    }
}

/// The time base of the stamps (docs/ros2.md): in lock-step the run's own
/// clock, tick k at k periods from zero (what a simulator's `/clock`
/// gives a node with `use_sim_time`), so that the messages are a pure
/// function of the scenario; in real time the Unix time at which the
/// tick's state was published (its `origin_ns`), `unix_minus_mono` being
/// Unix time less CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy)]
pub enum TimeBase {
    /// Lock-step: tick k at k * `period_ns`.
    LockStep {
        /// The period, ns.
        period_ns: u64,
    },
    /// Real time: Unix time of `origin_ns`.
    RealTime {
        /// Unix time less CLOCK_MONOTONIC, ns.
        unix_minus_mono: i128,
    },
}

impl TimeBase {
    /// The stamp of a sample with header `h`.
    pub fn stamp(&self, h: &OurHeader) -> Time {
        Time::from_ns(match *self {
            TimeBase::LockStep { period_ns } => h.tick.saturating_mul(period_ns),
            TimeBase::RealTime { unix_minus_mono } => {
                u64::try_from(i128::from(h.origin_ns) + unix_minus_mono).unwrap_or(0)
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_state_is_a_joint_state_of_the_two_axes_positions_and_velocities_apart() {
        let s = ControlSample {
            y: [1.0, 2.0, 3.0, 4.0],
            u: [5.0, 6.0],
            ..Default::default()
        };
        let m = s.to_ros(Time::from_ns(1_500_000_000));
        assert_eq!(m.len(), ControlSample::TOPICS.len());
        let Msg::Joint(j) = &m[0] else {
            panic!("{m:?}")
        };
        assert_eq!(j.name, ["axis1", "axis2"]);
        assert_eq!(
            (j.position.as_slice(), j.velocity.as_slice()),
            (&[3.0, 4.0][..], &[1.0, 2.0][..])
        );
        assert_eq!(j.effort, [5.0, 6.0]);
        assert_eq!(
            j.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_000
            }
        );
        assert_eq!(m[1], vector(j.header.stamp, 5.0, 6.0, 0.0));
    }

    #[test]
    fn every_sample_makes_one_message_for_each_of_its_topics_of_their_kind() {
        fn check<T: ToRos + Default>() {
            let m = T::default().to_ros(Time::default());
            assert_eq!(m.len(), T::TOPICS.len());
            for (m, t) in m.iter().zip(T::TOPICS) {
                let kind = match m {
                    Msg::Joint(_) => Kind::JointState,
                    Msg::Vector(_) => Kind::Vector3Stamped,
                    Msg::Image(_) => Kind::Image,
                };
                assert_eq!(kind, t.kind, "{}", t.name);
            }
        }
        check::<DriveSample>();
        check::<TruthSample>();
        check::<MeasuredSample>();
        check::<PerceptSample>();
        check::<AdaptiveSample>();
        check::<ControlSample>();
        check::<DetectionSample>();
        check::<EventSample>();
    }

    #[test]
    fn lock_step_stamps_are_the_runs_own_clock_and_real_time_ones_unix_time() {
        let h = OurHeader {
            tick: 250,
            origin_ns: 7,
            ..Default::default()
        };
        let l = TimeBase::LockStep {
            period_ns: 10_000_000,
        };
        assert_eq!(
            l.stamp(&h),
            Time {
                sec: 2,
                nanosec: 500_000_000
            }
        );
        let r = TimeBase::RealTime {
            unix_minus_mono: 1_700_000_000_000_000_000,
        };
        assert_eq!(r.stamp(&h).ns(), 1_700_000_000_000_000_007);
    }
}
