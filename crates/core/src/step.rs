//! The training step's gradients on one or more threads: the batch split into shares of whole
//! snippets, one forked model and autodiff graph per thread, the shares meeting through a
//! [`ShareExchange`] so the result is the whole batch's objective.
//!
//! Why: on a CPU backend many of the step's kernels run on one core (Flex multi-threads a
//! kernel only above a size threshold; monoba's sampler is a host loop), so a step on one
//! thread leaves the other cores idle.

use std::sync::{Arc, Barrier, Mutex, PoisonError};

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams};

use crate::batch::Batch;
use crate::config::ObjectiveConfig;
use crate::model::MonobaModel;
use crate::objective::{objective_of_share, BatchShare, LossBreakdown};

/// The objective's gradients over `batch` and its term values, computed on `threads`
/// threads, each on its share of the batch (whole snippets) with its own copy of the model and
/// its own autodiff graph (`Module::fork`); `threads <= 1` is the plain
/// `objective(..).backward()`.
///
/// The shares exchange each cost set's pixel count and clip percentile, and each share's plain
/// means are weighted by its fraction of the snippets, so the shares' losses and gradients
/// sum to those of one thread (equal up to float rounding; tested).
pub fn objective_gradients(
    model: &MonobaModel,
    batch: &Batch,
    threads: usize,
    config: &ObjectiveConfig,
) -> (GradientsParams, LossBreakdown) {
    objective_gradients_of_part(model, batch, threads, config, &OneProcess, batch.len())
}

/// How one process's part of a global batch meets the other processes' parts in
/// data-parallel training: [`objective_gradients_of_part`] calls it where the objective
/// needs a batch-wide statistic.
pub trait ProcessShare: Sync {
    /// Every process's `values`, concatenated in rank order (the processes' parts of the
    /// batch are consecutive in that order).
    fn gather(&self, values: Vec<f64>) -> Vec<f64>;
}

/// A process on its own.
pub struct OneProcess;

impl ProcessShare for OneProcess {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        values
    }
}

/// [`objective_gradients`] of `part`, this process's snippets of a global batch of
/// `batch_len` snippets whose other parts other processes compute: the statistics are the
/// global batch's (through `processes`) and the means are weighted by the part's fraction of
/// it, so the processes' gradients and terms sum to those of the global batch.
pub fn objective_gradients_of_part(
    model: &MonobaModel,
    part: &Batch,
    threads: usize,
    config: &ObjectiveConfig,
    processes: &dyn ProcessShare,
    batch_len: usize,
) -> (GradientsParams, LossBreakdown) {
    let b = part.len();
    if threads <= 1 || b <= 1 {
        let share = ProcessPart {
            processes,
            fraction: b as f64 / batch_len as f64,
        };
        let (loss, bd) = objective_of_share(model, part, config, &share);
        return (GradientsParams::from_grads(loss.backward(), model), bd);
    }
    let device = part.frames.device();
    let shares = part.split(threads);
    let fractions: Vec<f64> = shares
        .iter()
        .map(|s| s.len() as f64 / batch_len as f64)
        .collect();
    let exchanges = ShareExchange::for_parts(&fractions, processes);
    let results: Vec<(GradientsParams, LossBreakdown)> = std::thread::scope(|scope| {
        let handles: Vec<_> = shares
            .into_iter()
            .zip(exchanges)
            .map(|(share, exchange)| {
                let replica = model.clone().fork(&device);
                scope.spawn(move || {
                    let (loss, bd) = objective_of_share(&replica, &share, config, &exchange);
                    (GradientsParams::from_grads(loss.backward(), &replica), bd)
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("a training step thread panicked"))
            .collect()
    });
    let mut accumulator = GradientsAccumulator::new();
    let mut total = LossBreakdown::default();
    for (grads, bd) in results {
        accumulator.accumulate(model, grads);
        total += &bd;
    }
    (accumulator.grads(), total)
}

/// A process's part computed on one thread.
struct ProcessPart<'a> {
    processes: &'a dyn ProcessShare,
    fraction: f64,
}

impl BatchShare for ProcessPart<'_> {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        self.processes.gather(values)
    }
    fn fraction(&self) -> f64 {
        self.fraction
    }
}

/// Threads for [`objective_gradients`] on `device` when the user asks for "automatic" (0):
/// the CPU's cores on Flex, 1 on any other backend (a GPU or LibTorch runs its own threads).
pub fn automatic_step_threads(device: &burn::tensor::Device) -> usize {
    if device.clone().without_autodiff() == burn::tensor::Device::flex() {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        1
    }
}

/// One thread's share of a batch split over threads: [`BatchShare::gather`] blocks until
/// every share has called it, then returns all their values in share order.
pub struct ShareExchange<'a> {
    shared: Arc<ExchangeState>,
    processes: &'a dyn ProcessShare,
    index: usize,
    fraction: f64,
}

struct ExchangeState {
    barrier: Barrier,
    slots: Mutex<Vec<Vec<f64>>>,
    /// Every process's values, gathered by share 0 for all the shares.
    gathered: Mutex<Vec<f64>>,
}

impl<'a> ShareExchange<'a> {
    /// One exchange per share, in share order, each with its fraction of the batch, meeting
    /// the other processes through `processes`.
    pub fn for_parts(fractions: &[f64], processes: &'a dyn ProcessShare) -> Vec<Self> {
        let parts = fractions.len();
        let shared = Arc::new(ExchangeState {
            barrier: Barrier::new(parts),
            slots: Mutex::new(vec![Vec::new(); parts]),
            gathered: Mutex::new(Vec::new()),
        });
        fractions
            .iter()
            .enumerate()
            .map(|(index, &fraction)| ShareExchange {
                shared: shared.clone(),
                processes,
                index,
                fraction,
            })
            .collect()
    }
}

impl BatchShare for ShareExchange<'_> {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        let lock = || {
            self.shared
                .slots
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
        };
        lock()[self.index] = values;
        self.shared.barrier.wait();
        let gathered = || {
            self.shared
                .gathered
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
        };
        if self.index == 0 {
            *gathered() = self.processes.gather(lock().concat());
        }
        self.shared.barrier.wait();
        let all = gathered().clone();
        // No share may overwrite its slot before every share has read them all.
        self.shared.barrier.wait();
        all
    }

    fn fraction(&self) -> f64 {
        self.fraction
    }
}
