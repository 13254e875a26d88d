//! A background thread that decodes, augments and packs the next batches while the current
//! step computes, so loading does not stall training.
//!
//! The order is a pure function of `(seed, epoch)` ([`crate::rng::epoch_order`]) and each
//! sample's augmentation of `(seed, epoch, position)`: starting the loader at `(epoch, step)`
//! yields exactly the batches an uninterrupted run would have seen there. Each epoch has
//! `len / batch` steps (the last partial batch is dropped, as SfMLearner does).

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use rayon::prelude::*;

use crate::batcher::{pack, Augmentation, HostBatch};
use crate::dataset::SnippetDataset;
use crate::rng::{epoch_order, SplitMix64};
use crate::Result;

/// What the loader draws from.
#[derive(Debug, Clone)]
pub struct LoaderOptions {
    pub batch_size: usize,
    pub seed: u64,
    /// `None`: no augmentation.
    pub augmentation: Option<crate::config::AugmentRanges>,
    pub prefetch: usize,
    /// `(rank, processes)`: only this process's part of every batch (data-parallel
    /// training), split as [`monoba_core::Batch::split`] splits a batch; `None`: all of it.
    pub part: Option<(usize, usize)>,
}

/// The positions `[start, end)` within a batch of `batch` snippets that part `rank` of
/// `parts` takes: whole snippets, the first `batch % parts` parts one more.
pub fn part_range(batch: usize, rank: usize, parts: usize) -> std::ops::Range<usize> {
    let (base, extra) = (batch / parts, batch % parts);
    let start = rank * base + rank.min(extra);
    start..start + base + usize::from(rank < extra)
}

/// One batch and where it sits in the run.
pub struct LoadedBatch {
    pub epoch: usize,
    pub step_in_epoch: usize,
    pub host: HostBatch,
    /// Seconds the loader spent decoding and packing it (off the training thread).
    pub load_seconds: f64,
}

/// Steps in one epoch of `len` samples.
pub fn steps_per_epoch(len: usize, batch_size: usize) -> usize {
    len / batch_size
}

/// The batches of `(epoch, step_in_epoch)`, built synchronously (the loader thread's body;
/// also what tests compare a resumed run against).
pub fn build_batch(
    dataset: &SnippetDataset,
    options: &LoaderOptions,
    epoch: usize,
    step_in_epoch: usize,
) -> Result<HostBatch> {
    let order = epoch_order(dataset.len(), options.seed, epoch);
    build_from_order(dataset, options, &order, epoch, step_in_epoch)
}

fn build_from_order(
    dataset: &SnippetDataset,
    options: &LoaderOptions,
    order: &[usize],
    epoch: usize,
    step_in_epoch: usize,
) -> Result<HostBatch> {
    let b = options.batch_size;
    let within = match options.part {
        Some((rank, parts)) => part_range(b, rank, parts),
        None => 0..b,
    };
    let positions: Vec<usize> = within.map(|i| step_in_epoch * b + i).collect();
    let items = positions
        .par_iter()
        .map(|&pos| {
            let item = dataset.get(order[pos])?;
            let aug = match options.augmentation {
                Some(ranges) => {
                    let mut rng =
                        SplitMix64::keyed(&[options.seed, 0x4155_4721, epoch as u64, pos as u64]);
                    Augmentation::draw(&mut rng, &ranges)
                }
                None => Augmentation::NONE,
            };
            Ok((item, aug))
        })
        .collect::<Result<Vec<_>>>()?;
    let (w, h) = dataset.size();
    Ok(pack(&items, w as usize, h as usize))
}

/// The running loader; dropping it stops the thread.
pub struct Loader {
    receiver: Option<Receiver<Result<LoadedBatch>>>,
    handle: Option<JoinHandle<()>>,
}

impl Loader {
    /// Starts at `(epoch, step_in_epoch)` and runs through the epochs until dropped.
    pub fn start(
        dataset: Arc<SnippetDataset>,
        options: LoaderOptions,
        epoch: usize,
        step_in_epoch: usize,
    ) -> Self {
        let (tx, rx) = sync_channel(options.prefetch);
        let handle =
            std::thread::Builder::new()
                .name("monoba-loader".into())
                .spawn(move || {
                    let per_epoch = steps_per_epoch(dataset.len(), options.batch_size);
                    let (mut epoch, mut step) = (epoch, step_in_epoch);
                    loop {
                        let order = epoch_order(dataset.len(), options.seed, epoch);
                        while step < per_epoch {
                            let t0 = Instant::now();
                            let out = build_from_order(&dataset, &options, &order, epoch, step)
                                .map(|host| LoadedBatch {
                                    epoch,
                                    step_in_epoch: step,
                                    host,
                                    load_seconds: t0.elapsed().as_secs_f64(),
                                });
                            let failed = out.is_err();
                            if tx.send(out).is_err() || failed {
                                return; // receiver gone (run over) or an error delivered
                            }
                            step += 1;
                        }
                        epoch += 1;
                        step = 0;
                    }
                })
                .expect("spawning the loader thread");
        Self {
            receiver: Some(rx),
            handle: Some(handle),
        }
    }

    /// The next batch; blocks while the loader is behind.
    pub fn next_batch(&mut self) -> Result<LoadedBatch> {
        self.receiver
            .as_ref()
            .expect("receiver lives until drop")
            .recv()
            .expect("the loader thread ended without an error")
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        // Closing the channel makes the thread's next send fail, and it returns.
        drop(self.receiver.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
