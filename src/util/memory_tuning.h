// episodic/util/memory_tuning.h — how the process's allocator keeps memory it frees.
//
// Usage (first thing in main()):
//   episodic::keep_freed_memory_for_reuse();
//
// Decoding a clip allocates a fresh buffer for every decoded frame (FFmpeg's
// frame pool lives and dies with the decoder), and tensor work allocates and
// frees blocks of megabytes at every step. With glibc's default settings,
// freed blocks above a small threshold go back to the kernel, so the next
// clip or step takes them again page by page: on a 2-core machine that was
// a fifth of read_clip's CPU time (bench/decode_bench) and a third of the
// paper network's encoding time (bench/model_bench). This serves blocks up
// to 32 MiB from the heap (M_MMAP_THRESHOLD: glibc's own upper limit for its
// adaptive threshold, fixed there from the start) and keeps up to 256 MiB of
// free heap before trimming (M_TRIM_THRESHOLD), so freed memory is reused
// instead. Larger blocks (a big index) are still mapped and unmapped alone.
// The cost: a process may hold up to 256 MiB it has freed.
#pragma once

namespace episodic {

/// Applies the settings above once per process (later calls do nothing and
/// return the first call's answer). Returns false, changing nothing, when the
/// C library is not glibc or the environment already sets malloc's tuning
/// (GLIBC_TUNABLES naming glibc.malloc, MALLOC_MMAP_THRESHOLD_ or
/// MALLOC_TRIM_THRESHOLD_): the user's own settings win.
bool keep_freed_memory_for_reuse();

}  // namespace episodic
