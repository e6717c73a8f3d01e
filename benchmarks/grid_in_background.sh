#!/usr/bin/env bash
# The grid's queue in the background, while the repository is worked on: lanes of one cell each (one core each,
# at the lowest priority; an SB3 `+overlap` cell holds both cores, and the other lane waits for it), every
# finished cell committed as it lands.
#
#   benchmarks/grid_in_background.sh start [LANES]   # default 2 lanes; 1 while you build and test
#
# The queue is benchmarks/metaworld_budget_queue.txt (the grid at each task's budget, cells with their own
# STEPS), or GRID_QUEUE; GRID_STEPS is the budget of cells that name none (the 65k grid:
# GRID_QUEUE=benchmarks/metaworld_queue.txt GRID_STEPS=65000).
#   benchmarks/grid_in_background.sh status          # each running cell's last evaluation
#   benchmarks/grid_in_background.sh pending         # the queue's cells not finished: running, stopped, not started
#   benchmarks/grid_in_background.sh stop            # kill the lanes now (cells resume from their checkpoints)
#   benchmarks/grid_in_background.sh snapshot        # unfinished cells' evaluations so far -> results/in_progress
#   benchmarks/grid_in_background.sh commit          # commit the finished cells now (the lanes do every 2 min,
#                                                    # and the running cells' evaluations every 20 min)
#   benchmarks/grid_in_background.sh report          # the 65k table, figures and docs block from committed cells
#   benchmarks/grid_in_background.sh prune           # free the disk: finished cells' checkpoints (about 2 GB
#                                                    # at 300k steps), kept cells only; their final/ stays
#
# The lanes run a clone of the repository's last commit taken at `start` (ROOT/src): uncommitted edits never
# reach them, and committed ones do not reach a running cell (a queued cell of a variant added since is passed
# over: `start` again to run it); they read the queue file and write finished cells in this repository, where a
# loop commits each one (only its own files: whatever else is staged stays staged). Run folders and checkpoints
# stay in ROOT, outside the repository. A stopped lane loses at most the steps since its cell's last checkpoint (5000 steps).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
ROOT=${GRID_ROOT:-$HOME/sb3-r2r-runs}
STEPS=${GRID_STEPS:-65000}
PYTHON=${PYTHON:-$REPO/.venv/bin/python}
RESULTS=$REPO/benchmarks/results/metaworld
QUEUE=$(cd "$REPO" && realpath "${GRID_QUEUE:-benchmarks/metaworld_budget_queue.txt}")
mkdir -p "$ROOT/logs"

grid() {  # metaworld_grid.py from the lanes' copy, on this repository's results and queue
  PYTHONPATH="$ROOT/src:$ROOT/src/benchmarks" "$PYTHON" "$ROOT/src/benchmarks/metaworld_grid.py" \
    --root "$ROOT" --results "$RESULTS" --steps "$STEPS" "$@"
}

grid_here() {  # metaworld_grid.py of this work tree: the report is made by the code being worked on
  PYTHONPATH="$REPO:$REPO/benchmarks" "$PYTHON" "$REPO/benchmarks/metaworld_grid.py" \
    --root "$ROOT" --results "$RESULTS" --steps "$STEPS" "$@"
}

commit_finished() {  # every finished cell (its result.json landed) in a commit of its own
  git -C "$REPO" ls-files --others --exclude-standard -- "$RESULTS"/steps* | { grep '/result.json$' || true; } |
    while read -r result; do
      cell=$(dirname "$result")
      git -C "$REPO" add -A -- "$cell" "$RESULTS/in_progress"
      git -C "$REPO" commit -q -m "Grid cell finished: ${cell#benchmarks/results/metaworld/}" -- \
        "$cell" "$RESULTS/in_progress" || true
    done
}

snapshot_committed() {  # running cells' evaluations so far, committed: a machine that is not kept loses only steps
  grid_here --queue "$QUEUE" --snapshot > /dev/null
  git -C "$REPO" add -A -- "$RESULTS/in_progress"
  git -C "$REPO" diff --cached --quiet -- "$RESULTS/in_progress" ||
    git -C "$REPO" commit -q -m "Grid in progress: running cells' evaluations so far" -- "$RESULTS/in_progress"
}

commit_loop() {
  rounds=0
  while pgrep -f "metaworld_grid.py --root $ROOT" > /dev/null; do
    sleep 120
    commit_finished
    rounds=$((rounds + 1))
    if [ $((rounds % 10)) -eq 0 ]; then snapshot_committed || true; fi
  done
  commit_finished  # the last lane's last cell
}

