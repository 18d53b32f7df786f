//! Which connections the learner serves: at most `max_connections` at once, and each must
//! finish its handshake within `handshake_timeout`. Without both, peers that open TCP
//! connections and never speak (a port scanner, a stuck client, or someone who means harm)
//! hold a file descriptor and a handshake task each until the process runs out, and actors
//! that do speak can no longer get in.
//!
//! "Finished its handshake" is read from the bytes alone, so it holds for plaintext HTTP/2 and
//! for TLS alike: the peer has answered something the server wrote (h2: the client's SETTINGS
//! acknowledgement after the server's SETTINGS; TLS: the client's Finished after the server's
//! flight). After that, HTTP/2 keepalive pings find a peer that goes quiet.

use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tokio::time::Sleep;
use tokio_stream::Stream;
use tonic::transport::server::{Connected, TcpConnectInfo};

/// The limits a learner serves under.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub max_connections: usize,
    pub handshake_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        // Far above any lab's actors, far below the descriptors a process may open.
        Self { max_connections: 256, handshake_timeout: Duration::from_secs(10) }
    }
}

/// The connections `listener` accepts, as `Admitted` streams. One past the limit is closed
/// as soon as it is accepted (so the kernel's backlog does not fill behind it) and logged, at
/// most once every `REFUSAL_LOG_INTERVAL`.
pub(super) struct Admission {
    listener: TcpListener,
    limits: Limits,
    open: Arc<Semaphore>,
    refused_since_log: u64,
    last_logged: Option<Instant>,
}

const REFUSAL_LOG_INTERVAL: Duration = Duration::from_secs(10);

impl Admission {
    pub(super) fn new(listener: TcpListener, limits: Limits) -> Self {
        Self {
            listener,
            limits,
            open: Arc::new(Semaphore::new(limits.max_connections)),
            refused_since_log: 0,
            last_logged: None,
        }
    }

    fn refused(&mut self, peer: std::net::SocketAddr) {
        self.refused_since_log += 1;
        if self.last_logged.is_none_or(|at| at.elapsed() >= REFUSAL_LOG_INTERVAL) {
            tracing::warn!(
                "refused {} (latest from {peer}): {} connections are open, the most this learner serves",
                crate::util::plural::count(self.refused_since_log, "connection"),
                self.limits.max_connections
            );
            self.last_logged = Some(Instant::now());
            self.refused_since_log = 0;
        }
    }
}

impl Stream for Admission {
    type Item = std::io::Result<Admitted>;

    fn poll_next(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        let this = self.get_mut();
        loop {
            let (stream, peer) = match this.listener.poll_accept(cx) {
                Poll::Pending => return Poll::Pending,
                Poll::Ready(Ok(accepted)) => accepted,
                // Out of descriptors and the like: the server logs it and polls again.
                Poll::Ready(Err(e)) => return Poll::Ready(Some(Err(e))),
            };
            let Ok(place) = this.open.clone().try_acquire_owned() else {
                drop(stream);
                this.refused(peer);
                continue;
            };
            // Acknowledgements and policy updates are small writes after a read, which
            // Nagle's algorithm would hold back for the peer's delayed ACK (about 20 ms a call
            // on loopback with it, under 2 without: `cargo bench --bench link`).
            if let Err(e) = stream.set_nodelay(true) {
                return Poll::Ready(Some(Err(e)));
            }
            let admitted = Admitted::new(stream, place, this.limits.handshake_timeout);
            return Poll::Ready(Some(Ok(admitted)));
        }
    }
}

/// An accepted connection under the limits: it holds its place among `max_connections` for
/// as long as it lives, and fails its reads once `handshake_timeout` passes before the peer
/// has answered the server.
pub struct Admitted {
    stream: TcpStream,
    /// Until the handshake is done; `None` after.
    deadline: Option<Pin<Box<Sleep>>>,
    /// The server has written since the connection opened.
    server_wrote: bool,
    _place: OwnedSemaphorePermit,
}

impl Admitted {
    fn new(stream: TcpStream, place: OwnedSemaphorePermit, handshake_timeout: Duration) -> Self {
        Self {
            stream,
            deadline: Some(Box::pin(tokio::time::sleep(handshake_timeout))),
            server_wrote: false,
            _place: place,
        }
    }
}

impl Connected for Admitted {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.stream.connect_info()
    }
}

