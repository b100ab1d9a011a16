// HnswIndex: hnswlib's graph behind the LatentIndex contract.
#include <hnswlib/hnswlib.h>
#include <nlohmann/json.hpp>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>
#if defined(__x86_64__)
#include <immintrin.h>
#endif

#include "memory/latent_index.h"
#include "util/error.h"
#include "util/file_util.h"

namespace episodic {
namespace {

// n × k empty slots (id -1, the worst score of the metric), k checked.
SearchResult unfilled_result(int64_t n, int64_t k, bool cosine) {
  if (k < 1) throw Error("search: k must be >= 1, got " + std::to_string(k));
  SearchResult r;
  r.n = n;
  r.k = k;
  r.scores.assign(static_cast<size_t>(n * k),
                  cosine ? -std::numeric_limits<float>::infinity() : std::numeric_limits<float>::infinity());
  r.ids.assign(static_cast<size_t>(n * k), -1);
  return r;
}

// hnswlib picks its SIMD kernels at compile time (-mavx); the build is
// portable (no -march), so the distances are compiled for several CPUs and
// chosen when the program starts.
__attribute__((target_clones("avx512f", "arch=haswell", "default"))) float dot(const float* a, const float* b,
                                                                               size_t n) {
  float s = 0;
#pragma omp simd reduction(+ : s)
  for (size_t i = 0; i < n; ++i) s += a[i] * b[i];
  return s;
}
__attribute__((target_clones("avx512f", "arch=haswell", "default"))) float l2sq(const float* a,
                                                                                const float* b, size_t n) {
  float s = 0;
#pragma omp simd reduction(+ : s)
  for (size_t i = 0; i < n; ++i) s += (a[i] - b[i]) * (a[i] - b[i]);
  return s;
}
float ip_distance(const void* a, const void* b, const void* dim) {
  return 1.0f -
         dot(static_cast<const float*>(a), static_cast<const float*>(b), *static_cast<const size_t*>(dim));
}
float l2_distance(const void* a, const void* b, const void* dim) {
  return l2sq(static_cast<const float*>(a), static_cast<const float*>(b), *static_cast<const size_t*>(dim));
}

// Half-precision storage (HnswOptions::Storage::kFloat16): IEEE binary16
// bit patterns. The kernels convert with F16C / AVX-512 where the CPU has
// them (checked when the index is made), else one value at a time.
uint16_t to_half(float x) {
  const _Float16 h = static_cast<_Float16>(x);  // round to nearest even
  uint16_t b;
  std::memcpy(&b, &h, sizeof b);
  return b;
}
float from_half(uint16_t b) {
  _Float16 h;
  std::memcpy(&h, &b, sizeof h);
  return static_cast<float>(h);
}
float dot_half_scalar(const uint16_t* a, const uint16_t* b, size_t n) {
  float s = 0;
  for (size_t i = 0; i < n; ++i) s += from_half(a[i]) * from_half(b[i]);
  return s;
}
float l2sq_half_scalar(const uint16_t* a, const uint16_t* b, size_t n) {
  float s = 0;
  for (size_t i = 0; i < n; ++i) {
    const float d = from_half(a[i]) - from_half(b[i]);
    s += d * d;
  }
  return s;
}
#if defined(__x86_64__)
__attribute__((target("avx512f"))) inline __m512 load16(const uint16_t* p) {
  return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(p)));
}
__attribute__((target("avx512f"))) float dot_half_avx512(const uint16_t* a, const uint16_t* b, size_t n) {
  __m512 s0 = _mm512_setzero_ps(), s1 = _mm512_setzero_ps();
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    s0 = _mm512_fmadd_ps(load16(a + i), load16(b + i), s0);
    s1 = _mm512_fmadd_ps(load16(a + i + 16), load16(b + i + 16), s1);
  }
  for (; i + 16 <= n; i += 16) s0 = _mm512_fmadd_ps(load16(a + i), load16(b + i), s0);
  float s = _mm512_reduce_add_ps(_mm512_add_ps(s0, s1));
  for (; i < n; ++i) s += from_half(a[i]) * from_half(b[i]);
  return s;
}
__attribute__((target("avx512f"))) float l2sq_half_avx512(const uint16_t* a, const uint16_t* b, size_t n) {
  __m512 s0 = _mm512_setzero_ps(), s1 = _mm512_setzero_ps();
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    const __m512 d0 = _mm512_sub_ps(load16(a + i), load16(b + i));
    const __m512 d1 = _mm512_sub_ps(load16(a + i + 16), load16(b + i + 16));
    s0 = _mm512_fmadd_ps(d0, d0, s0);
    s1 = _mm512_fmadd_ps(d1, d1, s1);
  }
  for (; i + 16 <= n; i += 16) {
    const __m512 d = _mm512_sub_ps(load16(a + i), load16(b + i));
    s0 = _mm512_fmadd_ps(d, d, s0);
  }
  float s = _mm512_reduce_add_ps(_mm512_add_ps(s0, s1));
  for (; i < n; ++i) {
    const float d = from_half(a[i]) - from_half(b[i]);
    s += d * d;
  }
  return s;
}
__attribute__((target("avx2,fma,f16c"))) inline __m256 load8(const uint16_t* p) {
  return _mm256_cvtph_ps(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
}
__attribute__((target("avx2,fma,f16c"))) float sum8(__m256 v) {
  const __m128 h = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
  const __m128 q = _mm_add_ps(h, _mm_movehl_ps(h, h));
  return _mm_cvtss_f32(_mm_add_ss(q, _mm_shuffle_ps(q, q, 1)));
}
__attribute__((target("avx2,fma,f16c"))) float dot_half_avx2(const uint16_t* a, const uint16_t* b, size_t n) {
  __m256 s0 = _mm256_setzero_ps(), s1 = _mm256_setzero_ps();
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    s0 = _mm256_fmadd_ps(load8(a + i), load8(b + i), s0);
    s1 = _mm256_fmadd_ps(load8(a + i + 8), load8(b + i + 8), s1);
  }
  for (; i + 8 <= n; i += 8) s0 = _mm256_fmadd_ps(load8(a + i), load8(b + i), s0);
  float s = sum8(_mm256_add_ps(s0, s1));
  for (; i < n; ++i) s += from_half(a[i]) * from_half(b[i]);
  return s;
}
__attribute__((target("avx2,fma,f16c"))) float l2sq_half_avx2(const uint16_t* a, const uint16_t* b,
                                                              size_t n) {
  __m256 s0 = _mm256_setzero_ps(), s1 = _mm256_setzero_ps();
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m256 d0 = _mm256_sub_ps(load8(a + i), load8(b + i));
    const __m256 d1 = _mm256_sub_ps(load8(a + i + 8), load8(b + i + 8));
    s0 = _mm256_fmadd_ps(d0, d0, s0);
    s1 = _mm256_fmadd_ps(d1, d1, s1);
  }
  for (; i + 8 <= n; i += 8) {
    const __m256 d = _mm256_sub_ps(load8(a + i), load8(b + i));
    s0 = _mm256_fmadd_ps(d, d, s0);
  }
  float s = sum8(_mm256_add_ps(s0, s1));
  for (; i < n; ++i) {
    const float d = from_half(a[i]) - from_half(b[i]);
    s += d * d;
  }
  return s;
}
#endif

