#!/usr/bin/env bash
# Installs the Debian packages episodic needs (only the missing ones) and
# builds it in Release under build/. Safe to re-run; it does only what is missing.
#
#   scripts/setup.sh            install + configure + build
#   BUILD_DIR=out scripts/setup.sh
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}

mapfile -t wanted < <(grep -v -E '^\s*(#|$)' scripts/packages.txt)
missing=()
for p in "${wanted[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${#missing[@]} missing package(s): ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${missing[@]}"
else
  echo "setup: all ${#wanted[@]} packages present"
fi

# The web page test (src/service) drives Debian's chromium with npm's
# puppeteer-core, pinned in tests/web/package-lock.json: node and npm from
# Debian unless a node is installed already, then the pinned modules.
if ! command -v npm >/dev/null 2>&1; then
  echo "setup: installing nodejs and npm"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends nodejs npm
fi
if [ ! -d tests/web/node_modules/puppeteer-core ]; then
  echo "setup: installing the web test's node modules (tests/web)"
  (cd tests/web && npm ci --no-audit --no-fund --loglevel=error)
fi

# Real footage for the robot tests (src/robot/real_footage_test.cc): OpenCV's
# sample videos box.mp4, cup.mp4 and vtest.avi from Debian's opencv-doc,
# downloaded (not installed) and only those three extracted into the build
# tree.
footage="$BUILD_DIR/testdata/opencv-doc"
if [ ! -s "$footage/box.mp4" ] || [ ! -s "$footage/cup.mp4" ] || [ ! -s "$footage/vtest.avi" ]; then
  echo "setup: fetching OpenCV's sample videos (opencv-doc) into $footage"
  work=$(mktemp -d)
  trap 'rm -rf "$work"' EXIT
  (cd "$work" && apt-get download -q opencv-doc >/dev/null)
  deb=$(ls "$work"/opencv-doc_*.deb)
  doc=./usr/share/doc/opencv-doc
  dpkg-deb --fsys-tarfile "$deb" |
    tar -x -C "$work" "$doc/opencv4/html/box.mp4.gz" "$doc/opencv4/html/cup.mp4.gz" "$doc/examples/data/vtest.avi"
  mkdir -p "$footage"
  gunzip -c "$work/$doc/opencv4/html/box.mp4.gz" >"$footage/box.mp4.tmp" && mv "$footage/box.mp4.tmp" "$footage/box.mp4"
  gunzip -c "$work/$doc/opencv4/html/cup.mp4.gz" >"$footage/cup.mp4.tmp" && mv "$footage/cup.mp4.tmp" "$footage/cup.mp4"
  cp "$work/$doc/examples/data/vtest.avi" "$footage/vtest.avi.tmp" && mv "$footage/vtest.avi.tmp" "$footage/vtest.avi"
  rm -rf "$work"
  trap - EXIT
fi

jobs=$(nproc 2>/dev/null || echo 2)
echo "setup: building (Release) in $BUILD_DIR with $jobs jobs"
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR" -j "$jobs"
echo "setup: done — tool at $BUILD_DIR/apps/episodic/episodic"
