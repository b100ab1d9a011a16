# train: `episodic train` — options, data loading, data-parallel plumbing, the
# training loop and checkpoints. Depends on util, data, model (and viz for the
# chart); nothing but apps/ depends on it.
add_library(episodic_train STATIC
  train_options.cc
  resume.cc
  batch_loader.cc
  clip_cache_source.cc
  metrics_log.cc
  data_parallel.cc
  peer_watch.cc
  run_dir.cc
  training_data.cc
  training_data_cache.cc
  training_chart.cc
  recipe.cc
  pseudo_labels.cc
  trainer.cc)
target_include_directories(episodic_train PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_train PUBLIC episodic_util episodic_viz episodic_data episodic_model
                      ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json Threads::Threads)

# c10d: Gloo is part of every libtorch this project supports (Debian's 1.13
# included); NCCL only where libtorch was built with CUDA and ships its header.
target_compile_definitions(episodic_train PRIVATE USE_C10D_GLOO)
if(TARGET torch_cuda)
  find_path(EPISODIC_NCCL_PG_HEADER torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp
            HINTS ${TORCH_INCLUDE_DIRS})
  if(EPISODIC_NCCL_PG_HEADER)
    target_compile_definitions(episodic_train PRIVATE USE_C10D_NCCL EPISODIC_HAVE_NCCL)
    message(STATUS "episodic_train: data-parallel training with NCCL and Gloo")
  endif()
endif()

episodic_add_test(train_options_test SOURCES train_options_test.cc LIBS episodic_train)
episodic_add_test(batch_loader_test SOURCES batch_loader_test.cc LIBS episodic_train)
episodic_add_test(data_parallel_test SOURCES data_parallel_test.cc LIBS episodic_train)
episodic_add_test(train_run_files_test SOURCES run_files_test.cc LIBS episodic_train)

# End-to-end tests of the training loop (tiny preset, synthetic clips).
add_library(episodic_train_testing STATIC test_clips.cc)
target_link_libraries(episodic_train_testing PUBLIC episodic_train)
episodic_add_test(trainer_test SOURCES trainer_test.cc pseudo_labels_test.cc LIBS episodic_train_testing)
if(EPISODIC_BUILD_TESTS)
  add_executable(dist_train_worker dist_train_worker.cc)
  target_link_libraries(dist_train_worker PRIVATE episodic_train_testing)
endif()
episodic_add_test(data_parallel_train_test SOURCES data_parallel_train_test.cc LIBS episodic_train)
if(TARGET data_parallel_train_test)
  add_dependencies(data_parallel_train_test dist_train_worker)
  target_compile_definitions(data_parallel_train_test PRIVATE
    EPISODIC_DIST_TRAIN_WORKER="$<TARGET_FILE:dist_train_worker>")
endif()

# `episodic train` with several ranks, started as users start it (the CLI).
episodic_add_test(train_cli_test RUNS_EPISODIC SOURCES train_cli_test.cc LIBS episodic_train)
