//! Training runs on a tiny synthetic world: exact resume, NaN stop, run-folder safety,
//! damaged checkpoints, validation against ground truth.

mod common;

use std::path::{Path, PathBuf};

use burn::tensor::Device;
use monoba_core::ModelConfig;
use monoba_data::prepare::{prepare, PrepareConfig};
use monoba_data::sources::kitti_sequences;
use monoba_kitti::splits::SplitList;
use monoba_train::checkpoint::{Checkpoint, AVERAGE_FILE, MODEL_FILE};
use monoba_train::group::parameter_values;
use monoba_train::infer::DepthPredictor;
use monoba_train::log::{read, Record};
use monoba_train::trainer::{BudgetExtension, Faults, Run, RunLock, Silent};
use monoba_train::validation::EvalSet;
use monoba_train::{TrainConfig, TrainError};

/// A 2-drive world at 128x40, its test drive's lidar ground truth, and snippets at 48x16.
struct Fixture {
    _tmp: tempfile::TempDir,
    world: PathBuf,
    prepared: PathBuf,
    gt: PathBuf,
    root: PathBuf,
}

fn fixture() -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().to_path_buf();
    let world = root.join("world");
    monoba_testkit::tiny_world(&world);
    let gt = root.join("gt.npz");
    common::export_test_gt(&world, &gt);
    let prepared = root.join("prepared");
    prepare_at(&world, &prepared, 48, 16);
    Fixture {
        _tmp: tmp,
        world,
        prepared,
        gt,
        root,
    }
}

/// Snippets of `world` at `width x height` into `out`, its test drives excluded.
fn prepare_at(world: &Path, out: &Path, width: u32, height: u32) {
    let split = SplitList::read(&world.join("splits/test_files.txt")).unwrap();
    let config = PrepareConfig {
        width,
        height,
        excluded_drives: split.entries.iter().map(|e| e.drive.clone()).collect(),
        val_percent: 20,
        ..Default::default()
    };
    prepare(&kitti_sequences(world).unwrap(), &config, out, &|| {}).unwrap();
}

fn tiny_config() -> TrainConfig {
    let mut c = TrainConfig::new()
        .with_model(ModelConfig::new().at_size(16, 48).narrowed(8, 4))
        .with_batch_size(2);
    c.budget.max_steps = Some(6);
    c.checkpoints.every_steps = 2;
    c.checkpoints.keep = 10;
    c.validation.every_steps = 3;
    c.validation.snippets = 2;
    c
}

/// `tiny_config` with a budget of `steps`.
fn for_steps(steps: usize) -> TrainConfig {
    let mut c = tiny_config();
    c.budget.max_steps = Some(steps);
    c
}

fn device() -> Device {
    Device::flex().autodiff()
}

fn run(f: &Fixture, name: &str, config: &TrainConfig, resume: bool) -> Result<PathBuf, TrainError> {
    run_with_nan(f, name, config, resume, None)
}

fn run_with_nan(
    f: &Fixture,
    name: &str,
    config: &TrainConfig,
    resume: bool,
    inject_nan_at_step: Option<usize>,
) -> Result<PathBuf, TrainError> {
    let run = f.root.join(name);
    let eval = EvalSet::open(&f.world, &f.world.join("splits/test_files.txt"), &f.gt).unwrap();
    let started = if resume {
        let budget = BudgetExtension {
            max_steps: config.budget.max_steps,
            max_minutes: config.budget.max_minutes,
        };
        Run::resume(&f.prepared, &run, None, budget, Some(&eval), &device())?
    } else {
        Run::new(config, &f.prepared, &run, Some(&eval), &device())?
    };
    let faults = Faults {
        nan_at_step: inject_nan_at_step,
    };
    started.with_faults(faults).train(&mut Silent)?;
    Ok(run)
}

fn step_losses(run: &Path) -> Vec<(usize, f64)> {
    read(&run.join("log.jsonl"))
        .unwrap()
        .into_iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some((s.step, s.terms.total)),
            _ => None,
        })
        .collect()
}

