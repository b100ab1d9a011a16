# robot: placeholder until the component lands.
add_library(episodic_robot INTERFACE)
target_include_directories(episodic_robot INTERFACE ${PROJECT_SOURCE_DIR}/src)
