//! A 3Dconnexion SpaceMouse as the person's intervention device (its HID report layouts, wired and wireless, are below).
//!
//! - **Discovery**: Linux hidraw nodes whose HID id carries a 3Dconnexion vendor id (0x046D,
//!   0x256F); the wireless receivers (0x256F:0xC62E, 0xC652) use the one-report layout.
//! - **Reports**: wired models send translation in report 1 and rotation in report 2 (3 x
//!   int16 LE each, bytes 1-6); wireless ones all six axes in report 1 (bytes 1-12); buttons
//!   in report 3, byte 1 (bit 0 left, bit 1 right).
//! - **Mapping**: raw axes / `full_scale` -> dead-band -> the configured signed axis map onto
//!   the TCP twist (the common one is [-y, x, z, -roll, -pitch, -yaw]); the left button closes
//!   the gripper, the right one opens it.
//! - **Intervention**: any axis beyond the dead-band, or a button, means the person has the
//!   arm. A device that disappears mid-episode ends the takeover, warns once, and from then on
//!   asks the arm to hold (a zero twist) until it is back.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use super::{Hand, InterventionSource, TakeoverReason, spawn_reader};
use crate::env::{Action, Observation};

pub const VENDOR_IDS: [u16; 2] = [0x046D, 0x256F];
pub const WIRELESS: [(u16, u16); 2] = [(0x256F, 0xC62E), (0x256F, 0xC652)];

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReportLayout {
    /// Report 1 translation, report 2 rotation.
    Wired,
    /// Report 1 all six axes.
    Wireless,
}

/// SpaceMouse settings ([spacemouse] in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpaceMouseConfig {
    /// Raw count at full deflection (about 350).
    pub full_scale: f64,
    /// Normalised deflection below which an axis reads 0 (and does not take over).
    pub dead_band: f64,
    /// Gain on the mapped twist (1: full deflection = full action).
    pub gain: f64,
    /// For each twist component (dx, dy, dz, rx, ry, rz): the raw axis (1-6: x, y, z, roll,
    /// pitch, yaw) it reads, negative to flip it.
    pub axis_map: [i8; 6],
}

impl Default for SpaceMouseConfig {
    /// `[spacemouse]` of `configs/defaults.toml`, where its defaults are written.
    fn default() -> Self {
        crate::util::defaults::section(crate::util::defaults::SHARED, "spacemouse")
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpaceMouseError {
    #[error("SpaceMouse report {id} has {got} bytes, at least {needed} expected")]
    ShortReport { id: u8, needed: usize, got: usize },
    #[error(
        "no 3Dconnexion device among the hidraw nodes ({0}); is it plugged in, and readable (udev rule)?"
    )]
    NotFound(String),
    #[error("{path}: {detail}")]
    Io { path: PathBuf, detail: String },
    #[error("axis_map entry {0} must be one of +-1..=6")]
    BadAxisMap(i8),
}

/// The device's latest readings.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Readings {
    /// x, y, z, roll, pitch, yaw, raw counts.
    pub axes: [i16; 6],
    /// bit 0 left, bit 1 right.
    pub buttons: u8,
}

fn axes_le(bytes: &[u8], count: usize) -> impl Iterator<Item = i16> + '_ {
    (0..count).map(move |i| i16::from_le_bytes([bytes[1 + 2 * i], bytes[2 + 2 * i]]))
}

/// Applies one HID report to `readings`. Unknown report ids are ignored (the devices send a
/// few that carry nothing for us).
pub fn apply_report(
    layout: ReportLayout,
    report: &[u8],
    readings: &mut Readings,
) -> Result<(), SpaceMouseError> {
    let Some(&id) = report.first() else { return Ok(()) };
    let need = |needed: usize| {
        if report.len() < needed {
            Err(SpaceMouseError::ShortReport { id, needed, got: report.len() })
        } else {
            Ok(())
        }
    };
    match (layout, id) {
        (ReportLayout::Wired, 1) => {
            need(7)?;
            for (slot, v) in readings.axes[..3].iter_mut().zip(axes_le(report, 3)) {
                *slot = v;
            }
        }
        (ReportLayout::Wired, 2) => {
            need(7)?;
            for (slot, v) in readings.axes[3..].iter_mut().zip(axes_le(report, 3)) {
                *slot = v;
            }
        }
        (ReportLayout::Wireless, 1) => {
            need(13)?;
            for (slot, v) in readings.axes.iter_mut().zip(axes_le(report, 6)) {
                *slot = v;
            }
        }
        (_, 3) => {
            need(2)?;
            readings.buttons = report[1];
        }
        _ => {}
    }
    Ok(())
}

