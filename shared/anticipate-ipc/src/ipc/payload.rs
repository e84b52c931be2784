//! What a topic carries, as the adapter moves it: a fixed-size sample (any
//! `Topic`, copied out of shared memory) or the camera's frame (`Pixels`: a
//! slice of bytes behind a `FrameHeader`, handed on as the shared-memory
//! sample itself). Both sides are written once over it: the reading side
//! (`Inbox`: its service, its stream, its checks, its counts) and the
//! sending side's state, sequence, stamps, backpressure, replay and restart
//! (`Outbox`), with what only one payload does (a sample copied in, a frame
//! rendered in place) in an impl of its own; a payload of variable size to
//! come (another image encoding, a point cloud) is one more impl.

use super::frames::{FRAME_BUFFER, Frame};
use super::{ConnectError, Ipc, Ipc2};
use crate::samples::{FrameError, FrameHeader, HasHeader, Header};
use crate::topics::Topic;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

/// The iceoryx2 service of a payload.
pub(super) type Factory<P> = PubSubFactory<Ipc2, <P as Payload>::Data, <P as Payload>::User>;

/// What `Payload::receive` gives.
pub(super) type Received<P> = Result<
    Option<Sample<Ipc2, <P as Payload>::Data, <P as Payload>::User>>,
    iceoryx2::port::ReceiveError,
>;

/// A topic's payload, as the adapter moves it.
pub trait Payload: 'static {
    /// What iceoryx2 carries: the sample, or a slice of bytes.
    type Data: ?Sized + Debug + IceoryxSend;
    /// iceoryx2's user header: none, or the frame's fixed-size part.
    type User: Debug + ZeroCopySend;
    /// What a reader is handed.
    type Item;
    /// What a lock-step publisher keeps of a sample for a restarted reader
    /// (`Outbox::with_replay`): the sample, or what a frame was made of.
    type Kept: bytemuck::Pod;
    /// What a publisher of this payload keeps besides the common state.
    type Sending;
    /// The topic a port of this payload is on by default (`Topic::NAME`).
    const TOPIC: &'static str;
    /// Whether the topic has a sample at every tick (`Checks::EVERY_TICK`).
    const EVERY_TICK: bool;
    /// Whether every reader is woken at every sample, whatever
    /// `Ipc::set_reader_wake` says (a frame is worth a wake-up, and a
    /// buffer of two frames would overflow between periodic looks).
    const WAKES_EVERY_READER: bool;

    /// The next sample `subscriber` has, if any (iceoryx2 receives a
    /// sample and a slice by two methods of the same name).
    fn receive(subscriber: &Subscriber<Ipc2, Self::Data, Self::User>) -> Received<Self>;
    /// What a received sample is, or why its header does not describe it.
    fn item(sample: Sample<Ipc2, Self::Data, Self::User>) -> Result<Self::Item, FrameError>;
    /// The common header a reader judges `item` by.
    fn header(item: &Self::Item) -> &Header;
    /// `item` as a link carries it outside shared memory (`raw`): a
    /// sample's layout, or a frame's header and then its pixels.
    fn to_bytes(item: &Self::Item) -> Vec<u8>;
    /// The topic's service (`create`: made if it does not exist).
    fn service(ipc: &Ipc, topic: &str, create: bool) -> Result<Factory<Self>, ConnectError>;
    /// The samples a reader's buffer holds.
    fn reader_buffer(ipc: &Ipc, service: &Factory<Self>) -> usize;
}

impl<T: Topic> Payload for T {
    type Data = T;
    type User = ();
    type Item = T;
    type Kept = T;
    type Sending = super::outbox::Batching;
    const TOPIC: &'static str = T::NAME;
    const EVERY_TICK: bool = T::EVERY_TICK;
    const WAKES_EVERY_READER: bool = false;

    fn receive(subscriber: &Subscriber<Ipc2, T, ()>) -> Received<Self> {
        subscriber.receive()
    }
    fn item(sample: Sample<Ipc2, T, ()>) -> Result<T, FrameError> {
        Ok(*sample)
    }
    fn header(item: &T) -> &Header {
        item.header()
    }
    fn to_bytes(item: &T) -> Vec<u8> {
        super::raw::to_bytes(item).to_vec()
    }
    fn service(ipc: &Ipc, topic: &str, create: bool) -> Result<Factory<Self>, ConnectError> {
        ipc.pubsub::<T>(topic, create)
    }
    fn reader_buffer(ipc: &Ipc, service: &Factory<Self>) -> usize {
        ipc.buffer
            .min(service.static_config().subscriber_max_buffer_size())
    }
}

/// The camera's frames: `stride * height` bytes of pixels behind a
/// `FrameHeader` that must describe them (`FrameHeader::check`).
#[derive(Debug)]
pub enum Pixels {}

impl Payload for Pixels {
    type Data = [u8];
    type User = FrameHeader;
    type Item = Frame;
    type Kept = super::frame_out::KeptFrame;
    type Sending = super::frame_out::FrameSending;
    const TOPIC: &'static str = crate::topics::FRAME;
    const EVERY_TICK: bool = true;
    const WAKES_EVERY_READER: bool = true;

    fn receive(subscriber: &Subscriber<Ipc2, [u8], FrameHeader>) -> Received<Self> {
        subscriber.receive()
    }
    fn item(sample: Sample<Ipc2, [u8], FrameHeader>) -> Result<Frame, FrameError> {
        let encoding = sample.user_header().check(sample.payload().len())?;
        Ok(Frame { sample, encoding })
    }
    fn header(item: &Frame) -> &Header {
        item.header().header()
    }
    fn to_bytes(item: &Frame) -> Vec<u8> {
        super::raw::frame_to_bytes(item.header(), item.pixels())
    }
    fn service(ipc: &Ipc, topic: &str, create: bool) -> Result<Factory<Self>, ConnectError> {
        ipc.frame_service(topic, create)
    }
    fn reader_buffer(_ipc: &Ipc, _service: &Factory<Self>) -> usize {
        FRAME_BUFFER
    }
}
