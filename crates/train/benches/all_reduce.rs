//! One gradient all-reduce of `monoba_train::group` beside PyTorch's (gloo, as
//! DistributedDataParallel on CPUs), both among processes on 127.0.0.1.
//!
//! Sizes: the cpu-demo preset's 2,078,177 parameters and the paper's 33,183,701 (f32
//! gradients), among 2 and 3 ranks. monoba's ranks are threads of this process with their own
//! loopback sockets (the same bytes over the same kernel path as separate processes); the
//! reference is `reference/reference_all_reduce.py` with `MONOBA_PYTHON` (default `python3`);
//! without torch only monoba's time is printed.
//!
//! `cargo bench -p monoba-train --bench all_reduce` (env: `MONOBA_BENCH_REPEAT`, default 10).

use std::process::Command;
use std::time::{Duration, Instant};

use monoba_train::group::{loopback_port, Group, GroupOptions};

/// Mean and fastest seconds of one all-reduce of `floats` values among `ranks`.
fn monoba(ranks: usize, floats: usize, repeat: usize) -> (f64, f64) {
    let port = loopback_port().unwrap();
    let times: Vec<Vec<f64>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..ranks)
            .map(|rank| {
                s.spawn(move || {
                    let options = GroupOptions {
                        nodes: ranks,
                        rank,
                        coordinator: format!("127.0.0.1:{port}"),
                        timeout: Duration::from_secs(60),
                    };
                    let group = Group::join(&options).unwrap();
                    let mut buffer = vec![(rank + 1) as f32; floats];
                    group.all_reduce_sum(&mut buffer).unwrap();
                    let mut times = Vec::new();
                    for _ in 0..repeat {
                        group.all_gather(Vec::new()).unwrap(); // a barrier
                        let t0 = Instant::now();
                        group.all_reduce_sum(&mut buffer).unwrap();
                        times.push(t0.elapsed().as_secs_f64());
                    }
                    times
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    let t = &times[0];
    (
        t.iter().sum::<f64>() / t.len() as f64,
        t.iter().cloned().fold(f64::MAX, f64::min),
    )
}

fn reference(ranks: usize, floats: usize, repeat: usize) -> Option<(f64, f64, String)> {
    let python = std::env::var("MONOBA_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../reference/reference_all_reduce.py"
    );
    let out = Command::new(python)
        .args([script, "--ranks", &ranks.to_string(), "--floats"])
        .args([floats.to_string(), "--repeat".into(), repeat.to_string()])
        .args(["--port", &loopback_port().unwrap().to_string()])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let field = |name: &str| {
        text.split_whitespace()
            .find_map(|t| t.strip_prefix(name))
            .and_then(|v| v.parse::<f64>().ok())
    };
    Some((field("seconds=")?, field("min=")?, text.trim().to_string()))
}

fn main() {
    let repeat = std::env::var("MONOBA_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10);
    println!("one all-reduce (sum) of f32 gradients on 127.0.0.1, {repeat} repeats");
    for (name, floats) in [("cpu-demo", 2_078_177usize), ("paper", 33_183_701)] {
        for ranks in [2, 3] {
            let (mean, fastest) = monoba(ranks, floats, repeat);
            let mb = floats as f64 * 4.0 / 1e6;
            let line = format!(
                "{name:8} {mb:6.1} MB, {ranks} ranks: monoba {mean:.4} s (min {fastest:.4})"
            );
            match reference(ranks, floats, repeat) {
                Some((t, t_min, text)) => println!(
                    "{line}; PyTorch gloo {t:.4} s (min {t_min:.4}); ratio monoba/PyTorch \
                     {:.2}x (means), {:.2}x (fastest)  [{text}]",
                    mean / t,
                    fastest / t_min
                ),
                None => println!("{line}; PyTorch reference did not run"),
            }
        }
    }
}
