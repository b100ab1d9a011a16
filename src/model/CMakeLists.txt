# model: placeholder until the component lands.
add_library(episodic_model INTERFACE)
target_include_directories(episodic_model INTERFACE ${PROJECT_SOURCE_DIR}/src)
