//! `pact plot`: learning curves of one or more run directories as one PNG.

use std::path::PathBuf;

use super::Output;
use crate::report::curves;

/// `pact plot`: the run directories and the PNG to write.
#[derive(Debug, Clone)]
pub struct PlotSettings {
    pub runs: Vec<PathBuf>,
    pub output: Output,
}

pub fn run(settings: &PlotSettings) -> anyhow::Result<()> {
    let out = &settings.output;
    if out.path.exists() && !out.overwrite {
        anyhow::bail!(
            "{} already exists; pass --force to overwrite it or choose another --out",
            out.path.display()
        );
    }
    let configurations = curves::configurations(&settings.runs)?;
    curves::plot(&out.path, &configurations)?;
    for c in &configurations {
        let steps = c.runs.iter().map(curves::RunCurves::env_steps).max().unwrap_or(0);
        println!("{}: up to {steps} env steps", c.label);
    }
    println!("-> {}", out.path.display());
    Ok(())
}
