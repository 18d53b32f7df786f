//! The PyTorch eager side of the benches: a script under `benches/` run as a child process with
//! `python3` (or `$PACT_TORCH_PYTHON`, needing torch), here `sac_update_torch.py`, one
//! formulation of the identical SAC update at a time. `cargo bench --bench learner` compares the state learner
//! with it, `cargo bench --bench vision` the pixel learner (the same update over the cached
//! image features). A formulation that cannot run reports why; no figure is ever invented.

use std::process::Command;

/// One way of writing the update in PyTorch (`benches/sac_update_torch.py`'s options).
pub struct TorchFormulation {
    /// The bench line's name.
    pub name: &'static str,
    pub what: &'static str,
    pub args: &'static [&'static str],
    /// Intra-op threads (0: PyTorch's default, one per core).
    pub threads: usize,
    /// On a CUDA GPU (`--device cuda`): the baseline of burn's GPU backends, measured only when
    /// one of them is.
    pub gpu: bool,
}

/// The baselines: the straightforward one (separate critics, Adam's default loop), the fastest
/// eager formulation (a batched ensemble, fused or multi-tensor Adam), and the straightforward
/// one on one thread; on a GPU, the straightforward and the batched one.
pub const TORCH: [TorchFormulation; 6] = [
    TorchFormulation {
        name: "pytorch-cpu",
        what: "separate critics, default Adam",
        args: &["--formulation", "separate"],
        threads: 0,
        gpu: false,
    },
    TorchFormulation {
        name: "pytorch-batched",
        what: "baddbmm ensemble, fused Adam",
        args: &["--formulation", "batched", "--adam", "fused"],
        threads: 0,
        gpu: false,
    },
    TorchFormulation {
        name: "pytorch-foreach",
        what: "baddbmm ensemble, foreach Adam",
        args: &["--formulation", "batched", "--adam", "foreach"],
        threads: 0,
        gpu: false,
    },
    TorchFormulation {
        name: "pytorch-cpu-1t",
        what: "separate critics, 1 thread",
        args: &["--formulation", "separate"],
        threads: 1,
        gpu: false,
    },
    TorchFormulation {
        name: "pytorch-cuda",
        what: "separate critics, default Adam, CUDA",
        args: &["--formulation", "separate", "--device", "cuda"],
        threads: 0,
        gpu: true,
    },
    TorchFormulation {
        name: "pytorch-cuda-bat",
        what: "baddbmm ensemble, fused Adam, CUDA",
        args: &["--formulation", "batched", "--adam", "fused", "--device", "cuda"],
        threads: 0,
        gpu: true,
    },
];

/// PyTorch's updates/s for one formulation on states of `state_dim` values, timed over
/// `updates` updates after the script's warm-up.
pub fn torch_updates_per_s(
    formulation: &TorchFormulation,
    state_dim: usize,
    updates: usize,
) -> Result<f64, String> {
    let mut args = vec![
        "--state-dim".to_string(),
        state_dim.to_string(),
        "--updates".to_string(),
        updates.to_string(),
        "--threads".to_string(),
        formulation.threads.to_string(),
    ];
    args.extend(formulation.args.iter().map(|a| a.to_string()));
    run_torch_script("sac_update_torch.py", &args, "updates_per_s")
}

/// Runs `benches/<script>` with `python3` (or `$PACT_TORCH_PYTHON`) and `args`, and reads the
/// figure of its `<key> <value>` output line; any failure says what ran and why.
pub fn run_torch_script(script: &str, args: &[String], key: &str) -> Result<f64, String> {
    let python = std::env::var("PACT_TORCH_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = format!("{}/benches/{script}", env!("CARGO_MANIFEST_DIR"));
    let output = Command::new(&python)
        .arg(&script)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        return Err(format!("{python} {script} failed: {}", stderr.lines().last().unwrap_or("")));
    }
    stdout
        .lines()
        .find_map(|l| l.strip_prefix(key)?.strip_prefix(' ')?.trim().parse().ok())
        .ok_or_else(|| format!("no {key} line in: {stdout}"))
}

/// The strongest multi-threaded formulation on CPU or GPU among `medians` (one per formulation,
/// `None` where it was not measured): its name and updates/s. The 1-thread line is a
/// reference, not a rival.
pub fn strongest<'a>(
    formulations: &[&'a TorchFormulation],
    medians: &[Option<f64>],
    gpu: bool,
) -> Option<(&'a str, f64)> {
    formulations
        .iter()
        .zip(medians)
        .filter(|(f, _)| f.threads == 0 && f.gpu == gpu)
        .filter_map(|(f, m)| m.map(|v| (f.name, v)))
        .fold(None, |best, (name, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((name, v)),
        })
}
