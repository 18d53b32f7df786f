//! The link over the network: `pact learner` serves it (gRPC, tonic), `pact actor` drives a
//! robot at the other end. The protocol is `link.proto` beside this file; its comments are the
//! contract (token, at-least-once delivery with de-duplication, spooling until checkpointed).
//!
//! What crosses it: upward, whole finished episodes, with their camera frames in a pixel run
//! (the learner localises PACT's segments on them with its own progress model, so actors need
//! no model of their own) and, where the env can say, every body's pose for the recording's
//! 3D scene; downward, the actor network and grasp critic as burn records with
//! the normaliser, one version per `param_sync_interval` learner steps, and at the handshake
//! the run's config and, in a pixel run, the frozen pixel encoder the policy reads frames
//! through. The learner turns each stored episode into the same
//! [`Upward`](super::link::Upward) messages an in-process actor sends, on the same bounded
//! channel, so its learner loop does not know where episodes come from.

mod admission;
pub mod client;
pub mod error;
#[cfg(test)]
mod fixture;
pub mod loopback;
mod probe;
pub(super) mod server;
mod spool;
pub mod upload;
#[cfg(test)]
mod upload_property;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use base64::Engine;
use burn::module::Module;
use burn::store::ModuleRecord;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::camera::{CameraName, Frame};
use crate::env::bodies::{self, BodyPoses};
use crate::nn::Normalizer;
use crate::recording::{Episode, EpisodeSummary, PoseRecord, StepRecord, images};
use crate::robot::safety::SafetyCounts;
use crate::training::learner::PolicySnapshot;
use upload::UploadSpec;

pub use admission::Limits;

/// The generated messages, client and server of `link.proto`.
pub mod proto {
    tonic::include_proto!("pact.link.v1");
}

/// The metadata key of the run's token (`Bearer <token>`).
const AUTHORIZATION: &str = "authorization";

/// Largest message either end takes: an episode as JSON, a policy's records.
const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// The largest PEM file either end reads (a CA bundle is a few hundred KiB).
const MAX_PEM_BYTES: u64 = 4 << 20;

/// What is wrong with `pem` as a certificate chain (None: one or more well-formed
/// certificates), as either end says it of the file it read.
fn certificate_problem(pem: &[u8]) -> Option<String> {
    use rustls::pki_types::CertificateDer;
    use rustls::pki_types::pem::PemObject;
    let mut chain = CertificateDer::pem_slice_iter(pem).peekable();
    if chain.peek().is_none() {
        return Some("no PEM certificate (-----BEGIN CERTIFICATE-----) in it".into());
    }
    chain.find_map(|c| c.err()).map(|e| format!("not PEM: {e}"))
}

/// An error and its chain of sources in one line, each cause once (tonic's transport error
/// says only "transport error"; what went wrong is in its sources).
fn chain(error: &dyn std::error::Error) -> String {
    let mut said: Vec<String> = vec![error.to_string()];
    let mut source = error.source();
    while let Some(cause) = source {
        let text = cause.to_string();
        if !said.iter().any(|s| s.contains(&text)) {
            said.push(text);
        }
        source = cause.source();
    }
    said.join(": ")
}

/// How the learner serves actors.
#[derive(Debug, Clone)]
pub struct ServeSettings {
    pub listen: SocketAddr,
    /// The run's token: actors that do not present it are refused.
    pub token: String,
    /// TLS (rustls): the server's certificate chain and private key, PEM; plaintext without.
    pub tls: Option<TlsIdentity>,
    /// How many connections it holds at once, and how long each may take to handshake.
    pub limits: Limits,
}

#[derive(Debug, Clone)]
pub struct TlsIdentity {
    pub cert_pem: PathBuf,
    pub key_pem: PathBuf,
}

