set -euo pipefail

# ---- settings baked in by `colman hpc-pack` (every value was validated, then shell-quoted) ----------------
MODULES=(@@MODULES@@)
EXTRA_BINDS=(@@BINDS@@)
USE_GPU=@@USE_GPU@@

die() { echo "colman-job: error: $*" >&2; exit 2; }
say() { echo "colman-job: $(date '+%F %T') $*" >&2; }

# ---- where things are: the bundle (submit from it), its runs/ and cache/, the container image -------------
BUNDLE=${COLMAN_BUNDLE:-${SLURM_SUBMIT_DIR:-$PWD}}
# Submitted from inside jobs/ (cd jobs && sbatch train.sbatch): the bundle is the folder above. SLURM's log went to
# jobs/logs, which the bundle links to ../logs.
if [ -z "${COLMAN_BUNDLE:-}" ] && [ ! -f "$BUNDLE/colman-bundle.json" ] && [ -f "$BUNDLE/../colman-bundle.json" ] \
  && [ "${BUNDLE##*/}" = jobs ]; then
  BUNDLE=$(cd "$BUNDLE/.." && pwd)
fi
[ -f "$BUNDLE/colman-bundle.json" ] || die "$BUNDLE is not a colman bundle (no colman-bundle.json); submit from the bundle folder (cd BUNDLE && sbatch jobs/NAME.sbatch) or set COLMAN_BUNDLE"
cd "$BUNDLE"
RUNS_DIR=${COLMAN_RUNS_DIR:-$BUNDLE/runs}
DATA_DIR=${COLMAN_DATA_DIR:-$BUNDLE/data}
CACHE=${COLMAN_CACHE:-$BUNDLE/cache}
SIF=${COLMAN_SIF:-$BUNDLE/colman.sif}
mkdir -p "$RUNS_DIR" "$DATA_DIR" "$CACHE/ai2thor" "$CACHE/hf" "$CACHE/clip"

# ---- environment modules --------------------------------------------------------------------------------------
if [ "${#MODULES[@]}" -gt 0 ]; then
  if ! command -v module >/dev/null 2>&1; then
    set +u
    for init in /etc/profile.d/lmod.sh /etc/profile.d/modules.sh /usr/share/lmod/lmod/init/bash; do
      # shellcheck disable=SC1090
      [ -f "$init" ] && . "$init" && break
    done
    set -u
  fi
  command -v module >/dev/null 2>&1 || die "cannot load modules ${MODULES[*]}: no 'module' command on this node"
  set +u
  module load "${MODULES[@]}" || die "module load ${MODULES[*]} failed"
  set -u
fi

# ---- nothing downloads on the cluster: weights and the AI2-THOR build come from the prefetched cache --------
export HF_HOME="$CACHE/hf" HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 PYTHONUNBUFFERED=1
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}

