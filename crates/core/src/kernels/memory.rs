//! How freed tensor memory goes back to the allocator: kept for the next tensor instead of
//! returned to the OS.
//!
//! Why: every op allocates its output fresh, megabytes at 128x416, and frees its inputs once
//! they are used. glibc's malloc serves a block of 128 KiB or more with its own `mmap` (its
//! threshold grows with the blocks freed, up to 32 MiB) and trims the top of its heap past
//! twice that threshold, so in a network's pass much of the memory freed goes back to the OS,
//! and the next output's pages fault in again, zeroed by the kernel: a share of inference's CPU
//! time that `perf stat -e page-faults` shows (docs/benchmarks.md).
//!
//! [`keep_freed_memory`] sets glibc's mmap threshold to its largest value (32 MiB,
//! `mallopt(3)`: `HEAP_MAX_SIZE / 2` on 64-bit) and its trim threshold to 1 GiB, so blocks
//! below 32 MiB come from the heap and what is freed stays there for reuse. The price: the
//! process holds on to its peak heap instead of shrinking after it, which a training or a
//! prediction reaches again at its next step anyway. Results do not change: only where the
//! bytes live does.

/// `mallopt(3)`'s largest mmap threshold on 64-bit Linux (`DEFAULT_MMAP_THRESHOLD_MAX`).
pub const MMAP_THRESHOLD: usize = 32 << 20;
/// The free memory at the top of the heap kept before any is given back.
pub const TRIM_THRESHOLD: usize = 1 << 30;

/// Keeps freed memory in the process for the next allocation (module docs), once per
/// process; `false` where nothing was changed: on allocators other than glibc's, when
/// `MONOBA_KEEP_FREED_MEMORY=0`, or when the environment already tunes glibc's malloc
/// (`GLIBC_TUNABLES` with a `glibc.malloc` entry, or `MALLOC_MMAP_THRESHOLD_` /
/// `MALLOC_TRIM_THRESHOLD_`), which is then left to decide.
pub fn keep_freed_memory() -> bool {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *DONE.get_or_init(|| {
        let var = |name: &str| std::env::var(name).ok();
        let tuned_elsewhere = var("GLIBC_TUNABLES").is_some_and(|t| t.contains("glibc.malloc"))
            || var("MALLOC_MMAP_THRESHOLD_").is_some()
            || var("MALLOC_TRIM_THRESHOLD_").is_some();
        if var("MONOBA_KEEP_FREED_MEMORY").as_deref() == Some("0") || tuned_elsewhere {
            return false;
        }
        set_thresholds()
    })
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn set_thresholds() -> bool {
    // SAFETY: mallopt only changes the allocator's parameters; it is safe to call at any time
    // from any thread (glibc takes the arena locks).
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD as libc::c_int) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD as libc::c_int) == 1
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set_thresholds() -> bool {
    false
}
