# Benchmarks: each prints a table with its peer side by side. Never run by ctest.

# Clip decoding + sampling beside `ffmpeg -f null` (data component).
add_executable(decode_bench decode_bench.cc)
target_link_libraries(decode_bench PRIVATE episodic_video episodic_data)

# model: C++ network vs the Python PyTorch reference (bench/model_bench.py).
add_executable(model_bench model_bench.cc)
target_link_libraries(model_bench PRIVATE episodic_model episodic_train CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(model_bench PRIVATE EPISODIC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Latent index: exact (Eigen GEMM) and IVF versus FAISS IndexFlatIP.
find_package(OpenMP REQUIRED COMPONENTS CXX)
add_executable(index_bench index_bench.cc)
target_link_libraries(index_bench PRIVATE episodic_memory OpenMP::OpenMP_CXX)

# train: every training recipe for the same CPU budget, scored by retrieval and PSNR.
add_executable(recipe_bench recipe_bench.cc)
target_link_libraries(recipe_bench PRIVATE episodic_train episodic_eval_model CLI11::CLI11 nlohmann_json::nlohmann_json)

# memory: the SQLite file against a PostgreSQL server (memorise, recall, followers).
add_executable(memory_store_bench memory_store_bench.cc)
target_link_libraries(memory_store_bench PRIVATE episodic_memory CLI11::CLI11)

# service: `episodic serve` under load on loopback beside the CLI recall per query.
# It starts the built `episodic` through src/testing (built with the tests).
if(TARGET episodic_testing)
  add_executable(serve_bench serve_bench.cc)
  target_link_libraries(serve_bench PRIVATE episodic_memory_model episodic_service episodic_testing
                        PkgConfig::HTTPLIB CLI11::CLI11 nlohmann_json::nlohmann_json opencv_imgcodecs
                        opencv_imgproc)
  add_dependencies(serve_bench episodic)
endif()

# memory: memorize (decode overlapped with encode) beside decode alone and encode alone.
add_executable(memorize_bench memorize_bench.cc)
target_link_libraries(memorize_bench PRIVATE episodic_memory_model)

# memory: filtered recall through the recall engine, every index kind beside exact filtered search.
add_executable(filter_bench filter_bench.cc)
target_link_libraries(filter_bench PRIVATE episodic_memory OpenMP::OpenMP_CXX)

# memory: a long-lived memory's upkeep (forget and vacuum) on both stores.
add_executable(lifecycle_bench lifecycle_bench.cc)
target_link_libraries(lifecycle_bench PRIVATE episodic_memory CLI11::CLI11)
