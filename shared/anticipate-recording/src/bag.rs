//! rosbag2 in: the camera's images (`sensor_msgs/msg/Image`, mono8, rgb8
//! or bgr8) and, optionally, the control that moved the camera
//! (`geometry_msgs/msg/Vector3Stamped`, x and y the two components of u)
//! from a rosbag2 MCAP file (CDR messages, as `ros2 bag record -s mcap`
//! writes them; chunks uncompressed, zstd or lz4). The file is read a
//! piece at a time (mcap_read.rs, no record longer than the file believed),
//! twice: `check` reads every message of the two topics and says what is
//! wrong with the first bad one (its topic and its index among that
//! topic's messages) before anything runs, then `Frames` gives the frames
//! one after the other, each with the control aligned to it
//! (docs/ros2.md): frame k's `u_applied` is the last control stamped before
//! it, as the world's `u(k - 1)` is in a simulated run, and zero before the
//! first.

use anticipate_contract::samples::FrameHeader;
use anticipate_ros2::msgs::{ImageView, Vector3Stamped};
use std::fmt;
use std::path::PathBuf;

/// What a run takes from a bag: the file and its topics.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagSpec {
    /// The rosbag2 MCAP file.
    pub file: PathBuf,
    /// The camera's image topic.
    pub camera: String,
    /// The control's topic, if the bag has one.
    pub control: Option<String>,
}

impl BagSpec {
    /// The bag a scenario's `[source]` names (none for a live camera).
    pub fn of_source(src: &anticipate_model::scenario::SourceConfig) -> Option<Self> {
        Some(Self {
            file: src.bag.clone()?,
            camera: src.camera_topic.clone(),
            control: src.control_topic.clone(),
        })
    }
}

/// Why a bag cannot be run: its file, and the topic and message index
/// where the first problem is (none for the file as a whole).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagError {
    /// The file.
    pub file: PathBuf,
    /// The topic and the index of the message among its messages (from 0).
    pub at: Option<(String, u64)>,
    /// What is wrong.
    pub what: String,
}

impl fmt::Display for BagError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.at {
            Some((topic, i)) => write!(
                f,
                "{}: {topic}, message {i}: {}",
                self.file.display(),
                self.what
            ),
            None => write!(f, "{}: {}", self.file.display(), self.what),
        }
    }
}

impl std::error::Error for BagError {}

/// What `check` found: the camera's frames and the aligned controls.
#[derive(Debug, Clone, PartialEq)]
pub struct BagCheck {
    /// The frames' size and encoding (every frame's: a change is refused).
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// As the bag has it: `mono8`, `rgb8` or `bgr8`.
    pub encoding: String,
    /// The control's messages as (stamp ns, u), in stamp order.
    pub controls: Vec<(u64, [f64; 2])>,
    /// Each frame's stamp, ns, in order (frame k is the run's tick k; at
    /// least one frame).
    pub frame_stamps: Vec<u64>,
}

impl BagCheck {
    /// Frames on the camera's topic.
    pub fn frames(&self) -> u64 {
        self.frame_stamps.len() as u64
    }
}

/// One frame of the bag, ready to be a `frame` sample.
#[derive(Debug, Clone, PartialEq)]
pub struct BagFrame {
    /// Its index on the camera's topic (the run's tick).
    pub index: u64,
    /// Its stamp (`header.stamp`), ns.
    pub stamp_ns: u64,
    /// width, height, stride, encoding and u_applied (the rest of the
    /// header is the run's to fill).
    pub header: FrameHeader,
    /// The pixels, rows packed (stride = width * channels), bgr8 as rgb8.
    pub pixels: Vec<u8>,
}

const IMAGE: &str = "sensor_msgs/msg/Image";
const VECTOR: &str = "geometry_msgs/msg/Vector3Stamped";

/// The CDR payload of a message, decoded (its 4-byte encapsulation header
/// says the byte order).
fn decode<'a, T: serde::Deserialize<'a>>(data: &'a [u8]) -> Result<T, String> {
    let (head, body) = data
        .split_at_checked(4)
        .ok_or_else(|| format!("{} bytes: too short for CDR", data.len()))?;
    let r = match head[..2] {
        [0, 1] => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        [0, 0] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        _ => {
            return Err(format!(
                "encapsulation {:02x}{:02x} is not plain CDR",
                head[0], head[1]
            ));
        }
    };
    r.map(|(v, _)| v)
        .map_err(|e| format!("does not decode: {e}"))
}

