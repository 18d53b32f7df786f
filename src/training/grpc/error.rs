//! What ends a link, on either end, and which failures of a call are worth retrying.
//!
//! An actor retries only what time can mend: the learner down, restarting or stalled, or the
//! connection dropped. Everything else is permanent and ends the actor at once with what is
//! wrong and how to fix it: a URL that names no learner, a token the learner refuses or that
//! is too long to send, a TLS mismatch, an HTTP error from something that is not a learner.

use std::net::SocketAddr;
use std::path::PathBuf;

use tonic::{Code, Status};

use super::spool::{ForeignSpool, SpoolError};

/// The longest token either end takes, in bytes. It travels in an HTTP/2 header, and servers
/// refuse headers past a few KiB (HTTP 431) with nothing a client could retry.
pub const MAX_TOKEN_BYTES: usize = 1024;

/// Why an actor's link to its learner ended.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("--learner {url}: {problem}")]
    Url { url: String, problem: String },
    #[error("the token is {bytes} bytes; at most {MAX_TOKEN_BYTES} fit in a request header")]
    TokenTooLong { bytes: usize },
    #[error("the token must be printable ASCII")]
    TokenNotAscii,
    #[error("--tls-ca {path}: {cause}")]
    TlsCa { path: PathBuf, cause: std::io::Error },
    #[error("--tls-ca {path}: {problem}")]
    TlsCaContent { path: PathBuf, problem: String },
    #[error("TLS: {0}")]
    Tls(String),
    #[error(
        "the learner at {url} serves TLS and this actor speaks plaintext: use an https:// URL and --tls-ca (the learner's certificate)"
    )]
    LearnerSpeaksTls { url: String },
    #[error(
        "the learner at {url} serves plaintext and this actor speaks TLS: use an http:// URL without --tls-ca, or start the learner with --tls-cert and --tls-key"
    )]
    LearnerSpeaksPlaintext { url: String },
    #[error("the learner refused {what}: {message}{advice}", advice = advice(*.code, .message))]
    Refused { what: String, code: Code, message: String },
    #[error("cannot start the gRPC runtime: {0}")]
    Runtime(std::io::Error),
    #[error("the learner's config: {0}")]
    LearnerConfig(String),
    #[error("the learner's pixel encoder: {0}")]
    PixelEncoder(String),
    #[error(transparent)]
    Spool(#[from] SpoolError),
    #[error(transparent)]
    ForeignSpool(Box<ForeignSpool>),
    #[error(
        "the learner expects episode {expected} of actor {actor}, which the spool {dir} no longer holds (was the learner restored from an older checkpoint?)"
    )]
    SpoolGap { expected: u64, actor: u32, dir: PathBuf },
    #[error("episode {episode} was not stored (the learner expects {expected})")]
    NotStored { episode: u64, expected: u64 },
}

impl From<Box<ForeignSpool>> for LinkError {
    fn from(error: Box<ForeignSpool>) -> Self {
        Self::ForeignSpool(error)
    }
}

impl LinkError {
    pub(super) fn refused(what: impl Into<String>, status: &Status) -> Self {
        Self::Refused { what: what.into(), code: status.code(), message: status.message().into() }
    }
}

/// What to do about a refusal, when there is something to do.
fn advice(code: Code, message: &str) -> &'static str {
    match (code, http_status(message)) {
        (Code::Unauthenticated, _) => {
            " (check --token, --token-file or PACT_TOKEN against the learner's)"
        }
        (_, Some(431)) => " (the request's headers are too large: is the token this long?)",
        (_, Some(404)) => " (is this address a pact learner? it has no such service)",
        (_, Some(_)) => " (is this address a pact learner, or a proxy in front of one?)",
        _ if message.contains("h2 protocol error") => {
            " (does the learner serve TLS? then use an https:// URL and --tls-ca)"
        }
        _ => "",
    }
}

