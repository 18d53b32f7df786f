//! `pact actor`: acts for a learner started with `pact learner` (see `training::grpc`).

use std::sync::atomic::Ordering;

use super::{Interrupted, count};
use crate::training::grpc::client::{self, ActorSettings};

pub fn run(settings: &ActorSettings) -> anyhow::Result<()> {
    let stop = crate::util::interrupt::flag();
    let report =
        client::run(settings, &mut |line| println!("{line}"), &|| stop.load(Ordering::SeqCst))?;
    println!(
        "actor {}: the learner stored {} this session, the run is at {}",
        report.actor_id,
        count(report.episodes_stored, "episode"),
        count(report.env_steps, "env step")
    );
    if report.spooled > 0 {
        println!(
            "{} not yet confirmed in a learner checkpoint, kept in {} (a later `pact actor --actor-id {}` resends or forgets them)",
            count(report.spooled, "episode"),
            report.spool_dir.display(),
            report.actor_id
        );
    }
    if report.stopped_early {
        return Err(Interrupted {
            saved: format!(
                "unsent episodes stay in {} for the next `pact actor --actor-id {}`",
                report.spool_dir.display(),
                report.actor_id
            ),
        }
        .into());
    }
    Ok(())
}