using HalfKernel = float (*)(const uint16_t*, const uint16_t*, size_t);
HalfKernel pick_half(bool ip) {
#if defined(__x86_64__)
  if (__builtin_cpu_supports("avx512f")) return ip ? dot_half_avx512 : l2sq_half_avx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("f16c"))
    return ip ? dot_half_avx2 : l2sq_half_avx2;
#endif
  return ip ? dot_half_scalar : l2sq_half_scalar;
}

// 8-bit storage (HnswOptions::Storage::kInt8): each vector as its step
// max|v| / 127 and its decoded squared norm (two floats, first: the line
// hnswlib prefetches), then the signed codes c = round(v / step). The codes'
// dot product is an exact integer sum.
int32_t dot_i8_scalar(const int8_t* a, const int8_t* b, size_t n) {
  int32_t s = 0;
  for (size_t i = 0; i < n; ++i) s += int32_t{a[i]} * int32_t{b[i]};
  return s;
}
#if defined(__x86_64__)
__attribute__((target("avx512f,avx512bw"))) int32_t dot_i8_avx512(const int8_t* a, const int8_t* b,
                                                                  size_t n) {
  __m512i s = _mm512_setzero_si512();
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    const __m512i x = _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(a + i)));
    const __m512i y = _mm512_cvtepi8_epi16(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(b + i)));
    s = _mm512_add_epi32(s, _mm512_madd_epi16(x, y));
  }
  int32_t r = _mm512_reduce_add_epi32(s);
  for (; i < n; ++i) r += int32_t{a[i]} * int32_t{b[i]};
  return r;
}
__attribute__((target("avx2"))) inline __m256i load16_i8(const int8_t* p) {
  return _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(p)));
}
__attribute__((target("avx2"))) int32_t dot_i8_avx2(const int8_t* a, const int8_t* b, size_t n) {
  __m256i s0 = _mm256_setzero_si256(), s1 = _mm256_setzero_si256();
  size_t i = 0;
  for (; i + 32 <= n; i += 32) {
    s0 = _mm256_add_epi32(s0, _mm256_madd_epi16(load16_i8(a + i), load16_i8(b + i)));
    s1 = _mm256_add_epi32(s1, _mm256_madd_epi16(load16_i8(a + i + 16), load16_i8(b + i + 16)));
  }
  for (; i + 16 <= n; i += 16)
    s0 = _mm256_add_epi32(s0, _mm256_madd_epi16(load16_i8(a + i), load16_i8(b + i)));
  const __m256i t = _mm256_add_epi32(s0, s1);
  __m128i h = _mm_add_epi32(_mm256_castsi256_si128(t), _mm256_extracti128_si256(t, 1));
  h = _mm_add_epi32(h, _mm_shuffle_epi32(h, 0x4E));
  h = _mm_add_epi32(h, _mm_shuffle_epi32(h, 0xB1));
  int32_t r = _mm_cvtsi128_si32(h);
  for (; i < n; ++i) r += int32_t{a[i]} * int32_t{b[i]};
  return r;
}
#endif

