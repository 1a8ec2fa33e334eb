"""A learned policy as an afc_mj controller, so that ``afc-mj evaluate`` scores it like any law.

:class:`PolicyController` follows :class:`afc_mj.protocols.Controller`: every ``hold``-th
control period it turns the observation into the ``-v1`` environment's vector
(:class:`afc_mj.envs.learning.Features`), asks the policy for an action in ``[-1, 1]``, and
holds ``tau = a * action_scale`` until the next one, which is what the environment does with
``frame_skip = hold``. A policy driven through the run loop therefore gives the rollout of the
environment step for step (``tests/test_policy.py``).

:func:`sb3_factory` makes the factory ``(plant, task_spec, controller_spec) -> Controller`` of
a folder of Stable-Baselines3 policies (the ``[rl]`` extra), one subfolder per plant
(``<folder>/<plant name>/policy.zip`` and ``config.json``, written by
``experiments/train_rl.py``); a plant without one raises ``NotImplementedError``, which makes
its suite cells ``n/a``. ``policies/learned.py:Policy`` is the factory of the bundled
policies::

    afc-mj evaluate policies/learned.py:Policy --suite v1 --out results/rl
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..protocols import Observation
from .learning import Features


class PolicyController:
    """``tau = clip(policy(features(obs)), -1, 1) * action_scale``, recomputed every ``hold``
    control periods and held in between (module docstring). ``policy`` maps a float32
    observation vector to an action array of one entry per actuator."""

    def __init__(self, features: Features, policy: Callable[[np.ndarray], np.ndarray],
                 action_scale: np.ndarray, hold: int = 1):
        if int(hold) != hold or hold < 1:
            raise ValueError(f"hold: expected a positive integer, got {hold!r}")
        self.features, self.policy, self.hold = features, policy, int(hold)
        self.action_scale = np.asarray(action_scale, dtype=np.float64)
        self.reset()

    def reset(self) -> None:
        self._k = 0
        self._tau = np.zeros(len(self.action_scale))

    def control(self, obs: Observation) -> np.ndarray:
        if self._k % self.hold == 0:
            a = np.asarray(self.policy(self.features(obs)), dtype=np.float64).reshape(-1)
            if a.shape != self._tau.shape:
                raise ValueError(f"policy: expected {self._tau.shape[0]} actions, got "
                                 f"{a.shape[0]}")
            self._tau = np.clip(a, -1.0, 1.0) * self.action_scale
        self._k += 1
        return self._tau.copy()


ALGORITHMS = ("SAC", "PPO")


def load_config(folder: Path) -> dict:
    """``config.json`` of one plant's policy folder, checked: ``algorithm`` (one of
    :data:`ALGORITHMS`), ``frame_skip`` (>= 1) and ``action_scale`` (one positive number per
    actuator)."""
    path = folder / "config.json"
    try:
        cfg = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{path}: cannot read the policy's config: {err}") from None
    if cfg.get("algorithm") not in ALGORITHMS:
        raise ValueError(f"{path}: algorithm: expected one of {', '.join(ALGORITHMS)}, got "
                         f"{cfg.get('algorithm')!r}")
    fs = cfg.get("frame_skip")
    if isinstance(fs, bool) or not isinstance(fs, int) or fs < 1:
        raise ValueError(f"{path}: frame_skip: expected a positive integer, got {fs!r}")
    scale = cfg.get("action_scale")
    if not isinstance(scale, list) or not scale or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in scale):
        raise ValueError(f"{path}: action_scale: expected a list of positive numbers, got "
                         f"{scale!r}")
    return cfg


def sb3_factory(folder: str | Path) -> Callable:
    """The factory of the Stable-Baselines3 policies in ``folder`` (module docstring)."""
    root = Path(folder)

    def factory(plant, task_spec, controller_spec):
        sub = root / plant.info.name
        if not (sub / "policy.zip").is_file():
            raise NotImplementedError(f"no learned policy for plant {plant.info.name!r} in {root}")
        cfg = load_config(sub)
        if len(cfg["action_scale"]) != len(plant.info.actuators):
            raise ValueError(f"{sub / 'config.json'}: action_scale: expected "
                             f"{len(plant.info.actuators)} entries (one per actuator), got "
                             f"{len(cfg['action_scale'])}")
        try:
            import stable_baselines3 as sb3
        except ImportError:
            raise ImportError("learned policies need the [rl] extra: pip install "
                              "'afc_mj[rl]' (stable-baselines3, torch)") from None
        model = getattr(sb3, cfg["algorithm"]).load(sub / "policy.zip", device="cpu")
        features = Features(plant.info, task_spec)
        if model.observation_space.shape != (features.size,):
            raise ValueError(f"{sub / 'policy.zip'}: observation of {model.observation_space.shape} "
                             f"but plant {plant.info.name!r} gives ({features.size},)")
        return PolicyController(features, lambda x: model.predict(x, deterministic=True)[0],
                                np.array(cfg["action_scale"], dtype=float), cfg["frame_skip"])

    return factory
