//! Obtains libmujoco 3.17.0 so that plain `cargo build/test/run/bench` work on a fresh clone.
//!
//! mujoco-rs finds the library through `mujoco/pkgconfig/mujoco.pc` (wired up in
//! `.cargo/config.toml`), which points at `target/mujoco-3.17.0/lib`. This script fills that
//! directory, once, from one of (first match wins):
//!
//! 1. `PACT_MUJOCO_LIB_DIR`: a directory that already holds `libmujoco.so.3.17.0` (offline).
//! 2. `PACT_MUJOCO_WHEEL`: a path to the `mujoco==3.17.0` manylinux wheel (offline).
//! 3. the PyPI wheel, fetched with `python3 -m pip download` (the only place this machine kind
//!    can get a 3.17.0 build: GitHub release downloads are unreachable and Debian ships 2.2.2).
//!
//! The extracted library is checked against a pinned SHA-256 and moved into place atomically,
//! and the final binaries get an absolute rpath to it (cargo's own `LD_LIBRARY_PATH` does not
//! cover `target/mujoco-*`, and an `$ORIGIN` rpath breaks doctests).

use std::env;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const MUJOCO_VERSION: &str = "3.17.0";
const LIB_NAME: &str = "libmujoco.so.3.17.0";
/// SHA-256 of `mujoco/libmujoco.so.3.17.0` inside the manylinux_2_28 x86_64 wheel.
const LIB_SHA256: &str = "23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad";

fn main() {
    println!("cargo:rerun-if-changed=build.rs");
    compile_link_protocol();
    source_revision();
    println!("cargo:rerun-if-env-changed=PACT_MUJOCO_LIB_DIR");
    println!("cargo:rerun-if-env-changed=PACT_MUJOCO_WHEEL");

    let manifest_dir =
        PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let lib_dir = manifest_dir.join("target").join(format!("mujoco-{MUJOCO_VERSION}")).join("lib");
    let lib_path = lib_dir.join(LIB_NAME);
    println!("cargo:rerun-if-changed={}", lib_path.display());

    if !lib_path.exists()
        && let Err(message) = install(&lib_dir)
    {
        panic!(
            "\n\npact build: could not obtain libmujoco {MUJOCO_VERSION}: {message}\n\
             Offline fix: set PACT_MUJOCO_WHEEL=/path/to/mujoco-{MUJOCO_VERSION}-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl\n\
             or PACT_MUJOCO_LIB_DIR=/dir/containing/{LIB_NAME}, then rebuild.\n\n"
        );
    }
    let link_name = lib_dir.join("libmujoco.so");
    if !link_name.exists() {
        let _ = fs::remove_file(&link_name);
        std::os::unix::fs::symlink(LIB_NAME, &link_name)
            .unwrap_or_else(|e| panic!("pact build: cannot create {}: {e}", link_name.display()));
    }
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib_dir.display());
}

/// The gRPC protocol of `pact learner` / `pact actor`: parsed by protox (pure Rust), then
/// turned into prost messages and the tonic client and server by tonic-prost-build.
fn compile_link_protocol() {
    const PROTO: &str = "src/training/grpc/link.proto";
    println!("cargo:rerun-if-changed={PROTO}");
    let descriptors = protox::compile([PROTO], ["src/training/grpc"])
        .unwrap_or_else(|e| panic!("pact build: {PROTO}: {e}"));
    tonic_prost_build::configure()
        .compile_fds(descriptors)
        .unwrap_or_else(|e| panic!("pact build: generating the code of {PROTO}: {e}"));
}

/// The files the binary is built from: the revision says whether any differs from its commit.
const SOURCE_INPUTS: [&str; 6] =
    ["src", "configs", "assets", "Cargo.toml", "Cargo.lock", "build.rs"];

