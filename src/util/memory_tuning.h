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
// 15–20 % of read_clip's CPU time (bench/decode_bench). This keeps blocks up
// to 4 MiB in the heap (M_MMAP_THRESHOLD) and up to 64 MiB of free heap
// before trimming (M_TRIM_THRESHOLD), so freed memory is reused instead.
// Larger blocks (big tensors, an index) are still mapped and unmapped alone.
#pragma once

namespace episodic {

/// Applies the settings above once per process (later calls do nothing and
/// return the first call's answer). Returns false, changing nothing, when the
/// C library is not glibc or the environment already sets malloc's tuning
/// (GLIBC_TUNABLES naming glibc.malloc, MALLOC_MMAP_THRESHOLD_ or
/// MALLOC_TRIM_THRESHOLD_): the user's own settings win.
bool keep_freed_memory_for_reuse();

}  // namespace episodic
