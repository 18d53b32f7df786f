//! What a person watching the arm can see go wrong, and when (the `watcher` operator profile).
//!
//! A person supervising a robot judges what the arm *does*, never what the policy intended: the
//! tool drifting off the line it should move along, the arm making no progress, pressing hard
//! into the scene, a gripper left open or closed where it should not be. [`Sight`] follows
//! those from one observation to the next; each visible deviation carries its *onset*, the first
//! step whose executed motion went wrong, which is what the ground truth of a takeover logs.
//!
//! [`NoticeTimes`] turns the person's timing into steps: a visible deviation must last the
//! *notice delay* (drawn per deviation, log-normal around `notice_delay_s`, its spread growing
//! with its median as take-over times do) before the person notices it, and the takeover
//! follows one simple reaction time later. Deviations are missed more often, and noticed later,
//! where the task is hard to see: in fine motion near contact, where the gripper hides the
//! object from the wrist camera.

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::Rng;
use rand_distr::{Distribution, LogNormal};

use super::TakeoverReason;
pub use crate::task::operator::WatcherConfig;

/// Below this wanted speed (action units) the task has no direction to leave.
const MIN_WANTED_SPEED: f64 = 0.1;

/// The goal distance over the last `window_steps + 1` watched steps: the task stalls when it
/// shrank by less than a minimum over a full window. Every profile judges "no progress" by it.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressWindow {
    window_steps: usize,
    /// (step, goal distance, m), oldest first.
    history: VecDeque<(usize, f64)>,
}

impl ProgressWindow {
    pub fn new(window_steps: usize) -> Self {
        Self { window_steps, history: VecDeque::new() }
    }

    pub fn push(&mut self, step: usize, goal_distance_m: f64) {
        self.history.push_back((step, goal_distance_m));
        while self.history.len() > self.window_steps + 1 {
            self.history.pop_front();
        }
    }

    /// The window's first step, when the window is full and the goal distance shrank by less
    /// than `min_progress_m` over it.
    pub fn stalled_since(&self, min_progress_m: f64) -> Option<usize> {
        let (&(first_step, first_m), &(_, last_m)) = (self.history.front()?, self.history.back()?);
        (self.history.len() == self.window_steps + 1 && first_m - last_m < min_progress_m)
            .then_some(first_step)
    }

    pub fn clear(&mut self) {
        self.history.clear();
    }
}

/// What the person sees at one step: the observation after the last executed action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Look {
    pub tcp_in_base_m: Vector3<f64>,
    /// Where the task wants the tool to go from here: the expert's translation (action units).
    pub wanted: Vector3<f64>,
    pub goal_distance_m: f64,
    pub contact_force_n: f64,
    /// The gripper is open or closed where the task wants the other.
    pub gripper_wrong: bool,
}

/// What counts as going wrong (the scripted operator's own thresholds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SightRules {
    /// The executed motion points away from the wanted direction by more than acos of this.
    pub cos_threshold: f64,
    pub corridor_m: f64,
    pub min_motion_m: f64,
    /// No progress: the goal distance shrank by less than `stall_min_progress_m` over
    /// `stall_window_steps`.
    pub stall_window_steps: usize,
    pub stall_min_progress_m: f64,
    pub max_contact_force_n: f64,
}

/// A deviation the person can see now, since `onset_step` (the first step whose executed motion
/// went wrong; steps count the episode's `observe` calls from 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Seen {
    pub reason: TakeoverReason,
    pub onset_step: usize,
}

/// The tool leaving its line: where the line starts and which way it runs.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OffCourse {
    onset_step: usize,
    anchor_m: Vector3<f64>,
    direction: Vector3<f64>,
}

/// The visible state of the arm over an episode's watched steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Sight {
    rules: SightRules,
    step: usize,
    previous: Option<Look>,
    off_course: Option<OffCourse>,
    progress: ProgressWindow,
    pressing_since: Option<usize>,
    gripper_wrong_since: Option<usize>,
}

impl Sight {
    pub fn new(rules: SightRules) -> Self {
        Self {
            rules,
            step: 0,
            previous: None,
            off_course: None,
            progress: ProgressWindow::new(rules.stall_window_steps),
            pressing_since: None,
            gripper_wrong_since: None,
        }
    }

