# service: `episodic serve` — the memory as a long-running HTTP/JSON service
# with a web page. Links the memory's encode path and the robot component,
# never the training code.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET GLOBAL cpp-httplib)
find_package(LibArchive REQUIRED)

# cpp-httplib's task queue on fibers (no libtorch: its test links little).
add_library(episodic_service_fibers STATIC fiber_task_queue.cc)
target_include_directories(episodic_service_fibers PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_service_fibers PUBLIC PkgConfig::HTTPLIB Threads::Threads)

add_library(episodic_service STATIC
  upload.cc
  memory_service.cc
  metrics.cc
  routes.cc
  http_server.cc
  openapi.cc
  web_page.cc)
target_include_directories(episodic_service PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(episodic_service
  PUBLIC episodic_memory_model episodic_robot_act episodic_service_fibers nlohmann_json::nlohmann_json
  PRIVATE PkgConfig::HTTPLIB LibArchive::LibArchive episodic_video
          opencv_core opencv_imgproc opencv_imgcodecs Threads::Threads)

# Many tasks on two workers: park and wake, deadlines, shutdown.
episodic_add_test(fiber_task_queue_test SOURCES fiber_task_queue_test.cc LIBS episodic_service_fibers)

# The service in process: one served act loads the model once.
episodic_add_test(memory_service_test SOURCES memory_service_test.cc
                  LIBS episodic_service episodic_data episodic_model opencv_imgcodecs opencv_imgproc)

# The route table against /v1/openapi.json and docs/api.md, both ways.
episodic_add_test(routes_test SOURCES routes_test.cc LIBS episodic_service nlohmann_json::nlohmann_json)
target_compile_definitions(routes_test PRIVATE EPISODIC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The real server, started by the test on 127.0.0.1 (tiny model, tiny clips).
if(EPISODIC_BUILD_TESTS)
  episodic_add_test(serve_test SOURCES serve_test.cc
                    LIBS episodic_memory_model PkgConfig::HTTPLIB nlohmann_json::nlohmann_json
                         opencv_imgcodecs opencv_imgproc)
  target_compile_definitions(serve_test PRIVATE EPISODIC_BIN="$<TARGET_FILE:episodic>")
  add_dependencies(serve_test episodic)
endif()

# The web page in Debian's headless chromium via puppeteer-core (tests/web).
if(EPISODIC_BUILD_TESTS)
  episodic_add_test(web_page_test SOURCES web_page_test.cc
                    LIBS episodic_memory_model episodic_robot PkgConfig::HTTPLIB opencv_imgcodecs)
  target_compile_definitions(web_page_test PRIVATE EPISODIC_BIN="$<TARGET_FILE:episodic>"
                             EPISODIC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  add_dependencies(web_page_test episodic)
endif()
