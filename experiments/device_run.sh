#!/usr/bin/env bash
# The GPU session (docs/benchmarks.md, docs/results.md): run from the repo root on the device machine,
# after `source /root/orso-stash/setup.sh` (packages from experiments/device_bundle.sh, the lock's
# versions). One part per device call (a call runs at most 10 minutes); every job is time-boxed, and
# long ones stop cleanly at --stop-after-s and resume in the next part on the same warm machine
# (their run folders live in runs/ there). Each part writes at most 8 files into OUT_DIR.
# Usage: bash experiments/device_run.sh OUT_DIR A|B|C|D|E|F|G|H|I|J|K|L|M|N|O|P|Q|R|S|T|U|V|W|X|Y|Z|A2|B2|D2|E2|F2|G2|H2|I2|J2|L2|M2|N2|P2|Q2|R2|S2|T2|U2|V2|V3|W3
# A-C ran on 2026-12-15 (docs/benchmarks.md); G then H on 2026-12-19 (D, E, F are G's and H's parts at
# full length, for a session with more device time); I and J on 2026-12-20; K (F's ant half) after I; L
# (block shapes, profile), M (AllegroHand's long learning check) and O (learner_compile) later that day.
# P-X were written on 2026-12-20/21 for sessions that got no machine (every start refused, each refusal ~1.5-3 min
# of device time: try a pool once its stated wait is over, not more often). device_bundle.sh packs two parts: the
# first call stashes .dev1, the second carries .dev2 and the work. W ran on 2026-12-21 (and V in part), then Z, Y's
# timing, P (TESTS_ONLY=1) and R in a second session that day; A2, B2, C2 (printed nothing; now part of E2) and
# D2 in a third.
# H2 (aborted: a garbage collection inside a capture), J2, I2 and a piece of E2 (K2) ran on 2026-12-22.
# V2 ran in the third session of 2026-12-22 (H100); V3 and W3 in the fourth (H100).
# Written in the second session of 2026-12-22, which got no machine (every start refused), so still to run, in
# this order for a session of 30 device minutes: Q2 (the whole loop, TF32 and bf16 learners, ~7 min) and S2 (P2's
# CUDA tests, the compiled rewards', fused rollout's, compiled learner's, bank's with bf16, beside R2's ant
# curves: bf16, F2's seeds; ~7 min) on one warm machine. T2 (Q2's bench, then P2's main tests) and U2 (the one
# learner, TF32 and bf16, ~4.5 min) are for less time. Still to run besides: N2 (max-autotune alone), V's split
# half (ant's live split run for the replay check, ~5 min), N (humanoid
# curves, a group of 4 candidates a call: commit the JSON after each). The others are pieces: S, T, U, X
# (humanoid / Allegro combinations), Q (Allegro bench_sim + part M's A/B), Y (the fused rollout's CUDA tests and
# whole-loop timing), Z (Allegro's bench_sim, then part M's A/B beside the CUDA tests of P and Y).
set -u
out=${1:?out dir}
part=${2:?part A, B or C}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
card() {
  nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
  date -u
  python -P orso_warp/provenance.py pins rsl-rl-lib warp-lang mujoco mujoco-warp tensordict 2>/dev/null | tr '\n' ' '
  python -c "import torch, warp, mujoco_warp, rsl_rl; print('\ninstalled: torch', torch.__version__, 'warp', warp.__version__)"
  echo "commit ${ORSO_COMMIT:-unknown} (the host gets a copy of the tree: pass ORSO_COMMIT)"
}
curves() {  # task seed stop_after_s [n_iters [set [group_size]]]: measure (or continue) one curve set; the JSON
  # goes to OUT. set: "shipped" (rewards/<task>/, the default) or a folder name under experiments/candidate_sets/.
  # group_size: the next group of candidates the committed JSON lacks; the library continues this machine's
  # unfinished run (of the set, or of the group) in its run folder; a call at a time, the JSON committed after each
  python - "$@" <<'EOF'
import sys
from orso_warp.curves import CurvesConfig, measure_curves
task, seed, stop = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
n_iters = int(sys.argv[4]) if len(sys.argv) > 4 and sys.argv[4] != "-" else None
cset = sys.argv[5] if len(sys.argv) > 5 else "shipped"
group = int(sys.argv[6]) if len(sys.argv) > 6 else None
cfg = CurvesConfig(task=task, seed=seed, n_iters=n_iters, stop_after_s=stop, progress=False, group_size=group,
                   candidates=None if cset == "shipped" else f"experiments/candidate_sets/{cset}")
r = measure_curves(cfg)  # an unfinished run of this set (or group) on this machine is continued
print(task, seed, "iterations", r["iterations_done"], "/", r["n_iters"], "complete", r["complete"],
      "curves", len(r["curves"]), "of", len(r.get("set", r["curves"])), "wall", r["wall_time_s"])
EOF
}
learn() {  # task n_iters iters_per_step stop_s limit_s [label [ppo]]: a human-reward training (killed at limit_s),
  # then its per-step utility, (learning rate, policy std) and episode length, read from the run's history (kept
  # when killed). label names the run folder (runs/learn_<task><label>); ppo: PPOConfig overrides, a Python dict
  timeout "$5" python -c "import sys
from orso_warp.config import PPOConfig
from orso_warp.orso import Orso, OrsoConfig
t, n, m, stop, label, ppo = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), sys.argv[5], sys.argv[6]
s = Orso(OrsoConfig(task=t, baseline='human', n_iters=n, budget=1, iters_per_step=m, progress=False, stop_after_s=stop,
                  run_dir=f'runs/learn_{t}{label}', record_episodes=0, ppo=PPOConfig(**eval(ppo)))).run()
print(t + label, {k: s.get(k) for k in ('task_score', 'task_score_max', 'env_steps', 'wall_time_s', 'message')})" \
    "$1" "$2" "$3" "$4" "${6:-}" "${7:-{\}}"
  python -c "import json, sys
