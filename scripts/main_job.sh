#!/usr/bin/env bash
# The main job on the built-in default data, end to end:
#   synthetic action dataset -> inspect -> preview -> train (bounded time)
#   -> memorise the validation split -> recall by clip and by still image
#   -> evaluate (retrieval table with baselines, PSNR) -> report -> robot act.
# Everything lands under runs/main/ (or $RUN_DIR). Re-running reuses what is
# already there (dataset, cache, memory) and trains a fresh model.
#
#   TRAIN_STEPS=2000 TRAIN_MINUTES=8 PRESET=small-32 RECIPE=motion-colour LR=1e-3 scripts/main_job.sh
# The defaults are the best recipe of the recipe bench for a CPU budget
# (docs/recipes.md): its latent retrieves by motion and its decoders beat the
# mean-colour baseline. Training stops at TRAIN_STEPS or after TRAIN_MINUTES,
# whichever comes first.
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODIC=${EPISODIC:-build/apps/episodic/episodic}
RUN_DIR=${RUN_DIR:-runs/main}
TRAIN_MINUTES=${TRAIN_MINUTES:-8}
TRAIN_STEPS=${TRAIN_STEPS:-2000}
PRESET=${PRESET:-small-32}
RECIPE=${RECIPE:-motion-colour}
LR=${LR:-1e-3}
CACHE="$RUN_DIR/cache-$PRESET"
mkdir -p "$RUN_DIR"
step() { echo; echo "== $* =="; }
t0=$(date +%s)

echo "episodic main job: preset $PRESET, recipe $RECIPE, lr $LR, training for $TRAIN_STEPS steps or $TRAIN_MINUTES minutes; output in $RUN_DIR"

step "1. synthetic action dataset -> $RUN_DIR/synth"
"$EPISODIC" dataset synth --out "$RUN_DIR/synth"
# A few new clips (other seed) to query the memory with.
"$EPISODIC" dataset synth --out "$RUN_DIR/queries" --per-class 1 --val-per-class 1 --seed 777

step "2. inspect"
"$EPISODIC" dataset inspect "$RUN_DIR/synth"

step "3. preview -> $RUN_DIR/preview.png"
"$EPISODIC" dataset preview "$RUN_DIR/synth" --out "$RUN_DIR/preview.png"

step "4. train $PRESET (recipe $RECIPE) for $TRAIN_STEPS steps or $TRAIN_MINUTES minutes -> $RUN_DIR/train"
rm -rf "$RUN_DIR/train"
"$EPISODIC" train --data "$RUN_DIR/synth" --preset "$PRESET" --out "$RUN_DIR/train" \
  --steps "$TRAIN_STEPS" --minutes "$TRAIN_MINUTES" --cache "$CACHE" --recipe "$RECIPE" --lr "$LR" --val-every 100
MODEL="$RUN_DIR/train/model.pt"

step "5. memorise the validation split -> $RUN_DIR/memory.db"
rm -f "$RUN_DIR/memory.db" "$RUN_DIR"/memory.db-*
"$EPISODIC" memorize --model "$MODEL" --memory "$RUN_DIR/memory.db" --split validation "$RUN_DIR/synth"
"$EPISODIC" memory info "$RUN_DIR/memory.db"

step "6. recall: a new clip, and a still image of a scene"
query_clip=$(ls "$RUN_DIR"/queries/20bn-something-something-v2/*.webm | head -1)
"$EPISODIC" recall --memory "$RUN_DIR/memory.db" "$query_clip" --picture "$RUN_DIR/recall-clip.png"
ffmpeg -loglevel error -y -i "$query_clip" -frames:v 1 "$RUN_DIR/scene.png"
"$EPISODIC" recall --memory "$RUN_DIR/memory.db" "$RUN_DIR/scene.png" --picture "$RUN_DIR/recall-still.png"

step "7. evaluate: retrieval (model and baselines, 5 folds) and PSNR -> $RUN_DIR/report"
"$EPISODIC" eval retrieval --model "$MODEL" --data "$CACHE" --split validation \
  --baselines all --report "$RUN_DIR/report"
"$EPISODIC" eval psnr --model "$MODEL" --data "$CACHE" --split validation \
  --report "$RUN_DIR/report"

step "8. robot: recall an episode for the still scene and adapt its motion -> $RUN_DIR/act"
"$EPISODIC" act --model "$MODEL" --memory "$RUN_DIR/memory.db" --scene "$RUN_DIR/scene.png" \
  --out "$RUN_DIR/act"

echo
echo "main job done in $(( ($(date +%s) - t0) / 60 )) min. Look at:"
echo "  $RUN_DIR/preview.png            the synthetic dataset"
echo "  $RUN_DIR/train/training.png     training and validation curves"
echo "  $RUN_DIR/recall-clip.png        recall by a clip"
echo "  $RUN_DIR/recall-still.png       recall by a still image"
echo "  $RUN_DIR/report/index.html      retrieval table, similarity matrices, PSNR"
echo "  $RUN_DIR/act/act.png            the recalled motion adapted to the scene"
