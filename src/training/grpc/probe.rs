//! What a learner's port speaks, asked directly. An actor whose scheme does not match its
//! learner's (plaintext against TLS, or TLS against plaintext) sees only connection errors,
//! which it would otherwise retry for ever; whether its h2 client happens to read the server's
//! answer before the connection drops is a race. A probe answers the question, so the actor can
//! stop with the fix: a TLS ClientHello of our own, or the HTTP/2 client preface.

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::sync::Arc;
use std::time::Duration;

/// Whether the peer at `authority` (`host:port`) answers a ClientHello as a TLS server does:
/// with its certificate (which, against an empty root store, fails verification) or with a TLS
/// alert. A peer that speaks anything else, refuses the connection or says nothing within
/// `timeout` is not one.
pub(super) fn speaks_tls(authority: &str, timeout: Duration) -> bool {
    let Some(mut tcp) = connect(authority, timeout) else { return false };
    let host = authority.rsplit_once(':').map_or(authority, |(host, _)| host);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    let name = rustls::pki_types::ServerName::try_from(host.to_string()).unwrap_or_else(|_| {
        rustls::pki_types::ServerName::try_from("localhost").expect("a valid name")
    });
    #[allow(
        deprecated,
        reason = "the learner's TLS is tonic's on ring; the probe offers what it accepts and carries no data"
    )]
    let provider = Arc::new(rustls::crypto::ring::default_provider());
    let Ok(builder) =
        rustls::ClientConfig::builder_with_provider(provider).with_safe_default_protocol_versions()
    else {
        return false;
    };
    let config =
        builder.with_root_certificates(rustls::RootCertStore::empty()).with_no_client_auth();
    let Ok(mut connection) = rustls::ClientConnection::new(Arc::new(config), name) else {
        return false;
    };
    handshake_says_tls(&mut connection, &mut tcp)
}

/// Whether the peer at `authority` answers the HTTP/2 client preface as a plaintext HTTP/2
/// server does: with a SETTINGS frame (RFC 9113, 3.4). A TLS server answers it with an alert
/// or closes; a closed port or silence within `timeout` is not one either.
pub(super) fn speaks_plaintext_http2(authority: &str, timeout: Duration) -> bool {
    const PREFACE: &[u8] = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n";
    const EMPTY_SETTINGS: [u8; 9] = [0, 0, 0, 4, 0, 0, 0, 0, 0];
    let Some(mut tcp) = connect(authority, timeout) else { return false };
    if tcp.write_all(PREFACE).and_then(|()| tcp.write_all(&EMPTY_SETTINGS)).is_err() {
        return false;
    }
    let mut header = [0u8; 9];
    // A frame header: 24-bit length, type (4: SETTINGS), flags (1: ACK), stream id 0.
    tcp.read_exact(&mut header).is_ok() && header[3] == 4 && header[4] & 1 == 0
}

/// A connection to `authority` whose reads and writes give up after `timeout`; None if it
/// does not resolve or connect within it.
fn connect(authority: &str, timeout: Duration) -> Option<TcpStream> {
    let address = authority.to_socket_addrs().ok()?.next()?;
    let tcp = TcpStream::connect_timeout(&address, timeout).ok()?;
    tcp.set_read_timeout(Some(timeout)).ok()?;
    tcp.set_write_timeout(Some(timeout)).ok()?;
    Some(tcp)
}

/// Drives the handshake over `io` until the peer has shown what it speaks.
fn handshake_says_tls(
    connection: &mut rustls::ClientConnection,
    io: &mut (impl Read + Write),
) -> bool {
    // A TLS 1.3 server answers in one flight; a few rounds are plenty.
    for _ in 0..8 {
        while connection.wants_write() {
            if connection.write_tls(io).is_err() {
                return false;
            }
        }
        match connection.read_tls(io) {
            Ok(0) | Err(_) => return false,
            Ok(_) => {}
        }
        match connection.process_new_packets() {
            Ok(_) if !connection.is_handshaking() => return true,
            Ok(_) => {}
            Err(rustls::Error::InvalidCertificate(_) | rustls::Error::AlertReceived(_)) => {
                return true;
            }
            Err(_) => return false,
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    /// A listener that answers every connection with `reply` and closes it.
    fn answering(reply: &'static [u8]) -> String {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let address = listener.local_addr().unwrap().to_string();
        std::thread::spawn(move || {
            for stream in listener.incoming().take(1) {
                let mut stream = stream.unwrap();
                let mut first = [0u8; 512];
                let _ = stream.read(&mut first);
                let _ = stream.write_all(reply);
            }
        });
        address
    }

    #[test]
    fn a_plaintext_http2_server_and_a_closed_port_are_not_tls() {
        // An h2 server's first frame: SETTINGS, empty.
        let h2 = answering(&[0, 0, 0, 4, 0, 0, 0, 0, 0]);
        assert!(!speaks_tls(&h2, Duration::from_secs(2)));
        let closed = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().to_string();
        assert!(!speaks_tls(&closed, Duration::from_secs(2)));
        assert!(!speaks_tls("not an address", Duration::from_secs(2)));
    }

    #[test]
    fn a_plaintext_http2_server_answers_the_preface_and_a_tls_one_does_not() {
        let h2 = answering(&[0, 0, 6, 4, 0, 0, 0, 0, 0, 0, 3, 0, 0, 0, 100]);
        assert!(speaks_plaintext_http2(&h2, Duration::from_secs(2)));
        let alert = answering(&[0x15, 0x03, 0x03, 0x00, 0x02, 0x02, 0x28]);
        assert!(!speaks_plaintext_http2(&alert, Duration::from_secs(2)));
        let closed = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().to_string();
        assert!(!speaks_plaintext_http2(&closed, Duration::from_secs(2)));
    }

    #[test]
    fn a_tls_alert_says_tls() {
        // A fatal handshake_failure alert, as a TLS server refusing the hello sends it.
        let alert = answering(&[0x15, 0x03, 0x03, 0x00, 0x02, 0x02, 0x28]);
        assert!(speaks_tls(&alert, Duration::from_secs(2)));
    }
}