/// Deadlines and retries, the same on both ends.
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Deadline of every unary call.
    pub call_timeout: Duration,
    /// HTTP/2 keepalive pings, and how long a ping may go unanswered.
    pub keepalive_interval: Duration,
    pub keepalive_timeout: Duration,
    /// Reconnect backoff: doubles from `backoff_min` up to `backoff_max`.
    pub backoff_min: Duration,
    pub backoff_max: Duration,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            call_timeout: Duration::from_secs(20),
            keepalive_interval: Duration::from_secs(10),
            keepalive_timeout: Duration::from_secs(20),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
        }
    }
}

/// An episode on the wire.
#[derive(Serialize, Deserialize)]
struct WireEpisode {
    summary: EpisodeSummary,
    steps: Vec<StepRecord>,
    safety: Option<SafetyCounts>,
    /// Each step's camera frames, where the actor's env has cameras (a pixel run): the
    /// learner's progress model reads them to localise segments, and its recording keeps them
    /// as an in-process run's does. One entry per step; absent without cameras.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    frames: Vec<Vec<WireFrame>>,
    /// Each step's body poses in the world frame ([`encode_poses`]), where the actor's env can
    /// say where its bodies are: the learner's recording draws the scene from them as an
    /// in-process run's does. One entry per step; absent where the env cannot say.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    body_poses: Vec<String>,
}

/// One camera frame on the wire: JPEG, base64, as the recording keeps frames (JPEG is lossy:
/// the learner sees the frame close to, not equal to, what the actor's camera saw).
#[derive(Serialize, Deserialize)]
struct WireFrame {
    camera: CameraName,
    jpeg: String,
}

/// `episode` as JSON; its frames, if any, as JPEG of `jpeg_quality`.
fn encode_episode(episode: &Episode, safety: Option<SafetyCounts>, jpeg_quality: u8) -> Vec<u8> {
    #[derive(Serialize)]
    struct Borrowed<'a> {
        summary: &'a EpisodeSummary,
        steps: &'a [StepRecord],
        safety: Option<SafetyCounts>,
        #[serde(skip_serializing_if = "Vec::is_empty")]
        frames: Vec<Vec<WireFrame>>,
        #[serde(skip_serializing_if = "Vec::is_empty")]
        body_poses: Vec<String>,
    }
    let frames = if episode.steps.iter().any(|s| !s.frames.is_empty()) {
        let wire = |(camera, frame): &(CameraName, Frame)| WireFrame {
            camera: *camera,
            jpeg: images::jpeg_base64(frame, jpeg_quality),
        };
        episode.steps.iter().map(|s| s.frames.iter().map(wire).collect()).collect()
    } else {
        Vec::new()
    };
    // Every step or none: an env says where its bodies are at every step or never.
    let body_poses = episode
        .steps
        .iter()
        .map(|s| s.body_poses_in_world.as_deref().map(encode_poses))
        .collect::<Option<Vec<_>>>()
        .unwrap_or_default();
    serde_json::to_vec(&Borrowed {
        summary: &episode.summary,
        steps: &episode.steps,
        safety,
        frames,
        body_poses,
    })
    .expect("episodes serialise")
}

/// Floats per body on the wire: x, y, z (m), then the quaternion w, x, y, z.
const POSE_FLOATS: usize = 7;

/// One step's body poses as little-endian `f32` (x, y, z, qw, qx, qy, qz per body, in the env's
/// body order), base64: 37 characters a body where JSON numbers take about 130, and f32 keeps
/// a position to under a micrometre within a few metres of the origin, far below what a
/// recording shows. Insertion's 13 bodies add about a third to a state episode's upload.
fn encode_poses(poses: &[Isometry3<f64>]) -> String {
    let bytes: Vec<u8> = poses
        .iter()
        .map(PoseRecord::from)
        .flat_map(|pose| pose.position_m.into_iter().chain(pose.quaternion_wxyz))
        .flat_map(|v| (v as f32).to_le_bytes())
        .collect();
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

/// [`encode_poses`]' inverse; poses that are not whole, not finite or without a rotation
/// (a zero quaternion) are refused.
fn decode_poses(text: &str) -> Result<BodyPoses, String> {
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(text)
        .map_err(|e| format!("not base64: {e}"))?;
    if bytes.len() % (POSE_FLOATS * 4) != 0 {
        return Err(format!(
            "{} bytes are not whole poses of {} bytes",
            bytes.len(),
            POSE_FLOATS * 4
        ));
    }
    let floats: Vec<f64> = bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64)
        .collect();
    floats
        .chunks_exact(POSE_FLOATS)
        .enumerate()
        .map(|(body, v)| {
            let quaternion_norm = v[3..].iter().map(|x| x * x).sum::<f64>().sqrt();
            if v.iter().any(|x| !x.is_finite()) || quaternion_norm < 0.5 {
                return Err(format!("body {body}'s pose {v:?} is not a pose"));
            }
            Ok(bodies::pose([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]))
        })
        .collect()
}