using Int8Kernel = int32_t (*)(const int8_t*, const int8_t*, size_t);
Int8Kernel pick_int8() {
#if defined(__x86_64__)
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw")) return dot_i8_avx512;
  if (__builtin_cpu_supports("avx2")) return dot_i8_avx2;
#endif
  return dot_i8_scalar;
}

// hnswlib's distance gets one parameter: the dimension and the kernel of
// half or 8-bit storage.
struct DistParam {
  size_t dim;
  HalfKernel half = nullptr;
  Int8Kernel int8 = nullptr;
};
constexpr size_t kInt8Header = 2 * sizeof(float);  // step, squared norm
float ip_distance_half(const void* a, const void* b, const void* p) {
  const auto* d = static_cast<const DistParam*>(p);
  return 1.0f - d->half(static_cast<const uint16_t*>(a), static_cast<const uint16_t*>(b), d->dim);
}
float l2_distance_half(const void* a, const void* b, const void* p) {
  const auto* d = static_cast<const DistParam*>(p);
  return d->half(static_cast<const uint16_t*>(a), static_cast<const uint16_t*>(b), d->dim);
}
// The decoded vectors' dot product: steps times the codes' integer sum.
inline float dot_int8(const void* a, const void* b, const DistParam* d) {
  float sa, sb;
  std::memcpy(&sa, a, sizeof sa);
  std::memcpy(&sb, b, sizeof sb);
  const auto* ca = static_cast<const int8_t*>(a) + kInt8Header;
  const auto* cb = static_cast<const int8_t*>(b) + kInt8Header;
  return sa * sb * static_cast<float>(d->int8(ca, cb, d->dim));
}
float ip_distance_int8(const void* a, const void* b, const void* p) {
  return 1.0f - dot_int8(a, b, static_cast<const DistParam*>(p));
}
float l2_distance_int8(const void* a, const void* b, const void* p) {
  const auto* d = static_cast<const DistParam*>(p);
  float na, nb;
  std::memcpy(&na, static_cast<const char*>(a) + sizeof(float), sizeof na);
  std::memcpy(&nb, static_cast<const char*>(b) + sizeof(float), sizeof nb);
  return std::max(0.0f, na + nb - 2.0f * dot_int8(a, b, d));
}