/// The frame of a checked image: its rows packed (one copy), bgr8 as rgb8.
fn frame(img: &ImageView<'_>, index: u64, u_applied: [f64; 2]) -> Result<BagFrame, String> {
    let (as_sent, bgr) = img.layout(u_applied)?;
    let mut pixels = Vec::new();
    let header = anticipate_ros2::msgs::pack(img.data, &as_sent, bgr, &mut pixels);
    Ok(BagFrame {
        index,
        stamp_ns: img.header.stamp.ns(),
        header,
        pixels,
    })
}

/// Where a bag's bytes are: its file, or (the fuzz target) memory.
#[derive(Debug, Clone)]
enum Bytes {
    File,
    Memory(std::sync::Arc<[u8]>),
}

/// The messages of `spec`'s two topics, in file order, each with whether
/// it is the camera's and its index among its topic's messages.
fn messages(
    spec: &BagSpec,
    bytes: &Bytes,
) -> Result<
    impl Iterator<Item = Result<(bool, u64, mcap::Message<'static>), BagError>> + use<>,
    BagError,
> {
    let whole = |what: String| BagError {
        file: spec.file.clone(),
        at: None,
        what,
    };
    use std::io::{Read, Seek};
    let (reader, len): (Box<dyn Read>, u64) = match bytes {
        Bytes::File => {
            let mut file =
                std::fs::File::open(&spec.file).map_err(|e| whole(format!("cannot open: {e}")))?;
            let len = file.metadata().map_err(|e| whole(format!("{e}")))?.len();
            let mut magic = [0u8; 8];
            let read = file.read_exact(&mut magic).and_then(|()| file.rewind());
            if read.is_err() || magic != mcap::MAGIC {
                return Err(whole(
                    "is not an MCAP file (no MCAP magic at its start)".into(),
                ));
            }
            (
                Box::new(std::io::BufReader::with_capacity(1 << 20, file)),
                len,
            )
        }
        Bytes::Memory(b) => {
            if !b.starts_with(mcap::MAGIC) {
                return Err(whole(
                    "is not an MCAP file (no MCAP magic at its start)".into(),
                ));
            }
            (
                Box::new(std::io::Cursor::new(std::sync::Arc::clone(b))),
                b.len() as u64,
            )
        }
    };
    let camera = spec.camera.clone();
    let control = spec.control.clone();
    let file_name = spec.file.clone();
    let mut counts = [0u64; 2];
    let msgs = crate::mcap_read::paired(crate::mcap_read::records_from(reader, len));
    Ok(msgs.filter_map(move |m| {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                return Some(Err(BagError {
                    file: file_name.clone(),
                    at: None,
                    what: format!("is not a readable MCAP file: {e}"),
                }));
            }
        };
        let is_camera = m.channel.topic == camera;
        if !is_camera && Some(&m.channel.topic) != control.as_ref() {
            return None;
        }
        let c = &mut counts[usize::from(!is_camera)];
        let i = *c;
        *c += 1;
        Some(Ok((is_camera, i, m)))
    }))
}

/// Reads the whole bag and says whether it can be run: both topics there,
/// of the stock types in CDR, every message decoded, the images of one
/// size and a known encoding, the stamps of each topic going forward.
pub fn check(spec: &BagSpec) -> Result<BagCheck, BagError> {
    check_in(spec, &Bytes::File)
}

/// `check` of a bag in memory (the fuzz target `bag`), `spec.file` only
/// naming it.
pub fn check_bytes(spec: &BagSpec, bytes: std::sync::Arc<[u8]>) -> Result<BagCheck, BagError> {
    check_in(spec, &Bytes::Memory(bytes))
}

