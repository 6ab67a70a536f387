"""Generate the small feature fixtures of map-tools/tests/import_*.rs.

Run from the repository root with a Python that has h5py, numpy and kapture:
    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install h5py numpy kapture
    /tmp/venv/bin/python tests/scripts/make_import_fixtures.py map-tools/tests/fixtures

Every value is a simple formula of its indices, repeated in the Rust tests, and exactly
representable in float16, so the tests compare exact numbers.

Writes:
- hloc/features.h5: local features exactly as hloc's extract_features.py writes them
  (h5py.File(path, 'a', libver='latest'), one group per image name, nested for names
  with '/', datasets keypoints (N x 2), descriptors (D x N), scores (N), image_size,
  the keypoints' 'uncertainty' attribute; float32 arrays become float16 with as_half).
- hloc/global-feats.h5: hloc global features (<name>/global_descriptor, image_size).
- npy/global.npy (+ _names.txt), float64 / float16 variants, and invalid dtype / shape.
- kapture/reconstruction/global_features/netvlad/: written with kapture.io writers.
- labels/: label PNGs (8-bit gray, palette, RGB, 16-bit) written by hand-rolled zlib PNG
  encoding so no imaging library is needed.
"""
import os
import struct
import sys
import zlib

import h5py
import numpy as np

out = sys.argv[1] if len(sys.argv) > 1 else "map-tools/tests/fixtures"

# ---------------------------------------------------------------- hloc local features
DIM = 16


def local_pred(count):
    n = np.arange(count, dtype=np.float32)
    keypoints = np.stack([n * 10 + 0.25, n * 5 + 0.75], axis=1).astype(np.float32)
    # descriptors are D x N in hloc: column n is keypoint n's descriptor.
    descriptors = np.array(
        [[(i * DIM + d) / 64.0 for i in range(count)] for d in range(DIM)], dtype=np.float32
    )
    scores = (n / 8.0).astype(np.float32)
    return {
        "keypoints": keypoints,
        "descriptors": descriptors,
        "scores": scores,
        "image_size": np.array([1024, 768]),
    }


def write_hloc_local(path, name, pred, as_half):
    # The same steps as hloc/extract_features.py.
    if as_half:
        for k in pred:
            dt = pred[k].dtype
            if (dt == np.float32) and (dt != np.float16):
                pred[k] = pred[k].astype(np.float16)
    with h5py.File(str(path), "a", libver="latest") as fd:
        if name in fd:
            del fd[name]
        grp = fd.create_group(name)
        for k, v in pred.items():
            grp.create_dataset(k, data=v)
        grp["keypoints"].attrs["uncertainty"] = 1.0


os.makedirs(f"{out}/hloc", exist_ok=True)
local_path = f"{out}/hloc/features.h5"
if os.path.exists(local_path):
    os.remove(local_path)
write_hloc_local(local_path, "01.jpg", local_pred(5), as_half=False)
write_hloc_local(local_path, "rear/0001.jpg", local_pred(7), as_half=True)
write_hloc_local(local_path, "rear/0002.jpg", local_pred(3), as_half=True)

# --------------------------------------------------------------- hloc global features
GDIM = 8


def global_row(i):
    return np.array([(i * GDIM + d) / 32.0 for d in range(GDIM)], dtype=np.float32)


GNAMES = ["01.jpg", "02.jpg", "rear/0001.jpg"]
global_path = f"{out}/hloc/global-feats.h5"
if os.path.exists(global_path):
    os.remove(global_path)
for i, name in enumerate(GNAMES):
    pred = {"global_descriptor": global_row(i), "image_size": np.array([1024, 768])}
    if i != 0:  # the first stays float32, the others as_half
        pred["global_descriptor"] = pred["global_descriptor"].astype(np.float16)
    with h5py.File(global_path, "a", libver="latest") as fd:
        grp = fd.create_group(name)
        for k, v in pred.items():
            grp.create_dataset(k, data=v)