/// Why the learner could not start serving actors.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot start the gRPC runtime: {0}")]
    Runtime(std::io::Error),
    #[error("cannot listen on {addr}: {cause}")]
    Bind { addr: SocketAddr, cause: std::io::Error },
    #[error("--tls-{flag} {path}: {cause}")]
    TlsFile { flag: &'static str, path: PathBuf, cause: std::io::Error },
    #[error("--tls-{flag} {path}: {problem}")]
    TlsContent { flag: &'static str, path: PathBuf, problem: String },
    #[error("TLS with {cert} and {key}: {detail}")]
    Tls { cert: PathBuf, key: PathBuf, detail: String },
}

/// Whether a failed call may succeed if tried again: the learner is down, restarting or
/// stalled, or the link dropped. A refusal (token, config, a bad upload) is final, and so is an
/// HTTP error status other than the few that mean "try later": whatever answered is not a
/// learner that will change its mind.
pub(super) fn transient(status: &Status) -> bool {
    match http_status(status.message()) {
        Some(http) => matches!(http, 408 | 429 | 500..=599),
        None => matches!(
            status.code(),
            Code::Unavailable
                | Code::DeadlineExceeded
                | Code::Cancelled
                | Code::Unknown
                | Code::ResourceExhausted
                | Code::Aborted
        ),
    }
}

/// The HTTP status of an answer that carried no gRPC status (tonic maps it into a message).
fn http_status(message: &str) -> Option<u16> {
    message
        .strip_prefix("grpc-status header missing, mapped from HTTP status code ")
        .and_then(|code| code.trim().parse().ok())
}

/// `--learner`'s URL checked before anything connects: `http://` or `https://`, a host, and a
/// port that fits in 16 bits. Returns the URL's `host:port` (the port the scheme's own when
/// left out).
pub fn check_learner_url(url: &str) -> Result<String, LinkError> {
    let problem = |problem: String| LinkError::Url { url: url.to_string(), problem };
    let Some((scheme, rest)) = url.split_once("://") else {
        return Err(problem(format!(
            "no scheme: write http://{url} (or https://{url} for a learner that serves TLS)"
        )));
    };
    let default_port = match scheme {
        "http" => 80,
        "https" => 443,
        other => {
            return Err(problem(format!(
                "the scheme is `{other}`; a learner is reached over http:// or https://"
            )));
        }
    };
    let authority = rest.split(['/', '?', '#']).next().unwrap_or_default();
    if authority.contains('@') {
        return Err(problem("user information in the URL is not used: pass --token".into()));
    }
    let (host, port) = match authority.rsplit_once(':') {
        // An IPv6 address's own colons are inside its brackets.
        Some((host, port)) if !port.contains(']') => (host, Some(port)),
        _ => (authority, None),
    };
    if host.is_empty() || host == "[]" {
        return Err(problem("no host".into()));
    }
    let port = match port {
        None => default_port,
        Some(digits) => match digits.parse::<u32>() {
            Ok(port @ 1..=65535) => port as u16,
            Ok(port) => return Err(problem(format!("port {port} is not in 1..=65535"))),
            Err(_) => return Err(problem(format!("`{digits}` is not a port number"))),
        },
    };
    Ok(format!("{host}:{port}"))
}

/// The token checked as both ends take it.
pub fn check_token(token: &str) -> Result<(), LinkError> {
    if token.len() > MAX_TOKEN_BYTES {
        return Err(LinkError::TokenTooLong { bytes: token.len() });
    }
    if !token.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(LinkError::TokenNotAscii);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn learner_urls_are_checked_before_connecting() {
        let ok = |url: &str| check_learner_url(url).unwrap();
        assert_eq!(ok("http://10.0.0.2:50051"), "10.0.0.2:50051");
        assert_eq!(ok("https://learner.lab:8443/"), "learner.lab:8443");
        assert_eq!(ok("http://learner"), "learner:80");
        assert_eq!(ok("https://learner"), "learner:443");
        assert_eq!(ok("http://[::1]:50051"), "[::1]:50051");
        assert_eq!(ok("http://[::1]"), "[::1]:80");
        let refused = |url: &str| check_learner_url(url).unwrap_err().to_string();
        for (url, says) in [
            ("localhost:50051", "no scheme: write http://localhost:50051"),
            ("ftp://learner:21", "the scheme is `ftp`"),
            ("http://learner:99999", "port 99999 is not in 1..=65535"),
            ("http://learner:0", "port 0 is not in 1..=65535"),
            ("http://learner:http", "`http` is not a port number"),
            ("http://:50051", "no host"),
            ("http://", "no host"),
            ("http://user:pw@learner:1", "pass --token"),
        ] {
            let message = refused(url);
            assert!(message.starts_with(&format!("--learner {url}: ")), "{message}");
            assert!(message.contains(says), "{url}: {message}");
        }
    }

    #[test]
    fn only_what_time_can_mend_is_retried() {
        let mapped = |http: u16| {
            Status::new(
                if http == 503 { Code::Unavailable } else { Code::Unknown },
                format!("grpc-status header missing, mapped from HTTP status code {http}"),
            )
        };
        for (status, retried) in [
            (Status::unavailable("tcp connect error: Connection refused"), true),
            (Status::deadline_exceeded("no answer from the learner within 35 s"), true),
            (Status::unknown("h2 protocol error: connection reset"), true),
            (Status::cancelled("operation was canceled"), true),
            (mapped(503), true),
            (mapped(500), true),
            (mapped(429), true),
            (Status::unauthenticated("a wrong token"), false),
            (Status::failed_precondition("another config"), false),
            (Status::invalid_argument("episode 3: step 2: reward is not finite"), false),
            (mapped(431), false),
            (mapped(404), false),
            (mapped(400), false),
        ] {
            assert_eq!(transient(&status), retried, "{status:?}");
        }
    }

    #[test]
    fn a_refusal_says_what_to_do() {
        let said = |status: Status| LinkError::refused("this actor", &status).to_string();
        assert!(said(Status::unauthenticated("a wrong token")).contains("check --token"));
        let header =
            Status::unknown("grpc-status header missing, mapped from HTTP status code 431");
        assert!(said(header).contains("is the token this long?"));
        let plain = said(Status::failed_precondition("the config differs"));
        assert_eq!(plain, "the learner refused this actor: the config differs");
    }

    #[test]
    fn tokens_must_fit_a_header() {
        assert!(check_token("0123456789abcdef").is_ok());
        let long = "x".repeat(20_000);
        assert_eq!(
            check_token(&long).unwrap_err().to_string(),
            "the token is 20000 bytes; at most 1024 fit in a request header"
        );
        assert!(matches!(check_token("with space"), Err(LinkError::TokenNotAscii)));
    }
}
