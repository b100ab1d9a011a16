# memory: the episodic memory — store (SQLite file or PostgreSQL), latent
# indexes, PCA, recall.
#
# episodic_memory        torch-free: store, index (exact, FAISS IVF, HNSW), PCA,
#                        key frames and their sheets (viz), recall by latent.
# episodic_memory_model  the encode path (memorise, recall by clip or still
#                        image, reconstruct/predict). Links the model, video
#                        and data components, never the training code.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(faiss REQUIRED)
# HNSW graph index: hnswlib (Debian's libhnswlib-dev, header-only).
find_path(HNSWLIB_INCLUDE_DIR hnswlib/hnswlib.h REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
# Batched exact search: cblas_sgemm of the system BLAS (OpenBLAS when installed).
find_package(BLAS REQUIRED)
# The PostgreSQL store: libpqxx (Debian's libpqxx-dev, over libpq).
find_package(PkgConfig REQUIRED)
pkg_check_modules(PQXX REQUIRED IMPORTED_TARGET libpqxx)

add_library(episodic_memory STATIC
  pca.cc
  latent_index.cc
  hnsw_index.cc
  memory_store.cc
  sqlite_store.cc
  pg_store.cc
  memory_copy.cc
  backup.cc
  key_frames.cc
  searcher.cc
  forget.cc
  memory.cc
  episode_json.cc
  alerts.cc)
target_include_directories(episodic_memory PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_include_directories(episodic_memory SYSTEM PRIVATE ${HNSWLIB_INCLUDE_DIR})
target_link_libraries(episodic_memory
  PUBLIC episodic_util episodic_viz nlohmann_json::nlohmann_json
  PRIVATE Eigen3::Eigen faiss OpenMP::OpenMP_CXX BLAS::BLAS SQLite::SQLite3 PkgConfig::PQXX
          opencv_core opencv_imgproc opencv_imgcodecs)

episodic_add_test(pca_test SOURCES pca_test.cc LIBS episodic_memory)
episodic_add_test(latent_index_test SOURCES latent_index_test.cc LIBS episodic_memory)
# One typed suite over both backends; the PostgreSQL half starts a throw-away
# server (memory/testing/pg_server.h) once per process, so it runs as one
# ctest entry (memory_store_test.Postgres) and each SQLite test on its own.
if(EPISODIC_BUILD_TESTS)
  add_executable(memory_store_test memory_store_test.cc)
  target_link_libraries(memory_store_test PRIVATE episodic_memory SQLite::SQLite3
                        GTest::gtest GTest::gtest_main)
  target_compile_definitions(memory_store_test PRIVATE
                             EPISODIC_TESTDATA="${CMAKE_CURRENT_SOURCE_DIR}/testdata")
  gtest_discover_tests(memory_store_test
    TEST_FILTER "-*Postgres*"
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR}
    PROPERTIES LABELS fast
    DISCOVERY_TIMEOUT 120)
  episodic_cost_labels(memory_store_test fast)
  add_test(NAME memory_store_test.Postgres
           COMMAND memory_store_test --gtest_filter=*Postgres*
           WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(memory_store_test.Postgres PROPERTIES LABELS "fast;postgres" TIMEOUT 300)
endif()
episodic_add_test(memory_test SOURCES memory_test.cc LIBS episodic_memory opencv_imgcodecs)
episodic_add_test(searcher_test SOURCES searcher_test.cc LIBS episodic_memory)
episodic_add_test(forget_test SOURCES forget_test.cc LIBS episodic_memory)

add_library(episodic_memory_model STATIC episode_encoder.cc memorize.cc recall.cc
            frames_output.cc)
target_include_directories(episodic_memory_model PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_memory_model
  PUBLIC episodic_memory episodic_model episodic_video episodic_data ${TORCH_LIBRARIES}
  PRIVATE nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)

# The CLI commands that need no model, run as a user runs them.
episodic_add_test(memory_cli_test SOURCES memory_cli_test.cc RUNS_EPISODIC LIBS episodic_memory)

# The encode path end to end (tiny model, tiny synthetic clips).
episodic_add_test(memorize_test SOURCES memorize_test.cc RUNS_EPISODIC
                  LIBS episodic_memory_model nlohmann_json::nlohmann_json opencv_imgcodecs)
