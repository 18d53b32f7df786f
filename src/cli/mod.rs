//! From raw arguments to validated settings, then to the commands. The commands never see
//! clap; `main` only maps the error this returns to an exit code.

pub mod args;

use std::path::{Path, PathBuf};

use anyhow::Context;

use crate::camera::CameraName;
use crate::export::lerobot::{CameraExport, LeRobotOptions};
use crate::export::mp4::VideoCodec;
use crate::robot::Robot;
use crate::vision::ObservationMode;
pub use args::Args;
use args::{
    AlgoArg, BackendArg, CameraArg, CameraExportArg, ClassifierArgs, CommandArgs, ConfigArgs,
    ConfigCommandArgs, DeviceArg, EncoderArgs, ExportFormatArg, ObsArg, OperatorArg, PolicyArg,
    ProgressArgs, RobotArg, RunArgs, RuntimeArg, TrainArgs, VideoCodecArg,
};

use crate::commands::classifier::{ClassifierEvalSettings, ClassifierTrainSettings};
use crate::commands::demo::DemoSettings;
use crate::commands::encoder::EncoderPretrainSettings;
use crate::commands::eval::{EvalSettings, VideoOutput};
use crate::commands::inspect::InspectSettings;
use crate::commands::progress::{ProgressInspectSettings, ProgressTrainSettings};
use crate::commands::render::RenderSettings;
use crate::commands::report::ReportSettings;
use crate::commands::rollout::RolloutSettings;
use crate::commands::{self, Output, TrainSettings};
use crate::config::Config;
use crate::nn::device::Backend;
use crate::pact::Algo;
use crate::rollout::policy::ScriptedPolicy;
use crate::task::TaskName;
use crate::training::RuntimeMode;
use crate::training::grpc::client::ActorSettings;
use crate::training::grpc::{ServeSettings, Timing, TlsIdentity};
use crate::training::run_dir::fresh_path;
use crate::util::validate::repeated;

/// Exit code for a run stopped by Ctrl-C (128 + SIGINT), after its data was saved.
pub const EXIT_INTERRUPTED: u8 = 130;

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        CommandArgs::View(a) => view(a),
        CommandArgs::Render(a) => render(a),
        CommandArgs::Demo(a) => demo(a),
        CommandArgs::Rollout(a) => rollout(a),
        CommandArgs::Train(a) => train(a),
        CommandArgs::Learner(a) => learner(a),
        CommandArgs::Actor(a) => actor(a),
        CommandArgs::Eval(a) => eval(a),
        CommandArgs::Inspect(a) => commands::inspect::run(&InspectSettings {
            file: a.file,
            recover: a.recover,
            episode: a.episode,
        }),
        CommandArgs::Progress(ProgressArgs::Train(a)) => progress_train(a),
        CommandArgs::Encoder(EncoderArgs::Pretrain(a)) => encoder_pretrain(a),
        CommandArgs::Classifier(ClassifierArgs::Train(a)) => classifier_train(a),
        CommandArgs::Classifier(ClassifierArgs::Eval(a)) => classifier_eval(a),
        CommandArgs::Progress(ProgressArgs::Inspect(a)) => progress_inspect(a),
        CommandArgs::Teleop(a) => teleop(a),
        CommandArgs::Plot(a) => plot(a),
        CommandArgs::Export(a) => export(a),
        CommandArgs::Config(ConfigCommandArgs::Show(a)) => config_show(a),
        CommandArgs::Completions(a) => completions(a),
        CommandArgs::Report(a) => report(a),
    }
}

/// `pact view`: its arguments resolved into settings, then run.
fn view(view: args::ViewArgs) -> anyhow::Result<()> {
    if !view.speed.is_finite() || view.speed <= 0.0 {
        anyhow::bail!("--speed must be a positive number, not {}", view.speed);
    }
    let (config, source) = match (view.checkpoint, view.replay) {
        (Some(dir), _) => {
            let dir = checkpoint_dir(&dir);
            let mut config = checkpoint_config(&dir)?;
            if let Some(seed) = view.config.seed {
                config.seed = seed;
            }
            (
                config,
                commands::view::ViewSource::Checkpoint {
                    dir,
                    device: backend(view.backend).open()?,
                },
            )
        }
        // The replay reads its config from the recording.
        (None, Some(path)) => {
            (Config::default(), commands::view::ViewSource::Replay { path, episode: view.episode })
        }
        (None, None) => (
            resolve_config(&view.config)?,
            commands::view::ViewSource::Scripted(scripted_policy(view.policy)),
        ),
    };
    let supervised = match &source {
        commands::view::ViewSource::Checkpoint { .. } => view.operator,
        commands::view::ViewSource::Replay { .. } => false,
        commands::view::ViewSource::Scripted(_) => !view.no_operator,
    };
    commands::view::run(&commands::view::ViewSettings {
        config,
        source,
        supervised,
        episodes: view.episodes,
        speed: view.speed,
    })
}

