//! The A1X's CAN-FD frames (the layouts are documented at each frame below): pure encode/decode, no I/O.
//!
//! Every field is a big-endian int16. Commands carry five fields per joint (p_des, v_des, kp,
//! kd, t_ff), each clamped to its range and scaled (`int16 = round(value x scale)`); joint j
//! starts at byte 10 j, field k at 10 j + 2 k. Feedback carries (position, velocity, effort)
//! for seven groups, then a constant 6-byte footer.

use crate::robot::driver::CanFrame;

pub const HEARTBEAT_ID: u32 = 0x023;
pub const JOINT_COMMAND_ID: u32 = 0x050;
pub const GRIPPER_COMMAND_ID: u32 = 0x051;
pub const FEEDBACK_ID: u32 = 0x052;
pub const FUNCTION_ID: u32 = 0x053;
pub const STATUS_ID: u32 = 0x054;
pub const VERSION_ID: u32 = 0x055;

pub const JOINTS: usize = 6;
pub const JOINT_COMMAND_LEN: usize = 60;
pub const GRIPPER_COMMAND_LEN: usize = 10;
pub const FEEDBACK_LEN: usize = 48;
pub const FEEDBACK_GROUPS: usize = 7;
pub const STATUS_LEN: usize = 16;
pub const VERSION_LEN: usize = 64;

/// One command field: its clamp and scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Field {
    pub name: &'static str,
    pub min: f64,
    pub max: f64,
    pub scale: f64,
}

/// p_des (rad), v_des (rad/s), kp, kd, t_ff, in frame order.
pub const FIELDS: [Field; 5] = [
    Field { name: "p_des", min: -6.5, max: 6.5, scale: 4700.0 },
    Field { name: "v_des", min: -40.0, max: 40.0, scale: 750.0 },
    Field { name: "kp", min: 0.0, max: 500.0, scale: 60.0 },
    Field { name: "kd", min: 0.0, max: 200.0, scale: 150.0 },
    Field { name: "t_ff", min: -50.0, max: 50.0, scale: 600.0 },
];

pub const POSITION_DIVISOR: f64 = 4700.0;
pub const VELOCITY_DIVISOR: f64 = 750.0;
pub const EFFORT_DIVISOR: f64 = 600.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("CAN frame 0x{got:03X} where 0x{expected:03X} was expected")]
    WrongId { expected: u32, got: u32 },
    #[error("CAN frame 0x{id:03X} has {got} data bytes, the A1X sends {expected}")]
    WrongLength { id: u32, expected: usize, got: usize },
    #[error("{field} of joint {joint} is not finite")]
    NonFinite { field: &'static str, joint: usize },
    #[error("function code {0} is not one the A1X documents (1, 2, 5, 6)")]
    UnknownFunction(u8),
}

/// One joint's (or the gripper's) command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorCommand {
    pub p_des_rad: f64,
    pub v_des_rad_per_s: f64,
    pub kp: f64,
    pub kd: f64,
    pub t_ff: f64,
}

impl MotorCommand {
    /// A position setpoint with the gains reported to work (only p_des has an observed effect).
    pub fn position(p_des_rad: f64, kp: f64, kd: f64) -> Self {
        Self { p_des_rad, v_des_rad_per_s: 0.0, kp, kd, t_ff: 0.0 }
    }

    fn values(&self) -> [f64; 5] {
        [self.p_des_rad, self.v_des_rad_per_s, self.kp, self.kd, self.t_ff]
    }
}

/// Field values clamped while encoding (the safety layer should make this zero).
pub type ClampedFields = usize;

fn encode_motor(
    command: &MotorCommand,
    joint: usize,
    out: &mut [u8],
) -> Result<ClampedFields, CodecError> {
    let mut clamped = 0;
    for (k, (field, value)) in FIELDS.iter().zip(command.values()).enumerate() {
        if !value.is_finite() {
            return Err(CodecError::NonFinite { field: field.name, joint });
        }
        let limited = value.clamp(field.min, field.max);
        clamped += (limited != value) as usize;
        let raw = (limited * field.scale).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16;
        out[2 * k..2 * k + 2].copy_from_slice(&raw.to_be_bytes());
    }
    Ok(clamped)
}

/// 0x050: the six joints' commands (60 bytes).
pub fn encode_joint_command(
    commands: &[MotorCommand; JOINTS],
) -> Result<(CanFrame, ClampedFields), CodecError> {
    let mut data = vec![0u8; JOINT_COMMAND_LEN];
    let mut clamped = 0;
    for (j, command) in commands.iter().enumerate() {
        clamped += encode_motor(command, j, &mut data[10 * j..10 * j + 10])?;
    }
    Ok((CanFrame { id: JOINT_COMMAND_ID, data }, clamped))
}