/// Copies the run folder `from` to `to`, keeping only its first checkpoint (step 0).
fn copy_first_checkpoint(from: &Path, to: &Path) {
    std::fs::create_dir_all(to.join("checkpoints")).unwrap();
    std::fs::copy(from.join("config.json"), to.join("config.json")).unwrap();
    std::fs::copy(from.join("log.jsonl"), to.join("log.jsonl")).unwrap();
    let src = from.join("checkpoints/step-00000000");
    let dst = to.join("checkpoints/step-00000000");
    std::fs::create_dir_all(&dst).unwrap();
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
    }
    std::fs::write(to.join("checkpoints/latest"), "step-00000000\n").unwrap();
}

#[test]
fn a_resumed_run_continues_exactly_where_it_stopped() {
    let f = fixture();
    // A run stopped after 3 steps (between its checkpoints 2 and 4)...
    let stopped = run(&f, "stopped", &for_steps(3), false).unwrap();
    // ...and the same run from the same initial weights, done in one go.
    let straight = f.root.join("straight");
    copy_first_checkpoint(&stopped, &straight);
    run(&f, "straight", &tiny_config(), true).unwrap();
    let resumed = run(&f, "stopped", &tiny_config(), true).unwrap();
    assert_eq!(stopped, resumed);
    let a = Checkpoint::latest(&straight, true).unwrap().unwrap();
    let b = Checkpoint::latest(&resumed, true).unwrap().unwrap();
    assert_eq!(a.state.step, 6);
    assert_eq!(b.state.step, 6);
    assert_eq!(
        (a.state.epoch, a.state.step_in_epoch),
        (b.state.epoch, b.state.step_in_epoch)
    );
    let la = step_losses(&straight);
    let lb = step_losses(&resumed);
    assert_eq!(
        la.iter().map(|l| l.0).collect::<Vec<_>>(),
        (1..=6).collect::<Vec<_>>()
    );
    assert_eq!(
        lb.iter().map(|l| l.0).collect::<Vec<_>>(),
        (1..=6).collect::<Vec<_>>(),
        "the resumed log holds every step once"
    );
    for ((s, x), (_, y)) in la.iter().zip(&lb) {
        assert_eq!(x, y, "loss of step {s}: straight {x} vs resumed {y}");
    }
    // Weights compared through what they compute (the files differ in parameter ids, which
    // are drawn per process): the depth of the evaluation frames, bit for bit.
    let eval = EvalSet::open(&f.world, &f.world.join("splits/test_files.txt"), &f.gt).unwrap();
    let depth = |c: &Checkpoint| {
        DepthPredictor::from_checkpoint(c, &Device::flex())
            .unwrap()
            .inverse_depth(&eval.images, 4)
    };
    let (da, db) = (depth(&a), depth(&b));
    assert_eq!(da.len(), eval.len());
    for (x, y) in da.iter().zip(&db) {
        assert_eq!(
            x.data, y.data,
            "depth after 6 steps differs between the runs"
        );
    }
    // ...and a checkpoint of another step does differ (the comparison can fail).
    let earlier = Checkpoint::read(&straight.join("checkpoints/step-00000004"), false).unwrap();
    assert_ne!(depth(&earlier)[0].data, da[0].data);
    assert!(straight.join("curves.png").is_file());
    assert!(stopped.join("samples/step-00000000.png").is_file());
}

