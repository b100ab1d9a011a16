# eval: placeholder until the component lands.
add_library(episodic_eval INTERFACE)
target_include_directories(episodic_eval INTERFACE ${PROJECT_SOURCE_DIR}/src)
