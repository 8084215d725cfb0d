#!/usr/bin/env bash
# Regenerates tests/data/CornellBox-Original.gltf and .glb from the OBJ beside them with
# the obj2gltf pinned in package-lock.json (run `npm ci` here first). The files are
# committed, so the tests need no node; this script says how they were made.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
data="$here/../../tests/data"
obj2gltf="$here/node_modules/.bin/obj2gltf"
if [ ! -x "$obj2gltf" ]; then
  echo "convert-cornell: $obj2gltf missing; run 'npm ci' in $here" >&2
  exit 1
fi
"$obj2gltf" -i "$data/CornellBox-Original.obj" -o "$data/CornellBox-Original.gltf"
"$obj2gltf" -i "$data/CornellBox-Original.obj" -o "$data/CornellBox-Original.glb" --binary