struct Space final : hnswlib::SpaceInterface<float> {
  using Storage = HnswOptions::Storage;
  DistParam param;
  Storage storage;
  hnswlib::DISTFUNC<float> fn;
  Space(size_t d, bool ip, Storage s) : param{d}, storage(s) {
    switch (s) {
      case Storage::kFloat32: fn = ip ? ip_distance : l2_distance; break;
      case Storage::kFloat16:
        param.half = pick_half(ip);
        fn = ip ? ip_distance_half : l2_distance_half;
        break;
      case Storage::kInt8:
        param.int8 = pick_int8();
        fn = ip ? ip_distance_int8 : l2_distance_int8;
        break;
    }
  }
  size_t get_data_size() override {
    switch (storage) {
      case Storage::kFloat32: return param.dim * sizeof(float);
      case Storage::kFloat16: return param.dim * sizeof(uint16_t);
      case Storage::kInt8: break;
    }
    return kInt8Header + param.dim;
  }
  hnswlib::DISTFUNC<float> get_dist_func() override { return fn; }
  // DistParam starts with the dimension: the float kernels read only that.
  void* get_dist_func_param() override { return &param; }

  /// A (normalised) vector in the storage's form, in `out` (bytes). Error
  /// for a component half cannot hold (beyond 65504, which would be
  /// infinite) or 8-bit codes cannot (not finite).
  const void* stored(const float* v, std::vector<uint16_t>& out) const {
    if (storage == Storage::kFloat32) return v;
    const size_t dim = param.dim;
    float top = 0;
    auto refuse = [&](size_t i, const char* why) {
      throw Error("hnsw index: component " + std::to_string(i) + " of a vector is " + std::to_string(v[i]) +
                  why);
    };
    for (size_t i = 0; i < dim; ++i) {
      if (storage == Storage::kFloat16 && !(std::abs(v[i]) <= 65504.0f))
        refuse(i, ", beyond float16 storage's range (65504): store this index as float32");
      if (storage == Storage::kInt8 && !std::isfinite(v[i]))
        refuse(i, ": int8 storage codes finite values only");
      top = std::max(top, std::abs(v[i]));
    }
    if (storage == Storage::kFloat16) {
      out.resize(dim);
      for (size_t i = 0; i < dim; ++i) out[i] = to_half(v[i]);
      return out.data();
    }
    out.assign((kInt8Header + dim + 1) / 2, 0);
    auto* bytes = reinterpret_cast<char*>(out.data());
    auto* code = reinterpret_cast<int8_t*>(bytes + kInt8Header);
    const float step = top / 127.0f;
    float norm2 = 0;
    for (size_t i = 0; i < dim && top > 0; ++i) {
      const float c = std::clamp(std::nearbyint(v[i] / step), -127.0f, 127.0f);
      code[i] = static_cast<int8_t>(c);
      norm2 += (c * step) * (c * step);
    }
    std::memcpy(bytes, &step, sizeof step);
    std::memcpy(bytes + sizeof(float), &norm2, sizeof norm2);
    return out.data();
  }
};

// A fast checksum of a file (64-bit words), so that a damaged graph is never
// searched: hnswlib trusts the links it reads.
uint64_t file_checksum(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error("cannot read index '" + path.string() + "'");
  std::vector<char> buf(1 << 20);
  uint64_t h = 0x9E3779B97F4A7C15ull, total = 0;
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const size_t got = static_cast<size_t>(in.gcount());
    const size_t words = got / 8;
    const auto* w = reinterpret_cast<const unsigned char*>(buf.data());
    for (size_t i = 0; i < words; ++i) {
      uint64_t v;
      std::memcpy(&v, w + 8 * i, 8);
      h = (h ^ v) * 0x100000001B3ull;
      h ^= h >> 29;
    }
    for (size_t i = 8 * words; i < got; ++i) h = (h ^ w[i]) * 0x100000001B3ull;
    total += got;
  }
  return h ^ total;
}

}  // namespace

