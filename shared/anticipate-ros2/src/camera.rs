//! A live camera and pan-tilt on ROS 2 (docs/ros2.md, "A live camera"):
//! the DDS side of `camera-source` when a scenario's `[source]` names no
//! bag. Its images (`sensor_msgs/msg/Image`, sensor-data QoS) are the run's
//! frames, each given its tick by live.rs's `Ticker`; the controls go out
//! to the pan-tilt as `geometry_msgs/msg/Vector3Stamped` (reliable, keep
//! last 5: best-effort and reliable subscribers both match it), stamped
//! with the image they answer.
//!
//! An image is read out of DDS once (ros2-client's CDR decoding into its
//! `data`); packed rows of mono8 or rgb8 then go into the loaned `frame`
//! sample as they are (one copy, the stage's `send_copy`), bgr8 or rows
//! with padding through a buffer of ours first.

use super::live::{self, Arrival, Ticker};
use super::msgs::{self, Image, Kind, Qos, Time, Vector3Stamped};
use super::node;
use anticipate_contract::samples::{
    FLAG_DEADLINE_MISSED, FLAG_INPUT_REJECTED, FrameHeader, Header,
};
use anticipate_model::Scenario;
use anyhow::{Context as _, anyhow};
use ros2_client::{Node, Publisher, Subscription};
use std::collections::VecDeque;

/// How long the source waits for the camera's first image.
pub const FIRST_IMAGE_S: u64 = 30;

/// Image stamps kept for the controls that answer them.
const STAMPS_KEPT: usize = 256;

/// What the source does next.
#[derive(Debug)]
pub enum Step<'a> {
    /// Send this frame (a blank one, flagged, for a missed tick).
    Frame(FrameHeader, &'a [u8]),
    /// Nothing to send before this time (CLOCK_MONOTONIC ns), unless an
    /// image comes.
    Wait(u64),
}

/// What goes out after the missed ticks before it.
#[derive(Debug)]
enum Ready {
    /// The image, which `accept` took (its header, whether it is bgr8).
    Image(Image, FrameHeader, bool),
    /// A tick whose image was refused: sent blank.
    Refused(FrameHeader),
}

/// The camera's images, ticked, and the pan-tilt (module docs).
pub struct LiveCamera {
    /// Kept for as long as its subscription and publisher.
    _node: Node,
    images: Subscription<Image>,
    pan_tilt: Option<Publisher<Vector3Stamped>>,
    ticker: Ticker,
    /// The scenario's camera, as its frames are sent (rows packed).
    expect: FrameHeader,
    /// Missed ticks to send blank, before `ready`.
    missed: std::ops::Range<u64>,
    ready: Option<Ready>,
    packed: Vec<u8>,
    blank: Vec<u8>,
    /// The last control sent, the next frames' `u_applied`.
    u: [f64; 2],
    /// Recent ticks' image stamps.
    stamps: VecDeque<(u64, Time)>,
    /// When the wait for the first image ends (CLOCK_MONOTONIC ns).
    first_by_ns: u64,
    camera_topic: String,
    /// Controls published, and those DDS refused.
    steered: (u64, u64),
    /// Each image's hop, from its stamp to its frame sent (us; meaningful
    /// when the camera stamps on this host's clock).
    hop_us: hdrhistogram::Histogram<u64>,
    /// The process's CPU time when the first image came (ns).
    cpu_from_ns: Option<u64>,
}

impl LiveCamera {
    /// Subscribes to the scenario's camera and opens its pan-tilt
    /// (`[source]` without a bag, `[camera]`) on ROS 2 domain `domain`; its
    /// first image is tick `first`.
    pub fn open(scenario: &Scenario, domain: u16, first: u64, now_ns: u64) -> anyhow::Result<Self> {
        let src = scenario
            .source
            .as_ref()
            .filter(|s| s.is_live())
            .context("the scenario's [source] names no live camera")?;
        let cam = scenario
            .camera
            .as_ref()
            .context("a live camera needs the scenario's [camera]")?;
        let expect = FrameHeader::for_camera(cam, Header::default(), [0.0; 2]);
        let mut node = node::open(domain, "anticipate_camera_source")?;
        let t = node::topic(&mut node, &src.camera_topic, Kind::Image, Qos::SensorData)?;
        let images = node
            .create_subscription(&t, None)
            .map_err(|e| anyhow!("cannot subscribe to {}: {e:?}", src.camera_topic))?;
        let pan_tilt = match &src.control_topic {
            Some(name) => {
                let t = node::topic(&mut node, name, Kind::Vector3Stamped, Qos::Reliable)?;
                let q = node::qos(Qos::Reliable)
                    .history(ros2_client::qos::History::KeepLast { depth: 5 });
                Some(
                    node.create_publisher(&t, Some(q))
                        .map_err(|e| anyhow!("cannot publish {name}: {e:?}"))?,
                )
            }
            None => None,
        };
        Ok(Self {
            _node: node,
            images,
            pan_tilt,
            ticker: Ticker::new(scenario.time.rate_hz, first),
            blank: vec![0; expect.bytes() as usize],
            expect,
            missed: 0..0,
            ready: None,
            packed: Vec::new(),
            u: [0.0; 2],
            stamps: VecDeque::new(),
            first_by_ns: now_ns + FIRST_IMAGE_S * 1_000_000_000,
            camera_topic: src.camera_topic.clone(),
            steered: (0, 0),
            hop_us: hdrhistogram::Histogram::new_with_bounds(1, 60_000_000, 3)
                .context("a histogram of hops")?,
            cpu_from_ns: None,
        })
    }