/// An episode from the wire, checked whole: its steps are consecutive from 0, belong to it and
/// are as many as its summary says, and its frames and body poses, if any, are one entry per
/// step. Its `next_frames` are linked as a recording's are read back (the frame after the end
/// does not cross).
fn decode_episode(
    bytes: &[u8],
    spec: &UploadSpec,
) -> Result<(Episode, Option<SafetyCounts>), String> {
    let wire: WireEpisode =
        serde_json::from_slice(bytes).map_err(|e| format!("not an episode: {e}"))?;
    // The length first: it bounds every later check, and the frames' decoding.
    upload::check_length(&wire.summary, spec).map_err(|e| e.to_string())?;
    if wire.steps.len() != wire.summary.steps as usize {
        return Err(format!(
            "the summary says {} steps, the upload holds {}",
            wire.summary.steps,
            wire.steps.len()
        ));
    }
    if let Some((i, step)) = wire
        .steps
        .iter()
        .enumerate()
        .find(|(i, s)| s.step as usize != *i || s.episode != wire.summary.episode)
    {
        return Err(format!(
            "step {i} is step {} of episode {} (expected step {i} of episode {})",
            step.step, step.episode, wire.summary.episode
        ));
    }
    match (&spec.frames, wire.frames.is_empty()) {
        (Some(frames), true) => {
            return Err(format!(
                "`frames` are missing: this run learns from the {} camera(s)",
                frames.cameras.iter().map(|c| c.as_str()).collect::<Vec<_>>().join(" and ")
            ));
        }
        (None, false) => return Err("`frames` are sent, and this run has no cameras".into()),
        _ => {}
    }
    let mut steps = wire.steps;
    if !wire.frames.is_empty() {
        if wire.frames.len() != steps.len() {
            return Err(format!("{} steps carry the frames of {}", steps.len(), wire.frames.len()));
        }
        let cameras = spec.frames.as_ref().map_or(0, |f| f.cameras.len());
        for (t, frames) in wire.frames.into_iter().enumerate() {
            if frames.len() != cameras {
                return Err(format!(
                    "step {t}: `frames` holds {} frame(s), this run has {cameras} camera(s)",
                    frames.len()
                ));
            }
            let decoded = frames
                .into_iter()
                .map(|f| {
                    // Each frame's size from its header, before a pixel is decoded.
                    images::decode_jpeg_base64_if(&f.jpeg, |width, height| {
                        upload::check_frame(t, f.camera, width, height, spec)
                            .map_err(|e| e.to_string())
                    })
                    .map(|frame| (f.camera, frame))
                    .map_err(|e| format!("step {t}'s {} frame: {e}", f.camera.as_str()))
                })
                .collect::<Result<Vec<_>, _>>()?;
            steps[t].frames = decoded.into();
        }
        crate::recording::link_next_frames(&mut steps);
    }
    if !wire.body_poses.is_empty() {
        if wire.body_poses.len() != steps.len() {
            return Err(format!(
                "{} steps carry the body poses of {}",
                steps.len(),
                wire.body_poses.len()
            ));
        }
        for (t, poses) in wire.body_poses.iter().enumerate() {
            steps[t].body_poses_in_world =
                Some(decode_poses(poses).map_err(|e| format!("step {t}'s body poses: {e}"))?);
        }
    }
    let episode = Episode { summary: wire.summary, steps };
    upload::check_episode(&episode, spec).map_err(|e| e.to_string())?;
    Ok((episode, wire.safety))
}

