//! Replay: an online buffer and a demo buffer, sampled symmetrically (RLPD: half of every batch
//! from each). As in HIL-SERL, transitions executed by the operator during training go to the
//! demo buffer as well as the online one.
//!
//! Storage is flat per field (structure of arrays), so a batch is a gather into contiguous
//! vectors ready to become tensors. Every transition keeps what PACT needs later: its episode
//! id and step index, the intervention flag and the policy's own action at that step; and,
//! once the actor has annotated its episode, the PACT segment it lies in (id and omega(t)).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One transition (s, a, r, s', done) plus bookkeeping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub state: Vec<f32>,
    /// The executed action in the agent's action space.
    pub action: Vec<f32>,
    pub reward: f32,
    pub next_state: Vec<f32>,
    /// True termination (success); a horizon cut is not terminal and still bootstraps.
    pub terminal: bool,
    pub episode: u64,
    pub step: u32,
    pub intervention: bool,
    /// What the policy proposed at this step (agent action space), if a policy ran.
    pub policy_action: Option<Vec<f32>>,
    /// The gripper command as the grasp critic's discrete action (0 close, 1 stay, 2 open;
    /// see `env::gripper`). Stored for every task; only a grasp critic reads it.
    pub grasp_action: u8,
    /// The command changed the gripper's state (HIL-SERL's grasp penalty applies).
    pub gripper_toggled: bool,
    /// On an operator step where the policy proposed a gripper command with another effect:
    /// the commands the operator's is preferred to, a bit mask over the grasp critic's
    /// indices (`pact::preference::dispreferred_gripper_commands`); 0 elsewhere.
    pub dispreferred_grasp_actions: u8,
}

/// A ring buffer of transitions with fixed state and action sizes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayBuffer {
    capacity: usize,
    state_dim: usize,
    action_dim: usize,
    #[serde(with = "packed_f32")]
    states: Vec<f32>,
    #[serde(with = "packed_f32")]
    actions: Vec<f32>,
    #[serde(with = "packed_f32")]
    rewards: Vec<f32>,
    #[serde(with = "packed_f32")]
    next_states: Vec<f32>,
    #[serde(with = "packed_f32")]
    terminals: Vec<f32>,
    episodes: Vec<u64>,
    steps: Vec<u32>,
    interventions: Vec<bool>,
    #[serde(with = "packed_f32")]
    policy_actions: Vec<f32>,
    has_policy_action: Vec<bool>,
    grasp_actions: Vec<u8>,
    gripper_toggles: Vec<bool>,
    /// Absent in buffers saved before it existed: [`ReplayBuffer::check_loaded`] fills it with 0.
    #[serde(default)]
    dispreferred_grasp_actions: Vec<u8>,
    /// PACT: the segment (takeover id) each slot lies in, `NO_SEGMENT` outside every segment.
    segment_ids: Vec<u64>,
    /// PACT: omega(t) of each slot, 0 outside segments.
    #[serde(with = "packed_f32")]
    omegas: Vec<f32>,
    /// Next slot to write once full.
    cursor: usize,
    /// Transitions ever pushed.
    pushed: u64,
}

/// A buffer's float columns as saved: base64 of their little-endian bytes (exact, and about a
/// third of the size of decimal JSON, which matters for pixel states of a thousand values).
/// Reading also takes the plain JSON arrays of buffers saved before.
mod packed_f32 {
    use base64::Engine;
    use base64::engine::general_purpose::STANDARD;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(values: &[f32], serializer: S) -> Result<S::Ok, S::Error> {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        serializer.serialize_str(&STANDARD.encode(bytes))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f32>, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Saved {
            Packed(String),
            Values(Vec<f32>),
        }
        match Saved::deserialize(deserializer)? {
            Saved::Values(values) => Ok(values),
            Saved::Packed(text) => {
                let bytes = STANDARD.decode(text).map_err(|e| {
                    serde::de::Error::custom(format!("a float column is not base64: {e}"))
                })?;
                if !bytes.len().is_multiple_of(4) {
                    return Err(serde::de::Error::custom(format!(
                        "a float column has {} bytes, not whole f32s",
                        bytes.len()
                    )));
                }
                Ok(bytes
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect())
            }
        }
    }
}

