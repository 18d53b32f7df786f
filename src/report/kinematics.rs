//! The paper's post-hoc motion-quality metrics of a TCP path segment (section 4.3, Eq. 11),
//! which judge the progress model's segments without its own labels:
//!
//! - path efficiency eta = ||pos(t_end) - pos(t_start)|| / sum_{t = t_start}^{t_end - 1}
//!   ||pos(t + 1) - pos(t)||: 1 for a straight move, lower the more the path wanders;
//! - direction deviation Delta-theta = arccos(d_seg . d_demo / (||d_seg|| ||d_demo||)), with
//!   d_seg = pos(t_end) - pos(t_start) and d_demo = pos_demo(t_match + N) - pos_demo(t_match),
//!   N = t_end - t_start, t_match the demonstration step whose TCP position is nearest
//!   pos(t_start) (over all demonstrations; a match fewer than N steps before its
//!   demonstration's end uses that demonstration's last position).
//!
//! Positions are TCP positions in the base frame, metres; a segment is inclusive.

/// eta of `path` (at least two positions); `None` when the TCP did not move at all.
pub fn path_efficiency(path: &[[f64; 3]]) -> Option<f64> {
    let (first, last) = (path.first()?, path.last()?);
    let length: f64 = path.windows(2).map(|w| distance(&w[0], &w[1])).sum();
    (length > 1e-12).then(|| distance(first, last) / length)
}

/// Delta-theta of `path` against the nearest-matched demonstration segment, degrees in
/// [0, 180]; `None` when either displacement is zero (no direction) or there is no
/// demonstration.
pub fn direction_deviation_deg(path: &[[f64; 3]], demos: &[Vec<[f64; 3]>]) -> Option<f64> {
    let (start, end) = (path.first()?, path.last()?);
    let n = path.len() - 1;
    let (demo, t_match) = demos
        .iter()
        .enumerate()
        .flat_map(|(d, positions)| {
            positions.iter().enumerate().map(move |(t, p)| (d, t, distance(p, start)))
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(d, t, _)| (&demos[d], t))?;
    let d_demo = sub(&demo[(t_match + n).min(demo.len() - 1)], &demo[t_match]);
    let d_seg = sub(end, start);
    let norms = norm(&d_seg) * norm(&d_demo);
    (norms > 1e-12).then(|| (dot(&d_seg, &d_demo) / norms).clamp(-1.0, 1.0).acos().to_degrees())
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    norm(&sub(a, b))
}

/// The "normal" policy segments an episode's detected ones are compared with: every run of
/// policy-executed steps outside the detected segments, cut into consecutive windows of
/// `length` steps (a shorter remainder dropped). `intervening[t]`: the operator executed step
/// t; `segments`: the detected [t_a, t_r], inclusive.
pub fn normal_windows(
    intervening: &[bool],
    segments: &[(usize, usize)],
    length: usize,
) -> Vec<(usize, usize)> {
    assert!(length >= 2, "a segment needs two positions for a direction");
    let normal = |t: usize| !intervening[t] && !segments.iter().any(|&(a, r)| (a..=r).contains(&t));
    let mut windows = Vec::new();
    let mut t = 0;
    while t < intervening.len() {
        if !normal(t) {
            t += 1;
            continue;
        }
        let start = t;
        while t < intervening.len() && normal(t) {
            t += 1;
        }
        windows.extend(
            (start..t).step_by(length).filter(|w| w + length <= t).map(|w| (w, w + length - 1)),
        );
    }
    windows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_paths_are_efficient_and_detours_are_not() {
        assert_eq!(path_efficiency(&[[0.0; 3], [0.1, 0.0, 0.0], [0.3, 0.0, 0.0]]), Some(1.0));
        // An L: net sqrt(2) * 0.1 over 0.2 of path = 0.7071.
        let l = path_efficiency(&[[0.0; 3], [0.1, 0.0, 0.0], [0.1, 0.1, 0.0]]).unwrap();
        assert!((l - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
        // There and back: no net displacement.
        assert_eq!(path_efficiency(&[[0.0; 3], [0.0, 0.0, 0.2], [0.0; 3]]), Some(0.0));
        assert_eq!(path_efficiency(&[[0.5; 3], [0.5; 3]]), None, "a TCP at rest has no efficiency");
    }

    #[test]
    fn direction_deviation_uses_the_nearest_demonstration_step() {
        // Two demonstrations: one moving along +y from the origin, one along +z from (1, 1, 1).
        let demo_y: Vec<[f64; 3]> = (0..5).map(|t| [0.0, 0.1 * t as f64, 0.0]).collect();
        let demo_z: Vec<[f64; 3]> = (0..5).map(|t| [1.0, 1.0, 1.0 + 0.1 * t as f64]).collect();
        let demos = vec![demo_y, demo_z];
        // A segment starting near the origin moving along +x: 90 degrees off demo_y.
        let seg = [[0.01, 0.0, 0.0], [0.06, 0.0, 0.0], [0.11, 0.0, 0.0]];
        assert!((direction_deviation_deg(&seg, &demos).unwrap() - 90.0).abs() < 1e-9);
        // Starting near (1, 1, 1) moving along -z: opposite to demo_z.
        let seg = [[1.0, 1.0, 1.02], [1.0, 1.0, 0.9]];
        assert!((direction_deviation_deg(&seg, &demos).unwrap() - 180.0).abs() < 1e-9);
        // Matched at demo_y's step 1 (0.1 away), N = 1: d_demo = (0, 0.1, 0); the segment goes
        // (0.1, 0.1, 0): 45 degrees.
        let seg = [[0.0, 0.1, 0.0], [0.1, 0.2, 0.0]];
        assert!((direction_deviation_deg(&seg, &demos).unwrap() - 45.0).abs() < 1e-9);
        // Matched at demo_y's last step: t_match + N is past the end, d_demo is zero.
        let seg = [[0.0, 0.4, 0.0], [0.1, 0.4, 0.0]];
        assert_eq!(direction_deviation_deg(&seg, &demos), None);
        assert_eq!(direction_deviation_deg(&seg, &[]), None);
    }

    #[test]
    fn normal_windows_skip_operator_steps_and_detected_segments() {
        // Steps 0-11; the operator at 6-7; a detected segment [3, 5] before it.
        let intervening: Vec<bool> = (0..12).map(|t| (6..8).contains(&t)).collect();
        // Normal runs: 0-2 and 8-11; windows of 2: (0, 1) and (8, 9), (10, 11).
        assert_eq!(normal_windows(&intervening, &[(3, 5)], 2), vec![(0, 1), (8, 9), (10, 11)]);
        assert_eq!(normal_windows(&intervening, &[(3, 5)], 3), vec![(0, 2), (8, 10)]);
        assert!(normal_windows(&[true; 4], &[], 2).is_empty());
    }
}
