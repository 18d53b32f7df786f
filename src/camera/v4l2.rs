//! A V4L2 capture device (Linux): the RealSense D435i's colour stream is a UVC
//! camera, which the kernel's uvcvideo driver offers as `/dev/videoN`.
//!
//! The device is opened non-blocking, set to YUYV at the configured size, and streamed through
//! [`BUFFERS`] memory-mapped buffers. [`Camera::capture`] waits up to [`FRAME_TIMEOUT`] for a
//! frame, then takes every frame already queued and keeps the newest (a policy must see the
//! scene as it is now, not as it was when it last looked), converts it to RGB and gives every
//! buffer back. A device that stops delivering, or disappears, is an error naming the camera
//! and its path, never a hang.
//!
//! No `v4l` crate is at hand where this was written, so the few ioctls are declared here from
//! the kernel's `videodev2.h`; their request numbers encode the structures' sizes, which the
//! tests check against the kernel's values for x86-64 and aarch64. Untested against a device
//! here (no camera is attached to these machines), as the SocketCAN transport is.

use std::ffi::CString;
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::{Camera, CameraError, CameraName, Frame, convert};

/// Memory-mapped buffers streamed.
pub const BUFFERS: u32 = 4;
/// The longest a capture waits for a frame.
pub const FRAME_TIMEOUT: Duration = Duration::from_secs(1);

const VIDEO_CAPTURE: u32 = 1;
const MEMORY_MMAP: u32 = 1;
const FIELD_NONE: u32 = 1;
const CAP_VIDEO_CAPTURE: u32 = 0x0000_0001;
const CAP_STREAMING: u32 = 0x0400_0000;
const CAP_DEVICE_CAPS: u32 = 0x8000_0000;
const PIX_FMT_YUYV: u32 = u32::from_le_bytes(*b"YUYV");

#[repr(C)]
#[derive(Default)]
struct Capability {
    driver: [u8; 16],
    card: [u8; 32],
    bus_info: [u8; 32],
    version: u32,
    capabilities: u32,
    device_caps: u32,
    reserved: [u32; 3],
}

#[repr(C)]
#[derive(Default, Clone, Copy)]
struct PixFormat {
    width: u32,
    height: u32,
    pixelformat: u32,
    field: u32,
    bytesperline: u32,
    sizeimage: u32,
    colorspace: u32,
    private: u32,
    flags: u32,
    ycbcr_enc: u32,
    quantization: u32,
    xfer_func: u32,
}

/// `struct v4l2_format`: the type, then a 200-byte union whose largest members hold pointers
/// (so it is 8-aligned on 64-bit targets).
#[repr(C)]
struct Format {
    kind: u32,
    fmt: FormatUnion,
}

#[repr(C)]
union FormatUnion {
    pix: PixFormat,
    raw: [u8; 200],
    _align: [u64; 25],
}

#[repr(C)]
#[derive(Default)]
struct RequestBuffers {
    count: u32,
    kind: u32,
    memory: u32,
    capabilities: u32,
    flags: u8,
    reserved: [u8; 3],
}

#[repr(C)]
#[derive(Default, Clone, Copy)]
struct Timecode {
    kind: u32,
    flags: u32,
    frames: u8,
    seconds: u8,
    minutes: u8,
    hours: u8,
    userbits: [u8; 4],
}

/// `struct v4l2_buffer`, for single-planar memory-mapped capture (`m` is the offset).
#[repr(C)]
#[derive(Clone, Copy)]
struct Buffer {
    index: u32,
    kind: u32,
    bytesused: u32,
    flags: u32,
    field: u32,
    timestamp: libc::timeval,
    timecode: Timecode,
    sequence: u32,
    memory: u32,
    /// The union `m` (offset / userptr / planes / fd): pointer-sized.
    m: usize,
    length: u32,
    reserved2: u32,
    request_fd: i32,
}

