//! What the person sees in the terminal: one status line, redrawn in place at most
//! [`REDRAW_EVERY`], and one permanent line per finished episode. Log lines clear the status
//! line before they print ([`LogWriter`]), so the two never share a row.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Who has the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Controller {
    #[default]
    Policy,
    Person,
    /// The control loop is paused (the arm holds).
    Paused,
    /// The arm holds at its start pose while the person arranges the task's objects.
    Arranging,
}

/// How an episode ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Success,
    Failure,
    /// The person asked for a reset.
    Reset,
    /// The horizon.
    TimeUp,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Success => "success",
            Outcome::Failure => "failure",
            Outcome::Reset => "reset",
            Outcome::TimeUp => "time up",
        }
    }
}

/// The session's state as the status line shows it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Status {
    pub controller: Controller,
    pub demonstrating: bool,
    /// Episodes started in this session (the current one's number, from 1).
    pub episode: u64,
    pub step: usize,
    pub horizon_steps: usize,
    pub control_hz: f64,
    /// Takeovers by the person in this session.
    pub takeovers: u32,
    pub last_outcome: Option<Outcome>,
    /// The latest safety or workspace notice, shown for [`NOTICE_FOR`].
    pub notice: Option<(String, Instant)>,
    /// Control cycles that ran later than their period (the machine could not keep up).
    pub late_cycles: u64,
    /// Where the tool is, base frame, m.
    pub tcp_in_base_m: Option<[f64; 3]>,
    /// The progress model's p_t at the latest step, where a model watches (a state model).
    pub progress: Option<f64>,
}

/// How often the status line may be redrawn.
pub const REDRAW_EVERY: Duration = Duration::from_millis(100);
/// How long a notice stays on the status line.
pub const NOTICE_FOR: Duration = Duration::from_secs(3);

impl Status {
    /// The status line at `now` (no control characters).
    pub fn render(&self, now: Instant) -> String {
        let who = match (self.controller, self.demonstrating) {
            (Controller::Paused, _) => "PAUSED (p resumes)",
            (Controller::Arranging, _) => "RESET: arrange the objects, then mark success to start",
            (_, true) => "person demonstrating",
            (Controller::Person, false) => "PERSON has the arm",
            (Controller::Policy, false) => "policy has the arm",
        };
        let left_s =
            self.horizon_steps.saturating_sub(self.step) as f64 / self.control_hz.max(1e-9);
        let mut line = format!(
            "{who} | episode {} | step {}/{} ({left_s:.1} s left) | {} so far",
            self.episode,
            self.step,
            self.horizon_steps,
            crate::util::plural::count(u64::from(self.takeovers), "takeover"),
        );
        if let Some(p) = self.progress {
            line += &format!(" | progress {p:.2}");
        }
        if let Some([x, y, z]) = self.tcp_in_base_m {
            line += &format!(" | TCP ({x:.3}, {y:.3}, {z:.3}) m");
        }
        if let Some(outcome) = self.last_outcome {
            line += &format!(" | last: {}", outcome.as_str());
        }
        if self.late_cycles > 0 {
            line += &format!(" | {} late", crate::util::plural::count(self.late_cycles, "cycle"));
        }
        if let Some((notice, at)) = &self.notice
            && now.saturating_duration_since(*at) < NOTICE_FOR
        {
            line += &format!(" | {notice}");
        }
        line
    }

    /// The status as the viewer's overlay shows it, a few short lines.
    pub fn overlay_lines(&self, now: Instant) -> Vec<String> {
        let line = self.render(now);
        line.split(" | ").map(str::to_string).collect()
    }
}

/// Whether a status line is on the terminal now (a log line must clear it first).
static DRAWN: AtomicBool = AtomicBool::new(false);

/// Draws the status line on standard error, when that is a terminal.
#[derive(Debug)]
pub struct StatusLine {
    enabled: bool,
    last_draw: Option<Instant>,
}

impl StatusLine {
    /// On when `wanted` and standard error is a terminal.
    pub fn new(wanted: bool) -> Self {
        Self {
            enabled: wanted && std::io::IsTerminal::is_terminal(&std::io::stderr()),
            last_draw: None,
        }
    }

    /// Redraws the line, at most every [`REDRAW_EVERY`] unless `now_anyway`.
    pub fn draw(&mut self, status: &Status, now_anyway: bool) {
        let now = Instant::now();
        if !self.enabled || (!now_anyway && self.last_draw.is_some_and(|t| now - t < REDRAW_EVERY))
        {
            return;
        }
        self.last_draw = Some(now);
        // One row: a line that wrapped could not be redrawn in place.
        let line: String =
            status.render(now).chars().take(terminal_columns().saturating_sub(1)).collect();
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r\x1b[2K{line}");
        let _ = err.flush();
        DRAWN.store(true, Ordering::SeqCst);
    }

    /// A permanent line (an episode's end) above the status line.
    pub fn print(&mut self, line: &str) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "\r\x1b[2K{line}");
        DRAWN.store(false, Ordering::SeqCst);
        self.last_draw = None;
    }
}

impl Drop for StatusLine {
    fn drop(&mut self) {
        if self.enabled && DRAWN.swap(false, Ordering::SeqCst) {
            let _ = write!(std::io::stderr(), "\r\x1b[2K");
        }
    }
}

/// The width of the terminal on standard error, in columns (80 where it cannot be read).
fn terminal_columns() -> usize {
    #[cfg(unix)]
    {
        // SAFETY: TIOCGWINSZ fills the winsize given, which lives for the call; on an error
        // (not a terminal) it writes nothing and the zeroed value is discarded.
        let mut size: libc::winsize = unsafe { std::mem::zeroed() };
        if unsafe { libc::ioctl(2, libc::TIOCGWINSZ, &mut size) } == 0 && size.ws_col > 0 {
            return usize::from(size.ws_col);
        }
    }
    80
}

/// Standard error for log lines: clears a drawn status line before the line is written.
#[derive(Debug, Default, Clone, Copy)]
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let mut err = std::io::stderr().lock();
        if DRAWN.swap(false, Ordering::SeqCst) {
            err.write_all(b"\r\x1b[2K")?;
        }
        err.write(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_line_says_who_has_the_arm_where_the_episode_is_and_what_happened() {
        let now = Instant::now();
        let mut status = Status {
            controller: Controller::Person,
            episode: 3,
            step: 40,
            horizon_steps: 100,
            control_hz: 10.0,
            takeovers: 1,
            last_outcome: Some(Outcome::Success),
            progress: Some(0.4234),
            ..Status::default()
        };
        assert_eq!(
            status.render(now),
            "PERSON has the arm | episode 3 | step 40/100 (6.0 s left) | 1 takeover so far | \
             progress 0.42 | last: success"
        );
        status.notice = Some(("safety: workspace cut a command (3 so far)".into(), now));
        status.controller = Controller::Paused;
        let line = status.render(now);
        assert!(line.starts_with("PAUSED (p resumes) |"), "{line}");
        assert!(line.ends_with("| safety: workspace cut a command (3 so far)"), "{line}");
        assert!(
            !status.render(now + NOTICE_FOR).contains("safety"),
            "a notice goes after {NOTICE_FOR:?}"
        );
        status.controller = Controller::Policy;
        status.demonstrating = true;
        assert!(status.render(now).starts_with("person demonstrating |"));
    }
}
