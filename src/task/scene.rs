//! Composes a task scene: the arm MJCF (assets/a1x.xml, compiled into the binary) with the
//! task's fragments put in at its markers and the configured physics step.

use super::SceneFragments;

/// The arm and table, as written in assets/a1x.xml.
pub const ARM_MJCF: &str = include_str!("../../assets/a1x.xml");

const WORLD_MARKER: &str = "<!-- TASK_WORLD -->";
const PAYLOAD_MARKER: &str = "<!-- TASK_PAYLOAD -->";
const TIMESTEP_ATTRIBUTE: &str = "timestep=\"0.002\"";

/// The full scene MJCF. Fails if the arm file lost a marker (each must appear exactly once).
pub fn compose(
    arm_mjcf: &str,
    fragments: &SceneFragments,
    physics_timestep_s: f64,
) -> Result<String, String> {
    let mut xml = arm_mjcf.to_string();
    for (marker, replacement) in [
        (WORLD_MARKER, fragments.world.as_str()),
        (PAYLOAD_MARKER, fragments.payload.as_str()),
        (TIMESTEP_ATTRIBUTE, &format!("timestep=\"{physics_timestep_s}\"")),
    ] {
        match xml.matches(marker).count() {
            1 => xml = xml.replacen(marker, replacement, 1),
            n => {
                return Err(format!(
                    "assets/a1x.xml must contain `{marker}` exactly once, found {n}"
                ));
            }
        }
    }
    Ok(xml)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fragments_land_at_their_markers() {
        let fragments = SceneFragments {
            world: "<body name=\"w\"/>".into(),
            payload: "<body name=\"p\"/>".into(),
        };
        let xml = compose(ARM_MJCF, &fragments, 0.001).unwrap();
        assert!(xml.contains("<body name=\"w\"/>") && xml.contains("<body name=\"p\"/>"));
        assert!(xml.contains("timestep=\"0.001\""));
        // The payload goes inside gripper_link, the world fragment after the arm.
        assert!(
            xml.find("name=\"gripper_link\"").unwrap() < xml.find("<body name=\"p\"/>").unwrap()
        );
        assert!(xml.find("<body name=\"p\"/>").unwrap() < xml.find("<body name=\"w\"/>").unwrap());
    }

    #[test]
    fn a_missing_marker_is_an_error() {
        let err = compose("<mujoco/>", &SceneFragments::default(), 0.002).unwrap_err();
        assert!(err.contains("TASK_WORLD"), "{err}");
    }
}
