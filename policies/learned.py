"""The bundled learned baselines as a controller factory for ``afc-mj evaluate``:

    afc-mj evaluate policies/learned.py:Policy --suite v1 --out results/rl

One Stable-Baselines3 policy per plant in this folder (``<plant>/policy.zip``, its
``config.json`` and training ``curve.csv``), trained by ``experiments/train_rl.py``; plants
without one are ``n/a``. Needs the ``[rl]`` extra (stable-baselines3, torch).
"""

from pathlib import Path

from afc_mj.envs.policy import sb3_factory

Policy = sb3_factory(Path(__file__).resolve().parent)