namespace detail {

std::vector<std::string> hnsw_half_kernels() {
  std::vector<std::string> k;
#if defined(__x86_64__)
  if (__builtin_cpu_supports("avx512f")) k.push_back("avx512f");
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma") && __builtin_cpu_supports("f16c"))
    k.push_back("avx2");
#endif
  k.push_back("scalar");
  return k;
}

float hnsw_half_kernel(const std::string& name, bool ip, const uint16_t* a, const uint16_t* b, size_t n) {
#if defined(__x86_64__)
  if (name == "avx512f") return ip ? dot_half_avx512(a, b, n) : l2sq_half_avx512(a, b, n);
  if (name == "avx2") return ip ? dot_half_avx2(a, b, n) : l2sq_half_avx2(a, b, n);
#endif
  if (name == "scalar") return ip ? dot_half_scalar(a, b, n) : l2sq_half_scalar(a, b, n);
  throw Error("no half kernel '" + name + "' on this CPU");
}

uint16_t hnsw_to_half(float x) { return to_half(x); }

std::vector<std::string> hnsw_int8_kernels() {
  std::vector<std::string> k;
#if defined(__x86_64__)
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512bw")) k.push_back("avx512bw");
  if (__builtin_cpu_supports("avx2")) k.push_back("avx2");
#endif
  k.push_back("scalar");
  return k;
}

int32_t hnsw_int8_kernel(const std::string& name, const int8_t* a, const int8_t* b, size_t n) {
#if defined(__x86_64__)
  if (name == "avx512bw") return dot_i8_avx512(a, b, n);
  if (name == "avx2") return dot_i8_avx2(a, b, n);
#endif
  if (name == "scalar") return dot_i8_scalar(a, b, n);
  throw Error("no 8-bit kernel '" + name + "' on this CPU");
}

}  // namespace detail

const char* to_string(HnswOptions::Storage s) {
  switch (s) {
    case HnswOptions::Storage::kFloat32: return "float32";
    case HnswOptions::Storage::kFloat16: return "float16";
    case HnswOptions::Storage::kInt8: break;
  }
  return "int8";
}

HnswOptions::Storage hnsw_storage_from_string(const std::string& s) {
  if (s == "float32") return HnswOptions::Storage::kFloat32;
  if (s == "float16") return HnswOptions::Storage::kFloat16;
  if (s == "int8") return HnswOptions::Storage::kInt8;
  throw Error("hnsw storage '" + s + "': expected float32, float16 or int8");
}

struct HnswIndex::Impl {
  Space space;
  std::unique_ptr<hnswlib::HierarchicalNSW<float>> graph;
  Impl(size_t d, bool ip, HnswOptions::Storage storage) : space(d, ip, storage) {}

  /// The graph's k best for a query in stored form, best first.
  std::vector<std::pair<float, hnswlib::labeltype>> nearest(const void* query, size_t k) const {
    auto found = graph->searchKnn(query, k);  // the worst on top
    std::vector<std::pair<float, hnswlib::labeltype>> out(found.size());
    for (auto it = out.rbegin(); it != out.rend(); ++it, found.pop()) *it = found.top();
    return out;
  }
};

HnswIndex::HnswIndex(int64_t dim, Metric metric, HnswOptions options)
    : dim_(dim), metric_(metric), options_(options) {
  EPISODIC_CHECK(dim >= 1, "index dimension " << dim);
  EPISODIC_CHECK(options.m >= 2 && options.ef_construction >= 1 && options.ef_search >= 1,
                 "hnsw options m " << options.m << ", ef_construction " << options.ef_construction
                                   << ", ef_search " << options.ef_search);
  impl_ = std::make_unique<Impl>(static_cast<size_t>(dim), metric == Metric::kCosine, options.storage);
  impl_->graph = std::make_unique<hnswlib::HierarchicalNSW<float>>(
      &impl_->space, 1024, static_cast<size_t>(options.m), static_cast<size_t>(options.ef_construction),
      static_cast<size_t>(options.seed));
  impl_->graph->setEf(static_cast<size_t>(options.ef_search));
}
HnswIndex::~HnswIndex() = default;

int64_t HnswIndex::size() const {
  return static_cast<int64_t>(impl_->graph->cur_element_count - impl_->graph->num_deleted_);
}
int64_t HnswIndex::deleted() const { return static_cast<int64_t>(impl_->graph->num_deleted_); }

bool HnswIndex::contains(int64_t id) const {
  auto& g = *impl_->graph;
  auto it = g.label_lookup_.find(static_cast<hnswlib::labeltype>(id));
  return it != g.label_lookup_.end() && !g.isMarkedDeleted(it->second);
}

int64_t HnswIndex::memory_bytes() const {
  const auto& g = *impl_->graph;
  // Per reserved node: its block (links, vector, id), the pointer to its
  // upper links and its level; per upper layer a node is on, its links.
  int64_t b = static_cast<int64_t>(g.max_elements_) *
              static_cast<int64_t>(g.size_data_per_element_ + sizeof(void*) + sizeof(int));
  for (size_t i = 0; i < g.cur_element_count; ++i)
    b += static_cast<int64_t>(g.element_levels_[i]) * static_cast<int64_t>(g.size_links_per_element_);
  // The id map: a hash node (key, value, next pointer) and a bucket per id.
  b += static_cast<int64_t>(g.label_lookup_.size()) *
       static_cast<int64_t>(sizeof(hnswlib::labeltype) + sizeof(hnswlib::tableint) + 2 * sizeof(void*));
  return b;
}

