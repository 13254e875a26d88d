//! `kernels::memory::keep_freed_memory`: a second pass of a network-like allocation pattern
//! takes no new pages from the OS. Its own test binary, so no other test's allocations have
//! tuned the allocator first.

/// Minor page faults of this thread so far.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn faults() -> i64 {
    // SAFETY: getrusage writes one plain struct.
    unsafe {
        let mut usage: libc::rusage = std::mem::zeroed();
        assert_eq!(libc::getrusage(libc::RUSAGE_THREAD, &mut usage), 0);
        usage.ru_minflt
    }
}

/// `floats` values, every page written, as a layer's output is.
fn output(floats: usize) -> Vec<f32> {
    let mut v = vec![0f32; 0];
    v.reserve_exact(floats);
    v.extend((0..floats).map(|i| i as f32));
    std::hint::black_box(v)
}

/// One pass: each "layer" allocates its output and then frees its input, with the sizes of
/// DispNet's activations at 128x416 (floats).
fn pass() {
    let sizes = [
        1_700_000usize,
        3_400_000,
        850_000,
        1_700_000,
        425_000,
        6_800_000,
        200_000,
        3_400_000,
    ];
    let mut input = output(sizes[0]);
    for &s in &sizes[1..] {
        let next = output(s);
        drop(std::mem::replace(&mut input, next));
    }
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[test]
fn a_second_pass_reuses_the_memory_the_first_freed() {
    let tuned_elsewhere = std::env::vars().any(|(k, v)| {
        (k == "GLIBC_TUNABLES" && v.contains("glibc.malloc"))
            || k == "MALLOC_MMAP_THRESHOLD_"
            || k == "MALLOC_TRIM_THRESHOLD_"
            || (k == "MONOBA_KEEP_FREED_MEMORY" && v == "0")
    });
    if tuned_elsewhere {
        eprintln!("SKIP: the environment sets the allocator's thresholds");
        return;
    }
    assert!(
        monoba_core::kernels::memory::keep_freed_memory(),
        "glibc takes the thresholds"
    );
    let before = faults();
    pass();
    let first = faults() - before;
    let before = faults();
    pass();
    let second = faults() - before;
    // The first pass maps its peak (two live outputs, ~40 MB: ~10 000 pages); glibc's default
    // thresholds fault thousands of pages again in the second.
    assert!(
        first > 5_000,
        "the first pass maps its memory: {first} faults"
    );
    assert!(
        second < first / 100,
        "second pass: {second} faults after {first} in the first"
    );
}
