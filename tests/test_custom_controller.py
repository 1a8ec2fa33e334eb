"""A user's own controller plugs into the run loop with nothing but arrays."""

import numpy as np

from afc_mj import factory
from afc_mj.constrained import build_plant
from afc_mj.description import load_description
from afc_mj.plant import model_path
from afc_mj.simulate import run
from afc_mj.wheel import WheelParameters


class ComputedTorque:
    """tau = A_R (zdd_d - 2 w e_dot - w^2 e) for the wheel: exact reduced model (41), R^T B = I."""

    free = (2, 3)

    def __init__(self, reference, w: float):
        self.reference, self.w = reference, w
        self.A = WheelParameters().reduced_inertia()

    def reset(self) -> None:
        pass

    def control(self, t, q, qd, lam):
        z_d, zd_d, zdd_d = self.reference(t)
        e, e_dot = q[2:] - z_d, qd[2:] - zd_d
        return self.A @ (zdd_d - 2 * self.w * e_dot - self.w**2 * e)


def test_user_controller_tracks_through_the_generic_loop():
    desc = load_description(model_path("wheel.toml"))
    plant = build_plant(desc)
    ref = factory.reference(desc)
    rec = run(plant, ComputedTorque(ref, w=5.0), duration=3.0, disturbance=lambda t: np.zeros(4),
              reference=ref)
    err = rec["q_free"] - rec["q_ref"]
    # Exact model, no disturbance: e'' + 2w e' + w^2 e = 0 from e(0) = (0, -1), so
    # |e(3 s)| = (1 + 15) exp(-15) = 5e-6; 1e-3 leaves room for the one-step friction lag.
    assert np.abs(err[0]).max() == 1.0
    assert np.abs(err[-100:]).max() < 1e-3
    assert "theta_norm_sq" not in rec.arrays and rec.metadata["parameter_groups"] == []