#[test]
fn a_run_that_averages_its_weights_resumes_exactly_and_predicts_with_the_average() {
    let f = fixture();
    let averaged = |steps| {
        let mut c = for_steps(steps);
        c.schedule.weight_average_decay = Some(0.5);
        c
    };
    let stopped = run(&f, "avg-stopped", &averaged(3), false).unwrap();
    let straight = f.root.join("avg-straight");
    copy_first_checkpoint(&stopped, &straight);
    run(&f, "avg-straight", &averaged(6), true).unwrap();
    let resumed = run(&f, "avg-stopped", &averaged(6), true).unwrap();
    let dev = Device::flex();
    let first = Checkpoint::read(&straight.join("checkpoints/step-00000000"), false).unwrap();
    assert_eq!(
        parameter_values(&first.average(&dev).unwrap().expect("an average is kept")),
        parameter_values(&first.model(&dev).unwrap()),
        "before the first step the average is the initial weights"
    );
    let eval = EvalSet::open(&f.world, &f.world.join("splits/test_files.txt"), &f.gt).unwrap();
    let (a, b) = (
        Checkpoint::latest(&straight, false).unwrap().unwrap(),
        Checkpoint::latest(&resumed, false).unwrap().unwrap(),
    );
    assert_eq!((a.state.step, b.state.step), (6, 6));
    let predicted = |c: &Checkpoint| {
        DepthPredictor::from_checkpoint(c, &dev)
            .unwrap()
            .inverse_depth(&eval.images, 4)
    };
    let (da, db) = (predicted(&a), predicted(&b));
    for (x, y) in da.iter().zip(&db) {
        assert_eq!(x.data, y.data, "the average differs between the runs");
    }
    // Prediction uses the average, not the last step's weights.
    let last = DepthPredictor::new(&a.model(&dev).unwrap().depth, a.config.model.clone())
        .inverse_depth(&eval.images, 4);
    assert_ne!(last[0].data, da[0].data);
    // Validation too: the last validations' metrics are equal, and they are the average's.
    let last_metrics = |run: &Path| {
        read(&run.join("log.jsonl"))
            .unwrap()
            .into_iter()
            .filter_map(|r| match r {
                Record::Validation(v) => Some((v.step, v.metrics.expect("evaluated"))),
                _ => None,
            })
            .next_back()
            .unwrap()
    };
    let (ma, mb) = (last_metrics(&straight), last_metrics(&resumed));
    assert_eq!(ma.0, 6);
    assert_eq!(format!("{ma:?}"), format!("{mb:?}"));
    let of_average = eval
        .evaluate(&DepthPredictor::from_checkpoint(&a, &dev).unwrap())
        .unwrap();
    // The log's metrics went through JSON, whose parser may land an ULP off the printed value.
    let (fresh, logged) = (of_average.mean, ma.1);
    for (x, y) in [
        (fresh.abs_rel, logged.abs_rel),
        (fresh.sq_rel, logged.sq_rel),
        (fresh.rmse, logged.rmse),
        (fresh.rmse_log, logged.rmse_log),
        (fresh.a1, logged.a1),
        (fresh.a2, logged.a2),
        (fresh.a3, logged.a3),
    ] {
        assert!((x - y).abs() <= 1e-12 * x.abs(), "{fresh:?} vs {logged:?}");
    }
    // A damaged or missing average is reported, naming its file, never replaced by the model.
    let average = a.dir.join(AVERAGE_FILE);
    let mut bytes = std::fs::read(&average).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&average, &bytes).unwrap();
    let err = Checkpoint::read(&a.dir, false)
        .err()
        .expect("damage detected")
        .to_string();
    assert!(
        err.contains("damaged") && err.contains(AVERAGE_FILE),
        "{err}"
    );
    std::fs::remove_file(&average).unwrap();
    let err = Checkpoint::read(&a.dir, false)
        .err()
        .expect("a missing average")
        .to_string();
    assert!(err.contains(AVERAGE_FILE), "{err}");
}

#[test]
fn validation_reports_eigen_metrics_against_the_ground_truth() {
    let f = fixture();
    let r = run(&f, "val", &for_steps(1), false).unwrap();
    let vals: Vec<_> = read(&r.join("log.jsonl"))
        .unwrap()
        .into_iter()
        .filter_map(|r| match r {
            Record::Validation(v) => Some(v),
            _ => None,
        })
        .collect();
    assert_eq!(vals.iter().map(|v| v.step).collect::<Vec<_>>(), vec![0, 1]);
    let m = vals[0].metrics.expect("ground truth given");
    // An untrained network predicts a nearly constant depth: far from the truth, but the
    // median scaling keeps abs_rel below 1.
    assert!(m.abs_rel > 0.1 && m.abs_rel < 1.0, "abs_rel {}", m.abs_rel);
    assert!(vals[0].images > 0 && vals[0].val_loss.is_some());
}

