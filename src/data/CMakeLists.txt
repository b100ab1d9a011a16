# data: placeholder until the component lands.
add_library(episodic_data INTERFACE)
target_include_directories(episodic_data INTERFACE ${PROJECT_SOURCE_DIR}/src)