/// 0x051: the gripper's command (10 bytes: a frame built longer is ignored by the arm).
pub fn encode_gripper_command(
    command: &MotorCommand,
) -> Result<(CanFrame, ClampedFields), CodecError> {
    let mut data = vec![0u8; GRIPPER_COMMAND_LEN];
    let clamped = encode_motor(command, JOINTS, &mut data)?;
    Ok((CanFrame { id: GRIPPER_COMMAND_ID, data }, clamped))
}

fn check(frame: &CanFrame, id: u32, len: usize) -> Result<(), CodecError> {
    if frame.id != id {
        return Err(CodecError::WrongId { expected: id, got: frame.id });
    }
    if frame.data.len() != len {
        return Err(CodecError::WrongLength { id, expected: len, got: frame.data.len() });
    }
    Ok(())
}

fn int16(data: &[u8], at: usize) -> i16 {
    i16::from_be_bytes([data[at], data[at + 1]])
}

/// Decodes a command frame back into values (the emulator's side; also the round-trip tests).
pub fn decode_joint_command(frame: &CanFrame) -> Result<[MotorCommand; JOINTS], CodecError> {
    check(frame, JOINT_COMMAND_ID, JOINT_COMMAND_LEN)?;
    Ok(std::array::from_fn(|j| decode_motor(&frame.data[10 * j..10 * j + 10])))
}

pub fn decode_gripper_command(frame: &CanFrame) -> Result<MotorCommand, CodecError> {
    check(frame, GRIPPER_COMMAND_ID, GRIPPER_COMMAND_LEN)?;
    Ok(decode_motor(&frame.data))
}

fn decode_motor(data: &[u8]) -> MotorCommand {
    let v = |k: usize| int16(data, 2 * k) as f64 / FIELDS[k].scale;
    MotorCommand { p_des_rad: v(0), v_des_rad_per_s: v(1), kp: v(2), kd: v(3), t_ff: v(4) }
}

/// 0x053 function codes (only the documented ones: others have locked an arm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    Enable = 1,
    /// Motors limp, telemetry freezes. Not a safe stop: the arm has no brakes.
    Release = 2,
    ClearDisconnect = 5,
    EnableAfterClear = 6,
}

impl Function {
    /// Recovering from a release (and enabling from power-on) takes 1 -> 5 -> 6.
    pub const ENABLE_SEQUENCE: [Function; 3] =
        [Function::Enable, Function::ClearDisconnect, Function::EnableAfterClear];

    pub fn encode(self) -> CanFrame {
        CanFrame { id: FUNCTION_ID, data: vec![self as u8] }
    }

    pub fn decode(frame: &CanFrame) -> Result<Self, CodecError> {
        check(frame, FUNCTION_ID, 1)?;
        match frame.data[0] {
            1 => Ok(Function::Enable),
            2 => Ok(Function::Release),
            5 => Ok(Function::ClearDisconnect),
            6 => Ok(Function::EnableAfterClear),
            other => Err(CodecError::UnknownFunction(other)),
        }
    }
}

/// One 0x052 group.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotorFeedback {
    pub position_rad: f64,
    pub velocity_rad_per_s: f64,
    pub effort: f64,
}

/// 0x052 at 200 Hz: J1..J6 and a seventh group (not the gripper's position: unresolved).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback {
    pub joints: [MotorFeedback; JOINTS],
    pub group7: MotorFeedback,
}

pub fn decode_feedback(frame: &CanFrame) -> Result<Feedback, CodecError> {
    check(frame, FEEDBACK_ID, FEEDBACK_LEN)?;
    let group = |g: usize| MotorFeedback {
        position_rad: int16(&frame.data, 6 * g) as f64 / POSITION_DIVISOR,
        velocity_rad_per_s: int16(&frame.data, 6 * g + 2) as f64 / VELOCITY_DIVISOR,
        effort: int16(&frame.data, 6 * g + 4) as f64 / EFFORT_DIVISOR,
    };
    Ok(Feedback { joints: std::array::from_fn(group), group7: group(JOINTS) })
}

/// The constant footer of 0x052 as the emulator sends it (its real value is not documented;
/// the decoder does not check it).
pub const FEEDBACK_FOOTER: [u8; 6] = [0; 6];