#[test]
fn a_non_finite_loss_stops_the_run_and_keeps_the_last_checkpoint() {
    let f = fixture();
    // The loss of step 2 is made NaN by the trainer's fault-injection hook (a genuinely
    // diverging run takes far longer than a test).
    let mut config = tiny_config();
    config.checkpoints.every_steps = 1;
    let err = run_with_nan(&f, "nan", &config, false, Some(2)).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, TrainError::NonFinite { step: 2, .. }),
        "{text}"
    );
    assert!(
        text.contains("step-00000001"),
        "names the kept checkpoint: {text}"
    );
    let kept = Checkpoint::latest(&f.root.join("nan"), true)
        .unwrap()
        .unwrap();
    assert_eq!(kept.state.step, 1);
    kept.model(&device()).unwrap();
    // Degenerate intrinsics are refused before training, naming the file.
    for seq in std::fs::read_dir(&f.prepared).unwrap() {
        let p = seq.unwrap().path().join("intrinsics.txt");
        if p.is_file() {
            std::fs::write(&p, "1e-30 0 24 0 1e-30 8 0 0 1\n").unwrap();
        }
    }
    let bad = run(&f, "singular", &tiny_config(), false)
        .unwrap_err()
        .to_string();
    assert!(
        bad.contains("intrinsics.txt") && bad.contains("implausible"),
        "{bad}"
    );
}

#[test]
fn a_run_folder_is_never_overwritten_and_resume_needs_a_checkpoint() {
    let f = fixture();
    let none = run(&f, "fresh", &tiny_config(), true)
        .unwrap_err()
        .to_string();
    assert!(none.contains("holds no checkpoint"), "{none}");
    run(&f, "once", &for_steps(1), false).unwrap();
    let again = run(&f, "once", &for_steps(1), false)
        .unwrap_err()
        .to_string();
    assert!(again.contains("--resume"), "{again}");
    // A wrong training size is named with both sizes.
    let wrong = TrainConfig::new().with_model(ModelConfig::new().at_size(32, 96));
    let e = run(&f, "wrong", &wrong, false).unwrap_err().to_string();
    assert!(e.contains("48x16") && e.contains("96x32"), "{e}");
}

#[test]
fn a_damaged_checkpoint_is_reported_not_loaded() {
    let f = fixture();
    let r = run(&f, "damage", &for_steps(2), false).unwrap();
    let ckpt = Checkpoint::latest(&r, true).unwrap().unwrap();
    let model = ckpt.dir.join(MODEL_FILE);
    let mut bytes = std::fs::read(&model).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&model, &bytes).unwrap();
    let err = Checkpoint::read(&ckpt.dir, false)
        .err()
        .expect("damage detected")
        .to_string();
    assert!(err.contains("damaged") && err.contains(MODEL_FILE), "{err}");
    // Something that is not a checkpoint is named as such, not as a missing state.json.
    let image = f.root.join("photo.png");
    std::fs::write(&image, b"\x89PNG").unwrap();
    for (path, says) in [
        (image.clone(), "a file that is not a checkpoint's model.bpk"),
        (f.root.join("nowhere"), "does not exist"),
    ] {
        let err = Checkpoint::resolve(&path, false)
            .err()
            .expect("refused")
            .to_string();
        assert!(err.contains(says) && !err.contains("state.json"), "{err}");
    }
}