impl AsyncRead for Admitted {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        match Pin::new(&mut this.stream).poll_read(cx, buf) {
            Poll::Ready(Ok(())) => {
                if buf.filled().len() > before && this.server_wrote {
                    this.deadline = None;
                }
                Poll::Ready(Ok(()))
            }
            Poll::Pending => {
                let expired = this
                    .deadline
                    .as_mut()
                    .is_some_and(|deadline| deadline.as_mut().poll(cx).is_ready());
                if expired {
                    return Poll::Ready(Err(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "the peer did not finish its handshake in time",
                    )));
                }
                Poll::Pending
            }
            error => error,
        }
    }
}

impl AsyncWrite for Admitted {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        let this = self.get_mut();
        let written = Pin::new(&mut this.stream).poll_write(cx, buf);
        if matches!(written, Poll::Ready(Ok(n)) if n > 0) {
            this.server_wrote = true;
        }
        written
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        let this = self.get_mut();
        let written = Pin::new(&mut this.stream).poll_write_vectored(cx, bufs);
        if matches!(written, Poll::Ready(Ok(n)) if n > 0) {
            this.server_wrote = true;
        }
        written
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.get_mut().stream).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio_stream::StreamExt;

    /// Serves `limits` on a loopback port: each admitted connection echoes one "server hello"
    /// and then reads until it fails or ends. Returns the address.
    async fn serving(limits: Limits) -> std::net::SocketAddr {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let address = listener.local_addr().unwrap();
        let mut incoming = Admission::new(listener, limits);
        tokio::spawn(async move {
            while let Some(Ok(mut connection)) = incoming.next().await {
                tokio::spawn(async move {
                    let mut byte = [0u8; 1];
                    // The first byte from the peer, then the server's answer.
                    if connection.read(&mut byte).await.unwrap_or(0) == 0 {
                        return;
                    }
                    let _ = connection.write_all(b"hello").await;
                    while connection.read(&mut byte).await.unwrap_or(0) > 0 {}
                });
            }
        });
        address
    }

    /// Whether the server has closed `stream` (read ends or fails within `wait`).
    async fn closed(stream: &mut TcpStream, wait: Duration) -> bool {
        let mut buffer = [0u8; 16];
        loop {
            match tokio::time::timeout(wait, stream.read(&mut buffer)).await {
                Err(_) => return false,
                Ok(Ok(0) | Err(_)) => return true,
                Ok(Ok(_)) => {}
            }
        }
    }

    #[tokio::test]
    async fn a_connection_past_the_limit_is_closed_and_silent_ones_time_out() {
        let limits = Limits { max_connections: 3, handshake_timeout: Duration::from_millis(300) };
        let address = serving(limits).await;
        let mut silent = Vec::new();
        for _ in 0..3 {
            silent.push(TcpStream::connect(address).await.unwrap());
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        let mut fourth = TcpStream::connect(address).await.unwrap();
        assert!(closed(&mut fourth, Duration::from_millis(200)).await, "past the limit");
        // The silent three are closed at the handshake deadline, and their places are free.
        for stream in &mut silent {
            assert!(closed(stream, Duration::from_secs(2)).await, "silent past the deadline");
        }
        let mut later = TcpStream::connect(address).await.unwrap();
        later.write_all(b"x").await.unwrap();
        let mut hello = [0u8; 5];
        later.read_exact(&mut hello).await.unwrap();
        assert_eq!(&hello, b"hello");
    }

    #[tokio::test]
    async fn a_peer_that_answers_the_server_stays_past_the_deadline() {
        let limits = Limits { max_connections: 2, handshake_timeout: Duration::from_millis(200) };
        let address = serving(limits).await;
        let mut answering = TcpStream::connect(address).await.unwrap();
        answering.write_all(b"x").await.unwrap();
        let mut hello = [0u8; 5];
        answering.read_exact(&mut hello).await.unwrap();
        // Spoken before and answered after the server's write: the handshake is done.
        answering.write_all(b"y").await.unwrap();
        // A peer that spoke first but never answered the server's write is still cut off.
        let mut half = TcpStream::connect(address).await.unwrap();
        half.write_all(b"x").await.unwrap();
        assert!(closed(&mut half, Duration::from_secs(2)).await);
        assert!(!closed(&mut answering, Duration::from_millis(400)).await);
    }
}
