#!/usr/bin/env bash
# The main job on the built-in default data, end to end:
#   realistic synthetic action dataset -> inspect -> preview -> train (TRAIN_STEPS steps,
#   then DECODER_STEPS of the decoders alone on three times the clips, the encoder frozen)
#   -> memorise the validation split -> recall by clip and by still image
#   -> evaluate (retrieval table with baselines, PSNR, early recall, still frames by object)
#   -> watch two long videos (episodes cut by windows and by surprise) -> report -> robot act.
# Everything lands under runs/main/ (or $RUN_DIR). Re-running reuses what is
# already there (dataset, cache, memory) and trains a fresh model.
#
#   TRAIN_STEPS=8000 TRAIN_MINUTES=30 DECODER_STEPS=1500 PRESET=small-32 RECIPE=motion-neighbours LR=1e-3 \
#     scripts/main_job.sh
# BASELINES (default all) picks the descriptor baselines of the retrieval table
# (e.g. BASELINES=frame-diff,frame-diff-norm for a quick run); LONG_CLIPS the
# clips in each of the two long videos that step 9 watches.
# The defaults are the recipe chosen by the recipe bench on the realistic
# tuning split (docs/recipes.md). The data is `dataset synth --realistic
# --held-out` (SYNTH_FLAGS): photographs, lighting drift, noise, camera shake
# and pan, hands, clutter, 160x120 frames; its validation split, on which the
# job reports, comes from photographs, shapes and seeds that no recipe was
# tuned on (the training split is the tuning dataset's). SYNTH_FLAGS="" runs
# on the clean synthetic data instead.
# Training has two stages (docs/recipes.md, Appendix B): the whole model for
# TRAIN_STEPS on the dataset's 720 training clips, which gives the latent;
# then, from those weights with the encoder frozen (the latent unchanged),
# the decoders alone for DECODER_STEPS on 2,160 training clips of the same
# generator (MORE_PER_CLASS per class; no label is read by either stage):
# on 720 clips the decoders overfit and predict below copying the last
# frame. DECODER_STEPS=0 skips the second stage.
# Training stops at TRAIN_STEPS. TRAIN_MINUTES is only a safety cap: when it
# stops training first, the job says so in a clear line, at the end, and in
# the report (section "Training"), because the numbers are then those of a
# shorter run.
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODIC=${EPISODIC:-build/apps/episodic/episodic}
RUN_DIR=${RUN_DIR:-runs/main}
TRAIN_MINUTES=${TRAIN_MINUTES:-30}
TRAIN_STEPS=${TRAIN_STEPS:-8000}
DECODER_STEPS=${DECODER_STEPS:-1500}
DECODER_MINUTES=${DECODER_MINUTES:-10}
MORE_PER_CLASS=${MORE_PER_CLASS:-180}
PRESET=${PRESET:-small-32}
RECIPE=${RECIPE:-motion-neighbours}
LR=${LR:-1e-3}
LONG_CLIPS=${LONG_CLIPS:-12}
BASELINES=${BASELINES:-all}
SYNTH_FLAGS=${SYNTH_FLAGS---realistic --held-out}
BASELINE_SIZE=${BASELINE_SIZE:-$([ -n "$SYNTH_FLAGS" ] && echo 160x120 || echo 128x128)}
DATA="$RUN_DIR/synth${SYNTH_FLAGS:+-realistic}"
CACHE="$RUN_DIR/cache-$PRESET${SYNTH_FLAGS:+-realistic}"
DATA_MORE="$DATA-$MORE_PER_CLASS"
CACHE_MORE="$CACHE-$MORE_PER_CLASS"
mkdir -p "$RUN_DIR"
step() { echo; echo "== $* =="; }
t0=$(date +%s)

echo "episodic main job: preset $PRESET, recipe $RECIPE, lr $LR, training for $TRAIN_STEPS steps (safety cap $TRAIN_MINUTES minutes) then the decoders for $DECODER_STEPS, data flags '${SYNTH_FLAGS}'; output in $RUN_DIR"

