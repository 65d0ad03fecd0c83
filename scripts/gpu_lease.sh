#!/usr/bin/env bash
# A short GPU lease turned into checked figures and training progress.
#
#   bash scripts/gpu_lease.sh start  [--minutes M] [--data DIR] [--assets DIR] [--object NAME] [--carry DIR] [--skip LIST]
#   bash scripts/gpu_lease.sh collect [--wait S]
#
# `start` runs the lease's work detached (setsid: it outlives the device call that started it, so later calls on
# the same warm machine can collect it) and returns at once. In order:
#   1. env.json: GPU, driver, torch / warp / newton versions;
#   2. the Warp kernel cache carried from an earlier lease (CARRY/warp_cache.tgz.*), if any, restored;
#   3. the CUDA tests (every test collected with -k "cuda or gpu"; cuda_tests.xml, cuda_tests.log);
#   4. bench sim at 1024 and 4096 worlds (bench_sim.json), bench train (bench_train.json, rollout + update split);
#   5. the teacher run: continued from CARRY/teacher_init.pt (`train-teacher --init-from`, an export of an earlier
#      lease's run) or started fresh, `--preset gpu-1k` on DATA's OBJECT clips, for the minutes left;
#   6. its continuation export (policy, critic, normalisers, iteration and Adam's state: weights in float16, Adam's
#      moments in bfloat16, about 60 MiB for the default networks; the next lease's CARRY/teacher_init.pt.*) and
#      `eval` on its clips.
# Every stage has its own wall-clock limit (timings.json says how long each took, the teacher's time to its first
# iteration included), so a hung stage cannot eat the lease. --skip tests,sim,train,teacher drops stages.
#
# `collect` waits (at most S seconds) for the work to finish, then packs into $OUT what a lease may bring back
# (8 files of at most 16 MiB): results.tgz (JSON figures, logs, metrics.jsonl, config.json, eval summary),
# teacher_init.pt (split in 15 MiB parts when larger) and warp_cache.tgz (split likewise). With the work still
# running, it packs what is there and says so; call it again in the next device call.
#
# Environment: LEASE_DIR (default /tmp/lease) holds the work; WARP_CACHE_PATH defaults to LEASE_DIR/warp_cache.
set -uo pipefail

cmd=${1:-}; shift || true
LEASE_DIR=${LEASE_DIR:-/tmp/lease}
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$LEASE_DIR/warp_cache}
export PYTHONUNBUFFERED=1

minutes=25; data=""; assets=""; object="largebox"; carry=""; skip=""; wait_s=540
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes=$2; shift 2;;
    --data) data=$2; shift 2;;
    --assets) assets=$2; shift 2;;
    --object) object=$2; shift 2;;
    --carry) carry=$2; shift 2;;
    --skip) skip=$2; shift 2;;
    --wait) wait_s=$2; shift 2;;
    *) echo "gpu_lease.sh: unknown argument $1" >&2; exit 2;;
  esac
done

now() { date +%s; }
skipped() { case ",$skip," in *,"$1",*) return 0;; *) return 1;; esac; }

# timing NAME SECONDS STATUS: one line of timings.jsonl
timing() { printf '{"stage": "%s", "seconds": %s, "status": "%s"}\n' "$1" "$2" "$3" >> "$LEASE_DIR/out/timings.jsonl"; }

# stage NAME LIMIT_S CMD...: run CMD with a wall-clock limit, log to out/NAME.log, record its time and exit status
stage() {
  local name=$1 limit=$2; shift 2
  local t0; t0=$(now)
  echo "[$(date -u +%H:%M:%S)] $name (limit ${limit}s): $*" >> "$LEASE_DIR/out/lease.log"
  timeout --signal=INT --kill-after=30 "$limit" "$@" > "$LEASE_DIR/out/$name.log" 2>&1
  local rc=$?
  timing "$name" $(( $(now) - t0 )) "rc=$rc"
  echo "[$(date -u +%H:%M:%S)] $name: rc=$rc after $(( $(now) - t0 ))s" >> "$LEASE_DIR/out/lease.log"
  return $rc
}

# left: seconds of the lease's budget still unspent
left() { echo $(( deadline - $(now) )); }

