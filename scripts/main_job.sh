#!/usr/bin/env bash
# The main job on the built-in default data: makes the synthetic action
# dataset, inspects it and previews it. Later stages (train, memorise, recall,
# evaluate) are added as they land. Output under runs/main/ (or $RUN_DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODIC=${EPISODIC:-build/apps/episodic/episodic}
RUN_DIR=${RUN_DIR:-runs/main}
mkdir -p "$RUN_DIR"
step() { echo; echo "== $* =="; }

step "1. synthetic action dataset -> $RUN_DIR/synth"
"$EPISODIC" dataset synth --out "$RUN_DIR/synth"
