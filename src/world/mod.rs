//! The worlds an episode runs in, built from a config: the MuJoCo simulation (`SimEnv`, with
//! the viewer and the MuJoCo arm behind the driver trait), the A1X over its driver
//! (`RealArmEnv`, against the emulated arm or the real one), and the operator who may take
//! over: the scripted operator, or a person in their session (`person.rs`). Everything that
//! runs episodes (demos, training, evaluation) asks here, so `robot = "a1x-emulated"` (or
//! `--robot`) moves a whole run onto the real-arm path, and `--operator person` hands it to a
//! person.

pub mod emulated;
pub mod person;
pub mod real;
pub mod sim;
pub mod sim_arm;
pub mod surroundings;
#[cfg(feature = "viewer")]
pub mod viewer;

use crate::classifier::SuccessClassifier;
use crate::classifier::env::ClassifiedEnv;
use crate::config::Config;
use crate::env::{Env, EnvError, EnvSpec};
use crate::person::{PersonEnv, PersonOperator};
use crate::robot::Robot;
#[cfg(feature = "socketcan")]
use crate::robot::driver::{ArmDriver, a1x::A1xDriver};
use crate::task::operator::OperatorProfile;
use crate::task::{
    TaskExpert, TaskName, TaskWithExpert, assembly, grasp, insertion, pick, pick_place, press,
};
use crate::teleop::InterventionSource;
use crate::teleop::scripted::{Mode, ScriptedOperator};
use crate::vision::ObservationMode;
use crate::world::emulated::{EmulatedArmEnv, EmulatedWorld};
use crate::world::real::{RealArmEnv, SuccessSource};
use crate::world::sim::SimEnv;
use crate::world::surroundings::{MeasuredBoard, MeasuredIn, Surroundings, Unmeasured};

/// Builds the simulated task and its expert from the config.
pub fn build_task(config: &Config) -> Result<TaskWithExpert, EnvError> {
    let (operator, control) = (&config.operator, &config.control);
    let grasp_expert = |strategy| Box::new(grasp::GraspExpert::new(strategy, operator, control));
    Ok(match config.task {
        TaskName::Press => (
            Box::new(press::Press::new(config.press.clone())),
            Box::new(press::PressExpert::new(&config.press, operator, control)),
        ),
        TaskName::Insertion => (
            Box::new(insertion::Insertion::new(config.insertion.clone())),
            Box::new(insertion::InsertionExpert::new(&config.insertion, operator, control)),
        ),
        TaskName::Pick => {
            (Box::new(pick::Pick::new(config.pick.clone())), grasp_expert(pick::Pick::strategy()))
        }
        TaskName::PickPlace => (
            Box::new(pick_place::PickPlace::new(config.pick_place.clone())),
            grasp_expert(pick_place::PickPlace::strategy()),
        ),
        TaskName::Assembly => (
            Box::new(assembly::Assembly::new(config.assembly.clone())),
            grasp_expert(assembly::Assembly::strategy(&config.assembly)),
        ),
    })
}

/// An env and its task's expert, built together from one config.
pub type EnvWithExpert = (Box<dyn Env>, Box<dyn TaskExpert>);

/// The env `config.robot` names, and the task's expert (for the scripted operator).
///
/// On the arm (emulated or real) the learned models see the cameras and the arm's own state:
/// a state run is refused unless the task's state is measured there (insertion's board at a
/// known pose, [`surroundings::MeasuredBoard`]).
pub fn make_env(config: &Config) -> Result<EnvWithExpert, EnvError> {
    let (env, expert) = robot_env(config)?;
    match &config.classifier.reward_model {
        None => Ok((env, expert)),
        Some(dir) => Ok((Box::new(classified(config, env, dir)?), expert)),
    }
}

/// `env` judged by the success classifier in `dir`, which must read the run's frame size.
fn classified(
    config: &Config,
    env: Box<dyn Env>,
    dir: &std::path::Path,
) -> Result<ClassifiedEnv, EnvError> {
    let classifier =
        SuccessClassifier::load(dir).map_err(|e| EnvError::Classifier(e.to_string()))?;
    if classifier.provenance.task != config.task {
        return Err(EnvError::Classifier(format!(
            "{} judges {}, this run is {}",
            dir.display(),
            classifier.provenance.task,
            config.task
        )));
    }
    if classifier.image_size_px() != config.vision.image_size_px {
        return Err(EnvError::Classifier(format!(
            "{} reads {} px frames, this run's are {} px (vision.image_size_px)",
            dir.display(),
            classifier.image_size_px(),
            config.vision.image_size_px
        )));
    }
    ClassifiedEnv::new(env, std::sync::Arc::new(classifier), config.classifier.consecutive_calls)
}

/// The env of `config.robot` itself, before any classifier judges it.
fn robot_env(config: &Config) -> Result<EnvWithExpert, EnvError> {
    let (sim, expert) = SimEnv::with_expert(config)?;
    if config.robot == Robot::Sim {
        return Ok((Box::new(sim), expert));
    }
    let from_state = config.vision.observations == ObservationMode::State;
    if from_state && !measured_on_the_arm(config.task) {
        return Err(EnvError::NoMeasuredState(config.task));
    }
    let spec = sim.spec().clone();
    drop(sim);
    match config.robot {
        Robot::Sim => unreachable!("returned above"),
        Robot::A1xEmulated => emulated_a1x(config, spec).map(|env| (env, expert)),
        Robot::A1x => real_a1x(config, spec).map(|env| (env, expert)),
    }
}

/// Whether `task`'s state can be measured on the arm: insertion, its board placed by a person
/// at `insertion.board_center_in_base_m` with zero yaw, the peg held in the gripper.
pub fn measured_on_the_arm(task: TaskName) -> bool {
    task == TaskName::Insertion
}

