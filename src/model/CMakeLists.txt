# model: the composite ConvLSTM network, its options and presets, its loss,
# checkpoints, the Clip ↔ tensor conversion and the --device reading. Depends on util, the video Clip struct, libtorch
# and oneDNN (the Winograd convolution's batched matrix products).
add_library(episodic_model STATIC
  layers.cc model_options.cc composite_model.cc composite_loss.cc fused_ops.cc checkpoint.cc clip_tensor.cc
  model_info.cc device.cc)
target_include_directories(episodic_model PUBLIC ${PROJECT_SOURCE_DIR}/src)
# OpenMP: at::parallel_for is an inline OpenMP loop, serial in a file built
# without it.
find_package(OpenMP REQUIRED COMPONENTS CXX)
target_link_libraries(episodic_model PUBLIC episodic_util ${TORCH_LIBRARIES}
                      PRIVATE nlohmann_json::nlohmann_json DNNL::dnnl OpenMP::OpenMP_CXX)
# The gate loops vectorise exp() through libmvec only under -ffast-math; the
# flag is confined to this file (compile-only: no crtfastmath at link time).
set_source_files_properties(fused_ops.cc PROPERTIES COMPILE_OPTIONS "-O3;-ffast-math")

episodic_add_test(model_test
  SOURCES model_test.cc checkpoint_test.cc clip_tensor_test.cc device_test.cc
  LIBS episodic_model)
# Golden values and checkpoints read by the PyTorch reference
# (tests/reference/): about 50 s on 2 cores, so `ctest -L slow`.
episodic_add_test(model_golden_test SOURCES golden_test.cc LIBS episodic_model LABELS slow)
if(TARGET model_golden_test)
  target_compile_definitions(model_golden_test PRIVATE EPISODIC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