/// `pact render`: its arguments resolved into settings, then run.
fn render(render: args::RenderArgs) -> anyhow::Result<()> {
    let config = resolve_config(&render.config)?;
    if render.size == 0 || render.every == 0 {
        anyhow::bail!("--size and --every must be at least 1");
    }
    let out = render
        .out
        .unwrap_or_else(|| fresh_path(Path::new("runs"), &format!("{}-frames", config.task), None));
    commands::render::run(&RenderSettings { config, size: render.size, every: render.every, out })
}

/// `pact demo`: its arguments resolved into settings, then run.
fn demo(demo: args::DemoArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&demo.run.config)?;
    if let Some(arg) = demo.run.robot {
        config.robot = robot(arg);
    }
    if let Some(obs) = demo.obs {
        config.vision.observations = observation_mode(obs);
    }
    if let Some(episodes) = demo.episodes {
        config.demo.episodes = episodes;
        config.demo.max_attempts = config.demo.max_attempts.max(episodes);
    }
    operator_choice(demo.operator, &demo.person, config.robot)?.apply(&mut config);
    config.validate("command line")?;
    let output = resolve_output(&demo.run, &config, "demos");
    commands::demo::run(&DemoSettings { config, output })
}

/// `pact rollout`: its arguments resolved into settings, then run.
fn rollout(rollout: args::RolloutArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&rollout.run.config)?;
    if let Some(arg) = rollout.run.robot {
        config.robot = robot(arg);
    }
    let output = resolve_output(&rollout.run, &config, "rollout");
    commands::rollout::run(&RolloutSettings {
        config,
        output,
        policy: scripted_policy(rollout.policy),
        episodes: rollout.episodes,
        supervised: !rollout.no_operator,
    })
}

/// `pact train`: its arguments resolved into settings, then run.
fn train(train: args::TrainCommandArgs) -> anyhow::Result<()> {
    let mode = match train.runtime.unwrap_or(RuntimeArg::Async) {
        RuntimeArg::Async => RuntimeMode::Async,
        RuntimeArg::Sync => RuntimeMode::Sync,
    };
    if train.train.person.view && !matches!(mode, RuntimeMode::Sync) {
        anyhow::bail!(
            "--view opens its window on the main thread, where only the sync runtime acts: add --runtime sync"
        );
    }
    if train.resume_if_exact && !matches!(mode, RuntimeMode::Sync) {
        anyhow::bail!(
            "--resume-if-exact goes on exactly only in the reproducible sync runtime: add --runtime sync"
        );
    }
    let mut settings = train_settings(train.train, mode, train.actors)?;
    if train.skip_if_finished
        && let Some(done) = crate::training::TrainReport::read_finished(&settings.run_dir)
    {
        return skip_finished(&settings, &done);
    }
    if train.resume_if_exact {
        resume_where_exact(&mut settings);
    }
    commands::train::run(&settings)
}

/// `pact train --resume-if-exact`: the run resumes from its run directory's checkpoint where
/// going on from there is the uninterrupted run (or from the one a stop's checkpoint replaced,
/// `checkpoint-exact/`), and otherwise starts as asked; either way it says so where the
/// directory holds a run.
fn resume_where_exact(settings: &mut TrainSettings) {
    use crate::training::run_dir::{CHECKPOINT_DIR, EXACT_CHECKPOINT_DIR};
    let dir = settings.run_dir.display();
    let config_toml = settings.config.to_toml();
    let mut why_not = None;
    for name in [CHECKPOINT_DIR, EXACT_CHECKPOINT_DIR] {
        let checkpoint = settings.run_dir.join(name);
        match crate::training::checkpoint::exact_resume_point(
            &checkpoint,
            &config_toml,
            settings.config.training.max_env_steps,
        ) {
            Ok(state) => {
                println!(
                    "{dir}: resuming from {name}/ at {} env steps, taken between episodes: the run goes on as if it had not stopped",
                    state.env_steps
                );
                settings.resume = Some(checkpoint);
                settings.replace_existing = false;
                return;
            }
            Err(why) => {
                why_not.get_or_insert(why);
            }
        }
    }
    if let Some(why) = why_not
        && settings.run_dir.exists()
    {
        println!("{dir}: not resumed: {why}");
    }
}

