//! Raw CAN(-FD) frames in and out. The driver owns one `Transport` on its streaming thread; a
//! SocketCAN interface, a serial adapter or the in-process emulator sit behind it.

use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::time::Duration;

/// A frame with its real payload length (the kernel maps it to the wire's CAN-FD DLC).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanFrame {
    pub id: u32,
    pub data: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransportError {
    #[error("the CAN link is closed (interface down or device unplugged)")]
    Closed,
    #[error("the CAN transmit queue is full")]
    Full,
    #[error("CAN interface {interface}: {detail}")]
    Io { interface: String, detail: String },
}

pub trait Transport: Send {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// The next received frame, waiting at most `timeout`; `None` when none came.
    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError>;
}

/// One end of an in-process link (the emulator's bus).
pub struct ChannelTransport {
    tx: SyncSender<CanFrame>,
    rx: Receiver<CanFrame>,
}

/// Two connected ends, each direction bounded to `capacity` frames.
pub fn channel_pair(capacity: usize) -> (ChannelTransport, ChannelTransport) {
    let (a_tx, b_rx) = sync_channel(capacity);
    let (b_tx, a_rx) = sync_channel(capacity);
    (ChannelTransport { tx: a_tx, rx: a_rx }, ChannelTransport { tx: b_tx, rx: b_rx })
}

impl Transport for ChannelTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        self.tx.try_send(frame.clone()).map_err(|e| match e {
            TrySendError::Full(_) => TransportError::Full,
            TrySendError::Disconnected(_) => TransportError::Closed,
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        match self.rx.recv_timeout(timeout) {
            Ok(frame) => Ok(Some(frame)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(TransportError::Closed),
        }
    }
}
