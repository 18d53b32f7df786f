//! The time a person's session runs on: the wall clock, paced at `control_hz`, or a virtual
//! clock that advances one control period per tick, for replaying recorded device input
//! exactly (the same input lands on the same control step on every run, however fast the
//! machine computes).
//!
//! A control cycle is: observe, read the device at [`Clock::now`], step the env, then
//! [`Clock::tick`] waits for the next cycle. On the wall clock that sleeps out the rest of the
//! period (a late cycle starts the next one at once rather than bursting to catch up); on the
//! virtual clock it adds one period and waits until a replay ([`super::replay`]) has delivered
//! every input due by then.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::replay::Gate;

/// A cloneable handle on one session's clock.
#[derive(Clone)]
pub struct Clock(Arc<Inner>);

struct Inner {
    period: Duration,
    start: Instant,
    kind: Kind,
}

enum Kind {
    Wall {
        /// When the next cycle is due.
        next_tick: Mutex<Option<Instant>>,
    },
    Virtual {
        ticks: Mutex<u64>,
        gate: Option<Gate>,
    },
}

impl std::fmt::Debug for Clock {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match self.0.kind {
            Kind::Wall { .. } => "wall",
            Kind::Virtual { .. } => "virtual",
        };
        write!(f, "Clock({kind}, {:?} per tick)", self.0.period)
    }
}

/// One control period at `control_hz` (validated positive and finite by `[control]`).
fn period(control_hz: f64) -> Duration {
    Duration::from_secs_f64(1.0 / control_hz)
}

impl Clock {
    /// Real time, one tick per control period.
    pub fn wall(control_hz: f64) -> Self {
        Self(Arc::new(Inner {
            period: period(control_hz),
            start: Instant::now(),
            kind: Kind::Wall { next_tick: Mutex::new(None) },
        }))
    }

    /// Virtual time: `tick` adds one period at once and, with a replay's `gate`, waits until the
    /// input due by the new time has been read.
    pub fn virtual_time(control_hz: f64, gate: Option<Gate>) -> Self {
        Self(Arc::new(Inner {
            period: period(control_hz),
            start: Instant::now(),
            kind: Kind::Virtual { ticks: Mutex::new(0), gate },
        }))
    }

    pub fn is_virtual(&self) -> bool {
        matches!(self.0.kind, Kind::Virtual { .. })
    }

    pub fn period(&self) -> Duration {
        self.0.period
    }

    /// Whether this is a replay's clock and the replay has no input left to deliver.
    pub fn replay_finished(&self) -> bool {
        matches!(&self.0.kind, Kind::Virtual { gate: Some(gate), .. } if gate.finished())
    }

    /// Now, on this clock (an `Instant`, so device code compares times alike on both).
    pub fn now(&self) -> Instant {
        self.0.start + self.since_start()
    }

    /// Time since the session's clock started.
    pub fn since_start(&self) -> Duration {
        match &self.0.kind {
            Kind::Wall { .. } => self.0.start.elapsed(),
            Kind::Virtual { ticks, .. } => self.after(*ticks.lock().expect("clock ticks")),
        }
    }

    /// The virtual time `ticks` control periods after the start.
    fn after(&self, ticks: u64) -> Duration {
        self.0.period.saturating_mul(u32::try_from(ticks).unwrap_or(u32::MAX))
    }

    /// Waits for the next control cycle (see the module's comment).
    pub fn tick(&self) {
        match &self.0.kind {
            Kind::Wall { next_tick } => {
                let mut next = next_tick.lock().expect("clock schedule");
                let now = Instant::now();
                let due = next.unwrap_or(now + self.0.period);
                if due > now {
                    std::thread::sleep(due - now);
                    *next = Some(due + self.0.period);
                } else {
                    // Late: start this cycle now rather than hurrying through the next ones.
                    *next = Some(now + self.0.period);
                }
            }
            Kind::Virtual { ticks, gate } => {
                let now = {
                    let mut ticks = ticks.lock().expect("clock ticks");
                    *ticks += 1;
                    self.after(*ticks)
                };
                if let Some(gate) = gate {
                    gate.advance_to(now);
                }
            }
        }
    }

    /// After a pause in the cycle (an env reset, a person confirming something): the wall
    /// clock's next cycle is one period from now; a replay delivers what is due without time
    /// passing.
    pub fn settle(&self) {
        match &self.0.kind {
            Kind::Wall { next_tick } => {
                *next_tick.lock().expect("clock schedule") = Some(Instant::now() + self.0.period);
            }
            Kind::Virtual { gate, .. } => {
                if let Some(gate) = gate {
                    gate.advance_to(self.since_start());
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn virtual_time_advances_exactly_one_period_per_tick() {
        let clock = Clock::virtual_time(10.0, None);
        let start = clock.now();
        for _ in 0..1000 {
            clock.tick();
        }
        assert_eq!(clock.since_start(), Duration::from_secs(100));
        assert_eq!(clock.now() - start, Duration::from_secs(100));
    }

    #[test]
    fn the_wall_clock_paces_ticks_at_the_period_and_does_not_burst_after_a_late_cycle() {
        let clock = Clock::wall(50.0);
        clock.settle();
        let t0 = Instant::now();
        for _ in 0..5 {
            clock.tick();
        }
        // Five periods of 20 ms: at least 80 ms whatever the scheduler does (the first tick
        // may be up to one period short of a full one after `settle`).
        assert!(t0.elapsed() >= Duration::from_millis(80), "{:?}", t0.elapsed());
        // A cycle that ran 100 ms late: the next tick waits a full period, not zero.
        std::thread::sleep(Duration::from_millis(100));
        clock.tick();
        let t1 = Instant::now();
        clock.tick();
        assert!(t1.elapsed() >= Duration::from_millis(15), "{:?}", t1.elapsed());
    }
}
