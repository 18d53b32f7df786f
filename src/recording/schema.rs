//! JSON Schemas of the recording channels (MCAP schema encoding `jsonschema`), so generic
//! viewers can type the fields. They describe the serde forms of the types in `recording`.

use serde_json::{Value, json};

fn number_array(description: &str) -> Value {
    json!({ "type": "array", "items": { "type": "number" }, "description": description })
}

pub fn run_header() -> Value {
    json!({
        "title": "pact.RunHeader",
        "type": "object",
        "properties": {
            "pact_version": { "type": "string" },
            "command": { "type": "string", "description": "command that wrote the file" },
            "task": { "type": "string" },
            "control_hz": { "type": "number" },
            "state_names": { "type": "array", "items": { "type": "string" } },
            "action_dim": { "type": "integer" },
            "config_toml": { "type": "string", "description": "resolved configuration (TOML)" }
        },
        "required": ["pact_version", "command", "task", "control_hz", "state_names", "action_dim", "config_toml"]
    })
}

pub fn step() -> Value {
    json!({
        "title": "pact.Step",
        "type": "object",
        "properties": {
            "episode": { "type": "integer" },
            "step": { "type": "integer", "description": "t within the episode, from 0" },
            "state": number_array("state vector s_t; names in /pact/run"),
            "proprio": number_array("proprioceptive q_t: 6 joint positions (rad), gripper width (m)"),
            "policy_action": {
                "type": ["array", "null"], "items": { "type": "number" },
                "description": "policy's proposed action at s_t; null in demonstrations"
            },
            "executed_action": number_array("executed action: twist (3 translation, 3 rotation) and gripper (-1 close, 0 stay, +1 open), each in [-1, 1]"),
            "gripper_toggled": { "type": "boolean", "description": "the executed gripper command changed the gripper's state (close while open, open while closed)" },
            "intervention": { "type": "boolean", "description": "operator in control" },
            "takeover_start": { "type": "boolean", "description": "first step of a takeover (t_h)" },
            "takeover_reason": { "type": ["string", "null"], "enum": ["away", "stall", "force", "grasp", "person", "manual", "false_alarm", null] },
            "deviation_onset_step": { "type": "integer", "description": "on a takeover's first step: when the deviation the simulated operator reacted to began (ground truth for the detected segment); absent otherwise" },
            "reward": { "type": "number" },
            "terminated": { "type": "boolean", "description": "ended by success" },
            "truncated": { "type": "boolean", "description": "ended by the horizon" },
            "next_state": number_array("s_{t+1}"),
            "next_proprio": number_array("q_{t+1}"),
            "tcp_in_base": {
                "type": "object",
                "properties": {
                    "position_m": number_array("x, y, z (m), base frame"),
                    "quaternion_wxyz": number_array("w, x, y, z")
                }
            },
            "contact_force_n": { "type": "number" },
            "workspace_clipped": { "type": "boolean" }
        },
        "required": ["episode", "step", "state", "executed_action", "intervention", "reward", "terminated", "truncated"]
    })
}

pub fn episode() -> Value {
    json!({
        "title": "pact.Episode",
        "type": "object",
        "properties": {
            "episode": { "type": "integer" },
            "seed": { "type": "string", "pattern": "^[0-9]+$", "description": "env reset seed (a string: 64-bit values do not survive JSON doubles)" },
            "mode": { "type": "string", "enum": ["demonstration", "supervised", "autonomous"] },
            "steps": { "type": "integer" },
            "success": { "type": "boolean" },
            "return": { "type": "number" },
            "takeovers": { "type": "integer", "description": "number of intervention points" },
            "intervention_steps": { "type": "integer" },
            "reset": { "type": "object", "description": "what the reset randomised" }
        },
        "required": ["episode", "seed", "mode", "steps", "success", "return", "takeovers", "intervention_steps"]
    })
}

pub fn metrics() -> Value {
    metrics_declared(&[])
}

/// The `pact.Metrics` schema with each kind's fields declared, inferred from one sample record
/// of each kind (`(kind, record)`), so viewers can offer the fields by name (Foxglove's plot
/// panel autocompletes message paths from the schema). Only `kind` is required: rows of
/// different kinds carry different fields.
pub fn metrics_declared(samples: &[(&str, Value)]) -> Value {
    let mut properties = serde_json::Map::new();
    let kinds: Vec<&str> = samples.iter().map(|(kind, _)| *kind).collect();
    let mut kind = json!({ "type": "string", "description": "which record: update, progress, annotation, eval_curve, ..." });
    if !kinds.is_empty() {
        kind["enum"] = json!(kinds);
    }
    properties.insert("kind".into(), kind);
    for (_, sample) in samples {
        if let Value::Object(fields) = sample {
            for (name, value) in fields {
                properties.entry(name.clone()).or_insert_with(|| infer(value));
            }
        }
    }
    json!({
        "title": "pact.Metrics",
        "type": "object",
        "description": "one training metrics record; `kind` says which",
        "properties": properties,
        "required": ["kind"]
    })
}

/// The JSON Schema type of a sample value (a null, an `Option` that was `None`, allows any).
fn infer(value: &Value) -> Value {
    match value {
        Value::Null => json!({}),
        Value::Bool(_) => json!({ "type": "boolean" }),
        Value::Number(n) if n.is_f64() => json!({ "type": "number" }),
        Value::Number(_) => json!({ "type": "integer" }),
        Value::String(_) => json!({ "type": "string" }),
        Value::Array(items) => match items.first() {
            Some(first) => json!({ "type": "array", "items": infer(first) }),
            None => json!({ "type": "array" }),
        },
        Value::Object(fields) => {
            let properties: serde_json::Map<String, Value> =
                fields.iter().map(|(k, v)| (k.clone(), infer(v))).collect();
            json!({ "type": "object", "properties": properties })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declared_metrics_fields_take_their_types_from_the_samples() {
        let schema = metrics_declared(&[
            ("update", json!({ "critic_loss": 0.0, "learner_steps": 3u64, "kind": "update" })),
            (
                "progress",
                json!({ "success_rate_last20": 0.5, "learner_steps": 1u64, "eval": null, "segments": [{ "start": 1u64 }] }),
            ),
        ]);
        let p = &schema["properties"];
        assert_eq!(p["kind"]["enum"], json!(["update", "progress"]));
        assert_eq!(p["critic_loss"]["type"], "number", "a float field is a number even at 0.0");
        assert_eq!(p["learner_steps"]["type"], "integer");
        assert_eq!(p["success_rate_last20"]["type"], "number");
        assert_eq!(p["eval"], json!({}), "a None sample allows anything");
        assert_eq!(p["segments"]["items"]["properties"]["start"]["type"], "integer");
        assert_eq!(schema["required"], json!(["kind"]));
    }
}
