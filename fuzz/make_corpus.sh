#!/usr/bin/env bash
# Regenerates the seed corpus of the `map_from_bytes` fuzz target in
# fuzz/corpus/map_from_bytes/ (git-ignored; never commit it):
#   - generated maps (ExampleMap seeds and variants) from fuzz/write_seeds.rs;
#   - the real lund map (~1.1 MB) packed by `map-tools pack`, when the shared dataset is
#     present ($SEMLOC_SHARED, else ../shared or ../../shared relative to the repository,
#     the latter for worktrees under wt/).
# Run from anywhere: bash fuzz/make_corpus.sh
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
shared="${SEMLOC_SHARED:-}"
if [ -z "$shared" ]; then
    shared="$repo/../shared"
    [ -d "$shared" ] || shared="$repo/../../shared"
fi
out="$repo/fuzz/corpus/map_from_bytes"
mkdir -p "$out"

cargo run --quiet --manifest-path "$repo/fuzz/Cargo.toml" --bin write_seeds -- "$out"

lund="$shared/data/lund"
if [ -d "$lund" ]; then
    (cd "$repo" && cargo run --quiet --release -p map-tools -- pack \
        --sfm "$lund/sfm_db" --database "$lund/database.db" -o "$out/lund.semloc")
else
    echo "skipping the lund map: $lund is absent (set SEMLOC_SHARED)" >&2
fi
ls -l "$out"