# -------------------------------------------------------------------- npy global
os.makedirs(f"{out}/npy", exist_ok=True)
rows = np.stack([global_row(i) for i in range(len(GNAMES))])


def write_npy(stem, array, names):
    np.save(f"{out}/npy/{stem}.npy", array)
    with open(f"{out}/npy/{stem}_names.txt", "w") as f:
        f.write("".join(n + "\n" for n in names))


write_npy("global", rows.astype(np.float32), GNAMES)
write_npy("global_f64", rows.astype(np.float64), GNAMES)
write_npy("global_f16", rows.astype(np.float16), GNAMES)
write_npy("global_int32", rows.astype(np.int32), GNAMES)
write_npy("global_1d", rows.astype(np.float32).ravel(), GNAMES)
write_npy("global_count_mismatch", rows.astype(np.float32), GNAMES[:2])

# ----------------------------------------------------------------- kapture global
import kapture  # noqa: E402
import kapture.io.csv  # noqa: E402
import kapture.io.features  # noqa: E402

kroot = f"{out}/kapture"
gf = kapture.GlobalFeatures("netvlad", np.float32, GDIM, "L2")
for i, name in enumerate(GNAMES):
    gf.add(name)
    path = kapture.io.features.get_global_features_fullpath("netvlad", kroot, name)
    kapture.io.features.image_global_features_to_file(path, global_row(i)[None, :])
config = kapture.io.csv.get_feature_csv_fullpath(kapture.GlobalFeatures, "netvlad", kroot)
kapture.io.csv.global_features_to_file(config, gf)
# read back with kapture itself, as a check of the fixture
back = kapture.io.csv.global_features_from_dir("netvlad", kroot, None)
assert sorted(back) == sorted(GNAMES), sorted(back)

# -------------------------------------------------------------------- label PNGs


def png(path, width, height, bit_depth, color_type, raw_rows, palette=None):
    def chunk(kind, data):
        c = struct.pack(">I", len(data)) + kind + data
        return c + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, color_type, 0, 0, 0)
    body = b"".join(b"\x00" + r for r in raw_rows)
    data = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
    if palette is not None:
        data += chunk(b"PLTE", palette)
    data += chunk(b"IDAT", zlib.compress(body)) + chunk(b"IEND", b"")
    with open(path, "wb") as f:
        f.write(data)


os.makedirs(f"{out}/labels/rear", exist_ok=True)
W, H = 8, 4
# trainIds: value (x + 2 * y) % 19, with 255 at (7, 3).
train = [[(x + 2 * y) % 19 for x in range(W)] for y in range(H)]
train[3][7] = 255
png(f"{out}/labels/rear/0001.png", W, H, 8, 0, [bytes(r) for r in train])
# labelIds: 7 (road) / 26 (car) / 0 (unlabeled) stripes.
label_ids = [[[7, 26, 0][x % 3] for x in range(W)] for y in range(H)]
png(f"{out}/labels/labelids.png", W, H, 8, 0, [bytes(r) for r in label_ids])
# a palette PNG whose indices are the trainIds.
pal = b"".join(bytes(c) for c in [[128, 64, 128], [244, 35, 232], [70, 70, 70]]) * 1
png(f"{out}/labels/palette.png", W, H, 8, 3, [bytes([(x % 3) for x in range(W)]) for _ in range(H)], pal)
# invalid: trainId 40 at (5, 2)
bad = [r[:] for r in train]
bad[2][5] = 40
png(f"{out}/labels/bad_value.png", W, H, 8, 0, [bytes(r) for r in bad])
png(f"{out}/labels/rgb.png", W, H, 8, 2, [bytes([0, 0, 0] * W) for _ in range(H)])
png(f"{out}/labels/gray16.png", W, H, 16, 0, [bytes([0, 1] * W) for _ in range(H)])
print("fixtures written to", out)