/// `PACT_SOURCE_REVISION`, which every run records: the git commit the build's sources are
/// (12 hex digits), with `+changes` where a tracked or new file among [`SOURCE_INPUTS`]
/// differs from it, or `unknown` outside a git checkout. The script runs again when those
/// inputs change or HEAD moves; only paths that exist are watched (a missing one would rerun
/// it on every build).
fn source_revision() {
    let git = |args: &[&str]| -> Option<String> {
        let out = Command::new("git").args(args).output().ok()?;
        out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    for input in SOURCE_INPUTS {
        println!("cargo:rerun-if-changed={input}");
    }
    let revision = match git(&["rev-parse", "--short=12", "HEAD"]) {
        Some(commit) if !commit.is_empty() => {
            for watched in ["HEAD", "packed-refs", "refs/heads"] {
                if let Some(path) = git(&["rev-parse", "--git-path", watched])
                    && Path::new(&path).exists()
                {
                    println!("cargo:rerun-if-changed={path}");
                }
            }
            // Without optional locks, status never writes the index under the user's git.
            let mut status = vec!["--no-optional-locks", "status", "--porcelain", "--"];
            status.extend(SOURCE_INPUTS);
            match git(&status) {
                Some(changes) if changes.is_empty() => commit,
                _ => format!("{commit}+changes"),
            }
        }
        _ => "unknown".to_string(),
    };
    println!("cargo:rustc-env=PACT_SOURCE_REVISION={revision}");
}

fn install(lib_dir: &Path) -> Result<(), String> {
    fs::create_dir_all(lib_dir).map_err(|e| format!("cannot create {}: {e}", lib_dir.display()))?;
    let staging = lib_dir.join(format!(".{LIB_NAME}.partial"));

    if let Ok(dir) = env::var("PACT_MUJOCO_LIB_DIR") {
        let source = Path::new(&dir).join(LIB_NAME);
        fs::copy(&source, &staging)
            .map_err(|e| format!("PACT_MUJOCO_LIB_DIR: cannot copy {}: {e}", source.display()))?;
    } else {
        let wheel = match env::var("PACT_MUJOCO_WHEEL") {
            Ok(path) => PathBuf::from(path),
            Err(_) => download_wheel()?,
        };
        extract_from_wheel(&wheel, &staging)?;
    }

    let digest = sha256(&staging)?;
    if digest != LIB_SHA256 {
        let _ = fs::remove_file(&staging);
        return Err(format!(
            "{LIB_NAME} has SHA-256 {digest}, expected {LIB_SHA256} (wrong or damaged file)"
        ));
    }
    fs::rename(&staging, lib_dir.join(LIB_NAME))
        .map_err(|e| format!("cannot move {LIB_NAME} into place: {e}"))
}

fn download_wheel() -> Result<PathBuf, String> {
    let out_dir =
        PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("mujoco-wheel");
    fs::create_dir_all(&out_dir)
        .map_err(|e| format!("cannot create {}: {e}", out_dir.display()))?;
    let output = Command::new("python3")
        .args(["-m", "pip", "download", "--no-deps", "--only-binary=:all:"])
        .args(["--platform", "manylinux_2_28_x86_64", "--python-version", "3.11"])
        .args(["--implementation", "cp", "--abi", "cp311", "--disable-pip-version-check"])
        .arg(format!("mujoco=={MUJOCO_VERSION}"))
        .arg("-d")
        .arg(&out_dir)
        .output()
        .map_err(|e| {
            format!("cannot run `python3 -m pip download` (is python3 with pip installed?): {e}")
        })?;
    if !output.status.success() {
        return Err(format!(
            "`python3 -m pip download mujoco=={MUJOCO_VERSION}` failed:\n{}",
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    fs::read_dir(&out_dir)
        .map_err(|e| e.to_string())?
        .filter_map(Result::ok)
        .map(|entry| entry.path())
        .find(|path| path.extension().is_some_and(|ext| ext == "whl"))
        .ok_or_else(|| format!("pip reported success but left no wheel in {}", out_dir.display()))
}

/// A wheel is a zip archive; python3 (already required for pip) reads it without extra crates.
fn extract_from_wheel(wheel: &Path, destination: &Path) -> Result<(), String> {
    let script = format!(
        "import sys, zipfile\n\
         with zipfile.ZipFile(sys.argv[1]) as z, open(sys.argv[2], 'wb') as out:\n    \
         out.write(z.read('mujoco/{LIB_NAME}'))\n"
    );
    run_python(&script, &[wheel.as_os_str(), destination.as_os_str()])
        .map(|_| ())
        .map_err(|e| format!("cannot extract mujoco/{LIB_NAME} from {}: {e}", wheel.display()))
}

fn sha256(path: &Path) -> Result<String, String> {
    let script =
        "import hashlib, sys\nprint(hashlib.sha256(open(sys.argv[1], 'rb').read()).hexdigest())\n";
    run_python(script, &[path.as_os_str()]).map(|out| out.trim().to_string())
}

fn run_python(script: &str, args: &[&std::ffi::OsStr]) -> Result<String, String> {
    let output = Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run python3: {e}"))?;
    if output.status.success() {
        Ok(String::from_utf8_lossy(&output.stdout).into_owned())
    } else {
        Err(String::from_utf8_lossy(&output.stderr).into_owned())
    }
}