/// `pact train --skip-if-finished` on a directory that holds a finished run: the run asked
/// for, left as it is, or a clear refusal where it is another.
fn skip_finished(
    settings: &TrainSettings,
    done: &crate::training::TrainReport,
) -> anyhow::Result<()> {
    let config = &settings.config;
    let asked = (
        Some(config.task),
        Some(config.pact.algo.name().to_string()),
        Some(config.seed.to_string()),
    );
    let found = (done.task, done.algorithm.clone(), done.seed.clone());
    let dir = settings.run_dir.display();
    if found != asked || done.env_steps < config.training.max_env_steps {
        anyhow::bail!(
            "{dir} holds another finished run ({} {} seed {}, {} env steps), not {} {} seed {} at {} env steps; --skip-if-finished leaves it alone: choose another --run-dir, or --force to move it aside",
            found.0.map_or("?".into(), |t| t.to_string()),
            found.1.as_deref().unwrap_or("?"),
            found.2.as_deref().unwrap_or("?"),
            done.env_steps,
            config.task,
            config.pact.algo.name(),
            config.seed,
            config.training.max_env_steps,
        );
    }
    println!(
        "{dir} already holds this run, finished at {} env steps: nothing to do",
        done.env_steps
    );
    Ok(())
}

/// `pact learner`: its arguments resolved into settings, then run.
fn learner(learner: args::LearnerArgs) -> anyhow::Result<()> {
    let token = resolve_token(learner.token.as_deref(), learner.token_file.as_deref())?;
    let tls = match (learner.tls_cert, learner.tls_key) {
        (Some(cert_pem), Some(key_pem)) => Some(TlsIdentity { cert_pem, key_pem }),
        (None, None) => None,
        _ => anyhow::bail!("TLS needs both --tls-cert and --tls-key"),
    };
    let serve = ServeSettings { listen: learner.listen, token, tls, limits: Default::default() };
    commands::train::run(&train_settings(learner.train, RuntimeMode::Remote(serve), None)?)
}

/// `pact actor`: its arguments resolved into settings, then run.
fn actor(actor: args::ActorArgs) -> anyhow::Result<()> {
    let token = resolve_token(actor.token.as_deref(), actor.token_file.as_deref())?;
    let config = actor.config.as_deref().map(|path| Config::from_file(path, None)).transpose()?;
    if actor.spool_max_episodes == 0 {
        anyhow::bail!("--spool-max-episodes must be at least 1");
    }
    commands::actor::run(&ActorSettings {
        learner: actor.learner,
        token,
        tls_ca_pem: actor.tls_ca,
        tls_domain: actor.tls_domain,
        actor_id: actor.actor_id,
        robot: actor.robot.map(robot),
        reward_classifier: actor.reward_classifier,
        operator: operator_choice(
            actor.operator,
            &actor.person,
            actor.robot.map_or(Robot::Sim, robot),
        )?,
        config,
        spool_dir: actor.spool.unwrap_or_else(|| PathBuf::from("runs/actor-spool")),
        spool_max_episodes: actor.spool_max_episodes,
        timing: Timing::default(),
        device: backend(actor.backend).open()?,
    })
}

