#!/usr/bin/env bash
# A short GPU lease turned into checked figures and training progress.
#
#   bash scripts/gpu_lease.sh start  [--minutes M] [--data DIR] [--assets DIR] [--object NAME] [--carry DIR] [--skip LIST]
#   bash scripts/gpu_lease.sh collect [--wait S]
#
# `start` runs the lease's work detached (setsid: it outlives the device call that started it, so later calls on
# the same warm machine can collect it) and returns at once. In order:
#   1. env.json: GPU, driver, torch / warp / newton versions;
#   2. the kernel caches carried from an earlier lease (CARRY/caches.tgz.*: Warp's and torch inductor's), restored;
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
# teacher_init.pt.N (15 MB parts; about 60 MiB for the default networks) and caches.tgz.N (the Warp kernel cache and
# torch's inductor cache, likewise). The next lease copies those parts into its CARRY folder (the teacher's parts in
# calls of their own beside the wheels: one call carries at most 64 MiB) and `start --carry CARRY` picks them up. With the work still
# running, it packs what is there and says so; call it again in the next device call.
#
# Options of `start`: --minutes M (the work's budget, default 25), --data/--assets/--object (the teacher's clips),
# --carry DIR (what an earlier lease brought back: teacher_init.pt.* and caches.tgz.*), --skip LIST, --device D
# (default cuda:0), --preset P (default gpu-1k), --compile (torch.compile the teacher's task terms; its cache travels
# with the Warp kernels), --graph-step (the teacher's whole env step in one CUDA graph), --num-envs N and --iterations N (the
# teacher's; default the preset's).
# The teacher stage's time to its first logged iteration (start-up: imports, kernel builds, compile) is the
# "teacher_first_iteration" line of timings.jsonl.
#
# Environment: LEASE_DIR (default /tmp/lease) holds the work; WARP_CACHE_PATH defaults to LEASE_DIR/warp_cache and
# TORCHINDUCTOR_CACHE_DIR to LEASE_DIR/inductor_cache (both packed into caches.tgz by collect).
set -uo pipefail

cmd=${1:-}; shift || true
LEASE_DIR=${LEASE_DIR:-/tmp/lease}
export WARP_CACHE_PATH=${WARP_CACHE_PATH:-$LEASE_DIR/warp_cache}
export TORCHINDUCTOR_CACHE_DIR=${TORCHINDUCTOR_CACHE_DIR:-$LEASE_DIR/inductor_cache}
export PYTHONUNBUFFERED=1

