//! `pact train`: PACT (or HIL-SERL, or an ablation) with the simulated operator, a progress
//! bar, and the final evaluation on held-out seeds.

use std::sync::atomic::Ordering;

use indicatif::{ProgressBar, ProgressStyle};

use super::{Interrupted, count};
use crate::training::{self, Progress, TrainObserver, TrainSettings};

pub fn run(settings: &TrainSettings) -> anyhow::Result<()> {
    if settings.config.training.compute_threads > 0 {
        crate::nn::device::set_compute_threads(settings.config.training.compute_threads);
    }
    let stop = crate::util::interrupt::flag();
    // A person's status line is the progress they need; two lines redrawn in place would
    // fight over the terminal.
    let mut bar = Bar::new(
        !(crate::world::is_person(&settings.config) && settings.config.person.status_line),
    );
    println!(
        "training {} with {} ({}, backend {}) -> {}",
        settings.config.task,
        settings.config.pact.algo,
        settings.mode,
        crate::nn::device::describe(&settings.device),
        settings.run_dir.display()
    );
    let report = match training::train(settings, &mut bar, &|| stop.load(Ordering::SeqCst)) {
        Ok(report) => report,
        Err(training::TrainError::InterruptedBeforeTraining(what)) => {
            bar.bar.finish_and_clear();
            return Err(
                Interrupted { saved: format!("nothing was trained yet (stopped {what})") }.into()
            );
        }
        Err(error) => return Err(error.into()),
    };
    bar.bar.finish_and_clear();
    println!(
        "{} env steps, {}, {} learner steps in {:.1} min ({:.0} env steps/s, {:.1} learner steps/s)",
        report.env_steps,
        count(report.episodes, "episode"),
        report.learner_steps,
        report.wall_s / 60.0,
        bar.last.env_steps_per_s,
        bar.last.learner_steps_per_s
    );
    println!(
        "last {}: success {:.0}%, intervention rate {:.1}%, {:.2} takeovers per episode",
        count(settings.config.training.recent_episodes as u64, "episode"),
        100.0 * bar.last.success_rate,
        100.0 * bar.last.intervention_rate,
        bar.last.takeovers_per_episode
    );
    if let Some(agreement) = &bar.last.classifier {
        println!(
            "the reward classifier against the task's rule over {}: {} false successes, {} missed ({} by both)",
            count(agreement.episodes, "training episode"),
            agreement.false_successes,
            agreement.missed_successes,
            agreement.both_successes
        );
    }
    println!("checkpoint: {}", report.checkpoint.display());
    if let Some(eval) = &report.final_eval {
        println!(
            "evaluation on {}: success rate {:.1}% ({}/{}), mean episode length {:.1} steps{}",
            count(eval.episodes, "held-out seed"),
            100.0 * eval.success_rate,
            eval.successes,
            eval.episodes,
            eval.mean_length,
            by_rule(eval)
        );
    }
    if let Some(best) = &report.best_eval {
        println!(
            "best checkpoint ({:.0}% on {} at {} env steps): {:.1}% ({}/{}) on the same held-out seeds -> {}",
            100.0 * best.point.validation_success_rate,
            count(best.point.validation_episodes, "validation seed"),
            best.point.env_steps,
            100.0 * best.test.success_rate,
            best.test.successes,
            best.test.episodes,
            best.checkpoint.display()
        );
        let best_by_rule = by_rule(&best.test);
        if !best_by_rule.is_empty() {
            println!("  the best checkpoint{best_by_rule}");
        }
    }
    if let Some(m) = &report.reached_90 {
        println!(
            "first periodic evaluation at >= 90% success: {} env steps, {:.1} min",
            m.env_steps,
            m.wall_s / 60.0
        );
    }
    if report.stopped_early {
        return Err(Interrupted {
            saved: format!("checkpoint saved to {}", report.checkpoint.display()),
        }
        .into());
    }
    Ok(())
}

/// Where a classifier judged the evaluation: the task's rule's verdict beside it.
fn by_rule(eval: &crate::training::evaluation::EvalReport) -> String {
    match (eval.rule_successes, eval.rule_success_rate(), &eval.classifier) {
        (Some(successes), Some(rate), Some(agreement)) => format!(
            "; by the task's rule {successes}/{} ({:.1}%), the classifier {}",
            eval.episodes,
            100.0 * rate,
            agreement.brief()
        ),
        _ => String::new(),
    }
}

struct Bar {
    bar: ProgressBar,
    last: Progress,
    /// Draw the bar (else it stays hidden and messages go straight to standard error).
    show: bool,
}

impl Bar {
    fn new(show: bool) -> Self {
        Self { bar: ProgressBar::hidden(), last: Progress::default(), show }
    }
}

impl TrainObserver for Bar {
    fn on_start(&mut self, total_env_steps: u64, start: &Progress) {
        if !self.show {
            return;
        }
        self.bar = ProgressBar::new(total_env_steps);
        self.bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} env steps  {msg}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        self.bar.set_position(start.env_steps);
    }

    fn on_progress(&mut self, p: &Progress) {
        self.bar.set_position(p.env_steps);
        let classifier = match &p.classifier {
            Some(agreement) => format!("  classifier vs rule: {}", agreement.brief()),
            None => String::new(),
        };
        self.bar.set_message(format!(
            "ep {}  SR {:.0}%  IR {:.1}%  {:.0} env/s  {:.1} upd/s{classifier}",
            p.episodes,
            100.0 * p.success_rate,
            100.0 * p.intervention_rate,
            p.env_steps_per_s,
            p.learner_steps_per_s
        ));
        self.last = p.clone();
    }

    fn on_message(&mut self, message: &str) {
        if self.bar.is_hidden() {
            eprintln!("{message}");
        } else {
            self.bar.println(message);
        }
    }
}
