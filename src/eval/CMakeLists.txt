# eval: the paper's evaluation — retrieval protocol and metrics, baselines,
# latent structure, PSNR, reports.
#   episodic_eval        torch-free: metrics, folds, protocol, PCA projections,
#                        pixel / SIFT / STIP Fisher-vector baselines.
find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d video ml)

add_library(episodic_eval STATIC
  retrieval_metrics.cc folds.cc projection.cc retrieval.cc latent_structure.cc psnr.cc
  clip_set.cc pixel_baselines.cc fisher.cc sift_features.cc stip_features.cc
  descriptor_baselines.cc)
target_include_directories(episodic_eval PUBLIC ${PROJECT_SOURCE_DIR}/src ${OpenCV_INCLUDE_DIRS})
target_link_libraries(episodic_eval PUBLIC episodic_util episodic_video episodic_viz
                      opencv_core opencv_imgproc opencv_features2d opencv_video opencv_ml
                      Threads::Threads)

episodic_add_test(eval_test
  SOURCES retrieval_metrics_test.cc retrieval_test.cc latent_structure_test.cc psnr_test.cc
          baselines_test.cc test_clips.cc
  LIBS episodic_eval)