fn check_in(spec: &BagSpec, bytes: &Bytes) -> Result<BagCheck, BagError> {
    let at = |topic: &str, i: u64, what: String| BagError {
        file: spec.file.clone(),
        at: Some((topic.to_owned(), i)),
        what,
    };
    if spec.control.as_ref() == Some(&spec.camera) {
        return Err(BagError {
            file: spec.file.clone(),
            at: None,
            what: format!(
                "{} is given as the camera's and the control's topic: they are two, the same topic cannot be both",
                spec.camera
            ),
        });
    }
    let mut found: Option<BagCheck> = None;
    let mut controls: Vec<(u64, [f64; 2])> = Vec::new();
    for m in messages(spec, bytes)? {
        let (is_camera, i, m) = m?;
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        let want = if is_camera { IMAGE } else { VECTOR };
        if schema != want || m.channel.message_encoding != "cdr" {
            return Err(at(
                &topic,
                i,
                format!(
                    "is a {schema:?} in {:?}; a run reads {want} in cdr",
                    m.channel.message_encoding
                ),
            ));
        }
        if !is_camera {
            let v: Vector3Stamped = decode(&m.data).map_err(|e| at(&topic, i, e))?;
            let s = v.header.stamp.ns();
            if controls.last().is_some_and(|(p, _)| s <= *p) {
                return Err(at(
                    &topic,
                    i,
                    format!("its stamp {s} ns is not after the one before it"),
                ));
            }
            if !(v.vector.x.is_finite() && v.vector.y.is_finite()) {
                return Err(at(
                    &topic,
                    i,
                    "a control that is not a finite number".into(),
                ));
            }
            controls.push((s, [v.vector.x, v.vector.y]));
            continue;
        }
        let img: ImageView<'_> = decode(&m.data).map_err(|e| at(&topic, i, e))?;
        img.layout([0.0; 2]).map_err(|e| at(&topic, i, e))?;
        let stamp = img.header.stamp.ns();
        match &mut found {
            None => {
                found = Some(BagCheck {
                    width: img.width,
                    height: img.height,
                    encoding: img.encoding,
                    controls: Vec::new(),
                    frame_stamps: vec![stamp],
                })
            }
            Some(c) => {
                if (img.width, img.height, img.encoding.as_str())
                    != (c.width, c.height, c.encoding.as_str())
                {
                    return Err(at(
                        &topic,
                        i,
                        format!(
                            "{} x {} {}, after {} x {} {} before it: one camera's images do not change size",
                            img.width, img.height, img.encoding, c.width, c.height, c.encoding
                        ),
                    ));
                }
                let last = c.frame_stamps.last().copied().unwrap_or_default();
                if stamp <= last {
                    return Err(at(
                        &topic,
                        i,
                        format!("its stamp {stamp} ns is not after the one before it ({last} ns)"),
                    ));
                }
                c.frame_stamps.push(stamp);
            }
        }
    }
    let mut c = found.ok_or_else(|| BagError {
        file: spec.file.clone(),
        at: None,
        what: format!(
            "has no message on {} (no such topic, or no image on it)",
            spec.camera
        ),
    })?;
    if let Some(t) = &spec.control
        && controls.is_empty()
    {
        return Err(BagError {
            file: spec.file.clone(),
            at: None,
            what: format!("has no message on {t} (no such topic)"),
        });
    }
    c.controls = controls;
    Ok(c)
}

/// The control aligned to a frame stamped `stamp`: the last one stamped
/// before it, zero before the first.
pub fn control_before(controls: &[(u64, [f64; 2])], stamp: u64) -> [f64; 2] {
    let n = controls.partition_point(|(s, _)| *s < stamp);
    n.checked_sub(1).map_or([0.0; 2], |i| controls[i].1)
}

/// The frames of a checked bag, in order.
pub struct Frames {
    inner: Box<dyn Iterator<Item = Result<(bool, u64, mcap::Message<'static>), BagError>>>,
    controls: Vec<(u64, [f64; 2])>,
    file: PathBuf,
    camera: String,
}

impl Frames {
    /// The frames of `spec`, which `check` found to be `checked`.
    pub fn open(spec: &BagSpec, checked: &BagCheck) -> Result<Self, BagError> {
        Self::of(spec, checked, &Bytes::File)
    }

    /// The frames of `spec` from frame `next` on, the bag checked first (a
    /// source that restarts resumes where it was).
    pub fn resume(spec: &BagSpec, next: u64) -> Result<Self, BagError> {
        let mut frames = Self::open(spec, &check(spec)?)?;
        for _ in 0..next {
            frames.next();
        }
        Ok(frames)
    }

    /// The frames of a scenario's `[source]` from frame `next` on (`resume`).
    pub fn for_source(
        src: Option<&anticipate_model::scenario::SourceConfig>,
        next: u64,
    ) -> Result<Self, BagError> {
        let src = src.ok_or_else(|| BagError {
            file: PathBuf::new(),
            at: None,
            what: "the scenario has no [source]".into(),
        })?;
        let spec = BagSpec::of_source(src).ok_or_else(|| BagError {
            file: PathBuf::new(),
            at: None,
            what: "the scenario's [source] names no bag (a live camera)".into(),
        })?;
        Self::resume(&spec, next)
    }

    /// The next frame, which is the run's tick `tick`.
    pub fn frame(&mut self, tick: u64) -> Result<BagFrame, BagError> {
        self.next().unwrap_or_else(|| {
            Err(BagError {
                file: self.file.clone(),
                at: Some((self.camera.clone(), tick)),
                what: "the bag has no such frame".into(),
            })
        })
    }