/// A sampled batch, flat and row-major, ready for tensors.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Batch {
    pub size: usize,
    pub states: Vec<f32>,
    pub actions: Vec<f32>,
    pub rewards: Vec<f32>,
    pub next_states: Vec<f32>,
    pub terminals: Vec<f32>,
    /// Which buffer each row came from (true = demo).
    pub from_demo: Vec<bool>,
    /// The grasp critic's action per row (0 close, 1 stay, 2 open) and whether it toggled
    /// the gripper.
    pub grasp_actions: Vec<u8>,
    pub gripper_toggles: Vec<bool>,
    /// The commands each row's operator command is preferred to (bit mask; 0 = none).
    pub dispreferred_grasp_actions: Vec<u8>,
    /// PACT: the segment each row lies in.
    pub segment_ids: Vec<Option<u64>>,
    /// PACT: omega(t) per row, 0 outside segments.
    pub omegas: Vec<f32>,
}

/// The segment id of a slot outside every segment.
const NO_SEGMENT: u64 = u64::MAX;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("transition has a {field} of length {got}, the buffer holds {expected}")]
    Shape { field: &'static str, expected: usize, got: usize },
    #[error("transition has a non-finite {field}")]
    NonFinite { field: &'static str },
    #[error("cannot sample from an empty {0} buffer")]
    Empty(&'static str),
}

impl ReplayBuffer {
    pub fn new(capacity: usize, state_dim: usize, action_dim: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            state_dim,
            action_dim,
            states: Vec::new(),
            actions: Vec::new(),
            rewards: Vec::new(),
            next_states: Vec::new(),
            terminals: Vec::new(),
            episodes: Vec::new(),
            steps: Vec::new(),
            interventions: Vec::new(),
            policy_actions: Vec::new(),
            has_policy_action: Vec::new(),
            grasp_actions: Vec::new(),
            gripper_toggles: Vec::new(),
            dispreferred_grasp_actions: Vec::new(),
            segment_ids: Vec::new(),
            omegas: Vec::new(),
            cursor: 0,
            pushed: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// Adds a transition, replacing the oldest once full. Shapes and finiteness are checked:
    /// a NaN in the buffer would poison every later update.
    pub fn push(&mut self, t: &Transition) -> Result<(), ReplayError> {
        let check = |field, expected: usize, got: usize| {
            if expected == got { Ok(()) } else { Err(ReplayError::Shape { field, expected, got }) }
        };
        check("state", self.state_dim, t.state.len())?;
        check("next_state", self.state_dim, t.next_state.len())?;
        check("action", self.action_dim, t.action.len())?;
        if let Some(p) = &t.policy_action {
            check("policy_action", self.action_dim, p.len())?;
        }
        for (field, values) in
            [("state", &t.state), ("next_state", &t.next_state), ("action", &t.action)]
        {
            if values.iter().any(|v| !v.is_finite()) {
                return Err(ReplayError::NonFinite { field });
            }
        }
        if !t.reward.is_finite() {
            return Err(ReplayError::NonFinite { field: "reward" });
        }
        if usize::from(t.grasp_action) >= crate::env::gripper::GripperCommand::COUNT {
            return Err(ReplayError::Shape {
                field: "grasp_action",
                expected: crate::env::gripper::GripperCommand::COUNT,
                got: usize::from(t.grasp_action),
            });
        }
        // A mask over the three commands that never names the row's own command.
        if t.dispreferred_grasp_actions >> crate::env::gripper::GripperCommand::COUNT != 0
            || t.dispreferred_grasp_actions & (1 << t.grasp_action) != 0
        {
            return Err(ReplayError::Shape {
                field: "dispreferred_grasp_actions",
                expected: 0b111 & !(1 << t.grasp_action),
                got: usize::from(t.dispreferred_grasp_actions),
            });
        }
        let policy_action = t.policy_action.clone().unwrap_or_else(|| vec![0.0; self.action_dim]);
        if self.len() < self.capacity {
            self.states.extend(&t.state);
            self.actions.extend(&t.action);
            self.rewards.push(t.reward);
            self.next_states.extend(&t.next_state);
            self.terminals.push(t.terminal as u8 as f32);
            self.episodes.push(t.episode);
            self.steps.push(t.step);
            self.interventions.push(t.intervention);
            self.policy_actions.extend(&policy_action);
            self.has_policy_action.push(t.policy_action.is_some());
            self.grasp_actions.push(t.grasp_action);
            self.gripper_toggles.push(t.gripper_toggled);
            self.dispreferred_grasp_actions.push(t.dispreferred_grasp_actions);
            self.segment_ids.push(NO_SEGMENT);
            self.omegas.push(0.0);
        } else {
            let i = self.cursor;
            let (s, a) = (self.state_dim, self.action_dim);
            self.states[i * s..(i + 1) * s].copy_from_slice(&t.state);
            self.actions[i * a..(i + 1) * a].copy_from_slice(&t.action);
            self.rewards[i] = t.reward;
            self.next_states[i * s..(i + 1) * s].copy_from_slice(&t.next_state);
            self.terminals[i] = t.terminal as u8 as f32;
            self.episodes[i] = t.episode;
            self.steps[i] = t.step;
            self.interventions[i] = t.intervention;
            self.policy_actions[i * a..(i + 1) * a].copy_from_slice(&policy_action);
            self.has_policy_action[i] = t.policy_action.is_some();
            self.grasp_actions[i] = t.grasp_action;
            self.gripper_toggles[i] = t.gripper_toggled;
            self.dispreferred_grasp_actions[i] = t.dispreferred_grasp_actions;
            self.segment_ids[i] = NO_SEGMENT;
            self.omegas[i] = 0.0;
            self.cursor = (self.cursor + 1) % self.capacity;
        }
        self.pushed += 1;
        Ok(())
    }

    /// Checks a buffer read from a checkpoint: every column as long as the buffer. A column
    /// saved before it existed (the gripper preferences) is filled with its empty value.
    pub fn check_loaded(&mut self) -> Result<(), String> {
        let len = self.len();
        if self.dispreferred_grasp_actions.is_empty() {
            self.dispreferred_grasp_actions = vec![0; len];
        }
        let (s, a) = (self.state_dim, self.action_dim);
        let columns = [
            ("states", self.states.len(), len * s),
            ("actions", self.actions.len(), len * a),
            ("next_states", self.next_states.len(), len * s),
            ("terminals", self.terminals.len(), len),
            ("episodes", self.episodes.len(), len),
            ("steps", self.steps.len(), len),
            ("interventions", self.interventions.len(), len),
            ("policy_actions", self.policy_actions.len(), len * a),
            ("has_policy_action", self.has_policy_action.len(), len),
            ("grasp_actions", self.grasp_actions.len(), len),
            ("gripper_toggles", self.gripper_toggles.len(), len),
            ("dispreferred_grasp_actions", self.dispreferred_grasp_actions.len(), len),
            ("segment_ids", self.segment_ids.len(), len),
            ("omegas", self.omegas.len(), len),
        ];
        for (name, got, expected) in columns {
            if got != expected {
                return Err(format!(
                    "column {name} holds {got} values, {expected} expected for {len} transitions"
                ));
            }
        }
        if len > self.capacity || self.cursor >= self.capacity.max(1) {
            return Err(format!(
                "{len} transitions and cursor {} in a buffer of {}",
                self.cursor, self.capacity
            ));
        }
        Ok(())
    }

    /// The state of slot `index`, without copying.
    pub fn state(&self, index: usize) -> &[f32] {
        &self.states[index * self.state_dim..(index + 1) * self.state_dim]
    }

    /// The transition in slot `index`.
    pub fn get(&self, index: usize) -> Transition {
        let (s, a) = (self.state_dim, self.action_dim);
        Transition {
            state: self.states[index * s..(index + 1) * s].to_vec(),
            action: self.actions[index * a..(index + 1) * a].to_vec(),
            reward: self.rewards[index],
            next_state: self.next_states[index * s..(index + 1) * s].to_vec(),
            terminal: self.terminals[index] > 0.5,
            episode: self.episodes[index],
            step: self.steps[index],
            intervention: self.interventions[index],
            policy_action: self.has_policy_action[index]
                .then(|| self.policy_actions[index * a..(index + 1) * a].to_vec()),
            grasp_action: self.grasp_actions[index],
            gripper_toggled: self.gripper_toggles[index],
            dispreferred_grasp_actions: self.dispreferred_grasp_actions[index],
        }
    }

    /// The segment of slot `index`: (id, omega).
    pub fn segment(&self, index: usize) -> Option<(u64, f32)> {
        (self.segment_ids[index] != NO_SEGMENT)
            .then(|| (self.segment_ids[index], self.omegas[index]))
    }

    /// The slots of `episode`'s most recent contiguous run, newest first: scanned back from
    /// the newest slot, skipping later episodes, stopping where the run ends.
    fn recent_slots_of(&self, episode: u64) -> Vec<usize> {
        let len = self.len();
        let newest = if len < self.capacity { len } else { self.cursor };
        let mut slots = Vec::new();
        for back in 1..=len {
            let i = (newest + self.capacity - back) % self.capacity;
            if i >= len {
                break;
            }
            if self.episodes[i] == episode {
                slots.push(i);
            } else if !slots.is_empty() {
                break;
            }
        }
        slots
    }

    /// Writes segment labels into the most recent transitions of `episode`: `label(step)`
    /// gives (segment id, omega) for the steps inside a segment (the actor annotates an
    /// episode right after its last transition). Returns how many slots were labelled.
    pub fn annotate_episode(
        &mut self,
        episode: u64,
        label: impl Fn(u32) -> Option<(u64, f32)>,
    ) -> usize {
        let mut labelled = 0;
        for i in self.recent_slots_of(episode) {
            if let Some((id, omega)) = label(self.steps[i]) {
                self.segment_ids[i] = id;
                self.omegas[i] = omega;
                labelled += 1;
            }
        }
        labelled
    }

    /// Adds `delta` to the reward of (`episode`, `step`), one of the episode's most recent
    /// transitions. Returns whether the transition was found.
    pub fn add_reward(&mut self, episode: u64, step: u32, delta: f32) -> bool {
        match self.recent_slots_of(episode).into_iter().find(|&i| self.steps[i] == step) {
            Some(i) => {
                self.rewards[i] += delta;
                true
            }
            None => false,
        }
    }

    fn gather_into(&self, batch: &mut Batch, indices: &[usize], from_demo: bool) {
        let (s, a) = (self.state_dim, self.action_dim);
        for &i in indices {
            batch.states.extend_from_slice(&self.states[i * s..(i + 1) * s]);
            batch.actions.extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            batch.rewards.push(self.rewards[i]);
            batch.next_states.extend_from_slice(&self.next_states[i * s..(i + 1) * s]);
            batch.terminals.push(self.terminals[i]);
            batch.from_demo.push(from_demo);
            batch.grasp_actions.push(self.grasp_actions[i]);
            batch.gripper_toggles.push(self.gripper_toggles[i]);
            batch.dispreferred_grasp_actions.push(self.dispreferred_grasp_actions[i]);
            batch
                .segment_ids
                .push((self.segment_ids[i] != NO_SEGMENT).then_some(self.segment_ids[i]));
            batch.omegas.push(self.omegas[i]);
        }
        batch.size += indices.len();
    }

    fn sample_indices(&self, count: usize, rng: &mut impl Rng) -> Vec<usize> {
        (0..count).map(|_| rng.random_range(0..self.len())).collect()
    }
}

/// RLPD's symmetric sampling: `batch_size / 2` rows from each buffer (uniform, with
/// replacement), online rows first.
pub fn sample_symmetric(
    online: &ReplayBuffer,
    demo: &ReplayBuffer,
    batch_size: usize,
    rng: &mut impl Rng,
) -> Result<Batch, ReplayError> {
    if online.is_empty() {
        return Err(ReplayError::Empty("online"));
    }
    if demo.is_empty() {
        return Err(ReplayError::Empty("demo"));
    }
    let online_rows = batch_size / 2;
    let mut batch = Batch::default();
    online.gather_into(&mut batch, &online.sample_indices(online_rows, rng), false);
    demo.gather_into(&mut batch, &demo.sample_indices(batch_size - online_rows, rng), true);
    Ok(batch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn transition(value: f32) -> Transition {
        Transition {
            state: vec![value; 3],
            action: vec![value; 2],
            reward: value,
            next_state: vec![value + 1.0; 3],
            terminal: false,
            episode: value as u64,
            step: 0,
            intervention: false,
            policy_action: None,
            grasp_action: 1,
            gripper_toggled: false,
            dispreferred_grasp_actions: 0,
        }
    }

    #[test]
    fn a_reward_is_changed_on_the_named_transition_only() {
        let mut buffer = ReplayBuffer::new(4, 3, 2);
        for (episode, step) in [(1, 0), (2, 0), (2, 1), (2, 2), (3, 0)] {
            let mut t = transition(0.0);
            (t.episode, t.step) = (episode, step);
            buffer.push(&t).unwrap();
        }
        // (1, 0) has left the ring; (2, 1) is there.
        assert!(!buffer.add_reward(1, 0, -0.1));
        assert!(buffer.add_reward(2, 1, -0.1));
        assert!(!buffer.add_reward(2, 7, -0.1));
        let rewards: Vec<(u64, u32, f32)> =
            (0..4).map(|i| buffer.get(i)).map(|t| (t.episode, t.step, t.reward)).collect();
        assert!(
            rewards.contains(&(2, 1, -0.1)) && rewards.iter().filter(|r| r.2 != 0.0).count() == 1,
            "{rewards:?}"
        );
    }

    #[test]
    fn gripper_preferences_are_kept_checked_and_filled_in_old_buffers() {
        let mut buffer = ReplayBuffer::new(4, 3, 2);
        let mut t = transition(1.0);
        (t.grasp_action, t.dispreferred_grasp_actions) = (0, 0b110);
        buffer.push(&t).unwrap();
        assert_eq!(buffer.get(0).dispreferred_grasp_actions, 0b110);
        // A mask naming the row's own command, or a fourth command, is refused.
        t.dispreferred_grasp_actions = 0b001;
        assert!(matches!(
            buffer.push(&t),
            Err(ReplayError::Shape { field: "dispreferred_grasp_actions", .. })
        ));
        t.dispreferred_grasp_actions = 0b1000;
        assert!(buffer.push(&t).is_err());
        // A buffer saved before the column existed loads with no preferences.
        let mut json: serde_json::Value = serde_json::to_value(&buffer).unwrap();
        json.as_object_mut().unwrap().remove("dispreferred_grasp_actions");
        let mut old: ReplayBuffer = serde_json::from_value(json.clone()).unwrap();
        old.check_loaded().unwrap();
        assert_eq!(old.get(0).dispreferred_grasp_actions, 0);
        // A column cut short is an error naming it.
        json["terminals"] = serde_json::json!([1.0, 0.0]);
        let mut cut: ReplayBuffer = serde_json::from_value(json).unwrap();
        assert!(cut.check_loaded().unwrap_err().contains("terminals"), "{:?}", cut.check_loaded());
    }

    #[test]
    fn float_columns_are_saved_packed_exactly_and_old_arrays_still_load() {
        let mut buffer = ReplayBuffer::new(4, 3, 2);
        let mut t = transition(0.1);
        t.state = vec![f32::MIN_POSITIVE, -0.0, 1.0e-7];
        buffer.push(&t).unwrap();
        let json = serde_json::to_value(&buffer).unwrap();
        // 3 floats, 12 bytes, 16 base64 characters.
        assert_eq!(json["states"].as_str().map(str::len), Some(16), "{}", json["states"]);
        let back: ReplayBuffer = serde_json::from_value(json.clone()).unwrap();
        assert_eq!(
            back.get(0).state.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            t.state.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(back, buffer);
        // A buffer saved as plain arrays (before packing) reads the same.
        let mut old = json.clone();
        old["states"] = serde_json::json!(t.state);
        let old: ReplayBuffer = serde_json::from_value(old).unwrap();
        assert_eq!(old.get(0).state, t.state);
        // Text that is not whole f32s is refused, naming why.
        let mut bad = json;
        bad["states"] = serde_json::json!("AAAA=");
        let err = serde_json::from_value::<ReplayBuffer>(bad).unwrap_err().to_string();
        assert!(err.contains("base64") || err.contains("f32"), "{err}");
    }

    #[test]
    fn symmetric_sampling_draws_half_from_each_buffer() {
        let mut online = ReplayBuffer::new(100, 3, 2);
        let mut demo = ReplayBuffer::new(100, 3, 2);
        for i in 0..50 {
            online.push(&transition(i as f32)).unwrap();
            demo.push(&transition(1000.0 + i as f32)).unwrap();
        }
        let batch = sample_symmetric(&online, &demo, 256, &mut StdRng::seed_from_u64(0)).unwrap();
        assert_eq!(batch.size, 256);
        assert_eq!(batch.from_demo.iter().filter(|d| **d).count(), 128);
        // The flags tell the truth: demo rows carry demo rewards, online rows online ones.
        for (reward, demo) in batch.rewards.iter().zip(&batch.from_demo) {
            assert_eq!(*reward >= 1000.0, *demo);
        }
        assert_eq!(batch.states.len(), 256 * 3);
        assert_eq!(batch.actions.len(), 256 * 2);
    }

    #[test]
    fn the_ring_replaces_the_oldest_and_keeps_bookkeeping() {
        let mut buffer = ReplayBuffer::new(3, 3, 2);
        for i in 0..5 {
            let mut t = transition(i as f32);
            t.intervention = i % 2 == 0;
            t.policy_action = Some(vec![-(i as f32); 2]);
            buffer.push(&t).unwrap();
        }
        assert_eq!(buffer.len(), 3);
        assert_eq!(buffer.pushed(), 5);
        let rewards: Vec<f32> = (0..3).map(|i| buffer.get(i).reward).collect();
        assert_eq!(rewards, vec![3.0, 4.0, 2.0]);
        let t = buffer.get(1);
        assert_eq!((t.episode, t.intervention, t.policy_action), (4, true, Some(vec![-4.0, -4.0])));
        let mut t = transition(9.0);
        (t.grasp_action, t.gripper_toggled) = (2, true);
        buffer.push(&t).unwrap();
        let back = buffer.get(2);
        assert_eq!((back.grasp_action, back.gripper_toggled), (2, true));
    }

    #[test]
    fn annotation_labels_only_the_named_episode_and_survives_the_ring() {
        let mut buffer = ReplayBuffer::new(5, 3, 2);
        for (episode, step) in [(1, 0), (1, 1), (2, 0), (2, 1), (2, 2), (3, 0), (3, 1)] {
            let mut t = transition(0.0);
            (t.episode, t.step) = (episode, step);
            buffer.push(&t).unwrap();
        }
        // Ring of 5 now holds ep 2 steps 0..3 and ep 3 steps 0..2; label ep 3 step 1.
        assert_eq!(buffer.annotate_episode(3, |step| (step == 1).then_some((7, 0.5))), 1);
        assert_eq!(buffer.annotate_episode(2, |step| (step >= 1).then_some((9, 1.0))), 2);
        let labels: Vec<_> = (0..5)
            .map(|i| (buffer.get(i).episode, buffer.get(i).step, buffer.segment(i)))
            .collect();
        assert!(labels.contains(&(3, 1, Some((7, 0.5)))));
        assert!(labels.contains(&(3, 0, None)));
        assert!(labels.contains(&(2, 2, Some((9, 1.0)))));
        assert!(labels.contains(&(2, 0, None)));
        // Overwritten slots lose their labels: the next push replaces (2, 0) (unlabelled), the
        // one after it (2, 1) (labelled).
        let labelled = |b: &ReplayBuffer| (0..5).filter(|&i| b.segment(i).is_some()).count();
        let mut t = transition(0.0);
        (t.episode, t.step) = (4, 0);
        buffer.push(&t).unwrap();
        assert_eq!(labelled(&buffer), 3);
        buffer.push(&t).unwrap();
        assert_eq!(labelled(&buffer), 2);
    }

    #[test]
    fn bad_transitions_are_refused() {
        let mut buffer = ReplayBuffer::new(3, 3, 2);
        let mut t = transition(1.0);
        t.state.push(0.0);
        assert!(matches!(buffer.push(&t), Err(ReplayError::Shape { field: "state", .. })));
        let mut t = transition(1.0);
        t.next_state[1] = f32::NAN;
        assert!(matches!(buffer.push(&t), Err(ReplayError::NonFinite { field: "next_state" })));
        let mut t = transition(1.0);
        t.grasp_action = 3;
        assert!(matches!(buffer.push(&t), Err(ReplayError::Shape { field: "grasp_action", .. })));
        assert!(buffer.is_empty());
        let empty = ReplayBuffer::new(3, 3, 2);
        assert!(sample_symmetric(&empty, &empty, 4, &mut StdRng::seed_from_u64(0)).is_err());
    }
}