fn encode_policy(snapshot: &PolicySnapshot) -> Result<proto::PolicyUpdate, String> {
    let bytes = |record: ModuleRecord| {
        record
            .into_bytes()
            .map(|b| b.to_vec())
            .map_err(|e| format!("cannot record the policy: {e}"))
    };
    Ok(proto::PolicyUpdate {
        learner_steps: snapshot.learner_steps,
        actor: bytes(snapshot.actor.clone().into_record())?,
        grasp_critic: match &snapshot.grasp_critic {
            Some(grasp) => bytes(grasp.clone().into_record())?,
            None => Vec::new(),
        },
        normalizer_json: serde_json::to_vec(&snapshot.normalizer)
            .expect("the normaliser serialises"),
    })
}

/// `update` loaded into the networks of `template` (same config and shapes).
fn decode_policy(
    update: &proto::PolicyUpdate,
    template: &PolicySnapshot,
) -> Result<PolicySnapshot, String> {
    let record = |bytes: &[u8], what: &str| {
        ModuleRecord::from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes.to_vec()))
            .map_err(|e| format!("the {what} record: {e}"))
    };
    let actor = template
        .actor
        .clone()
        .try_load_record(record(&update.actor, "actor")?)
        .map_err(|e| format!("the actor record does not fit: {e}"))?;
    let grasp_critic = match (&template.grasp_critic, update.grasp_critic.is_empty()) {
        (Some(grasp), false) => Some(
            grasp
                .clone()
                .try_load_record(record(&update.grasp_critic, "grasp critic")?)
                .map_err(|e| format!("the grasp critic record does not fit: {e}"))?,
        ),
        (None, true) => None,
        (Some(_), true) => {
            return Err("the task learns its gripper but the update has no grasp critic".into());
        }
        (None, false) => {
            return Err("the update has a grasp critic this task does not learn".into());
        }
    };
    let normalizer: Normalizer = serde_json::from_slice(&update.normalizer_json)
        .map_err(|e| format!("the normaliser: {e}"))?;
    Ok(PolicySnapshot {
        actor,
        normalizer,
        grasp_critic,
        learner_steps: update.learner_steps,
        ..template.clone()
    })
}