void HnswIndex::set_ef_search(int64_t ef) {
  EPISODIC_CHECK(ef >= 1, "hnsw ef_search " << ef);
  options_.ef_search = ef;
  impl_->graph->setEf(static_cast<size_t>(ef));
}

void HnswIndex::reserve(int64_t n) {
  auto& g = *impl_->graph;
  if (n <= static_cast<int64_t>(g.max_elements_)) return;
  try {
    g.resizeIndex(static_cast<size_t>(n));
  } catch (const std::exception& e) {
    throw Error(std::string("hnsw index: cannot grow to ") + std::to_string(n) + " vectors: " + e.what());
  }
}

void HnswIndex::add(const float* x, const int64_t* ids, int64_t n) {
  if (n <= 0) return;
  auto& g = *impl_->graph;
  const size_t need = g.cur_element_count + static_cast<size_t>(n);
  if (need > g.max_elements_) reserve(static_cast<int64_t>(std::max(need, 2 * g.max_elements_)));
  const bool cosine = metric_ == Metric::kCosine;
  auto insert = [&](int64_t i, int level, std::vector<float>& v, std::vector<uint16_t>& h) {
    v.assign(x + i * dim_, x + (i + 1) * dim_);
    if (cosine) normalize_rows(v.data(), 1, dim_);
    g.addPoint(impl_->space.stored(v.data(), h), static_cast<hnswlib::labeltype>(ids[i]), level);
  };
  // hnswlib draws each vector's top layer from one generator shared by all
  // threads without a lock (a data race). The layers are therefore drawn
  // here, from hnswlib's distribution and a seeded generator, and passed in
  // (hnswlib draws its own only when given layer 0: with its multiplier at 0
  // that draw is 0 too). Vectors that raise the graph's top layer are
  // inserted alone first, so that the parallel inserts all start from the
  // final entry point.
  std::mt19937_64 rng(options_.seed ^ (0x9E3779B97F4A7C15ull * (g.cur_element_count + 1)));
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::vector<int> level(static_cast<size_t>(n));
  for (auto& l : level) l = static_cast<int>(std::min(-std::log(1.0 - uni(rng)) * g.mult_, 30.0));
  const double mult = g.mult_;
  g.mult_ = 0;
  try {
    std::vector<char> done(static_cast<size_t>(n), 0);
    std::vector<float> v;
    std::vector<uint16_t> h;
    int top = g.cur_element_count == 0 ? -1 : g.maxlevel_;
    for (int64_t i = 0; i < n; ++i)
      if (level[i] > top) {
        insert(i, level[i], v, h);
        top = level[i];
        done[i] = 1;
      }
    std::exception_ptr error;
#pragma omp parallel if (n >= 16)
    {
      std::vector<float> mine;
      std::vector<uint16_t> mine_h;
#pragma omp for schedule(dynamic, 8)
      for (int64_t i = 0; i < n; ++i) {
        if (done[i]) continue;
        try {
          insert(i, level[i], mine, mine_h);
        } catch (...) {
#pragma omp critical
          if (!error) error = std::current_exception();
        }
      }
    }
    if (error) std::rethrow_exception(error);
  } catch (const std::exception& e) {
    g.mult_ = mult;
    throw Error(std::string("hnsw index: adding vectors failed: ") + e.what());
  }
  g.mult_ = mult;
}

int64_t HnswIndex::remove(const int64_t* ids, int64_t n) {
  int64_t removed = 0;
  for (int64_t i = 0; i < n; ++i) {
    if (!contains(ids[i])) continue;
    impl_->graph->markDelete(static_cast<hnswlib::labeltype>(ids[i]));
    ++removed;
  }
  return removed;
}