impl Buffer {
    fn new(index: u32) -> Self {
        Self {
            index,
            kind: VIDEO_CAPTURE,
            bytesused: 0,
            flags: 0,
            field: 0,
            timestamp: libc::timeval { tv_sec: 0, tv_usec: 0 },
            timecode: Timecode::default(),
            sequence: 0,
            memory: MEMORY_MMAP,
            m: 0,
            length: 0,
            reserved2: 0,
            request_fd: 0,
        }
    }
}

/// The kernel's `_IOC(dir, 'V', nr, size)`.
const fn request(dir: u64, nr: u64, size: usize) -> u64 {
    (dir << 30) | ((size as u64) << 16) | ((b'V' as u64) << 8) | nr
}
const READ: u64 = 2;
const WRITE: u64 = 1;
const QUERYCAP: u64 = request(READ, 0, std::mem::size_of::<Capability>());
const S_FMT: u64 = request(READ | WRITE, 5, std::mem::size_of::<Format>());
const REQBUFS: u64 = request(READ | WRITE, 8, std::mem::size_of::<RequestBuffers>());
const QUERYBUF: u64 = request(READ | WRITE, 9, std::mem::size_of::<Buffer>());
const QBUF: u64 = request(READ | WRITE, 15, std::mem::size_of::<Buffer>());
const DQBUF: u64 = request(READ | WRITE, 17, std::mem::size_of::<Buffer>());
const STREAMON: u64 = request(WRITE, 18, std::mem::size_of::<i32>());
const STREAMOFF: u64 = request(WRITE, 19, std::mem::size_of::<i32>());

/// One mapped buffer.
struct Mapping {
    ptr: *mut libc::c_void,
    len: usize,
}

/// An open, streaming V4L2 capture device.
pub struct V4l2Camera {
    name: CameraName,
    path: PathBuf,
    fd: libc::c_int,
    width: u32,
    height: u32,
    mappings: Vec<Mapping>,
}

// SAFETY: the mappings are owned by this value alone and only read through `&mut self`.
unsafe impl Send for V4l2Camera {}

impl V4l2Camera {
    /// Opens `path` as the `name` camera, YUYV at `width` x `height`, streaming.
    pub fn open(
        name: CameraName,
        path: &Path,
        width: u32,
        height: u32,
    ) -> Result<Self, CameraError> {
        let device_error = |detail: String| CameraError::Device {
            camera: name.as_str(),
            path: path.to_path_buf(),
            detail,
        };
        let c_path = CString::new(path.as_os_str().as_bytes())
            .map_err(|_| device_error("the path holds a NUL byte".into()))?;
        // SAFETY: a valid C string; the descriptor is owned by the value built below.
        let fd = unsafe {
            libc::open(c_path.as_ptr(), libc::O_RDWR | libc::O_NONBLOCK | libc::O_CLOEXEC)
        };
        if fd < 0 {
            return Err(device_error(format!("cannot open: {}", std::io::Error::last_os_error())));
        }
        let mut camera =
            Self { name, path: path.to_path_buf(), fd, width, height, mappings: Vec::new() };
        camera.start().map_err(device_error)?;
        Ok(camera)
    }

    fn ioctl<T>(&self, request: u64, arg: &mut T) -> Result<(), std::io::Error> {
        loop {
            // SAFETY: `arg` is the structure `request` encodes, live for the call.
            let rc = unsafe { libc::ioctl(self.fd, request as _, arg as *mut T) };
            if rc >= 0 {
                return Ok(());
            }
            let error = std::io::Error::last_os_error();
            if error.kind() != std::io::ErrorKind::Interrupted {
                return Err(error);
            }
        }
    }

