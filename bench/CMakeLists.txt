# Benchmarks: each prints a table with its peer side by side. Never run by ctest.

# Clip decoding + sampling beside `ffmpeg -f null` (data component).
add_executable(decode_bench decode_bench.cc)
target_link_libraries(decode_bench PRIVATE episodic_video episodic_data)
