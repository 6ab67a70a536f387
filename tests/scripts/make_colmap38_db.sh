#!/bin/sh
# Generates map-tools/tests/fixtures/colmap38_classic.db: a COLMAP database in the classic
# (<= 3.x) schema, written by a real COLMAP (Debian's colmap 3.8 package), from 3 of the
# lund images (they live in the shared dataset, not in this repository).
#
#   apt-get update && apt-get install -y colmap
#   sh tests/scripts/make_colmap38_db.sh /work/shared/data/lund map-tools/tests/fixtures
#
# 150 SIFT features per image before COLMAP's up-to-2 orientations (283/211/189 kept),
# CPU only, one shared SIMPLE_RADIAL camera, exhaustive matching with geometric
# verification (3 pairs, all UNCALIBRATED here: the 3.8 EXIF focal prior is not trusted).
set -eu
lund=$1
out=$2
work=$(mktemp -d)
mkdir -p "$work/images"
cp "$lund/images/01.jpg" "$lund/images/02.jpg" "$lund/images/03.jpg" "$work/images/"
export QT_QPA_PLATFORM=offscreen
colmap database_creator --database_path "$work/db.db"
colmap feature_extractor --database_path "$work/db.db" --image_path "$work/images" \
  --SiftExtraction.max_num_features 150 --SiftExtraction.use_gpu 0 \
  --ImageReader.single_camera 1 --ImageReader.camera_model SIMPLE_RADIAL
colmap exhaustive_matcher --database_path "$work/db.db" --SiftMatching.use_gpu 0
cp "$work/db.db" "$out/colmap38_classic.db"
rm -r "$work"
# COLMAP 3.8 leaves the database in WAL mode; switch it to the rollback journal so that
# opening it read-only does not create -wal/-shm files beside the committed fixture.
python3 -c "import sqlite3, sys; c = sqlite3.connect(sys.argv[1]); c.execute('PRAGMA journal_mode=DELETE'); c.close()" "$out/colmap38_classic.db"