SearchResult HnswIndex::search(const float* q, int64_t n, int64_t k) const {
  const bool cosine = metric_ == Metric::kCosine;
  SearchResult r = unfilled_result(n, k, cosine);
  if (size() == 0) return r;
  const auto& g = *impl_->graph;
#pragma omp parallel if (n >= 2)
  {
    std::vector<float> v;
    std::vector<uint16_t> h;
#pragma omp for schedule(dynamic, 1)
    for (int64_t i = 0; i < n; ++i) {
      v.assign(q + i * dim_, q + (i + 1) * dim_);
      if (cosine) normalize_rows(v.data(), 1, dim_);
      const auto found = impl_->nearest(impl_->space.stored(v.data(), h), static_cast<size_t>(k));
      for (size_t j = 0; j < found.size(); ++j) {
        const float d = found[j].first;
        r.scores[static_cast<size_t>(i * k) + j] = cosine ? 1.0f - d : std::sqrt(std::max(0.0f, d));
        r.ids[static_cast<size_t>(i * k) + j] = static_cast<int64_t>(found[j].second);
      }
    }
  }
  return r;
}

SearchResult HnswIndex::search_filtered(const float* q, int64_t n, int64_t k, const IdFilter& filter) const {
  const bool cosine = metric_ == Metric::kCosine;
  SearchResult r = unfilled_result(n, k, cosine);
  const int64_t total = size();
  if (total == 0 || n == 0) return r;
  const auto& g = *impl_->graph;
  // The allowed live rows, as the graph's internal ids: what an exact scan
  // reads, and how selective the filter is.
  std::vector<hnswlib::tableint> allowed;
  if (const std::vector<int64_t>* ids = filter.allowed_ids()) {
    allowed.reserve(ids->size());
    for (int64_t id : *ids) {
      auto it = g.label_lookup_.find(static_cast<hnswlib::labeltype>(id));
      if (it != g.label_lookup_.end() && !g.isMarkedDeleted(it->second)) allowed.push_back(it->second);
    }
  } else {
    for (const auto& [label, internal] : g.label_lookup_)
      if (!g.isMarkedDeleted(internal) && filter.allows(static_cast<int64_t>(label)))
        allowed.push_back(internal);
    std::sort(allowed.begin(), allowed.end());  // the scan reads the storage in order
  }
  const auto a = static_cast<int64_t>(allowed.size());
  if (a == 0) return r;
  const double p = static_cast<double>(a) / static_cast<double>(total);
  const int64_t start = std::min(total, std::max<int64_t>(64, static_cast<int64_t>(std::ceil(4.0 * k / p))));
  auto to_score = [cosine](float d) { return cosine ? 1.0f - d : std::sqrt(std::max(0.0f, d)); };
#pragma omp parallel if (n >= 2)
  {
    std::vector<float> v;
    std::vector<uint16_t> h;
    std::vector<std::pair<float, hnswlib::labeltype>> best;
#pragma omp for schedule(dynamic, 1)
    for (int64_t i = 0; i < n; ++i) {
      v.assign(q + i * dim_, q + (i + 1) * dim_);
      if (cosine) normalize_rows(v.data(), 1, dim_);
      const void* query = impl_->space.stored(v.data(), h);
      float* out_s = r.scores.data() + i * k;
      int64_t* out_i = r.ids.data() + i * k;
      for (int64_t wide = start;; wide = std::min(total, wide * 4)) {
        const int64_t graph_work = std::max<int64_t>(options_.ef_search, wide);
        if (a <= kHnswExactScanFactor * graph_work || wide >= total) {
          // The exact top-k of the allowed rows.
          best.clear();
          best.reserve(allowed.size());
          for (hnswlib::tableint t : allowed)
            best.push_back(
                {g.fstdistfunc_(query, g.getDataByInternalId(t), g.dist_func_param_), g.getExternalLabel(t)});
          const auto m = std::min<int64_t>(k, a);
          std::partial_sort(best.begin(), best.begin() + m, best.end());
          for (int64_t j = 0; j < m; ++j) {
            out_s[j] = to_score(best[static_cast<size_t>(j)].first);
            out_i[j] = static_cast<int64_t>(best[static_cast<size_t>(j)].second);
          }
          break;
        }
        best = impl_->nearest(query, static_cast<size_t>(wide));  // ef = max(ef_search, wide)
        int64_t got = 0, passed = 0;
        for (auto it = best.begin(); it != best.end(); ++it) {
          if (!filter.allows(static_cast<int64_t>(it->second))) continue;
          ++passed;
          if (got >= k) continue;
          out_s[got] = to_score(it->first);
          out_i[got] = static_cast<int64_t>(it->second);
          ++got;
        }
        // A neighbourhood holding far fewer allowed rows than the filter's
        // share p promises is one the filter cuts the query off from: the
        // allowed rows found are the nearest of a few, at its edge, not
        // the best ones. Asked wider until the candidates reach past it.
        const bool cut_off = static_cast<double>(passed) <
                             kHnswCutOffShare * p * static_cast<double>(best.size());
        if (got >= std::min(k, a) && !cut_off) break;
      }
    }
  }
  return r;
}

