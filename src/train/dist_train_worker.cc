// Test helper: one process of a data-parallel training run on the tiny preset
// and synthetic clips (the multi-process test starts several of these).
// Usage: dist_train_worker OUT_DIR WORLD_SIZE RANK PORT BATCH STEPS
#include <cstdio>
#include <cstdlib>
#include <exception>

#include "model/composite_model.h"
#include "train/test_clips.h"
#include "train/trainer.h"

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: %s OUT_DIR WORLD_SIZE RANK PORT BATCH STEPS\n", argv[0]);
    return 2;
  }
  try {
    episodic::TrainOptions o;
    o.preset = "tiny";
    o.out = argv[1];
    o.distributed.world_size = std::atoi(argv[2]);
    o.distributed.rank = std::atoi(argv[3]);
    o.distributed.master_port = std::atoi(argv[4]);
    o.distributed.timeout_s = 60;
    o.batch = std::atoi(argv[5]);
    o.schedule.steps = std::atoi(argv[6]);
    o.schedule.log_every = 1;
    o.schedule.val_every = 2;
    o.seed = 9;
    o.no_dropout = true;  // the comparison with one process is then sample by sample
    o.data.val_fraction = 0.25;
    const episodic::ModelOptions m = episodic::training_model_options(o);
    episodic::TrainingData data = episodic::testing::moving_square_data(
        16, static_cast<int>(m.frames_in() + m.frames_out()), static_cast<int>(m.image_size()), 4, o.data);
    episodic::TrainHooks hooks;
    hooks.quiet = true;
    episodic::train(o, data, hooks);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dist_train_worker rank %s: error: %s\n", argv[3], e.what());
    return 1;
  }
}