    /// Forgets what was seen (a new episode, or the person handing back): the next look starts
    /// afresh, its step numbered `step`.
    pub fn restart(&mut self, step: usize) {
        *self = Self { step, ..Self::new(self.rules) };
    }

    /// The tool's distance from the ray `anchor + s direction` (s >= 0), m.
    fn off_line_m(course: &OffCourse, tcp_m: Vector3<f64>) -> f64 {
        let v = tcp_m - course.anchor_m;
        let along = v.dot(&course.direction).max(0.0);
        (v - along * course.direction).norm()
    }

    /// The next watched step's look; the earliest-begun deviation visible now, if any.
    pub fn observe(&mut self, look: Look) -> Option<Seen> {
        let step = self.step;
        self.step += 1;
        let r = self.rules;
        let mut seen: Vec<Seen> = Vec::new();
        // The step that led here is `step - 1`; its executed motion is the change of the tool's
        // position, judged against what the task wanted at its start.
        if let Some(before) = self.previous {
            let moved = look.tcp_in_base_m - before.tcp_in_base_m;
            let judged = moved.norm() >= r.min_motion_m && before.wanted.norm() >= MIN_WANTED_SPEED;
            let cos = moved.dot(&before.wanted) / (moved.norm() * before.wanted.norm()).max(1e-12);
            let wrong_way = judged && cos < r.cos_threshold;
            let right_way = judged && cos >= r.cos_threshold;
            if self.off_course.is_none() && wrong_way {
                self.off_course = Some(OffCourse {
                    onset_step: step - 1,
                    anchor_m: before.tcp_in_base_m,
                    direction: before.wanted.normalize(),
                });
            }
            if let Some(course) = self.off_course {
                let off_m = Self::off_line_m(&course, look.tcp_in_base_m);
                if off_m >= r.corridor_m {
                    seen.push(Seen { reason: TakeoverReason::Away, onset_step: course.onset_step });
                } else if right_way {
                    // Heading the right way again within the corridor: nothing to see.
                    self.off_course = None;
                }
            }
            let onset = step - 1;
            if look.contact_force_n > r.max_contact_force_n {
                let since = *self.pressing_since.get_or_insert(onset);
                seen.push(Seen { reason: TakeoverReason::Force, onset_step: since });
            } else {
                self.pressing_since = None;
            }
            if look.gripper_wrong {
                let since = *self.gripper_wrong_since.get_or_insert(onset);
                seen.push(Seen { reason: TakeoverReason::Grasp, onset_step: since });
            } else {
                self.gripper_wrong_since = None;
            }
        }
        self.progress.push(step, look.goal_distance_m);
        if let Some(since) = self.progress.stalled_since(r.stall_min_progress_m) {
            seen.push(Seen { reason: TakeoverReason::Stall, onset_step: since });
        }
        self.previous = Some(look);
        seen.into_iter().min_by_key(|s| s.onset_step)
    }
}

/// A person's timing in steps of the control loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoticeTimes {
    pub config: WatcherConfig,
    pub control_hz: f64,
}

/// How a visible deviation will be handled: after `notice_steps` of it the person notices
/// (`None`: missed), and takes over `reaction_steps` after that.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reaction {
    pub notice_steps: Option<usize>,
    pub reaction_steps: usize,
}

impl NoticeTimes {
    /// Draws the reaction to a deviation that became visible now; `hard`: in fine motion near
    /// contact.
    pub fn draw(&self, rng: &mut impl Rng, hard: bool) -> Reaction {
        let c = &self.config;
        let miss = if hard { c.hard_miss_probability } else { c.miss_probability };
        let missed = rng.random_bool(miss);
        let median_s = c.notice_delay_s * if hard { c.hard_notice_factor } else { 1.0 };
        let notice_s = log_normal_with_median(rng, median_s, c.notice_delay_cv);
        let [lo, hi] = c.reaction_time_s;
        let reaction_s = if hi > lo { rng.random_range(lo..=hi) } else { lo };
        Reaction {
            // A deviation is seen on the step it becomes visible: at least one step of it.
            notice_steps: (!missed).then(|| ((notice_s * self.control_hz).round() as usize).max(1)),
            reaction_steps: (reaction_s * self.control_hz).round() as usize,
        }
    }
}