minutes=25; data=""; assets=""; object=""; carry=""; skip=""; wait_s=540; device="cuda:0"; preset="gpu-1k"
compile="--no-compile"; graph=""; num_envs=""; iterations=""
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes=$2; shift 2;;
    --data) data=$2; shift 2;;
    --assets) assets=$2; shift 2;;
    --object) object=$2; shift 2;;
    --carry) carry=$2; shift 2;;
    --skip) skip=$2; shift 2;;
    --wait) wait_s=$2; shift 2;;
    --device) device=$2; shift 2;;
    --preset) preset=$2; shift 2;;
    --compile) compile="--compile"; shift;;
    --no-compile) compile="--no-compile"; shift;;
    --graph-step) graph="--graph-step"; shift;;
    --num-envs) num_envs=$2; shift 2;;
    --iterations) iterations=$2; shift 2;;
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
  mkdir -p "$LEASE_DIR/out" "$WARP_CACHE_PATH" "$TORCHINDUCTOR_CACHE_DIR"
  : > "$LEASE_DIR/out/timings.jsonl"
  local data_args=() teacher_args=()
  [ -n "$data" ] && data_args+=(--data "$data")
  [ -n "$assets" ] && data_args+=(--assets "$assets")
  [ -n "$object" ] && data_args+=(--object "$object")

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

  if [ -n "$carry" ] && ls "$carry"/caches.tgz.* > /dev/null 2>&1; then
    mkdir -p "$LEASE_DIR/caches_in" && cat "$carry"/caches.tgz.* | tar -xzf - -C "$LEASE_DIR/caches_in" \
      && cp -r "$LEASE_DIR/caches_in/warp_cache/." "$WARP_CACHE_PATH/" 2>/dev/null; \
      cp -r "$LEASE_DIR/caches_in/inductor_cache/." "$TORCHINDUCTOR_CACHE_DIR/" 2>/dev/null; \
      echo "kernel caches restored from $carry" >> "$LEASE_DIR/out/lease.log"
  fi

  if ! skipped tests; then
    stage cuda_tests $(( $(left) > 900 ? 480 : 240 )) python3 -m pytest -q -n 0 -p no:cacheprovider -k "cuda or gpu" \
      --junitxml "$LEASE_DIR/out/cuda_tests.xml" tests/sim tests/env tests/kernels tests/learn/test_ppo_levers.py \
      tests/learn/test_run_settings.py tests/commands/test_cli_errors.py
  fi
  if ! skipped sim; then
    stage bench_sim 300 bash -c "dreamwarp bench sim --device $device --worlds 1024 4096 --json > '$LEASE_DIR/out/bench_sim.json'"
  fi
  if ! skipped train; then
    stage bench_train 420 bash -c "dreamwarp bench train --device $device --no-compile --profile --graph-step --json ${data_args[*]} > '$LEASE_DIR/out/bench_train.json'"
  fi
  if ! skipped teacher; then
    local run="$LEASE_DIR/teacher"
    if [ -n "$carry" ] && ls "$carry"/teacher_init.pt.* > /dev/null 2>&1; then
      cat "$carry"/teacher_init.pt.* > "$LEASE_DIR/teacher_init.pt"
      teacher_args+=(--init-from "$LEASE_DIR/teacher_init.pt")
    fi
    [ -n "$graph" ] && teacher_args+=("$graph")
    [ -n "$num_envs" ] && teacher_args+=(--num-envs "$num_envs")
    [ -n "$iterations" ] && teacher_args+=(--iterations "$iterations")
    # keep 150 s for the export, the eval and the packing
    local budget=$(( $(left) - 150 ))
    if [ "$budget" -ge 20 ]; then
      # the time to the first logged iteration, watched beside the run
      ( t0=$(now); while [ ! -s "$run/metrics.jsonl" ] && [ $(( $(now) - t0 )) -lt $(( budget + 120 )) ]; do sleep 1; done
        [ -s "$run/metrics.jsonl" ] && timing teacher_first_iteration $(( $(now) - t0 )) seen ) &
      local watcher=$!
      stage teacher $(( budget + 120 )) dreamwarp train-teacher --preset "$preset" --device "$device" $compile \
        --out "$run" --time-limit "$budget" --save-every 120 "${data_args[@]}" "${teacher_args[@]}"
      kill "$watcher" 2>/dev/null; wait "$watcher" 2>/dev/null
      cp "$run/metrics.jsonl" "$run/config.json" "$LEASE_DIR/out/" 2>/dev/null
      stage export 120 dreamwarp export "$run" --out "$LEASE_DIR/out/teacher_init.pt" --with-optimizer --dtype float16 \
        --overwrite --json
      stage eval 120 dreamwarp eval "$run" --device "$device" --out "$LEASE_DIR/out/eval" --json "${data_args[@]}"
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
  mkdir -p "$LEASE_DIR/caches" && rm -f "$LEASE_DIR/caches/warp_cache" "$LEASE_DIR/caches/inductor_cache" \
    && ln -s "$WARP_CACHE_PATH" "$LEASE_DIR/caches/warp_cache" && ln -s "$TORCHINDUCTOR_CACHE_DIR" "$LEASE_DIR/caches/inductor_cache" \
    && tar -czhf "$LEASE_DIR/caches.tgz" -C "$LEASE_DIR/caches" warp_cache inductor_cache 2>/dev/null \
    && split -b 15000000 -d -a 1 "$LEASE_DIR/caches.tgz" "$out/caches.tgz."
  ls -la "$out"
  tail -n 30 "$LEASE_DIR/out/lease.log"
}

case "$cmd" in
  start)
    mkdir -p "$LEASE_DIR/out"
    setsid nohup bash "$0" _work --minutes "$minutes" --data "$data" --assets "$assets" --object "$object" \
      --carry "$carry" --skip "$skip" --device "$device" --preset "$preset" $compile $graph ${num_envs:+--num-envs $num_envs} \
      ${iterations:+--iterations $iterations} \
      > "$LEASE_DIR/work.log" 2>&1 < /dev/null &
    echo "lease work started (pid $!), log in $LEASE_DIR/out/lease.log";;
  _work) work;;
  collect) collect;;
  *) echo "usage: bash scripts/gpu_lease.sh start|collect [options] (see the header)" >&2; exit 2;;
esac
