# testing: what the tests share — temporary folders, starting processes and
# the built `episodic` binary, the Python that computes reference values, tiny synthetic
# clips. Test-only (built with EPISODIC_BUILD_TESTS); util, video, GoogleTest.
add_library(episodic_testing STATIC process.cc episodic_cli.cc python.cc clips.cc)
target_include_directories(episodic_testing PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_testing PUBLIC episodic_util episodic_video GTest::gtest
                      PRIVATE opencv_imgcodecs opencv_imgproc)
# The binary episodic_cli.cc runs; tests that run it say RUNS_EPISODIC in
# episodic_add_test, which makes them depend on it.
target_compile_definitions(episodic_testing PRIVATE EPISODIC_BIN="$<TARGET_FILE:episodic>")
