//! The person's session of this process, opened from the config on first use: one person,
//! one device, one clock for every episode the process runs (a training's demonstrations and
//! its supervised episodes alike), so a replayed event stream runs on across them.

use std::io::Read;
use std::sync::{Arc, Mutex};

use crate::config::Config;
use crate::env::EnvError;
use crate::person::Session;
use crate::robot::Robot;
use crate::teleop::clock::Clock;
use crate::teleop::gamepad::GamepadOperator;
use crate::teleop::keyboard::{COMMAND_KEYS_HELP, KeyboardOperator, MOTION_KEYS_HELP};
use crate::teleop::replay::{self, EventLog};
use crate::teleop::spacemouse::SpaceMouseOperator;
use crate::teleop::{Commands, InterventionDevice, PersonDevice};

/// Who operates, as a command line asks: applied over a run's config (a remote actor applies
/// them over the learner's).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OperatorChoice {
    pub profile: Option<crate::task::operator::OperatorProfile>,
    pub device: Option<InterventionDevice>,
    /// `person.device_events`, `person.record_device_events`.
    pub device_events: Option<std::path::PathBuf>,
    pub record_device_events: Option<std::path::PathBuf>,
    /// `person.view`.
    pub view: bool,
}

impl OperatorChoice {
    pub fn apply(&self, config: &mut Config) {
        if let Some(profile) = self.profile {
            config.operator.profile = profile;
        }
        if let Some(device) = self.device {
            config.intervention_device = device;
        }
        if self.device_events.is_some() {
            config.person.device_events = self.device_events.clone();
        }
        if self.record_device_events.is_some() {
            config.person.record_device_events = self.record_device_events.clone();
        }
        config.person.view |= self.view;
    }
}

/// The process's session, opened by the first [`session`] call.
static SESSION: Mutex<Option<Arc<Session>>> = Mutex::new(None);

/// This process's person's session, opened from `config` the first time.
pub fn session(config: &Config) -> Result<Arc<Session>, EnvError> {
    let mut slot = SESSION.lock().expect("the person's session");
    if let Some(session) = slot.as_ref() {
        return Ok(session.clone());
    }
    let session = Arc::new(open(config, crate::util::interrupt::flag())?);
    *slot = Some(session.clone());
    Ok(session)
}

/// The process's session, if one was opened.
pub fn open_session() -> Option<Arc<Session>> {
    SESSION.lock().expect("the person's session").clone()
}

/// A session over `config.intervention_device` (or a replay of its recorded input); quit
/// raises `stop`.
pub fn open(
    config: &Config,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> Result<Session, EnvError> {
    let kind = config.intervention_device;
    let device = kind.name();
    let error = |detail: String| EnvError::InterventionDevice { device, detail };
    let person = &config.person;
    let control_hz = config.control.control_hz;
    // On the real arm the Enter key's line reader (`real::spawn_operator_keys`) adds its
    // success marks to the same queue.
    let commands = if config.robot == Robot::A1x {
        crate::world::real::operator_commands()
    } else {
        Commands::default()
    };
    if kind == InterventionDevice::Spacemouse
        && (person.device_events.is_some() || person.record_device_events.is_some())
    {
        return Err(error(
            "recording and replaying device events is for the keyboard and the gamepad".into(),
        ));
    }
    if let Some(path) = &person.device_events {
        let events = replay::read_events(path, kind).map_err(|e| error(e.to_string()))?;
        tracing::info!(
            "replaying {} of {device} input from {} on a virtual clock",
            crate::util::plural::count(events.len() as u64, "event"),
            path.display()
        );
        let (source, gate) = replay::replay(events);
        let clock = Clock::virtual_time(control_hz, Some(gate));
        let operator: Box<dyn PersonDevice> = match kind {
            InterventionDevice::Keyboard => Box::new(KeyboardOperator::spawn(
                config.keyboard.clone(),
                Box::new(source),
                clock.clone(),
                commands.clone(),
            )),
            InterventionDevice::Gamepad => Box::new(GamepadOperator::spawn(
                config.gamepad.clone(),
                [None; crate::teleop::gamepad::ABS_COUNT],
                Box::new(source),
                commands.clone(),
            )),
            InterventionDevice::Spacemouse => unreachable!("refused above"),
        };
        return Ok(Session::new(person.clone(), operator, clock, commands, stop));
    }
    let clock = Clock::wall(control_hz);
    let log = person
        .record_device_events
        .as_ref()
        .map(|path| {
            EventLog::create(path, kind).map_err(|e| {
                error(format!("cannot record device events to {}: {e}", path.display()))
            })
        })
        .transpose()?;
    let record_clock = clock.clone();
    let record = move |source: Box<dyn Read + Send>| -> Box<dyn Read + Send> {
        match log {
            Some(log) => Box::new(log.recording(source, record_clock)),
            None => source,
        }
    };
    match kind {
        InterventionDevice::Keyboard => {
            let operator = KeyboardOperator::open(
                config.keyboard.clone(),
                clock.clone(),
                commands.clone(),
                record,
            )
            .map_err(|e| {
                error(format!("the terminal on standard input cannot be read key by key: {e}"))
            })?;
            tracing::info!("keys: {MOTION_KEYS_HELP}; {COMMAND_KEYS_HELP}");
            Ok(Session::new(person.clone(), Box::new(operator), clock, commands, stop))
        }
        InterventionDevice::Gamepad => {
            let operator = GamepadOperator::open(config.gamepad.clone(), commands.clone(), record)
                .map_err(|e| error(e.to_string()))?;
            let g = &config.gamepad;
            tracing::info!(
                "gamepad buttons: {:?} close, {:?} open, {:?} success, {:?} failure, {:?} reset, \
                 {:?} pause, {:?} quit",
                g.close_button,
                g.open_button,
                g.success_button,
                g.failure_button,
                g.reset_button,
                g.pause_button,
                g.quit_button
            );
            Ok(Session::new(person.clone(), Box::new(operator), clock, commands, stop))
        }
        InterventionDevice::Spacemouse => {
            let operator = SpaceMouseOperator::open(config.spacemouse.clone())
                .map_err(|e| error(e.to_string()))?;
            let session = Session::new(
                person.clone(),
                Box::new(operator),
                clock.clone(),
                commands.clone(),
                stop,
            );
            // The SpaceMouse's buttons are the gripper's: the person's commands come from the
            // terminal's keys. The real arm reads its own keys (Enter, e-stop) line by line.
            if config.robot == Robot::A1x {
                return Ok(session);
            }
            match KeyboardOperator::open(config.keyboard.clone(), clock, commands, |s| s) {
                Ok(terminal) => {
                    tracing::info!("keys: {COMMAND_KEYS_HELP}");
                    Ok(session.keeping(Box::new(terminal)))
                }
                Err(e) => {
                    tracing::warn!(
                        "no terminal for the success, failure, reset and pause keys ({e}): \
                         the task's rule ends the episodes"
                    );
                    Ok(session)
                }
            }
        }
    }
}
