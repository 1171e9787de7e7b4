//! Frames through `embedded_can::Frame`, so the same code runs on socketcan (Linux) and on a
//! microcontroller's CAN peripheral.

use super::message::{Message, RawFrame};
use super::{Error, Result};
use embedded_can::{Frame, Id, StandardId};

/// Build any `embedded_can::Frame` carrying `msg`.
pub fn to_frame<F: Frame>(msg: &Message) -> Result<F> {
    let mut data = [0u8; 8];
    let n = msg.emit(&mut data);
    let id = StandardId::new(msg.id().raw()).ok_or(Error::IdOutOfRange(msg.id().raw() as u32))?;
    F::new(Id::Standard(id), &data[..n]).ok_or(Error::FrameConstruction)
}

/// Classify any received `embedded_can::Frame`. Extended identifiers and remote frames are
/// rejected with their own errors (CANopen's objects use neither here).
pub fn from_frame<F: Frame>(frame: &F) -> Result<Message> {
    let id = standard_id(frame)?;
    Message::classify(id, frame.data())
}

/// A frame's 11-bit identifier, or the reason it has none.
pub fn standard_id<F: Frame>(frame: &F) -> Result<u16> {
    match frame.id() {
        Id::Extended(e) => Err(Error::ExtendedId(e.as_raw())),
        Id::Standard(s) => {
            if frame.is_remote_frame() {
                Err(Error::RemoteFrame(s.as_raw()))
            } else {
                Ok(s.as_raw())
            }
        }
    }
}

/// Copy a frame into a [`RawFrame`] (standard data frames only).
pub fn raw_from_frame<F: Frame>(frame: &F) -> Result<RawFrame> {
    let id = standard_id(frame)?;
    RawFrame::new(id, frame.data())
}

/// Build any `embedded_can::Frame` from a [`RawFrame`].
pub fn raw_to_frame<F: Frame>(raw: &RawFrame) -> Result<F> {
    let id = StandardId::new(raw.id).ok_or(Error::IdOutOfRange(raw.id as u32))?;
    F::new(Id::Standard(id), raw.data()).ok_or(Error::FrameConstruction)
}