/// `pact eval`: its arguments resolved into settings, then run.
fn eval(eval: args::EvalArgs) -> anyhow::Result<()> {
    let checkpoint = checkpoint_dir(&eval.checkpoint);
    let mut config = checkpoint_config(&checkpoint)?;
    if let Some(seed) = eval.seed {
        config.seed = seed;
    }
    if let Some(arg) = eval.robot {
        config.robot = robot(arg);
    }
    if let Some(dir) = eval.reward_classifier {
        config.classifier.reward_model = Some(dir);
    }
    let person = eval.operator.map(|args::WatcherArg::Person| OperatorArg::Person);
    let choice = operator_choice(person, &eval.person, config.robot)?;
    // The checkpoint's operator trained it; here only --operator person brings a person in.
    let watcher = if person.is_some() {
        choice.apply(&mut config);
        // An evaluation runs one env, whatever the run trained with.
        config.training.actors = 1;
        crate::training::evaluation::Watcher::Person
    } else {
        crate::training::evaluation::Watcher::Nobody
    };
    config.validate("command line")?;
    commands::eval::run(&EvalSettings {
        config,
        checkpoint,
        episodes: eval.episodes,
        record: eval.record.map(|path| Output { path, overwrite: eval.force }),
        video: eval.video.map(|path| VideoOutput {
            output: Output { path, overwrite: eval.force },
            camera: match eval.video_camera {
                CameraArg::Wrist => CameraName::Wrist,
                CameraArg::Side => CameraName::Side,
            },
        }),
        watcher,
        device: backend(eval.backend).open()?,
    })
}

/// `pact progress train`: its arguments resolved into settings, then run.
fn progress_train(progress: args::ProgressTrainArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&progress.config)?;
    if let Some(obs) = progress.obs {
        config.vision.observations = observation_mode(obs);
    }
    if config.vision.observations == ObservationMode::Pixels && progress.demos.is_some() {
        anyhow::bail!(
            "--obs pixels records its demonstrations with the cameras; --demos files do not carry frames the model can read yet"
        );
    }
    let out = progress.out.unwrap_or_else(|| {
        fresh_path(Path::new("runs"), &format!("{}-progress", config.task), None)
    });
    commands::progress::train(&ProgressTrainSettings {
        config,
        demos: progress.demos,
        holdout: progress.holdout,
        out,
    })
}

/// `pact classifier train`: its arguments resolved into settings, then run.
fn classifier_train(train: args::ClassifierTrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&train.config)?;
    let out = train.out.unwrap_or_else(|| {
        fresh_path(Path::new("runs"), &format!("{}-classifier", config.task), None)
    });
    commands::classifier::train(&ClassifierTrainSettings {
        config,
        recordings: train.recordings,
        out,
        overwrite: train.force,
    })
}

/// `pact classifier eval`: its arguments resolved into settings, then run.
fn classifier_eval(eval: args::ClassifierEvalArgs) -> anyhow::Result<()> {
    // Without --config or --task, the episodes are recorded as the classifier's were.
    let saved = eval.model.join(commands::classifier::CONFIG_FILE);
    let mut config = if eval.config.file.is_none() && eval.config.task.is_none() && saved.is_file()
    {
        Config::from_file(&saved, None)?
    } else {
        resolve_config(&eval.config)?
    };
    if let Some(seed) = eval.config.seed {
        config.seed = seed;
    }
    let rollouts = config.classifier.rollouts;
    commands::classifier::eval(&ClassifierEvalSettings {
        config,
        model: eval.model,
        recordings: eval.recordings,
        episodes: eval.episodes,
        rollouts: eval.rollouts.unwrap_or(rollouts),
    })
}

/// `pact encoder pretrain`: its arguments resolved into settings, then run.
fn encoder_pretrain(pretrain: args::EncoderPretrainArgs) -> anyhow::Result<()> {
    let config = resolve_config(&pretrain.config)?;
    commands::encoder::pretrain(&EncoderPretrainSettings {
        config,
        out: pretrain.out,
        force: pretrain.force,
        device: backend(pretrain.backend).open()?,
    })
}

/// `pact progress inspect`: its arguments resolved into settings, then run.
fn progress_inspect(inspect: args::ProgressInspectArgs) -> anyhow::Result<()> {
    let out = inspect.out.unwrap_or_else(|| {
        let stem = inspect
            .file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "episode".into());
        let name = match inspect.episode {
            Some(n) => format!("{stem}-episode-{n}-progress.png"),
            None => format!("{stem}-progress.png"),
        };
        inspect.file.with_file_name(name)
    });
    commands::progress::inspect(&ProgressInspectSettings {
        file: inspect.file,
        model: progress_dir(&inspect.model),
        episode: inspect.episode,
        out: Output { path: out, overwrite: inspect.force },
        recover: inspect.recover,
    })
}