# ---- how colman is started: inside the container, or from PATH with COLMAN_NO_CONTAINER=1 --------------------
if [ "${COLMAN_NO_CONTAINER:-0}" = 1 ]; then
  COLMAN=("${COLMAN_BIN:-colman}")
  command -v "${COLMAN[0]}" >/dev/null 2>&1 || die "COLMAN_NO_CONTAINER=1 but ${COLMAN[0]} is not on PATH; activate colman's environment or set COLMAN_BIN"
  # ai2thor looks for its build in ~/.ai2thor/releases only: link the prefetched one there when it is missing.
  for build in "$CACHE"/ai2thor/releases/thor-*; do
    [ -d "$build" ] || continue
    mkdir -p "$HOME/.ai2thor/releases"
    [ -e "$HOME/.ai2thor/releases/${build##*/}" ] || ln -s "$build" "$HOME/.ai2thor/releases/${build##*/}"
  done
  # open_clip keeps URL (non-Hugging-Face) weights in ~/.cache/clip: link the prefetched ones there.
  for f in "$CACHE"/clip/*; do
    [ -f "$f" ] || continue
    mkdir -p "$HOME/.cache/clip"
    [ -e "$HOME/.cache/clip/${f##*/}" ] || ln -s "$f" "$HOME/.cache/clip/${f##*/}"
  done
else
  RUNTIME=$(command -v apptainer || command -v singularity || true)
  [ -n "$RUNTIME" ] || die "neither apptainer nor singularity is on PATH; load it with hpc-pack --module, or set COLMAN_NO_CONTAINER=1 to run colman from PATH"
  [ -f "$SIF" ] || die "container image $SIF not found; build it in the bundle with: apptainer build colman.sif colman.def"
  BIND_ARGS=(--bind "$BUNDLE" --bind "$CACHE/ai2thor:$HOME/.ai2thor" --bind "$CACHE/clip:$HOME/.cache/clip")
  case "$CACHE/" in "$BUNDLE"/*) ;; *) BIND_ARGS+=(--bind "$CACHE") ;; esac
  case "$RUNS_DIR/" in "$BUNDLE"/*) ;; *) BIND_ARGS+=(--bind "$RUNS_DIR") ;; esac
  case "$DATA_DIR/" in "$BUNDLE"/*) ;; *) BIND_ARGS+=(--bind "$DATA_DIR") ;; esac
  for b in ${EXTRA_BINDS[@]+"${EXTRA_BINDS[@]}"}; do BIND_ARGS+=(--bind "$b"); done
  GPU_ARGS=()
  [ "$USE_GPU" = 1 ] && GPU_ARGS=(--nv)
  COLMAN=("$RUNTIME" exec ${GPU_ARGS[@]+"${GPU_ARGS[@]}"} "${BIND_ARGS[@]}" --pwd "$BUNDLE" "$SIF" colman)
fi

# ---- options the job script sets itself: the same on every (re)start of the job, so not in the arguments -----
# own_options OPT... -- ARGS...: refuse ARGS that give one of OPT (as "--opt value" or "--opt=value").
own_options() {
  local own=() a o hint
  while [ "$#" -gt 0 ] && [ "$1" != -- ]; do own+=("$1"); shift; done
  [ "$#" -gt 0 ] && shift
  for a in "$@"; do
    for o in "${own[@]}"; do
      case "$a" in
        "$o" | "$o"=*)
          case "$o" in
            --name | --resume) hint="set COLMAN_RUN_NAME=NAME (sbatch --export=ALL,COLMAN_RUN_NAME=NAME); a requeued job resumes its run by itself" ;;
            --runs-dir) hint="set COLMAN_RUNS_DIR=DIR" ;;
            --seed) hint="set COLMAN_SEED=N (task i gets N + i)" ;;
            --out) hint="set COLMAN_DATA_DIR=DIR (task i writes DIR/<run name>)" ;;
            *) hint="leave it out" ;;
          esac
          die "$o is set by this job script (it must stay the same when SLURM requeues the job); $hint"
          ;;
      esac
    done
  done
}

# ---- the run: one name per job, kept across requeues, so a requeued job continues its work -----------------
# run_args NAME resume: --name NAME for a new run, --resume NAME when it exists (a requeued `colman train`).
# run_args NAME fresh:  commands without --resume (collect, finetune-clip, eval) start run NAME, or NAME-r1,
#                       NAME-r2, ... after a requeue (collect then resumes its dataset folder, given by --out).
run_args() {
  local name=$1 k=0
  RUN_MODE=$2
  if [ -f "$RUNS_DIR/$name/config.json" ]; then
    if [ "$2" = resume ]; then
      say "run $name exists: resuming it (restart ${SLURM_RESTART_COUNT:-0})"
      RUN_ARGS=(--runs-dir "$RUNS_DIR" --resume "$name")
      RUN_DIR=$RUNS_DIR/$name
      return 0
    fi
    while [ -e "$RUNS_DIR/$name-r$((k + 1))" ]; do k=$((k + 1)); done
    name=$name-r$((k + 1))
    say "run $1 exists: this restart is run $name"
  fi
  RUN_ARGS=(--runs-dir "$RUNS_DIR" --name "$name")
  RUN_DIR=$RUNS_DIR/$name
}

# ---- preemption: SLURM sends USR1 (--signal) before the time limit, or TERM when it preempts or cancels --------
# colman turns SIGTERM into a clean interrupt that writes a checkpoint, so both are forwarded as TERM to it.
# After USR1 the job requeues itself (same job id, same run name) and the next start resumes the run.
CHILD=0
REQUEUE=0
RUN_MODE=fresh
# shellcheck disable=SC2317  # called from the traps below
on_signal() {
  say "received SIG$1; asking colman to checkpoint and stop"
  [ "$1" = USR1 ] && REQUEUE=1
  [ "$CHILD" -gt 0 ] && kill -TERM "$CHILD" 2>/dev/null
  return 0
}
trap 'on_signal USR1' USR1
trap 'on_signal TERM' TERM

# run_step CMD...: start CMD in the background (so the traps run while it works) and return its exit status.
run_step() {
  say "running: $*"
  "$@" &
  CHILD=$!
  local rc=0
  while :; do
    wait "$CHILD" && rc=0 || rc=$?
    kill -0 "$CHILD" 2>/dev/null || break   # wait was only interrupted by a signal: keep waiting
  done
  CHILD=0
  return "$rc"
}

# finish RC: keep SLURM's log with the run, requeue after USR1, exit with colman's status.
finish() {
  local out
  out=$(scontrol show job "${SLURM_JOB_ID:-0}" 2>/dev/null | sed -n 's/^ *StdOut=//p' | head -n 1 || true)
  if [ -n "$out" ] && [ -f "$out" ] && [ -d "$RUN_DIR" ]; then
    cp "$out" "$RUN_DIR/slurm-${SLURM_JOB_ID}.log" || true
  fi
  say "colman exited with status $1"
  if [ "$REQUEUE" = 1 ] && [ -n "${SLURM_JOB_ID:-}" ]; then
    if [ "$RUN_MODE" = resume ]; then
      say "requeueing job $SLURM_JOB_ID; the next start resumes $RUN_DIR"
    else
      say "requeueing job $SLURM_JOB_ID; the next start is a new run next to $RUN_DIR (this command has no --resume)"
    fi
    scontrol requeue "$SLURM_JOB_ID" || die "scontrol requeue $SLURM_JOB_ID failed; resubmit it to continue"
    # SLURM now ends this start of the job itself; exiting first would race the requeue (the restart can fail).
    trap 'exit 0' TERM
    sleep 300 &
    wait $! || true
    exit 0
  fi
  exit "$1"
}