for line in open(f'runs/learn_{sys.argv[1]}/history.jsonl'):
  r = json.loads(line)
  print(r['step'], r['env_steps'], r['utility'],
        {k: (v.get('learning_rate'), round(v.get('policy_std', float('nan')), 3)) for k, v in r['losses'].items()},
        {k: round(v.get('episode_length', 0), 1) for k, v in r['components'].items()})" "$1${6:-}"
}
ba() {  # task label n_iters iters_per_step stop_s [flags]: one human-reward curve, kept if the box cuts it
  local t=$1 l=$2 n=$3 m=$4 s=$5; shift 5
  local args="--task $t --label $l --n-iters $n --iters-per-step $m --precision tf32 --run-dir runs/ba_${t}_$l \
    --out experiments/results/before_after/${t}_$l.json --commit ${ORSO_COMMIT:-unknown} $*"
  timeout $(( s + 60 )) python experiments/before_after.py $args --stop-after-s $s > runs/ba_${t}_$l.log 2>&1 \
    || python experiments/before_after.py $args --collect-only >> runs/ba_${t}_$l.log 2>&1
  tail -n 2 runs/ba_${t}_$l.log | tee -a "$out/learn_R.txt"
  cp experiments/results/before_after/${t}_$l.json "$out/"
}
allegro() {  # label ppo stop_s: AllegroHand's human-reward training (learn), its summary line and last 45 steps
  bash -c "$(declare -f learn); learn allegro_hand 5000 25 $3 $(( $3 + 60 )) \"$1\" \"$2\"" 2>&1 \
    | grep -v "nefc overflow\|To disable the print" > "runs/learn_allegro$1.txt"
  { grep "^allegro_hand" "runs/learn_allegro$1.txt" | grep "{" | head -1
    grep -v "^allegro_hand" "runs/learn_allegro$1.txt" | tail -n 45; } | tee "$out/learn_allegro$1.txt"
}
live_ant() {  # mode budget: issue 14's live D3RB run on ant's shipped set (part V), continued if an earlier call
  # stopped it. A split run's budget B is B x n_iters iterations of all its blocks (8 x the worlds of a single run)
  local r=runs/live-ant-d3rb-$1 f=experiments/results/live/ant_d3rb_$1.json
  mkdir -p experiments/results/live
  [ -f "$f" ] && return  # committed (or finished by an earlier call on this machine)
  timeout ${LIVE_BOX:-280} python experiments/live_run.py experiments/results/curves/ant_shipped_s0.json \
    --selector d3rb --mode $1 --budget $2 --bank batched --run-dir $r --out "$f" \
    --stop-after-s $(( ${LIVE_BOX:-280} - 60 )) $([ -d $r ] && echo --resume) 2>&1 | tail -3 | tee -a "$out/live_ant.txt"
  cp "$f" "$out/" 2>/dev/null
}
allegro_bench() {  # issue 15: AllegroHand's bench_sim at 4096 and 8192 worlds (overflows, env loop vs physics only)
  # (240 s: on a fresh machine its kernels compile first; 110 s printed no row on 2026-12-21)
  timeout 240 python experiments/bench_sim.py --tasks allegro_hand --worlds 4096 8192 --steps 200 2>&1 \
    | grep -v Warning | tee "$out/bench_sim_allegro.txt"
}
compiled_tests() {  # box_s: issue 18's CUDA tests of the compiled learner, with and without graphs (-p no:logging
  # keeps Dynamo's debug log out of a failure's report, whose last lines say what did not match)
  python -c "import triton; print('triton', triton.__version__)" 2>&1 | tail -1 | tee "$out/tests_compile.txt"
  timeout "$1" python -m pytest -q -s tests/test_batched_bank.py -k "compiled_learner and cuda" -p no:logging \
    --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -60 | tee -a "$out/tests_compile.txt"  # (-s: each drift line)
}
fused_tests() {  # issue 18's CUDA tests of fused_rollout (captured, and learning as the unfused graphs)
  timeout 150 python -m pytest -q -s tests/test_fused_rollout.py -k cuda -p no:logging --tb=short 2>&1 \
    | grep -v "Warning\|DEBUG" | tail -40 | tee "$out/tests_fused.txt"
}
bt() {  # bench_train.py's whole loop, N = 10 as a humanoid training runs, its rows only (line by line: a time box
  # that ends the job keeps the rows printed so far; part C2 lost all of its on 2026-12-21 to buffered greps)
  python experiments/bench_train.py --no-stock --steps 2 --warmup 1 --iters-per-step 0 "$@" \
    2>&1 | grep --line-buffered "|\|device\|all cases\|Error"
}
reward_compile_loop() {  # the whole loop at 4096 worlds with compiled rewards and learner: env alone with 1, 8, 16
  # rewards, one learner, split K = 8, 16 (parts H2, J2, L2)
  timeout 330 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --modes split --compile on --reward-compile" \
    | tee "$out/bench_reward_compile_4096.txt"
}
prof() {  # profile_iteration.py's CUDA-event timeline of the compiled humanoid learner, its rows only
  python experiments/profile_iteration.py --task humanoid --bank batched --precision tf32 --compile \
    --timeline-only "$@" 2>&1 | grep --line-buffered "|\|humanoid\|the env\|fell back\|update alone\|Error"
}
# Isaac Lab's rsl-rl AllegroHand settings (its allegro_hand agents/rsl_rl_ppo_cfg.py), as PPOConfig overrides
ISAACLAB_ALLEGRO="{'entropy_coef': 0.005, 'learning_rate': 5e-4, 'desired_kl': 0.016, 'num_steps_per_env': 16, 'hidden_dims': (1024, 512, 256, 128)}"
card | tee "$out/card_$part.txt"
case "$part" in
A)
  # 1. The CUDA paths: batched bank parity and graphs, the guard's copies inside the captured step
  timeout 240 python -m pytest -q -x -p no:cacheprovider tests/test_batched_bank.py tests/test_guard_cuda.py \
    tests/test_step_graphs.py 2>&1 | tail -25 | tee "$out/gpu_tests.txt"
  # 2. Learning curves: cartpole's shipped set, seed 0 (8 arms x 4096 worlds)
  timeout 260 bash -c "$(declare -f curves); curves cartpole 0 200" 2>&1 | tail -5 | tee "$out/curves_cartpole_s0.txt"
  # 3. The guard's cost in the graphed step (cartpole: the tight case)
  timeout 70 python experiments/bench_guard.py --tasks cartpole --worlds 4096 --steps 200 2>&1 | tail -12 \
    | tee "$out/bench_guard.txt"
  ;;
