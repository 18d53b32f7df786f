//! The emulated arm with a world around it: the A1X emulator speaking CAN frames to the real
//! driver, and a MuJoCo scene of the task that follows the emulated arm's joints and its
//! gripper frames, with the task's objects simulated there and both cameras rendered from it.
//! So the whole real-arm path (frames, safety, gripper, cameras, resets) runs without an arm,
//! and what the real arm cannot measure (the objects, the task's success rule) is known here
//! for the scripted operator and for counting, never for the learned models of a pixel run.
//!
//! The world runs on its own named thread (`pact-emulated-world`): MuJoCo's renderer may not
//! move between threads, and its cameras are handles ([`WorldCamera`]) that the env holds like
//! any capture device. The world moves only when the env looks: by the wall time since the last
//! look (at most [`MAX_LOOK_S`]), its arm's servos following from where they were to the
//! emulated arm's joints, its fingers to the last gripper frame's opening.

use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use nalgebra::Isometry3;

use crate::camera::{Camera, CameraError, CameraName, Frame};
use crate::config::Config;
use crate::env::bodies::BodyShapes;
use crate::env::{Action, Env, EnvError, EnvSpec, Observation, StepOutcome};
use crate::robot::arm::{ARM_DOF, FINGER_TRAVEL_M};
use crate::robot::driver::ArmDriver;
use crate::robot::driver::a1x::A1xDriver;
use crate::robot::driver::emulator::{Emulator, EmulatorConfig, EmulatorState};
use crate::robot::driver::transport::channel_pair;
use crate::world::real::RealArmEnv;
use crate::world::sim::SimEnv;
use crate::world::surroundings::{Surroundings, TaskView};

/// The longest stretch one look simulates, s: after a longer pause (a person's) the objects
/// resume where they were rather than the look taking seconds of physics.
pub const MAX_LOOK_S: f64 = 1.0;

/// How many requests may wait for the world.
const REQUESTS: usize = 4;

type Reply<T> = SyncSender<Result<T, EnvError>>;

enum Request {
    Start { seed: u64, reply: Reply<(Isometry3<f64>, serde_json::Value)> },
    Arranged { reply: Reply<()> },
    Look { elapsed_s: f64, reply: Reply<TaskView> },
    Capture { camera: CameraName, size_px: u32, reply: SyncSender<Result<Frame, CameraError>> },
    Stop,
}

/// The emulated arm's MuJoCo world, on its thread.
pub struct EmulatedWorld {
    requests: SyncSender<Request>,
    shapes: Arc<BodyShapes>,
    thread: Option<JoinHandle<()>>,
}

impl EmulatedWorld {
    /// The task of `config` in a world whose arm follows `arm` (the emulator's state: its true
    /// joints and the last gripper frame). Errs if the scene does not build.
    pub fn spawn(config: &Config, arm: Arc<Mutex<EmulatorState>>) -> Result<Self, EnvError> {
        let (requests, inbox) = mpsc::sync_channel(REQUESTS);
        let (built, ready) = mpsc::sync_channel(1);
        let config = config.clone();
        let thread = std::thread::Builder::new()
            .name("pact-emulated-world".into())
            .spawn(move || {
                let sim = match SimEnv::new(&config) {
                    Ok(sim) => sim,
                    Err(e) => {
                        let _ = built.send(Err(e));
                        return;
                    }
                };
                let shapes = sim.body_shapes().expect("a simulated scene has its shapes");
                let _ = built.send(Ok(shapes));
                serve(sim, arm, inbox);
            })
            .map_err(|e| EnvError::Model(format!("starting the emulated world's thread: {e}")))?;
        let shapes = ready
            .recv()
            .map_err(|_| EnvError::Model("the emulated world's thread ended at start".into()))??;
        Ok(Self { requests, shapes, thread: Some(thread) })
    }

    fn ask<T>(&self, request: impl FnOnce(Reply<T>) -> Request) -> Result<T, EnvError> {
        let (reply, answer) = mpsc::sync_channel(1);
        self.requests.send(request(reply)).map_err(|_| stopped())?;
        answer.recv().map_err(|_| stopped())?
    }
}

fn stopped() -> EnvError {
    EnvError::Model("the emulated world has stopped".into())
}