/// A log-normal draw with the given median and coefficient of variation (sd / mean): with
/// sigma^2 = ln(1 + cv^2), the mean is median * exp(sigma^2 / 2) and sd / mean = cv.
pub fn log_normal_with_median(rng: &mut impl Rng, median: f64, cv: f64) -> f64 {
    if median <= 0.0 {
        return 0.0;
    }
    let sigma = (1.0 + cv * cv).ln().sqrt();
    if sigma == 0.0 {
        return median;
    }
    LogNormal::new(median.ln(), sigma).expect("finite, sigma > 0").sample(rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;

    fn rules() -> SightRules {
        SightRules {
            cos_threshold: 0.0,
            corridor_m: 0.02,
            min_motion_m: 0.002,
            stall_window_steps: 5,
            stall_min_progress_m: 0.005,
            max_contact_force_n: 20.0,
        }
    }

    /// The tool at `x, y` (m, z = 0), the task wanting +x, the goal `goal_m` away.
    fn look(x: f64, y: f64, goal_m: f64) -> Look {
        Look {
            tcp_in_base_m: Vector3::new(x, y, 0.0),
            wanted: Vector3::new(1.0, 0.0, 0.0),
            goal_distance_m: goal_m,
            contact_force_n: 0.0,
            gripper_wrong: false,
        }
    }

    #[test]
    fn drifting_off_the_line_is_seen_once_past_the_corridor_and_dated_to_its_first_step() {
        let mut sight = Sight::new(rules());
        // Steps 0-2 along +x, 1 cm each; goal 0.5 m away and closing.
        // Steps 0-2 along +x, 1 cm each, the goal closing (no stall over the window).
        assert_eq!(sight.observe(look(0.00, 0.0, 0.50)), None);
        assert_eq!(sight.observe(look(0.01, 0.0, 0.45)), None);
        assert_eq!(sight.observe(look(0.02, 0.0, 0.40)), None);
        // The step from look 2 goes sideways (+y, 90 degrees off: cos 0 is not < 0) ...
        assert_eq!(sight.observe(look(0.02, 0.01, 0.40)), None, "perpendicular is not away");
        // ... then back along -x: away (cos -1) from step 3 on; 1.0 cm off the line from
        // (0.02, 0.01) along +x: inside the corridor.
        assert_eq!(sight.observe(look(0.01, 0.01, 0.41)), None);
        // Further off: the line runs from (0.02, 0.01) along +x; (0.00, 0.025) is 2.5 cm from
        // its start (behind it), so outside the corridor: seen, since step 3.
        let seen = sight.observe(look(0.00, 0.025, 0.42)).unwrap();
        assert_eq!(seen, Seen { reason: TakeoverReason::Away, onset_step: 3 });
    }

    #[test]
    fn heading_right_again_inside_the_corridor_clears_the_deviation() {
        let mut sight = Sight::new(rules());
        sight.observe(look(0.00, 0.0, 0.50));
        // One step backwards (away) by 1 cm, then forwards again: never 2 cm off.
        assert_eq!(sight.observe(look(-0.01, 0.0, 0.51)), None);
        assert_eq!(sight.observe(look(0.00, 0.0, 0.50)), None);
        // A new backwards run starts a new line where it began: the step from look 2.
        assert_eq!(sight.observe(look(-0.01, 0.0, 0.51)), None);
        let seen = sight.observe(look(-0.03, 0.0, 0.53)).unwrap();
        assert_eq!(seen, Seen { reason: TakeoverReason::Away, onset_step: 2 });
    }

    #[test]
    fn stalls_pressing_and_a_wrong_gripper_are_dated_to_when_they_began() {
        let mut sight = Sight::new(rules());
        // Steps 0-5 standing still 0.3 m from the goal: after stall_window_steps = 5 steps of
        // no progress the stall is seen, begun at step 0.
        for step in 0..5 {
            assert_eq!(sight.observe(look(0.0, 0.0, 0.3)), None, "step {step}");
        }
        assert_eq!(
            sight.observe(look(0.0, 0.0, 0.3)),
            Some(Seen { reason: TakeoverReason::Stall, onset_step: 0 })
        );
        let mut sight = Sight::new(rules());
        sight.observe(look(0.00, 0.0, 0.30));
        sight.observe(look(0.01, 0.0, 0.29));
        let pressing = Look { contact_force_n: 25.0, ..look(0.02, 0.0, 0.28) };
        assert_eq!(
            sight.observe(pressing),
            Some(Seen { reason: TakeoverReason::Force, onset_step: 1 })
        );
        // Still pressing and now the gripper wrong too: the earliest onset is reported.
        let both = Look { contact_force_n: 25.0, gripper_wrong: true, ..look(0.03, 0.0, 0.27) };
        assert_eq!(
            sight.observe(both),
            Some(Seen { reason: TakeoverReason::Force, onset_step: 1 })
        );
        let gripper = Look { gripper_wrong: true, ..look(0.04, 0.0, 0.26) };
        assert_eq!(
            sight.observe(gripper),
            Some(Seen { reason: TakeoverReason::Grasp, onset_step: 2 })
        );
        assert_eq!(sight.observe(look(0.05, 0.0, 0.25)), None, "all clear");
        // A restart forgets: no motion is judged on the first look after it.
        sight.restart(10);
        assert_eq!(sight.observe(look(-0.5, 0.0, 0.8)), None);
    }

    #[test]
    fn notice_times_follow_the_median_and_the_spread() {
        let config = WatcherConfig {
            notice_delay_s: 1.0,
            notice_delay_cv: 0.5,
            reaction_time_s: [0.2, 0.3],
            corridor_m: 0.02,
            min_motion_m: 0.002,
            miss_probability: 0.0,
            hard_miss_probability: 1.0,
            hard_notice_factor: 2.0,
        };
        let times = NoticeTimes { config, control_hz: 10.0 };
        let mut rng = StdRng::seed_from_u64(7);
        let mut notice: Vec<usize> =
            (0..4000).map(|_| times.draw(&mut rng, false).notice_steps.unwrap()).collect();
        notice.sort_unstable();
        // Median 1 s = 10 steps at 10 Hz; cv 0.5: sigma = sqrt(ln 1.25) = 0.472, so the 16th
        // percentile is about exp(-0.472) = 0.62 s, 6 steps.
        assert_eq!(notice[2000], 10);
        assert!((5..=7).contains(&notice[640]), "{}", notice[640]);
        let reactions: Vec<usize> =
            (0..200).map(|_| times.draw(&mut rng, false).reaction_steps).collect();
        assert!(reactions.iter().all(|r| (2..=3).contains(r)), "0.2-0.3 s at 10 Hz");
        // Where it is hard to see, this person misses every deviation.
        assert_eq!(times.draw(&mut rng, true).notice_steps, None);
        // The draw's moments: mean median * exp(sigma^2 / 2) = 1.118, sd / mean = 0.5.
        let draws: Vec<f64> =
            (0..20_000).map(|_| log_normal_with_median(&mut rng, 1.0, 0.5)).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let sd =
            (draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / draws.len() as f64).sqrt();
        assert!((mean - 1.118).abs() < 0.02 && (sd / mean - 0.5).abs() < 0.03, "{mean} {sd}");
        assert_eq!(log_normal_with_median(&mut rng, 0.7, 0.0), 0.7);
        assert_eq!(log_normal_with_median(&mut rng, 0.0, 0.5), 0.0);
    }

    #[test]
    fn the_config_is_validated_by_field() {
        let good = WatcherConfig::default();
        assert!(good.notice_delay_s > 0.0, "the defaults are read from configs/defaults.toml");
        assert_eq!(good.validate(), Ok(()));
        let bad = WatcherConfig { notice_delay_s: f64::NAN, ..good };
        assert_eq!(bad.validate().unwrap_err().0, "operator.watcher.notice_delay_s");
        let bad = WatcherConfig { reaction_time_s: [0.3, 0.2], ..good };
        assert_eq!(bad.validate().unwrap_err().0, "operator.watcher.reaction_time_s");
        let bad = WatcherConfig { corridor_m: 0.0, ..good };
        assert_eq!(bad.validate().unwrap_err().0, "operator.watcher.corridor_m");
        let bad = WatcherConfig { hard_miss_probability: 1.5, ..good };
        assert_eq!(bad.validate().unwrap_err().0, "operator.watcher.hard_miss_probability");
        let bad = WatcherConfig { hard_notice_factor: 0.5, ..good };
        assert_eq!(bad.validate().unwrap_err().0, "operator.watcher.hard_notice_factor");
    }
}