work() {
  local t_start; t_start=$(now)
  deadline=$(( t_start + minutes * 60 ))
  mkdir -p "$LEASE_DIR/out" "$WARP_CACHE_PATH"
  : > "$LEASE_DIR/out/timings.jsonl"
  local data_args=() teacher_args=()
  [ -n "$data" ] && data_args+=(--data "$data")
  [ -n "$assets" ] && data_args+=(--assets "$assets")
  [ -n "$data" ] && data_args+=(--object "$object")

  python3 - > "$LEASE_DIR/out/env.json" 2>&1 <<'PY'
import json, subprocess
doc = {}
try:
    doc["nvidia_smi"] = subprocess.run(["nvidia-smi", "--query-gpu=name,driver_version,memory.total",
                                        "--format=csv,noheader"], capture_output=True, text=True).stdout.strip()
except OSError as e:
    doc["nvidia_smi"] = f"unavailable: {e}"
for mod in ("torch", "warp", "newton", "mujoco_warp", "dreamwarp"):
    try:
        m = __import__(mod)
        doc[mod] = getattr(m, "__version__", "?")
    except Exception as e:  # noqa: BLE001 - report every import failure, whatever it is
        doc[mod] = f"import failed: {e}"
print(json.dumps(doc, indent=2))
PY

  if [ -n "$carry" ] && ls "$carry"/warp_cache.tgz* > /dev/null 2>&1; then
    cat "$carry"/warp_cache.tgz* | tar -xzf - -C "$WARP_CACHE_PATH" && echo "warp cache restored from $carry" >> "$LEASE_DIR/out/lease.log"
  fi

  if ! skipped tests; then
    stage cuda_tests $(( $(left) > 900 ? 480 : 240 )) python3 -m pytest -q -n 0 -p no:cacheprovider -k "cuda or gpu" \
      --junitxml "$LEASE_DIR/out/cuda_tests.xml" tests/sim tests/env tests/kernels tests/learn/test_ppo_levers.py \
      tests/learn/test_run_settings.py tests/commands/test_cli_errors.py
  fi
  if ! skipped sim; then
    stage bench_sim 300 bash -c "dreamwarp bench sim --device cuda:0 --worlds 1024 4096 --json > '$LEASE_DIR/out/bench_sim.json'"
  fi
  if ! skipped train; then
    stage bench_train 420 bash -c "dreamwarp bench train --device cuda:0 --no-compile --profile --graph-step --json ${data_args[*]} > '$LEASE_DIR/out/bench_train.json'"
  fi
  if ! skipped teacher; then
    local run="$LEASE_DIR/teacher"
    if [ -n "$carry" ] && ls "$carry"/teacher_init.pt* > /dev/null 2>&1; then
      cat "$carry"/teacher_init.pt* > "$LEASE_DIR/teacher_init.pt"
      teacher_args+=(--init-from "$LEASE_DIR/teacher_init.pt")
    fi
    # keep 150 s for the export, the eval and the packing
    local budget=$(( $(left) - 150 ))
    if [ "$budget" -gt 60 ]; then
      stage teacher $(( budget + 120 )) dreamwarp train-teacher --preset gpu-1k --device cuda:0 --no-compile \
        --out "$run" --time-limit "$budget" --save-every 120 "${data_args[@]}" "${teacher_args[@]}"
      cp "$run/metrics.jsonl" "$run/config.json" "$LEASE_DIR/out/" 2>/dev/null
      stage export 120 dreamwarp export "$run" --out "$LEASE_DIR/out/teacher_init.pt" --with-optimizer --dtype float16 \
        --overwrite --json
      stage eval 120 dreamwarp eval "$run" --device cuda:0 --out "$LEASE_DIR/out/eval" --json "${data_args[@]}"
    else
      echo "no time left for the teacher ($budget s)" >> "$LEASE_DIR/out/lease.log"
    fi
  fi
  timing total $(( $(now) - t_start )) done
  touch "$LEASE_DIR/out/DONE"
}

collect() {
  local out=${OUT:?collect writes into \$OUT}
  local t0; t0=$(now)
  while [ ! -f "$LEASE_DIR/out/DONE" ] && [ $(( $(now) - t0 )) -lt "$wait_s" ]; do sleep 5; done
  [ -f "$LEASE_DIR/out/DONE" ] || echo "lease work still running after ${wait_s}s: packing what is there" | tee -a "$LEASE_DIR/out/lease.log"
  tar -czf "$out/results.tgz" -C "$LEASE_DIR/out" --exclude teacher_init.pt . 2>/dev/null
  if [ -f "$LEASE_DIR/out/teacher_init.pt" ]; then
    split -b 15000000 -d -a 1 "$LEASE_DIR/out/teacher_init.pt" "$out/teacher_init.pt."
  fi
  tar -czf "$LEASE_DIR/warp_cache.tgz" -C "$WARP_CACHE_PATH" . 2>/dev/null \
    && split -b 15000000 -d -a 1 "$LEASE_DIR/warp_cache.tgz" "$out/warp_cache.tgz."
  ls -la "$out"
  tail -n 30 "$LEASE_DIR/out/lease.log"
}

case "$cmd" in
  start)
    mkdir -p "$LEASE_DIR/out"
    setsid nohup bash "$0" _work --minutes "$minutes" --data "$data" --assets "$assets" --object "$object" \
      --carry "$carry" --skip "$skip" > "$LEASE_DIR/work.log" 2>&1 < /dev/null &
    echo "lease work started (pid $!), log in $LEASE_DIR/out/lease.log";;
  _work) work;;
  collect) collect;;
  *) echo "usage: bash scripts/gpu_lease.sh start|collect [options] (see the header)" >&2; exit 2;;
esac