    /// Checks the device, sets the format, maps and queues the buffers, starts streaming.
    fn start(&mut self) -> Result<(), String> {
        let mut caps = Capability::default();
        self.ioctl(QUERYCAP, &mut caps)
            .map_err(|e| format!("not a V4L2 device (VIDIOC_QUERYCAP: {e})"))?;
        let device_caps = if caps.capabilities & CAP_DEVICE_CAPS != 0 {
            caps.device_caps
        } else {
            caps.capabilities
        };
        if device_caps & CAP_VIDEO_CAPTURE == 0 || device_caps & CAP_STREAMING == 0 {
            return Err(format!(
                "{} cannot stream video capture (capabilities {device_caps:#x})",
                c_string(&caps.card)
            ));
        }
        let pix = PixFormat {
            width: self.width,
            height: self.height,
            pixelformat: PIX_FMT_YUYV,
            field: FIELD_NONE,
            ..Default::default()
        };
        let mut format = Format { kind: VIDEO_CAPTURE, fmt: FormatUnion { raw: [0; 200] } };
        format.fmt.pix = pix;
        self.ioctl(S_FMT, &mut format).map_err(|e| {
            format!("cannot set YUYV {} x {} (VIDIOC_S_FMT: {e})", self.width, self.height)
        })?;
        // SAFETY: the driver filled the union's `pix` member for a capture type.
        let granted = unsafe { format.fmt.pix };
        if granted.pixelformat != PIX_FMT_YUYV {
            return Err("the device offers no YUYV format".into());
        }
        // The driver may round the size to one it has: take what it gives.
        (self.width, self.height) = (granted.width, granted.height);
        let mut request = RequestBuffers {
            count: BUFFERS,
            kind: VIDEO_CAPTURE,
            memory: MEMORY_MMAP,
            ..Default::default()
        };
        self.ioctl(REQBUFS, &mut request)
            .map_err(|e| format!("cannot get capture buffers (VIDIOC_REQBUFS: {e})"))?;
        if request.count == 0 {
            return Err("the device gave no capture buffers".into());
        }
        for index in 0..request.count {
            let mut buffer = Buffer::new(index);
            self.ioctl(QUERYBUF, &mut buffer)
                .map_err(|e| format!("VIDIOC_QUERYBUF {index}: {e}"))?;
            // SAFETY: maps the driver's buffer at the offset it gave; unmapped in Drop.
            let ptr = unsafe {
                libc::mmap(
                    std::ptr::null_mut(),
                    buffer.length as usize,
                    libc::PROT_READ,
                    libc::MAP_SHARED,
                    self.fd,
                    buffer.m as libc::off_t,
                )
            };
            if ptr == libc::MAP_FAILED {
                return Err(format!(
                    "cannot map buffer {index}: {}",
                    std::io::Error::last_os_error()
                ));
            }
            self.mappings.push(Mapping { ptr, len: buffer.length as usize });
            self.ioctl(QBUF, &mut buffer).map_err(|e| format!("VIDIOC_QBUF {index}: {e}"))?;
        }
        let mut kind = VIDEO_CAPTURE as i32;
        self.ioctl(STREAMON, &mut kind)
            .map_err(|e| format!("cannot start streaming (VIDIOC_STREAMON: {e})"))
    }

    fn error(&self, detail: String) -> CameraError {
        CameraError::Device { camera: self.name.as_str(), path: self.path.clone(), detail }
    }