    /// The next frame to send at `now_ns`, or when to look again; an error
    /// when no image came within `FIRST_IMAGE_S` of the start.
    pub fn next(&mut self, now_ns: u64) -> anyhow::Result<Step<'_>> {
        while self.missed.is_empty() && self.ready.is_none() {
            match self.images.take() {
                Ok(Some((img, _))) => self.arrived(img, now_ns),
                Ok(None) => break,
                Err(_) => self.ticker.counts.undecodable += 1,
            }
        }
        if let Some(tick) = self.missed.next() {
            return Ok(self.blank(tick, now_ns, FLAG_DEADLINE_MISSED));
        }
        match self.ready.take() {
            Some(Ready::Image(img, h, bgr)) => {
                let h = match msgs::is_packed(&h, bgr) {
                    true => {
                        self.packed = img.data;
                        h
                    }
                    false => msgs::pack(&img.data, &h, bgr, &mut self.packed),
                };
                return Ok(Step::Frame(h, &self.packed));
            }
            Some(Ready::Refused(h)) => return Ok(Step::Frame(h, &self.blank)),
            None => {}
        }
        match self.ticker.give_up(now_ns) {
            Ok(tick) => Ok(self.blank(tick, now_ns, FLAG_DEADLINE_MISSED)),
            Err(Some(deadline)) => Ok(Step::Wait(deadline)),
            Err(None) if now_ns < self.first_by_ns => Ok(Step::Wait(self.first_by_ns)),
            Err(None) => Err(anyhow!(
                "no image on {} within {FIRST_IMAGE_S} s (is the camera publishing, in this network namespace and ROS 2 domain?){}",
                self.camera_topic,
                match &self.ticker.counts.undecodable {
                    0 => String::new(),
                    n => format!("; {n} messages on it did not decode as sensor_msgs/msg/Image"),
                }
            )),
        }
    }

    /// An image that came at `now_ns`: its tick (and those it skipped),
    /// and what goes out for it.
    fn arrived(&mut self, img: Image, now_ns: u64) {
        let stamp = img.header.stamp;
        let Arrival::Tick { tick, missed_from } = self.ticker.arrive(stamp.ns(), now_ns) else {
            return;
        };
        self.missed = missed_from..tick;
        self.stamps.push_back((tick, stamp));
        if self.stamps.len() > STAMPS_KEPT {
            self.stamps.pop_front();
        }
        let header = Header::originating(tick, now_ns, 0);
        self.ready = Some(match live::accept(&img.view(), &self.expect, self.u) {
            Ok((h, bgr)) => {
                self.ticker.taken(None);
                Ready::Image(img, FrameHeader { header, ..h }, bgr)
            }
            Err(why) => {
                self.ticker.taken(Some(why));
                let flags = FLAG_DEADLINE_MISSED | FLAG_INPUT_REJECTED;
                Ready::Refused(self.frame_header(Header::originating(tick, now_ns, flags)))
            }
        });
    }

    fn frame_header(&self, header: Header) -> FrameHeader {
        FrameHeader {
            header,
            u_applied: self.u,
            ..self.expect
        }
    }

    fn blank(&self, tick: u64, now_ns: u64, flags: u32) -> Step<'_> {
        let h = self.frame_header(Header::originating(tick, now_ns, flags));
        Step::Frame(h, &self.blank)
    }

    /// The frame of `tick`, an image's, has gone out (into the loaned
    /// sample, sent): its hop from the image's stamp is counted.
    pub fn sent(&mut self, tick: u64) {
        let now = anticipate_contract::clock::unix_ns();
        self.cpu_from_ns
            .get_or_insert_with(anticipate_contract::clock::process_cpu_ns);
        if let Some((_, s)) = self.stamps.iter().rev().find(|(t, _)| *t == tick) {
            let _ = self.hop_us.record(now.saturating_sub(s.ns()) / 1000);
        }
    }

    /// Sends u(`tick`) to the pan-tilt (if the scenario names one), stamped
    /// with tick's image; the next frames carry it as `u_applied`.
    pub fn steer(&mut self, tick: u64, u: [f64; 2]) {
        self.u = u;
        let Some(p) = &self.pan_tilt else {
            return;
        };
        let stamp = self
            .stamps
            .iter()
            .rev()
            .find(|(t, _)| *t <= tick)
            .map_or_else(|| Time::from_ns(0), |(_, s)| *s);
        match p.publish(msgs::pan_tilt(stamp, u)) {
            Ok(()) => self.steered.0 += 1,
            Err(_) => self.steered.1 += 1,
        }
    }

    /// A line for the source's report.
    pub fn report(&self) -> String {
        let pan_tilt = match self.pan_tilt {
            Some(_) => format!(
                "; {} controls to the pan-tilt ({} refused by DDS)",
                self.steered.0, self.steered.1
            ),
            None => "; no pan-tilt".to_owned(),
        };
        let hop = match self.hop_us.len() {
            0 => String::new(),
            n => {
                let ms = |q: f64| self.hop_us.value_at_quantile(q) as f64 / 1e3;
                let cpu = self.cpu_from_ns.map_or(0, |c| {
                    anticipate_contract::clock::process_cpu_ns().saturating_sub(c)
                });
                format!(
                    "; hop from an image's stamp to its frame sent p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms ({n} images); CPU {:.0} us a frame",
                    ms(0.5),
                    ms(0.99),
                    self.hop_us.max() as f64 / 1e3,
                    cpu as f64 / 1e3 / self.ticker.counts.frames.max(1) as f64,
                )
            }
        };
        format!("{}{pan_tilt}{hop}", self.ticker.counts)
    }
}