    /// The frames of a bag in memory that `check_bytes` checked.
    pub fn open_bytes(
        spec: &BagSpec,
        checked: &BagCheck,
        bytes: std::sync::Arc<[u8]>,
    ) -> Result<Self, BagError> {
        Self::of(spec, checked, &Bytes::Memory(bytes))
    }

    fn of(spec: &BagSpec, checked: &BagCheck, bytes: &Bytes) -> Result<Self, BagError> {
        Ok(Self {
            inner: Box::new(messages(spec, bytes)?),
            controls: checked.controls.clone(),
            file: spec.file.clone(),
            camera: spec.camera.clone(),
        })
    }
}

impl BagError {
    /// A bag that fails a stage mid-run (a file changed since it was
    /// checked), as the stage's error.
    pub fn in_stage(self) -> anticipate_ipc::ipc::TransferError {
        anticipate_ipc::ipc::TransferError::Source {
            detail: self.to_string(),
        }
    }
}

impl fmt::Debug for Frames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Frames")
            .field("file", &self.file)
            .field("camera", &self.camera)
            .finish_non_exhaustive()
    }
}

impl Iterator for Frames {
    type Item = Result<BagFrame, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let (is_camera, i, m) = match self.inner.next()? {
                Ok(x) => x,
                Err(e) => return Some(Err(e)),
            };
            if !is_camera {
                continue;
            }
            let at = |what: String| BagError {
                file: self.file.clone(),
                at: Some((self.camera.clone(), i)),
                what,
            };
            // Checked before: an error here is a file changed since.
            let f = decode::<ImageView<'_>>(&m.data).and_then(|img| {
                let u = control_before(&self.controls, img.header.stamp.ns());
                frame(&img, i, u)
            });
            return Some(f.map_err(at));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anticipate_ros2::msgs::{Header, Image, Time, Vector3};

    fn cdr<T: serde::Serialize>(v: &T) -> Vec<u8> {
        let mut out = vec![0, 1, 0, 0];
        out.extend(cdr_encoding::to_vec::<T, byteorder::LittleEndian>(v).unwrap_or_default());
        out
    }

    fn image(stamp_ms: u64, encoding: &str, w: u32, h: u32, channels: u32) -> Image {
        Image {
            header: Header {
                stamp: Time::from_ns(stamp_ms * 1_000_000),
                frame_id: "camera".into(),
            },
            height: h,
            width: w,
            encoding: encoding.into(),
            is_bigendian: 0,
            step: w * channels + 2,
            data: (0..(w * channels + 2) * h).map(|i| i as u8).collect(),
        }
    }

    fn control(stamp_ms: u64, x: f64) -> Vector3Stamped {
        Vector3Stamped {
            header: Header {
                stamp: Time::from_ns(stamp_ms * 1_000_000),
                frame_id: String::new(),
            },
            vector: Vector3 { x, y: -x, z: 0.0 },
        }
    }

    /// A rosbag2-like MCAP: `(topic, schema, cdr bytes)` in file order.
    fn bag(dir: &std::path::Path, msgs: &[(&str, &str, Vec<u8>)]) -> BagSpec {
        let file = dir.join("bag.mcap");
        let out = std::fs::File::create(&file).unwrap_or_else(|e| panic!("{e}"));
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .create(std::io::BufWriter::new(out))
            .unwrap_or_else(|e| panic!("{e}"));
        let mut channels = std::collections::BTreeMap::new();
        for (i, (topic, schema, data)) in msgs.iter().enumerate() {
            let id = *channels.entry(*topic).or_insert_with(|| {
                let s = w.add_schema(schema, "ros2msg", b"").unwrap_or(0);
                w.add_channel(s, topic, "cdr", &Default::default())
                    .unwrap_or(0)
            });
            let header = mcap::records::MessageHeader {
                channel_id: id,
                sequence: i as u32,
                log_time: i as u64,
                publish_time: i as u64,
            };
            w.write_to_known_channel(&header, data)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        w.finish().unwrap_or_else(|e| panic!("{e}"));
        BagSpec {
            file,
            camera: "/camera/image_raw".into(),
            control: Some("/pan_tilt/cmd".into()),
        }
    }

    const CAM: &str = "/camera/image_raw";
    const CTL: &str = "/pan_tilt/cmd";

    #[test]
    fn a_bag_gives_its_frames_packed_with_the_control_stamped_before_each() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let spec = bag(
            dir.path(),
            &[
                (CAM, IMAGE, cdr(&image(0, "bgr8", 4, 3, 3))),
                (CTL, VECTOR, cdr(&control(0, 1.5))),
                (CAM, IMAGE, cdr(&image(10, "bgr8", 4, 3, 3))),
                (CTL, VECTOR, cdr(&control(10, 2.5))),
                (CAM, IMAGE, cdr(&image(20, "bgr8", 4, 3, 3))),
            ],
        );
        let c = check(&spec).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            (c.frames(), c.width, c.height, c.encoding.as_str()),
            (3, 4, 3, "bgr8")
        );
        assert_eq!(c.frame_stamps, [0, 10_000_000, 20_000_000]);
        let frames: Vec<BagFrame> = Frames::open(&spec, &c)
            .unwrap_or_else(|e| panic!("{e}"))
            .collect::<Result<_, _>>()
            .unwrap_or_else(|e| panic!("{e}"));
        let u: Vec<[f64; 2]> = frames.iter().map(|f| f.header.u_applied).collect();
        assert_eq!(u, [[0.0, 0.0], [1.5, -1.5], [2.5, -2.5]]);
        let f = &frames[1];
        assert_eq!((f.index, f.stamp_ns), (1, 10_000_000));
        assert_eq!(
            (f.header.stride, f.header.encoding),
            (12, anticipate_contract::samples::ENCODING_RGB8)
        );
        // Rows packed (the bag's 2 bytes of padding gone), blue and red swapped.
        assert_eq!(f.pixels.len(), 36);
        assert_eq!(&f.pixels[..6], &[2, 1, 0, 5, 4, 3]);
        assert_eq!(&f.pixels[12..15], &[16, 15, 14]);
    }

    fn refused(msgs: &[(&str, &str, Vec<u8>)]) -> BagError {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        match check(&bag(dir.path(), msgs)) {
            Ok(c) => panic!("taken: {c:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn a_broken_bag_is_refused_naming_the_topic_and_the_message() {
        let good = || cdr(&image(0, "mono8", 4, 3, 1));
        let e = refused(&[
            (CAM, IMAGE, good()),
            (CAM, IMAGE, cdr(&image(10, "yuv422", 4, 3, 2))),
        ]);
        assert_eq!(e.at, Some((CAM.to_owned(), 1)));
        assert!(e.what.contains("\"yuv422\""), "{e}");
        let e = refused(&[
            (CAM, IMAGE, cdr(&image(10, "mono8", 4, 3, 1))),
            (CAM, IMAGE, good()),
        ]);
        assert_eq!(e.at, Some((CAM.to_owned(), 1)));
        assert!(e.what.contains("not after"), "{e}");
        let e = refused(&[(CAM, IMAGE, good()), (CAM, IMAGE, vec![0, 1, 0, 0, 9, 9])]);
        assert_eq!(e.at, Some((CAM.to_owned(), 1)));
        assert!(e.what.contains("does not decode"), "{e}");
        let e = refused(&[(CAM, VECTOR, good())]);
        assert!(e.what.contains(IMAGE), "{e}");
        let e = refused(&[(CTL, VECTOR, cdr(&control(0, 1.0)))]);
        assert_eq!(e.at, None);
        assert!(e.what.contains("no message on /camera/image_raw"), "{e}");
        let e = refused(&[(CAM, IMAGE, good())]);
        assert!(e.what.contains("no message on /pan_tilt/cmd"), "{e}");
        let mut lying = image(10, "mono8", 4, 3, 1);
        lying.data.truncate(5);
        let e = refused(&[(CAM, IMAGE, good()), (CAM, IMAGE, cdr(&lying))]);
        assert_eq!(e.at, Some((CAM.to_owned(), 1)));
        let e = refused(&[
            (CAM, IMAGE, good()),
            (CTL, VECTOR, cdr(&control(5, 1.0))),
            (CTL, VECTOR, cdr(&control(5, 1.0))),
        ]);
        assert_eq!(e.at, Some((CTL.to_owned(), 1)));
        let e = refused(&[
            (CAM, IMAGE, good()),
            (CAM, IMAGE, cdr(&image(10, "mono8", 5, 3, 1))),
        ]);
        assert!(e.what.contains("do not change size"), "{e}");
    }

    #[test]
    fn a_file_that_is_no_mcap_is_refused_as_a_whole() {
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let file = dir.path().join("x.mcap");
        let _ = std::fs::write(&file, b"not a bag at all");
        let spec = BagSpec {
            file,
            camera: CAM.into(),
            control: None,
        };
        let e = check(&spec).err().unwrap_or_else(|| panic!("taken"));
        assert!(e.to_string().contains("is not an MCAP file"), "{e}");
    }
}
