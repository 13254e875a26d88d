//! `monoba train --nodes N`: processes on 127.0.0.1 train the steps one process trains, and
//! a rank that dies stops the group with a clear error; `--resume` restarts it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use burn::tensor::Device;
use monoba_train::checkpoint::Checkpoint;
use monoba_train::group::{loopback_port, parameter_values};
use monoba_train::log::{read, Record};

mod common;
use common::{latest_step, monoba, ok, s, tiny_world};

/// A tiny world's snippets (see [`tiny_world`]).
fn prepared(root: &Path) -> PathBuf {
    tiny_world(root).1
}

/// `monoba train` of a 3-snippet global batch, as rank `rank` of `nodes` when `nodes > 1`.
fn train(prepared: &Path, run: &Path, steps: &str, group: Option<(usize, usize, u16)>) -> Command {
    let mut args = vec![
        "train",
        "--data",
        s(prepared),
        "--run",
        s(run),
        "--width",
        "48",
        "--height",
        "16",
        "--channel-divisor",
        "8",
        "--batch-size",
        "3",
        "--max-steps",
        steps,
        "--checkpoint-every",
        "2",
        "--validate-every",
        "1000",
        "--step-threads",
        "1",
        "--augment",
        "true",
    ];
    let flags;
    if let Some((nodes, rank, port)) = group {
        flags = [
            nodes.to_string(),
            rank.to_string(),
            format!("127.0.0.1:{port}"),
        ];
        args.extend([
            "--nodes",
            &flags[0],
            "--node-rank",
            &flags[1],
            "--coordinator",
            &flags[2],
            "--group-timeout-s",
            "60",
        ]);
    }
    monoba(&args)
}

/// Starts every rank of a group; rank 0 first in the list.
fn start_group(prepared: &Path, run: &Path, steps: &str, nodes: usize, resume: bool) -> Vec<Child> {
    let port = loopback_port().unwrap();
    (0..nodes)
        .map(|rank| {
            let mut c = train(prepared, run, steps, Some((nodes, rank, port)));
            if resume {
                c.arg("--resume");
            }
            c.stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect()
}

fn weights(run: &Path) -> Vec<Vec<f32>> {
    let c = Checkpoint::latest(run, true).unwrap().unwrap();
    parameter_values(&c.model(&Device::flex()).unwrap())
}

/// The largest over tensors of `‖a − b‖ / ‖b‖`.
fn relative_difference(a: &[Vec<f32>], b: &[Vec<f32>]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d: f64 = x
                .iter()
                .zip(y)
                .map(|(p, q)| (*p as f64 - *q as f64).powi(2))
                .sum();
            let n: f64 = y.iter().map(|q| (*q as f64).powi(2)).sum();
            (d / n.max(1e-30)).sqrt()
        })
        .fold(0.0, f64::max)
}

fn losses(run: &Path) -> Vec<(usize, f64)> {
    read(&run.join("log.jsonl"))
        .unwrap()
        .into_iter()
        .filter_map(|r| match r {
            Record::Step(s) => Some((s.step, s.terms.total)),
            _ => None,
        })
        .collect()
}

#[test]
fn two_and_three_processes_train_the_weights_one_process_trains() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared(tmp.path());
    let single = tmp.path().join("single");
    ok(train(&prepared, &single, "20", None));
    let (w1, l1) = (weights(&single), losses(&single));
    let one_step = tmp.path().join("one-step");
    ok(train(&prepared, &one_step, "1", None));
    let start = weights(&one_step);
    for nodes in [2, 3] {
        let run = tmp.path().join(format!("nodes{nodes}"));
        let outputs: Vec<_> = start_group(&prepared, &run, "20", nodes, false)
            .into_iter()
            .map(|c| c.wait_with_output().unwrap())
            .collect();
        for (rank, o) in outputs.iter().enumerate() {
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "{nodes} processes, rank {rank}: {err}");
        }
        let out0 = String::from_utf8_lossy(&outputs[0].stdout);
        assert!(out0.contains("trained 20 steps"), "{out0}");
        assert!(out0.contains("communication:"), "{out0}");
        let w = weights(&run);
        let differ = relative_difference(&w, &w1);
        let moved = relative_difference(&w1, &start);
        println!("{nodes} processes: weights differ by {differ:.2e} (relative), moved {moved:.2e}");
        assert!(differ <= 1e-5, "{nodes} processes: {differ:e}");
        assert!(moved > 1e-3, "training did not move the weights: {moved:e}");
        let l = losses(&run);
        assert_eq!(
            l.iter().map(|x| x.0).collect::<Vec<_>>(),
            (1..=20).collect::<Vec<_>>()
        );
        for ((_, a), (_, b)) in l.iter().zip(&l1) {
            assert!(
                (a - b).abs() <= 1e-4 * b.abs(),
                "{nodes} processes: loss {a} vs {b}"
            );
        }
        // Rank 0 alone writes: one log, checkpoints of every second step.
        assert!(Checkpoint::latest(&run, true).unwrap().unwrap().state.step == 20);
    }
}

