# train: placeholder until the component lands.
add_library(episodic_train INTERFACE)
target_include_directories(episodic_train INTERFACE ${PROJECT_SOURCE_DIR}/src)