/// Whether `presented` (the metadata value) carries `token`, compared in constant time.
fn token_matches(presented: Option<&str>, token: &str) -> bool {
    let Some(presented) = presented.and_then(|v| v.strip_prefix("Bearer ")) else { return false };
    presented.len() == token.len()
        && presented.bytes().zip(token.bytes()).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::env::Env;
    use crate::env::action::AGENT_ACTION_DIM;
    use crate::training::learner::Learner;
    use crate::world::sim::SimEnv;

    /// What the test run's uploads must be: insertion's state episodes, or its frames at
    /// `size_px` from both cameras.
    fn spec(frames_px: Option<u32>) -> UploadSpec {
        let (env, _) = SimEnv::with_expert(&Config::default()).unwrap();
        let frames = frames_px.map(|size_px| upload::FrameSpec {
            cameras: vec![CameraName::Wrist, CameraName::Side],
            size_px,
        });
        UploadSpec::new(env.spec(), env.spec().state_dim(), frames)
    }

    fn episode() -> Episode {
        let config = Config::default();
        let (mut env, _) = SimEnv::with_expert(&config).unwrap();
        let mut policy = crate::rollout::policy::ScriptedPolicy::Random.build();
        crate::rollout::run_episode(&mut env, Some(policy.as_mut()), None, 3, 11, &|| false)
            .unwrap()
    }

    #[test]
    fn an_episode_crosses_whole_and_a_damaged_one_is_refused_by_what_is_wrong() {
        let episode = episode();
        let state = spec(None);
        let safety = Some(SafetyCounts { commands: 7, ..SafetyCounts::default() });
        let bytes = encode_episode(&episode, safety, 90);
        let (mut crossed, crossed_safety) = decode_episode(&bytes, &state).unwrap();
        assert_eq!(crossed_safety, safety);
        // Body poses (the recording's 3D scene) cross as f32: within a micrometre and a
        // microradian of the env's, every body at every step.
        for (sent, got) in episode.steps.iter().zip(&mut crossed.steps) {
            let (sent_poses, got_poses) = (
                sent.body_poses_in_world.as_ref().unwrap(),
                got.body_poses_in_world.take().unwrap(),
            );
            assert_eq!(sent_poses.len(), got_poses.len());
            assert!(sent_poses.len() > 10, "the insertion scene has its bodies");
            for (a, b) in sent_poses.iter().zip(got_poses.iter()) {
                assert!(
                    (a.translation.vector - b.translation.vector).norm() < 1e-6,
                    "step {}: {a} against {b}",
                    sent.step
                );
                assert!(
                    a.rotation.angle_to(&b.rotation) < 1e-6,
                    "step {}: {a} against {b}",
                    sent.step
                );
            }
        }
        let mut without_poses = episode.clone();
        without_poses.steps.iter_mut().for_each(|s| s.body_poses_in_world = None);
        assert_eq!(crossed, without_poses);
        // An env that cannot say sends none, and none come back.
        assert!(
            !String::from_utf8(encode_episode(&without_poses, None, 90))
                .unwrap()
                .contains("body_poses")
        );
        assert_eq!(
            decode_episode(&encode_episode(&without_poses, None, 90), &state).unwrap().0,
            without_poses
        );
        // Damaged poses are refused by step and body.
        let mut wire: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        let zero_body = base64::engine::general_purpose::STANDARD.encode([0u8; 28]);
        wire["body_poses"][2] = zero_body.into();
        let error = decode_episode(&serde_json::to_vec(&wire).unwrap(), &state).unwrap_err();
        assert!(error.contains("step 2's body poses: body 0's pose"), "{error}");
        wire["body_poses"][2] = "AAAA".into();
        let error = decode_episode(&serde_json::to_vec(&wire).unwrap(), &state).unwrap_err();
        assert!(error.contains("step 2's body poses: 3 bytes are not whole poses"), "{error}");
        wire["body_poses"].as_array_mut().unwrap().pop();
        assert!(
            decode_episode(&serde_json::to_vec(&wire).unwrap(), &state)
                .unwrap_err()
                .contains("carry the body poses of")
        );
        let mut short = episode.clone();
        short.steps.pop();
        let error = decode_episode(&encode_episode(&short, None, 90), &state).unwrap_err();
        assert!(error.contains("summary says"), "{error}");
        let mut shuffled = episode.clone();
        shuffled.steps.swap(0, 1);
        let error = decode_episode(&encode_episode(&shuffled, None, 90), &state).unwrap_err();
        assert!(error.contains("step 0 is step 1"), "{error}");
        assert!(decode_episode(b"{", &state).unwrap_err().contains("not an episode"));
    }

    /// A pixel run's episode carries each step's frames as JPEG: they come back the same size,
    /// from the same cameras, within JPEG's loss, and each step's next frames are the next
    /// step's. Frames for fewer steps than the episode has are refused.
    #[test]
    fn a_pixel_episode_carries_its_frames_and_a_step_without_them_is_refused() {
        let mut episode = episode();
        let pixels = spec(Some(16));
        // A smooth gradient, its shade by step and camera (JPEG keeps those close).
        let frame = |shade: u8| {
            Frame::new(
                16,
                16,
                (0..256u16)
                    .flat_map(|i| [(i % 16) as u8 * 4 + shade / 2, (i / 16) as u8 * 4, shade])
                    .collect(),
            )
            .unwrap()
        };
        for step in &mut episode.steps {
            let shade = (step.step % 50) as u8 * 4;
            step.frames =
                vec![(CameraName::Wrist, frame(shade)), (CameraName::Side, frame(shade + 1))]
                    .into();
        }
        let bytes = encode_episode(&episode, None, 95);
        let (crossed, _) = decode_episode(&bytes, &pixels).unwrap();
        for (sent, got) in episode.steps.iter().zip(&crossed.steps) {
            assert_eq!(got.frames.len(), 2);
            for ((camera, a), (came, b)) in sent.frames.iter().zip(got.frames.iter()) {
                assert_eq!((camera, a.width, a.height), (came, b.width, b.height));
                let mean_error = a
                    .rgb
                    .iter()
                    .zip(&b.rgb)
                    .map(|(x, y)| (*x as f64 - *y as f64).abs())
                    .sum::<f64>()
                    / a.rgb.len() as f64;
                assert!(
                    mean_error < 4.0,
                    "step {}, {}: mean error {mean_error}",
                    sent.step,
                    camera.as_str()
                );
            }
            let next = crossed.steps.get(got.step as usize + 1).unwrap_or(got);
            assert!(
                std::sync::Arc::ptr_eq(&got.next_frames, &next.frames),
                "step {}'s next frames",
                got.step
            );
        }
        // Without cameras the episode crosses as before: no frames field at all.
        assert!(
            !String::from_utf8(encode_episode(&self::episode(), None, 95))
                .unwrap()
                .contains("\"frames\"")
        );
        // Frames of the wrong size are refused from their header.
        let small = decode_episode(&bytes, &spec(Some(64))).unwrap_err();
        assert!(small.contains("are 16 x 16 px; this run's are 64 px square"), "{small}");
        // A state run takes no frames, and a pixel run none without them.
        let error = decode_episode(&bytes, &spec(None)).unwrap_err();
        assert!(error.contains("`frames` are sent, and this run has no cameras"), "{error}");
        let without = encode_episode(&self::episode(), None, 95);
        assert!(decode_episode(&without, &pixels).unwrap_err().contains("`frames` are missing"));
        let mut wire: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        wire["frames"].as_array_mut().unwrap().pop();
        let error = decode_episode(&serde_json::to_vec(&wire).unwrap(), &pixels).unwrap_err();
        assert!(error.contains("carry the frames of"), "{error}");
    }

    #[test]
    fn a_policy_crosses_into_a_fresh_actor_and_a_mismatched_one_is_refused() {
        let config = Config::default();
        let device = crate::nn::device::cpu();
        let (env, _) = SimEnv::with_expert(&config).unwrap();
        let dim = env.spec().state_dim();
        let trained =
            Learner::new(&config, dim, AGENT_ACTION_DIM, &[], &device).unwrap().snapshot();
        let mut other = config.clone();
        other.seed += 1;
        let fresh = Learner::new(&other, dim, AGENT_ACTION_DIM, &[], &device).unwrap().snapshot();
        let update = encode_policy(&trained).unwrap();
        assert_ne!(
            encode_policy(&fresh).unwrap().actor,
            update.actor,
            "different seeds, different networks"
        );
        let received = decode_policy(&update, &fresh).unwrap();
        assert_eq!(
            encode_policy(&received).unwrap(),
            update,
            "the received policy is the sent one"
        );
        let mut narrow = config.clone();
        narrow.sac.hidden_dims = vec![8, 8];
        let mismatched =
            Learner::new(&narrow, dim, AGENT_ACTION_DIM, &[], &device).unwrap().snapshot();
        let Err(error) = decode_policy(&update, &mismatched) else {
            panic!("a 256-wide policy loaded into an 8-wide actor")
        };
        assert!(error.contains("does not fit"), "{error}");
    }

    #[test]
    fn a_token_matches_only_itself_as_a_bearer() {
        assert!(token_matches(Some("Bearer s3cret"), "s3cret"));
        assert!(!token_matches(Some("Bearer s3cre"), "s3cret"));
        assert!(!token_matches(Some("Bearer s3creT"), "s3cret"));
        assert!(!token_matches(Some("s3cret"), "s3cret"), "the scheme is required");
        assert!(!token_matches(None, "s3cret"));
    }
}
