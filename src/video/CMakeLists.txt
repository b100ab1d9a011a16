# video: decoding, frame sampling and encoding of clips (OpenCV + ffmpeg). No torch.
add_library(episodic_video STATIC read_clip.cc video_writer.cc)
target_include_directories(episodic_video PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_video PUBLIC episodic_util ${OpenCV_LIBS})

episodic_add_test(video_test SOURCES video_test.cc LIBS episodic_video)
