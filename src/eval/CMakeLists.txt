# eval: the paper's evaluation — retrieval protocol and metrics, baselines,
# latent structure, PSNR, reports.
#   episodic_eval        torch-free: metrics, folds, protocol, PCA projections
#                        (memory/pca.h), pixel / SIFT / STIP Fisher-vector
#                        baselines, dataset splits, result files, reports.
#   episodic_eval_torch  the composite-LSTM baseline (libtorch only).
#   episodic_eval_model  latents and PSNR of a trained CompositeModel, the
#                        supervised peers of the recipe bench (LDA, 3-D CNN), and the
#                        `eval retrieval|psnr` pipelines (evaluation.h).
find_package(OpenCV REQUIRED COMPONENTS core imgproc features2d video ml)

add_library(episodic_eval STATIC
  retrieval_metrics.cc folds.cc projection.cc retrieval.cc latent_structure.cc psnr.cc
  clip_set.cc pixel_baselines.cc fisher.cc sift_features.cc stip_features.cc
  descriptor_baselines.cc npy_reader.cc dataset_clip_set.cc report.cc retrieval_run.cc
  psnr_run.cc)
target_include_directories(episodic_eval PUBLIC ${PROJECT_SOURCE_DIR}/src ${OpenCV_INCLUDE_DIRS})
target_link_libraries(episodic_eval
  PUBLIC episodic_util episodic_video episodic_data episodic_memory episodic_viz
         opencv_core opencv_imgproc opencv_features2d opencv_video opencv_ml Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json)

add_library(episodic_eval_torch STATIC composite_lstm.cc)
target_link_libraries(episodic_eval_torch PUBLIC episodic_eval ${TORCH_LIBRARIES})

add_library(episodic_eval_model STATIC model_eval.cc evaluation.cc supervised_peers.cc)
target_link_libraries(episodic_eval_model PUBLIC episodic_eval_torch episodic_model ${TORCH_LIBRARIES})

episodic_add_test(eval_test
  SOURCES retrieval_metrics_test.cc retrieval_test.cc latent_structure_test.cc psnr_test.cc
          baselines_test.cc npy_reader_test.cc test_clips.cc
  LIBS episodic_eval)
episodic_add_test(eval_report_test SOURCES report_test.cc test_clips.cc
  LIBS episodic_eval episodic_viz_browser)
episodic_add_test(eval_lstm_test SOURCES composite_lstm_test.cc LIBS episodic_eval_torch)

# The command line end to end (runs the built `episodic` binary).
episodic_add_test(eval_cli_test SOURCES cli_test.cc test_clips.cc RUNS_EPISODIC
  LIBS episodic_eval episodic_viz)
episodic_add_test(eval_model_test SOURCES model_eval_test.cc supervised_peers_test.cc test_clips.cc
  LIBS episodic_eval_model)

# Early recall (`eval early`): retrieval from the first part of each clip.
add_library(episodic_eval_early STATIC early_recall.cc)
target_link_libraries(episodic_eval_early PUBLIC episodic_eval_model PRIVATE nlohmann_json::nlohmann_json)
episodic_add_test(eval_early_test SOURCES early_recall_test.cc LIBS episodic_eval_early)
