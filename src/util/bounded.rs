//! Reading a file a user names, up to a size: a config or a token file that turns out to be
//! `/dev/zero`, a log or a disk image is refused with its limit instead of growing memory
//! without bound.

use std::io::Read;
use std::path::Path;

/// The whole of `path` if it is at most `max_bytes` long; an `InvalidData` error naming the
/// limit if it is longer (a file that grows while read, or a device that never ends, stops at
/// the limit).
pub fn read(path: &Path, max_bytes: u64) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(max_bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("longer than the {} this file may be", bytes_limit(max_bytes)),
        ));
    }
    Ok(bytes)
}

/// [`read`], as UTF-8 text.
pub fn read_to_string(path: &Path, max_bytes: u64) -> std::io::Result<String> {
    String::from_utf8(read(path, max_bytes)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

fn bytes_limit(bytes: u64) -> String {
    match bytes {
        b if b >= 1 << 20 && b % (1 << 20) == 0 => format!("{} MiB", b >> 20),
        b if b >= 1 << 10 && b % (1 << 10) == 0 => format!("{} KiB", b >> 10),
        b => crate::util::plural::count(b, "byte"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_within_the_limit_is_read_whole_and_a_longer_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("token");
        std::fs::write(&path, "0123456789").unwrap();
        assert_eq!(read_to_string(&path, 10).unwrap(), "0123456789");
        let error = read(&path, 9).unwrap_err();
        assert_eq!(error.kind(), std::io::ErrorKind::InvalidData);
        assert_eq!(error.to_string(), "longer than the 9 bytes this file may be");
        assert_eq!(bytes_limit(4 << 20), "4 MiB");
        assert_eq!(bytes_limit(64 << 10), "64 KiB");
    }

    #[cfg(unix)]
    #[test]
    fn an_endless_device_stops_at_the_limit() {
        let error = read(Path::new("/dev/zero"), 1 << 16).unwrap_err();
        assert!(error.to_string().contains("64 KiB"), "{error}");
        let text = read_to_string(Path::new("/dev/urandom"), 1 << 10);
        assert!(text.is_err());
    }

    #[test]
    fn binary_content_is_not_text() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("config.toml");
        std::fs::write(&path, [b'a', 0xff, b'b']).unwrap();
        assert_eq!(read_to_string(&path, 100).unwrap_err().to_string(), "not UTF-8 text (byte 1)");
    }
}