step "1. synthetic action dataset ($SYNTH_FLAGS) -> $DATA"
# shellcheck disable=SC2086  # SYNTH_FLAGS is a list of flags
"$EPISODIC" dataset synth $SYNTH_FLAGS --out "$DATA"
# A few new clips (other seed) to query the memory with.
# shellcheck disable=SC2086
"$EPISODIC" dataset synth $SYNTH_FLAGS --out "$RUN_DIR/queries${SYNTH_FLAGS:+-realistic}" --per-class 1 --val-per-class 1 --seed 777
QUERIES="$RUN_DIR/queries${SYNTH_FLAGS:+-realistic}"
if [ "$DECODER_STEPS" -gt 0 ]; then
  # The decoders' clips: the same generator and families, three times the
  # training clips (the validation clips are the same).
  # shellcheck disable=SC2086
  "$EPISODIC" dataset synth $SYNTH_FLAGS --out "$DATA_MORE" --per-class "$MORE_PER_CLASS" --val-per-class 15
fi

step "2. inspect"
"$EPISODIC" dataset inspect "$DATA"

step "3. preview -> $RUN_DIR/preview.png"
"$EPISODIC" dataset preview "$DATA" --out "$RUN_DIR/preview.png"

step "4. train $PRESET (recipe $RECIPE) for $TRAIN_STEPS steps (cap $TRAIN_MINUTES minutes) -> $RUN_DIR/train"
rm -rf "$RUN_DIR/train"
"$EPISODIC" train --data "$DATA" --preset "$PRESET" --out "$RUN_DIR/train" \
  --steps "$TRAIN_STEPS" --minutes "$TRAIN_MINUTES" --cache "$CACHE" --recipe "$RECIPE" --lr "$LR" \
  --val-every "$(( TRAIN_STEPS > 2000 ? TRAIN_STEPS / 2 : 100 ))"
MODEL="$RUN_DIR/train/model.pt"
# Did the minutes cap stop training before its steps? (a "stop" record in metrics.jsonl)
CUT_SHORT=""
if stop=$(grep '"kind":"stop"' "$RUN_DIR/train/metrics.jsonl"); then
  reached=$(sed -n 's/.*"step":\([0-9]*\).*/\1/p' <<<"$stop")
  CUT_SHORT="TRAINING CUT SHORT: the $TRAIN_MINUTES-minute safety cap stopped training at step $reached of $TRAIN_STEPS; every number below is that of a shorter run (the machine was slower than planned: rerun on an idle machine or raise TRAIN_MINUTES)"
  echo
  echo "!! $CUT_SHORT"
fi
if [ "$DECODER_STEPS" -gt 0 ]; then
  step "4b. train the decoders alone (encoder frozen) for $DECODER_STEPS steps on $MORE_PER_CLASS clips per class -> $RUN_DIR/train-decoders"
  rm -rf "$RUN_DIR/train-decoders"
  "$EPISODIC" train --data "$DATA_MORE" --cache "$CACHE_MORE" --preset "$PRESET" --out "$RUN_DIR/train-decoders" \
    --init-from "$MODEL" --freeze-encoder --steps "$DECODER_STEPS" --minutes "$DECODER_MINUTES" \
    --recipe "$RECIPE" --lr "$LR" --val-every 500
  if stop=$(grep '"kind":"stop"' "$RUN_DIR/train-decoders/metrics.jsonl"); then
    reached=$(sed -n 's/.*"step":\([0-9]*\).*/\1/p' <<<"$stop")
    CUT_SHORT="${CUT_SHORT:+$CUT_SHORT; }DECODERS CUT SHORT: the $DECODER_MINUTES-minute safety cap stopped the decoders at step $reached of $DECODER_STEPS"
    echo
    echo "!! $CUT_SHORT"
  fi
  MODEL="$RUN_DIR/train-decoders/model.pt"
fi

step "5. memorise the validation split -> $RUN_DIR/memory.db"
rm -f "$RUN_DIR/memory.db" "$RUN_DIR"/memory.db-*
"$EPISODIC" memorize --model "$MODEL" --memory "$RUN_DIR/memory.db" --split validation "$DATA"
"$EPISODIC" memory info "$RUN_DIR/memory.db"

