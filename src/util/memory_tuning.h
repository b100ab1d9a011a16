// episodic/util/memory_tuning.h — how the process's allocator keeps memory it
// frees, and the pages big streamed arrays live on.
//
// Usage (first thing in main()):
//   episodic::keep_freed_memory_for_reuse();
//   std::vector<float, episodic::HugePageAllocator<float>> latents;  // streamed end to end
//
// Decoding a clip allocates a fresh buffer for every decoded frame (FFmpeg's
// frame pool lives and dies with the decoder), and tensor work allocates and
// frees blocks of megabytes at every step. With glibc's default settings,
// freed blocks above a small threshold go back to the kernel, so the next
// clip or step takes them again page by page, a large share of read_clip's
// CPU time (bench/decode_bench) and of the paper network's encoding time
// (bench/model_bench; docs/model.md). This serves blocks up
// to 32 MiB from the heap (M_MMAP_THRESHOLD: glibc's own upper limit for its
// adaptive threshold, fixed there from the start) and keeps up to 256 MiB of
// free heap before trimming (M_TRIM_THRESHOLD), so freed memory is reused
// instead. Larger blocks (a big index) are still mapped and unmapped alone.
// The cost: a process may hold up to 256 MiB it has freed.
#pragma once

#include <cstddef>

namespace episodic {

/// Applies the settings above once per process (later calls do nothing and
/// return the first call's answer). Returns false, changing nothing, when the
/// C library is not glibc or the environment already sets malloc's tuning
/// (GLIBC_TUNABLES naming glibc.malloc, MALLOC_MMAP_THRESHOLD_ or
/// MALLOC_TRIM_THRESHOLD_): the user's own settings win.
bool keep_freed_memory_for_reuse();

/// Memory for big arrays read end to end (an exact index's latents): a
/// block of 2 MiB or more comes 2 MiB-aligned with transparent huge pages
/// asked for (madvise: the kernel's default "madvise" mode grants them), so
/// streaming it costs a TLB miss per 2 MiB instead of per 4 KiB (about a
/// third off an exact query at 1e6 × 2000-d: docs/index.md).
/// Smaller blocks are plain malloc. Throws std::bad_alloc.
void* allocate_for_streaming(size_t bytes);
/// Frees what allocate_for_streaming returned (nullptr: nothing).
void free_for_streaming(void* p) noexcept;

/// A standard allocator over allocate_for_streaming.
template <class T>
struct HugePageAllocator {
  using value_type = T;
  HugePageAllocator() = default;
  template <class U>
  HugePageAllocator(const HugePageAllocator<U>&) noexcept {}
  T* allocate(size_t n) { return static_cast<T*>(allocate_for_streaming(n * sizeof(T))); }
  void deallocate(T* p, size_t) noexcept { free_for_streaming(p); }
  template <class U>
  bool operator==(const HugePageAllocator<U>&) const noexcept {
    return true;
  }
  template <class U>
  bool operator!=(const HugePageAllocator<U>&) const noexcept {
    return false;
  }
};

}  // namespace episodic
