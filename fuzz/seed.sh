#!/usr/bin/env bash
# Fill fuzz/corpus/<target>/ with the project's real fixtures (run from fuzz/).
set -euo pipefail
cd "$(dirname "$0")"
fx=../tests/fixtures
mkdir -p corpus/{bvh,asf,amc,csv3d,deepmimic,motion_safetensors,weights,checkpoint,manifest} artifacts
cp $fx/mocap_formats/names/*.bvh corpus/bvh/
head -c 20000 $fx/mocap/02_01.bvh > corpus/bvh/cmu_head.bvh
cp $fx/mocap/02.asf $fx/mocap_formats/latin1/latin1.asf corpus/asf/
cp $fx/mocap_formats/latin1/latin1_01.amc corpus/amc/
cp $fx/mocap_formats/deepmimic/humanoid3d_walk.txt corpus/deepmimic/
cp $fx/dstformer_small_weights.safetensors corpus/weights/
# Every row's seeds (CSV, motion safetensors, weights, checkpoint and manifest
# seeds are made by the in-tree suite), with a few cases per row.
(cd .. && STA_TFM_FUZZ_SEEDS="$PWD/fuzz/corpus" STA_TFM_FUZZ_CASES=1 cargo test --release --test fuzz -q)
echo "corpus ready: $(find corpus -type f | wc -l) files"