impl Drop for EmulatedWorld {
    fn drop(&mut self) {
        // Cameras may hold the channel still: the world is told to stop, not left to notice.
        let _ = self.requests.send(Request::Stop);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// The emulated arm as the world reads it: its true joints and its fingers' state.
fn arm_now(arm: &Mutex<EmulatorState>) -> ([f64; ARM_DOF], Option<bool>) {
    let state = arm.lock().expect("emulator state");
    (state.q_rad, state.gripper_opening_m.map(|opening| opening < FINGER_TRAVEL_M / 2.0))
}

fn serve(mut sim: SimEnv, arm: Arc<Mutex<EmulatorState>>, inbox: Receiver<Request>) {
    #[cfg(feature = "render")]
    let mut cameras: Vec<(CameraName, u32, crate::camera::sim::SimCameras)> = Vec::new();
    // Until a gripper frame arrives the fingers are as the reset leaves them: open where the
    // gripper is learned.
    let start_closed = |sim: &SimEnv| !sim.task().learned_gripper();
    while let Ok(request) = inbox.recv() {
        match request {
            Request::Start { seed, reply } => {
                let start = sim.arrange(seed);
                let _ = reply.send(Ok((start, sim.task().reset_summary())));
            }
            Request::Arranged { reply } => {
                let (q_rad, closed) = arm_now(&arm);
                sim.place_arm(&q_rad, closed.unwrap_or(start_closed(&sim)));
                let _ = reply.send(Ok(()));
            }
            Request::Look { elapsed_s, reply } => {
                let (q_rad, closed) = arm_now(&arm);
                let closed = closed.unwrap_or(start_closed(&sim));
                let seen = sim.follow(&q_rad, closed, elapsed_s.min(MAX_LOOK_S));
                let _ = reply.send(seen.map(|(status, features)| TaskView {
                    features,
                    rule_success: Some(status.success),
                    contact_force_n: status.contact_force_n,
                    body_poses_in_world: sim.body_poses_in_world(),
                }));
            }
            Request::Capture { camera, size_px, reply } => {
                #[cfg(feature = "render")]
                {
                    let frame = capture(&mut sim, &mut cameras, camera, size_px);
                    let _ = reply.send(frame);
                }
                #[cfg(not(feature = "render"))]
                {
                    let _ = (camera, size_px);
                    let _ = reply.send(Err(CameraError::Render(
                        "this build renders nothing: rebuild with the `render` feature".into(),
                    )));
                }
            }
            Request::Stop => return,
        }
    }
}

/// One frame of `camera` at `size_px`, its renderer made on first use (on this thread).
#[cfg(feature = "render")]
fn capture(
    sim: &mut SimEnv,
    cameras: &mut Vec<(CameraName, u32, crate::camera::sim::SimCameras)>,
    camera: CameraName,
    size_px: u32,
) -> Result<Frame, CameraError> {
    let index = match cameras.iter().position(|(c, s, _)| *c == camera && *s == size_px) {
        Some(index) => index,
        None => {
            cameras.retain(|(c, _, _)| *c != camera);
            let renderer = crate::camera::sim::SimCameras::new(sim.model(), &[camera], size_px)?;
            cameras.push((camera, size_px, renderer));
            cameras.len() - 1
        }
    };
    let mut frames = sim.render(&mut cameras[index].2)?;
    Ok(frames.remove(0).1)
}

impl Surroundings for EmulatedWorld {
    fn start_pose(&mut self, seed: u64) -> Result<(Isometry3<f64>, serde_json::Value), EnvError> {
        self.ask(|reply| Request::Start { seed, reply })
    }

    /// The objects were laid out with the start pose; the world's arm now takes the emulated
    /// arm's joints (it reached the start pose through the safety layer, not in the world).
    fn arranged(&mut self, _q_rad: &[f64; ARM_DOF], _closed: bool) -> Result<(), EnvError> {
        self.ask(|reply| Request::Arranged { reply })
    }

    fn look(&mut self, _q_rad: &[f64; ARM_DOF], elapsed_s: f64) -> Result<TaskView, EnvError> {
        self.ask(|reply| Request::Look { elapsed_s, reply })
    }

    fn camera(&self, name: CameraName, size_px: u32) -> Option<Box<dyn Camera + Send>> {
        Some(Box::new(WorldCamera { name, size_px, requests: self.requests.clone() }))
    }

    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        Some(self.shapes.clone())
    }
}

/// One of the world's cameras, as a capture device: square frames at the size the env takes
/// (so its centre crop and resize leave them as they are).
pub struct WorldCamera {
    name: CameraName,
    size_px: u32,
    requests: SyncSender<Request>,
}

impl Camera for WorldCamera {
    fn name(&self) -> CameraName {
        self.name
    }

    fn capture(&mut self) -> Result<Frame, CameraError> {
        let gone = || CameraError::Render("the emulated world has stopped".into());
        let (reply, answer) = mpsc::sync_channel(1);
        let request = Request::Capture { camera: self.name, size_px: self.size_px, reply };
        self.requests.send(request).map_err(|_| gone())?;
        answer.recv().map_err(|_| gone())?
    }
}

/// The emulated A1X on an in-process bus (its reading offsets the config's) and the real
/// driver connected to it.
pub fn connect(config: &Config) -> Result<(A1xDriver, Emulator), EnvError> {
    let (host, arm) = channel_pair(4096);
    let emulator = Emulator::spawn(
        EmulatorConfig {
            reading_offset_rad: config.a1x.joint_offsets_rad,
            ..EmulatorConfig::default()
        },
        arm,
    );
    let mut driver = A1xDriver::new(config.a1x.clone(), Box::new(host));
    driver.connect().map_err(|e| EnvError::Driver(e.to_string()))?;
    Ok((driver, emulator))
}

/// A `RealArmEnv` over the emulated arm, with the emulator kept alive as long as the env.
pub struct EmulatedArmEnv {
    env: RealArmEnv,
    _emulator: Emulator,
}

impl EmulatedArmEnv {
    pub fn new(env: RealArmEnv, emulator: Emulator) -> Self {
        Self { env, _emulator: emulator }
    }
}

impl Env for EmulatedArmEnv {
    fn spec(&self) -> &EnvSpec {
        self.env.spec()
    }
    fn arrangement(&self) -> Option<String> {
        self.env.arrangement()
    }
    fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.env.reset(seed)
    }
    fn step(&mut self, action: &Action) -> Result<StepOutcome, EnvError> {
        self.env.step(action)
    }
    fn reset_summary(&self) -> serde_json::Value {
        self.env.reset_summary()
    }
    fn safety_counts(&self) -> Option<crate::robot::safety::SafetyCounts> {
        self.env.safety_counts()
    }
    fn attach_cameras(&mut self, cameras: &[CameraName], size_px: u32) -> Result<(), EnvError> {
        self.env.attach_cameras(cameras, size_px)
    }
    fn body_shapes(&self) -> Option<Arc<BodyShapes>> {
        self.env.body_shapes()
    }
    fn body_poses_in_world(&self) -> Option<crate::env::bodies::BodyPoses> {
        self.env.body_poses_in_world()
    }
}