impl SpaceMouseConfig {
    pub fn validate(&self) -> Result<(), SpaceMouseError> {
        match self.axis_map.iter().find(|a| !(1..=6).contains(&a.unsigned_abs())) {
            Some(bad) => Err(SpaceMouseError::BadAxisMap(*bad)),
            None => Ok(()),
        }
    }

    /// The TCP twist (action units) the readings ask for: normalised, dead-banded, mapped.
    pub fn twist(&self, r: &Readings) -> [f64; 6] {
        let normalised = r.axes.map(|raw| {
            let v = (raw as f64 / self.full_scale).clamp(-1.0, 1.0);
            if v.abs() < self.dead_band {
                0.0
            } else {
                (v - self.dead_band * v.signum()) / (1.0 - self.dead_band)
            }
        });
        std::array::from_fn(|i| {
            let m = self.axis_map[i];
            let v = normalised[(m.unsigned_abs() - 1) as usize] * m.signum() as f64;
            (v * self.gain).clamp(-1.0, 1.0)
        })
    }

    /// Whether the person is using the device: an axis beyond the dead-band, or a button.
    pub fn engaged(&self, r: &Readings) -> bool {
        r.buttons != 0
            || r.axes.iter().any(|&raw| (raw as f64 / self.full_scale).abs() >= self.dead_band)
    }
}

/// A hidraw node that is a 3Dconnexion device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Device {
    pub path: PathBuf,
    pub vendor: u16,
    pub product: u16,
    pub layout: ReportLayout,
}

/// Parses a hidraw uevent's `HID_ID=0003:0000256F:0000C62E` line into (vendor, product).
pub fn parse_hid_id(uevent: &str) -> Option<(u16, u16)> {
    let id = uevent.lines().find_map(|l| l.strip_prefix("HID_ID="))?;
    let mut parts = id.split(':');
    let _bus = parts.next()?;
    let vendor = u32::from_str_radix(parts.next()?, 16).ok()?;
    let product = u32::from_str_radix(parts.next()?, 16).ok()?;
    Some((vendor as u16, product as u16))
}

/// 3Dconnexion devices among `sys_class_hidraw` (normally /sys/class/hidraw).
pub fn discover(sys_class_hidraw: &Path) -> Result<Vec<Device>, SpaceMouseError> {
    let entries = std::fs::read_dir(sys_class_hidraw).map_err(|e| SpaceMouseError::Io {
        path: sys_class_hidraw.to_path_buf(),
        detail: e.to_string(),
    })?;
    let mut found = Vec::new();
    for entry in entries.flatten() {
        let Ok(uevent) = std::fs::read_to_string(entry.path().join("device/uevent")) else {
            continue;
        };
        let Some((vendor, product)) = parse_hid_id(&uevent) else { continue };
        if VENDOR_IDS.contains(&vendor) {
            let layout = if WIRELESS.contains(&(vendor, product)) {
                ReportLayout::Wireless
            } else {
                ReportLayout::Wired
            };
            found.push(Device {
                path: Path::new("/dev").join(entry.file_name()),
                vendor,
                product,
                layout,
            });
        }
    }
    found.sort_by(|a, b| a.path.cmp(&b.path));
    Ok(found)
}

/// Readings shared between the reader thread and the intervention source.
#[derive(Debug, Default)]
struct Shared {
    readings: Readings,
}

/// The person with a SpaceMouse, as an [`InterventionSource`].
pub struct SpaceMouseOperator {
    config: SpaceMouseConfig,
    shared: Arc<Mutex<Shared>>,
    connected: Arc<AtomicBool>,
    hand: Hand,
}

impl SpaceMouseOperator {
    /// Reads reports from `source` (a hidraw node, or recorded bytes in tests) on a named
    /// thread. `source` returning an error or end-of-file is a disconnect.
    pub fn spawn(
        config: SpaceMouseConfig,
        layout: ReportLayout,
        mut source: Box<dyn Read + Send>,
    ) -> Result<Self, SpaceMouseError> {
        config.validate()?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let s = shared.clone();
        let mut buffer = [0u8; 64];
        let connected = spawn_reader("spacemouse", move || match source.read(&mut buffer) {
            Ok(0) | Err(_) => false,
            Ok(n) => {
                if let Err(e) = apply_report(
                    layout,
                    &buffer[..n],
                    &mut s.lock().expect("spacemouse readings").readings,
                ) {
                    tracing::warn!("SpaceMouse: {e}");
                }
                true
            }
        });
        Ok(Self { config, shared, connected, hand: Hand::new("SpaceMouse") })
    }

