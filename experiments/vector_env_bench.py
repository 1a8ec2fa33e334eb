"""Steps per second of the batched vector environment against Gymnasium's SyncVectorEnv.

For N = 1, 16, 256 lanes of ``afc_mj/ArmCircle-v1`` with uniform random actions in [-1, 1]
(one fixed draw per N, the same for both), this times, alternately in one process (A B A B ...,
``--repeats`` times), ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``
(:class:`afc_mj.envs.vector.VectorLearningEnv`) and ``vectorization_mode="sync"`` (a
``SyncVectorEnv`` of single ``LearningEnv``\\ s), and reports, over the repeats, the best
(the shortest time), the median and the worst of:

* env steps/s: lanes x ``step()`` calls per wall second. One env step is ``frame_skip`` = 10
  control periods of 1 ms (one MuJoCo step each on the arm); an autoreset step counts as a
  step, as Gymnasium counts it;
* physics steps/s: control periods actually simulated per wall second (an autoreset step
  simulates none), the number to compare with MuJoCo's own step rate;
* CPU s per env step: this process's CPU time over its threads (less sensitive to others
  sharing the cores than wall time).

The sync env is timed over fewer steps at large N (its per-step rate is what is kept). The goal
of issue 17 is 75 000 env steps/s at N = 256 (50 x the old single environment's 1 500) on 2
cores. Writes a JSON (``--out``, default ``docs/vector_env.json``) with the load (``uptime``)
before and after, and prints a table.

    python experiments/vector_env_bench.py [--out docs/vector_env.json] [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import afc_mj.envs  # noqa: F401 (registers the ids)

ENV_ID = "afc_mj/ArmCircle-v1"
GOAL = 75_000  # env steps/s at N = 256: 50 x 1 500
LANES = (1, 16, 256)
# (vector steps, sync steps) per timed repeat
STEPS = {1: (600, 300), 16: (300, 30), 256: (120, 3)}


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _physics(env) -> int:
    u = env.unwrapped
    return u.physics_steps if hasattr(u, "physics_steps") else -1


def _time(env, actions: np.ndarray, steps: int, frame_skip: int) -> dict[str, float]:
    p0 = _physics(env)
    auto = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        _, _, te, tr, _ = env.step(actions[k % len(actions)])
        auto += int(te.sum() + tr.sum())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = actions.shape[1]
    # the sync env simulates frame_skip periods per lane-step except on its autoreset steps
    physics = _physics(env) - p0 if p0 >= 0 else (n * steps - auto) * frame_skip
    return {"env_steps_per_s": n * steps / wall, "physics_steps_per_s": physics / wall,
            "cpu_s_per_env_step": cpu / (n * steps), "steps": steps, "wall_s": wall}


def _summary(runs: list[dict]) -> dict:
    out = {}
    for key in ("env_steps_per_s", "physics_steps_per_s", "cpu_s_per_env_step"):
        v = np.array([r[key] for r in runs])
        out[key] = {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}
    # the best run: the highest rate, the least CPU
    out["best"] = {"env_steps_per_s": out["env_steps_per_s"]["max"],
                   "physics_steps_per_s": out["physics_steps_per_s"]["max"],
                   "cpu_s_per_env_step": out["cpu_s_per_env_step"]["min"]}
    out["steps"] = runs[0]["steps"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/vector_env.json"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--nthread", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="N = 1 and 16 only, 2 repeats (a smoke run)")
    args = ap.parse_args(argv)
    lanes = LANES[:2] if args.quick else LANES
    repeats = 2 if args.quick else args.repeats
    load_before = _load()
    results = {}
    for n in lanes:
        vec = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point",
                           nthread=args.nthread)
        sync = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="sync")
        frame_skip = vec.unwrapped.frame_skip
        nv, ns = STEPS[n]
        actions = np.random.default_rng(n).uniform(-1, 1, (nv, n, 2)).astype(np.float32)
        vec.reset(seed=0)
        sync.reset(seed=0)
        _time(vec, actions, 3, frame_skip)  # compile and warm
        _time(sync, actions, 1, frame_skip)
        runs = {"vector": [], "sync": []}
        for _ in range(repeats):
            runs["vector"].append(_time(vec, actions, nv, frame_skip))
            runs["sync"].append(_time(sync, actions, ns, frame_skip))
        results[n] = {name: _summary(r) for name, r in runs.items()}
        results[n]["speedup_median"] = (results[n]["vector"]["env_steps_per_s"]["median"]
                                        / results[n]["sync"]["env_steps_per_s"]["median"])
        vec.close()
        sync.close()
    load_after = _load()
    # the goal is judged on the median (the best run is printed beside it)
    best = results.get(256, {}).get("vector", {}).get("env_steps_per_s", {}).get("median")
    report = {
        "env": ENV_ID, "frame_skip": 10, "control_dt_s": 0.001, "nthread": args.nthread,
        "repeats": repeats, "lanes": {str(n): r for n, r in results.items()},
        "goal_env_steps_per_s_at_256": GOAL,
        "goal_met": None if best is None else bool(best >= GOAL),
        "load_before": load_before, "load_after": load_after, "cpus": os.cpu_count(),
        "machine": platform.machine(), "python": platform.python_version(),
        "mujoco": mujoco.__version__, "gymnasium": gym.__version__, "numpy": np.__version__,
        "command": " ".join(["python experiments/vector_env_bench.py", *(argv if argv is not None
                                                                        else sys.argv[1:])]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"{ENV_ID}, random actions, {repeats} interleaved repeats, nthread {args.nthread}")
    print(f"load before: {load_before}\nload after:  {load_after}")
    print(f"{'N':>4} {'engine':>7} {'env steps/s (best, median)':>28} {'physics steps/s (median)':>25} "
          f"{'CPU us/env step':>16}")
    for n, r in results.items():
        for name in ("vector", "sync"):
            s = r[name]
            e = s["env_steps_per_s"]
            print(f"{n:>4} {name:>7} {e['max']:>14,.0f} {e['median']:>13,.0f} "
                  f"{s['physics_steps_per_s']['median']:>25,.0f} "
                  f"{1e6 * s['cpu_s_per_env_step']['median']:>16.1f}")
        print(f"{'':>4} {'':>7} speedup (median): {r['speedup_median']:.1f}x")
    if best is not None:
        print(f"goal {GOAL:,} env steps/s at N = 256: {'met' if best >= GOAL else 'not met'} "
              f"(median {best:,.0f}, {best / 1500:.1f}x the old 1 500)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
