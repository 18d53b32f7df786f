//! Randomised layouts at reset: jittered fixture poses, objects placed apart on a disc, and
//! the TCP start pose. Everything draws from the episode's seeded generator, so a seed fixes
//! the layout.

use nalgebra::Vector3;
use rand::Rng;
use rand::rngs::StdRng;
use serde::{Deserialize, Serialize};

/// Tries of rejection sampling before `place_apart` falls back to a fixed, spread layout.
const PLACEMENT_TRIES: usize = 10_000;

/// Uniform in [-half_range, half_range] (0 for a zero range).
pub fn symmetric(rng: &mut StdRng, half_range: f64) -> f64 {
    if half_range > 0.0 { rng.random_range(-half_range..=half_range) } else { 0.0 }
}

/// `nominal` jittered by +- `range` per axis.
pub fn jitter(rng: &mut StdRng, nominal: [f64; 2], range: [f64; 2]) -> [f64; 2] {
    [nominal[0] + symmetric(rng, range[0]), nominal[1] + symmetric(rng, range[1])]
}

/// An object's footprint on a surface, as the radius of a circle that covers it whatever its
/// yaw (conservative for long objects, which keeps the fingers clear of the neighbours too).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Footprint {
    pub radius_m: f64,
}

impl Footprint {
    pub fn round(radius_m: f64) -> Self {
        Self { radius_m }
    }

    /// A capsule lying down: half the straight part plus the radius.
    pub fn capsule(half_length_m: f64, radius_m: f64) -> Self {
        Self { radius_m: half_length_m + radius_m }
    }

    pub fn rectangle(half_x_m: f64, half_y_m: f64) -> Self {
        Self { radius_m: half_x_m.hypot(half_y_m) }
    }
}

/// (x, y, yaw) for each footprint: inside the disc of `disc_radius_m` around `center`, at
/// least `gap_m` between footprints, random yaw. Rejection sampling; if a config leaves too
/// little room for it to succeed, the objects are spread evenly around the centre instead (so
/// a reset never fails, and the layout is still a function of the seed).
pub fn place_apart(
    rng: &mut StdRng,
    center: [f64; 2],
    footprints: &[Footprint],
    disc_radius_m: f64,
    gap_m: f64,
) -> Vec<[f64; 3]> {
    let yaws: Vec<f64> = footprints
        .iter()
        .map(|_| rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
        .collect();
    'attempt: for _ in 0..PLACEMENT_TRIES {
        let mut placed: Vec<[f64; 3]> = Vec::with_capacity(footprints.len());
        for (i, footprint) in footprints.iter().enumerate() {
            let reach = (disc_radius_m - footprint.radius_m).max(0.0);
            let (r, angle) =
                (reach * rng.random::<f64>().sqrt(), rng.random_range(0.0..std::f64::consts::TAU));
            let p = [center[0] + r * angle.cos(), center[1] + r * angle.sin(), yaws[i]];
            for (j, q) in placed.iter().enumerate() {
                if (p[0] - q[0]).hypot(p[1] - q[1])
                    < footprint.radius_m + footprints[j].radius_m + gap_m
                {
                    continue 'attempt;
                }
            }
            placed.push(p);
        }
        return placed;
    }
    let n = footprints.len() as f64;
    footprints
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let angle = std::f64::consts::TAU * i as f64 / n;
            let r = (disc_radius_m - f.radius_m).max(0.0);
            [center[0] + r * angle.cos(), center[1] + r * angle.sin(), yaws[i]]
        })
        .collect()
}

/// Whether two placed footprints keep `gap_m` apart.
pub fn apart(a: [f64; 3], fa: Footprint, b: [f64; 3], fb: Footprint, gap_m: f64) -> bool {
    (a[0] - b[0]).hypot(a[1] - b[1]) >= fa.radius_m + fb.radius_m + gap_m
}

/// Where the TCP starts an episode (`[<task>.start]` in a config file), drawn at every reset
/// around the task's reference point and above its reference surface.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartRange {
    /// TCP height above the task's reference surface, drawn uniformly in [min, max], m.
    pub height_m: [f64; 2],
    /// TCP within +- this of the task's reference point, per axis, m.
    pub xy_range_m: [f64; 2],
    /// Tool yaw within +- this, rad.
    pub yaw_range_rad: f64,
}

impl StartRange {
    /// The TCP start position and tool yaw: within +- `xy_range_m` of `center`, `height_m`
    /// above `surface_z_m`.
    pub fn draw(
        &self,
        rng: &mut StdRng,
        center: [f64; 2],
        surface_z_m: f64,
    ) -> (Vector3<f64>, f64) {
        let xy = jitter(rng, center, self.xy_range_m);
        let z = surface_z_m + rng.random_range(self.height_m[0]..=self.height_m[1]);
        (Vector3::new(xy[0], xy[1], z), symmetric(rng, self.yaw_range_rad))
    }

    /// `fields` are the names of height_m, xy_range_m and yaw_range_rad in errors.
    pub fn validate(&self, fields: [&'static str; 3]) -> Result<(), (&'static str, String)> {
        check_range(fields[0], self.height_m)?;
        for (field, value) in [
            (fields[1], self.xy_range_m[0]),
            (fields[1], self.xy_range_m[1]),
            (fields[2], self.yaw_range_rad),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return Err((field, format!("must be finite and >= 0, got {value}")));
            }
        }
        Ok(())
    }
}

/// A `[min, max]` range with 0 <= min <= max, finite.
pub fn check_range(field: &'static str, range: [f64; 2]) -> Result<(), (&'static str, String)> {
    if range[0] >= 0.0 && range[0] <= range[1] && range[1].is_finite() {
        Ok(())
    } else {
        Err((field, format!("must be [min, max] with 0 <= min <= max, got {range:?}")))
    }
}

/// Each value positive and finite.
pub fn check_positive(fields: &[(&'static str, f64)]) -> Result<(), (&'static str, String)> {
    for &(field, value) in fields {
        if !(value > 0.0 && value.is_finite()) {
            return Err((field, format!("must be positive and finite, got {value}")));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn placements_stay_on_the_disc_and_apart() {
        let footprints = [
            Footprint::capsule(0.045, 0.016),
            Footprint::round(0.022),
            Footprint::rectangle(0.035, 0.022),
        ];
        for seed in 0..200 {
            let mut rng = StdRng::seed_from_u64(seed);
            let placed = place_apart(&mut rng, [0.3, 0.0], &footprints, 0.12, 0.02);
            for (i, p) in placed.iter().enumerate() {
                assert!(
                    (p[0] - 0.3).hypot(p[1]) + footprints[i].radius_m <= 0.12 + 1e-9,
                    "seed {seed}: {p:?}"
                );
                for (j, q) in placed.iter().enumerate().skip(i + 1) {
                    assert!(
                        apart(*p, footprints[i], *q, footprints[j], 0.02),
                        "seed {seed}: {i} and {j} overlap"
                    );
                }
            }
        }
    }

    #[test]
    fn an_impossible_layout_falls_back_to_a_spread_one() {
        let mut rng = StdRng::seed_from_u64(3);
        let placed = place_apart(&mut rng, [0.0, 0.0], &[Footprint::round(0.05); 3], 0.05, 0.01);
        assert_eq!(placed.len(), 3);
    }
}
