# video: placeholder until the component lands.
add_library(episodic_video INTERFACE)
target_include_directories(episodic_video INTERFACE ${PROJECT_SOURCE_DIR}/src)
