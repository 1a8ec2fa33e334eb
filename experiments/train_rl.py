"""Train the learned baselines: Stable-Baselines3 on the ``-v1`` environments (the ``[rl]`` extra).

    python experiments/train_rl.py                       # every plant of PLANTS, the defaults
    python experiments/train_rl.py --plant arm_circle --steps 20000 --out /tmp/policies

For each plant: the algorithm with Stable-Baselines3's default hyperparameters (``MlpPolicy``;
only ``seed`` set) learns on ``afc_mj/<Plant>-v1`` (:mod:`afc_mj.envs.learning`: 10 s episodes
of 10 ms actions, random starts within +-0.1 of the task's) for ``--steps`` environment steps,
on one torch thread. It writes ``<out>/<plant>/``:

* ``policy.zip``: the model (``<ALGO>.load``), which :func:`afc_mj.envs.policy.sb3_factory`
  turns into a controller; ``policies/learned.py:Policy`` is that factory for ``policies/``;
* ``config.json``: algorithm, steps, seed, the environment's keywords, ``frame_skip`` and
  ``action_scale`` (what the controller needs), the library versions, the training's wall
  time and the deterministic evaluation below;
* ``curve.csv``: one row per finished training episode (``timesteps``, ``return``,
  ``length``);
* the evaluation: one deterministic episode from the task's own start (``reset_noise_scale =
  0``), the RMS of the wrapped tracking error over its last 2 pi s (one disturbance period, the
  suite's window), in ``config.json``. ``afc-mj evaluate policies/learned.py:Policy`` scores
  the policies on the suite like any law.

The run is seeded (``--seed``; torch, numpy and the environment's draws), but torch's CPU
kernels are not bit-reproducible across machines, so a retrained policy differs in its last
digits.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

PLANTS = ("arm_circle", "three_link_arm", "wheel")
ENV_IDS = {"arm_circle": "afc_mj/ArmCircle-v1", "three_link_arm": "afc_mj/ThreeLinkArm-v1",
           "wheel": "afc_mj/Wheel-v1", "diff_drive": "afc_mj/DiffDrive-v1"}
DEFAULT_STEPS = 30_000  # 30 episodes of 1000 steps (10 s each)
ALGORITHM = "SAC"


def evaluate(model, env_id: str) -> dict:
    """One deterministic episode from the task's start: RMS wrapped error over the last 2 pi s."""
    import gymnasium as gym

    env = gym.make(env_id, reset_noise_scale=0.0)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    errs, times, ret, steps = [], [], 0.0, 0
    while True:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        ret += r
        steps += 1
        errs.append(u.features.wrapped_error(u.last_observation))
        times.append(info["t"])
        if term or trunc:
            break
    t, e = np.array(times), np.array(errs)
    last = t >= t[-1] - 2 * math.pi
    return {"return": float(ret), "steps": steps, "terminated": bool(term),
            "rms_err_last_period": float(np.sqrt(np.mean(e[last] ** 2))),
            "t_end": float(t[-1])}


def train(plant: str, algo: str, steps: int, seed: int, out: Path, report=print) -> dict:
    import gymnasium as gym
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    import afc_mj.envs  # noqa: F401 (registers the environments)

    torch.set_num_threads(1)
    env_id = ENV_IDS[plant]
    env = Monitor(gym.make(env_id))
    curve: list[tuple[int, float, int]] = []

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep:
                    curve.append((self.num_timesteps, float(ep["r"]), int(ep["l"])))
                    if len(curve) % 10 == 0:
                        report(f"{plant}: {self.num_timesteps} steps, episode return "
                               f"{ep['r']:.1f}")
            return True

    model = getattr(sb3, algo)("MlpPolicy", env, seed=seed, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=Curve())
    seconds = time.perf_counter() - t0
    folder = out / plant
    folder.mkdir(parents=True, exist_ok=True)
    model.save(folder / "policy.zip")
    u = env.unwrapped
    result = evaluate(model, env_id)
    cfg = {"plant": plant, "env_id": env_id, "algorithm": algo, "steps": steps, "seed": seed,
           "hyperparameters": "Stable-Baselines3 defaults (MlpPolicy)",
           "frame_skip": u.frame_skip, "action_scale": [float(x) for x in u.action_scale],
           "env_kwargs": {}, "torch_threads": 1, "train_seconds": round(seconds, 1),
           "versions": {"stable_baselines3": sb3.__version__, "torch": torch.__version__,
                        "gymnasium": gym.__version__},
           "evaluation": result}
    (folder / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    with open(folder / "curve.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "return", "length"])
        w.writerows(curve)
    report(f"{plant}: {steps} steps in {seconds:.0f} s; evaluation: rms error "
           f"{result['rms_err_last_period']:.4g} rad over the last period, return "
           f"{result['return']:.1f}{' (terminated)' if result['terminated'] else ''}")
    return cfg


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", action="append", choices=sorted(ENV_IDS),
                    help=f"a plant (repeatable; default: {', '.join(PLANTS)})")
    ap.add_argument("--algo", default=ALGORITHM, choices=("SAC", "PPO"))
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "policies")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error(f"--steps: expected a positive integer, got {args.steps}")
    for plant in args.plant or PLANTS:
        train(plant, args.algo, args.steps, args.seed, args.out,
              report=lambda s: print(s, file=sys.stderr, flush=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