/// `pact teleop`: its arguments resolved into settings, then run.
fn teleop(teleop: args::TeleopArgs) -> anyhow::Result<()> {
    let mut config = resolve_config(&ConfigArgs {
        file: teleop.config.clone(),
        task: teleop.task.clone(),
        ..ConfigArgs::default()
    })?;
    config.robot = robot(teleop.robot);
    if let Some(arg) = teleop.device {
        config.intervention_device = device(arg);
    }
    config.validate("command line")?;
    if teleop.seconds.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        anyhow::bail!("--seconds must be positive");
    }
    if teleop.view && config.robot != crate::robot::Robot::Sim {
        anyhow::bail!(
            "--view shows the simulation; it cannot be combined with --robot {}",
            config.robot.name()
        );
    }
    commands::teleop::run(&commands::teleop::TeleopSettings {
        config,
        seconds: teleop.seconds,
        view: teleop.view,
    })
}

/// `pact plot`: its arguments resolved into settings, then run.
fn plot(plot: args::PlotArgs) -> anyhow::Result<()> {
    // One run named twice would be drawn as two seeds with a band between them.
    let same: Vec<PathBuf> =
        plot.runs.iter().map(|run| std::fs::canonicalize(run).unwrap_or(run.clone())).collect();
    if let Some(twice) = repeated(&same) {
        anyhow::bail!("{} is named twice: name each run once", twice.display());
    }
    let path = plot.out.unwrap_or_else(|| match plot.runs.as_slice() {
        [one] => one.join("curves.png"),
        _ => PathBuf::from("curves.png"),
    });
    commands::plot::run(&commands::plot::PlotSettings {
        runs: plot.runs,
        output: Output { path, overwrite: plot.force },
    })
}

/// `pact export`: its arguments resolved into settings, then run.
fn export(export: args::ExportArgs) -> anyhow::Result<()> {
    let out = export.out.unwrap_or_else(|| match export.file.is_dir() {
        // A run directory's dataset goes beside it.
        true => {
            let name = export.file.file_name().map(|n| n.to_string_lossy().into_owned());
            export.file.with_file_name(format!("{}-lerobot", name.as_deref().unwrap_or("run")))
        }
        false => export.file.with_extension(""),
    });
    if out == export.file {
        anyhow::bail!(
            "{} has no .mcap extension to drop: name the dataset folder with --out",
            export.file.display()
        );
    }
    let ExportFormatArg::Lerobot = export.format;
    let cameras = match export.cameras {
        CameraExportArg::Video => CameraExport::Video(match export.video_codec {
            VideoCodecArg::Av1 => VideoCodec::Av1,
            VideoCodecArg::H264 => VideoCodec::H264,
        }),
        CameraExportArg::Images => CameraExport::Images,
        CameraExportArg::None => CameraExport::Skip,
    };
    commands::export::run(&commands::export::ExportSettings {
        file: export.file,
        options: LeRobotOptions { out, overwrite: export.force, recover: export.recover, cameras },
    })
}

/// `pact config show`: its arguments resolved into settings, then run.
fn config_show(args: args::ConfigArgs) -> anyhow::Result<()> {
    let config = resolve_config(&args)?;
    let user = match &args.file {
        Some(path) => Some((
            path.display().to_string(),
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?,
        )),
        None => None,
    };
    print!(
        "{}",
        crate::config::annotated::annotated_toml(
            &config,
            user.as_ref().map(|(p, t)| (p.as_str(), t.as_str()))
        )
    );
    Ok(())
}

/// `pact completions`: its arguments resolved into settings, then run.
fn completions(args: args::CompletionsArgs) -> anyhow::Result<()> {
    use clap::CommandFactory;
    clap_complete::generate(args.shell, &mut Args::command(), "pact", &mut std::io::stdout());
    Ok(())
}

