# torch 2.11 (the GPU machine's): colman should run on it (it calls no torch API newer than 2.6; its 2.14.1 pin is make install's) but has not yet run on a GPU.
# shellcheck shell=bash
# make gpu-check, or: bash scripts/gpu_check.sh [--device cuda|cpu] [--out DIR] [--wheels DIR]
#
# Proves colman on a GPU machine within 8 minutes, with no network: from this checkout, with the wheels of
# `make gpu-wheels` in gpu-wheels/ (fetched where PyPI is reachable). Each step runs under its own time limit:
#   wheels    pip install --no-index --no-deps of gpu-wheels/*.whl into a temporary folder; src/ on PYTHONPATH
#   env       Python, torch, CUDA and the GPU it sees; colman and what it imports load
#   tests     pytest -m cuda: the tests with a CUDA path
#   ceilings  the batched learner's own ceiling (the model alone) at the shapes below
#   cnn       CNN-D, --trainer batched --envs 16/64/256, 0 and 14 sampler processes, float32
#   cnn-amp   the same with --amp
#   clip      CLIP-D-WT (colman-clip-s, random init), --envs 32, 14 samplers, --amp
#   report    DIR/gpu-check.json (everything) and DIR/gpu-check.md (a short table)
# Exit status 0 only when the CUDA tests passed. --device cpu is the dry run: every step at tiny sizes
# (the tests run it). DIR defaults to runs/gpu-check-<time> and must not exist yet.
set -uo pipefail

die() {
  echo "gpu_check: error: $*" >&2
  exit 2
}
say() { echo "gpu_check: $*"; }

DEVICE=cuda OUT="" WHEELS=gpu-wheels
while [ "$#" -gt 0 ]; do
  case "$1" in
    --device | --out | --wheels)
      [ "$#" -ge 2 ] || die "$1 needs a value"
      case "$1" in --device) DEVICE=$2 ;; --out) OUT=$2 ;; --wheels) WHEELS=$2 ;; esac
      shift 2
      ;;
    -h | --help)
      sed -n '3,17p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *) die "unknown argument '$1'; use --device cuda|cpu, --out DIR, --wheels DIR (see --help)" ;;
  esac
