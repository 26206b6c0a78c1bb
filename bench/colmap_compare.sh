#!/usr/bin/env bash
# `wami calibrate` against COLMAP 3.8 (issue #4) on the same frames, scored the same way.
#
#   bench/colmap_compare.sh DATASET OUT [TRUTH_JSON]
#
# DATASET: a wami dataset folder (`wami simulate` or `wami import`). Runs `wami calibrate` (defaults), then
# COLMAP on the CPU as the issue measured it: one shared camera ($CAMERA_MODEL: RADIAL, or SIMPLE_RADIAL)
# started from the dataset's nominal intrinsics (the prior wami gets too), SIFT, sequential matching
# (overlap $OVERLAP, 10), the incremental mapper; the largest model is converted (bench/colmap_to_wami.py)
# and both camera sets are scored by `wami evaluate`: against the simulator's truth when TRUTH_JSON
# (truth/truth.json) is given (relative registration after the alignment that best explains the images),
# and always against the dataset's GPS (centres after the best similarity). Prints one table; OUT keeps every log, model and report.
# WAMI_OPTS and COLMAP_MAPPER_OPTS pass further options to `wami calibrate` and `colmap mapper`.
# COLMAP comes from Debian (`apt-get install colmap`); the script installs it when run as root.
set -euo pipefail
if [ $# -lt 2 ]; then sed -n 2,14p "$0"; exit 2; fi
DATASET=$(realpath "$1"); OUT=$(realpath -m "$2"); TRUTH=${3:+$(realpath "$3")}
HERE=$(cd "$(dirname "$0")" && pwd)
WAMI=${WAMI:-$HERE/../build/bin/wami}
THREADS=${THREADS:-$(nproc)}
OVERLAP=${OVERLAP:-10}
CAMERA_MODEL=${CAMERA_MODEL:-RADIAL}  # or SIMPLE_RADIAL (f, cx, cy, k1), the model of the issue's CLIF 2007 run
COLMAP_MAPPER_OPTS=${COLMAP_MAPPER_OPTS:-}  # e.g. "--Mapper.init_min_tri_angle 4" (default 16 deg) for short arcs
[ -f "$DATASET/dataset.json" ] || { echo "colmap_compare: $DATASET/dataset.json: not a wami dataset" >&2; exit 1; }
[ -x "$WAMI" ] || { echo "colmap_compare: $WAMI: not built (make build)" >&2; exit 1; }
if ! command -v colmap >/dev/null; then
  if [ "$(id -u)" = 0 ]; then DEBIAN_FRONTEND=noninteractive apt-get install -y -q colmap >/dev/null
  else echo "colmap_compare: colmap is not installed (apt-get install colmap)" >&2; exit 1; fi
fi
mkdir -p "$OUT"
seconds() { date +%s.%N; }
elapsed() { python3 -c "print(f'{$2 - $1:.1f}')"; }

# wami
t0=$(seconds)
"$WAMI" calibrate "$DATASET" --out "$OUT/wami" --threads "$THREADS" ${WAMI_OPTS:-} > "$OUT/wami.log" 2>&1
t1=$(seconds); WAMI_S=$(elapsed "$t0" "$t1")

# COLMAP: the frames in dataset order, named as the dataset names them.
python3 - "$DATASET/dataset.json" "$OUT/images.txt" "$OUT/camera_params" "$CAMERA_MODEL" <<'PY'
import json, sys
ds = json.load(open(sys.argv[1]))
open(sys.argv[2], 'w').write(''.join(f['image'] + '\n' for f in sorted(ds['frames'], key=lambda f: f['time_s'])))
c = ds['cameras'][0]  # the nominal camera: COLMAP f, cx, cy, k1[, k2] (pixel centres +0.5)
if sys.argv[4] not in ('RADIAL', 'SIMPLE_RADIAL'):
    sys.exit(f'colmap_compare: CAMERA_MODEL={sys.argv[4]}: use RADIAL or SIMPLE_RADIAL')
p = [c['fx'], c['cx'] + 0.5, c['cy'] + 0.5, c.get('k1', 0)] + ([c.get('k2', 0)] if sys.argv[4] == 'RADIAL' else [])
open(sys.argv[3], 'w').write(','.join(str(x) for x in p))
PY
rm -rf "$OUT/colmap"; mkdir -p "$OUT/colmap/sparse"
DB="$OUT/colmap/database.db"
t2=$(seconds)
colmap feature_extractor --database_path "$DB" --image_path "$DATASET" --image_list_path "$OUT/images.txt" \
  --ImageReader.single_camera 1 --ImageReader.camera_model "$CAMERA_MODEL" --ImageReader.camera_params "$(cat "$OUT/camera_params")" \
  --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$THREADS" > "$OUT/colmap_extract.log" 2>&1
t3=$(seconds)
colmap sequential_matcher --database_path "$DB" --SequentialMatching.overlap "$OVERLAP" \
  --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS" > "$OUT/colmap_match.log" 2>&1
t4=$(seconds)
colmap mapper --database_path "$DB" --image_path "$DATASET" --output_path "$OUT/colmap/sparse" \
  --Mapper.num_threads "$THREADS" $COLMAP_MAPPER_OPTS > "$OUT/colmap_map.log" 2>&1 || true  # no model: reported below
t5=$(seconds)
# The largest model (COLMAP may split the sequence).
BEST=""; BEST_N=0
for m in $(find "$OUT/colmap/sparse" -mindepth 1 -maxdepth 1 -type d | sort); do
  colmap model_converter --input_path "$m" --output_path "$m" --output_type TXT > /dev/null 2>&1
  n=$(grep -vc '^#' "$m/images.txt" || true)
  if [ "$n" -gt "$BEST_N" ]; then BEST=$m; BEST_N=$n; fi
done
MODELS=$(find "$OUT/colmap/sparse" -mindepth 1 -maxdepth 1 -type d | wc -l)
WHO=wami
if [ -n "$BEST" ]; then
  python3 "$HERE/colmap_to_wami.py" "$BEST" "$DATASET/dataset.json" "$OUT/colmap_cameras.json"
  WHO="wami colmap"
else
  echo "colmap_compare: COLMAP built no model (see $OUT/colmap_map.log)" >&2
fi

# Score both the same way.
for who in $WHO; do
  cams="$OUT/wami/cameras.json"; [ $who = colmap ] && cams="$OUT/colmap_cameras.json"
  "$WAMI" evaluate --cameras "$cams" --dataset "$DATASET" ${TRUTH:+--truth-cameras "$TRUTH"} --out "$OUT/eval_$who" > "$OUT/eval_$who.log" 2>&1
done
python3 - "$OUT" "$WAMI_S" "$(elapsed "$t2" "$t3")" "$(elapsed "$t3" "$t4")" "$(elapsed "$t4" "$t5")" "$MODELS" <<'PY'
import json, sys
out, wami_s, ext, match, mapping, models = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), sys.argv[6]
colmap_s = ext + match + mapping
rows = []
import os
for who, secs in (('wami calibrate', wami_s), ('COLMAP 3.8', colmap_s)):
    if not who.startswith('wami') and not os.path.exists(f'{out}/eval_colmap/evaluate_report.json'):
        rows.append((who, 0, secs, None, None, None, None))
        continue
    e = json.load(open(f'{out}/eval_{"wami" if who.startswith("wami") else "colmap"}/evaluate_report.json'))
    g = e['cameras_vs_gps']
    c = e.get('cameras', {})
    reg = c.get('relative_registration_px')
    cams = json.load(open(f'{out}/{"wami/cameras.json" if who.startswith("wami") else "colmap_cameras.json"}'))
    f = cams['intrinsics']['params'][0]
    rows.append((who, g['frames'], secs, reg, g['after_similarity_m']['rmse_m'], f, c.get('focal_error_percent')))
print(f'\n{"":16} {"frames":>7} {"time s":>8} {"rel. reg. median/RMS px":>24} {"centres-GPS RMS m":>18} {"focal px":>9} {"focal err":>9}')
for who, n, secs, reg, gps, f, fe in rows:
    if gps is None:
        print(f'{who:16} {0:7d} {secs:8.0f}   no model: no image pair could be registered (colmap_map.log)')
        continue
    r = f'{reg["median_m"]:.3f} / {reg["rmse_m"]:.3f}' if reg else '(no truth)'
    print(f'{who:16} {n:7d} {secs:8.0f} {r:>24} {gps:18.2f} {f:9.1f} {"" if fe is None else f"{fe:+.3f} %":>9}')
print(f'COLMAP: extract {ext:.0f} s, match {match:.0f} s, map {mapping:.0f} s, {models} model(s); wami/COLMAP time {wami_s / colmap_s:.3f}')
PY