    /// Always in control (recording demonstrations, `pact teleop`): an untouched device holds.
    pub fn demonstrating(mut self, on: bool) -> Self {
        self.hand.demonstrating(on);
        self
    }

    /// Opens the first device `discover` finds.
    pub fn open(config: SpaceMouseConfig) -> Result<Self, SpaceMouseError> {
        let devices = discover(Path::new("/sys/class/hidraw"))?;
        let device = devices
            .into_iter()
            .next()
            .ok_or_else(|| SpaceMouseError::NotFound("/sys/class/hidraw".into()))?;
        let file = std::fs::File::open(&device.path).map_err(|e| SpaceMouseError::Io {
            path: device.path.clone(),
            detail: e.to_string(),
        })?;
        Self::spawn(config, device.layout, Box::new(file))
    }

    pub fn connected(&self) -> bool {
        self.connected.load(Ordering::SeqCst)
    }
}

impl super::PersonDevice for SpaceMouseOperator {
    fn configure(&mut self, demonstrating: bool, handback_ticks: u32) {
        self.hand.configure(demonstrating, handback_ticks);
    }

    fn in_control(&self) -> bool {
        self.hand.in_control()
    }
}

impl InterventionSource for SpaceMouseOperator {
    fn reset(&mut self, _seed: u64) {
        self.hand.reset();
    }

    fn intervene(&mut self, _observation: &Observation, _policy_action: &Action) -> Option<Action> {
        let readings = self.shared.lock().expect("spacemouse readings").readings;
        let gripper = match readings.buttons {
            b if b & 1 != 0 => Some(-1.0),
            b if b & 2 != 0 => Some(1.0),
            _ => None,
        };
        self.hand.tick(
            self.connected(),
            self.config.engaged(&readings),
            gripper,
            self.config.twist(&readings),
        )
    }

    fn takeover_reason(&self) -> Option<TakeoverReason> {
        self.hand.takeover_reason()
    }
}