case "${1:-}" in
  start)
    lanes=${2:-2}
    if pgrep -f "metaworld_grid.py --root $ROOT" > /dev/null; then
      echo "error: lanes already run on $ROOT (stop them first)" >&2; exit 1
    fi
    rm -rf "$ROOT/src" "$ROOT/STOP"
    git clone -q "$REPO" "$ROOT/src"
    # without the autogroup, `nice` orders processes of all sessions, so the lanes yield to the work in a shell
    echo 0 > /proc/sys/kernel/sched_autogroup_enabled 2> /dev/null || true
    for lane in $(seq "$lanes"); do
      nohup nice -n 19 "$0" _lane >> "$ROOT/logs/lane$lane.log" 2>&1 < /dev/null &
      sleep 20  # the next lane finds this lane's cell locked and takes the one after
    done
    nohup "$0" _commit >> "$ROOT/logs/commit.log" 2>&1 < /dev/null &
    echo "started $lanes lane(s) on $ROOT (logs in $ROOT/logs)"
    ;;
  status)
    for csv in "$ROOT"/metaworld/steps*/*/*/seed*/eval.csv; do
      [ -f "$csv" ] && [ ! -f "$(dirname "$csv")/result.json" ] && echo "$csv: $(tail -n 1 "$csv" | cut -d, -f1-4)"
    done
    pgrep -af "sb3_rank2reward.cli .*$ROOT/" | cut -c1-200 || echo "no cell running"
    ;;
  stop)
    pkill -f "metaworld_grid.py --root $ROOT" || true
    pkill -f "sb3_rank2reward.cli .*$ROOT/" || true  # the lanes' commands only: each names a path under ROOT
    echo "lanes stopped; \`$0 start\` resumes their cells from the last checkpoints"
    ;;
  pending) grid_here --queue "$QUEUE" --pending ;;
  snapshot) grid_here --queue "$QUEUE" --snapshot ;;  # bookkeeping: the code being worked on
  commit) commit_finished ;;
  prune) grid_here --prune; df -h "$ROOT" | tail -n 1 ;;
  report)  # the 65k table, figures and docs block from the committed cells: the grid's methods and variants
    cd "$REPO"
    # seeds 3-4 where a comparison was given more seeds (door-close); a missing seed is simply not counted
    grid_here --report --seeds 0 1 2 3 4 --tasks button-press-v3 drawer-open-v3 reach-v3 push-v3 door-open-v3 door-close-v3 hammer-v3 --methods \
      rank2reward rank2reward+alpha0.1 rank2reward+alpha0.3 rank2reward+mixup rank2reward+floor-2 \
      rank2reward+horizon rank2reward+horizon+window5000 rank2reward+horizon+dfreq5000 rank2reward+demos100+horizon \
      rank2reward+fixed+noise+horizon rank2reward+fixed+noise+horizon+window5000 \
      gail gail+horizon gail+horizon+window5000 gail+horizon+dfreq5000 gail+demos100+horizon \
      gail+fixed+noise+horizon gail+fixed+noise+horizon+window5000 rank2reward+goal+horizon gail+goal+horizon \
      rank2reward+goal+horizon+trunk gail+goal+horizon+trunk rank2reward+goal+horizon+trunk+window5000 \
      gail+goal+horizon+trunk+window5000 rank2reward+fingertips+fixed+noise+horizon gail+fingertips+fixed+noise+horizon \
      rank2reward+fingertips+fixed+noise+horizon+alpha0.1 rank2reward+horizon+alpha0.1 \
      rank2reward+fingertips+goal+horizon+trunk gail+fingertips+goal+horizon+trunk \
      rank2reward+horizon+gp10 gail+horizon+gp10 rank2reward+horizon+pu0.25 gail+horizon+pu0.25 rank2reward+horizon+pu0.1 gail+horizon+pu0.1 rank2reward+fingertips+fixed+noise+horizon+gp10 \
      gail+fingertips+fixed+noise+horizon+gp10 rank2reward+fingertips+fixed+noise+horizon+window5000 \
      gail+fingertips+fixed+noise+horizon+window5000 rank2reward+horizon+jitter+nowd+long+corner4+overlap \
      rank2reward+horizon+jitter+nowd+long+corner3+overlap rank2reward+horizon+jitter+nowd+long+corner4+d10corner4+overlap \
      ranking_only+horizon+jitter+nowd+long+corner4+overlap \
      ranking_only env env+fixed airl+horizon vice+horizon ;;
  _lane) grid --queue "$QUEUE" --workers 1 ;;
  _commit) commit_loop ;;
  *) echo "usage: $0 start [LANES] | status | pending | stop | snapshot | commit | report | prune" >&2; exit 2 ;;
esac
