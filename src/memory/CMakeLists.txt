# memory: placeholder until the component lands.
add_library(episodic_memory INTERFACE)
target_include_directories(episodic_memory INTERFACE ${PROJECT_SOURCE_DIR}/src)
