# memory: the episodic memory — SQLite store, latent indexes, PCA, recall.
#
# episodic_memory        torch-free: store, index (exact + FAISS IVF), PCA,
#                        key frames, recall by latent.
# episodic_memory_model  the encode path (memorise, recall by clip or still
#                        image, reconstruct/predict). Links the model, video
#                        and data components, never the training code.
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(faiss REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
# Batched exact search: cblas_sgemm of the system BLAS (OpenBLAS when installed).
find_package(BLAS REQUIRED)

add_library(episodic_memory STATIC
  pca.cc
  latent_index.cc
  memory_store.cc
  key_frames.cc
  memory.cc)
target_include_directories(episodic_memory PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_memory
  PUBLIC episodic_util
  PRIVATE Eigen3::Eigen faiss OpenMP::OpenMP_CXX BLAS::BLAS SQLite::SQLite3
          nlohmann_json::nlohmann_json opencv_core opencv_imgproc opencv_imgcodecs)

episodic_add_test(pca_test SOURCES pca_test.cc LIBS episodic_memory)
episodic_add_test(latent_index_test SOURCES latent_index_test.cc LIBS episodic_memory)
episodic_add_test(memory_store_test SOURCES memory_store_test.cc
                  LIBS episodic_memory SQLite::SQLite3)
episodic_add_test(memory_test SOURCES memory_test.cc LIBS episodic_memory opencv_imgcodecs)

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
