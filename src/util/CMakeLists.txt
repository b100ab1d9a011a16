# util: errors, atomic files, progress, PSNR, .npy files, seeded random
# numbers, a parallel loop, the allocator's tuning, the stop signal (Ctrl-C). Depends on nothing in the project.
add_library(episodic_util STATIC file_util.cc memory_tuning.cc npy.cc progress.cc psnr.cc stop_signal.cc
            strings.cc)
target_include_directories(episodic_util PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_util PUBLIC Threads::Threads)

episodic_add_test(util_test SOURCES util_test.cc LIBS episodic_util)
