# viz: charts, heatmaps, image grids and HTML reports as files people look at.
# Depends on util and OpenCV only (no libtorch), so every component may use it.
add_library(episodic_viz STATIC draw_util.cc line_chart.cc heatmap.cc image_grid.cc table.cc
            html_report.cc)
target_include_directories(episodic_viz PUBLIC ${PROJECT_SOURCE_DIR}/src ${OpenCV_INCLUDE_DIRS})
target_link_libraries(episodic_viz PUBLIC episodic_util opencv_core opencv_imgproc opencv_imgcodecs)

# Test support: page rendering in headless Chromium (used by viz and eval tests).
add_library(episodic_viz_browser STATIC headless_browser.cc)
target_link_libraries(episodic_viz_browser PUBLIC episodic_util)

episodic_add_test(viz_test SOURCES viz_test.cc LIBS episodic_viz)
episodic_add_test(viz_report_test SOURCES html_report_test.cc LIBS episodic_viz episodic_viz_browser)
