//! What a stage writes (`Stage::Outputs`): a tuple of sample types, and
//! the frames with the camera (world-simulator's), or alone (camera-source's).

use super::{Frames, Opened};
use crate::ipc::{ConnectError, FrameOutbox, Outbox, Output, TransferError, Wire};

/// The topics a stage writes, as a tuple of sample types.
pub trait Outputs {
    /// The publishers, one per sample type.
    type Ports;
    /// The topics' names, in order.
    fn topics() -> Vec<&'static str>;
    /// Creates the publishers.
    fn open(node: &Opened) -> Result<Self::Ports, ConnectError>;
    /// Calls `f` on each publisher, in order, until it fails.
    fn each(
        ports: &mut Self::Ports,
        f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError>;
}

impl<A: Wire> Outputs for (A,) {
    type Ports = (Outbox<A>,);
    fn topics() -> Vec<&'static str> {
        vec![A::NAME]
    }
    fn open(node: &Opened) -> Result<Self::Ports, ConnectError> {
        Ok((node.publish()?,))
    }
    fn each(
        ports: &mut Self::Ports,
        f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError> {
        f(&mut ports.0)
    }
}

impl<A: Wire, B: Wire> Outputs for (A, B) {
    type Ports = (Outbox<A>, Outbox<B>);
    fn topics() -> Vec<&'static str> {
        vec![A::NAME, B::NAME]
    }
    fn open(node: &Opened) -> Result<Self::Ports, ConnectError> {
        Ok((node.publish()?, node.publish()?))
    }
    fn each(
        ports: &mut Self::Ports,
        f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError> {
        f(&mut ports.0)?;
        f(&mut ports.1)
    }
}

/// The frames alone (`camera-source`: a `[source]` needs a `[camera]`).
impl Outputs for (Frames,) {
    type Ports = (FrameOutbox,);
    fn topics() -> Vec<&'static str> {
        vec![crate::topics::FRAME]
    }
    fn open(node: &Opened) -> Result<Self::Ports, ConnectError> {
        let cam = node.scenario.camera.clone().unwrap_or_default();
        Ok((node.publish_frames(&cam)?,))
    }
    fn each(
        ports: &mut Self::Ports,
        f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError> {
        f(&mut ports.0)
    }
}

impl<A: Wire, B: Wire> Outputs for (A, B, Frames) {
    /// The frames' publisher only when the scenario has a `[camera]`.
    type Ports = (Outbox<A>, Outbox<B>, Option<FrameOutbox>);
    fn topics() -> Vec<&'static str> {
        vec![A::NAME, B::NAME, crate::topics::FRAME]
    }
    fn open(node: &Opened) -> Result<Self::Ports, ConnectError> {
        let frames = match &node.scenario.camera {
            Some(cam) => Some(node.publish_frames(cam)?),
            None => None,
        };
        Ok((node.publish()?, node.publish()?, frames))
    }
    fn each(
        ports: &mut Self::Ports,
        f: &mut dyn FnMut(&mut dyn Output) -> Result<(), TransferError>,
    ) -> Result<(), TransferError> {
        f(&mut ports.0)?;
        f(&mut ports.1)?;
        match &mut ports.2 {
            Some(frames) => f(frames),
            None => Ok(()),
        }
    }
}