impl SpaceMouseConfig {
    /// The section's rules as config validation reports them; the error names the field.
    #[allow(
        clippy::neg_cmp_op_on_partial_ord,
        reason = "`!(x > 0.0)` rejects NaN along with the values out of range"
    )]
    pub fn validate_section(&self) -> crate::util::validate::FieldCheck {
        self.validate().map_err(|e| ("spacemouse.axis_map", e.to_string()))?;
        if !(self.full_scale > 0.0) {
            return Err((
                "spacemouse.full_scale",
                format!("must be positive, got {}", self.full_scale),
            ));
        }
        if !(0.0..1.0).contains(&self.dead_band) {
            return Err((
                "spacemouse.dead_band",
                format!("must be in [0, 1), got {}", self.dead_band),
            ));
        }
        Ok(())
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    /// Report bytes as the documented layouts define them.
    fn wired_translation(x: i16, y: i16, z: i16) -> Vec<u8> {
        let mut r = vec![1u8];
        for v in [x, y, z] {
            r.extend(v.to_le_bytes());
        }
        r
    }

    #[test]
    fn wired_reports_fill_translation_then_rotation() {
        let mut r = Readings::default();
        apply_report(ReportLayout::Wired, &wired_translation(350, -175, 0), &mut r).unwrap();
        // Report 2: roll 0x0010 = 16, pitch -1 (0xFFFF), yaw 0x015E = 350, little endian.
        apply_report(ReportLayout::Wired, &[2, 0x10, 0x00, 0xFF, 0xFF, 0x5E, 0x01], &mut r)
            .unwrap();
        assert_eq!(r.axes, [350, -175, 0, 16, -1, 350]);
        apply_report(ReportLayout::Wired, &[3, 0b10], &mut r).unwrap();
        assert_eq!(r.buttons, 2);
        assert_eq!(
            apply_report(ReportLayout::Wired, &[1, 0, 0], &mut r),
            Err(SpaceMouseError::ShortReport { id: 1, needed: 7, got: 3 })
        );
    }

    #[test]
    fn wireless_reports_carry_all_six_axes() {
        let mut report = vec![1u8];
        for v in [1i16, -2, 3, -4, 5, -350] {
            report.extend(v.to_le_bytes());
        }
        let mut r = Readings::default();
        apply_report(ReportLayout::Wireless, &report, &mut r).unwrap();
        assert_eq!(r.axes, [1, -2, 3, -4, 5, -350]);
        // The wired reading of the same bytes would only take three axes.
        let mut wired = Readings::default();
        apply_report(ReportLayout::Wired, &report, &mut wired).unwrap();
        assert_eq!(wired.axes, [1, -2, 3, 0, 0, 0]);
    }

    #[test]
    fn dead_band_scaling_and_the_axis_map() {
        let c = SpaceMouseConfig::default();
        // y = +350 (full) -> dx = -1; x = 175 (0.5) -> dy = (0.5 - 0.08)/0.92 = 0.456522;
        // z = 20 (0.057 < 0.08) -> 0; yaw = -350 -> rz = +1.
        let r = Readings { axes: [175, 350, 20, 0, 0, -350], buttons: 0 };
        let t = c.twist(&r);
        assert_eq!(t[0], -1.0);
        assert!((t[1] - 0.456_521_739).abs() < 1e-9);
        assert_eq!((t[2], t[5]), (0.0, 1.0));
        assert!(c.engaged(&r));
        // Inside the dead-band on every axis, no button: not engaged; a button alone is.
        let still = Readings { axes: [20, -20, 10, 0, 5, -27], buttons: 0 };
        assert!(!c.engaged(&still));
        assert_eq!(c.twist(&still), [0.0; 6]);
        assert!(c.engaged(&Readings { buttons: 1, ..still }));
        assert!(SpaceMouseConfig { axis_map: [1, 2, 3, 4, 5, 7], ..c }.validate().is_err());
    }

    #[test]
    fn hid_ids_and_discovery() {
        assert_eq!(
            parse_hid_id("DRIVER=hid-generic\nHID_ID=0003:0000256F:0000C62E\nHID_NAME=3Dconnexion"),
            Some((0x256F, 0xC62E))
        );
        assert_eq!(parse_hid_id("HID_NAME=x"), None);
        let dir = tempfile::tempdir().unwrap();
        for (node, id) in [
            ("hidraw0", "0003:0000046A:00000001"),
            ("hidraw1", "0003:0000256F:0000C652"),
            ("hidraw2", "0003:0000046D:0000C626"),
        ] {
            std::fs::create_dir_all(dir.path().join(node).join("device")).unwrap();
            std::fs::write(dir.path().join(node).join("device/uevent"), format!("HID_ID={id}\n"))
                .unwrap();
        }
        let found = discover(dir.path()).unwrap();
        assert_eq!(found.len(), 2);
        assert_eq!(
            (found[0].path.clone(), found[0].layout),
            (PathBuf::from("/dev/hidraw1"), ReportLayout::Wireless)
        );
        assert_eq!((found[1].product, found[1].layout), (0xC626, ReportLayout::Wired));
    }

    /// Reports one at a time, then a disconnect.
    struct Fixture(std::collections::VecDeque<Vec<u8>>);

    impl Read for Fixture {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            std::thread::sleep(std::time::Duration::from_millis(5));
            match self.0.pop_front() {
                Some(r) => {
                    buf[..r.len()].copy_from_slice(&r);
                    Ok(r.len())
                }
                None => Err(std::io::Error::new(std::io::ErrorKind::NotConnected, "unplugged")),
            }
        }
    }

    #[test]
    fn a_push_takes_over_and_a_disconnect_ends_it_and_holds() {
        let reports = vec![wired_translation(0, 300, 0), vec![3, 1]].into();
        let mut op = SpaceMouseOperator::spawn(
            SpaceMouseConfig::default(),
            ReportLayout::Wired,
            Box::new(Fixture(reports)),
        )
        .unwrap();
        let obs = Observation::at_rest();
        let first = loop {
            if let Some(a) = op.intervene(&obs, &Action::ZERO) {
                break a;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        };
        assert_eq!(op.takeover_reason(), Some(TakeoverReason::Person));
        assert!(first.0[0] < -0.8, "y pushed -> -dx: {:?}", first.0);
        // The device goes away: hold (zero twist), the gripper as last commanded.
        while op.connected() {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        let hold = op.intervene(&obs, &Action::ZERO).unwrap();
        assert_eq!(&hold.0[..6], &[0.0; 6]);
        assert_eq!(hold.0[6], -1.0);
        assert_eq!(op.takeover_reason(), None);
    }
}