/// Encodes feedback (the emulator's side), clamping to the int16 range.
pub fn encode_feedback(feedback: &Feedback) -> CanFrame {
    let mut data = vec![0u8; FEEDBACK_LEN];
    let raw = |v: f64, divisor: f64| {
        ((v * divisor).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16).to_be_bytes()
    };
    for (g, m) in feedback.joints.iter().chain(std::iter::once(&feedback.group7)).enumerate() {
        data[6 * g..6 * g + 2].copy_from_slice(&raw(m.position_rad, POSITION_DIVISOR));
        data[6 * g + 2..6 * g + 4].copy_from_slice(&raw(m.velocity_rad_per_s, VELOCITY_DIVISOR));
        data[6 * g + 4..6 * g + 6].copy_from_slice(&raw(m.effort, EFFORT_DIVISOR));
    }
    data[6 * FEEDBACK_GROUPS..].copy_from_slice(&FEEDBACK_FOOTER);
    CanFrame { id: FEEDBACK_ID, data }
}

/// 0x054 at 1 Hz: eight big-endian status words (their meaning is not documented).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    pub words: [u16; 8],
}

pub fn decode_status(frame: &CanFrame) -> Result<Status, CodecError> {
    check(frame, STATUS_ID, STATUS_LEN)?;
    Ok(Status {
        words: std::array::from_fn(|i| {
            u16::from_be_bytes([frame.data[2 * i], frame.data[2 * i + 1]])
        }),
    })
}

/// 0x055 at 1 Hz: version/serial ASCII; byte 7 tells whether the arm has seen a host command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Version {
    pub text: String,
    /// Byte 7 = 0x02: a host command has been received since power-on (0x01 before).
    pub host_seen: bool,
}

pub fn decode_version(frame: &CanFrame) -> Result<Version, CodecError> {
    check(frame, VERSION_ID, VERSION_LEN)?;
    let text = frame
        .data
        .iter()
        .enumerate()
        .filter(|(i, b)| *i != 7 && (b.is_ascii_graphic() || **b == b' '))
        .map(|(_, b)| *b as char)
        .collect::<String>();
    Ok(Version { text: text.trim().to_string(), host_seen: frame.data[7] == 0x02 })
}