/// `pact report`: its arguments resolved into settings, then run.
fn report(report: args::ReportArgs) -> anyhow::Result<()> {
    if let Some(dir) = &report.collect {
        return commands::plan::collect(dir);
    }
    let resolve_tasks = |names: &[String], flag: &str| -> anyhow::Result<Vec<TaskName>> {
        let mut tasks = Vec::new();
        for name in names {
            // Resolved once here, so a bad task or config fails before any run starts.
            let base = resolve_config(&ConfigArgs {
                task: Some(name.clone()),
                file: report.config.clone(),
                seed: None,
            })?;
            if tasks.contains(&base.task) {
                anyhow::bail!("{flag} names {} twice", base.task);
            }
            tasks.push(base.task);
        }
        Ok(tasks)
    };
    let names: Vec<String> = if report.tasks.is_empty() {
        TaskName::ALL.iter().map(|t| t.to_string()).collect()
    } else {
        report.tasks.clone()
    };
    let tasks = resolve_tasks(&names, "--tasks")?;
    let ablation_tasks = resolve_tasks(&report.ablation_tasks, "--ablation-tasks")?;
    if report.algos.is_empty() {
        anyhow::bail!("--algos must name at least one");
    }
    if let Some(algo) = repeated(&report.algos) {
        anyhow::bail!(
            "--algos names {} twice: each (task, algorithm, seed) run has one directory",
            self::algo(*algo)
        );
    }
    let config_names_a_person = report.config.as_deref().is_some_and(|path| {
        Config::from_file(path, None)
            .is_ok_and(|c| c.operator.profile == crate::task::operator::OperatorProfile::Person)
    });
    if report.operator == Some(OperatorArg::Person) || config_names_a_person {
        anyhow::bail!(
            "a report's grid runs unattended, dozens of trainings: a person (--operator person, \
             operator.profile = \"person\") is for `pact demo`, `pact train` and `pact actor`"
        );
    }
    let seeds =
        report.seeds.unwrap_or(if report.quick { commands::report::QUICK_SEEDS } else { 10 });
    if seeds == 0 || report.steps == Some(0) || report.jobs == 0 {
        anyhow::bail!("--seeds, --steps and --jobs must be positive");
    }
    let settings = ReportSettings {
        tasks,
        config: report.config,
        algos: report.algos.into_iter().map(algo).collect(),
        ablation_tasks,
        seeds,
        steps: report.steps,
        quick: report.quick,
        observations: observation_mode(report.obs),
        operator: report.operator.map(operator_profile),
        sweep: report.sweep.as_deref().map(commands::sweep::Sweep::parse).transpose()?,
        jobs: report.jobs,
        out: report.plan.clone().unwrap_or(report.out),
    };
    match report.plan {
        Some(_) => commands::plan::write(&settings),
        None => {
            commands::plan::write_beside_local_grid(&settings);
            commands::report::run(&settings)
        }
    }
}

/// The validated settings of a training run (`pact train`, `pact learner`).
fn train_settings(
    mut train: TrainArgs,
    mode: RuntimeMode,
    actors: Option<usize>,
) -> anyhow::Result<TrainSettings> {
    // A run that never reached its first checkpoint has nothing to resume: it starts again in
    // its directory from the config it was started with (see `run_dir`'s invariants).
    let mut restarted = None;
    if let Some(dir) = train.resume.take_if(|dir| never_checkpointed(dir)) {
        tracing::warn!(
            "{} has no checkpoint yet (its first start ended before one): starting it again from its config.toml",
            dir.display()
        );
        restarted = Some(Config::from_file(&dir.join("config.toml"), None)?);
        train.run_dir = Some(dir);
    }
    let resume = train.resume.as_deref().map(checkpoint_dir);
    let mut config = match (&resume, restarted) {
        // A resumed run keeps its config, but may go on under a new seed.
        (Some(dir), _) => {
            let mut config = checkpoint_config(dir)?;
            if let Some(seed) = train.config.seed {
                config.seed = seed;
            }
            config
        }
        (None, Some(mut config)) => {
            if let Some(seed) = train.config.seed {
                config.seed = seed;
            }
            config
        }
        (None, None) => resolve_config(&train.config)?,
    };
    if let Some(obs) = train.obs {
        if resume.is_some() {
            anyhow::bail!(
                "--resume continues the checkpoint's observations ({}); --obs cannot change them",
                config.vision.observations
            );
        }
        config.vision.observations = observation_mode(obs);
    }
    if train.operator.is_some() && resume.is_some() {
        anyhow::bail!(
            "--resume continues with the checkpoint's operator; --operator cannot change it"
        );
    }
    if let Some(arg) = train.robot {
        config.robot = robot(arg);
    }
    if let Some(dir) = train.reward_classifier.take() {
        config.classifier.reward_model = Some(dir);
    }
    operator_choice(train.operator, &train.person, config.robot)?.apply(&mut config);
    // A fresh pixel run takes the task's pixel budget; a resumed one its checkpoint's.
    if let (None, ObservationMode::Pixels, Some(steps)) =
        (&resume, config.vision.observations, config.training.pixel_max_env_steps)
    {
        config.training.max_env_steps = steps;
    }
    if let Some(steps) = train.steps {
        config.training.max_env_steps = steps;
    }
    if let Some(actors) = actors {
        config.training.actors = actors;
    }
    if config.vision.observations == ObservationMode::Pixels && train.demos.is_some() {
        anyhow::bail!(
            "--obs pixels records its demonstrations with the cameras; --demos files do not carry frames the encoder can read yet"
        );
    }
    if resume.is_none() {
        config.pact.algo = algo(train.algo);
    } else if config.pact.algo != algo(train.algo) && train.algo != AlgoArg::Pact {
        anyhow::bail!(
            "--resume continues the checkpoint's algorithm ({}); --algo {} cannot change it",
            config.pact.algo,
            algo(train.algo)
        );
    }
    config.validate("command line")?;
    let run_dir = match (&train.run_dir, &resume) {
        (Some(dir), _) => dir.clone(),
        (None, Some(checkpoint)) => {
            checkpoint.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
        }
        (None, None) => fresh_path(Path::new("runs"), &format!("{}-train", config.task), None),
    };
    Ok(TrainSettings {
        config,
        run_dir,
        demos: train.demos,
        resume,
        replace_existing: train.force,
        progress_model: train.progress_model.map(|dir| progress_dir(&dir)),
        mode,
        device: backend(train.backend).open()?,
    })
}

