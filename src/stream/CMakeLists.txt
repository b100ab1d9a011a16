# stream: memorise from a long video, a frame folder, a camera or any FFmpeg
# URL — frame sources with a bounded ring buffer and reconnects, the window
# and surprise cutters, the watch loop, and the scores of a watched stream
# against its true boundaries. Links the memory's encode path, never the
# training code.
add_library(episodic_stream STATIC frame_source.cc cutters.cc watch.cc watch_score.cc)
target_include_directories(episodic_stream PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_stream
  PUBLIC episodic_memory_model episodic_memory episodic_video episodic_util Threads::Threads
  PRIVATE ${OpenCV_LIBS})

# Sources, ring buffer, cutters and scores (no model).
episodic_add_test(stream_test SOURCES stream_test.cc LIBS episodic_stream episodic_data)
# `episodic watch` end to end with the tiny model: kill -9 and resume, a live
# TCP stream from ffmpeg as the camera stand-in, Ctrl-C.
episodic_add_test(watch_test RUNS_EPISODIC SOURCES watch_test.cc
                  LIBS episodic_stream episodic_data nlohmann_json::nlohmann_json)