/// Encodes a version frame (the emulator's side; its text starts after the flag byte).
pub fn encode_version(text: &str, host_seen: bool) -> CanFrame {
    let mut data = vec![b' '; VERSION_LEN];
    for (i, b) in text.bytes().filter(u8::is_ascii).take(VERSION_LEN - 8).enumerate() {
        data[8 + i] = b;
    }
    data[7] = if host_seen { 0x02 } else { 0x01 };
    CanFrame { id: VERSION_ID, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zero() -> [MotorCommand; JOINTS] {
        [MotorCommand::default(); JOINTS]
    }

    #[test]
    fn joint_command_bytes_match_hand_computation() {
        // Joint 0: p = 1.0 rad -> 4700 = 0x125C; v = -0.5 -> -375 = 0xFE89; kp 20 -> 1200 =
        // 0x04B0; kd 1 -> 150 = 0x0096; t_ff 0.5 -> 300 = 0x012C. Joint 5 p = -0.026 ->
        // round(-122.2) = -122 = 0xFF86 at byte 50.
        let mut commands = zero();
        commands[0] =
            MotorCommand { p_des_rad: 1.0, v_des_rad_per_s: -0.5, kp: 20.0, kd: 1.0, t_ff: 0.5 };
        commands[5].p_des_rad = -0.026;
        let (frame, clamped) = encode_joint_command(&commands).unwrap();
        assert_eq!((frame.id, frame.data.len(), clamped), (0x050, 60, 0));
        assert_eq!(
            &frame.data[0..10],
            &[0x12, 0x5C, 0xFE, 0x89, 0x04, 0xB0, 0x00, 0x96, 0x01, 0x2C]
        );
        assert_eq!(&frame.data[50..52], &[0xFF, 0x86]);
        assert!(frame.data[10..50].iter().all(|b| *b == 0));
    }

    #[test]
    fn every_field_is_clamped_at_its_limits() {
        let over = MotorCommand {
            p_des_rad: 7.0,
            v_des_rad_per_s: -41.0,
            kp: 600.0,
            kd: -1.0,
            t_ff: 51.0,
        };
        let (frame, clamped) = encode_gripper_command(&over).unwrap();
        assert_eq!((frame.id, frame.data.len(), clamped), (0x051, 10, 5));
        let back = decode_gripper_command(&frame).unwrap();
        // 6.5 x 4700 = 30550, -40 x 750 = -30000, 500 x 60 = 30000, 0, 50 x 600 = 30000.
        assert_eq!(&frame.data, &[0x77, 0x56, 0x8A, 0xD0, 0x75, 0x30, 0x00, 0x00, 0x75, 0x30]);
        assert_eq!(
            back,
            MotorCommand { p_des_rad: 6.5, v_des_rad_per_s: -40.0, kp: 500.0, kd: 0.0, t_ff: 50.0 }
        );
        // At the limits exactly: nothing counts as clamped.
        let at = MotorCommand {
            p_des_rad: -6.5,
            v_des_rad_per_s: 40.0,
            kp: 0.0,
            kd: 200.0,
            t_ff: -50.0,
        };
        assert_eq!(encode_gripper_command(&at).unwrap().1, 0);
    }

    #[test]
    fn commands_round_trip_to_the_field_resolution() {
        let mut commands = zero();
        for (j, c) in commands.iter_mut().enumerate() {
            *c = MotorCommand {
                p_des_rad: 0.3 * j as f64 - 1.0,
                v_des_rad_per_s: 0.1,
                kp: 20.0,
                kd: 1.0,
                t_ff: -0.2,
            };
        }
        let back = decode_joint_command(&encode_joint_command(&commands).unwrap().0).unwrap();
        for (a, b) in commands.iter().zip(&back) {
            assert!((a.p_des_rad - b.p_des_rad).abs() <= 0.5 / 4700.0);
            assert!((a.v_des_rad_per_s - b.v_des_rad_per_s).abs() <= 0.5 / 750.0);
            assert_eq!((a.kp, a.kd), (b.kp, b.kd));
            assert!((a.t_ff - b.t_ff).abs() <= 0.5 / 600.0);
        }
    }

    #[test]
    fn feedback_decodes_hand_made_bytes() {
        let mut data = vec![0u8; 48];
        // J1 position 0x125C = 4700 -> 1 rad; J1 velocity 0xFD12 = -750 -> -1 rad/s;
        // J3 (group 2) position 122 -> 0.025957 rad; J1 effort 600 -> 1.
        data[0..2].copy_from_slice(&[0x12, 0x5C]);
        data[2..4].copy_from_slice(&[0xFD, 0x12]);
        data[4..6].copy_from_slice(&600i16.to_be_bytes());
        data[12..14].copy_from_slice(&122i16.to_be_bytes());
        let f = decode_feedback(&CanFrame { id: 0x052, data }).unwrap();
        assert_eq!(
            f.joints[0],
            MotorFeedback { position_rad: 1.0, velocity_rad_per_s: -1.0, effort: 1.0 }
        );
        assert!((f.joints[2].position_rad - 122.0 / 4700.0).abs() < 1e-12);
        let again = decode_feedback(&encode_feedback(&f)).unwrap();
        assert_eq!(again, f);
    }

    #[test]
    fn wrong_ids_and_lengths_are_refused_by_name() {
        let short = CanFrame { id: FEEDBACK_ID, data: vec![0; 12] };
        let err = decode_feedback(&short).unwrap_err();
        assert_eq!(err, CodecError::WrongLength { id: 0x052, expected: 48, got: 12 });
        assert!(err.to_string().contains("0x052") && err.to_string().contains("48"));
        let gripper_as_12 = CanFrame { id: GRIPPER_COMMAND_ID, data: vec![0; 12] };
        assert!(matches!(
            decode_gripper_command(&gripper_as_12),
            Err(CodecError::WrongLength { expected: 10, .. })
        ));
        let err = decode_feedback(&CanFrame { id: 0x054, data: vec![0; 48] }).unwrap_err();
        assert_eq!(err, CodecError::WrongId { expected: 0x052, got: 0x054 });
        assert_eq!(
            Function::decode(&CanFrame { id: FUNCTION_ID, data: vec![9] }),
            Err(CodecError::UnknownFunction(9))
        );
        let mut nan = zero();
        nan[3].kd = f64::NAN;
        assert_eq!(
            encode_joint_command(&nan).unwrap_err(),
            CodecError::NonFinite { field: "kd", joint: 3 }
        );
    }

    #[test]
    fn function_status_and_version_frames() {
        let seq: Vec<u8> = Function::ENABLE_SEQUENCE.iter().map(|f| f.encode().data[0]).collect();
        assert_eq!(seq, vec![1, 5, 6]);
        assert_eq!(Function::decode(&Function::Release.encode()), Ok(Function::Release));
        let mut data = vec![0u8; 16];
        data[0..2].copy_from_slice(&[0x00, 0x12]);
        assert_eq!(decode_status(&CanFrame { id: STATUS_ID, data }).unwrap().words[0], 18);
        let v = decode_version(&encode_version("A1X fw 1.2", true)).unwrap();
        assert!(v.host_seen);
        assert_eq!(v.text, "A1X fw 1.2");
        assert!(!decode_version(&encode_version("A1X fw 1.2", false)).unwrap().host_seen);
    }
}
