# The `episodic` tool. Links every component; the only main() besides bench/.
add_executable(episodic main.cc cmd_dataset.cc cmd_train.cc)
target_include_directories(episodic PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(episodic PRIVATE episodic_util episodic_video episodic_data episodic_train
                      ${TORCH_LIBRARIES} CLI11::CLI11)
