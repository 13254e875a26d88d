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
use crate::objective::{objective, objective_of_share, BatchShare, LossBreakdown};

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
    let b = batch.len();
    if threads <= 1 || b <= 1 {
        let (loss, bd) = objective(model, batch, config);
        return (GradientsParams::from_grads(loss.backward(), model), bd);
    }
    let device = batch.frames.device();
    let shares = batch.split(threads);
    let fractions: Vec<f64> = shares.iter().map(|s| s.len() as f64 / b as f64).collect();
    let exchanges = ShareExchange::for_parts(&fractions);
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
pub struct ShareExchange {
    shared: Arc<ExchangeState>,
    index: usize,
    fraction: f64,
}

struct ExchangeState {
    barrier: Barrier,
    slots: Mutex<Vec<Vec<f64>>>,
}

impl ShareExchange {
    /// One exchange per share, in share order, each with its fraction of the batch.
    pub fn for_parts(fractions: &[f64]) -> Vec<ShareExchange> {
        let parts = fractions.len();
        let shared = Arc::new(ExchangeState {
            barrier: Barrier::new(parts),
            slots: Mutex::new(vec![Vec::new(); parts]),
        });
        fractions
            .iter()
            .enumerate()
            .map(|(index, &fraction)| ShareExchange {
                shared: shared.clone(),
                index,
                fraction,
            })
            .collect()
    }
}

impl BatchShare for ShareExchange {
    fn gather(&self, values: Vec<f64>) -> Vec<f64> {
        let lock = || {
            self.shared
                .slots
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
        };
        lock()[self.index] = values;
        self.shared.barrier.wait();
        let all = lock().concat();
        // No share may overwrite its slot before every share has read them all.
        self.shared.barrier.wait();
        all
    }

    fn fraction(&self) -> f64 {
        self.fraction
    }
}