    /// Every frame queued now, dequeued; all but the newest given back at once. `None`: none.
    fn newest_buffer(&mut self) -> Result<Option<Buffer>, CameraError> {
        let mut newest: Option<Buffer> = None;
        loop {
            let mut buffer = Buffer::new(0);
            match self.ioctl(DQBUF, &mut buffer) {
                Ok(()) => {
                    if let Some(mut older) = newest.replace(buffer) {
                        self.ioctl(QBUF, &mut older)
                            .map_err(|e| self.error(format!("VIDIOC_QBUF: {e}")))?;
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(newest),
                Err(e) => {
                    return Err(self.error(format!(
                        "the device stopped delivering frames (VIDIOC_DQBUF: {e})"
                    )));
                }
            }
        }
    }
}

impl Camera for V4l2Camera {
    fn name(&self) -> CameraName {
        self.name
    }

    fn capture(&mut self) -> Result<Frame, CameraError> {
        let deadline = Instant::now() + FRAME_TIMEOUT;
        let mut buffer = loop {
            if let Some(buffer) = self.newest_buffer()? {
                break buffer;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(self.error(format!("no frame in {} ms", FRAME_TIMEOUT.as_millis())));
            }
            let mut poll = libc::pollfd { fd: self.fd, events: libc::POLLIN, revents: 0 };
            // SAFETY: one valid pollfd.
            let rc = unsafe { libc::poll(&mut poll, 1, left.as_millis().max(1) as libc::c_int) };
            if rc < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
                return Err(self.error(format!("poll: {}", std::io::Error::last_os_error())));
            }
            if poll.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0 {
                return Err(self.error("the device went away".into()));
            }
        };
        let mapping = self.mappings.get(buffer.index as usize).ok_or_else(|| {
            self.error(format!(
                "the driver returned buffer {} of {}",
                buffer.index,
                self.mappings.len()
            ))
        })?;
        let used = (buffer.bytesused as usize).min(mapping.len);
        // SAFETY: the mapping is `len` bytes, readable, and the driver is done with this buffer
        // until it is queued again below.
        let bytes = unsafe { std::slice::from_raw_parts(mapping.ptr as *const u8, used) };
        let frame = convert::yuyv_to_rgb(bytes, self.width, self.height);
        self.ioctl(QBUF, &mut buffer).map_err(|e| self.error(format!("VIDIOC_QBUF: {e}")))?;
        frame
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        let mut kind = VIDEO_CAPTURE as i32;
        let _ = self.ioctl(STREAMOFF, &mut kind);
        for mapping in &self.mappings {
            // SAFETY: mapped in `start` with this length; nothing reads it after this.
            unsafe { libc::munmap(mapping.ptr, mapping.len) };
        }
        // SAFETY: the descriptor this value owns.
        unsafe { libc::close(self.fd) };
    }
}

fn c_string(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes.split(|&b| b == 0).next().unwrap_or_default()).into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The request numbers the kernel headers give on 64-bit Linux (x86-64 and aarch64 share
    /// them): each encodes its structure's size, so a wrong layout shows here.
    #[cfg(target_pointer_width = "64")]
    #[test]
    fn ioctl_requests_match_the_kernel_headers() {
        assert_eq!(std::mem::size_of::<Capability>(), 104);
        assert_eq!(std::mem::size_of::<Format>(), 208);
        assert_eq!(std::mem::size_of::<RequestBuffers>(), 20);
        assert_eq!(std::mem::size_of::<Buffer>(), 88);
        assert_eq!(std::mem::offset_of!(Buffer, timestamp), 24);
        assert_eq!(std::mem::offset_of!(Buffer, m), 64);
        assert_eq!(QUERYCAP, 0x8068_5600);
        assert_eq!(S_FMT, 0xc0d0_5605);
        assert_eq!(REQBUFS, 0xc014_5608);
        assert_eq!(QUERYBUF, 0xc058_5609);
        assert_eq!(QBUF, 0xc058_560f);
        assert_eq!(DQBUF, 0xc058_5611);
        assert_eq!(STREAMON, 0x4004_5612);
        assert_eq!(STREAMOFF, 0x4004_5613);
        assert_eq!(PIX_FMT_YUYV, 0x5659_5559);
    }

    #[test]
    fn a_missing_or_wrong_device_is_named() {
        let err = V4l2Camera::open(CameraName::Wrist, Path::new("/dev/no-such-video"), 640, 480)
            .err()
            .unwrap()
            .to_string();
        assert!(
            err.contains("wrist")
                && err.contains("/dev/no-such-video")
                && err.contains("cannot open"),
            "{err}"
        );
        // A file that is not a video device.
        let file = tempfile::NamedTempFile::new().unwrap();
        let err =
            V4l2Camera::open(CameraName::Side, file.path(), 640, 480).err().unwrap().to_string();
        assert!(err.contains("side") && err.contains("not a V4L2 device"), "{err}");
    }
}
