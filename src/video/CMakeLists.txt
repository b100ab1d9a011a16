# video: decoding, frame sampling and encoding of clips, and every frame of a
# video for tracking (OpenCV + FFmpeg's libraries). No torch.
find_package(PkgConfig REQUIRED)
pkg_check_modules(LIBAV REQUIRED IMPORTED_TARGET libavformat libavcodec libswscale libavutil)

add_library(episodic_video STATIC read_clip.cc frame_sequence.cc video_writer.cc)
target_include_directories(episodic_video PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_video PUBLIC episodic_util ${OpenCV_LIBS} PRIVATE PkgConfig::LIBAV)

episodic_add_test(video_test SOURCES video_test.cc LIBS episodic_video)