/// The run's token: `--token`, else the first line of `--token-file`, else `PACT_TOKEN`.
fn resolve_token(token: Option<&str>, file: Option<&Path>) -> anyhow::Result<String> {
    let token = match (token, file) {
        (Some(token), _) => token.to_string(),
        (None, Some(path)) => crate::util::bounded::read_to_string(path, MAX_TOKEN_FILE_BYTES)
            .with_context(|| format!("reading the token from {}", path.display()))?
            .lines()
            .next()
            .unwrap_or_default()
            .trim()
            .to_string(),
        (None, None) => std::env::var("PACT_TOKEN").map_err(|_| anyhow::anyhow!("no token: pass --token, --token-file or set PACT_TOKEN (the learner admits only actors that present it)"))?,
    };
    if token.len() < 8 || !token.bytes().all(|b| b.is_ascii_graphic()) {
        anyhow::bail!("the token must be at least 8 printable ASCII characters without spaces");
    }
    crate::training::grpc::error::check_token(&token)?;
    Ok(token)
}

/// The largest token file read: its first line is the token, the rest may be a comment.
const MAX_TOKEN_FILE_BYTES: u64 = 64 << 10;

fn robot(arg: RobotArg) -> Robot {
    match arg {
        RobotArg::Sim => Robot::Sim,
        RobotArg::A1xEmulated => Robot::A1xEmulated,
        RobotArg::A1x => Robot::A1x,
    }
}

fn algo(arg: AlgoArg) -> Algo {
    match arg {
        AlgoArg::Pact => Algo::Pact,
        AlgoArg::HilSerl => Algo::HilSerl,
        AlgoArg::PactNoCorrection => Algo::PactNoCorrection,
        AlgoArg::PactNoPreference => Algo::PactNoPreference,
        AlgoArg::HilSerlBc => Algo::HilSerlBc,
    }
}

/// A run directory stands for its progress model.
fn progress_dir(path: &Path) -> PathBuf {
    let inner = path.join("progress");
    if inner.is_dir() { inner } else { path.to_path_buf() }
}

