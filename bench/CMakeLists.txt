# Benchmarks: each prints a table with its peer side by side. Never run by ctest.

# Latent index: exact (Eigen GEMM) and IVF versus FAISS IndexFlatIP.
find_package(OpenMP REQUIRED COMPONENTS CXX)
add_executable(index_bench index_bench.cc)
target_link_libraries(index_bench PRIVATE episodic_memory OpenMP::OpenMP_CXX)