done
case "$DEVICE" in cuda | cpu) ;; *) die "--device $DEVICE: use cuda (the check) or cpu (the dry run)" ;; esac
case "$OUT" in "" | /*) ;; *) OUT=$PWD/$OUT ;; esac
case "$WHEELS" in /*) ;; *) WHEELS=$PWD/$WHEELS ;; esac

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT" || exit 2
PYTHON=${PYTHON:-python3}
command -v "$PYTHON" >/dev/null 2>&1 || die "no $PYTHON on PATH; set PYTHON to the Python that has torch"
OUT=${OUT:-$ROOT/runs/gpu-check-$(date +%Y%m%d-%H%M%S)}
[ -e "$OUT" ] && [ -n "$(ls -A "$OUT" 2>/dev/null)" ] && die "$OUT already exists; choose another --out"
mkdir -p "$OUT/parts" || die "cannot create $OUT"
OUT=$(cd "$OUT" && pwd)
PARTS=$OUT/parts LOG=$OUT/gpu-check.log
WORK=$(mktemp -d -t colman-gpu-check.XXXXXX) || die "cannot create a temporary folder"
trap 'rm -rf "$WORK"' EXIT

# ---- the time budget: each step's limit, and the seconds `timeout` waits after TERM before KILL ---------------
GRACE=3
STEPS=(wheels env tests ceilings cnn cnn-amp clip report)
declare -A LIMIT=([wheels]=15 [env]=40 [tests]=100 [ceilings]=45 [cnn]=90 [cnn-amp]=90 [clip]=40 [report]=10)
total=0
for s in "${STEPS[@]}"; do
  total=$((total + LIMIT[$s]))
  printf '%s\t%s\t%s\n' "$s" "${LIMIT[$s]}" "$GRACE" >>"$PARTS/plan.tsv"
done
worst=$((total + GRACE * ${#STEPS[@]}))
say "device $DEVICE, results in $OUT; time limits $(for s in "${STEPS[@]}"; do printf '%s %s + ' "$s" "${LIMIT[$s]}"; done | sed 's/ + $//') = $total s, $worst s with ${GRACE} s to kill each, of 480 s"
[ "$worst" -lt 480 ] || die "the steps' time limits add up to $worst s, not under 480 s"

# step NAME CMD...: CMD under NAME's limit; its output to the terminal and the log; its status to steps.tsv
step() {
  local name=$1 t0 rc
  shift
  say "step $name (limit ${LIMIT[$name]} s)" | tee -a "$LOG"
  t0=$EPOCHREALTIME
  timeout -k "$GRACE" "${LIMIT[$name]}" "$@" 2>&1 | tee -a "$LOG"
  rc=${PIPESTATUS[0]}
  printf '%s\t%s\t%s\t\n' "$name" "$rc" "$(awk -v a="$t0" -v b="$EPOCHREALTIME" 'BEGIN { print b - a }')" >>"$PARTS/steps.tsv"
  [ "$rc" = 0 ] || say "step $name: exit $rc$([ "$rc" = 124 ] && echo ' (its time limit)')" | tee -a "$LOG"
}

# ---- wheels: the pure-Python packages the machine lacks, installed with no network ------------------------------
SITE=$WORK/site
shopt -s nullglob
wheels=("$WHEELS"/*.whl)
shopt -u nullglob
if [ "${#wheels[@]}" -gt 0 ]; then
  step wheels "$PYTHON" -m pip install --quiet --no-index --no-deps --no-compile --disable-pip-version-check \
    --root-user-action=ignore --target "$SITE" "${wheels[@]}"
else
  say "no wheels in $WHEELS/: using the packages this Python has (make gpu-wheels fetches them where PyPI is reachable)" | tee -a "$LOG"
  printf 'wheels\t0\t0\tskipped\n' >>"$PARTS/steps.tsv"
fi
export PYTHONPATH="$SITE:$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1} HF_HUB_OFFLINE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
export COLMAN_CACHE_DIR=$WORK/cache

CHECK=("$PYTHON" bench/gpu_check.py)
step env "${CHECK[@]}" env --device "$DEVICE" --out "$OUT"
# Only the files with a CUDA test are collected: others import what this machine need not have (ai2thor). A test
# that hangs fails alone (pytest-timeout, 90 s) and the others still report.
mapfile -t CUDA_TESTS < <(grep -rlE --include='test_*.py' 'pytest\.mark\.cuda\b' tests | sort)
if [ "${#CUDA_TESTS[@]}" -gt 0 ]; then
  step tests "$PYTHON" -m pytest -m cuda -q -p no:cacheprovider -o timeout=90 --junitxml="$PARTS/cuda-tests.xml" \
    "${CUDA_TESTS[@]}"
else
  say "no test file under tests/ marks a test pytest.mark.cuda" | tee -a "$LOG"
  printf 'tests\t1\t0\tno CUDA tests found\n' >>"$PARTS/steps.tsv"
fi
step ceilings "${CHECK[@]}" ceilings --device "$DEVICE" --out "$OUT" --budget $((LIMIT[ceilings] - 15))
for group in cnn cnn-amp clip; do
  step "$group" "${CHECK[@]}" "$group" --device "$DEVICE" --out "$OUT" --budget $((LIMIT[$group] - 20))
done
step report "$PYTHON" bench/_gpu_report.py --device "$DEVICE" --out "$OUT"
rc=$(awk -F '\t' '$1 == "report" { print $2 }' "$PARTS/steps.tsv")
say "wrote $OUT/gpu-check.json and $OUT/gpu-check.md; exit ${rc:-1}"
exit "${rc:-1}"