/// The config a run starts from: --config FILE over the defaults, or the task's embedded
/// config; then --task and --seed on top.
fn resolve_config(args: &ConfigArgs) -> anyhow::Result<Config> {
    let task: Option<TaskName> =
        args.task.as_deref().map(str::parse).transpose().map_err(anyhow::Error::msg)?;
    let mut config = match (&args.file, task) {
        (Some(path), task) => Config::from_file(path, task)?,
        (None, Some(task)) => Config::for_task(task)?,
        (None, None) => Config::for_task(TaskName::Insertion)?,
    };
    if let Some(task) = task {
        config.task = task;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    config.validate("command line").context("after applying command-line options")?;
    Ok(config)
}

fn resolve_output(run: &RunArgs, config: &Config, what: &str) -> Output {
    match &run.out {
        Some(path) => Output { path: path.clone(), overwrite: run.force },
        None => Output {
            path: fresh_path(Path::new("runs"), &format!("{}-{what}", config.task), Some("mcap")),
            overwrite: false,
        },
    }
}

fn scripted_policy(arg: PolicyArg) -> ScriptedPolicy {
    match arg {
        PolicyArg::Random => ScriptedPolicy::Random,
        PolicyArg::Biased => ScriptedPolicy::Biased,
    }
}

fn backend(arg: BackendArg) -> Backend {
    match arg {
        BackendArg::Flex => Backend::Flex,
        BackendArg::Ndarray => Backend::NdArray,
        BackendArg::Wgpu => Backend::Wgpu,
        BackendArg::Cuda => Backend::Cuda,
    }
}

/// A run directory whose first start ended before its first checkpoint.
fn never_checkpointed(dir: &Path) -> bool {
    dir.join("config.toml").is_file()
        && !crate::training::run_dir::has_checkpoint(dir)
        && !dir.join("state.json").is_file()
}

/// A run directory stands for its checkpoint.
fn checkpoint_dir(path: &Path) -> PathBuf {
    let inner = path.join(crate::training::run_dir::CHECKPOINT_DIR);
    if inner.is_dir() { inner } else { path.to_path_buf() }
}

/// The config a checkpoint was trained with.
fn checkpoint_config(checkpoint: &Path) -> anyhow::Result<Config> {
    let state = crate::training::checkpoint::read_state(checkpoint)?;
    Ok(Config::from_toml_str(&state.config_toml, &format!("{}/state.json", checkpoint.display()))?)
}

/// `--operator` and the person's options, checked together: the device options are for a
/// person (`--operator person`, or the real arm, where a person always operates).
fn operator_choice(
    operator: Option<OperatorArg>,
    person: &args::PersonArgs,
    robot: Robot,
) -> anyhow::Result<crate::world::person::OperatorChoice> {
    let is_person = operator == Some(OperatorArg::Person) || robot == Robot::A1x;
    let device_option = [
        (person.device.is_some(), "--device"),
        (person.device_events.is_some(), "--device-events"),
        (person.record_device_events.is_some(), "--record-device-events"),
        (person.view, "--view"),
    ]
    .into_iter()
    .find_map(|(given, name)| given.then_some(name));
    if let Some(name) = device_option
        && !is_person
    {
        anyhow::bail!("{name} is the person's: it needs --operator person (or --robot a1x)");
    }
    if let Some(path) = &person.record_device_events
        && path.exists()
    {
        anyhow::bail!(
            "--record-device-events {}: the file exists; recordings never overwrite",
            path.display()
        );
    }
    Ok(crate::world::person::OperatorChoice {
        profile: operator.map(operator_profile),
        device: person.device.map(device),
        device_events: person.device_events.clone(),
        record_device_events: person.record_device_events.clone(),
        view: person.view,
    })
}

fn device(arg: DeviceArg) -> crate::teleop::InterventionDevice {
    match arg {
        DeviceArg::Spacemouse => crate::teleop::InterventionDevice::Spacemouse,
        DeviceArg::Gamepad => crate::teleop::InterventionDevice::Gamepad,
        DeviceArg::Keyboard => crate::teleop::InterventionDevice::Keyboard,
    }
}

fn operator_profile(arg: OperatorArg) -> crate::task::operator::OperatorProfile {
    match arg {
        OperatorArg::Expert => crate::task::operator::OperatorProfile::Expert,
        OperatorArg::HumanLike => crate::task::operator::OperatorProfile::HumanLike,
        OperatorArg::Watcher => crate::task::operator::OperatorProfile::Watcher,
        OperatorArg::Person => crate::task::operator::OperatorProfile::Person,
    }
}

fn observation_mode(arg: ObsArg) -> ObservationMode {
    match arg {
        ObsArg::State => ObservationMode::State,
        ObsArg::Pixels => ObservationMode::Pixels,
    }
}