/// The arm's own surroundings for a state run: the measured board. Its start poses are those
/// of the fixed board; the emulated world is laid out the same way.
fn fixed_board(config: &Config) -> Config {
    let mut fixed = config.clone();
    fixed.insertion.board_xy_range_m = [0.0, 0.0];
    fixed.insertion.board_yaw_range_rad = 0.0;
    fixed
}

fn emulated_a1x(config: &Config, spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    let (driver, emulator) = emulated::connect(config)?;
    let surroundings: Box<dyn Surroundings> =
        if config.vision.observations == ObservationMode::State {
            let world = EmulatedWorld::spawn(&fixed_board(config), emulator.shared_state())?;
            Box::new(MeasuredIn { board: MeasuredBoard::new(&config.insertion), world })
        } else {
            Box::new(EmulatedWorld::spawn(config, emulator.shared_state())?)
        };
    let env = RealArmEnv::new(Box::new(driver), config, spec, SuccessSource::Rule, surroundings)
        .map_err(|e| EnvError::Driver(e.to_string()))?;
    Ok(Box::new(EmulatedArmEnv::new(env, emulator)))
}

/// What the real arm knows of its task: the measured board for a state run, else nothing
/// (the cameras see it), its models' state the arm's own.
#[cfg_attr(not(feature = "socketcan"), allow(dead_code))]
fn real_surroundings(
    config: &Config,
    spec: &mut EnvSpec,
) -> Result<Box<dyn Surroundings>, EnvError> {
    if config.vision.observations == ObservationMode::State {
        return Ok(Box::new(MeasuredBoard::new(&config.insertion)));
    }
    spec.state_names.truncate(crate::env::ROBOT_STATE_DIM);
    Ok(Box::new(Unmeasured::new(config)?))
}

#[cfg(feature = "socketcan")]
fn real_a1x(config: &Config, spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    let transport =
        crate::robot::driver::socketcan::SocketCanTransport::open(&config.a1x.interface)
            .map_err(|e| EnvError::Driver(e.to_string()))?;
    let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(transport));
    driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
    let success = crate::world::real::operator_success();
    let mut spec = spec;
    let surroundings = real_surroundings(config, &mut spec)?;
    let env = RealArmEnv::new(
        Box::new(driver),
        config,
        spec,
        SuccessSource::Operator(success.clone()),
        surroundings,
    )
    .map_err(|e| EnvError::Driver(e.to_string()))?
    .with_stop(crate::util::interrupt::flag());
    crate::world::real::spawn_operator_keys(success, env.estop());
    Ok(Box::new(env))
}

#[cfg(not(feature = "socketcan"))]
fn real_a1x(_config: &Config, _spec: EnvSpec) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Driver("this build has no SocketCAN support; rebuild with `cargo build --release --features socketcan`".into()))
}

/// Whether a person, not the scripted operator, demonstrates and supervises: on the real
/// arm always, elsewhere with `operator.profile = "person"` (`--operator person`).
pub fn is_person(config: &Config) -> bool {
    config.robot == Robot::A1x || config.operator.profile == OperatorProfile::Person
}

/// The scripted operator over the task's `expert`. `mode` says whether it demonstrates
/// (always in control) or supervises a policy.
pub fn make_operator(
    config: &Config,
    expert: Box<dyn TaskExpert>,
    mode: Mode,
) -> Box<dyn InterventionSource> {
    Box::new(ScriptedOperator::new(
        config.operator.clone(),
        config.control.control_hz,
        mode,
        expert,
    ))
}

/// The env of `config.robot` and whoever may take its arm, built together: the scripted
/// operator, or a person (see [`is_person`]), whose env then runs in their session
/// ([`PersonEnv`]: real time, their marks ending episodes).
pub fn make_supervised(config: &Config, mode: Mode) -> Result<SupervisedEnv, EnvError> {
    let (env, expert) = make_env(config)?;
    if !is_person(config) {
        return Ok((env, make_operator(config, expert, mode)));
    }
    let session = person::session(config)?;
    let operator =
        PersonOperator::new(session.clone(), mode == Mode::Demonstrate, config.control.control_hz);
    let env = if config.person.view { viewed(config, env, &session)? } else { env };
    Ok((Box::new(PersonEnv::new(env, session)), Box::new(operator)))
}

/// The simulation in MuJoCo's viewer with the person's status over it (`--view`), in place of
/// `env`; the person's clock paces it.
#[cfg(feature = "viewer")]
fn viewed(
    config: &Config,
    env: Box<dyn Env>,
    session: &std::sync::Arc<crate::person::Session>,
) -> Result<Box<dyn Env>, EnvError> {
    if config.robot != Robot::Sim {
        return Err(EnvError::Model("--view shows the simulation: it needs --robot sim".into()));
    }
    drop(env);
    let sim = SimEnv::new(config)?;
    let status = session.clone();
    let viewed = viewer::ViewedEnv::open(sim, &format!("pact: {} with a person", config.task), 1.0)
        .map_err(|e| EnvError::Model(e.to_string()))?
        .unpaced()
        .with_overlay(move || status.status().overlay_lines(std::time::Instant::now()));
    Ok(Box::new(viewed))
}

#[cfg(not(feature = "viewer"))]
fn viewed(
    _config: &Config,
    _env: Box<dyn Env>,
    _session: &std::sync::Arc<crate::person::Session>,
) -> Result<Box<dyn Env>, EnvError> {
    Err(EnvError::Model(
        "--view needs the viewer: rebuild with `cargo build --release --features viewer`".into(),
    ))
}

/// An env and who may take its arm.
pub type SupervisedEnv = (Box<dyn Env>, Box<dyn InterventionSource>);