#[test]
fn a_damaged_latest_checkpoint_names_the_intact_one_and_resume_from_it_keeps_everything() {
    struct Messages(Vec<String>);
    impl monoba_train::trainer::Observer for Messages {
        fn on_message(&mut self, text: &str) {
            self.0.push(text.to_string());
        }
    }
    let f = fixture();
    // Checkpoints at steps 0, 2 and 4; the latest one's weights damaged on disk.
    let r = run(&f, "fallback", &for_steps(4), false).unwrap();
    let latest = Checkpoint::latest(&r, true).unwrap().unwrap().dir;
    let model = latest.join(MODEL_FILE);
    let mut bytes = std::fs::read(&model).unwrap();
    bytes.truncate(bytes.len() / 2);
    std::fs::write(&model, &bytes).unwrap();
    // The log's middle damaged too: the resume keeps its readable prefix and says so.
    let log = r.join("log.jsonl");
    let text = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let damaged = format!(
        "{}\n{}\n\u{0}garbage\n{}\n",
        lines[0],
        lines[1],
        lines[2..].join("\n")
    );
    std::fs::write(&log, damaged).unwrap();
    let budget = BudgetExtension {
        max_steps: Some(6),
        max_minutes: None,
    };
    let resume = |from: Option<&Path>| {
        Run::resume(&f.prepared, &r, from, budget, None, &device()).map(|run| {
            let mut m = Messages(vec![]);
            run.train(&mut m).map(|_| m.0)
        })
    };
    let err = resume(None).expect_err("refused").to_string();
    let intact = r.join("checkpoints").join("step-00000002");
    assert!(
        err.contains("step-00000004")
            && err.contains("damaged")
            && err.contains(&format!("--resume-from {}", intact.display())),
        "{err}"
    );
    assert!(latest.is_dir(), "nothing was moved by the refusal");
    // Not a checkpoint of this run: refused, naming what it takes.
    let err = resume(Some(&f.prepared)).expect_err("refused").to_string();
    assert!(
        err.contains("--resume-from takes a checkpoint folder"),
        "{err}"
    );
    // From the intact one: the damaged one is set aside, not deleted; the run continues to 6.
    let messages = resume(Some(&intact)).unwrap().unwrap();
    let said = messages.join("\n");
    assert!(
        said.contains("resuming from") && said.contains("set-aside-step-00000004"),
        "{said}"
    );
    assert!(said.contains("line 3 is not a log record"), "{said}");
    assert!(r
        .join("checkpoints/set-aside-step-00000004")
        .join(MODEL_FILE)
        .is_file());
    let aside = std::fs::read(r.join("log.jsonl.damaged")).unwrap();
    assert!(aside.starts_with(b"\0garbage"), "the damaged tail is kept");
    let now = Checkpoint::latest(&r, true).unwrap().unwrap();
    assert_eq!(now.state.step, 6);
    let steps: Vec<usize> = step_losses(&r).iter().map(|(s, _)| *s).collect();
    assert_eq!(steps.last(), Some(&6), "{steps:?}");
}