#[test]
fn a_killed_rank_stops_the_group_with_a_clear_error_and_resume_restarts_it() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared(tmp.path());
    let run = tmp.path().join("run");
    let mut group = start_group(&prepared, &run, "100000", 3, false);
    let t0 = Instant::now();
    while latest_step(&run) < 4 {
        assert!(t0.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(5));
    }
    group[1].kill().unwrap();
    group[1].wait().unwrap();
    let killed = Instant::now();
    for rank in [0, 2] {
        let child = &mut group[rank];
        let status = loop {
            if let Some(status) = child.try_wait().unwrap() {
                break status;
            }
            assert!(
                killed.elapsed() < Duration::from_secs(30),
                "rank {rank} still runs after its peer died"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        assert!(!status.success(), "rank {rank} succeeded");
    }
    println!(
        "the other ranks stopped {:?} after the kill",
        killed.elapsed()
    );
    for rank in [0, 2] {
        let o = std::mem::replace(&mut group[rank], Command::new("true").spawn().unwrap())
            .wait_with_output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("left the group"), "rank {rank}: {err}");
        assert!(err.contains("--resume"), "rank {rank}: {err}");
    }
    // The group restarts from the last checkpoint and trains to a fixed budget.
    let target = latest_step(&run) + 3;
    let outputs: Vec<_> = start_group(&prepared, &run, &target.to_string(), 3, true)
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect();
    for (rank, o) in outputs.iter().enumerate() {
        assert!(
            o.status.success(),
            "rank {rank}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let steps: Vec<usize> = losses(&run).into_iter().map(|x| x.0).collect();
    assert_eq!(steps, (1..=target).collect::<Vec<_>>());
}

#[test]
fn a_group_flag_without_the_rest_is_refused_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let run = tmp.path().join("run");
    let out = monoba(&[
        "train",
        "--data",
        s(tmp.path()),
        "--run",
        s(&run),
        "--nodes",
        "2",
    ])
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--coordinator"), "{err}");
}

#[test]
fn ranks_with_different_configs_are_refused_naming_the_rank() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared(tmp.path());
    let run = tmp.path().join("run");
    let port = loopback_port().unwrap();
    let spawn = |rank: usize, seed: &str| {
        let mut c = train(&prepared, &run, "5", Some((2, rank, port)));
        c.args(["--seed", seed]);
        c.stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let (lead, other) = (spawn(0, "1"), spawn(1, "2"));
    let lead = lead.wait_with_output().unwrap();
    let other = other.wait_with_output().unwrap();
    assert!(!lead.status.success() && !other.status.success());
    for o in [&lead, &other] {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("rank 1's config differs from rank 0's"),
            "{err}"
        );
    }
    // Nothing was trained: rank 0 wrote no checkpoint, not even the starting one.
    let written = monoba_train::checkpoint::list(&run).unwrap_or_default();
    assert!(written.is_empty(), "{written:?}");
}

#[test]
fn a_time_budget_ends_every_rank_at_rank_0s_step() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared(tmp.path());
    let run = tmp.path().join("run");
    let port = loopback_port().unwrap();
    let children: Vec<_> = (0..2)
        .map(|rank| {
            let mut c = train(&prepared, &run, "100000", Some((2, rank, port)));
            c.args(["--max-minutes", "0.03"]);
            c.stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let trained: Vec<String> = children
        .into_iter()
        .map(|c| {
            let o = c.wait_with_output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let out = String::from_utf8_lossy(&o.stdout).into_owned();
            let line = out
                .lines()
                .find(|l| l.starts_with("trained "))
                .unwrap()
                .to_string();
            line.split(" in ").next().unwrap().to_string()
        })
        .collect();
    assert_eq!(trained[0], trained[1]);
    let steps = losses(&run).len();
    assert!(steps > 1, "{steps} steps in the budget");
    assert!(
        trained[0].starts_with(&format!("trained {steps} steps")),
        "{trained:?}"
    );
}

#[test]
fn more_processes_than_snippets_in_a_batch_are_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let prepared = prepared(tmp.path());
    let run = tmp.path().join("run");
    let outputs: Vec<_> = start_group(&prepared, &run, "5", 4, false)
        .into_iter()
        .map(|c| c.wait_with_output().unwrap())
        .collect();
    for (rank, o) in outputs.iter().enumerate() {
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "rank {rank} succeeded");
        assert!(
            err.contains("--nodes") && err.contains("more processes than snippets"),
            "{err}"
        );
    }
    assert!(!run.join("config.json").exists());
    assert!(!run.join("log.jsonl").exists());
}
