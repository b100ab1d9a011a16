# robot: from a recalled episode to a robot motion — the moving object's
# trajectory in a video (OpenCV), dynamic movement primitives, adaptation to a
# scene and the outputs a robot stack reads.
#   episodic_robot      torch-free: util, video (frames), viz (the act picture), OpenCV.
#   episodic_robot_act  the `act` pipeline (act.h): joins robot to the
#                       memory's recall path; never links the training code.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs videoio video tracking features2d calib3d)

add_library(episodic_robot STATIC
  object_trajectory.cc
  camera_motion.cc
  object_motion.cc
  object_match.cc
  act_eval.cc
  dmp.cc
  scene_object.cc
  motion_plan.cc
  plan_output.cc)
target_include_directories(episodic_robot PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_robot PUBLIC episodic_util episodic_video episodic_viz ${OpenCV_LIBS}
                      nlohmann_json::nlohmann_json)

add_library(episodic_robot_act STATIC act.cc)
target_link_libraries(episodic_robot_act PUBLIC episodic_robot episodic_memory_model)

episodic_add_test(robot_trajectory_test SOURCES object_trajectory_test.cc LIBS episodic_robot)
episodic_add_test(robot_dmp_test SOURCES dmp_test.cc LIBS episodic_robot)
episodic_add_test(robot_plan_test SOURCES motion_plan_test.cc LIBS episodic_robot)

# `episodic act` end to end, and the library call behind it: about 75 s on
# 2 cores (a memory built by the CLI, then three recalls), so `ctest -L slow`.
episodic_add_test(robot_act_test SOURCES act_test.cc RUNS_EPISODIC LABELS slow
                  LIBS episodic_robot_act episodic_model nlohmann_json::nlohmann_json)

# The flow tracker, the camera motion and the appearance match on clips of
# the synthetic generator (data/synth.h).
episodic_add_test(robot_flow_test SOURCES object_motion_test.cc LIBS episodic_robot episodic_data)
# `eval act` on a small synthetic dataset written by the generator.
episodic_add_test(robot_act_eval_test SOURCES act_eval_test.cc LIBS episodic_robot episodic_data
                  nlohmann_json::nlohmann_json)
# OpenCV's sample videos (opencv-doc, fetched by scripts/setup.sh into the
# build tree) against the hand annotations in testdata/real_footage.csv;
# skipped with a message where the videos are absent.
episodic_add_test(robot_real_footage_test SOURCES real_footage_test.cc LIBS episodic_robot)
target_compile_definitions(robot_real_footage_test PRIVATE
  EPISODIC_OPENCV_DOC_DIR="${PROJECT_BINARY_DIR}/testdata/opencv-doc"
  EPISODIC_REAL_FOOTAGE_CSV="${CMAKE_CURRENT_SOURCE_DIR}/testdata/real_footage.csv")
# The same footage through the command-line tool: memorise 2-second
# episodes, recall from a still, act; watch the 80-second vtest.avi. Slow.
episodic_add_test(robot_real_footage_cli_test SOURCES real_footage_cli_test.cc RUNS_EPISODIC LABELS slow
                  LIBS episodic_model episodic_memory_model nlohmann_json::nlohmann_json)
target_compile_definitions(robot_real_footage_cli_test PRIVATE
  EPISODIC_OPENCV_DOC_DIR="${PROJECT_BINARY_DIR}/testdata/opencv-doc")