step "6. recall: a new clip, and a still image of a scene"
query_clip=$(ls "$QUERIES"/20bn-something-something-v2/*.webm | head -1)
"$EPISODIC" recall --memory "$RUN_DIR/memory.db" "$query_clip" --picture "$RUN_DIR/recall-clip.png"
ffmpeg -loglevel error -y -i "$query_clip" -frames:v 1 "$RUN_DIR/scene.png"
"$EPISODIC" recall --memory "$RUN_DIR/memory.db" "$RUN_DIR/scene.png" --picture "$RUN_DIR/recall-still.png"

step "7. evaluate: retrieval (model and baselines, 5 folds) and PSNR -> $RUN_DIR/report"
# Baselines twice: on the model's input frames, and on the clips' own frames
# at their own resolution (BASELINE_SIZE, the videos' size), as the paper did.
"$EPISODIC" eval retrieval --model "$MODEL" --data "$CACHE" --split validation \
  --baselines "$BASELINES" --baseline-data "$DATA" --baseline-size "$BASELINE_SIZE" --report "$RUN_DIR/report"
"$EPISODIC" eval psnr --model "$MODEL" --data "$CACHE" --split validation \
  --report "$RUN_DIR/report"
# The training run's facts as a report section, with the cut, if any, first.
steps_done=$(grep '"kind":"train"' "$RUN_DIR/train/metrics.jsonl" | tail -1 | sed -n 's/.*"step":\([0-9]*\).*/\1/p')
mkdir -p "$RUN_DIR/report/sections"
cp "$RUN_DIR/train/training.png" "$RUN_DIR/report/training.png"
training_md="${CUT_SHORT:+**$CUT_SHORT**\n\n}| stage | preset | recipe | lr | steps asked | steps trained | safety cap (min) | data |\n|---|---|---|--:|--:|--:|--:|---|\n| the whole model | $PRESET | $RECIPE | $LR | $TRAIN_STEPS | $steps_done | $TRAIN_MINUTES | dataset synth $SYNTH_FLAGS |"
training_images='{"path": "training.png", "caption": "training and validation curves"}'
if [ "$DECODER_STEPS" -gt 0 ]; then
  dec_done=$(grep '"kind":"train"' "$RUN_DIR/train-decoders/metrics.jsonl" | tail -1 | sed -n 's/.*"step":\([0-9]*\).*/\1/p')
  cp "$RUN_DIR/train-decoders/training.png" "$RUN_DIR/report/training-decoders.png"
  training_md="$training_md\n| the decoders alone, encoder frozen | $PRESET | $RECIPE | $LR | $DECODER_STEPS | $dec_done | $DECODER_MINUTES | dataset synth $SYNTH_FLAGS --per-class $MORE_PER_CLASS --val-per-class 15 |"
  training_images="$training_images, {\"path\": \"training-decoders.png\", \"caption\": \"the decoders' stage\"}"
fi
printf '{"title": "Training", "order": 5, "markdown": "%s", "images": [%s]}\n' \
  "$training_md" "$training_images" > "$RUN_DIR/report/sections/training.json"

step "7b. prediction sheets: a held-out clip and real footage -> $RUN_DIR/predict-*"
# The predictor against the two baselines on single clips: one validation
# clip, and 2 seconds of OpenCV's box.mp4 (hands moving a box on a table;
# scripts/setup.sh extracts it from Debian's opencv-doc) when it is there.
predict_md="Ground truth (top row) and the model's frames (bottom row); PSNR per frame in dB against the two baselines (docs/evaluation.md).\n\n"
predict_images=""
val_id=$(sed -n 's/.*"id": "\([0-9]*\)".*/\1/p' "$DATA/something-something-v2-validation.json" | head -1)
val_clip="$DATA/20bn-something-something-v2/$val_id.webm"
predict_sheet() {  # name, clip, caption
  "$EPISODIC" predict --model "$MODEL" "$2" --out "$RUN_DIR/predict-$1" | tee "$RUN_DIR/predict-$1.txt"
  cp "$RUN_DIR/predict-$1/prediction.png" "$RUN_DIR/report/predict-$1.png"
  predict_md="$predict_md**$3**\n\n\`\`\`\n$(grep PSNR "$RUN_DIR/predict-$1.txt" | sed 's/$/\\n/' | tr -d '\n')\`\`\`\n\n"
  predict_images="$predict_images${predict_images:+, }{\"path\": \"predict-$1.png\", \"caption\": \"$3\"}"
}
predict_sheet validation "$val_clip" "held-out validation clip $(basename "$val_clip")"
BOX=${BOX_VIDEO:-build/testdata/opencv-doc/box.mp4}
if [ -s "$BOX" ]; then
  ffmpeg -loglevel error -y -ss 3 -t 2 -i "$BOX" -an "$RUN_DIR/box-2s.mp4"
  predict_sheet box "$RUN_DIR/box-2s.mp4" "real footage: 2 s of OpenCV's box.mp4 (from 3 s)"
fi
printf '{"title": "Prediction sheets", "order": 32, "markdown": "%s", "images": [%s]}\n' "$predict_md" "$predict_images" \
  > "$RUN_DIR/report/sections/predict.json"

step "8. early recall: queries cut to their first rho, and one still frame -> $RUN_DIR/report"
"$EPISODIC" eval early --model "$MODEL" --data "$DATA" --split validation --out "$RUN_DIR/report"

step "8b. still frames recalled by object (the robot's still-scene query) -> $RUN_DIR/report"
"$EPISODIC" eval still --model "$MODEL" --data "$DATA" --split validation --out "$RUN_DIR/report"

step "9. a stream: watch long videos of validation clips back to back, cut by windows and by surprise -> $RUN_DIR/stream"
LONG="$RUN_DIR/stream/videos"
# shellcheck disable=SC2086
"$EPISODIC" dataset synth $SYNTH_FLAGS --out "$LONG" --long "$LONG_CLIPS" --long-videos 2 --seed 5
rm -f "$RUN_DIR"/stream/*.db "$RUN_DIR"/stream/*.db-*
# The labelled episodes the stream's episodes are recalled among (train) and
# the offline clips of the same classes (validation), as eval watch scores them.
"$EPISODIC" memorize --model "$MODEL" --memory "$RUN_DIR/stream/labelled.db" "$DATA"
rtf_md=""
for cut in window surprise; do
  cp "$RUN_DIR/stream/labelled.db" "$RUN_DIR/stream/$cut.db"
  for video in "$LONG"/long-*.webm; do
    line=$("$EPISODIC" watch "$video" --model "$MODEL" --memory "$RUN_DIR/stream/$cut.db" --cut "$cut" --window 3 | tail -1)
    echo "$line"
    rtf_md="$rtf_md| \`--cut $cut\` | $(basename "$video") | $(sed -n 's/.*; \([0-9.]*\)x real time.*/\1/p' <<<"$line")× |\n"
  done
done
"$EPISODIC" eval watch --truth "$LONG" --memory "$RUN_DIR/stream/window.db" --memory "$RUN_DIR/stream/surprise.db" \
  --report "$RUN_DIR/report"
printf '{"title": "Watching: real-time factor", "order": 36, "markdown": "%s"}\n' \
  "Seconds of stream per second of wall time on this machine (above 1: faster than the video plays).\n\n| cut | video | real-time factor |\n|---|---|--:|\n$rtf_md" \
  > "$RUN_DIR/report/sections/watch-speed.json"
"$EPISODIC" report "$RUN_DIR/report" > /dev/null

step "10. robot: recall an episode for the still scene and adapt its motion -> $RUN_DIR/act"
"$EPISODIC" act --model "$MODEL" --memory "$RUN_DIR/memory.db" --scene "$RUN_DIR/scene.png" \
  --out "$RUN_DIR/act"

echo
[ -n "$CUT_SHORT" ] && echo "!! $CUT_SHORT" && echo
echo "main job done in $(( ($(date +%s) - t0) / 60 )) min. Look at:"
echo "  $RUN_DIR/preview.png            the synthetic dataset"
echo "  $RUN_DIR/train/training.png     training and validation curves"
echo "  $RUN_DIR/recall-clip.png        recall by a clip"
echo "  $RUN_DIR/recall-still.png       recall by a still image"
echo "  $RUN_DIR/report/index.html      retrieval table, similarity matrices, PSNR, early recall, watching"
echo "  $RUN_DIR/act/act.png            the recalled motion adapted to the scene"
