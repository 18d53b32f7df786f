//! The real bus: a Linux SocketCAN interface in CAN-FD mode, through the `socketcan` crate.
//! Built with `--features socketcan` (the default build, and CI, have no CAN interface).
//!
//! Bring the interface up first (the arm's bus timing, from the notes):
//! `ip link set can0 up type can bitrate 1000000 sample-point 0.875 dbitrate 5000000
//! dsample-point 0.875 fd on restart-ms 100`.

use std::time::Duration;

use embedded_can::{Frame, Id, StandardId};
use socketcan::{CanAnyFrame, CanFdFrame, CanFdSocket, Socket};

use super::transport::{CanFrame, Transport, TransportError};

pub struct SocketCanTransport {
    interface: String,
    socket: CanFdSocket,
}

impl SocketCanTransport {
    pub fn open(interface: &str) -> Result<Self, TransportError> {
        let io = |detail: String| TransportError::Io { interface: interface.to_string(), detail };
        let socket = CanFdSocket::open(interface)
            .map_err(|e| io(format!("cannot open ({e}); is it up, in FD mode?")))?;
        Ok(Self { interface: interface.to_string(), socket })
    }

    fn io(&self, detail: String) -> TransportError {
        TransportError::Io { interface: self.interface.clone(), detail }
    }
}

impl Transport for SocketCanTransport {
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError> {
        let id = StandardId::new(frame.id as u16)
            .ok_or_else(|| self.io(format!("0x{:X} is not a standard id", frame.id)))?;
        // The frame's length is the real payload size; the kernel maps it to the FD DLC.
        let fd = CanFdFrame::new(id, &frame.data).ok_or_else(|| {
            self.io(format!("{} bytes do not fit a CAN-FD frame", frame.data.len()))
        })?;
        // Linux errno values (asm-generic/errno.h): a full transmit queue, an unplugged adapter.
        const ENOBUFS: i32 = 105;
        const ENODEV: i32 = 19;
        const ENETDOWN: i32 = 100;
        self.socket.write_frame(&fd).map_err(|e| match e.raw_os_error() {
            Some(ENOBUFS) => TransportError::Full,
            Some(ENODEV | ENETDOWN) => TransportError::Closed,
            _ => self.io(e.to_string()),
        })
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<CanFrame>, TransportError> {
        self.socket
            .set_read_timeout(timeout.max(Duration::from_micros(1)))
            .map_err(|e| self.io(e.to_string()))?;
        let frame = match self.socket.read_frame() {
            Ok(frame) => frame,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                return Ok(None);
            }
            Err(e) if matches!(e.raw_os_error(), Some(19) | Some(100)) => {
                return Err(TransportError::Closed);
            }
            Err(e) => return Err(self.io(e.to_string())),
        };
        let (id, data) = match frame {
            CanAnyFrame::Normal(f) => (f.id(), f.data().to_vec()),
            CanAnyFrame::Fd(f) => (f.id(), f.data().to_vec()),
            // Remote and error frames carry nothing the driver reads.
            _ => return Ok(None),
        };
        let id = match id {
            Id::Standard(id) => id.as_raw() as u32,
            Id::Extended(id) => id.as_raw(),
        };
        Ok(Some(CanFrame { id, data }))
    }
}
