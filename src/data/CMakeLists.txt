# data: dataset layouts → one clip list, the synthetic action dataset, previews
# and the clip cache. Depends on video, util and viz (the preview sheet); no torch.
add_library(episodic_data STATIC
  clip_list.cc dataset_20bn.cc dataset_activitynet.cc dataset_generic.cc clip_cache.cc cache_lock.cc
  synth.cc synth_dataset.cc synth_long.cc preview.cc)
target_include_directories(episodic_data PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_data PUBLIC episodic_video episodic_util episodic_viz nlohmann_json::nlohmann_json)

episodic_add_test(data_test SOURCES clip_list_test.cc clip_cache_test.cc synth_test.cc
  LIBS episodic_data)