#[test]
fn broken_inputs_are_named_before_training() {
    let f = fixture();
    // A missing frame of the snippet list.
    let seq = std::fs::read_dir(&f.prepared)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.join("intrinsics.txt").is_file())
        .unwrap();
    let frame = std::fs::read_dir(&seq)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .unwrap();
    let kept = std::fs::read(&frame).unwrap();
    std::fs::remove_file(&frame).unwrap();
    let e = run(&f, "missing-frame", &tiny_config(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing"), "{e}");
    std::fs::write(&frame, kept).unwrap();
    // A size in prepare.json that does not fit is named, not truncated.
    let marker = f.prepared.join("prepare.json");
    let kept = std::fs::read_to_string(&marker).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&kept).unwrap();
    v["width"] = serde_json::json!(1u64 << 33);
    std::fs::write(&marker, v.to_string()).unwrap();
    let e = run(&f, "huge-width", &tiny_config(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("`width` = 8589934592 is not a size"), "{e}");
    std::fs::write(&marker, kept).unwrap();
    // A folder that is not a `monoba prepare` output.
    std::fs::remove_file(f.prepared.join("prepare.json")).unwrap();
    let e = run(&f, "no-marker", &tiny_config(), false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("prepare.json"), "{e}");
    // Ground truth that does not match the evaluation split.
    let short = f.root.join("short_split.txt");
    let first = std::fs::read_to_string(f.world.join("splits/test_files.txt")).unwrap();
    std::fs::write(&short, first.lines().next().unwrap()).unwrap();
    let e = EvalSet::open(&f.world, &short, &f.gt)
        .err()
        .expect("count mismatch")
        .to_string();
    assert!(e.contains("gt.npz") && e.contains("short_split.txt"), "{e}");
}

#[test]
fn data_at_twice_the_network_size_becomes_the_loss_images_and_other_sizes_are_refused() {
    struct Messages(Vec<String>);
    impl monoba_train::trainer::Observer for Messages {
        fn on_message(&mut self, text: &str) {
            self.0.push(text.to_string());
        }
    }
    let f = fixture();
    // The same world prepared at 96x32, twice the tiny network's 48x16.
    let prepared = f.root.join("prepared96");
    prepare_at(&f.world, &prepared, 96, 32);
    let at = |width: usize, height: usize| {
        let mut c = for_steps(2);
        c.validation.snippets = 0;
        c.model = c.model.at_size(height, width);
        c
    };
    let train_at = |name: &str, config: &TrainConfig, messages: &mut Messages| {
        Run::new(config, &prepared, &f.root.join(name), None, &device())
            .and_then(|run| run.train(messages))
    };
    let mut messages = Messages(vec![]);
    train_at("half", &at(48, 16), &mut messages).unwrap();
    assert!(
        messages
            .0
            .iter()
            .any(|m| m.contains("96x32") && m.contains("2x2 means at 48x16")),
        "{:?}",
        messages.0
    );
    let steps = step_losses(&f.root.join("half"));
    assert_eq!(steps.len(), 2);
    assert!(
        steps.iter().all(|(_, l)| l.is_finite() && *l > 0.0),
        "{steps:?}"
    );
    // Neither the data's size nor half of it: refused, naming both sizes and the folder.
    let e = train_at("third", &at(64, 16), &mut Messages(vec![]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("96x32") && e.contains("64x16") && e.contains("prepared96"),
        "{e}"
    );
    // The right size but another snippet length: the message names the setting that fits.
    let mut five = at(96, 32);
    five.model.input.snippet_frames = 5;
    let e = train_at("five", &five, &mut Messages(vec![]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("prepared96")
            && e.contains("3-frame snippets")
            && e.contains("--set model.input.snippet_frames=3")
            && e.contains("--snippet-frames 5"),
        "{e}"
    );
}

#[test]
fn a_second_writer_of_a_run_folder_is_refused_naming_the_first() {
    let f = fixture();
    let dir = f.root.join("locked");
    std::fs::create_dir_all(&dir).unwrap();
    // Another process's lock, as the kernel sees it: a second open file description.
    let held = RunLock::take(&dir).unwrap();
    let err = Run::new(&for_steps(1), &f.prepared, &dir, None, &device())
        .err()
        .expect("refused while locked")
        .to_string();
    let pid = std::process::id().to_string();
    assert!(
        err.contains(&pid) && err.contains("train.lock"),
        "names the holder: {err}"
    );
    assert!(!dir.join("checkpoints").exists(), "nothing was written");
    // Resuming is refused alike; once the holder is gone the folder is free.
    drop(held);
    run(&f, "locked", &for_steps(1), false).unwrap();
    let held = RunLock::take(&dir).unwrap();
    let budget = BudgetExtension {
        max_steps: Some(2),
        max_minutes: None,
    };
    let err = Run::resume(&f.prepared, &dir, None, budget, None, &device())
        .err()
        .expect("refused while locked")
        .to_string();
    assert!(err.contains(&pid), "{err}");
    drop(held);
}

#[test]
fn a_new_run_starts_from_another_runs_weights_with_a_fresh_optimiser() {
    let f = fixture();
    let pretrained = run(&f, "pretrain", &for_steps(2), false).unwrap();
    let weights = Checkpoint::resolve(&pretrained, false).unwrap();
    assert_eq!(weights.state.step, 2);
    let config = for_steps(2);
    let image = image::RgbImage::from_fn(48, 16, |x, y| {
        image::Rgb([(x * 5) as u8, (y * 13) as u8, ((x + y) * 3) as u8])
    });
    let depth_of =
        |predictor: DepthPredictor| predictor.inverse_depth(std::slice::from_ref(&image), 1);
    let expected = depth_of(DepthPredictor::from_checkpoint(&weights, &device()).unwrap());
    let tuned = Run::new_initialised(
        &config,
        &f.prepared,
        &f.root.join("finetune"),
        None,
        &device(),
        &weights,
    )
    .unwrap();
    assert_eq!(tuned.steps(), 0, "the step count starts afresh");
    let got = depth_of(DepthPredictor::new(
        &tuned.model().depth,
        config.model.clone(),
    ));
    assert_eq!(got, expected, "the pretrained networks, unchanged");
    tuned.train(&mut Silent).unwrap();
    let fresh = Run::new(&config, &f.prepared, &f.root.join("fresh"), None, &device()).unwrap();
    let fresh_depth = depth_of(DepthPredictor::new(
        &fresh.model().depth,
        config.model.clone(),
    ));
    assert_ne!(fresh_depth, expected, "a fresh run starts elsewhere");
    // Other networks cannot take the weights: the error names what differs.
    let mut wider = for_steps(2);
    wider.model = ModelConfig::new().at_size(16, 48).narrowed(4, 4);
    let err = Run::new_initialised(
        &wider,
        &f.prepared,
        &f.root.join("wider"),
        None,
        &device(),
        &weights,
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(
        err.contains("networks differ") && err.contains("model."),
        "{err}"
    );
}
