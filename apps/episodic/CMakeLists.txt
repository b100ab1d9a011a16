# The `episodic` tool. Links every component; the only main() besides bench/.
add_executable(episodic main.cc cmd_dataset.cc cmd_memory.cc)
target_include_directories(episodic PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(episodic PRIVATE episodic_util episodic_video episodic_data
                      ${TORCH_LIBRARIES} CLI11::CLI11)
target_link_libraries(episodic PRIVATE episodic_memory_model nlohmann_json::nlohmann_json)