void HnswIndex::save(const std::filesystem::path& path) const {
  write_atomic_with(path, [&](const std::filesystem::path& tmp) {
    try {
      impl_->graph->saveIndex(tmp.string());
    } catch (const std::exception& e) {
      throw Error("cannot write index '" + path.string() + "': " + e.what());
    }
    std::error_code ec;
    if (!std::filesystem::exists(tmp, ec)) throw Error("cannot write index '" + path.string() + "'");
  });
  nlohmann::json meta = {{"format", "episodic-hnsw-1"},
                         {"dim", dim_},
                         {"metric", to_string(metric_)},
                         {"m", options_.m},
                         {"ef_construction", options_.ef_construction},
                         {"ef_search", options_.ef_search},
                         {"storage", to_string(options_.storage)},
                         {"size", size()},
                         {"bytes", std::filesystem::file_size(path)},
                         {"checksum", hex64(file_checksum(path))}};
  write_file_atomic(path.string() + ".json", meta.dump(1) + "\n");
}

std::unique_ptr<HnswIndex> HnswIndex::load(const std::filesystem::path& path, int64_t dim, Metric metric) {
  const std::string name = path.string();
  const std::filesystem::path meta_path = name + ".json";
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(read_file(meta_path));
  } catch (const std::exception& e) {
    throw Error("cannot read index '" + name + "': its description '" + meta_path.string() +
                "' is missing or unreadable");
  }
  try {
    if (meta.at("format") != "episodic-hnsw-1")
      throw Error("index '" + name + "' is not an hnsw index of this format");
    if (meta.at("dim").get<int64_t>() != dim || meta.at("metric").get<std::string>() != to_string(metric))
      throw Error("index '" + name + "' has dimension " + std::to_string(meta.at("dim").get<int64_t>()) +
                  " and metric " + meta.at("metric").get<std::string>() + ", expected dimension " +
                  std::to_string(dim) + ", " + to_string(metric));
    std::error_code ec;
    const auto bytes = std::filesystem::file_size(path, ec);
    if (ec) throw Error("cannot read index '" + name + "': " + ec.message());
    if (bytes != meta.at("bytes").get<uint64_t>() ||
        hex64(file_checksum(path)) != meta.at("checksum").get<std::string>())
      throw Error("index '" + name + "' is corrupt (size or checksum differs from '" + meta_path.string() +
                  "')");
    HnswOptions o;
    o.m = meta.at("m").get<int64_t>();
    o.ef_construction = meta.at("ef_construction").get<int64_t>();
    o.ef_search = meta.at("ef_search").get<int64_t>();
    // Indexes saved before half storage existed hold float32 vectors.
    o.storage = hnsw_storage_from_string(meta.value("storage", std::string("float32")));
    auto out = std::make_unique<HnswIndex>(dim, metric, o);
    // hnswlib's loading constructor leaves the deletion count uninitialised:
    // an empty graph object is prepared here and loaded into.
    auto g = std::make_unique<hnswlib::HierarchicalNSW<float>>(&out->impl_->space);
    g->num_deleted_ = 0;
    g->cur_element_count = 0;
    g->data_level0_memory_ = nullptr;
    g->linkLists_ = nullptr;
    g->visited_list_pool_ = nullptr;
    try {
      g->loadIndex(name, &out->impl_->space);
    } catch (const std::exception& e) {
      if (g->linkLists_ == nullptr) g->cur_element_count = 0;
      throw Error("cannot read index '" + name + "': " + e.what());
    }
    out->impl_->graph = std::move(g);
    out->impl_->graph->setEf(static_cast<size_t>(o.ef_search));
    if (out->size() != meta.at("size").get<int64_t>())
      throw Error("index '" + name + "' holds " + std::to_string(out->size()) +
                  " vectors, its description says " + std::to_string(meta.at("size").get<int64_t>()));
    return out;
  } catch (const nlohmann::json::exception& e) {
    throw Error("cannot read index '" + name + "': bad description '" + meta_path.string() +
                "': " + e.what());
  }
}

}  // namespace episodic