B)
  # 4. Cartpole curves: finish seed 0, then seeds 1 and 2
  for s in 0 1 2; do
    timeout 200 bash -c "$(declare -f curves); curves cartpole $s 150" 2>&1 | tail -3 | tee -a "$out/curves_cartpole.txt"
  done
  # 5. Live ORSO runs on the same candidates (replay check): D3RB single, stock and batched bank
  timeout 150 python experiments/live_run.py experiments/results/curves/cartpole_shipped_s0.json --selector d3rb \
    --mode single --budget 2 --bank batched --run-dir runs/live-cartpole-d3rb-single \
    --out experiments/results/live/cartpole_d3rb_single.json --stop-after-s 130 2>&1 | tail -3 | tee "$out/live.txt"
  cp experiments/results/curves/cartpole_shipped_s*.json experiments/results/live/*.json "$out/" 2>/dev/null
  ;;
C)
  # 6. Ant curves, seed 0 (8 arms x 4096 worlds, n_iters 500); resumes where an earlier part stopped
  timeout 570 bash -c "$(declare -f curves); curves ant 0 530" 2>&1 | tail -3 | tee "$out/curves_ant.txt"
  cp experiments/results/curves/ant_shipped_s0.json "$out/" 2>/dev/null
  ;;
D)
  # 7. Issue 15: the four new tasks' env loop vs physics only, overflows (new kernels compile here)
  timeout 260 python experiments/bench_sim.py --tasks ballbalance allegro_hand shadow_hand franka_cabinet \
    --worlds 4096 8192 --steps 200 2>&1 | tee "$out/bench_sim_new.txt"
  # 8. Issue 18: where an iteration goes, and the whole loop against the env loop alone (humanoid)
  timeout 140 python experiments/profile_iteration.py --task humanoid --bank batched 2>&1 | head -40 \
    | tee "$out/profile_batched.txt"
  timeout 120 python experiments/bench_train.py --ks 8 --steps 3 --warmup 2 2>&1 | tee "$out/bench_train.txt"
  ;;
E)
  # 9. Issue 15's learning check (human reward, 40 iterations) and issue 21's before/after curves
  # (human-reward ant and humanoid, 300 iterations, on the tree before issue 21 -- dab63b1, carried as
  # .dev-before: git archive dab63b1 orso_warp envs rewards -- and on this one). Eight processes share
  # the card: these are learning curves, not timings.
  mkdir -p runs experiments/results/before_after
  for t in ballbalance allegro_hand shadow_hand franka_cabinet; do
    timeout ${LEARN_TIMEOUT:-500} python -c "import sys
from orso_warp.orso import Orso, OrsoConfig
s = Orso(OrsoConfig(task=sys.argv[1], baseline='human', n_iters=40, budget=1, iters_per_step=4, progress=False,
                    run_dir=sys.argv[2], record_episodes=0)).run()
print(sys.argv[1], 'score', s['task_score'], 'wall', s['wall_time_s'])" $t runs/learn_$t > "runs/learn_$t.log" 2>&1 &
  done
  site=${PYTHONPATH%%:*}
  for t in ant humanoid; do
    for label in before after; do
      if [ $label = before ]; then tree=$PWD/.dev-before; commit=dab63b1; else tree=$PWD; commit=${ORSO_COMMIT:-unknown}; fi
      ba="experiments/before_after.py --task $t --label $label --n-iters ${BA_ITERS:-300} --run-dir runs/ba_${t}_$label \
          --out experiments/results/before_after/${t}_$label.json --commit $commit"
      # python FILE puts the script's folder, not the working one, first on sys.path: PYTHONPATH picks the tree
      (PYTHONPATH=$site:$tree timeout ${BA_TIMEOUT:-520} python $ba > "runs/ba_${t}_$label.log" 2>&1 \
        || PYTHONPATH=$site:$tree python $ba --collect-only >> "runs/ba_${t}_$label.log" 2>&1) &
    done
  done
  # issue 18: the same ant training on the stock rsl-rl bank (the "after" runs use the batched bank)
  timeout ${BA_TIMEOUT:-520} python experiments/before_after.py --task ant --label after-stock --bank stock --n-iters ${BA_ITERS:-300} \
    --run-dir runs/ba_ant_after-stock --out experiments/results/before_after/ant_after-stock.json \
    --commit ${ORSO_COMMIT:-unknown} > runs/ba_ant_after-stock.log 2>&1 || python experiments/before_after.py --task ant \
    --label after-stock --bank stock --n-iters ${BA_ITERS:-300} --run-dir runs/ba_ant_after-stock --collect-only \
    --out experiments/results/before_after/ant_after-stock.json --commit ${ORSO_COMMIT:-unknown} >> runs/ba_ant_after-stock.log 2>&1 &
  wait
  tail -n 3 runs/learn_*.log runs/ba_*.log | tee "$out/learn_new_and_before_after.txt"
  tar czf "$out/before_after.tgz" experiments/results/before_after
  ;;
F)
  # 10. Issue 14: the parametric set of 16 (orso-warp generate --generator parametric -k 16 --seed 0, committed
  # under experiments/candidate_sets/): cartpole to the end, then ant as far as the part's time goes
  # (resumes in a later part on the same warm machine)
  timeout 200 bash -c "$(declare -f curves); curves cartpole 0 170 - cartpole_parametric16" 2>&1 | tail -3 | tee "$out/curves_param.txt"
  timeout 360 bash -c "$(declare -f curves); curves ant 0 330 - ant_parametric16" 2>&1 | tail -3 | tee -a "$out/curves_param.txt"
  cp experiments/results/curves/*_parametric16_s0.json "$out/" 2>/dev/null
  ;;
G)
  # One call when the session has time for one: the timings first, alone on the card (issue 15's bench_sim
  # at 4096 worlds, issue 12's bench_train on the locked versions), then E's learning checks and the
  # before/after curves (200 iterations) side by side.
  timeout 210 python experiments/bench_sim.py --tasks ballbalance allegro_hand shadow_hand franka_cabinet \
    --worlds 4096 --steps 200 2>&1 | tee "$out/bench_sim_new.txt"
  timeout 100 python experiments/bench_train.py --worlds 4096 --ks 1 8 --modes split --steps 3 --warmup 1 \
    2>&1 | tee "$out/bench_train.txt"
  BA_ITERS=200 BA_TIMEOUT=200 LEARN_TIMEOUT=200 bash "$0" "$out" E
  ;;
H)
  # After G on the same warm machine (2026-12-19): the profile of one iteration (issue 18), alone on the
  # card; then 200-iteration human-reward learning checks of two new tasks (issue 15) beside cartpole's
  # parametric-16 curves (issue 14)
  timeout 130 python experiments/profile_iteration.py --task humanoid --bank batched 2>&1 | head -45 \
    | tee "$out/profile_batched.txt"
  mkdir -p runs
  for t in allegro_hand franka_cabinet; do
    timeout 290 python -c "import sys
from orso_warp.orso import Orso, OrsoConfig
s = Orso(OrsoConfig(task=sys.argv[1], baseline='human', n_iters=200, budget=1, iters_per_step=10, progress=False,
                    stop_after_s=270, run_dir=sys.argv[2], record_episodes=0)).run()
print(sys.argv[1], s)" $t runs/learn200_$t > runs/learn200_$t.log 2>&1 &
  done
  timeout 290 bash -c "$(declare -f curves); curves cartpole 0 260 - cartpole_parametric16" > runs/cp16.log 2>&1
  wait
  tail -n 4 runs/learn200_*.log runs/cp16.log | tee "$out/learn200_cp16.txt"
  for t in allegro_hand franka_cabinet; do  # each selection step's utility (10 PPO iterations a step)
    echo "== $t: step env_steps utility" >> "$out/learn200_cp16.txt"
    python -c "import json, sys
for line in open(sys.argv[1]): r = json.loads(line); print(r['step'], r['env_steps'], r['utility'])" \
      runs/learn200_$t/history.jsonl >> "$out/learn200_cp16.txt"
  done
  cp experiments/results/curves/cartpole_parametric16_s0.json "$out/" 2>/dev/null
  ;;
I)
  # Issue 18, alone on the card: with TESTS=1 the CUDA tests (J runs them too), with PROFILE=1 one humanoid
  # iteration profiled, then the whole loop against the env loop alone, K = 1, 8, 16, single and split at
  # 4096 worlds, split at 8192, fp32 and tf32 learners (rows print as they finish: a timeout keeps them).
  [ -n "${TESTS:-}" ] && timeout 200 python -m pytest -q -p no:cacheprovider tests/test_batched_bank.py \
    tests/test_guard_cuda.py tests/test_step_graphs.py 2>&1 | tail -25 | tee "$out/gpu_tests.txt"
  [ -n "${PROFILE:-}" ] && timeout 150 python experiments/profile_iteration.py --task humanoid --bank batched 2>&1 \
    | head -45 | tee "$out/profile_batched.txt"
  timeout ${BENCH_TIMEOUT:-200} python experiments/bench_train.py --worlds 4096 --ks 1 8 16 --precisions fp32 tf32 \
    --steps 3 --warmup 2 2>&1 | grep -v Warning | tee "$out/bench_train.txt"
  timeout ${BENCH_TIMEOUT:-140} python experiments/bench_train.py --worlds 8192 --ks 1 8 16 --modes split --no-stock \
    --precisions fp32 tf32 --steps 3 --warmup 2 2>&1 | grep -v Warning | tail -n +3 | tee -a "$out/bench_train.txt"
  ;;
J)
  # Learning, four jobs sharing the card (curves, not timings): the three Isaac tasks' human rewards with
  # Isaac Gym's PPO settings and reward scale (issue 15), and the human-reward ant with TF32 learners
  # against the committed fp32 curve (issue 18). Each prints its per-step utility, learning rate and
  # episode length; they stop by time (stop_after_s), n_iters is an upper bound. Meanwhile the CUDA tests
  # on this tree (the batched bank is now the default).
  mkdir -p runs experiments/results/before_after
  stop=${LEARN_STOP:-450}; limit=$((stop + 90))  # a shorter device call: LEARN_STOP=250
  ba="experiments/before_after.py --task ant --label after-tf32 --precision tf32 --n-iters 200 \
      --run-dir runs/ba_ant_after-tf32 --out experiments/results/before_after/ant_after-tf32.json --commit ${ORSO_COMMIT:-unknown}"
  (timeout $limit python $ba > runs/ba_ant_after-tf32.log 2>&1 || python $ba --collect-only >> runs/ba_ant_after-tf32.log 2>&1) &
  bash -c "$(declare -f learn); learn franka_cabinet 1500 20 $stop $limit" > runs/learn_franka_cabinet.log 2>&1 &
  for t in allegro_hand shadow_hand; do
    bash -c "$(declare -f learn); learn $t 2000 25 $stop $limit" > runs/learn_$t.log 2>&1 &
  done
  timeout 300 python -m pytest -q -p no:cacheprovider tests/test_batched_bank.py tests/test_guard_cuda.py \
    tests/test_step_graphs.py 2>&1 | tail -25 > "$out/gpu_tests.txt"
  wait
  tail -n 45 runs/ba_ant_after-tf32.log runs/learn_*.log | grep -v "nefc overflow\|To disable the print" > "$out/learn_J.txt"
  cp experiments/results/before_after/ant_after-tf32.json "$out/" 2>/dev/null
  ;;
L)
  # Issue 18, alone on the card: the batched bank's block shapes (rows per block ~ N / (blocks x K)), then the
  # profile of one humanoid iteration and of the env alone (150 s: kernel compilation comes first on a fresh
  # machine)
  timeout 230 python experiments/bench_train.py --worlds 4096 --ks 1 8 --blocks-per-arm 4 16 32 --no-stock \
    --steps 3 --warmup 2 2>&1 | grep -v Warning | tee "$out/bench_blocks.txt"
  timeout 200 python experiments/profile_iteration.py --task humanoid --bank batched --precision tf32 2>&1 \
    | grep -v "Warning\|profiler_st" | head -90 | tee "$out/profile_batched.txt"
  ;;
M)
  # Issue 15: AllegroHand's human reward alone on the card for a whole call (Isaac Gym trains it for 5000
  # iterations of 16384 x 8 steps; 17 M env steps shared with three jobs reached no goal on 2026-12-20)
  # (the summary line comes first, before the history: on 2026-12-20 tail -n 60 alone cut it off).
  # With ALLEGRO_AB=1 two trainings share the card: the task's settings (Isaac Gym's rl_games ones) and Isaac
  # Lab's rsl-rl AllegroHand settings (entropy 0.005, learning rate 5e-4, KL 0.016, 16 steps, MLP 1024-512-256-128)
  mkdir -p runs
  allegro "" "{}" "${LEARN_STOP:-520}" &
  [ -n "${ALLEGRO_AB:-}" ] && allegro _isaaclab "$ISAACLAB_ALLEGRO" "${LEARN_STOP:-520}" &
  wait
  ;;
O)
  # Issue 18: the torch.compile'd learner (learner_compile): its CUDA tests, the whole loop against the env loop
  # alone with and without it (compilation in each compiled case's warm-up), and its CUDA-event timeline
  python -c "import triton; print('triton', triton.__version__)" 2>&1 | tail -1 | tee "$out/tests_compile.txt"
  # (CUDA tests only: the CPU compile test builds C++ here and ate the 2026-12-20 call's time box; -p no:logging
  # keeps Dynamo's debug log out of a failure's report, whose last lines say what did not match)
  timeout 150 python -m pytest -q tests/test_batched_bank.py -k "compiled_learner_in_cuda or cuda_graphs or tf32" \
    -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -40 | tee -a "$out/tests_compile.txt"
  timeout 290 python experiments/bench_train.py --worlds 4096 --ks 1 8 --compile off on --no-stock --steps 3 \
    --warmup 2 2>&1 | grep -v "Warning\|DEBUG" | grep "|\|device\|all cases" | tee "$out/bench_compile.txt"
  timeout 140 python experiments/profile_iteration.py --task humanoid --bank batched --precision tf32 --compile \
    --timeline-only 2>&1 | grep "|\|humanoid\|the env\|fell back" | tee "$out/profile_compiled.txt"
  # split mode (8 blocks over the 7 shipped arms) runs ~10% behind single: where its iteration goes
  timeout 100 python experiments/profile_iteration.py --task humanoid --bank batched --precision tf32 --mode split \
    --k 8 --timeline-only 2>&1 | grep "|\|humanoid\|the env\|fell back" | tee "$out/profile_split.txt"
  ;;
P)
  # Issue 18: the compiled learner's CUDA tests, with and without graphs (part O's failed, its reason not
  # captured), then the whole loop with it, one arm and split K = 8, 16 (K = 16 not timed yet), beside the env
  # alone with split's K rewards (split's gap to single: the candidates' rewards or the learners'?)
  compiled_tests 180
  [ -n "${TESTS_ONLY:-}" ] && { fused_tests; exit 0; }  # TESTS_ONLY=1: with part Y's fused-rollout tests, ~4 min
  # (N = 10 iterations per selection step, as a humanoid training runs: the N = 1 figures so far also paid a
  # selection step's bookkeeping, and in single mode a reset of every world, per iteration)
  timeout 300 python experiments/bench_train.py --worlds 4096 --ks 1 8 16 --modes split --compile on --no-stock \
    --steps 2 --warmup 1 --iters-per-step 0 2>&1 | grep -v "Warning\|DEBUG" | grep "|\|device\|all cases" | tee "$out/bench_compile_k16.txt"
  ;;
A2)
  # Issue 18 (2026-12-21, third session): where the one learner's and split K = 8's iterations go, compiled, at
  # N = 1 and N = 10, each beside the env alone under uniform, N(0, 1) and the loop's own actions (replayed from
  # the same start state, env_reference.py), and the update's kernels (~6 min)
  timeout 170 bash -c "$(declare -f prof); prof --baseline human --update-kernels" | tee "$out/profile_one.txt"
  timeout 130 bash -c "$(declare -f prof); prof --baseline human --iters-per-step 10 --iters 2" | tee "$out/profile_one_n10.txt"
  timeout 170 bash -c "$(declare -f prof); prof --mode split --k 8 --iters-per-step 5 --iters 2 --update-kernels" \
    | tee "$out/profile_split.txt"
  ;;
B2)
  # Issue 18 (2026-12-21, third session), after the aligned parameter layout and the one-arm matmul: the one
  # learner's profile with the update's kernels, the whole loop at 4096 worlds compiled (K = 1, 8, 16, single and
  # split, N = 10 as a humanoid training runs) and the eager one learner, then the bank's CUDA tests (~9 min)
  timeout 120 bash -c "$(declare -f prof); prof --baseline human --update-kernels" | tee "$out/profile_one.txt"
  timeout 300 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --compile on" | tee "$out/bench_4096.txt"
  timeout 60 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 --modes single" | tee "$out/bench_4096_eager.txt"
  timeout 90 python -m pytest -q tests/test_batched_bank.py -k cuda -p no:logging --tb=short 2>&1 \
    | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_bank.txt"
  ;;
E2)
  # Issue 18, for the next session (part C2 of 2026-12-21 was this and printed nothing: its greps buffered the rows
  # and each time box cut its job; bt greps line by line now): the compiled one learner with max-autotune and with
  # the fused rollout, each and both (with the pipelined iteration), then the compiled whole loop at 8192 worlds for
  # the cases not yet timed there (single K = 8, 16, split K = 16) (~9 min)
  timeout 300 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 --compile on autotune --fused off on" \
    | tee "$out/bench_autotune_fused.txt"
  # (E2_8192=0: the first half only, the 8192-world cases left for a later call of the session)
  [ "${E2_8192:-1}" = 1 ] && timeout 240 bash -c "$(declare -f bt); bt --worlds 8192 --ks 8 16 --compile on" \
    | tee "$out/bench_8192.txt"
  ;;
F2)
  # Issue 18, for the next session: two more seeds of the ant's compiled and eager TF32 curves, four trainings
  # sharing the card (curves, not timings; ~7 min): whether learner_compile can be the default on CUDA
  mkdir -p runs experiments/results/before_after
  for seed in 1 2; do
    ba ant compiled-s$seed 200 5 "${R_STOP:-330}" --compile --seed $seed &
    ba ant tf32-s$seed 200 5 "${R_STOP:-330}" --seed $seed &
  done
  wait
  ;;
G2|M2)
  # Issue 18, for the next session (M2 names it in 2026-12-22's list): the fused rollout's CUDA tests with three
  # nudged twins (one failed on 2026-12-21 against one twin), the compiled learner's, the bank's and the host
  # copy's CUDA tests (~6 min)
  fused_tests
  compiled_tests 150
  timeout 120 python -m pytest -q tests/test_batched_bank.py tests/test_host_copy.py -k "cuda and not compiled" \
    -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_bank.txt"
  ;;
N2)
  # Issue 18, for the next session: the one learner with learner_compile_mode="max-autotune", alone in a call
  # (its compilation outlasted part K2's 270 s box on 2026-12-22), the compiled rewards on (~9 min)
  timeout 540 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 --compile autotune --reward-compile" \
    | tee "$out/bench_autotune.txt"
  ;;
P2)
  # Issue 18 (2026-12-22, second session), the CUDA tests of this tree (~7 min): the compiled rewards' inside the
  # captured step (part L2's), the fused rollout's with three nudged twins, the compiled learner's, then the
  # bank's (the paired actor-critic layout; bf16 hidden layers in graphs, eager and compiled) and the host copy's
  timeout 150 python -m pytest -q -s tests/test_reward_compile.py -k cuda -p no:logging --tb=short 2>&1 \
    | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_reward_compile.txt"
  fused_tests
  compiled_tests 150
  timeout 150 python -m pytest -q -s tests/test_batched_bank.py tests/test_host_copy.py -k "cuda and not compiled_learner" \
    -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_bank.txt"
  ;;
Q2)
  # Issue 18 (2026-12-22, second session): the whole loop at 4096 worlds, compiled learner and rewards, TF32 and
  # bf16 learners (the paired actor-critic layout in both), then, in what is left of the box, the one learner's
  # timeline with its update's kernels (~9 min)
  timeout 400 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --modes split --compile on --reward-compile \
    --precisions tf32 bf16" | tee "$out/bench_4096.txt"
  left=$(( 560 - SECONDS )); [ $left -gt 60 ] && timeout $left bash -c "$(declare -f prof); prof --baseline human \
    --iters-per-step 10 --iters 2 --update-kernels --reward-compile" | tee "$out/profile_one.txt"
  ;;
R2)
  # Issue 18 (2026-12-22, second session): the ant's learning curves, seven trainings sharing the card (curves,
  # not timings, ~8 min): bf16 compiled (seeds 0-2), TF32 compiled and TF32 eager (seeds 1-2; seed 0 of each
  # is committed): whether bf16 learns as TF32 does, whether learner_compile can be the default
  mkdir -p runs experiments/results/before_after
  stop=${R_STOP:-400}
  for seed in 0 1 2; do ba ant bf16-s$seed 200 5 $stop --compile --precision bf16 --seed $seed & done
  for seed in 1 2; do
    ba ant compiled-s$seed 200 5 $stop --compile --seed $seed &
    ba ant tf32-s$seed 200 5 $stop --seed $seed &
  done
  wait
  ;;
U2)
  # The least that says something (~4.5 min on a fresh machine): the one learner with TF32 and with bf16 hidden
  # layers (the paired layout in both) against the env loop alone, compiled learner and reward
  timeout ${U2_BOX:-260} bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 --compile on --reward-compile \
    --precisions tf32 bf16" | tee "$out/bench_one_4096.txt"
  ;;
T2)
  # For a session with time for one call (~9 min): Q2's whole loop (TF32 and bf16 learners), then the compiled
  # rewards' and the bank's CUDA tests (bf16 and the paired layout among them) in what is left of T2_BOX seconds
  timeout 400 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --modes split --compile on --reward-compile \
    --precisions tf32 bf16" | tee "$out/bench_4096.txt"
  left=$(( ${T2_BOX:-575} - SECONDS )); [ $left -gt 30 ] && timeout $(( left < 80 ? left : 80 )) python -m pytest -q -s \
    tests/test_reward_compile.py -k cuda -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -30 \
    | tee "$out/tests_reward_compile.txt"
  left=$(( ${T2_BOX:-575} - SECONDS )); [ $left -gt 30 ] && timeout $left python -m pytest -q -s tests/test_batched_bank.py -k "cuda and not compiled_learner" \
    -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_bank.txt"
  ;;
W3)
  # Issue 18 (fourth session of 2026-12-22, after V3 met the 4096-world goals): the defaults at 8192 worlds (one
  # learner, split K = 8, 16), then the bank's CUDA tests (the compiled learner's among them) and the fused
  # rollout's alone on the card (~9.5 min)
  timeout 300 bash -c "$(declare -f bt); bt --worlds 8192 --ks 1 8 16 --modes split" | tee "$out/bench_8192.txt"
  left=$(( 430 - SECONDS )); [ $left -gt 60 ] && timeout $left python -m pytest -q -s tests/test_batched_bank.py \
    tests/test_host_copy.py -k "cuda" -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -40 \
    | tee "$out/tests_bank.txt"
  left=$(( ${W3_BOX:-570} - SECONDS )); [ $left -gt 30 ] && timeout $left python -m pytest -q -s \
    tests/test_fused_rollout.py -k cuda -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -40 \
    | tee "$out/tests_fused.txt"
  ;;
V3)
  # Issue 18, for the next session (~9.5 min): the whole loop with the library's defaults on CUDA (bf16 learners,
  # compiled learner and rewards: no precision or compile flags) after 4aecc31 (each layer's bias added after a
  # bmm, not baddbmm's copy of it) and split mode's blocks without padding (slot_group), at 4096 worlds (one
  # learner, split K = 8, 16) with the TF32 one learner beside it, then the one bf16 learner's timeline and
  # update kernels
  timeout 330 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --modes split" | tee "$out/bench_4096.txt"
  timeout $(( 400 - SECONDS )) bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 --precisions tf32" \
    | grep "one learner" | tee -a "$out/bench_4096.txt"
  left=$(( ${V3_BOX:-560} - SECONDS )); [ $left -gt 60 ] && timeout $left python experiments/profile_iteration.py \
    --task humanoid --bank batched --precision bf16 --compile --reward-compile --timeline-only --baseline human \
    --iters-per-step 10 --iters 2 --update-kernels 2>&1 | grep --line-buffered "|\|humanoid\|the env\|fell back\|update alone\|Error" \
    | tee "$out/profile_one_bf16.txt"
  ;;
V2)
  # Issue 18 (2026-12-22, third session): Q2's whole loop after the update's weight gradients were cut into row
  # chunks (stacked_models.SPLIT_MATRICES; Q2 on an H100 that morning: the one TF32 learner 0.72, its update
  # 30.8 ms, half of it in two-matrix weight-gradient matmuls), TF32 and bf16, then the one learner's timeline
  # with its update's kernels, then the bank's and the compiled learner's CUDA tests in what is left (~9.5 min)
  timeout 330 bash -c "$(declare -f bt); bt --worlds 4096 --ks 1 8 16 --modes split --compile on --reward-compile \
    --precisions tf32 bf16" | tee "$out/bench_4096.txt"
  left=$(( 440 - SECONDS )); [ $left -gt 60 ] && timeout $left bash -c "$(declare -f prof); prof --baseline human \
    --iters-per-step 10 --iters 2 --update-kernels --reward-compile" | tee "$out/profile_one.txt"
  left=$(( ${V2_BOX:-570} - SECONDS )); [ $left -gt 30 ] && timeout $left python -m pytest -q -s tests/test_batched_bank.py \
    -k "cuda" -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_bank.txt"
  ;;
S2)
  # P2's tests beside R2's curves (neither is a timing, so they may share the card), for a session whose device
  # time allows two calls: this, then Q2 alone on the card (~7 min). R2's files come back as one tarball
  # (a call returns at most 8 files)
  R_STOP=${R_STOP:-360} bash "$0" "$out/r2" R2 > "$out/r2.log" 2>&1 &
  bash "$0" "$out" P2
  wait
  mv "$out/r2.log" "$out/r2/"; tar czf "$out/R2.tgz" -C "$out" r2 && rm -rf "$out/r2"
  ;;
H2|L2)
  # Issue 18 (2026-12-22): compiled rewards (reward_compile): their CUDA test inside the captured step, then the
  # whole loop at 4096 worlds with them, the references included (env alone with 1, 8, 16 compiled rewards; one
  # learner; split K = 8, 16), compiled learner (~6 min). L2, for the next session: the same on the tree after
  # 2026-12-22's calls (the guard's sums inside the reward graph, no duck sizing; the test on cart-pole)
  timeout 150 python -m pytest -q -s tests/test_reward_compile.py -k cuda -p no:logging --tb=short 2>&1 \
    | grep -v "Warning\|DEBUG" | tail -30 | tee "$out/tests_reward_compile.txt"
  reward_compile_loop
  ;;
J2)
  # Issue 18 (2026-12-22): H2's whole loop with compiled rewards aborted at its 8-reward case (capture
  # invalidated, in C++; the capture now runs with Python's garbage collector off): the compiled rewards' CUDA
  # tests one by one, with Python's stack on an abort and Dynamo's recompiles, then H2's whole loop (~8 min)
  for t in 64 4096; do
    TORCH_LOGS=recompiles timeout 120 python -X faulthandler -m pytest -q -s tests/test_reward_compile.py -k "cuda and $t" \
      -p no:logging --tb=short 2>&1 | grep -v "Warning\|DEBUG" | tail -40 | tee -a "$out/tests_reward_compile.txt"
  done
  reward_compile_loop
  ;;
I2)
  # Issue 18 (2026-12-22): the same at 8192 worlds, single and split K = 8, 16 and the one learner (~8 min)
  timeout 540 bash -c "$(declare -f bt); bt --worlds 8192 --ks 1 8 16 --compile on --reward-compile" \
    | tee "$out/bench_reward_compile_8192.txt"
  ;;
D2)
  # Issue 18: the ant's human-reward curve with the aligned layout and one-arm matmul, compiled (200 iterations,
  # TF32) beside the curves before it (ant_after-compiled.json, ant_after-tf32.json), then the fused rollout's
  # and the bank's CUDA tests (~6 min)
  mkdir -p runs experiments/results/before_after
  ba ant after-aligned 200 5 "${R_STOP:-230}" --compile
  fused_tests
  ;;
Y)
  # Issue 18: fused_rollout (the batched bank's rollout inside the env step's graphs, 2026-12-21): its CUDA tests,
  # then the whole loop with and without it, one arm and ORSO single / split K = 8 (~5 min)
  fused_tests
  timeout 300 python experiments/bench_train.py --worlds 4096 --ks 1 8 --fused off on --no-stock --steps 3 \
    --warmup 2 2>&1 | grep -v "Warning\|DEBUG" | grep "|\|device\|all cases\|Error" | tee "$out/bench_fused.txt"
  ;;
Z)
  # The second work call of a session (after W, ~9 min): issue 15's Allegro bench_sim on the re-posed scene alone
  # on the card, then part M's two Allegro trainings (ALLEGRO_AB) beside issue 18's CUDA tests of the compiled
  # learner (part P's) and of the fused rollout (part Y's): correctness, not timings, so they may share the card
  allegro_bench
  LEARN_STOP=${LEARN_STOP:-300} ALLEGRO_AB=1 bash "$0" "$out" M > /dev/null &
  compiled_tests 200
  fused_tests
  wait
  rm -f "$out/card_M.txt"
  ;;
Q)
  # Issue 15 on the re-posed AllegroHand scene: bench_sim at 4096 and 8192 worlds (overflows, env loop vs
  # physics only), then the human reward's learning check (part M) for the rest of the call
  allegro_bench
  LEARN_STOP=${LEARN_STOP:-360} ALLEGRO_AB=1 bash "$0" "$out" M
  ;;
R)
  # Issue 18: the compiled learner's learning curve (ant, human reward, 200 iterations, TF32) beside the eager
  # one (before_after/ant_after-tf32.json); issue 14: the humanoid's human reward for its whole n_iters (1000
  # iterations, N = 10), which no run has trained to the end yet
  mkdir -p runs experiments/results/before_after
  ba ant after-compiled 200 5 "${R_STOP:-230}" --compile  # the eager tf32 curve's 200 iterations (178.8 s)
  [ -n "${HUMANOID_STOP:-}" ] && ba humanoid full 1000 10 "$HUMANOID_STOP"  # ~200 s of the card: when the session has it
  ;;
S)
  # One call for a session with ~10 minutes of the card: issue 15's Allegro bench_sim alone on the card, then two
  # trainings sharing it (learning curves, not timings): issue 14's humanoid human reward for its whole n_iters,
  # and the Allegro human reward with Isaac Lab's rsl-rl AllegroHand settings (part M's second arm)
  allegro_bench
  mkdir -p runs experiments/results/before_after
  ba humanoid full 1000 10 ${HUMANOID_STOP:-330} &
  allegro _isaaclab "$ISAACLAB_ALLEGRO" "${LEARN_STOP:-330}"
  wait
  ;;
T)
  # Five minutes of the card: issue 14's humanoid human reward for its whole n_iters (1000 iterations, N = 10),
  # alone on the card (~140 s of training on an H200 after start-up)
  mkdir -p runs experiments/results/before_after
  ba humanoid full 1000 10 ${HUMANOID_STOP:-230}
  ;;
U)
  # For a session left with one short work call (~7 min): issue 14's humanoid human reward for its whole
  # n_iters alone on the card (part T), then issue 15's Allegro bench_sim on the re-posed scene (part S's first job)
  bash "$0" "$out" T
  allegro_bench
  ;;
V)
  # Issue 14: live ORSO runs on ant's shipped set (the replay check so far is cartpole's alone, where every arm
  # reaches 500): D3RB, batched bank, single (budget 2) then split (budget 1) mode, one after the other (the
  # single run's rate is the report's wall-clock axis); each stops cleanly before its box, the next call continues it
  live_ant single 2  # 98 M env steps, ~60 s on an H100
  live_ant split 1   # 393 M env steps (8 blocks), ~130 s
  ;;
X)
  # For a session left with ~4 minutes of the card: V's single-mode run (issue 14), then Allegro's bench_sim on
  # the re-posed scene (issue 15)
  live_ant single 2
  allegro_bench
  ;;
W)
  # Parts V and T in one call (~8 min): V's single-mode run alone on the card (its rate is the report's
  # wall-clock axis), then the humanoid's full training (T) beside V's split run (neither is a timing)
  live_ant single 2
  mkdir -p runs experiments/results/before_after
  ba humanoid full 1000 10 ${HUMANOID_STOP:-270} &
  LIVE_BOX=${LIVE_BOX:-330} live_ant split 1
  wait
  ;;
N)
  # Issue 14: humanoid's shipped curves, seed 0 (8 arms x 1000 iterations x 4096 worlds, ~2x the ant's cost per
  # step: about two calls), in groups of 4 candidates (HUMANOID_GROUP), one group a call: commit the JSON after
  # each call (a lost machine then loses one group at most); repeat until "complete True"
  timeout 585 bash -c "$(declare -f curves); curves humanoid 0 ${CURVES_STOP:-480} - shipped ${HUMANOID_GROUP:-4}" \
    2>&1 | tail -3 | tee -a "$out/curves_humanoid.txt"
  cp experiments/results/curves/humanoid_shipped_s0.json "$out/" 2>/dev/null
  ;;
K)
  # Issue 14: ant's parametric-16 curves (18 arms x 500 iterations, ~9 min of GPU alone), part F's ant half at
  # full length. Run it twice back to back on the same warm machine: the second call resumes the run folder
  # (runs/ on the device) and finishes; each call returns the curve file as far as it got. The run's clock
  # starts after start-up (~60 s of kernel compilation on a fresh machine): at 540 s the 585 s box killed the
  # first call on 2026-12-20 before its clean stop (it resumed from the last selection step all the same).
  timeout 585 bash -c "$(declare -f curves); curves ant 0 ${CURVES_STOP:-480} - ant_parametric16" 2>&1 | tail -3 \
    | tee -a "$out/curves_ant_param.txt"
  cp experiments/results/curves/ant_parametric16_s0.json "$out/" 2>/dev/null
  ;;
esac
ls -la "$out"
