# The `episodic` tool. Links every component; the only main() besides bench/.
add_executable(episodic main.cc cmd_dataset.cc cmd_model.cc cmd_train.cc cmd_memory.cc
               cmd_eval.cc cmd_robot.cc cmd_serve.cc cmd_watch.cc)
target_include_directories(episodic PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(episodic PRIVATE episodic_util episodic_video episodic_data episodic_model
                      episodic_train episodic_memory episodic_memory_model episodic_eval_model
                      episodic_robot episodic_robot_act episodic_service episodic_stream episodic_eval_early ${TORCH_LIBRARIES} CLI11::CLI11 nlohmann_json::nlohmann_json)
